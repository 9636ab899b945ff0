"""Calibration: fit the model's uncertain parameters to a recorded run, with intervals (no ROS).

What a real machine measures is used, and nothing else: the casing's and the baseplate's
displacement at the recorded stamps, and the clearances in force (the machine's own setting).
The method (docs/calibration.md argues each choice):

1. The baseplate motion is read as the model's excitation, A (1 - exp(-alpha t)) sin theta(t),
   with omega(t) = dtheta/dt piecewise linear (knots every KNOT_SPACING s): theta from the
   baseplate's zero crossings between the gaps of the record, never across one (a linear
   least-squares problem), then A and alpha.
2. Features: the response spectrum H(omega) = Y(omega) / y_z(omega), the casing's and the
   baseplate's Fourier transforms over the whole record, at every frequency the excitation
   swept through. For a linear machine from rest it is the transfer function: its peaks are
   the two natural frequencies, their widths the damping, its notch the tuned body's
   sqrt(k_t / m_t); and a ratio does not care how well the excitation was reconstructed.
3. The compiled model is run from rest with that excitation and the trial parameters,
   sampled at the recorded stamps, and the same spectrum is taken of it. The residuals are
   the differences of H, weighted so that sensor noise makes them equally large in every bin.
4. scipy.optimize.least_squares fits the logarithms of the chosen parameters (relative
   steps), from the base values or, for k_1, k_t and m_t, from the undamped two-mass
   machine with the recorded peaks and notch when that fits better: the lower mode is so
   lightly damped (0.25 %) that the residuals have a narrow valley around it. The covariance
   s^2 (J^T J)^-1 of the Jacobian J at the optimum gives simultaneous 95 % intervals: the
   projections of the 95 % confidence region of all the fitted parameters together. A
   direction of the parameters the residuals do not see (a singular value of J next to
   nothing), an interval wider than a factor 2 either way, or the search bound make a
   parameter "not identifiable" or "at the bound": it gets no interval.
5. The verdict: the rms residual against what the sensor noise alone leaves (stated, or
   estimated from the record), the residuals' whiteness over frequency (Ljung-Box), the
   residuals of bands held out of a refit, and the model structure tests (would freeing a
   parameter taken as known, b_t, e_T, k_c, b_c, lower the residuals significantly?). If any
   fails, the model does not explain the record and no interval is valid.

SI units throughout: s, m, rad, rad/s, kg, N/m, N s/m.
"""

from dataclasses import dataclass, field
import json
import math
import textwrap
import time
from typing import Callable, Optional, Sequence

import numpy as np
from scipy import optimize, signal, stats

from .recorded_runs import find_gaps
from ..core.model import piecewise_linear_profile
from ..core.parameters import ModelParameters, PARAMETER_SPECS, ParameterError
from ..core.simulation import IntegrationFailed, Simulation, SimulationDiverged

DEFAULT_FITTED = ('suspension_stiffness', 'suspension_damping', 'coupling_stiffness',
                  'impact_mass')
KNOT_SPACING = 1.0  # s between the knots of the reconstructed omega(t)
MIN_DURATION = 5.0  # s of recorded casing and baseplate states
MIN_START = 1.0  # s: the record must begin this close to the run's start (the model's rest)
MAX_CHORD_STEPS = 3  # sample steps a zero crossing may be bracketed by
MAX_PHASE_DOUBT = math.pi / 4  # rad: a stretch's phase this close to whole periods from the
# first one's is taken to be that many periods on (excitation_from_baseplate)
MAX_EXCITATION_MISFIT = 0.05  # rms of baseplate - reconstruction, relative to the baseplate's
CONFIDENCE = 0.95
FIT_RTOL = 1e-9  # integration tolerances of the fit's runs: their error stays far below what
FIT_ATOL = 1e-12  # a relative parameter step of DIFF_STEP changes in the features
DIFF_STEP = 1e-4  # relative step of the finite-difference Jacobian (in log parameters)
LOG_BOUND = math.log(4.0)  # the fit keeps each parameter within a factor 4 of its start
SINGULAR = 1e-8  # singular values of J below this fraction of the largest count as zero
BAND_MARGIN = 2.0  # rad/s inside the swept band's ends, where the spectrum of a ramp frays
MAX_EVALUATIONS_PER_PARAMETER = 40  # runs the optimiser may take per fitted parameter
MIN_EXCITED = 0.3  # bins whose baseplate spectrum is below this fraction of the band's median
NUMERICAL_FLOOR = 1e-5  # rms residual of the model's and the twin's integration errors, below
# which a record cannot hold a sensor's noise
LACK_OF_FIT_RATIO = 1.5  # rms residual / the noise's beyond which the model misses the record
SIGNIFICANCE = 1e-3  # of the whiteness and the model structure tests
WHITENESS_LAGS = 10  # bins of residual autocorrelation tested
HELD_OUT_BLOCK = 4.0  # rad/s: the bands of bins held out of the validation fit ...
HELD_OUT_EVERY = 4  # ... one in this many
GIVE_UP_WINDOW = 5  # iterations over which a fit's fall in rms residual is measured ...
GIVE_UP_FALL = 0.01  # ... and the relative fall below which a fit far above the noise stops
STRUCTURE_EVALUATIONS_PER_PARAMETER = 5  # of the fit with a candidate freed, from the optimum
STRUCTURE_CANDIDATES = ('coupling_damping', 'eccentricity', 'contact_stiffness',
                        'contact_damping')  # taken as known, and able to change the record
STRUCTURE_STEP = 1e-2  # relative step of a candidate's column (of a reference when it is 0)
STRUCTURE_UNSEEN = 1e-9  # a step moving no residual by this fraction of their rms: unseen


class CalibrationError(ValueError):
    """A recording that cannot be calibrated against; the message names the problem."""


@dataclass(frozen=True)
class Recording:
    """Casing and baseplate displacement at shared stamps, and the clearances in force.

    t [s] counts from the run's start (the simulator's stamps); casing Y and baseplate y_z [m].
    """

    t: np.ndarray
    casing: np.ndarray
    baseplate: np.ndarray
    upper_clearance: float
    lower_clearance: float

    def __post_init__(self):
        check_recording(self)


