"""The Shadow: the twin following a machine's measurements, fed one sample at a time.

    shadow = Shadow(params)                       # the model the machine should behave like
    shadow.set_clearances(c_1, c_2)               # as the machine's clearance/state reports [m]
    shadow.feed(t, baseplate=(y_z, dy_z), rotor=(phi, dphi), casing=y)   # each sample's stamp
    shadow.prediction                             # [Y, dY, Y_t, dY_t, Phi, dPhi] at that stamp
    shadow.innovation                             # measured - predicted casing displacement [m]
    shadow.status()                               # OK / WARN, statistic, threshold, what drifted

Samples are taken in the order of their stamps: each waits until one stamped `reorder_window`
later has arrived (so latencies that differ by up to that much lose nothing, at the price of
that delay); one whose stamp does not lie after the last one taken (later than that, or
repeated) is counted in `stale` and left out, and a value
not received is None (the observer predicts over the gap). Stamps are the machine's time [s];
nothing here reads a clock. The machine's parameters are never read: the shadow has only its
model (params), the measurements and the clearances the machine reports.

The alarm is latched: once the CUSUM passes its threshold (after `settle_time` of following,
while the observer converges from its first guess) the status is WARN with the detection time
and the estimated change time; `attribution_delay` of samples later the attribution names the
parameter most likely to have changed. `rebase(params)` starts again with a new model (for
instance one recalibrated on the recent window).
"""

from collections import deque
from dataclasses import dataclass, field
import heapq
import math
from typing import Optional, Tuple

import numpy as np

from . import observer as ob
from .attribution import attribute, Attribution, CANDIDATES
from .detector import DetectorSettings
from ..core import integrator as integ
from ..core.model import constant_profile, I_C1, I_C2
from ..core.parameters import ModelParameters
from ..core.simulation import DEFAULT_ATOL, DEFAULT_MAX_STEP, DEFAULT_RTOL

OK = 'OK'
WARN = 'WARN'
SETTLING = 'settling'  # following, but not yet long enough for the detector to be armed
MAX_STEPS_PER_SAMPLE = 1_000_000


