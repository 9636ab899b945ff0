"""Calibration's input: the recorded casing and baseplate states, and their sensors' noise.

SI units: s, m.
"""

from dataclasses import dataclass
import math
from typing import Optional

import numpy as np

from rotor_impact_sim.studies.recorded_runs import find_gaps

MIN_DURATION = 5.0  # s of recorded casing and baseplate states
MIN_START = 1.0  # s: the record must begin this close to the run's start (the model's rest)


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
    from rotor_impact_sim.bag import BagReader, read_joint_states
    from rotor_impact_sim.interface.codec import CdrError, decode_float64_multi_array
    from rotor_impact_sim.interface.topics import CLEARANCE_STATE, STATE_TOPICS
    from rotor_impact_sim.studies.recorded_runs import choose_run, namespace_hint, split_runs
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
