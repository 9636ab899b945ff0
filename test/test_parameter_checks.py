"""Parameter names and types said plainly: overrides a node ignores, integers for doubles."""

import pytest
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rotor_impact_sim.interface.parameter_checks import (install_parameter_checks, override_names,
                                                         type_hint, warn_about_unknown_overrides)


@pytest.fixture
def node():
    context = Context()
    rclpy.init(context=context, args=[])
    made = rclpy.create_node('checked', namespace='/rig', context=context)
    made.declare_parameter('impact_mass', 25.0,
                           ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE))
    made.declare_parameter('watchdog.timeout', 1.0,
                           ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE))
    made.declare_parameter('mode', 'schedule',
                           ParameterDescriptor(type=ParameterType.PARAMETER_STRING))
    install_parameter_checks(made)
    yield made
    made.destroy_node()
    rclpy.shutdown(context=context)


def test_an_integer_for_a_double_is_that_number(node):
    [result] = node.set_parameters([Parameter('impact_mass', Parameter.Type.INTEGER, 20)])
    assert result.successful
    value = node.get_parameter('impact_mass')
    assert value.type_ == Parameter.Type.DOUBLE and value.value == 20.0


def test_other_mistakes_are_explained_in_the_log(node, capfd):
    [wrong_type] = node.set_parameters([Parameter('mode', Parameter.Type.DOUBLE, 3.0)])
    with pytest.raises(rclpy.exceptions.ParameterNotDeclaredException):
        node.set_parameters([Parameter('impact_mas', Parameter.Type.DOUBLE, 3.0)])
    assert not wrong_type.successful and node.get_parameter('mode').value == 'schedule'
    log = capfd.readouterr().err
    assert "refused: mode must be a string, e.g. mode:='schedule'; got 3.0" in log
    assert "refused: no parameter 'impact_mas' on /rig/checked (did you mean impact_mass?)" \
        in log


@pytest.mark.parametrize('default, override, hint', [
    (25.0, 25, 'write numbers with a decimal point, e.g. 0.5'),
    ([0.0, 60.0], [0, 60], 'write numbers with a decimal point, e.g. 0.5'),
    (False, 1, 'it takes a boolean, e.g. true'),
    ('schedule', 5, "it takes a string, e.g. 'schedule'"),
    (4, 4.0, 'it takes an integer, e.g. 3'),
    (['a'], [1], "it takes a list of strings, e.g. ['a', 'b']"),
    (25.0, [1.0, 2.0], 'it takes a floating-point number, e.g. 0.5'),
    (25.0, 'heavy', 'it takes a floating-point number, e.g. 0.5'),
    ([0.0, 60.0], 'ramp', 'it takes a list of floating-point numbers, e.g. [0.0, 60.0]'),
])
def test_a_mistyped_start_up_override_is_told_what_the_parameter_takes(default, override, hint):
    context = Context()
    rclpy.init(context=context, args=[])
    try:
        made = rclpy.create_node('typed', context=context,
                                 parameter_overrides=[Parameter('value', value=override)])
        with pytest.raises(rclpy.exceptions.InvalidParameterTypeException) as error:
            made.declare_parameter('value', default)
        made.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    text = type_hint(error.value, '0.5')
    assert hint in text and ('decimal point' in text) == ('decimal point' in hint), text


def test_overrides_that_apply_to_the_node_are_found_in_files_and_rules(tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text('/**:\n  ros__parameters:\n    impact_mas: 3.0\n'
                    '    watchdog:\n      timeout: 2.0\n'
                    '/rig/checked:\n  ros__parameters:\n    mode: fixed\n'
                    '/**/checked:\n  ros__parameters:\n    deep: 1\n'
                    '/*/checked:\n  ros__parameters:\n    one_level: 1\n'
                    '/other/checked:\n  ros__parameters:\n    elsewhere: 1\n'
                    'checked:\n  ros__parameters:\n    root_only: 1\n')
    args = ['prog', '--ros-args', '--params-file', str(path), '-p', 'a:=1',
            '-p', 'checked:b:=2', '-p', 'someone_else:c:=3', '--', '-p', 'not_ros:=1']
    names = [name for name, _ in override_names(args, '/rig/checked')]
    assert names == ['impact_mas', 'watchdog.timeout', 'mode', 'deep', 'one_level', 'a', 'b']


def test_unknown_overrides_are_named_with_the_closest_declared_name(node, tmp_path, capfd):
    path = tmp_path / 'params.yaml'
    path.write_text('/**:\n  ros__parameters:\n    impact_mas: 3.0\n    mode: fixed\n'
                    '    watchdog:\n      timout: 2.0\n')
    warn_about_unknown_overrides(node, ['prog', '--ros-args', '--params-file', str(path)])
    log = capfd.readouterr().err
    assert ("/rig/checked has no parameter 'impact_mas' (did you mean impact_mass?); "
            'it is ignored') in log
    assert "has no parameter 'watchdog.timout' (did you mean watchdog.timeout?)" in log
    assert "'mode'" not in log
