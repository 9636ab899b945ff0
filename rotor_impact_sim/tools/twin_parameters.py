"""The twin's parameters on its command line: from NAME=VALUE to the nodes' ROS arguments.

`rotor-impact-twin --set` and `--controller-set` take NAME=VALUE; each is typed like the node's
parameter of that name and written as the ROS argument rcl reads back unchanged. The whole
configuration is checked as the simulator and the controller check theirs at start-up, so that a
bad value ends the twin before any node starts or any bag is made. No rclpy here.
"""

import math
import os
from pathlib import Path
from typing import Optional, Tuple

from rotor_impact_sim.core.config import read_ros_parameters, share_file
from rotor_impact_sim.core.parameters import is_subnormal, SMALLEST_NORMAL
from rotor_impact_sim.core.text import excerpt
from rotor_impact_sim.interface.simulator_parameters import (configuration_from,
                                                             default_parameter_values)
from rotor_impact_sim.nodes import simulator as simulator_node


def default_params_file() -> Optional[str]:
    """Return config/params.yaml as share_file finds it, or None if it is nowhere."""
    try:
        return str(share_file(os.path.join('config', 'params.yaml')))
    except FileNotFoundError:
        return None


def typed_assignment(assignment: str, defaults: Optional[dict] = None,
                     option: str = '--set') -> Tuple[str, object]:
    """Turn 'name=value' into (name, value) typed like the node's parameter of that name.

    defaults: {name: default value} of the node (default: the simulator's). ROS parameters are
    strictly typed: '20' for a double parameter is 20.0, a list of numbers ('0,60' or
    '[0, 60]') is a list of floats, a boolean is true or false. Raises ValueError naming the
    problem.
    """
    name, separator, text = assignment.partition('=')
    name, text = name.strip(), text.strip()
    if not separator or not name:
        raise ValueError(f'{option} needs name=value, got {excerpt(assignment)}')
    if defaults is None:
        defaults = default_parameter_values()
    if name not in defaults:
        raise ValueError(f'unknown parameter {excerpt(name)}; known: '
                         f'{", ".join(sorted(defaults))}')
    default = defaults[name]
    if isinstance(default, bool):
        lowered = text.lower()
        if lowered not in ('true', 'false'):
            raise ValueError(f'{name} needs true or false, got {excerpt(text)}')
        return name, lowered == 'true'
    if isinstance(default, int):
        try:
            return name, int(text)
        except ValueError:
            raise ValueError(f'{name} needs an integer, got {excerpt(text)}') from None
    if isinstance(default, float):
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f'{name} needs a number, got {excerpt(text)}') from None
        if not _passable(value):
            raise ValueError(f'{name} needs a finite number, not below {SMALLEST_NORMAL:g} '
                             f'in size unless 0, got {excerpt(text)}')
        return name, value
    if isinstance(default, list):
        return name, _numbers(name, text)
    if not text.isprintable():
        raise ValueError(f'{name} needs printable text, got {excerpt(text)}')
    return name, text


def ros_parameter_argument(assignment: str, defaults: Optional[dict] = None,
                           option: str = '--set') -> str:
    """Turn 'name=value' into the ROS argument 'name:=value' typed like the parameter.

    rcl reads the value as YAML, so floats keep their decimal point or exponent, lists are
    written out, and a string is quoted: rcl's own typing would read 'N', 'on' or '1e3' as a
    boolean or a number, and '' or '[1' not at all. Raises ValueError naming the problem.
    """
    return ros_argument(*typed_assignment(assignment, defaults, option))


def ros_argument(name: str, value: object) -> str:
    """Return the ROS argument 'name:=value' for a typed value (see ros_parameter_argument)."""
    if isinstance(value, bool):
        text = 'true' if value else 'false'
    elif isinstance(value, (int, float)):
        text = repr(value)
    elif isinstance(value, list):
        text = f'[{", ".join(map(repr, value))}]'
    else:
        text = "'" + value.replace("'", "''") + "'"
    return f'{name}:={text}'


def _numbers(name, text):
    """Return the finite numbers of a list given as '0,60' or '[0, 60]', as floats."""
    inner = text[1:-1] if text.startswith('[') and text.endswith(']') else text
    try:
        values = [float(item) for item in inner.split(',')]
    except ValueError:
        values = []
    if not values or not all(map(_passable, values)):
        raise ValueError(f'{name} needs a list of finite numbers such as 0,60 or [0, 60], got '
                         f'{excerpt(text)}')
    return values


def _passable(value):
    """Whether rcl reads the number back: finite, and not subnormal (strtod's ERANGE)."""
    return math.isfinite(value) and not is_subnormal(value)


def check_simulator_configuration(params_file: Optional[str], overrides: dict,
                                  namespace: str = '') -> dict:
    """Refuse, naming the problem, a simulator configuration the simulator would refuse.

    The defaults, then the parameters file's sections for the simulator, then the overrides
    ({name: typed value}), checked as the simulator checks them at start-up: so that a bad
    value ends the twin before the recorder has begun a bag. Return the values; raises
    ValueError.
    """
    values = default_parameter_values()
    if params_file:
        values.update(read_ros_parameters(Path(params_file),
                                          f'{namespace.rstrip("/")}/{simulator_node.NODE_NAME}'))
    values.update(overrides)
    configuration_from(values)  # ParameterError is a ValueError
    return values


def check_controller_configuration(overrides: dict, simulator_values: dict) -> None:
    """Refuse, naming the problem, controller settings the controller would refuse.

    overrides: {name: typed value}. The schedule file is read as the controller reads it.
    Also refused: a controller max_clearance above the
    simulator's, whose commands in between the simulator would refuse while the controller
    counts them as in force. Raises ValueError.
    """
    from rotor_impact_sim.nodes.controller_parameters import (checked_configuration,
                                                              default_parameter_values)
    values = default_parameter_values()
    values.update(overrides)
    settings, _, _ = checked_configuration(values)
    limit = simulator_values['max_clearance']
    if settings.max_clearance > limit:
        raise ValueError(f"the controller's max_clearance {settings.max_clearance!r} m is above "
                         f"the simulator's {limit!r} m: commands in between would be refused; "
                         "lower --controller-set max_clearance or raise the simulator's")
