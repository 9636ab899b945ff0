"""Calibration: the excitation, read off the baseplate's record (no ROS).

A (1 - exp(-alpha t)) sin theta(t), with omega(t) = dtheta/dt piecewise linear: theta from the
baseplate's zero crossings between the gaps of the record, never across one (a linear
least-squares problem), then A and alpha. SI units: s, m, rad, rad/s.
"""

from dataclasses import dataclass
import math

import numpy as np
from rotor_impact_sim.core.model import piecewise_linear_profile
from rotor_impact_sim.studies.calibration_recording import CalibrationError, noise_level
from rotor_impact_sim.studies.recorded_runs import find_gaps
from scipy import optimize

KNOT_SPACING = 1.0  # s between the knots of the reconstructed omega(t)
MAX_CHORD_STEPS = 3  # sample steps a zero crossing may be bracketed by
MAX_PHASE_DOUBT = math.pi / 4  # rad: a stretch's phase this close to whole periods from the
# first one's is taken to be that many periods on (excitation_from_baseplate)
MAX_EXCITATION_MISFIT = 0.05  # rms of baseplate - reconstruction, relative to the baseplate's


@dataclass(frozen=True)
class Excitation:
    """A (1 - exp(-alpha t)) sin theta(t), omega piecewise linear between knots [s, rad/s]."""

    amplitude: float  # A [m]
    rise_rate: float  # alpha [1/s]
    knot_times: np.ndarray
    knot_omegas: np.ndarray
    phase_start: float  # theta(0) [rad]
    misfit: float  # rms (baseplate - this) / rms baseplate

    def profile(self) -> tuple:
        """Return the model's profile arrays (core.model.piecewise_linear_profile)."""
        return piecewise_linear_profile(self.knot_times, self.knot_omegas, 0.0,
                                        self.phase_start)

    def phase(self, t: np.ndarray) -> np.ndarray:
        """Return theta [rad] at the times t."""
        return self.phase_start + _phase_matrix(t, self.knot_times) @ self.knot_omegas

    def displacement(self, t: np.ndarray) -> np.ndarray:
        """Return y_z [m] at the times t."""
        return (self.amplitude * -np.expm1(-self.rise_rate * t) * np.sin(self.phase(t)))


def _phase_matrix(t, knots):
    """Matrix P with theta(t) - theta(0) = P @ omegas at the knots (omega linear between)."""
    spacing = np.diff(knots)
    segment = np.clip(np.searchsorted(knots, t, side='right') - 1, 0, knots.size - 2)
    into = t - knots[segment]
    length = spacing[segment]
    matrix = np.zeros((t.size, knots.size))
    half = 0.5 * spacing
    left = np.concatenate((half, [0.0]))  # weight of knot i as the left end of segment i
    right = np.concatenate(([0.0], half))  # as the right end of segment i - 1
    # Row r, t in segment k: each whole segment before it adds (omega_i + omega_i+1) L_i / 2,
    # so knots j < k weigh left_j + right_j and knot k right_k; the partial segment adds
    # omega_k tau + (omega_k+1 - omega_k) tau^2 / 2 L_k.
    rows = np.arange(t.size)
    full = (np.arange(knots.size)[None, :] < segment[:, None])
    matrix[full] = np.broadcast_to(left + right, matrix.shape)[full]
    matrix[rows, segment] += right[segment]
    matrix[rows, segment] += into - 0.5 * into ** 2 / length
    matrix[rows, segment + 1] += 0.5 * into ** 2 / length
    return matrix


def _zero_crossings(t, y, gaps):
    """Return the baseplate's zero crossings: their times, their phases and their stretches.

    A crossing counts when y passes from below -h to above h or back, h three times the noise
    (read off the fourth differences, which the signal barely reaches at 1 kHz). It is timed
    where the chord between the two samples outside that band crosses zero, if no gap of the
    record (gaps: recorded_runs.find_gaps) lies between them and they are at most
    MAX_CHORD_STEPS steps apart; one across a gap is counted, not timed. A gap longer than
    the shortest half period may hide two crossings: the count of half periods starts again
    after it, so that no phase is carried across such a gap. Returns (times [s], phases
    [rad], stretches) of the timed crossings: the phase of each counted from its stretch's
    first crossing (0 or pi: up or down), and the number of the stretch (between the long
    gaps) it lies in.
    """
    noise = noise_level(y, t)
    outside = np.nonzero(np.abs(y) > 3.0 * noise)[0]
    times, values = t[outside], y[outside]
    switch = np.nonzero((values[1:] > 0) != (values[:-1] > 0))[0]
    before, after = times[switch], times[switch + 1]
    # Gaps begin at a held stamp: one lies between two samples if one begins in [before, after).
    gapped = (np.searchsorted(gaps.start, after) > np.searchsorted(gaps.start, before))
    timed = ~gapped & (after - before <= MAX_CHORD_STEPS * gaps.step * (1 + 1e-6))
    intervals = np.diff(before[timed])
    if intervals.size < 2:
        return np.zeros(0), np.zeros(0), np.zeros(0, int)
    # Missed crossings only lengthen the intervals: their low end is the shortest half period.
    hiding = gaps.longer_than(0.9 * float(np.percentile(intervals, 1)))
    stretch = np.searchsorted(hiding.start, after)
    counted = stretch == np.searchsorted(hiding.start, before)  # not across a long gap
    before, after, timed, stretch = before[counted], after[counted], timed[counted], \
        stretch[counted]
    low, high = values[switch][counted], values[switch + 1][counted]
    crossings = before + low / (low - high) * (after - before)
    first = np.concatenate(([True], stretch[1:] != stretch[:-1]))
    index = np.arange(stretch.size)
    count = index - np.maximum.accumulate(np.where(first, index, 0))
    phases = math.pi * count + np.where((high > 0)[first][np.cumsum(first) - 1], 0.0, math.pi)
    return crossings[timed], phases[timed], stretch[timed]


