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

The attribution takes about half a second. With `defer_attribution` the sample that makes it
due only leaves an AttributionJob in `pending_attribution`: copies of what it needs, so that
a caller can run it in another thread while samples go on being fed, and hand the result to
`take_attribution`. The job's answer is the same as the one computed at once.
"""

from collections import deque
from dataclasses import dataclass, field
import math
from typing import Optional, Tuple

import numpy as np

from . import observer as ob
from .attribution import attribute, Attribution, CANDIDATES
from .detector import DetectorSettings
from ..core import integrator as integ
from ..core.model import I_C1, I_C2
from ..core.parameters import ModelParameters
from ..core.simulation import DEFAULT_ATOL, DEFAULT_MAX_STEP, DEFAULT_RTOL

OK = 'OK'
WARN = 'WARN'
SETTLING = 'settling'  # following, but not yet long enough for the detector to be armed


@dataclass(frozen=True)
class ShadowSettings:
    """How the shadow follows and judges. SI units.

    reorder_window [s]: how long a sample waits for earlier-stamped ones that arrive after it;
    settle_time [s]: following time before the detector is armed; attribution_delay [s]: samples
    collected after an alarm before the attribution runs; attribution_lead [excitation
    periods]: how long before the estimated change time the refitted window starts (below);
    history [s]: measurements kept for it (the longest attribution window); checkpoint_period
    [s]: how often the observer's state is kept, to replay from; rtol, atol, max_step: the
    integrator's, as the simulator's.

    Why a lead: the CUSUM's last zero lags the true onset by up to the first event that shows
    the change (a stop is hit about once per excitation period), and a window that starts after
    the onset starts from an impact-body state estimated with the old model. The body is not
    measured and barely corrected, so that error stays through the window and no candidate
    explains it (a worn stop was then taken for a heavier body). Starting a little early costs
    only that fraction of a period fitted with the new value.
    """

    design: ob.ObserverDesign = field(default_factory=ob.ObserverDesign)
    detector: DetectorSettings = field(default_factory=DetectorSettings)
    reorder_window: float = 5e-3
    settle_time: float = 10.0
    attribution_delay: float = 2.0
    attribution_lead: float = 0.5
    history: float = 20.0
    checkpoint_period: float = 0.5
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    max_step: float = DEFAULT_MAX_STEP

    def __post_init__(self):
        for name in ('reorder_window', 'settle_time', 'attribution_delay', 'attribution_lead'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be a number >= 0, got {value!r}')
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


class Shadow:
    """The model run beside a machine from its measurements (module docstring)."""

    def __init__(self, params: ModelParameters, settings: ShadowSettings = ShadowSettings(),
                 defer_attribution: bool = False):
        self.settings = settings
        self.defer_attribution = defer_attribution
        self.pending_attribution = None  # an AttributionJob, when deferred
        self._run = 0  # counts rebases: a job of an earlier run is not taken
        self.threshold = settings.detector.threshold()
        period = settings.design.sample_period
        kept = int(math.ceil(settings.history / period)) * 2
        # Room for the samples of twice the reorder window at the nominal rate, and one more
        # (observer.follow takes the earliest at once when it is full), then the history.
        self._waiting_rows = int(math.ceil(2.0 * settings.reorder_window / period)) + 9
        self._rows = np.full((self._waiting_rows + kept, ob.N_MEASUREMENT), np.nan)
        self._history = self._rows[self._waiting_rows:]
        self.packed = np.zeros(ob.N_PACKED)
        for name, view in ob.packed_views(self.packed).items():
            setattr(self, name, view)
        self.rebase(params)

    # --- the model ---------------------------------------------------------------------
    def rebase(self, params: ModelParameters, t: Optional[float] = None):
        """Follow with a new model from now on (stamp t, default the last one): alarm cleared."""
        if not isinstance(params, ModelParameters):
            raise TypeError(f'expected ModelParameters, got {type(params).__name__}')
        settings = self.settings
        started = hasattr(self, 'params')
        reported = (self.p[I_C1], self.p[I_C2]) if started else None
        if started and t is None:
            t = self.t
        self.params = params
        self.packed[:] = 0.0
        gain, innovation_std = ob.design_gain(params, settings.design)
        self.gain[:] = gain
        weight, offset = settings.detector.coefficients()
        options = self.options
        options[ob.O_RTOL] = settings.rtol
        options[ob.O_ATOL] = settings.atol
        options[ob.O_MAX_STEP] = settings.max_step
        options[ob.O_INNOVATION_STD] = innovation_std
        options[ob.O_CUSUM_WEIGHT] = weight
        options[ob.O_CUSUM_OFFSET] = offset
        options[ob.O_BASEPLATE_ACCELERATION_NOISE] = (
            settings.design.baseplate_acceleration_noise ** 2)
        options[ob.O_FREQUENCY_NOISE] = settings.design.frequency_noise ** 2
        options[ob.O_BASEPLATE_POSITION_NOISE] = settings.design.sensor_noise
        options[ob.O_BASEPLATE_VELOCITY_NOISE] = settings.design.baseplate_velocity_noise
        options[ob.O_REORDER_WINDOW] = settings.reorder_window
        options[ob.O_SETTLE_TIME] = settings.settle_time
        options[ob.O_CHECKPOINT_PERIOD] = settings.checkpoint_period
        options[ob.O_THRESHOLD] = self.threshold
        options[ob.O_ATTRIBUTION_DELAY] = settings.attribution_delay
        options[ob.O_WAITING_ROWS] = self._waiting_rows
        self.p[:] = params.to_array()
        if reported is not None:
            self.p[I_C1], self.p[I_C2] = reported
        self.x[4] = -0.5 * math.pi
        self.tstate[integ.T_TIME] = -math.inf if t is None else t
        omega = max(params.excitation_frequency, ob.SLOWEST_TRACKED_FREQUENCY)
        self.profile_omega[0] = omega
        # The first guess of the ground motion: at rest, at the model's frequency, with a
        # wide uncertainty that the first samples overrule.
        self.tracker[:] = (0.0, 0.0, omega)
        self.tracker_covariance[:] = np.diag([1e-2, 1.0, (0.5 * omega) ** 2])
        state = self.shadow_state
        for index in (ob.S_INNOVATION, ob.S_NORMALISED, ob.S_STARTED, ob.S_DETECTION,
                      ob.S_CHANGE):
            state[index] = math.nan
        state[ob.S_NEWEST] = -math.inf
        state[ob.S_CHECKPOINT] = -math.inf
        self._attribution = None
        self.pending_attribution = None
        self._run += 1
        self._checkpoints = deque()
        self._rows[:] = np.nan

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
        y_z, dy_z = _NOT_RECEIVED if baseplate is None else baseplate
        phi, dphi = _NOT_RECEIVED if rotor is None else rotor
        asked = _follow(self.packed, self._rows, t, y_z, dy_z, phi, dphi,
                        math.nan if casing is None else casing)
        if not asked:
            return True
        if asked == ob.REJECTED:
            return False
        while asked:
            self._answer(asked)
            asked = _follow(self.packed, self._rows, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)
        return True

    def _answer(self, asked):
        """Do what observer.follow asked for (rare: checkpoints, a restart, the attribution)."""
        t = self.t
        if asked & ob.RESTARTED:
            self._checkpoints.clear()
        if asked & ob.ASK_CHECKPOINT:
            self._checkpoints.append((t, self.packed.copy()))
            while self._checkpoints[0][0] < t - self.settings.history:
                self._checkpoints.popleft()
        if asked & ob.ASK_ATTRIBUTION:
            job = self.attribution_job(self.status().change_time, t)
            if self.defer_attribution:
                self.pending_attribution = job
            else:
                self._attribution = job.run()

    def take_attribution(self, job: 'AttributionJob', attribution: Attribution) -> bool:
        """Take a deferred job's result; False (left out) if the shadow began again since."""
        if job.run_number != self._run:
            return False
        self._attribution = attribution
        return True

    @property
    def stale(self) -> int:
        """Return the count of samples left out: stamp not after the last one taken."""
        return int(self.shadow_state[ob.S_STALE])

    @property
    def restarts(self) -> int:
        """Return how many times the observer began again after a failed integration."""
        return int(self.shadow_state[ob.S_RESTARTS])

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
        state = self.shadow_state
        started = float(state[ob.S_STARTED])
        detection = _stamp_or_none(state[ob.S_DETECTION])
        if detection is not None:
            level = WARN
        elif math.isnan(started) or self.t - started < self.settings.settle_time:
            level = SETTLING
        else:
            level = OK
        return ShadowStatus(level, self.statistic, self.threshold, detection,
                            _stamp_or_none(state[ob.S_CHANGE]), self._attribution)

    # --- attribution -------------------------------------------------------------------
    def kept_rows(self, start: float, end: float) -> np.ndarray:
        """Return the kept samples with stamps in (start, end], in order."""
        kept = int(self.shadow_state[ob.S_KEPT])
        capacity = self._history.shape[0]
        order = np.arange(kept - min(kept, capacity), kept) % capacity
        rows = self._history[order]
        times = rows[:, ob.M_TIME]
        return rows[(times > start) & (times <= end)]

    def attribute(self, start: float, end: float) -> Attribution:
        """Name the parameter that best explains the innovations over stamps (start, end].

        The window is widened to begin attribution_lead excitation periods (at the tracked
        frequency) before start (ShadowSettings).
        """
        return self.attribution_job(start, end).run()

    def attribution_job(self, start: float, end: float) -> 'AttributionJob':
        """Return the attribution over stamps (start, end] as a job (copies) to run later."""
        omega = max(float(self.tracker[2]), ob.SLOWEST_TRACKED_FREQUENCY)
        start -= self.settings.attribution_lead * 2.0 * math.pi / omega
        earlier = [(t, snap) for t, snap in self._checkpoints if t <= start]
        if not earlier:
            if not self._checkpoints:
                raise ValueError('no state kept to replay from')
            earlier = [self._checkpoints[0]]
            start = earlier[0][0]
        origin, snapshot = earlier[-1]
        return AttributionJob(snapshot.copy(), self.kept_rows(origin, start),
                              self.kept_rows(start, end), self._run)


