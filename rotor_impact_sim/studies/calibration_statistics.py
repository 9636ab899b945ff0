"""Calibration's statistics: intervals, the residuals against the noise, whiteness, held-out bands.

SI units: those of each parameter (core.parameters.PARAMETER_SPECS).
"""

from dataclasses import dataclass
import math

import numpy as np
from rotor_impact_sim.core.parameters import PARAMETER_SPECS
from rotor_impact_sim.studies.calibration_fit import LOG_BOUND
from scipy import stats

CONFIDENCE = 0.95
SINGULAR = 1e-8  # singular values of J below this fraction of the largest count as zero
BLIND_COMPONENT = 1e-6  # a parameter with this component along such a direction is not fixed
NUMERICAL_FLOOR = 1e-5  # rms residual of the model's and the twin's integration errors, below
# which a record cannot hold a sensor's noise
WHITENESS_LAGS = 10  # bins of residual autocorrelation tested
HELD_OUT_BLOCK = 4.0  # rad/s: the bands of bins held out of the validation fit ...
HELD_OUT_EVERY = 4  # ... one in this many


AT_BOUND = 'at the bound'
NOT_IDENTIFIABLE = 'not identifiable'
NOT_VALID = 'no valid interval'  # the model does not explain the record, or it is noise-free


class NamedParameter:
    """What a record of one model parameter says of its name: the paper's symbol, its unit."""

    name: str

    @property
    def symbol(self) -> str:
        """The paper's symbol."""
        return PARAMETER_SPECS[self.name].symbol

    @property
    def unit(self) -> str:
        """The SI unit."""
        return PARAMETER_SPECS[self.name].unit


@dataclass(frozen=True)
class FittedParameter(NamedParameter):
    """One fitted parameter: value, simultaneous 95 % interval, sigma, and why none if none.

    status '' : [low, high] is the interval; AT_BOUND, NOT_IDENTIFIABLE or NOT_VALID: there is
    none (low and high are NaN), and the status says why.
    """

    name: str
    value: float
    low: float
    high: float
    relative_error: float  # one standard error of log(value), i.e. relative (sigma)
    status: str = ''

    @property
    def identifiable(self) -> bool:
        """Whether the record fixes the value (it may still lack a valid interval)."""
        return self.status not in (AT_BOUND, NOT_IDENTIFIABLE)

    @property
    def has_interval(self) -> bool:
        """Whether [low, high] is a valid interval."""
        return not self.status

    def contains(self, value: float) -> bool:
        """Whether the parameter has a valid interval and value lies in it."""
        return self.has_interval and self.low <= value <= self.high


def noise_ratio(residuals: np.ndarray, variance: np.ndarray, fitted: int) -> tuple:
    """Return (rms residual / the rms noise alone leaves, that rms).

    variance: of each residual from the noise alone (expected_variance, real parts then
    imaginary); fitted: the parameters fitted to these residuals, which take that many of
    their degrees of freedom. NUMERICAL_FLOOR is added in quadrature: below it the model's
    and the twin's integration errors, not the machine, decide.
    """
    expected = expected_rms(variance, fitted)
    return math.sqrt(float(np.mean(residuals ** 2))) / expected, expected


def expected_rms(variance: np.ndarray, fitted: int) -> float:
    """Return the rms residual the noise alone leaves (noise_ratio), before any fit."""
    share = (variance.size - fitted) / variance.size
    return math.sqrt(share * float(np.mean(variance)) + NUMERICAL_FLOOR ** 2)


def whiteness_p_value(residuals: np.ndarray, variance: np.ndarray,
                      lags: int = WHITENESS_LAGS) -> float:
    """Return the Ljung-Box p-value of the complex residuals of H, over frequency.

    residuals: the real parts then the imaginary parts (as fitted); variance: each bin's
    expected variance (expected_variance), which only standardises their scale. Noise leaves
    the bins of a transform over the whole record independent; a model that misses a peak
    or a width leaves residuals that run in the same direction over many neighbouring bins.
    For circular complex white noise m |rho_k|^2 is exponential with mean 1, so
    2 m (m + 2) sum |rho_k|^2 / (m - k) is chi-squared with 2 lags degrees of freedom.
    """
    m = residuals.size // 2
    z = (residuals[:m] + 1j * residuals[m:]) / np.sqrt(variance)
    z = z - np.mean(z)
    power = float(np.real(np.vdot(z, z)))
    lags = min(lags, m - 1)
    if lags < 1 or power == 0:
        return 1.0
    rho = np.array([np.vdot(z[:-k], z[k:]) / power for k in range(1, lags + 1)])
    statistic = 2 * m * (m + 2) * float(np.sum(np.abs(rho) ** 2 / (m - np.arange(1, lags + 1))))
    return float(stats.chi2.sf(statistic, 2 * lags))


