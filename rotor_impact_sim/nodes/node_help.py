"""A node's command line: --help says what the node is; anything else not ROS's is refused.

A node takes its configuration as ROS arguments (`--ros-args -p NAME:=VALUE ...`, as launch
and `ros2 run` pass them). Everything else on its command line is either one of the few
options here (--help, and --debug for a traceback, as ROTOR_IMPACT_DEBUG=1) or a mistake: a
node that ran regardless would start a run, a recording or a server that the user did not ask
for, so it ends with exit code 2 naming the argument, before rclpy starts.

The help is made from what the node declares: its parameters from the declarations it
declares them with and, for the nodes that have them, the scheduling parameters from
scheduling_parameters; its topics and services from topics.INTERFACES.
"""

import sys
import textwrap
from typing import Callable, Iterable, List, Optional, Sequence, Tuple

from rcl_interfaces.msg import ParameterDescriptor, ParameterType

from rotor_impact_sim.core.command_line import EXIT_USAGE, without_ros_arguments
from rotor_impact_sim.interface.scheduling_parameters import DEFAULT_PRIORITIES, descriptors
from rotor_impact_sim.interface.topics import Endpoint, INTERFACES

HELP_OPTIONS = ('-h', '--help')
DEBUG_OPTION = '--debug'
# A declaration as nodes pass it to declare_parameter: name, default value, descriptor.
Declaration = Tuple[str, object, ParameterDescriptor]

WIDTH = 99  # columns of the help text
_TYPE_NAMES = {ParameterType.PARAMETER_BOOL: 'bool', ParameterType.PARAMETER_INTEGER: 'int',
               ParameterType.PARAMETER_DOUBLE: 'double',
               ParameterType.PARAMETER_STRING: 'string',
               ParameterType.PARAMETER_DOUBLE_ARRAY: 'double[]',
               ParameterType.PARAMETER_INTEGER_ARRAY: 'int[]',
               ParameterType.PARAMETER_STRING_ARRAY: 'string[]',
               ParameterType.PARAMETER_BOOL_ARRAY: 'bool[]'}


def _type_name(default, descriptor: ParameterDescriptor) -> str:
    if descriptor.type in _TYPE_NAMES:
        return _TYPE_NAMES[descriptor.type]
    for kind, name in ((bool, 'bool'), (int, 'int'), (float, 'double'), (str, 'string'),
                       (list, 'string[]')):
        if isinstance(default, kind):
            return name
    return type(default).__name__


def _parameter_lines(declarations: Iterable[Declaration]) -> List[str]:
    lines = []
    for name, default, descriptor in declarations:
        facts = [_type_name(default, descriptor), f'default {default!r}']
        ranges = list(descriptor.integer_range) + list(descriptor.floating_point_range)
        if descriptor.additional_constraints:
            facts.append(descriptor.additional_constraints)
        elif ranges:
            facts.append(f'{ranges[0].from_value:g} to {ranges[0].to_value:g}')
        if descriptor.read_only:
            facts.append('read-only')
        lines += _wrapped(f'{name} ({", ".join(facts)})', '  ', '      ')
        if descriptor.description:
            lines += _wrapped(descriptor.description, '      ', '      ')
    return lines


def _wrapped(text: str, first: str = '', rest: str = '') -> List[str]:
    return textwrap.wrap(text, WIDTH, initial_indent=first, subsequent_indent=rest,
                         break_on_hyphens=False, break_long_words=False)


def _endpoint_lines(endpoints: Sequence[Endpoint]) -> List[str]:
    width = max(len(endpoint.name) for endpoint in endpoints)
    lines = []
    for endpoint in endpoints:
        text = f'{endpoint.name:<{width}}  {endpoint.type_name}'
        lines += _wrapped(text + (f': {endpoint.note}' if endpoint.note else ''), '  ',
                          ' ' * (width + 4))
    return lines


def interface_text(name: str) -> str:
    """Return what node `name` publishes, subscribes to and serves, as --help shows it."""
    interface = INTERFACES[name]
    lines = _wrapped('ROS arguments: --ros-args -p NAME:=VALUE, --params-file FILE, '
                     '-r __ns:=/NAMESPACE, -r __node:=NAME. Relative names resolve in the '
                     "node's namespace, ~/ names under the node's name.")
    for title, endpoints in (('Publishes', interface.publishes),
                             ('Subscribes to', interface.subscribes),
                             ('Services', interface.services)):
        if endpoints:
            lines += ['', f'{title}:'] + _endpoint_lines(endpoints)
    lines += [''] + _wrapped('Besides those, as every ROS node: /rosout, /parameter_events, '
                             'the parameter services (~/list_parameters, ~/get_parameters, '
                             '~/set_parameters, ...) and the parameter use_sim_time.')
    return '\n'.join(lines)


def scheduling_declarations(name: str) -> List[Declaration]:
    """Return the scheduling parameters node `name` declares (none for the other nodes)."""
    if name not in DEFAULT_PRIORITIES:
        return []
    # An integer array without a default (cpu_affinity) is declared empty.
    return [(parameter, [] if default is None else default, descriptor)
            for parameter, (default, descriptor)
            in descriptors(DEFAULT_PRIORITIES[name]).items()]


def help_text(name: str, summary: str, declarations: Iterable[Declaration]) -> str:
    """Return the --help of node `name`: usage, summary, topics, services and parameters.

    summary: what the node is, in a sentence (its module's first docstring line).
    declarations: the node's own; the scheduling parameters are added here.
    """
    lines = [f'usage: {name} [-h] [--debug] [--ros-args ...]', '', *_wrapped(summary), '',
             '  -h, --help  print this and exit',
             '  --debug     a traceback with an unexpected error (as ROTOR_IMPACT_DEBUG=1)',
             '', interface_text(name)]
    declarations = list(declarations) + scheduling_declarations(name)
    if declarations:
        lines += ['', 'Parameters:'] + _parameter_lines(declarations)
    return '\n'.join(lines) + '\n'


def check_command_line(name: str, args: Optional[Sequence[str]], summary: str,
                       declarations: Callable[[], Iterable[Declaration]]) -> Optional[int]:
    """Handle a node's own command line before rclpy starts; return an exit code to end with.

    args: the whole command line, program first (None: sys.argv). --help prints the help
    (exit code 0); an argument outside --ros-args ... [--] that is not an option here is
    one line naming it (exit code 2). None: go on and start the node.
    """
    arguments = without_ros_arguments(sys.argv if args is None else args)[1:]
    if any(argument in HELP_OPTIONS for argument in arguments):
        print(help_text(name, summary, declarations()), end='', flush=True)
        return 0
    unknown = [argument for argument in arguments if argument != DEBUG_OPTION]
    if unknown:
        print(f'[{name}] unknown argument {unknown[0]!r}: a node takes ROS arguments after '
              f'--ros-args (e.g. --ros-args -p NAME:=VALUE); see {name} --help',
              file=sys.stderr, flush=True)
        return EXIT_USAGE
    return None
