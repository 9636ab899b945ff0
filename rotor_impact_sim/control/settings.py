"""The controller's settings: one spec per tunable (SETTINGS), and ControllerSettings, checked.

SETTINGS is the one source of the controller node's parameters (name, default, range or
choices, unit, meaning); ControllerSettings holds one validated value of each (field names are
the parameter names with '.' -> '_') and refuses a bad one, or a bad combination, with a
ValueError that names it.
"""

from dataclasses import dataclass, replace
import math
from typing import Any, Dict, Tuple

from .refiner_settings import REFINER_DEFAULTS
from ..core.text import excerpt

MODES = ('schedule', 'extremum_seeking', 'fixed', 'inertia')
SCHEDULE_POLICIES = ('file', 'cliff_aware', 'linear')
ADAPTATIONS = ('omega_shift', 'off')
REFINEMENTS = ('search', 'off')
# Most clearances an opening scan may try: the scan builds them all at once, and a tiny
# scan_step (1e-12 m) would take the node's memory and time for what never ends in seeking.
MAX_SCAN_LEVELS = 1000


@dataclass(frozen=True)
class Setting:
    """One tunable: ROS parameter name, default, range (or choices), unit and meaning."""

    name: str
    default: object
    low: float = -math.inf  # a setting with choices has no range
    high: float = math.inf
    unit: str = ''
    description: str = ''
    choices: Tuple[str, ...] = ()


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
            description="schedule mode: 'search' (at a steady omega where the schedule has the "
            "model's body reach a stop, search around the scheduled pair for a lower casing p2p "
            "and keep the best; see control/refine.py) or 'off'",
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


def _attribute(name: str) -> str:
    return name.replace('.', '_')


def _default(name: str) -> Any:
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

    def __post_init__(self) -> None:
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
    def from_parameters(cls, values: Dict[str, Any]) -> 'ControllerSettings':
        """Build from {ROS parameter name: value}; unknown names are an error."""
        unknown = set(values) - set(SETTINGS_BY_NAME)
        if unknown:
            raise ValueError(f'unknown controller settings: {", ".join(sorted(unknown))}')
        return cls(**{_attribute(name): value for name, value in values.items()})

    def as_parameters(self) -> Dict[str, Any]:
        """Return {ROS parameter name: value}."""
        return {setting.name: getattr(self, _attribute(setting.name)) for setting in SETTINGS}

    def replace(self, **changes: Any) -> 'ControllerSettings':
        """Return a validated copy with some fields (attribute names) changed."""
        return replace(self, **changes)
