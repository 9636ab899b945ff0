"""The clearance controller: modes, actuator realism and the watchdog, without ROS.

The controller node and the offline scenario runner drive the same ClearanceController:

    controller = ClearanceController(ControllerSettings(...), schedule)
    controller.start(position)          # where the stops are: (c_1, c_2) or one value [m]
    controller.observe(t, baseplate=y_z, casing=y)   # every sample, t = its stamp [s]
    command = controller.control(t)     # the clearances (c_1, c_2) [m] to command, or None
    command = controller.fail_safe(dt)  # while the watchdog says 'safe', dt [s] wall clock

Times: the samples' stamps (simulated time) drive estimation, control instants and the rate
limit. The stamps are input, though, and one from far ahead (another publisher, a corrupt
sensor) must not let the stops jump: given a wall clock (`clock`, as the node does), each move
of the stops is bounded by max_rate times the simulated time AND the wall time since the
previous control update, whichever is shorter. States that arrive late and in a burst
therefore leave the stops behind by what they would have moved in the delay: the actuator
never catches up faster than max_rate. Without a clock (the offline scenarios, whose stamps
are the simulation's own time) the stamps alone bound the moves. The watchdog runs on the wall
clock (class Watchdog): when states stop arriving, simulated time stops with them.

Modes (settings.mode, changeable at any time):

- schedule: the clearances (c_1, c_2) of ClearanceSchedule at the estimated omega (the
  shipped schedule sets the two stops independently); the omega used moves only when the
  estimate has moved more than omega_hysteresis [rad/s] from it, so that an estimate sitting
  at a step of the schedule cannot make the command chatter; without an estimate the target
  is held. With schedule_adaptation 'omega_shift' (the default) the schedule is read at
  omega - shift, shift the estimate of how far the plant's resonance lies from the model's
  (ResonanceShiftEstimator: the measured casing p2p against the schedule's free response);
  with refinement.mode 'search' ('off' by default), once omega has been steady for
  refinement.settle_time, SteadyRefiner searches around the scheduled pair for a lower casing
  p2p, holds the best until omega moves, and keeps it per omega (self.learned) for the next
  visit;
- extremum_seeking: ExtremumSeeker on the casing p2p over extremum_seeking.window [s], with
  c_1 = c_2, after an opening scan of the clearances from extremum_seeking.scan_from down to
  min_clearance (every extremum_seeking.scan_step; 0: none);
- fixed: fixed_clearance; inertia: inertia_clearance (large enough that the impact body never
  reaches a stop, i.e. the damper works as a plain tuned mass); both stops alike.

Each stop has its own actuator, and every target passes its model (CommandShaper): limits
[min_clearance, max_clearance], a deadband (a new target is taken up only if it differs from
the one being approached by more than `deadband` [m], so a wandering target cannot make the
stops chatter) and a maximum rate of change max_rate [m/s].
"""

from dataclasses import dataclass, replace
import math
from typing import Callable, Optional

from .adaptation import ResonanceShiftEstimator
from .extremum import ExtremumSeeker, scan_levels
from .refine import LearnedPairs, REFINER_DEFAULTS, RefinerSettings, SteadyRefiner
from .signals import FrequencyEstimator, SlidingPeakToPeak
from ..core.text import excerpt

MODES = ('schedule', 'extremum_seeking', 'fixed', 'inertia')
SCHEDULE_POLICIES = ('file', 'cliff_aware', 'linear')
ADAPTATIONS = ('omega_shift', 'off')
REFINEMENTS = ('search', 'off')
# Most clearances an opening scan may try: the scan builds them all at once, and a tiny
# scan_step (1e-12 m) would take the node's memory and time for what never ends in seeking.
MAX_SCAN_LEVELS = 1000

# Watchdog states, also the controller's reported activity when not running.
WAITING = 'waiting'  # no state received yet
RUNNING = 'running'
HOLDING = 'holding'  # states stopped arriving: the last command is held
SAFE = 'safe'  # states stopped for longer than the timeout: the safe clearance is commanded
PAUSED = 'paused'  # states and simulated time stopped together: the clearances are left alone