@dataclass(frozen=True)
class AttributionJob:
    """An attribution to run: the state to replay from and the samples, all copies.

    snapshot: the packed observer at a checkpoint; lead: the samples from it to the window's
    start; window: the samples refitted; run_number: the shadow's run it belongs to.
    """

    snapshot: np.ndarray
    lead: np.ndarray
    window: np.ndarray
    run_number: int

    def run(self) -> Attribution:
        """Replay the lead, then refit the window for each candidate (attribution)."""
        replay = self.snapshot.copy()
        ob.observer_run(self.lead, replay, np.empty(self.lead.shape[0]))
        window_start = replay.copy()
        window = self.window
        innovations = np.empty(window.shape[0])

        def residual(index, value):
            replay[:] = window_start
            replay[ob.P_PARAMETERS + index] = value
            status = ob.observer_run(window, replay, innovations)
            if status != integ.DONE:
                return math.inf
            finite = innovations[np.isfinite(innovations)]
            return float(np.dot(finite, finite)) if finite.size else math.inf

        return attribute(residual, window_start[ob.P_PARAMETERS:ob.P_PROFILE_T], CANDIDATES)


def _stamp_or_none(value) -> Optional[float]:
    return None if math.isnan(value) else float(value)


_NOT_RECEIVED = (math.nan, math.nan)
_follow = ob.follow  # bound once: feed runs every sample
