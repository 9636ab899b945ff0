"""The controller node's parameters: declarations, defaults, checks, and the files they name.

No node here: the settings of control.settings.SETTINGS are declared with their ranges, the
node-only parameters beside them, and checked_configuration turns the values into what the
node runs (settings, schedule, learned pairs) or a ValueError naming the problem; the twin
checks the same before it starts any node.

The parameters: every setting of SETTINGS (mode, clearances, limits, rate, deadband,
estimator.*, extremum_seeking.*, adaptation.*, refinement.*, watchdog.*), plus schedule_file
(default '': the shipped config/clearance_schedule.yaml), learned_schedule_file (default '':
what the refinement learns per omega is kept for this run only; a path: read at start-up if
the file exists, rewritten within a second of each change and at the end),
command_repeat_period and command_every_update (publish at every control update, changed or
not: for the latency benchmark). All are validated together (checked_change for a change at
run time): a refused change returns the reason and changes nothing; an accepted one applies
from the next update, the command continuing from where it is (bumpless, rate-limited). A bad
schedule file is refused at run time and is fatal at start-up (exit code 2), whatever the mode.
"""

import math
import os
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Tuple

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rotor_impact_sim.control.learned import LearnedPairs
from rotor_impact_sim.control.schedule import ClearanceSchedule, ScheduleError
from rotor_impact_sim.control.settings import ControllerSettings, Setting, SETTINGS
from rotor_impact_sim.core.config import share_file

DEFAULT_SCHEDULE = os.path.join('config', 'clearance_schedule.yaml')

# Node-only parameters: name -> (default, minimum, maximum, description).
NODE_PARAMETERS = {
    'schedule_file': ('', None, None,
                      "clearance schedule YAML (from `analyze optimal`); '' = the shipped "
                      'config/clearance_schedule.yaml'),
    'learned_schedule_file': ('', None, None,
                              'YAML where the pairs the refinement finds at steady speeds are '
                              'kept across runs: read at start-up if it exists, rewritten '
                              "within a second of a change; '' = kept for this run only"),
    'command_repeat_period': (1.0, 0.01, 3600.0,
                              '[s] (wall clock) between repeats of an unchanged command'),
    'command_every_update': (False, None, None,
                             'publish a command at every control update, changed or not '
                             '(for latency measurements: bench.latency)'),
}


def setting_descriptor(setting: Setting) -> ParameterDescriptor:
    """Return the ParameterDescriptor of one controller setting."""
    unit = f' [{setting.unit}]' if setting.unit else ''
    descriptor = ParameterDescriptor(name=setting.name, description=setting.description + unit)
    if setting.choices:
        descriptor.type = ParameterType.PARAMETER_STRING
        descriptor.additional_constraints = 'one of ' + ', '.join(setting.choices)
    elif isinstance(setting.default, int):
        descriptor.type = ParameterType.PARAMETER_INTEGER
        descriptor.integer_range = [IntegerRange(from_value=int(setting.low),
                                                 to_value=int(setting.high), step=0)]
        descriptor.additional_constraints = 'even' if 'half_periods' in setting.name else ''
    else:
        descriptor.type = ParameterType.PARAMETER_DOUBLE
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(setting.low), to_value=float(setting.high), step=0.0)]
        descriptor.additional_constraints = (
            f'>= {setting.low:g}, <= {setting.high:g} {setting.unit}'.rstrip())
    return descriptor


def parameter_declarations() -> List[Tuple[str, Any, ParameterDescriptor]]:
    """(name, default, ParameterDescriptor) of every parameter, as the node declares them."""
    declarations = [(setting.name, setting.default, setting_descriptor(setting))
                    for setting in SETTINGS]
    for name, (default, low, high, description) in NODE_PARAMETERS.items():
        if isinstance(default, str):
            descriptor = ParameterDescriptor(
                name=name, type=ParameterType.PARAMETER_STRING, description=description)
        elif isinstance(default, bool):
            descriptor = ParameterDescriptor(
                name=name, type=ParameterType.PARAMETER_BOOL, description=description)
        else:
            descriptor = ParameterDescriptor(
                name=name, type=ParameterType.PARAMETER_DOUBLE, description=description,
                floating_point_range=[FloatingPointRange(from_value=low, to_value=high,
                                                         step=0.0)])
        declarations.append((name, default, descriptor))
    return declarations


def default_parameter_values() -> Dict[str, Any]:
    """Built-in defaults of every parameter of the node (= config/controller.yaml)."""
    values = ControllerSettings().as_parameters()
    values.update({name: spec[0] for name, spec in NODE_PARAMETERS.items()})
    return values