@dataclass(frozen=True)
class ShadowSettings:
    """How the shadow follows and judges. SI units.

    reorder_window [s]: how long a sample waits for earlier-stamped ones that arrive after it;
    settle_time [s]: following time before the detector is armed; attribution_delay [s]: samples
    collected after an alarm before the attribution runs; history [s]: measurements kept for it
    (the longest attribution window); checkpoint_period [s]: how often the observer's state is
    kept, to replay from; rtol, atol, max_step: the integrator's, as the simulator's.
    """

    design: ob.ObserverDesign = field(default_factory=ob.ObserverDesign)
    detector: DetectorSettings = field(default_factory=DetectorSettings)
    reorder_window: float = 5e-3
    settle_time: float = 10.0
    attribution_delay: float = 2.0
    history: float = 20.0
    checkpoint_period: float = 0.5
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    max_step: float = DEFAULT_MAX_STEP

    def __post_init__(self):
        for name in ('reorder_window', 'settle_time', 'attribution_delay'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be a number >= 0 s, got {value!r}')
        for name in ('history', 'checkpoint_period', 'rtol', 'atol', 'max_step'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be a positive number, got {value!r}')
        if self.history < self.attribution_delay + 2.0 * self.checkpoint_period:
            raise ValueError('history must cover attribution_delay and two checkpoint periods')


@dataclass(frozen=True)
class ShadowStatus:
    """What the shadow says now. level: OK, WARN or SETTLING; times are stamps [s].

    statistic / threshold: the CUSUM and its alarm level; detection_time: the stamp at which it
    passed (None before); change_time: the last stamp before it at which the statistic was 0
    (the change's estimated onset); attribution: the parameter named and its new value (None
    until attribution_delay after the alarm).
    """

    level: str
    statistic: float
    threshold: float
    detection_time: Optional[float]
    change_time: Optional[float]
    attribution: Optional[Attribution]


class _Snapshot:
    """The observer's arrays at one stamp, to replay the measurements after it from."""

    ARRAYS = ('x', 'tstate', 'p', 'profile_t', 'profile_omega', 'profile_theta', 'tracker',
              'tracker_covariance', 'shadow_state')

    def __init__(self, source):
        for name in self.ARRAYS:
            setattr(self, name, getattr(source, name).copy())

    def copy_into(self, target):
        for name in self.ARRAYS:
            getattr(target, name)[...] = getattr(self, name)


class Shadow:
    """The model run beside a machine from its measurements (module docstring)."""

    def __init__(self, params: ModelParameters, settings: ShadowSettings = ShadowSettings()):
        self.settings = settings
        self.threshold = settings.detector.threshold()
        capacity = int(math.ceil(settings.history / settings.design.sample_period)) * 2
        self._rows = np.full((capacity, ob.N_MEASUREMENT), np.nan)
        self._row = np.empty(ob.N_MEASUREMENT)
        self.rebase(params)

    # --- the model ---------------------------------------------------------------------
    def rebase(self, params: ModelParameters, t: Optional[float] = None):
        """Follow with a new model from now on (stamp t, default the last one): alarm cleared."""
        if not isinstance(params, ModelParameters):
            raise TypeError(f'expected ModelParameters, got {type(params).__name__}')
        settings = self.settings
        self.params = params
        self.gain, innovation_std = ob.design_gain(params, settings.design)
        weight, offset = settings.detector.coefficients()
        self.options = np.zeros(ob.N_SETTINGS)
        self.options[ob.O_RTOL] = settings.rtol
        self.options[ob.O_ATOL] = settings.atol
        self.options[ob.O_MAX_STEP] = settings.max_step
        self.options[ob.O_INNOVATION_STD] = innovation_std
        self.options[ob.O_CUSUM_WEIGHT] = weight
        self.options[ob.O_CUSUM_OFFSET] = offset
        self.options[ob.O_BASEPLATE_ACCELERATION_NOISE] = (
            settings.design.baseplate_acceleration_noise ** 2)
        self.options[ob.O_FREQUENCY_NOISE] = settings.design.frequency_noise ** 2
        self.options[ob.O_BASEPLATE_POSITION_NOISE] = settings.design.sensor_noise
        self.options[ob.O_BASEPLATE_VELOCITY_NOISE] = settings.design.baseplate_velocity_noise
        reported = None
        if hasattr(self, 'p'):
            reported = (self.p[I_C1], self.p[I_C2])
            t = self.t if t is None else t
        self.p = params.to_array()
        if reported is not None:
            self.p[I_C1], self.p[I_C2] = reported
        self.x = np.zeros(6)
        self.x[4] = -0.5 * math.pi
        self.tstate = np.zeros(integ.N_TSTATE)
        self.tstate[integ.T_TIME] = -math.inf if t is None else t
        self.profile_t, self.profile_omega, self.profile_theta = (
            a.copy() for a in constant_profile(max(params.excitation_frequency,
                                                   ob.SLOWEST_TRACKED_FREQUENCY)))
        # The first guess of the ground motion: at rest, at the model's frequency, with a
        # wide uncertainty that the first samples overrule.
        self.tracker = np.array([0.0, 0.0, self.profile_omega[0]])
        self.tracker_covariance = np.diag([1e-2, 1.0, (0.5 * self.profile_omega[0]) ** 2])
        self.shadow_state = np.zeros(ob.N_SHADOW_STATE)
        self.shadow_state[ob.S_INNOVATION] = math.nan
        self.shadow_state[ob.S_NORMALISED] = math.nan
        self._started = None
        self._detection_time = None
        self._change_time = None
        self._attribution = None
        self._checkpoints = deque()
        self._rows[:] = np.nan
        self._next_row = 0
        self._waiting = []
        self._newest = -math.inf
        self.stale = 0
        self.restarts = 0

    def set_clearances(self, upper: float, lower: float):
        """Take the clearances c_1, c_2 [m] the machine reports, from the next sample on."""
        for name, value in (('upper clearance', upper), ('lower clearance', lower)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be a positive number of metres, got {value!r}')
        self.p[I_C1] = upper
        self.p[I_C2] = lower
        ob.set_contact_modes(self.x, self.tstate, self.p)

    # --- following ---------------------------------------------------------------------
    def feed(self, t: float, baseplate: Optional[Tuple[float, float]] = None,
             rotor: Optional[Tuple[float, float]] = None,
             casing: Optional[float] = None) -> bool:
        """Take one sample at stamp t [s]; return False if it was stale and left out.

        baseplate: (y_z [m], dy_z [m/s]); rotor: (Phi [rad], dPhi [rad/s]); casing: Y [m].
        The samples stamped up to reorder_window before the newest one are processed now.
        """
        if not math.isfinite(t):
            raise ValueError(f'a sample needs a finite stamp, got {t!r}')
        if t <= self.t:
            self.stale += 1
            return False
        heapq.heappush(self._waiting, (t, baseplate, rotor, casing))
        self._newest = max(self._newest, t)
        while self._waiting and self._waiting[0][0] <= self._newest - self.settings.reorder_window:
            self._take(*heapq.heappop(self._waiting))
        return True

    def _take(self, t, baseplate, rotor, casing):
        row = self._row
        row[ob.M_TIME] = t
        row[ob.M_BASEPLATE_POSITION], row[ob.M_BASEPLATE_VELOCITY] = (
            baseplate if baseplate is not None else (math.nan, math.nan))
        row[ob.M_ROTOR_ANGLE], row[ob.M_ROTOR_SPEED] = (
            rotor if rotor is not None else (math.nan, math.nan))
        row[ob.M_CASING_POSITION] = casing if casing is not None else math.nan
        if self._started is None:
            self._start(row)
            return
        status = ob.observer_tick(row, self.x, self.tstate, self.p, self.profile_t,
                                  self.profile_omega, self.profile_theta, self.tracker,
                                  self.tracker_covariance, self.gain, self.options,
                                  self.shadow_state, MAX_STEPS_PER_SAMPLE)
        if status == ob.STALE:  # a repeated stamp among the waiting samples
            self.stale += 1
            return
        self._rows[self._next_row % self._rows.shape[0]] = row
        self._next_row += 1
        if status != integ.DONE:
            self.restarts += 1
            self._start(row)
            return
        if t - self._checkpoint_time() >= self.settings.checkpoint_period:
            self._checkpoints.append((t, _Snapshot(self)))
            while self._checkpoints[0][0] < t - self.settings.history:
                self._checkpoints.popleft()
        self._judge(t)

    def _checkpoint_time(self):
        return self._checkpoints[-1][0] if self._checkpoints else -math.inf

    def _start(self, row):
        """Begin (or begin again) at a sample: the measured casing, the body beside it."""
        t = row[ob.M_TIME]
        self.tstate[integ.T_TIME] = t
        self.tstate[integ.T_STEP] = 0.0
        casing = row[ob.M_CASING_POSITION]
        self.x[:4] = 0.0
        if math.isfinite(casing):
            self.x[0] = self.x[2] = casing
        if math.isfinite(row[ob.M_ROTOR_ANGLE]) and math.isfinite(row[ob.M_ROTOR_SPEED]):
            self.x[4:] = row[ob.M_ROTOR_ANGLE:ob.M_ROTOR_SPEED + 1]
        for component, column, noise in (
                (0, ob.M_BASEPLATE_POSITION, self.settings.design.sensor_noise),
                (1, ob.M_BASEPLATE_VELOCITY, self.settings.design.baseplate_velocity_noise)):
            if math.isfinite(row[column]):
                ob.tracker_update(self.tracker, self.tracker_covariance, component,
                                  row[column], noise ** 2)
        ob.ground_motion_from_tracker(self.tracker, t, self.p, self.profile_t,
                                      self.profile_omega, self.profile_theta)
        ob.set_contact_modes(self.x, self.tstate, self.p)
        self.shadow_state[ob.S_STATISTIC] = 0.0
        self.shadow_state[ob.S_LAST_ZERO] = t
        self.shadow_state[ob.S_PREDICTED] = self.x[0]
        self._started = t
        self._checkpoints.clear()

    def _judge(self, t):
        if t - self._started < self.settings.settle_time:
            # Not armed: the statistic is held at 0 while the observer converges.
            self.shadow_state[ob.S_STATISTIC] = 0.0
            self.shadow_state[ob.S_LAST_ZERO] = t
            return
        if self._detection_time is None:
            if self.shadow_state[ob.S_STATISTIC] > self.threshold:
                self._detection_time = t
                self._change_time = float(self.shadow_state[ob.S_LAST_ZERO])
        elif (self._attribution is None
              and t - self._detection_time >= self.settings.attribution_delay):
            self._attribution = self.attribute(self._change_time, t)

    # --- what it says ------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Stamp of the last sample taken [s]."""
        return float(self.tstate[integ.T_TIME])

    @property
    def prediction(self) -> np.ndarray:
        """The state [Y, dY, Y_t, dY_t, Phi, dPhi] (SI) after the last sample's correction."""
        return self.x.copy()

    @property
    def predicted_casing(self) -> float:
        """The casing displacement predicted for the last sample, before its correction [m]."""
        return float(self.shadow_state[ob.S_PREDICTED])

    @property
    def innovation(self) -> float:
        """Measured - predicted casing displacement at the last sample [m] (NaN: none)."""
        return float(self.shadow_state[ob.S_INNOVATION])

    @property
    def statistic(self) -> float:
        """Return the drift statistic, the CUSUM, now."""
        return float(self.shadow_state[ob.S_STATISTIC])

    def status(self) -> ShadowStatus:
        """Return what the shadow says now (ShadowStatus)."""
        if self._detection_time is not None:
            level = WARN
        elif self._started is None or self.t - self._started < self.settings.settle_time:
            level = SETTLING
        else:
            level = OK
        return ShadowStatus(level, self.statistic, self.threshold, self._detection_time,
                            self._change_time, self._attribution)

    # --- attribution -------------------------------------------------------------------
    def kept_rows(self, start: float, end: float) -> np.ndarray:
        """Return the kept samples with stamps in (start, end], in order."""
        count = min(self._next_row, self._rows.shape[0])
        first = self._next_row - count
        order = np.arange(first, self._next_row) % self._rows.shape[0]
        rows = self._rows[order]
        times = rows[:, ob.M_TIME]
        return rows[(times > start) & (times <= end)]

    def attribute(self, start: float, end: float) -> Attribution:
        """Name the parameter that best explains the innovations over stamps (start, end]."""
        earlier = [(t, snap) for t, snap in self._checkpoints if t <= start]
        if not earlier:
            if not self._checkpoints:
                raise ValueError('no state kept to replay from')
            earlier = [self._checkpoints[0]]
            start = earlier[0][0]
        origin, snapshot = earlier[-1]
        replay = _Replay(self, snapshot)
        replay.run(self.kept_rows(origin, start))
        window_start = _Snapshot(replay)
        window = self.kept_rows(start, end)
        innovations = np.empty(window.shape[0])

        def residual(index, value):
            window_start.copy_into(replay)
            replay.p[index] = value
            status = replay.run(window, innovations)
            if status != integ.DONE:
                return math.inf
            finite = innovations[np.isfinite(innovations)]
            return float(np.dot(finite, finite)) if finite.size else math.inf

        return attribute(residual, window_start.p, CANDIDATES)


class _Replay:
    """A scratch observer with the shadow's gain and options, to replay kept samples."""

    def __init__(self, shadow, snapshot):
        self.gain = shadow.gain
        self.options = shadow.options
        for name in _Snapshot.ARRAYS:
            setattr(self, name, getattr(snapshot, name).copy())

    def run(self, rows, innovations=None):
        if innovations is None:
            innovations = np.empty(rows.shape[0])
        return ob.observer_run(rows, self.x, self.tstate, self.p, self.profile_t,
                               self.profile_omega, self.profile_theta, self.tracker,
                               self.tracker_covariance, self.gain, self.options,
                               self.shadow_state, MAX_STEPS_PER_SAMPLE, innovations)