@dataclass(frozen=True)
class Setting:
    """One tunable: ROS parameter name, default, range (or choices), unit and meaning."""

    name: str
    default: object
    low: float = None
    high: float = None
    unit: str = ''
    description: str = ''
    choices: tuple = ()


SETTINGS = (
    Setting('mode', 'schedule', description='schedule, extremum_seeking, fixed or inertia',
            choices=MODES),
    Setting('fixed_clearance', 0.006, 1e-4, 1.0, 'm', "clearance c_1 = c_2 in mode 'fixed'"),
    Setting('inertia_clearance', 0.05, 1e-4, 1.0, 'm',
            "clearance in mode 'inertia': large enough that the impact body never reaches a "
            'stop'),
    Setting('safe_clearance', 0.02, 1e-4, 1.0, 'm',
            'commanded once states have stopped arriving for watchdog.timeout'),
    Setting('min_clearance', 0.001, 1e-4, 1.0, 'm', 'smallest clearance the actuator may set'),
    Setting('max_clearance', 0.05, 1e-4, 1.0, 'm',
            "largest clearance the actuator may set (keep <= the simulator's max_clearance)"),
    Setting('max_rate', 0.02, 1e-6, 10.0, 'm/s', 'largest rate of change of the clearance'),
    Setting('deadband', 2e-4, 0.0, 0.1, 'm',
            'a new target is taken up only if it differs by more than this from the current '
            'one (hysteresis: no chatter)'),
    Setting('control_period', 0.01, 1e-4, 1.0, 's',
            'simulated time between two control updates (each answers the state that ends it)'),
    Setting('omega_hysteresis', 0.5, 0.0, 100.0, 'rad/s',
            'schedule mode: the omega used moves only when the estimate is this far from it'),
    Setting('schedule_policy', 'file',
            description="how to read between schedule entries: 'file' (as the schedule file's "
            "'policy' says), 'cliff_aware' (optima: the smaller neighbour; "
            'entries without impacts: a lower bound, the clearance in force kept if larger) '
            "or 'linear' (interpolation)",
            choices=SCHEDULE_POLICIES),
    Setting('schedule_adaptation', 'omega_shift',
            description="schedule mode: 'omega_shift' (read the schedule at omega - the "
            "estimated shift of the plant's resonance) or 'off'", choices=ADAPTATIONS),
    Setting('adaptation.time_constant', 2.0, 1e-3, 3600.0, 's',
            'low-pass time constant of the resonance shift estimate'),
    Setting('adaptation.max_shift', 10.0, 0.0, 100.0, 'rad/s',
            'largest resonance shift the schedule is moved by'),
    Setting('adaptation.deadzone', 1.5, 0.0, 100.0, 'rad/s',
            'a shift estimate within +/- this is not applied (the model plant keeps the '
            'schedule as it is)'),
    Setting('adaptation.omega_band', 2.0, 0.0, 100.0, 'rad/s',
            'a p2p window counts for the shift only if omega stayed within this band over it'),
    Setting('refinement.mode', 'off',
            description="schedule mode: 'search' (at a steady omega, search around the "
            'scheduled pair for a lower casing p2p and keep the best; see control/refine.py) '
            "or 'off'",
            choices=REFINEMENTS),
    Setting('refinement.settle_time', REFINER_DEFAULTS.settle_time, 0.0, 3600.0, 's',
            'omega steady (within refinement.omega_band) this long, and the stops at the '
            'scheduled pair, before the search starts (probing during shorter stays costs '
            'more than it finds: the holds of the ramp and step scenarios are 10 and 20 s)'),
    Setting('refinement.omega_band', REFINER_DEFAULTS.omega_band, 0.0, 100.0, 'rad/s',
            'omega leaving this band around where it settled ends the search (the schedule '
            'again); learned pairs this close to omega are tried first'),
    Setting('refinement.step', REFINER_DEFAULTS.step, 1e-5, 0.05, 'm',
            'first probe step of each stop around the best pair'),
    Setting('refinement.min_step', REFINER_DEFAULTS.min_step, 1e-5, 0.05, 'm',
            'the step halves after a round of probes without a better pair; below this the '
            'search has converged (> deadband)'),
    Setting('refinement.transient', REFINER_DEFAULTS.transient, 0.0, 60.0, 's',
            'wait after the stops reach a probe before measuring'),
    Setting('refinement.window', REFINER_DEFAULTS.window, 1e-3, 60.0, 's',
            'casing p2p window of each probe (long enough to see a violent regime that '
            'takes a few seconds to build up)'),
    Setting('refinement.margin', REFINER_DEFAULTS.margin, 0.0, 0.9, '',
            'a probe must be below the best p2p by this fraction to be taken'),
    Setting('refinement.lost_ratio', REFINER_DEFAULTS.lost_ratio, 1.0, 100.0, '',
            'the best pair measured above this times its p2p (and above the scheduled '
            "pair's) is on a violent branch: escape through the scheduled pair"),
    Setting('refinement.max_escapes', REFINER_DEFAULTS.max_escapes, 0, 100, '',
            'escapes per visit to a steady omega, after which the scheduled pair is held'),
    Setting('feedback_window', 1.0, 1e-3, 60.0, 's',
            'window of the casing p2p the controller reports'),
    Setting('estimator.half_periods', 4, 2, 1000, '',
            'zero-crossing half-periods averaged by the frequency estimator (even)'),
    Setting('estimator.hysteresis', 0.1, 0.0, 0.99, '',
            'fraction of the baseplate amplitude a zero crossing must pass to count'),
    Setting('estimator.min_amplitude', 1e-5, 1e-12, 1.0, 'm',
            'baseplate amplitude below which there is no estimate'),
    Setting('estimator.step_threshold', 0.1, 0.0, 0.9, '',
            'a single period this far (relative) off the estimate is taken as a step of '
            'omega at once; 0 = steps are seen by the half-period mean alone (for sensor noise '
            'above about 15 % of the baseplate amplitude)'),
    Setting('extremum_seeking.initial_clearance', 0.006, 1e-4, 1.0, 'm',
            'center of the perturbation at start-up without a scan (switching to '
            'extremum_seeking later starts from the clearances in force, their mean)'),
    Setting('extremum_seeking.scan_from', 0.008, 1e-4, 1.0, 'm',
            'the opening scan tries the clearances from this one down to min_clearance, '
            'every scan_step, each for a half period, and seeks from the best'),
    Setting('extremum_seeking.scan_step', 1e-3, 0.0, 0.5, 'm',
            'spacing of the opening scan (0: no scan, seeking starts at initial_clearance); '
            'it runs again after every restart of the measurements'),
    Setting('extremum_seeking.amplitude', 5e-4, 1e-6, 0.5, 'm',
            'perturbation: the clearance alternates between center +/- this'),
    Setting('extremum_seeking.half_period', 1.0, 1e-3, 600.0, 's',
            'time at each side of the perturbation; > window + mechanical transient'),
    Setting('extremum_seeking.window', 0.5, 1e-3, 600.0, 's',
            'window of the casing p2p read at the end of each half period'),
    Setting('extremum_seeking.step', 1e-3, 0.0, 0.5, 'm',
            'largest move of the center per half period (x relative p2p difference)'),
    Setting('watchdog.hold_after', 0.1, 1e-3, 3600.0, 's',
            'wall-clock silence of the states after which the controller reports holding'),
    Setting('watchdog.timeout', 1.0, 1e-3, 3600.0, 's',
            'wall-clock silence after which safe_clearance is commanded'),
)
SETTINGS_BY_NAME = {setting.name: setting for setting in SETTINGS}
# The search's own constants (RefinerSettings fields) that are node parameters refinement.*;
# the rest of RefinerSettings comes from the actuator's settings (see _refiner).
REFINER_PARAMETERS = tuple(setting.name.split('.', 1)[1] for setting in SETTINGS
                           if setting.name.startswith('refinement.')
                           and setting.name != 'refinement.mode')