def resolve_schedule_path(value: str) -> str:
    """Return the schedule file to read for the parameter value ('' = the shipped one)."""
    if value:
        return os.path.expanduser(value)
    return str(share_file(DEFAULT_SCHEDULE))


def load_schedule(path_value: str, settings: ControllerSettings) -> ClearanceSchedule:
    """Read the schedule file with the settings' policy; ScheduleError names the problem."""
    try:
        path = resolve_schedule_path(path_value)
    except FileNotFoundError as error:
        raise ScheduleError(f'the shipped schedule is missing: {error}') from None
    return ClearanceSchedule.from_file(path, policy=settings.schedule_policy)


def load_learned(path_value: str, settings: ControllerSettings) -> LearnedPairs:
    """Return the LearnedPairs of the file (empty if it does not exist yet, or for '').

    Raises ValueError naming the problem: an unreadable or invalid file, or a directory that
    does not exist (the file could never be written).
    """
    learned = LearnedPairs(settings.refinement_omega_band)
    if not path_value:
        return learned
    path = Path(os.path.expanduser(path_value))
    if path.exists():
        return LearnedPairs.read(path, settings.refinement_omega_band)
    if not path.parent.is_dir():
        raise ValueError(f'learned_schedule_file: the directory of {path} does not exist')
    return learned


def check_node_values(values: Dict[str, Any]) -> None:
    """Raise ValueError naming the problem if a node-only parameter is bad."""
    if not isinstance(values['command_every_update'], bool):
        raise ValueError('command_every_update must be true or false')
    period = values['command_repeat_period']
    low, high = NODE_PARAMETERS['command_repeat_period'][1:3]
    if not (math.isfinite(period) and low <= period <= high):
        raise ValueError(f'command_repeat_period must lie in [{low:g}, {high:g}] s, got '
                         f'{period!r}')


def checked_configuration(
        values: Dict[str, Any]) -> Tuple[ControllerSettings, ClearanceSchedule, LearnedPairs]:
    """Return (ControllerSettings, ClearanceSchedule, LearnedPairs) of the parameter values.

    Everything the node checks at start-up, its schedule and learned files read: the twin
    checks the same before it starts any node. Raises ValueError naming the problem.
    """
    settings = ControllerSettings.from_parameters(
        {setting.name: values[setting.name] for setting in SETTINGS})
    check_node_values(values)
    try:
        schedule = load_schedule(values['schedule_file'], settings)
    except ScheduleError as error:
        raise ValueError(f'schedule_file: {error}') from None
    try:
        learned = load_learned(values['learned_schedule_file'], settings)
    except ValueError as error:
        raise ValueError(f'learned_schedule_file: {error}') from None
    return settings, schedule, learned


def parameter_names() -> List[str]:
    """Return the names of every parameter of the node: the settings', then the node's own."""
    return [setting.name for setting in SETTINGS] + list(NODE_PARAMETERS)


def checked_change(values: Dict[str, Any], changed: Iterable[str]) -> Tuple[
        ControllerSettings, Optional[ClearanceSchedule], Optional[LearnedPairs]]:
    """Return (settings, schedule, learned) of the parameter values after a change at run time.

    changed: the names of the parameters changed. The schedule file is read again only if its
    parameters changed, the learned file only if its name did (None otherwise). Raises
    ValueError or TypeError naming the problem.
    """
    settings = ControllerSettings.from_parameters(
        {setting.name: values[setting.name] for setting in SETTINGS})
    check_node_values(values)
    names = set(changed)
    schedule = None
    if names & {'schedule_file', 'schedule_policy'}:
        schedule = load_schedule(values['schedule_file'], settings)
    learned = None
    if 'learned_schedule_file' in names:
        try:
            learned = load_learned(values['learned_schedule_file'], settings)
        except ValueError as error:
            raise ValueError(f'learned_schedule_file: {error}') from None
    return settings, schedule, learned


class LearnedFile:
    """learned_schedule_file: where the learned pairs are rewritten after each change."""

    def __init__(self, path: str, written: Optional[int] = None) -> None:
        """Take the parameter's value ('' = no file); written: the version the file holds."""
        self.path = path
        self.written = written

    def write(self, learned: LearnedPairs) -> None:
        """Write learned if there is a file and they changed since it was written; OSError."""
        if not self.path or not learned.entries or learned.version == self.written:
            return
        learned.write(os.path.expanduser(self.path))
        self.written = learned.version
