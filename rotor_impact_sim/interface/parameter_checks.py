"""What the nodes add to rclpy's handling of parameters: names and types said plainly.

rclpy answers a mistyped value with "Wrong parameter type, expected '3' got '2'" and ignores a
misspelt name in a parameters file without a word. A twin whose physics is silently the
default is worse than one that refuses, so the simulator and the controller:
- take an integer for a floating-point parameter as the same number (`ros2 param set
  /simulator impact_mass 20`, `-p impact_mass:=20`), which is what the user meant;
- log, for any other mistyped or undeclared name in a set request, which parameter, what type
  it wants and an example, since rclpy's own answer cannot be replaced;
- warn at start-up, by name and with the closest declared name, about every parameter that
  their --params-file sections or -p rules give but that they do not declare.
"""

import re
from typing import Iterable, List, Optional, Tuple

from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rotor_impact_sim.core.command_line import ros_argument_values
from rotor_impact_sim.core.config import (flatten_parameters, near_names, read_yaml_file,
                                          section_applies, SpecialFileError)
from rotor_impact_sim.core.text import excerpt
import yaml

TYPE_NAMES = {ParameterType.PARAMETER_BOOL: ('a boolean', 'true'),
              ParameterType.PARAMETER_INTEGER: ('an integer', '3'),
              ParameterType.PARAMETER_DOUBLE: ('a floating-point number', '25.0'),
              ParameterType.PARAMETER_STRING: ('a string', "'schedule'"),
              ParameterType.PARAMETER_DOUBLE_ARRAY: ('a list of floating-point numbers',
                                                     '[0.0, 60.0]'),
              ParameterType.PARAMETER_STRING_ARRAY: ('a list of strings', "['a', 'b']")}
LARGEST_EXACT_INTEGER = 2 ** 53  # larger integers are not all exactly doubles
FLOATING_POINT_TYPES = (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY)
INTEGER_TYPES = (ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_INTEGER_ARRAY)
# How rclpy's InvalidParameterTypeException names the given and the declared type.
_GIVEN_AND_EXPECTED_TYPES = re.compile(r"of type '(\w+)', expecting type '(\w+)'")


def closest_name(name: str, known: Iterable[str]) -> str:
    """Return ' (did you mean X?)' for the declared name nearest to `name`, or ''."""
    matches = near_names(name, known, count=1)
    return f' (did you mean {matches[0]}?)' if matches else ''


def install_parameter_checks(node: Node) -> None:
    """Convert integers for doubles and explain other mistakes, on every set request."""
    node.add_pre_set_parameters_callback(lambda parameters: _checked(node, parameters))


def type_hint(error: Exception, number_example: str) -> str:
    """Return what to write instead, for a start-up override refused for its type.

    error: rclpy's InvalidParameterTypeException, which names the types only in its text.
    Integers for a floating-point parameter get the reminder that ROS parameters are typed,
    with number_example; any other mistake the kind of value the parameter takes.
    """
    match = _GIVEN_AND_EXPECTED_TYPES.search(str(error))
    members = Parameter.Type.__members__
    given, wanted = ((members[name].value if name in members else None)
                     for name in (match.groups() if match else ('', '')))
    if (wanted in FLOATING_POINT_TYPES and given in INTEGER_TYPES) or wanted not in TYPE_NAMES:
        return (' (ROS parameters are typed: write numbers with a decimal point, '
                f'e.g. {number_example})')
    kind, example = TYPE_NAMES[wanted]
    if wanted == ParameterType.PARAMETER_DOUBLE:
        example = number_example
    return f' (it takes {kind}, e.g. {example})'


def _checked(node: Node, parameters: List[Parameter]) -> List[Parameter]:
    checked = []
    for parameter in parameters:
        if not node.has_parameter(parameter.name):
            node.get_logger().warning(
                f'refused: no parameter {excerpt(parameter.name)} on '
                f'{node.get_fully_qualified_name()}'
                f'{closest_name(parameter.name, _declared(node))}')
            checked.append(parameter)
            continue
        wanted = node.describe_parameter(parameter.name).type
        given = parameter.type_.value
        if (wanted == ParameterType.PARAMETER_DOUBLE
                and given == ParameterType.PARAMETER_INTEGER
                and abs(parameter.value) <= LARGEST_EXACT_INTEGER):
            parameter = Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
        elif wanted in TYPE_NAMES and given != wanted and not node.describe_parameter(
                parameter.name).dynamic_typing:
            kind, example = TYPE_NAMES[wanted]
            node.get_logger().warning(
                f'refused: {parameter.name} must be {kind}, e.g. {parameter.name}:={example}; '
                f'got {excerpt(parameter.value)}')
        checked.append(parameter)
    return checked


def _declared(node: Node) -> List[str]:
    return list(node.list_parameters([], 0).names)


def override_names(args: Optional[List[str]], node_name: str) -> List[Tuple[str, str]]:
    """(parameter name, where) of every override in args that applies to node_name.

    node_name is the fully qualified name (/namespace/name). Overrides come from the
    --params-file sections whose key matches it ('/**', the name, '/**/name' and other
    wildcards, as rcl matches them) and from -p / --param rules, with or without a node
    prefix. Nested YAML keys are joined with '.', as ROS does.
    """
    found: List[Tuple[str, str]] = []
    for path in ros_argument_values(args, ('--params-file',)):
        try:
            document = read_yaml_file(path)
        except (OSError, UnicodeDecodeError, SpecialFileError, yaml.YAMLError):
            continue  # rcl has read it, so it has changed since; rcl's reading is in force
        if not isinstance(document, dict):
            continue
        for key, section in document.items():
            if (isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict)
                    and section_applies('/' + str(key).lstrip('/'), node_name)):
                found += [(name, path) for name in flatten_parameters(section['ros__parameters'])]
    for rule in ros_argument_values(args, ('-p', '--param')):
        target, separator, name = rule.partition(':=')[0].rpartition(':')
        if not separator or section_applies(target, node_name):
            found.append((name, f'-p {rule}'))
    return found


def warn_about_unknown_overrides(node: Node, args: Optional[List[str]]) -> None:
    """Log a warning for each override in args that the node does not declare."""
    declared = _declared(node)
    for name, where in override_names(args, node.get_fully_qualified_name()):
        if name not in declared:
            node.get_logger().warning(
                f'{where}: {node.get_fully_qualified_name()} has no parameter {excerpt(name)}'
                f'{closest_name(name, declared)}; it is ignored')