def simultaneous_intervals(jacobian, residuals, estimate, names, free):
    """Simultaneous 95 % intervals from s^2 (J^T J)^-1 in log parameters, of the free ones.

    Each interval is the shadow of the 95 % confidence region of all the free parameters
    together (the ellipsoid of s^2 (J^T J)^-1 scaled by sqrt(n F(n, m - n))): the fitted file
    sets them together, so they hold together, all at once, with 95 %. For one parameter it is
    the Student t interval. s^2 is the residuals' own variance, so a misfit widens them; a
    parameter at its search bound (free False) gets none, nor one the record does not see (a
    direction of the parameters with a singular value of J next to nothing) or one it fixes
    no better than a factor 2 either way.
    """
    m = jacobian.shape[0]
    columns = np.nonzero(free)[0]
    n = columns.size
    fitted = [FittedParameter(name, float(value), math.nan, math.nan, math.nan, AT_BOUND)
              for name, value in zip(names, estimate)]
    correlation = np.full((len(names), len(names)), math.nan)
    if n == 0:
        return fitted, correlation
    dof = m - n
    variance_unit = float(residuals @ residuals) / dof
    _, singular, vt = np.linalg.svd(jacobian[:, columns], full_matrices=False)
    blind = singular <= SINGULAR * singular[0]
    inverse = np.where(blind, 0.0, 1.0 / np.where(blind, 1.0, singular) ** 2)
    covariance = variance_unit * (vt.T * inverse) @ vt
    sees_blind = np.any(np.abs(vt[blind]) > BLIND_COMPONENT, axis=0)
    quantile = math.sqrt(n * float(stats.f.ppf(CONFIDENCE, n, dof)))
    for k, i in enumerate(columns):
        value = float(estimate[i])
        error = math.inf if sees_blind[k] else math.sqrt(covariance[k, k])
        half = quantile * error
        if half <= math.log(2.0):
            fitted[i] = FittedParameter(names[i], value, value * math.exp(-half),
                                        value * math.exp(half), error)
        else:
            fitted[i] = FittedParameter(names[i], value, math.nan, math.nan, error,
                                        NOT_IDENTIFIABLE)
    scale = np.sqrt(np.diag(covariance))
    with np.errstate(invalid='ignore', divide='ignore'):
        correlation[np.ix_(columns, columns)] = np.where(
            np.logical_or.outer(sees_blind, sees_blind), math.nan,
            covariance / np.outer(scale, scale))  # a correlation along no valid covariance
    return fitted, correlation


def held_out_bins(frequency: np.ndarray) -> np.ndarray:
    """Return which bins a validation fit leaves out: a block of HELD_OUT_BLOCK in HELD_OUT_EVERY.

    The ramp passes each frequency at its own time, so a block of bins is the part of the
    record in which the ramp crossed that band.
    """
    block = np.floor((frequency - frequency[0]) / HELD_OUT_BLOCK).astype(int)
    return block % HELD_OUT_EVERY == HELD_OUT_EVERY - 1


def validation_step(jacobian: np.ndarray, residuals: np.ndarray, train: np.ndarray,
                    log_estimate: np.ndarray) -> np.ndarray:
    """Return the log parameters fitted to the training residuals alone (train).

    One Gauss-Newton step from the optimum of all of them, within the search bounds.
    From the optimum of the whole record, the fit to a part of it is one linear step away
    (the residuals are nearly linear in the parameters that close); a model that explains the
    record moves little, and the held-out residuals at the new values are then a test on data
    the values were not fitted to.
    """
    step, *_ = np.linalg.lstsq(jacobian[train], -residuals[train], rcond=None)
    return np.clip(log_estimate + step, -LOG_BOUND, LOG_BOUND)