def check_recording(recording: Recording) -> None:
    """Refuse, naming the problem, a recording too short, non-finite or not from the start."""
    t, casing, baseplate = recording.t, recording.casing, recording.baseplate
    if not (t.shape == casing.shape == baseplate.shape and t.ndim == 1):
        raise CalibrationError('stamps, casing and baseplate differ in length')
    for name, values in (('stamps', t), ('casing position', casing),
                         ('baseplate position', baseplate)):
        bad = ~np.isfinite(values)
        if np.any(bad):
            first = float(t[np.argmax(bad)]) if name != 'stamps' else math.nan
            where = f', the first at t = {first:.3f} s' if math.isfinite(first) else ''
            raise CalibrationError(f'{np.count_nonzero(bad)} non-finite values of the {name}'
                                   f'{where}')
    if t.size < 2 or t[-1] - t[0] < MIN_DURATION:
        span = t[-1] - t[0] if t.size >= 2 else 0.0
        raise CalibrationError(
            f'only {span:.2f} s of casing and baseplate states ({t.size} shared stamps); '
            f'calibration needs at least {MIN_DURATION:g} s (a ramp through the resonances: '
            'docs/calibration.md)')
    if np.any(np.diff(t) <= 0):
        raise CalibrationError('the stamps do not increase (a reset during the run?)')
    if t[0] > MIN_START:
        raise CalibrationError(
            f'the record begins at t = {t[0]:.2f} s; the model starts at rest at t = 0, so '
            f'calibration needs the run from its start (first stamp within {MIN_START:g} s)')
    for name in ('upper_clearance', 'lower_clearance'):
        value = getattr(recording, name)
        if not (math.isfinite(value) and value > 0):
            raise CalibrationError(f'{name} must be a positive length [m], got {value!r}')
    if not np.ptp(baseplate) > 0:
        raise CalibrationError('the baseplate does not move: nothing excites the machine')


def read_recording(path, namespace: str = '', clearances: Optional[tuple] = None,
                   run: Optional[int] = None) -> tuple:
    """Return (Recording, notes) from a bag of the twin or of a machine with its topics.

    Reads casing/state and baseplate/state (positions, at the stamps both have) and
    clearance/state; without that topic the clearances are `clearances` (c_1, c_2) [m].
    A recording of several runs (recorded_runs.split_runs) gives run `run` (from 1) or else
    its longest, and a note saying which.
    Raises CalibrationError naming what is missing or wrong, IncompleteBagError (a ValueError)
    for a damaged bag.
    """
    from ..bag import BagReader, read_joint_states
    from ..codec import CdrError, decode_float64_multi_array
    from ..topics import CLEARANCE_STATE, STATE_TOPICS
    from .recorded_runs import choose_run, namespace_hint, split_runs
    prefix = '/' + namespace.strip('/') + '/' if namespace.strip('/') else '/'
    casing_topic = prefix + STATE_TOPICS['casing']
    baseplate_topic = prefix + STATE_TOPICS['baseplate']
    clearance_topic = prefix + CLEARANCE_STATE
    with BagReader(path) as bag:
        missing = [name for name in (casing_topic, baseplate_topic) if name not in bag.topics]
        if missing:
            raise CalibrationError(
                f'{path} has no {" and no ".join(missing)} (its topics: '
                f'{", ".join(sorted(bag.topics)) or "none"}); calibration needs the casing '
                'and baseplate states'
                + namespace_hint(bag.topics, missing[0], missing[0][len(prefix):]))
        settings = []
        if clearance_topic in bag.topics:
            for message in bag.messages([clearance_topic]):
                try:
                    values = decode_float64_multi_array(message.data)
                except CdrError as error:
                    raise CalibrationError(f'{clearance_topic}: a message is not a '
                                           f'Float64MultiArray ({error})') from None
                if len(values) != 2:
                    raise CalibrationError(f'{clearance_topic}: {list(values)} is not [c_1, '
                                           'c_2]')
                settings.append(values)
    notes = []
    if settings:
        if any(values != settings[0] for values in settings):
            changes = sorted(set(settings))
            raise CalibrationError(
                f'the clearances changed during the run ({len(changes)} settings, e.g. '
                f'{list(changes[0])} and {list(changes[-1])} m); calibration needs them '
                'fixed: record with the controller off (rotor-impact-twin --no-controller)')
        upper, lower = settings[0]
    elif clearances is not None:
        upper, lower = clearances
        notes.append(f'{clearance_topic} is not in the bag: the clearances are those of the '
                     f'base parameters ({upper:g}, {lower:g} m)')
    else:
        raise CalibrationError(f'{path} has no {clearance_topic} and no clearances were given')
    series = read_joint_states(path, [casing_topic, baseplate_topic])
    try:
        casing = series[casing_topic].joint('casing')
        baseplate = series[baseplate_topic].joint('baseplate')
    except KeyError as error:
        raise CalibrationError(error.args[0]) from None
    recorded, run_note = choose_run(split_runs({'casing': casing, 'baseplate': baseplate}),
                                    run)
    if run_note:
        notes.append(run_note)
    return Recording(recorded.t, recorded.joints['casing'].position,
                     recorded.joints['baseplate'].position, float(upper), float(lower)), notes


def check_sensor_noise(rms: float, seed: int) -> None:
    """Refuse (CalibrationError) a noise level that is not a length >= 0 m or a negative seed."""
    if not (math.isfinite(rms) and rms >= 0):
        raise CalibrationError(f'the sensor noise must be a length >= 0 m, got {rms!r}')
    if seed < 0:
        raise CalibrationError(f'the seed of the sensor noise must be >= 0, got {seed}')


def with_sensor_noise(recording: Recording, rms: float, seed: int = 0) -> Recording:
    """Return the recording with white noise of `rms` [m] added to both positions (seeded).

    What a machine's displacement sensors add to a twin's exact states.
    """
    check_sensor_noise(rms, seed)
    generator = np.random.default_rng(seed)
    noisy = [values + rms * generator.standard_normal(values.size)
             for values in (recording.casing, recording.baseplate)]
    return Recording(recording.t, *noisy, recording.upper_clearance, recording.lower_clearance)