def _attribute(name):
    return name.replace('.', '_')


def _default(name):
    """Return the default of the setting name: written once, in SETTINGS."""
    return SETTINGS_BY_NAME[name].default


@dataclass(frozen=True)
class ControllerSettings:
    """Validated settings; field names are the ROS parameter names with '.' -> '_'."""

    mode: str = 'schedule'
    fixed_clearance: float = 0.006
    inertia_clearance: float = 0.05
    safe_clearance: float = 0.02
    min_clearance: float = 0.001
    max_clearance: float = 0.05
    max_rate: float = 0.02
    deadband: float = 2e-4
    control_period: float = 0.01
    omega_hysteresis: float = 0.5
    schedule_policy: str = 'file'
    schedule_adaptation: str = 'omega_shift'
    adaptation_time_constant: float = 2.0
    adaptation_max_shift: float = 10.0
    adaptation_deadzone: float = 1.5
    adaptation_omega_band: float = 2.0
    refinement_mode: str = _default('refinement.mode')
    refinement_settle_time: float = _default('refinement.settle_time')
    refinement_omega_band: float = _default('refinement.omega_band')
    refinement_step: float = _default('refinement.step')
    refinement_min_step: float = _default('refinement.min_step')
    refinement_transient: float = _default('refinement.transient')
    refinement_window: float = _default('refinement.window')
    refinement_margin: float = _default('refinement.margin')
    refinement_lost_ratio: float = _default('refinement.lost_ratio')
    refinement_max_escapes: int = _default('refinement.max_escapes')
    feedback_window: float = 1.0
    estimator_half_periods: int = 4
    estimator_hysteresis: float = 0.1
    estimator_min_amplitude: float = 1e-5
    estimator_step_threshold: float = 0.1
    extremum_seeking_initial_clearance: float = 0.006
    extremum_seeking_scan_from: float = 0.008
    extremum_seeking_scan_step: float = 1e-3
    extremum_seeking_amplitude: float = 5e-4
    extremum_seeking_half_period: float = 1.0
    extremum_seeking_window: float = 0.5
    extremum_seeking_step: float = 1e-3
    watchdog_hold_after: float = 0.1
    watchdog_timeout: float = 1.0

    def __post_init__(self):
        for setting in SETTINGS:
            value = getattr(self, _attribute(setting.name))
            if setting.choices:
                if value not in setting.choices:
                    raise ValueError(f'{setting.name} must be one of '
                                     f'{", ".join(setting.choices)}, got {excerpt(value)}')
                continue
            if isinstance(setting.default, int) and (isinstance(value, bool)
                                                     or not isinstance(value, int)):
                raise ValueError(f'{setting.name} must be an integer, got {excerpt(value)}')
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f'{setting.name} must be a number, got {excerpt(value)}')
            if not (math.isfinite(value) and setting.low <= value <= setting.high):
                raise ValueError(f'{setting.name} must lie in [{setting.low:g}, '
                                 f'{setting.high:g}] {setting.unit}'.rstrip()
                                 + f', got {excerpt(value)}')
        if self.estimator_half_periods % 2:
            raise ValueError(f'estimator.half_periods must be even, got '
                             f'{self.estimator_half_periods}')
        if not self.min_clearance < self.max_clearance:
            raise ValueError(f'min_clearance {self.min_clearance!r} m must be below '
                             f'max_clearance {self.max_clearance!r} m')
        for name in ('fixed_clearance', 'inertia_clearance', 'safe_clearance',
                     'extremum_seeking.initial_clearance', 'extremum_seeking.scan_from'):
            value = getattr(self, _attribute(name))
            if not self.min_clearance <= value <= self.max_clearance:
                raise ValueError(f'{name} = {value!r} m lies outside [min_clearance, '
                                 f'max_clearance] = [{self.min_clearance!r}, '
                                 f'{self.max_clearance!r}] m')
        if not 2.0 * self.extremum_seeking_amplitude < self.max_clearance - self.min_clearance:
            raise ValueError('extremum_seeking.amplitude must be below half of max_clearance - '
                             'min_clearance')
        if not self.extremum_seeking_window < self.extremum_seeking_half_period:
            raise ValueError(f'extremum_seeking.window ({self.extremum_seeking_window!r} s) '
                             f'must be shorter than extremum_seeking.half_period '
                             f'({self.extremum_seeking_half_period!r} s)')
        scan_span = self.extremum_seeking_scan_from - self.min_clearance
        step = self.extremum_seeking_scan_step
        if step > 0.0 and scan_span / step > MAX_SCAN_LEVELS:
            raise ValueError(f'extremum_seeking.scan_step {step!r} m gives more than '
                             f'{MAX_SCAN_LEVELS} scan levels from scan_from down to '
                             f'min_clearance: use 0 (no scan) or at least '
                             f'{scan_span / MAX_SCAN_LEVELS:.3g} m')
        if not self.refinement_min_step <= self.refinement_step:
            raise ValueError(f'refinement.min_step {self.refinement_min_step!r} m must not '
                             f'exceed refinement.step {self.refinement_step!r} m')
        if not self.refinement_min_step > self.deadband:
            raise ValueError(f'refinement.min_step {self.refinement_min_step!r} m must exceed '
                             f'deadband {self.deadband!r} m, or the stops would not take a probe')
        if not self.watchdog_hold_after <= self.watchdog_timeout:
            raise ValueError('watchdog.hold_after must not exceed watchdog.timeout')

    @classmethod
    def from_parameters(cls, values):
        """Build from {ROS parameter name: value}; unknown names are an error."""
        unknown = set(values) - set(SETTINGS_BY_NAME)
        if unknown:
            raise ValueError(f'unknown controller settings: {", ".join(sorted(unknown))}')
        return cls(**{_attribute(name): value for name, value in values.items()})

    def as_parameters(self):
        """Return {ROS parameter name: value}."""
        return {setting.name: getattr(self, _attribute(setting.name)) for setting in SETTINGS}

    def replace(self, **changes):
        """Return a validated copy with some fields (attribute names) changed."""
        return replace(self, **changes)