def _knot_extension(knots, first, last):
    """Matrix E: omega at every knot = E @ omega at the knots the crossings in [first, last] fix.

    Outside the knot intervals that hold crossings (the motion's rise, or an end lost to gaps)
    omega is the straight line through the nearest two fixed knots.
    """
    low = max(0, int(np.searchsorted(knots, first, side='right')) - 1)
    high = min(knots.size - 1, max(low + 1, int(np.searchsorted(knots, last, side='left'))))
    extension = np.zeros((knots.size, high - low + 1))
    extension[low:high + 1] = np.eye(high - low + 1)
    for k in range(low):
        extension[k, :2] = (1 + low - k, k - low)
    for k in range(high + 1, knots.size):
        extension[k, -2:] = (high - k, 1 + k - high)
    return extension


def excitation_from_baseplate(t: np.ndarray, y: np.ndarray,
                              knot_spacing: float = KNOT_SPACING) -> Excitation:
    """Read the baseplate motion as A (1 - exp(-alpha t)) sin theta(t) (see the module).

    Only the states held are read, never across a gap (recorded_runs.find_gaps): each
    stretch between gaps that may hide crossings gets a phase of its own, which the fit
    leaves free, so that omega comes from the crossings within the stretches alone.
    Raises CalibrationError if it is not that (too few crossings, or a misfit above
    MAX_EXCITATION_MISFIT: not one frequency at a time).
    """
    strong = np.abs(y) > 0.2 * np.max(np.abs(y))  # crossings where the motion has grown
    first_strong = t[np.argmax(strong)]
    crossings, phase, segment = _zero_crossings(t, y, find_gaps(t))
    keep = crossings >= first_strong
    crossings, phase, segment = crossings[keep], phase[keep], segment[keep]
    # A stretch with one timed crossing says nothing of omega, only of its own phase.
    _, inverse, sizes = np.unique(segment, return_inverse=True, return_counts=True)
    keep = sizes[inverse] >= 2
    crossings, phase, segment = crossings[keep], phase[keep], segment[keep]
    if crossings.size < 8:
        raise CalibrationError(f'the baseplate crosses zero only {crossings.size} times '
                               'between the gaps of its record: no oscillating excitation '
                               'to calibrate against')
    stretches = np.unique(segment, return_inverse=True)[1]
    knots = np.linspace(0.0, t[-1], max(1, round(t[-1] / knot_spacing)) + 1)
    offsets = np.zeros((crossings.size, stretches.max() + 1))
    offsets[np.arange(crossings.size), stretches] = 1.0
    extension = _knot_extension(knots, crossings[0], crossings[-1])
    along = _phase_matrix(crossings, knots) @ extension
    solution, _, rank, _ = np.linalg.lstsq(np.column_stack((offsets, along)), phase, rcond=None)
    if rank < offsets.shape[1] + along.shape[1]:
        raise CalibrationError('the gaps of the baseplate record leave too few crossings '
                               'to follow its phase: no excitation to calibrate against')
    # Each stretch's phase, found from its own crossings and omega, says how many whole
    # periods the long gap before it hid, where it lies clearly near a whole number: those
    # stretches then share the first one's phase, so that the excitation's phase holds
    # over the whole record, not only within each stretch.
    turns = (solution[:offsets.shape[1]] - solution[0]) / (2 * math.pi)
    whole = np.abs(turns - np.round(turns)) < MAX_PHASE_DOUBT / (2 * math.pi)
    phase = phase - 2 * math.pi * np.round(turns)[stretches] * whole[stretches]
    offsets = np.column_stack((offsets[:, whole].sum(axis=1), offsets[:, ~whole]))
    solution, *_ = np.linalg.lstsq(np.column_stack((offsets, along)), phase, rcond=None)
    phase_start = solution[0] % (2 * math.pi)
    omegas = extension @ solution[offsets.shape[1]:]
    if np.any(omegas < 0):
        raise CalibrationError('the baseplate phase runs backwards somewhere: not an '
                               'excitation the model can follow')
    sine = np.sin(phase_start + _phase_matrix(t, knots) @ omegas)

    def envelope_residual(log_rate):
        shape = -np.expm1(-math.exp(log_rate[0]) * t) * sine
        amplitude = float(shape @ y / (shape @ shape))
        return y - amplitude * shape

    fit = optimize.least_squares(envelope_residual, [0.0])
    rate = math.exp(fit.x[0])
    shape = -np.expm1(-rate * t) * sine
    amplitude = float(shape @ y / (shape @ shape))
    misfit = float(np.sqrt(np.mean(fit.fun ** 2)) / np.sqrt(np.mean(y ** 2)))
    if not misfit <= MAX_EXCITATION_MISFIT:
        raise CalibrationError(
            f'the baseplate motion is not one frequency at a time: A (1 - exp(-alpha t)) '
            f'sin theta(t) leaves {100 * misfit:.1f} % of it unexplained (at most '
            f'{100 * MAX_EXCITATION_MISFIT:g} %)')
    return Excitation(amplitude, rate, knots, omegas, phase_start, misfit)