# --- the excitation, read off the baseplate -----------------------------------------------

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


def noise_level(y: np.ndarray, t: Optional[np.ndarray] = None) -> float:
    """Return the rms of white noise in the samples y [their unit], from fourth differences.

    At 1 kHz the fourth difference of the signal (below 160 rad/s) is about 1e-3 of its
    amplitude, while that of white noise of rms s has the rms s sqrt(70). t [s]: the stamps of
    y; then only differences of five states without a gap between them count (one across a
    gap holds the signal's change over it, and a record of many skipped ticks has more of
    those than of the others). Raises CalibrationError if no five states are without a gap.
    """
    differences = np.abs(np.diff(y, 4))
    if t is not None:
        stretch = np.searchsorted(find_gaps(t).end, t, side='right')  # gaps before each state
        differences = differences[stretch[4:] == stretch[:-4]]
        if not differences.size:
            raise CalibrationError('the record has no five states in a row without a gap: '
                                   'its noise cannot be read off it (--sensor-noise states '
                                   'it)')
    return float(np.median(differences) / 0.6745 / math.sqrt(70.0))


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


# --- features: the response spectrum --------------------------------------------------------

@dataclass(frozen=True)
class Spectrum:
    """The casing's response to the baseplate over the record, bin by bin.

    Both signals are put on one uniform grid (linear interpolation, which fills the gaps of
    skipped ticks; applied alike to the model) and Fourier transformed over the whole record;
    H = Y(omega) / y_z(omega) at the bins where the baseplate carries its motion. For a linear
    machine that starts at rest and has rung out by the end, H is its transfer function.
    """

    grid: np.ndarray  # s
    bins: np.ndarray  # indices of the rfft bins used
    frequency: np.ndarray  # rad/s of those bins

    def transform(self, t: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Return the Fourier transform at the bins of a signal sampled at the stamps t."""
        return np.fft.rfft(np.interp(self.grid, t, values))[self.bins]

    def ratios(self, t: np.ndarray, casing: np.ndarray, baseplate: np.ndarray) -> np.ndarray:
        """Return H at the bins (complex) of signals sampled at the stamps t."""
        return self.transform(t, casing) / self.transform(t, baseplate)

    def noise_power(self, t: np.ndarray) -> float:
        """Return E|n|^2 / s^2 at a bin, n the transform of white noise of rms s at the stamps t.

        The grid's values are the states' own, or lie between two: each state enters the
        transform with the weight c_k it has summed over the grid, and E|n|^2 = s^2 sum c_k^2.
        Without gaps that is the grid's length N; a record that lost a share of its states
        has fewer of them, each weighing more, and a noisier spectrum (2.3 N with 42 % lost
        in clusters). Exact below the frequency whose period is a gap's length; above it the
        interpolation between two states smooths what it weighs, by less than 2 % for gaps up
        to 5 ms at 160 rad/s.
        """
        grid = self.grid
        before = np.clip(np.searchsorted(t, grid, side='right') - 1, 0, t.size - 2)
        into = (grid - t[before]) / (t[before + 1] - t[before])
        weight = (np.bincount(before, 1.0 - into, t.size)
                  + np.bincount(before + 1, into, t.size))
        return float(weight @ weight)


def response_spectrum(recording: Recording, excitation: Excitation,
                      margin: float = BAND_MARGIN) -> Spectrum:
    """Choose the bins: inside the swept band (less margin [rad/s]), with baseplate motion."""
    t = recording.t
    step = float(np.median(np.diff(t)))
    grid = t[0] + step * np.arange(int(math.floor((t[-1] - t[0]) / step)) + 1)
    frequency = 2 * math.pi * np.fft.rfftfreq(grid.size, step)
    excited = np.abs(np.fft.rfft(np.interp(grid, t, recording.baseplate)))
    low = float(np.min(excitation.knot_omegas)) + margin
    high = float(np.max(excitation.knot_omegas)) - margin
    band = (frequency >= low) & (frequency <= high)
    if not np.any(band):
        raise CalibrationError(
            f'the excitation stays between {low - margin:.1f} and {high + margin:.1f} rad/s: '
            'a band too narrow to calibrate in (record a ramp through the resonances: '
            'docs/calibration.md)')
    band &= excited >= MIN_EXCITED * np.median(excited[band])
    bins = np.nonzero(band)[0]
    return Spectrum(grid, bins, frequency[bins])


def modal_start(spectrum: Spectrum, ratios: np.ndarray, suspended_mass: float) -> dict:
    """k_1, k_t, m_t of the undamped two-mass machine with the record's peaks and notch.

    The two largest peaks of |H| are the natural frequencies w_1 < w_2, its deepest point
    between them the notch w_a = sqrt(k_t / m_t) of the tuned body; with the suspended mass
    M = m + m_R: w_1^2 w_2^2 = k_1 w_a^2 / M and w_1^2 + w_2^2 = (k_1 + k_t) / M + w_a^2. Only
    a starting point for the fit (the sharp, lightly damped lower mode leaves the fit's
    residuals a narrow valley); {} if the spectrum does not show two peaks.
    """
    level = np.log(np.abs(ratios))
    peaks, properties = signal.find_peaks(level, prominence=0.5)
    if peaks.size < 2:
        return {}
    lower, upper = np.sort(peaks[np.argsort(properties['prominences'])[-2:]])
    notch = lower + int(np.argmin(level[lower:upper + 1]))
    if not 0 < lower < notch < upper < level.size - 1:
        return {}
    spacing = spectrum.frequency[1] - spectrum.frequency[0]

    def vertex(i):  # the parabola through three bins peaks between them
        a, b, c = level[i - 1:i + 2]
        curvature = a - 2 * b + c
        return spectrum.frequency[i] + (0.5 * (a - c) / curvature * spacing
                                        if curvature != 0 else 0.0)

    w_1, w_2, w_a = vertex(lower), vertex(upper), vertex(notch)
    k_1 = suspended_mass * w_1 ** 2 * w_2 ** 2 / w_a ** 2
    k_t = suspended_mass * (w_1 ** 2 + w_2 ** 2 - w_a ** 2) - k_1
    if not (k_1 > 0 and k_t > 0):
        return {}
    return {'suspension_stiffness': k_1, 'coupling_stiffness': k_t,
            'impact_mass': k_t / w_a ** 2}


def modal_start_from_stiffness(spectrum: Spectrum, ratios: np.ndarray,
                               base: ModelParameters) -> dict:
    """m, k_t, m_t of the undamped two-mass machine with the record's peaks, notch and k_1.

    modal_start with the scale fixed by a known k_1 instead of m + m_R: the same peaks and
    notch give M = k_1 w_a^2 / (w_1^2 w_2^2), and m = M - m_R.
    """
    probe = modal_start(spectrum, ratios, base.suspended_mass)
    if not probe:
        return {}
    scale = base.suspension_stiffness / probe['suspension_stiffness']  # M / base M
    casing = scale * base.suspended_mass - base.rotor_mass
    if not casing > 0:
        return {}
    return {'casing_mass': casing, 'coupling_stiffness': scale * probe['coupling_stiffness'],
            'impact_mass': scale * probe['impact_mass']}


# --- the fit -----------------------------------------------------------------------------

AT_BOUND = 'at the bound'
NOT_IDENTIFIABLE = 'not identifiable'
NOT_VALID = 'no valid interval'  # the model does not explain the record, or it is noise-free


@dataclass(frozen=True)
class FittedParameter:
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
    def symbol(self) -> str:
        """The paper's symbol."""
        return PARAMETER_SPECS[self.name].symbol

    @property
    def unit(self) -> str:
        """The SI unit."""
        return PARAMETER_SPECS[self.name].unit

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


@dataclass(frozen=True)
class SensorNoise:
    """The rms of white noise on the casing's and the baseplate's positions [m], and whence.

    source: 'stated' (given by the user), 'added' (added to the record, which had less),
    'estimated' (from the record's fourth differences, noise_level).
    """

    casing: float
    baseplate: float
    source: str

    def text(self) -> str:
        """Return the levels as one phrase."""
        levels = (f'{self.casing:.2g} m' if math.isclose(self.casing, self.baseplate, rel_tol=0.05)
                  else f'{self.casing:.2g} m (casing), {self.baseplate:.2g} m (baseplate)')
        return f'{levels} rms, {self.source}'


def record_noise(recording: Recording) -> SensorNoise:
    """Return the noise of the record's two positions, estimated from it (noise_level)."""
    return SensorNoise(noise_level(recording.casing, recording.t),
                       noise_level(recording.baseplate, recording.t),
                       'estimated from the record')


@dataclass(frozen=True)
class StructureTest:
    """Whether freeing one parameter taken as known explains the record significantly better.

    rms_free: the rms residual with it fitted too (NaN when not tried: the record does not see
    it, or the linearised step would make it negative); value: its fitted value then.
    """

    name: str
    seen: bool
    rms_free: float
    value: float
    p_value: float  # of the F test of the drop in the residuals' sum of squares (1: no drop)

    @property
    def significant(self) -> bool:
        """Whether the drop is significant at SIGNIFICANCE."""
        return self.p_value < SIGNIFICANCE


@dataclass(frozen=True)
class Verdict:
    """Whether the model explains the record, and whether the intervals are then valid.

    residual_ratio: rms residual / the rms the sensor noise alone would leave (with
    NUMERICAL_FLOOR); whiteness_p: the Ljung-Box p-value of the residuals over frequency;
    held_out_ratio: the same ratio on the bins held out of a second fit.
    """

    explains: bool
    intervals_valid: bool
    noise: SensorNoise
    expected_rms: float
    residual_ratio: float
    whiteness_p: float
    held_out_ratio: float
    structure: tuple
    reasons: tuple

    def text(self) -> str:
        """Return the verdict as one line."""
        if not self.explains:
            return ('VERDICT: the model does NOT explain this recording; the intervals are not '
                    'valid: ' + '; '.join(self.reasons))
        if not self.intervals_valid:
            return ('VERDICT: the model explains this recording, but the intervals are not '
                    'valid: ' + '; '.join(self.reasons))
        return ('VERDICT: the model explains this recording: residuals at the noise level '
                f'(x{self.residual_ratio:.2f}), white (p = {self.whiteness_p:.2g}), held-out '
                f'bins x{self.held_out_ratio:.2f}; no parameter taken as known improves it')


@dataclass
class Calibration:
    """The result of a fit: parameters, the fitted model, how well it fits and the verdict."""

    parameters: list
    fitted_model: ModelParameters
    excitation: Excitation
    rms_residual: float  # rms of the weighted residuals of H
    initial_rms_residual: float
    residual_count: int
    simulations: int
    wall_time: float  # s
    impacts: int  # contact onsets in the fitted model's run
    correlation: np.ndarray
    frequency_range: tuple  # rad/s of the bins fitted
    jacobian: np.ndarray  # of the residuals in the log parameters, at the optimum
    residuals: np.ndarray  # at the optimum
    verdict: Verdict
    frequency: np.ndarray  # rad/s of the bins, for the residuals' figure
    noise_variance: np.ndarray  # of each part of each bin's residual, from the noise alone
    notes: list = field(default_factory=list)

    def by_name(self) -> dict:
        """Return {name: FittedParameter}."""
        return {p.name: p for p in self.parameters}


def check_fitted_names(names: Sequence[str]) -> tuple:
    """Return the names if each is a model parameter that must be > 0; else CalibrationError."""
    names = tuple(names)
    if not names:
        raise CalibrationError('no parameters to fit')
    for name in names:
        spec = PARAMETER_SPECS.get(name)
        if spec is None:
            raise CalibrationError(f'{name!r} is not a model parameter; the four usually '
                                   f'fitted: {", ".join(DEFAULT_FITTED)}')
        if spec.minimum != 0.0:
            raise CalibrationError(f'{name} can be negative: only parameters that are > 0 are '
                                   'fitted (on a log scale)')
        if name in ('excitation_frequency', 'excitation_amplitude', 'excitation_rise_rate',
                    'upper_clearance', 'lower_clearance'):
            raise CalibrationError(f'{name} is measured, not fitted')
    if len(set(names)) != len(names):
        raise CalibrationError(f'a parameter is named twice in {", ".join(names)}')
    return names


class ModelResponse:
    """The model's response spectrum for trial values of the fitted parameters."""

    def __init__(self, base: ModelParameters, recording: Recording, excitation: Excitation,
                 spectrum: Spectrum, names: Sequence[str]):
        try:
            self.base = base.replace(excitation_amplitude=excitation.amplitude,
                                     excitation_rise_rate=excitation.rise_rate,
                                     excitation_frequency=float(excitation.knot_omegas[0]),
                                     upper_clearance=recording.upper_clearance,
                                     lower_clearance=recording.lower_clearance)
        except ParameterError as error:
            raise CalibrationError(f'the recorded excitation or clearances: {error}') from None
        self.names = tuple(names)
        self.recording = recording
        self.excitation = excitation
        self.profile = excitation.profile()
        self.spectrum = spectrum
        # The model's baseplate moves as recorded whatever the fitted values (the excitation
        # is measured, never fitted): its transform is taken once.
        self._baseplate_transform = None
        self.runs = 0
        self.last_impacts = 0
        self.start = np.array([getattr(self.base, n) for n in self.names])
        for name, value in zip(self.names, self.start):
            if not value > 0:
                raise CalibrationError(
                    f'{name} is {value:g} in the base parameters; the fit works on a log scale '
                    f'and needs a positive start (--{name.replace("_", "-")} VALUE)')

    def parameters(self, log_change: np.ndarray) -> ModelParameters:
        """Return the model with the fitted parameters at start * exp(log_change)."""
        values = self.start * np.exp(log_change)
        return self.base.replace(**{n: float(v) for n, v in zip(self.names, values)})

    def run(self, params: ModelParameters) -> tuple:
        """Run the model from rest; return Y and y_z [m] at the recorded stamps."""
        simulation = Simulation(params, rtol=FIT_RTOL, atol=FIT_ATOL)
        simulation.set_excitation_profile(*self.profile)
        self.runs += 1
        t = self.recording.t
        trajectory = simulation.advance(float(t[-1]), t)
        self.last_impacts = int(trajectory.onset_times.size)
        return trajectory.state[:, 0], trajectory.baseplate[:, 0]

    def spectrum_of(self, params: ModelParameters) -> np.ndarray:
        """Return the model's H for the parameters."""
        casing, baseplate = self.run(params)
        t = self.recording.t
        if self._baseplate_transform is None:
            self._baseplate_transform = self.spectrum.transform(t, baseplate)
        return self.spectrum.transform(t, casing) / self._baseplate_transform

    def ratios(self, log_change: np.ndarray) -> np.ndarray:
        """Return the model's H for the fitted parameters at start * exp(log_change)."""
        return self.spectrum_of(self.parameters(log_change))


def noise_weights(spectrum: Spectrum, t: np.ndarray, excitation: Excitation,
                  recorded: np.ndarray) -> np.ndarray:
    """Weights that make the residuals of H equally noisy in every bin (mean 1).

    Noise n_Y, n_X of equal level in the casing's and the baseplate's spectra puts an error
    (n_Y - H n_X) / X into H: its size is proportional to sqrt(1 + |H|^2) / |X|.
    """
    excited = np.abs(spectrum.transform(t, excitation.displacement(t)))
    weights = excited / np.sqrt(1.0 + np.abs(recorded) ** 2)
    return weights / np.mean(weights)


def expected_variance(spectrum: Spectrum, recording: Recording, recorded: np.ndarray,
                      weights: np.ndarray, noise: SensorNoise) -> np.ndarray:
    """Return, per bin, the variance white sensor noise alone gives each part of the residual.

    The transform of white noise of rms s at the recorded stamps has E|n|^2 = P s^2 at every
    bin (P = Spectrum.noise_power: the grid's length N without gaps), so the error
    (n_Y - H n_X) / X of H has the variance P (s_Y^2 + |H|^2 s_X^2) / |X|^2, half of it in
    each part.
    """
    baseplate = np.abs(spectrum.transform(recording.t, recording.baseplate))
    count = spectrum.noise_power(recording.t)
    return (0.5 * count * weights ** 2 * (noise.casing ** 2
                                          + np.abs(recorded) ** 2 * noise.baseplate ** 2)
            / baseplate ** 2)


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


def _residuals(model_ratios, recorded_ratios, weights):
    difference = (model_ratios - recorded_ratios) * weights
    return np.concatenate((difference.real, difference.imag))


def _intervals(jacobian, residuals, estimate, names, free):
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
    sees_blind = np.any(np.abs(vt[blind]) > 1e-6, axis=0)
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
        correlation[np.ix_(columns, columns)] = covariance / np.outer(scale, scale)
    return fitted, correlation


class _CannotReach(Exception):
    """Raised inside a fit whose residuals fall too slowly to reach the level it may stop at."""


def _least_squares(residuals, start, evaluations, give_up_above=math.inf):
    """Fit (least_squares on the log parameters, within the search bounds).

    A fit whose rms residual lies above give_up_above and fell, over the last
    GIVE_UP_WINDOW iterations' runs, by less than GIVE_UP_FALL of itself, and too slowly to
    come down to give_up_above before the evaluations are spent (each may come with a
    Jacobian), stops there, at its best point, with the Jacobian there and status 0: the
    verdict that the model misses the record by more than that cannot change, and the runs
    of a model that does not explain the record only crawl.
    """
    runs_per_iteration = len(start) + 1
    window = GIVE_UP_WINDOW * runs_per_iteration
    budget = evaluations * runs_per_iteration
    best = {'sum': math.inf}
    history = []

    def tracked(log_change):
        values = residuals(log_change)
        total = float(values @ values)
        if total < best['sum']:
            best.update(sum=total, x=np.array(log_change, float), fun=values)
        history.append(math.sqrt(best['sum'] / values.size))
        if len(history) > window and history[-1] > give_up_above:
            fall = history[-1 - window] - history[-1]
            if (fall < GIVE_UP_FALL * history[-1]
                    and fall / window * (budget - len(history)) < history[-1] - give_up_above):
                raise _CannotReach
        return values

    try:
        return optimize.least_squares(
            tracked, start, jac='2-point', diff_step=DIFF_STEP,
            bounds=(-LOG_BOUND, LOG_BOUND), x_scale=1.0, xtol=1e-10, ftol=1e-12, gtol=1e-12,
            max_nfev=evaluations)
    except _CannotReach:
        x, values = best['x'], best['fun']
        # The forward differences of '2-point', stepping inwards at a bound.
        steps = DIFF_STEP * np.maximum(1.0, np.abs(x)) * np.where(x >= 0, 1.0, -1.0)
        steps = np.where(np.abs(x + steps) > LOG_BOUND, -steps, steps)
        jacobian = np.column_stack([(residuals(x + step * unit) - values) / step
                                    for step, unit in zip(steps, np.eye(x.size))])
        return optimize.OptimizeResult(
            x=x, fun=values, jac=jacobian, status=0, nfev=len(history),
            message=f'the rms residual {history[-1]:.3g} fell by only '
                    f'{history[-1 - window] - history[-1]:.2g} in the last {window} runs, too '
                    f'slowly to reach the limit of the verdict, {give_up_above:.3g}, before '
                    f'the {evaluations} evaluations are spent')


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


def _structure_reference(name, params):
    """Return a value of the parameter's own scale, to step from when it is 0 in the model."""
    if name == 'coupling_damping':  # the tuned body's critical damping
        return 2 * math.sqrt(params.coupling_stiffness * params.impact_mass)
    if name == 'contact_damping':
        return 2 * math.sqrt(params.contact_stiffness * params.impact_mass)
    return PARAMETER_SPECS[name].maximum * 1e-6


def model_structure_tests(fit_model, residual_of, names, log_estimate, residuals, jacobian,
                          free, noise_rms):
    """Test whether freeing each of STRUCTURE_CANDIDATES not fitted lowers the residuals.

    First the score test, linearised at the optimum: the candidate's column of the Jacobian,
    less its projection on the fitted ones, gives the drop in the sum of squares one
    Gauss-Newton step would make (one run per candidate). A column the record does not see
    (no impacts: no contact parameter acts) ends the test there. Where the step is
    significant by the F test, the parameter is freed and the whole fit repeated from the
    optimum plus that step, and the F test of the drop it makes is the answer. The drop is
    measured against the residuals' variance, or that of the noise (noise_rms, with the
    NUMERICAL_FLOOR) where it is larger: below the noise no drop means anything.
    """
    fitted = fit_model.parameters(log_estimate)
    sum_squares = float(residuals @ residuals)
    m = residuals.size
    dof = m - len(names) - 1
    basis, _ = np.linalg.qr(jacobian[:, free]) if np.any(free) else (np.zeros((m, 0)), None)
    tests = []
    for name in STRUCTURE_CANDIDATES:
        if name in names:
            continue
        value = getattr(fitted, name)
        step = STRUCTURE_STEP * (value if value > 0 else _structure_reference(name, fitted))
        try:
            column = (residual_of(fitted.replace(**{name: value + step})) - residuals) / step
        except ParameterError:
            continue
        column -= basis @ (basis.T @ column)
        power = float(column @ column)
        if power == 0 or (np.max(np.abs(column * step))
                          < STRUCTURE_UNSEEN * math.sqrt(sum_squares / m)):
            tests.append(StructureTest(name, False, math.nan, math.nan, 1.0))
            continue
        change = -float(column @ residuals) / power
        drop = float(column @ residuals) ** 2 / power
        start = value + change
        f_linear = drop / max((sum_squares - drop) / dof, noise_rms ** 2, 1e-300)
        if not (start > 0 and stats.f.sf(f_linear, 1, dof) < SIGNIFICANCE):
            tests.append(StructureTest(name, True, math.nan, math.nan,
                                       float(stats.f.sf(f_linear, 1, dof)) if start > 0
                                       else 1.0))
            continue
        wider = ModelResponse(fitted.replace(**{name: start}), fit_model.recording,
                              fit_model.excitation, fit_model.spectrum, names + (name,))
        fit = _least_squares(lambda x: residual_of(wider.parameters(x)),
                             np.zeros(len(names) + 1),
                             STRUCTURE_EVALUATIONS_PER_PARAMETER * (len(names) + 1),
                             LACK_OF_FIT_RATIO * noise_rms)
        fit_model.runs += wider.runs
        free_sum = float(fit.fun @ fit.fun)
        f_value = max(sum_squares - free_sum, 0.0) / max(free_sum / dof, noise_rms ** 2,
                                                         1e-300)
        tests.append(StructureTest(name, True, math.sqrt(free_sum / m),
                                   float(wider.start[-1] * math.exp(fit.x[-1])),
                                   float(stats.f.sf(f_value, 1, dof))))
    return tests


def calibrate(recording: Recording, base: ModelParameters,
              names: Sequence[str] = DEFAULT_FITTED,
              progress: Optional[Callable[[str], None]] = None,
              noise: Optional[SensorNoise] = None, structure: bool = True) -> Calibration:
    """Fit the named parameters of base to the recording, and judge the fit (see the module).

    noise: the sensors' noise; None: estimated from the record. structure: run the model
    structure tests (model_structure_tests).
    """
    names = check_fitted_names(names)
    started = time.perf_counter()
    if noise is None:
        noise = record_noise(recording)
    excitation = excitation_from_baseplate(recording.t, recording.baseplate)
    spectrum = response_spectrum(recording, excitation)
    if spectrum.bins.size < 2 * len(names):
        raise CalibrationError(f'only {spectrum.bins.size} frequencies with excitation; '
                               f'{len(names)} parameters need at least {2 * len(names)}')
    recorded = spectrum.ratios(recording.t, recording.casing, recording.baseplate)
    if not np.all(np.isfinite(recorded)) or np.any(recorded == 0):
        raise CalibrationError('the casing does not respond at some excited frequency: the '
                               'response ratio is undefined')
    model = ModelResponse(base, recording, excitation, spectrum, names)
    weights = noise_weights(spectrum, recording.t, excitation, recorded)
    failed = np.full(2 * spectrum.bins.size, 1e3)  # far from any fit: the step shrinks

    def residual_of(params):
        try:
            return _residuals(model.spectrum_of(params), recorded, weights)
        except (SimulationDiverged, IntegrationFailed):
            return failed

    def residuals(log_change):
        values = residual_of(model.parameters(log_change))
        if progress is not None:
            progress(f'run {model.runs}: rms residual {np.sqrt(np.mean(values ** 2)):.3g}')
        return values

    notes = []
    gaps = find_gaps(recording.t)
    if gaps.count:
        notes.append(f'{100 * gaps.share(recording.t.size):.1f} % of the states are missing '
                     f'({gaps.describe()}): fitted to the {recording.t.size} states held; the '
                     'excitation is read between the gaps, never across one, and the noise '
                     'the verdict expects is that of the states held')
    initial = residuals(np.zeros(len(names)))
    start = np.zeros(len(names))
    if 'casing_mass' in names and 'suspension_stiffness' not in names:
        guess = modal_start_from_stiffness(spectrum, recorded, model.base)
    else:
        guess = modal_start(spectrum, recorded, model.base.suspended_mass)
    if guess and set(guess) <= set(names):
        candidate = np.array([math.log(guess[n] / s) if n in guess else 0.0
                              for n, s in zip(names, model.start)])
        candidate = np.clip(candidate, -0.9 * LOG_BOUND, 0.9 * LOG_BOUND)
        if np.mean(residuals(candidate) ** 2) < np.mean(initial ** 2):
            start = candidate
            notes.append('started from the peaks and the notch of the recorded spectrum')
    # The verdict's limit on the residuals is known before the fit: a fit that cannot come
    # down to it stops (_least_squares).
    variance = expected_variance(spectrum, recording, recorded, weights, noise)
    limit = LACK_OF_FIT_RATIO * expected_rms(np.concatenate((variance, variance)), len(names))
    evaluations = MAX_EVALUATIONS_PER_PARAMETER * len(names)
    fit = _least_squares(residuals, start, evaluations, limit)
    estimate = model.start * np.exp(fit.x)
    at_bound = np.abs(fit.x) >= LOG_BOUND * (1 - 1e-6)
    fitted, correlation = _intervals(fit.jac, fit.fun, estimate, names, ~at_bound)
    fitted_model = model.parameters(fit.x)
    model.run(fitted_model)  # the impacts of the fitted run
    impacts = model.last_impacts
    if fit.status <= 0:
        notes.append(f'the optimiser stopped without converging: {fit.message}')
    for name in np.array(names)[at_bound]:
        notes.append(f'{name} stopped at the search bound (a factor {math.exp(LOG_BOUND):g} '
                     'from its start): it has no interval; start closer (--params)')
    for p in fitted:
        if p.status == NOT_IDENTIFIABLE:
            notes.append(f'{p.name} is not identifiable from this record: it has no interval')
    rms = float(np.sqrt(np.mean(fit.fun ** 2)))

    # The verdict: the residuals against the noise, their whiteness, held-out bins.
    ratio, expected = noise_ratio(fit.fun, np.concatenate((variance, variance)), len(names))
    reasons = []
    if ratio > LACK_OF_FIT_RATIO:
        reasons.append(f'the rms residual {rms:.3g} is {ratio:.3g} times what the sensor noise '
                       f'({noise.text()}) leaves, {expected:.3g}')
    whiteness = whiteness_p_value(fit.fun, variance)
    if whiteness < SIGNIFICANCE and rms > NUMERICAL_FLOOR:
        reasons.append(f'the residuals are not white over frequency (Ljung-Box p = '
                       f'{whiteness:.2g}): the model misses a shape of the spectrum')
    held_out = held_out_bins(spectrum.frequency)
    train = np.concatenate((~held_out, ~held_out))
    tested = residuals(validation_step(fit.jac, fit.fun, train, fit.x))[~train]
    held_out_ratio, _ = noise_ratio(tested, np.concatenate((variance, variance))[~train], 0)
    if held_out_ratio > LACK_OF_FIT_RATIO:
        reasons.append(f'fitted without one band in {HELD_OUT_EVERY}, the model misses the '
                       f'held-out bands by {held_out_ratio:.3g} times the noise')
    bound_names = [str(name) for name in np.array(names)[at_bound]]
    if bound_names:
        reasons.append(f'{", ".join(bound_names)} stopped at the search bound: the others '
                       'adjusted to where it stopped (start closer: '
                       + ' '.join(f'--{n.replace("_", "-")} VALUE' for n in bound_names) + ')')
    tests = []
    if structure and not bound_names:  # first a fit that reaches its optimum
        tests = model_structure_tests(model, residual_of, names, fit.x, fit.fun, fit.jac,
                                      ~at_bound, expected)
    better = [test for test in tests if test.significant]
    for test in sorted(better, key=lambda test: test.rms_free)[:1]:
        wider = ','.join(names + (test.name,))
        reasons.append(
            f'freeing {test.name} ({PARAMETER_SPECS[test.name].symbol}), taken as known, '
            f'lowers the rms residual from {rms:.3g} to {test.rms_free:.3g} (F test p = '
            f'{test.p_value:.2g}): fit it too, --fit {wider} '
            f'--{test.name.replace("_", "-")} {test.value:.4g}')
    explains = not reasons
    if explains and rms < NUMERICAL_FLOOR:
        reasons.append(f'the residuals (rms {rms:.2g}) are far below any sensor noise: the '
                       'record looks noise-free (a twin record?), and the intervals would '
                       'measure only the integration error (docs/calibration.md: noise-free '
                       'records; --add-sensor-noise adds the noise of a sensor)')
    verdict = Verdict(explains, not reasons, noise, expected, ratio, whiteness,
                      held_out_ratio, tuple(tests), tuple(reasons))
    if not verdict.intervals_valid:
        fitted = [FittedParameter(p.name, p.value, math.nan, math.nan, p.relative_error,
                                  p.status or NOT_VALID) for p in fitted]
    notes.append(scale_note(names, fitted_model))
    if impacts:
        notes.append(f'the fitted run has {impacts} impacts: with impacts the '
                     'response depends sharply on the parameters; record with the stops wide '
                     'open for a cleaner fit')
    return Calibration(
        parameters=fitted, fitted_model=fitted_model, excitation=excitation,
        rms_residual=rms,
        initial_rms_residual=float(np.sqrt(np.mean(initial ** 2))),
        residual_count=int(fit.fun.size), simulations=model.runs,
        wall_time=time.perf_counter() - started, impacts=impacts,
        correlation=correlation,
        frequency_range=(float(spectrum.frequency.min()), float(spectrum.frequency.max())),
        jacobian=fit.jac, residuals=fit.fun, verdict=verdict, frequency=spectrum.frequency,
        noise_variance=variance, notes=notes)


SCALED = ('casing_mass', 'rotor_mass', 'impact_mass', 'rotor_inertia', 'suspension_stiffness',
          'suspension_damping', 'coupling_stiffness', 'coupling_damping', 'motor_torque',
          'motor_slope', 'contact_stiffness', 'contact_damping')


ANCHORS = ('suspension_stiffness', 'coupling_stiffness', 'impact_mass', 'suspension_damping',
           'rotor_mass')  # which known value fixes the scale when a mass is fitted, by rank


def scale_note(names: Sequence[str], params: ModelParameters) -> str:
    """Say which known values fix the scale of the fitted ones (see the module's 'scale')."""
    fitted = [n for n in names if n in SCALED]
    if not fitted:
        return 'no fitted value scales with the masses'
    if 'casing_mass' not in names and 'rotor_mass' not in names:
        anchor = f'm + m_R = {params.suspended_mass:.6g} kg'
    else:
        known = [n for n in ANCHORS if n not in names and getattr(params, n) > 0]
        if not known:
            return ('scale: every value that could fix the scale of masses, stiffnesses and '
                    'dampings is fitted: the record cannot tell them (not identifiable)')
        anchor = (f'{PARAMETER_SPECS[known[0]].symbol} = {getattr(params, known[0]):.6g} '
                  f'{PARAMETER_SPECS[known[0]].unit}')
    return (f'scale: displacements fix only the ratios of masses, stiffnesses and dampings; '
            f'the scale is that of the values taken as known, {anchor}: every fitted '
            f'{", ".join(PARAMETER_SPECS[n].symbol for n in fitted)} is proportional to it, '
            'and an error in it is in no interval (measured another value, e.g. a static '
            'k_1? fit casing_mass in its place with that value given: docs/calibration.md)')


# --- the result as a parameters file and a table -------------------------------------------

def yaml_number(value: float, digits: Optional[int] = None) -> str:
    """Write a float as YAML that ROS and PyYAML both read as a double (1.5e+06, not 1.5e6).

    digits: significant digits; None: as many as it takes to read back the same float.
    """
    text = repr(float(value)) if digits is None else f'{float(value):.{digits}g}'
    mantissa, _, exponent = text.partition('e')
    if '.' not in mantissa:
        mantissa += '.0'
    if not exponent:
        return mantissa
    return f'{mantissa}e{exponent if exponent[0] in "+-" else "+" + exponent}'


def _yaml_value(value) -> str:
    if isinstance(value, str):
        try:
            return yaml_number(float(value))  # PyYAML leaves 1.5e6 a string; ROS does not
        except ValueError:
            return json.dumps(value)
    if isinstance(value, float):
        return yaml_number(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_yaml_value(v) for v in value) + ']'
    return json.dumps(value)


def _comment_lines(text: str) -> list:
    """Return text as YAML comment lines of at most 100 characters."""
    return ['# ' + line for line in textwrap.wrap(text, 98, break_on_hyphens=False)]


def interval_text(parameter: FittedParameter) -> str:
    """Return the parameter's interval as '[low, high]', or its status if it has none."""
    if parameter.has_interval:
        return f'[{parameter.low:.6g}, {parameter.high:.6g}]'
    return parameter.status


def parameters_file_text(values: dict, result: Calibration, bag: str, base: str,
                         notes: Sequence[str] = ()) -> str:
    """Return the simulator's parameters (values, flat) with the fitted ones as a ROS file.

    The layout of config/params.yaml: one '/**' section; the verdict and every note (notes:
    those of reading the record, then the fit's own) head it as comments, and each fitted
    line carries its interval, or why it has none, as a comment.
    """
    fitted = result.by_name()
    lines = [*_comment_lines(f'Fitted by `analyze calibrate` to {bag}: '
                             f'{", ".join(p.symbol for p in result.parameters)}; every other '
                             f'value as in {base}.'),
             *_comment_lines(f'Simultaneous {100 * CONFIDENCE:g} % intervals in the comments; '
                             f'rms residual {result.rms_residual:.3g}, '
                             f'{result.frequency_range[0]:.1f}-'
                             f'{result.frequency_range[1]:.1f} rad/s (docs/calibration.md).'),
             *_comment_lines(result.verdict.text())]
    for note in [*notes, *result.notes]:
        lines += _comment_lines('note: ' + note)
    lines += ['/**:', '  ros__parameters:']
    merged = dict(values)
    merged.update({name: p.value for name, p in fitted.items()})
    for name, value in merged.items():
        line = f'    {name}: '
        if name in fitted:
            parameter = fitted[name]
            line += (f'{yaml_number(value, 7)}  # {parameter.symbol} [{parameter.unit}], '
                     f'fitted: {interval_text(parameter)}')
        else:
            line += _yaml_value(value)
        lines.append(line)
    return '\n'.join(lines) + '\n'


def result_table(result: Calibration) -> str:
    """Return the fitted parameters as a text table: parameter, value, interval, unit."""
    rows = [('parameter', 'fitted', f'{100 * CONFIDENCE:g} % interval (all together)', 'unit')]
    for p in result.parameters:
        rows.append((f'{p.symbol} ({p.name})', f'{p.value:.6g}', interval_text(p), p.unit))
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    return '\n'.join('  '.join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip()
                     for row in rows)