class CommandShaper:
    """The actuator model: limits, deadband (hysteresis) and a maximum rate of change."""

    def __init__(self, lower, upper, max_rate, deadband, position=None):
        self.lower = float(lower)
        self.upper = float(upper)
        self.max_rate = float(max_rate)
        self.deadband = float(deadband)
        self.reset(position)

    def reset(self, position=None):
        """Put the actuator at position [m] (None: unknown, the first target is taken as is)."""
        self.position = None if position is None else self.clamp(position)
        self.goal = self.position

    def clamp(self, value):
        """Return value limited to [lower, upper]."""
        return min(max(float(value), self.lower), self.upper)

    def update(self, target, dt):
        """Move toward target [m] for dt [s]; return the new position [m]."""
        target = self.clamp(target)
        if self.position is None:
            self.position = self.goal = target
            return self.position
        if abs(target - self.goal) > self.deadband:
            self.goal = target
        largest = self.max_rate * max(dt, 0.0)
        remaining = self.goal - self.position
        if abs(remaining) <= largest:
            self.position = self.goal  # exactly, not within rounding
        else:
            self.position += math.copysign(largest, remaining)
        return self.position


class Watchdog:
    """Wall-clock supervision of the incoming states: waiting, running, holding, safe.

    hold_after, timeout [s]: silence after which it reports holding (the last command is
    kept) and safe (the safe clearance is commanded). feed() after holding or safe resumes.
    """

    def __init__(self, hold_after, timeout):
        self.hold_after = float(hold_after)
        self.timeout = float(timeout)
        self.last_arrival = None
        self.state = WAITING

    def feed(self, wall):
        """Note a state arriving at wall time [s]; return True if that ends a silence (resume)."""
        resumed = self.state in (HOLDING, SAFE)
        self.last_arrival = wall
        self.state = RUNNING
        return resumed

    def check(self, wall):
        """Return the state at wall time [s] (moves to holding / safe as the silence grows)."""
        if self.last_arrival is None:
            return self.state
        silence = wall - self.last_arrival
        if silence >= self.timeout:
            self.state = SAFE
        elif silence >= self.hold_after:
            self.state = HOLDING
        return self.state


