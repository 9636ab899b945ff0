"""Drift detection on the whitened innovation: a CUSUM test for a rise of its variance.

While the machine behaves like the model, the observer's innovation divided by its predicted
standard deviation, eps, is white with unit variance. A changed parameter adds to it the
difference between the machine's response and the model's: a signal at the excitation's
frequencies, with no mean, that raises the variance of eps. The test is therefore Page's CUSUM
on the log-likelihood ratio of N(0, r) against N(0, 1) (Basseville & Nikiforov, "Detection of
Abrupt Changes", sections 2.2 and 5.2), r the design variance ratio, the smallest rise that
should be found quickly:

    s_k = 0.5 (1 - 1/r) eps_k^2 - 0.5 ln r,    g_k = max(0, g_{k-1} + s_k),

with an alarm when g_k > h. The last k with g_k = 0 before an alarm estimates the change time.

The threshold h comes from the stated mean time between false alarms: the average run length
(ARL) of the test must be that time in samples while the variance of eps is at most a stated
bound a little above 1 (the observer's predicted innovation variance is a design value, and
the ARL is steep in it). The ARL is computed with
the Markov-chain method of Brook & Evans (1972): g is discretised on [0, h], the transition
probabilities follow from the chi-square(1) distribution of eps^2, and the ARL from zero
solves (I - R) L = 1. Its accuracy is checked against Monte-Carlo runs in the tests.
"""

from dataclasses import dataclass
import math

from numba import njit
import numpy as np
from scipy import stats

# Cells of the discretised statistic in the ARL's Markov chain: enough that the ARL does not
# move by more than 1 % at the thresholds used (checked in the tests against 2x the cells).
ARL_CELLS = 400


@njit(cache=True, error_model='numpy')
def cusum_step(statistic, normalised_innovation, weight, offset):
    """Return the CUSUM's next value: max(0, g + weight eps^2 - offset)."""
    value = statistic + weight * normalised_innovation * normalised_innovation - offset
    return value if value > 0.0 else 0.0


@njit(cache=True, error_model='numpy')
def cusum_run(normalised_innovations, weight, offset, threshold):
    """Run the CUSUM over a series from g = 0; return (g series, index of first alarm or -1)."""
    out = np.empty(normalised_innovations.shape[0])
    statistic = 0.0
    alarm = -1
    for k in range(normalised_innovations.shape[0]):
        statistic = cusum_step(statistic, normalised_innovations[k], weight, offset)
        out[k] = statistic
        if alarm < 0 and statistic > threshold:
            alarm = k
    return out, alarm


def increment_coefficients(design_ratio: float):
    """Return (weight, offset) of the log-likelihood ratio s = weight eps^2 - offset."""
    if not design_ratio > 1.0:
        raise ValueError(f'design variance ratio must be > 1, got {design_ratio!r}')
    return 0.5 * (1.0 - 1.0 / design_ratio), 0.5 * math.log(design_ratio)


def average_run_length(threshold: float, design_ratio: float, variance: float = 1.0,
                       cells: int = ARL_CELLS) -> float:
    """Return the CUSUM's mean number of samples to an alarm from g = 0, in samples.

    eps is white N(0, variance): variance 1 gives the ARL to a false alarm, a larger one the
    mean detection delay of a change of that size present from the start.
    """
    weight, offset = increment_coefficients(design_ratio)
    width = threshold / cells
    # State i stands for g in cell i (its midpoint), state 0 also for g = 0 exactly.
    centres = (np.arange(cells) + 0.5) * width
    centres[0] = 0.0
    edges = np.arange(cells + 1) * width
    edges[0] = 0.0

    def below(level, start):
        # P(g_next <= level | g = start) = P(eps^2 <= (level - start + offset) / weight).
        bound = (level - start + offset) / (weight * variance)
        return stats.chi2.cdf(np.maximum(bound, 0.0), 1)

    start = centres[:, None]
    upper = below(edges[None, 1:], start)
    lower = np.concatenate([np.zeros((cells, 1)), upper[:, :-1]], axis=1)
    transitions = upper - lower
    transitions[:, 0] = upper[:, 0]  # every g_next <= width, including the mass at 0
    lengths = np.linalg.solve(np.eye(cells) - transitions, np.ones(cells))
    return float(lengths[0])


def threshold_for_run_length(run_length: float, design_ratio: float,
                             variance: float = 1.0) -> float:
    """Return the threshold h whose ARL at variance is run_length samples (1e-6 in ln ARL).

    ln ARL grows almost linearly with h (Wald: ARL ~ e^h / |E s|), so a secant on ln ARL,
    kept inside a bracket, takes a handful of ARL evaluations.
    """
    if not run_length > 1.0:
        raise ValueError(f'run length must be > 1 sample, got {run_length!r}')
    target = math.log(run_length)

    def miss(h):
        return math.log(average_run_length(h, design_ratio, variance)) - target

    low, high = 0.0, max(1.0, target)
    miss_low, miss_high = -target, miss(high)
    while miss_high < 0.0:
        low, miss_low = high, miss_high
        high *= 2.0
        miss_high = miss(high)
    for _ in range(60):
        guess = high - miss_high * (high - low) / (miss_high - miss_low)
        if not low < guess < high:
            guess = 0.5 * (low + high)
        value = miss(guess)
        if abs(value) < 1e-6:
            return guess
        if value < 0.0:
            low, miss_low = guess, value
        else:
            high, miss_high = guess, value
    return high


@dataclass(frozen=True)
class DetectorSettings:
    """The drift test: design variance ratio, mean time between false alarms, sample rate.

    design_ratio: the rise of the whitened innovation's variance the test is tuned to (the
    log-likelihood ratio's alternative); false_alarm_interval [s]: the stated mean time between
    false alarms in unchanged operation, held as long as the whitened innovation's variance is
    at most variance_bound (the observer's predicted innovation variance may be that much too
    low: the ARL falls steeply with it, 24 h at 1.0 is 3 h at 1.1); sample_rate [Hz]:
    innovations per second.
    """

    design_ratio: float = 10.0
    false_alarm_interval: float = 24 * 3600.0
    variance_bound: float = 1.1
    sample_rate: float = 1000.0

    def __post_init__(self):
        increment_coefficients(self.design_ratio)
        for name in ('false_alarm_interval', 'sample_rate', 'variance_bound'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be a positive number, got {value!r}')
        if self.false_alarm_interval * self.sample_rate <= 1.0:
            raise ValueError('false_alarm_interval must span more than one sample')

    def coefficients(self):
        """Return (weight, offset) of the CUSUM increment."""
        return increment_coefficients(self.design_ratio)

    def threshold(self) -> float:
        """Return the threshold h for the stated false-alarm interval."""
        return threshold_for_run_length(self.false_alarm_interval * self.sample_rate,
                                        self.design_ratio, self.variance_bound)

    def detection_delay(self, variance_ratio: float) -> float:
        """Return the mean delay [s] to detect a rise of the variance to variance_ratio."""
        samples = average_run_length(self.threshold(), self.design_ratio, variance_ratio)
        return samples / self.sample_rate
