"""The nodes' command lines: --help says what the node is, anything not ROS's is refused.

The installed executables are run, as a user types them: --help must end at once with exit
code 0 and start nothing (no bag, no server, no run); an unknown argument is exit code 2
naming it; ROS arguments, with or without the closing `--`, still configure the node.
"""

import contextlib
import io
from pathlib import Path
import subprocess
import sys

from hypothesis import given, strategies as st
import pytest
from rotor_impact_sim.core.processes import isolated_environment
from rotor_impact_sim.interface import simulator_parameters, topics
from rotor_impact_sim.nodes import (controller_parameters as controller_node_parameters,
                                    foxglove_relay as foxglove_relay_node,
                                    recorder as recorder_node)
from rotor_impact_sim.nodes.node_help import check_command_line, scheduling_declarations

DECLARATIONS = {'simulator': simulator_parameters.parameter_declarations,
                'controller': controller_node_parameters.parameter_declarations,
                'recorder': recorder_node.parameter_declarations,
                'foxglove_relay': foxglove_relay_node.parameter_declarations,
                'replay': list}
NODES = sorted(DECLARATIONS)
TIMEOUT = 60.0  # s; the help comes before rclpy starts, but the imports take seconds


def executable(name):
    return str(Path(sys.executable).parent / name)


def run(argv, cwd):
    return subprocess.run(argv, cwd=cwd, env=isolated_environment(), capture_output=True,
                          text=True, timeout=TIMEOUT)


@pytest.mark.parametrize('name', NODES)
def test_help_describes_the_node_and_starts_nothing(name, tmp_path):
    done = run([executable(name), '--help'], tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f'usage: {name}'), done.stdout
    interface = topics.INTERFACES[name]
    for endpoint in interface.publishes + interface.subscribes + interface.services:
        assert endpoint.name in done.stdout and endpoint.type_name in done.stdout, endpoint
    for parameter, default, descriptor in DECLARATIONS[name]() + scheduling_declarations(name):
        assert f'  {parameter} (' in done.stdout, parameter
        # The first words of the description, which the help may wrap.
        assert ' '.join(descriptor.description.split()[:3]) in done.stdout, parameter
    assert list(tmp_path.iterdir()) == []  # no bag, no log, nothing
    assert '[INFO]' not in done.stdout + done.stderr  # no node was started


@pytest.mark.parametrize('name', NODES)
def test_an_unknown_argument_is_exit_2_naming_it(name, tmp_path):
    argv = [executable(name)] + (['bag'] if name == 'replay' else []) + ['--foo']
    done = run(argv, tmp_path)
    assert done.returncode == 2, done.stdout + done.stderr
    assert '--foo' in done.stderr and 'Traceback' not in done.stderr, done.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.ros
@pytest.mark.parametrize('closed', [False, True])
def test_ros_arguments_as_launch_passes_them_still_configure_the_node(closed, tmp_path):
    """The form launch_ros writes: -r __node/__ns, --params-file, -p; `--` may close it."""
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    duration: 0.5\n')
    bag = tmp_path / 'bag'
    argv = [executable('recorder'), '--ros-args', '-r', '__node:=help_recorder', '-r',
            '__ns:=/help_test', '--params-file', str(params), '-p', f'output:={bag}']
    done = run(argv + (['--'] if closed else []), tmp_path)
    assert done.returncode == 0, done.stderr
    assert (bag / 'metadata.yaml').is_file(), done.stderr
    assert '[help_test.help_recorder]' in done.stderr, done.stderr  # renamed and moved


def checked(argv):
    """Return check_command_line's exit code for argv and what it printed."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = check_command_line('recorder', argv, 'The recorder.', lambda: [])
    return code, out.getvalue(), err.getvalue()


ROS_ARGUMENT = st.sampled_from(['-p', 'a:=1', '-r', '__ns:=/m', '--params-file', 'f.yaml',
                                '--log-level', 'debug', '--help', '--foo', '-h', 'x'])
ROS_SECTION = st.lists(ROS_ARGUMENT, max_size=6).map(lambda items: ['--ros-args', *items])
OTHER = st.text(min_size=1, max_size=8).filter(lambda text: text not in (
    '--ros-args', '--', '-h', '--help', '--debug'))


@given(sections=st.lists(ROS_SECTION, max_size=3), debug=st.booleans())
def test_ros_sections_and_known_options_start_the_node(sections, debug):
    argv = ['recorder'] + (['--debug'] if debug else [])
    for index, section in enumerate(sections):
        # Every section but the last is closed by `--`, as rcl requires to leave it.
        argv += section + (['--'] if index < len(sections) - 1 else [])
    assert checked(argv) == (None, '', '')


@given(before=st.lists(ROS_SECTION, max_size=2), other=OTHER)
def test_anything_else_outside_the_ros_sections_is_refused_by_name(before, other):
    argv = ['recorder']
    for section in before:
        argv += section + ['--']
    code, out, err = checked(argv + [other])
    assert code == 2 and out == ''
    assert repr(other) in err and err.count('\n') == 1


@given(before=st.lists(ROS_SECTION, max_size=2), other=st.lists(OTHER, max_size=2))
def test_help_outside_the_ros_sections_wins(before, other):
    argv = ['recorder']
    for section in before:
        argv += section + ['--']
    code, out, err = checked(argv + other + ['--help'])
    assert code == 0 and out.startswith('usage: recorder') and err == ''


def node_classes():
    from rotor_impact_sim.nodes.controller import ControllerNode
    from rotor_impact_sim.nodes.foxglove_relay import FoxgloveRelayNode
    from rotor_impact_sim.nodes.recorder import RecorderNode
    from rotor_impact_sim.nodes.simulator import SimulatorNode
    return {'simulator': SimulatorNode, 'controller': ControllerNode, 'recorder': RecorderNode,
            'foxglove_relay': FoxgloveRelayNode}


# What rclpy declares on every node itself.
ROS_OWN_PARAMETERS = {'use_sim_time', 'start_type_description_service'}


@pytest.mark.ros
@pytest.mark.parametrize('name', sorted(set(NODES) - {'replay'}))
def test_the_help_lists_exactly_the_parameters_the_running_node_declares(name, tmp_path):
    import rclpy
    from rclpy.context import Context
    context = Context()
    overrides = {'recorder': ['-p', f'output:={tmp_path / "bag"}'],
                 'foxglove_relay': ['-p', 'port:=0']}.get(name, [])
    rclpy.init(args=['node', '--ros-args', *overrides], context=context)
    try:
        node = node_classes()[name](context=context)
        try:
            declared = set(node.list_parameters([], 0).names)
        finally:
            if hasattr(node, 'close'):
                node.close()
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    listed = {parameter for parameter, _, _ in
              DECLARATIONS[name]() + scheduling_declarations(name)}
    assert declared - ROS_OWN_PARAMETERS == listed