class ClearanceController:
    """Turns baseplate and casing samples into clearance commands; see the module docstring."""

    def __init__(self, settings=None, schedule=None,
                 clock: Optional[Callable[[], float]] = None, learned=None):
        """Set up; clock() [s], a monotonic wall clock, also bounds every move (see above).

        learned: pairs found at steady speeds before (refine.LearnedPairs), tried first.
        """
        self.settings = settings or ControllerSettings()
        self.clock = clock
        self.schedule = schedule
        if self.settings.mode == 'schedule' and schedule is None:
            raise ValueError("mode 'schedule' needs a schedule")
        s = self.settings
        self.shapers = self._shapers(s)
        self.seeker = self._seeker(s, s.extremum_seeking_initial_clearance)
        self._new_measurements()
        self.adapter = self._adapter(self.settings, schedule)
        # What the refinement finds per omega outlives a refiner (settings changed, restarts).
        self.learned = learned if learned is not None else LearnedPairs(s.refinement_omega_band)
        self.refiner = self._refiner(s, self.learned)
        self.omega_used = None
        self.target = None
        self.last_time = None
        self._casing_time = None  # s, of the latest casing sample
        self._last_control = None
        self._last_control_wall = None  # clock() [s] at the last control update
        self._next_control = None
        self.activity = WAITING
        self.restarts = 0  # times the time base went backwards (simulator reset / restart)

    @staticmethod
    def _seeker(settings, center):
        return ExtremumSeeker(center, settings.extremum_seeking_amplitude,
                              settings.extremum_seeking_half_period,
                              settings.extremum_seeking_step, settings.min_clearance,
                              settings.max_clearance,
                              scan_levels(settings.extremum_seeking_scan_from,
                                          settings.extremum_seeking_scan_step,
                                          settings.min_clearance))

    def use_learned(self, learned):
        """Take learned (LearnedPairs, e.g. read from a file) as what is known per omega."""
        self.learned = learned
        if self.refiner is not None:
            self.refiner = self._refiner(self.settings, learned)

    def _new_measurements(self):
        s = self.settings
        self.estimator = FrequencyEstimator(s.estimator_half_periods, s.estimator_hysteresis,
                                            s.estimator_min_amplitude,
                                            step_threshold=s.estimator_step_threshold)
        self.feedback = SlidingPeakToPeak(s.feedback_window)
        self.seeker_window = SlidingPeakToPeak(s.extremum_seeking_window)

    # --- configuration -----------------------------------------------------------------
    def configure(self, settings, schedule=None):
        """Change settings (and schedule) at run time; the command continues from where it is.

        Measurements restart if their settings changed; the extremum seeker restarts from the
        current clearance when the mode is switched to it or its settings changed (its
        initial_clearance applies at start-up only).
        """
        schedule = schedule if schedule is not None else self.schedule
        if settings.mode == 'schedule' and schedule is None:
            raise ValueError("mode 'schedule' needs a schedule")
        old, old_schedule = self.settings, self.schedule
        self.settings, self.schedule = settings, schedule
        position = self.position
        self.shapers = self._shapers(settings, position)
        seeker_fields = [f for f in settings.__dataclass_fields__
                         if f.startswith('extremum_seeking_')
                         or f in ('min_clearance', 'max_clearance')]
        if ((settings.mode == 'extremum_seeking' and old.mode != 'extremum_seeking')
                or any(getattr(old, f) != getattr(settings, f) for f in seeker_fields)):
            self.seeker = self._seeker(
                settings, settings.extremum_seeking_initial_clearance if position is None
                else 0.5 * (position[0] + position[1]))
        measurement_fields = [f for f in settings.__dataclass_fields__
                              if f.startswith('estimator_')
                              or f in ('feedback_window', 'extremum_seeking_window')]
        if any(getattr(old, f) != getattr(settings, f) for f in measurement_fields):
            self._new_measurements()
        if settings.mode != 'schedule' or settings.schedule_policy != old.schedule_policy:
            self.omega_used = None
        adaptation_fields = [f for f in settings.__dataclass_fields__
                             if f.startswith(('adaptation', 'schedule_adaptation'))
                             or f == 'feedback_window']
        if (schedule is not old_schedule
                or any(getattr(old, f) != getattr(settings, f) for f in adaptation_fields)):
            self.adapter = self._adapter(settings, schedule)
        refiner_fields = [f for f in settings.__dataclass_fields__
                          if f.startswith('refinement')
                          or f in ('min_clearance', 'max_clearance')]
        if (schedule is not old_schedule or settings.mode != old.mode
                or any(getattr(old, f) != getattr(settings, f) for f in refiner_fields)):
            self.refiner = self._refiner(settings, self.learned)

    @staticmethod
    def _refiner(settings, learned):
        """Return a SteadyRefiner, or None if refinement is off."""
        if settings.refinement_mode == 'off':
            return None
        learned.omega_band = settings.refinement_omega_band
        return SteadyRefiner(RefinerSettings(
            **{name: getattr(settings, 'refinement_' + name) for name in REFINER_PARAMETERS},
            lower=settings.min_clearance, upper=settings.max_clearance,
            tolerance=settings.deadband), learned)

    @staticmethod
    def _adapter(settings, schedule):
        """Return a ResonanceShiftEstimator, or None if off or the schedule lacks the model."""
        if (settings.schedule_adaptation == 'off' or schedule is None
                or schedule.free_p2p is None or not schedule.impacts_known):
            return None
        return ResonanceShiftEstimator(
            schedule.omegas, schedule.free_p2p, ~schedule.with_impacts, settings.feedback_window,
            settings.adaptation_time_constant, settings.adaptation_max_shift,
            settings.adaptation_deadzone, settings.adaptation_omega_band)

    @staticmethod
    def _shapers(settings, position=None):
        position = (None, None) if position is None else position
        return tuple(CommandShaper(settings.min_clearance, settings.max_clearance,
                                   settings.max_rate, settings.deadband, p) for p in position)

    @property
    def position(self):
        """Return the clearances (c_1, c_2) [m] last commanded, or None before the first."""
        upper, lower = (shaper.position for shaper in self.shapers)
        return None if upper is None or lower is None else (upper, lower)

    @property
    def goal(self):
        """Return the clearances (c_1, c_2) [m] being approached, or None before the first."""
        upper, lower = (shaper.goal for shaper in self.shapers)
        return None if upper is None or lower is None else (upper, lower)

    def start(self, position):
        """Start from the stops at position: (c_1, c_2) or one value for both [m].

        E.g. from clearance/state.
        """
        pair = (None, None) if position is None else as_pair(position)
        for shaper, value in zip(self.shapers, pair):
            shaper.reset(value)

    # --- samples -----------------------------------------------------------------------
    def observe(self, t, baseplate=None, casing=None, baseplate_rate=None):
        """Take the samples of one instant t [s]: baseplate y_z [m], casing Y [m] (or None).

        baseplate_rate, dy_z/dt [m/s] if known, locates zero crossings more exactly.

        The two may come separately and slightly out of step (two topics); a baseplate sample
        older than the last one means the time base restarted. A casing sample older than the
        last one starts the casing windows afresh: they take samples in time order only, so
        after one stray sample from ahead (another publisher) they would keep its value for good.
        """
        if baseplate is not None:
            if self.last_time is not None and t < self.last_time - 1e-9:
                self._restart_time_base()
            self.last_time = t
            self.estimator.update(t, baseplate, baseplate_rate)
        if casing is not None:
            if self._casing_time is not None and t < self._casing_time - 1e-9:
                self.feedback.reset()
                self.seeker_window.reset()
            self._casing_time = t
            self.feedback.add(t, casing)
            self.seeker_window.add(t, casing)
            if self.refiner is not None:
                self.refiner.observe(t, casing)

    def _restart_time_base(self):
        """Measure afresh: simulated time went backwards (~/reset, or a new simulator)."""
        self.restarts += 1
        self._new_measurements()
        self._last_control = None
        self._next_control = None
        self.seeker.restart()
        if self.adapter is not None:
            self.adapter.restart()
        if self.refiner is not None:
            self.refiner.restart()

    def resume(self):
        """Continue after a silence of the states: the old measurements are stale."""
        self._new_measurements()
        self._last_control = None
        self._next_control = None
        self.seeker.restart()
        if self.adapter is not None:
            self.adapter.restart()
        if self.refiner is not None:
            self.refiner.restart()
        self.activity = RUNNING

    def omega_estimate(self):
        """Return the excitation frequency estimate [rad/s] at the last sample, or None."""
        return self.estimator.estimate()

    def casing_p2p(self):
        """Return the casing p2p [m] over the feedback window, or None while it fills."""
        return self.feedback.value()

    # --- control -----------------------------------------------------------------------
    def control(self, t):
        """Run the control update due at t [s], if any; return (c_1, c_2) [m] or None."""
        period = self.settings.control_period
        if self._next_control is not None and t < self._next_control - 1e-9:
            return None
        self._next_control = (math.floor(t / period + 1e-9) + 1) * period
        dt = 0.0 if self._last_control is None else t - self._last_control
        self._last_control = t
        if self.clock is not None:
            wall = self.clock()
            dt = 0.0 if self._last_control_wall is None else min(
                dt, wall - self._last_control_wall)
            self._last_control_wall = wall
        target = self._target(t)
        if target is None:
            if self.position is None:
                self.activity = 'no_estimate'
                return None
            target = self.goal
        self.target = as_pair(target)
        return self._move(self.target, dt)

    def _move(self, target, dt):
        return tuple(shaper.update(value, dt) for shaper, value in zip(self.shapers, target))

    def _target(self, t):
        s = self.settings
        self.activity = RUNNING
        if s.mode == 'fixed':
            return s.fixed_clearance
        if s.mode == 'inertia':
            return s.inertia_clearance
        if s.mode == 'extremum_seeking':
            return self.seeker.update(t, self.seeker_window.value())
        measured = omega = self.estimator.estimate(t)
        if omega is None:
            self.activity = 'no_estimate'
            self.omega_used = None
            if self.refiner is not None:
                self.refiner.restart()
            return None
        if self.adapter is not None:
            # The clearances in force (position) are what the measured p2p answers to; while
            # the refinement probes, they are not the schedule's, so the p2p says nothing of
            # the model's free response.
            probing = self.refiner is not None and self.refiner.active
            omega = omega - self.adapter.update(t, omega,
                                                None if probing else self.feedback.value(),
                                                self.position)
            self.learned.resonance_shift = self.adapter.shift
        if self.omega_used is None or abs(omega - self.omega_used) > s.omega_hysteresis:
            self.omega_used = omega
        scheduled = self.schedule.clearances(self.omega_used, self.goal)
        if self.refiner is None:
            return scheduled
        # The search waits for the adaptation where that measures the free response: probing
        # would end the free response it reads.
        ready = (self.adapter is None or self.adapter.converged
                 or not self.adapter.measures_at(measured))
        refined = self.refiner.update(t, measured, self.position, scheduled, ready)
        return scheduled if refined is None else refined

    def fail_safe(self, dt):
        """States have stopped for the watchdog timeout: move toward safe_clearance for dt [s].

        Returns the command (c_1, c_2) [m].
        """
        self.activity = SAFE
        self.target = as_pair(self.settings.safe_clearance)
        return self._move(self.target, dt)

    def status(self):
        """Return a dict of what the controller does now (SI units), for diagnostics."""
        estimate = self.estimator.estimate()
        p2p = self.feedback.value()
        return {
            'mode': self.settings.mode,
            'activity': self.activity,
            'omega_estimate_rad_s': math.nan if estimate is None else estimate,
            'omega_used_rad_s': math.nan if self.omega_used is None else self.omega_used,
            'resonance_shift_rad_s': math.nan if self.adapter is None else self.adapter.shift,
            'resonance_shift_estimate_rad_s': (math.nan if self.adapter is None
                                               else self.adapter.estimate),
            'target_upper_m': math.nan if self.target is None else self.target[0],
            'target_lower_m': math.nan if self.target is None else self.target[1],
            'command_upper_m': math.nan if self.position is None else self.position[0],
            'command_lower_m': math.nan if self.position is None else self.position[1],
            'casing_p2p_m': math.nan if p2p is None else p2p,
            'es_center_m': self.seeker.center,
            'es_scanning': self.seeker.scanning,
            'es_estimates': self.seeker.estimates,
            'estimator_breaks': self.estimator.breaks,
            'time_base_restarts': self.restarts,
            **(SteadyRefiner.idle_status() if self.refiner is None else self.refiner.status()),
        }


def as_pair(value):
    """Return (c_1, c_2) [m] from a pair (tuple, list, array) or one value for both stops."""
    if isinstance(value, (int, float)) or getattr(value, 'ndim', 1) == 0:
        return float(value), float(value)
    upper, lower = value
    return float(upper), float(lower)
