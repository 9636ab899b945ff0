"""Tests of the ways to start the twin: `rotor-impact-twin` and the launch file.

The twin command runs for real (child processes, DDS); the launch file cannot run here (there
is no ros2 launch on the registry), so it is compiled and its structure checked.
"""

import ast
import io
import os
from pathlib import Path
import py_compile
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

from hypothesis import given, settings, strategies as st
import pytest
import rclpy
from rclpy.context import Context
from rotor_impact_sim.interface.topics import UNNAMED_PUBLISHER
from rotor_impact_sim.nodes.controller_parameters import (
    default_parameter_values as controller_defaults)
from rotor_impact_sim.tools.twin import child_environment, node_commands, parse_arguments
from rotor_impact_sim.tools.twin_monitor import (NAME_WAIT, NAMESPACE_CHECK, NamespaceWatch,
                                                 SummaryLines)
from rotor_impact_sim.tools.twin_parameters import ros_parameter_argument
from test_bag_support import wait_for

REPOSITORY = Path(__file__).resolve().parent.parent
LAUNCH_FILE = REPOSITORY / 'launch' / 'twin.launch.py'
SUMMARY_LINE = re.compile(
    r'^t = +(\d+\.\d+) s \| RTF (\d+\.\d+) \| casing p2p (\d+\.\d+) mm \(last 1 s\)'
    r' \| impacts (\d+\.\d+)/s \| ticks skipped (?:\d+\.\d %|-)'
    r' \| c_1 (\d+\.\d+) mm, c_2 (\d+\.\d+) mm$')
TWIN_TIMEOUT = 90.0  # s; includes a possible first numba compilation


def twin_environment():
    """Environment for the twin: ours (with the test's ROS domain) + the source tree."""
    environment = dict(os.environ)
    paths = [str(REPOSITORY)] + [p for p in environment.get('PYTHONPATH', '').split(os.pathsep)
                                 if p]
    environment['PYTHONPATH'] = os.pathsep.join(paths)
    return environment


def start_twin(*arguments, cwd=None):
    """Start `python -m rotor_impact_sim.tools.twin` with its output collected line by line.

    It runs in cwd or a fresh temporary directory, where its default bag goes (process.cwd).
    """
    cwd = cwd or tempfile.mkdtemp(prefix='twin_')
    process = subprocess.Popen([sys.executable, '-m', 'rotor_impact_sim.tools.twin', *arguments],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env=twin_environment(), cwd=cwd)
    process.cwd = Path(cwd)
    process.lines = []

    def collect():
        for line in process.stdout:
            process.lines.append(line.rstrip('\n'))
    process.reader = threading.Thread(target=collect, daemon=True)
    process.reader.start()
    return process


def finish(process, timeout):
    """Wait for the twin; kill it if it does not end; return (exit code, output lines)."""
    try:
        process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        pytest.fail('twin did not end in time:\n' + '\n'.join(process.lines))
    process.reader.join(timeout=5.0)
    return process.returncode, process.lines


def children_of(pid):
    """Process ids whose parent is pid (from /proc)."""
    children = []
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            children.append(int(stat.parent.name))
    return children


def test_launch_file_is_a_standard_launch_description(tmp_path):
    py_compile.compile(str(LAUNCH_FILE), doraise=True, cfile=str(tmp_path / 'launch.pyc'))
    tree = ast.parse(LAUNCH_FILE.read_text())
    functions = {node.name: node for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    assert not functions['generate_launch_description'].args.args
    imported = {(node.module, alias.name) for node in ast.walk(tree)
                if isinstance(node, ast.ImportFrom) for alias in node.names}
    assert ('ament_index_python.packages', 'get_package_share_directory') in imported
    assert ('launch', 'LaunchDescription') in imported
    assert ('launch_ros.actions', 'Node') in imported
    source = LAUNCH_FILE.read_text()
    assert "executable='simulator'" in source and "'params.yaml'" in source
    declared = {node.args[0].value for node in ast.walk(tree) if isinstance(node, ast.Call)
                and getattr(node.func, 'id', '') == 'DeclareLaunchArgument'}
    assert {'params_file', 'controller_params_file', 'namespace', 'use_sim_time', 'record',
            'bag'} <= declared
    nodes = [call for call in ast.walk(tree) if isinstance(call, ast.Call)
             and getattr(call.func, 'id', '') == 'Node']
    assert {'simulator', 'controller', 'recorder', 'shadow'} <= {
        keyword.value.value for call in nodes for keyword in call.keywords
        if keyword.arg == 'executable'}
    assert 'shadow' in declared
    # every node runs on it but the Foxglove relay, which stamps with the receive time
    assert source.count("'use_sim_time': use_sim_time") == len(nodes) - 1


def test_launch_file_ends_the_twin_when_the_simulation_ends():
    # The end of a run is not a lost sensor: the controller must not outlive the simulator.
    tree = ast.parse(LAUNCH_FILE.read_text())
    nodes = {keyword.value.value: call for call in ast.walk(tree) if isinstance(call, ast.Call)
             and getattr(call.func, 'id', '') == 'Node'
             for keyword in call.keywords if keyword.arg == 'executable'}
    on_exit = {name: next((k.value for k in call.keywords if k.arg == 'on_exit'), None)
               for name, call in nodes.items()}
    assert isinstance(on_exit['simulator'], ast.Call)
    assert on_exit['simulator'].func.id == 'Shutdown'
    assert on_exit['controller'] is None and on_exit['recorder'] is None


def test_launch_file_runs_where_launch_is_installed():
    pytest.importorskip('launch_ros', reason='launch_ros is not installed (not on the registry)')
    namespace = {}
    exec(compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), 'exec'), namespace)
    description = namespace['generate_launch_description']()
    assert description.entities


def test_set_values_become_typed_ros_arguments():
    assert ros_parameter_argument('impact_mass=20') == 'impact_mass:=20.0'
    assert ros_parameter_argument(' upper_clearance = 4e-3 ') == 'upper_clearance:=0.004'
    assert ros_parameter_argument('publish_clock=True') == 'publish_clock:=true'
    assert ros_parameter_argument('gravity_reference=absolute') == "gravity_reference:='absolute'"
    for bad, problem in (('impact_mas=20', 'unknown parameter'), ('impact_mass', 'name=value'),
                         ('impact_mass=heavy', 'number'), ('impact_mass=nan', 'finite'),
                         ('publish_clock=2', 'true or false')):
        with pytest.raises(ValueError, match=problem):
            ros_parameter_argument(bad)


def value_rcl_gives(name, argument):
    """Return the value a node gets for `name` from the ROS argument `-p argument` (real rcl)."""
    context = Context()
    rclpy.init(args=['--ros-args', '-p', argument], context=context)
    try:
        node = rclpy.create_node('reader', context=context,
                                 automatically_declare_parameters_from_overrides=True)
        value = node.get_parameter(name).value
        node.destroy_node()
        return value
    finally:
        rclpy.try_shutdown(context=context)


CONTROLLER_DEFAULTS = controller_defaults()
PRINTABLE = st.text(max_size=24).filter(lambda text: text.isprintable())


@settings(max_examples=40, deadline=None)
@given(PRINTABLE)
def test_a_string_set_on_the_command_line_reaches_the_node_as_given(text):
    argument = ros_parameter_argument(f'schedule_file={text}', CONTROLLER_DEFAULTS,
                                      '--controller-set')
    assert value_rcl_gives('schedule_file', argument) == text.strip()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=False),
                min_size=1, max_size=5), st.booleans())
def test_a_list_of_numbers_reaches_the_node_as_floats(values, brackets):
    text = ', '.join(map(repr, values))
    argument = ros_parameter_argument(
        f'excitation_profile_times={"[" + text + "]" if brackets else text}')
    assert list(value_rcl_gives('excitation_profile_times', argument)) == values


def test_strings_and_lists_that_cannot_be_set_are_refused_naming_the_parameter():
    for bad, problem in (('excitation_profile_times=', 'list of finite numbers'),
                         ('excitation_profile_times=[0, x]', 'list of finite numbers'),
                         ('excitation_profile_times=[0, .inf]', 'list of finite numbers'),
                         ('excitation_profile_times=[true]', 'list of finite numbers'),
                         ('excitation_profile_times=5e-324', 'list of finite numbers'),
                         ('impact_mass=5e-324', 'not below'),
                         ('gravity_reference=a\nb', 'printable text')):
        with pytest.raises(ValueError, match=problem):
            ros_parameter_argument(bad)


@pytest.mark.parametrize('argv, problem', [
    (['--set', 'impact_mass=-1'], 'impact_mass (m_t) must be > 0 kg'),
    (['--real-time-factor', '-1'], 'real_time_factor must be finite and >= 0'),
    (['--set', 'excitation_profile=ramp', '--set', 'excitation_profile_times=0,10,20'],
     "excitation_profile 'ramp' needs times"),
    (['--params', 'PARAMS'], 'impact_mass (m_t) must be > 0 kg'),
    (['--controller-set', 'mode=auto'], 'mode must be one of'),
    (['--controller-set', 'command_repeat_period=0'], 'command_repeat_period must lie in'),
    (['--set', 'max_clearance=0.03'],
     "the controller's max_clearance 0.05 m is above the simulator's 0.03 m")])
def test_a_configuration_a_node_would_refuse_ends_the_twin_before_any_bag(
        tmp_path, capsys, argv, problem):
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    impact_mass: -2.0\n', encoding='utf-8')
    bag = tmp_path / 'bag'
    with pytest.raises(SystemExit) as refused:
        parse_arguments([str(params) if a == 'PARAMS' else a for a in argv]
                        + ['--bag', str(bag)])
    assert refused.value.code == 2
    assert problem in capsys.readouterr().err
    assert not bag.exists()


def test_limits_that_agree_start_the_twin():
    options = parse_arguments(['--no-record', '--set', 'max_clearance=0.03',
                               '--controller-set', 'max_clearance=0.03',
                               '--controller-set', 'inertia_clearance=0.03'])
    assert options.commands
    assert parse_arguments(['--no-record', '--no-controller',
                            '--set', 'max_clearance=0.03']).commands


def test_nodes_do_not_import_modules_from_the_working_directory(tmp_path):
    # `python -m` puts the working directory first on sys.path; a planted module there must
    # not run in a node the twin starts.
    (tmp_path / 'planted.py').write_text('raise SystemExit("planted code ran")\n')
    done = subprocess.run([sys.executable, '-m', 'planted'], cwd=tmp_path,
                          env=child_environment(), capture_output=True, text=True)
    assert 'planted code ran' not in done.stderr
    assert 'No module named planted' in done.stderr


def test_command_lines_pass_the_params_file_and_overrides():
    options = parse_arguments(['--duration', '2.5', '--set', 'impact_mass=22',
                               '--real-time-factor', '0', '--namespace', 'rig', '--no-record'])
    (node, argv), (controller, controller_argv) = node_commands(options)
    assert node.name == 'simulator' and controller.name == 'controller'
    # Through entry_points, which ends a node at once on Ctrl-C while its modules load.
    assert controller_argv == [sys.executable, '-m', 'rotor_impact_sim.tools.entry_points',
                               'rotor_impact_sim.nodes.controller', '--ros-args', '-r',
                               '__ns:=/rig']  # its defaults, no --set
    assert argv[:5] == [sys.executable, '-m', 'rotor_impact_sim.tools.entry_points',
                        'rotor_impact_sim.nodes.simulator', '--ros-args']
    assert argv[argv.index('--params-file') + 1] == str(REPOSITORY / 'config' / 'params.yaml')
    assert '__ns:=/rig' in argv
    for assignment in ('impact_mass:=22.0', 'duration:=2.5', 'real_time_factor:=0.0'):
        assert assignment in argv
    with pytest.raises(SystemExit):
        parse_arguments(['--set', 'duration=3'])


def test_controller_settings_and_no_controller():
    options = parse_arguments(['--no-record', '--controller-set', 'mode=extremum_seeking',
                               '--controller-set', 'max_rate=1', '--controller-set',
                               'estimator.half_periods=6'])
    (_, _), (controller, argv) = node_commands(options)
    assert controller.name == 'controller'
    assert argv[-6:] == ['-p', "mode:='extremum_seeking'", '-p', 'max_rate:=1.0',
                         '-p', 'estimator.half_periods:=6']
    names = [node.name for node, _ in node_commands(parse_arguments(['--no-record',
                                                                    '--no-controller']))]
    assert names == ['simulator']
    for bad in (['--controller-set', 'gain=2'], ['--controller-set', 'max_rate=fast'],
                ['--controller-set', 'mode=fixed', '--no-controller']):
        with pytest.raises(SystemExit):
            parse_arguments(['--no-record', *bad])


def test_realtime_priority_sets_every_node_in_the_order_of_what_must_not_be_late(tmp_path):
    options = parse_arguments(['--bag', str(tmp_path / 'run'), '--realtime-priority', '70'])
    priorities = {}
    for node, argv in node_commands(options):
        settings = [argv[index + 1] for index, item in enumerate(argv) if item == '-p']
        priorities[node.name] = [item for item in settings
                                 if item.startswith('realtime_priority:=')]
    assert priorities == {'recorder': ['realtime_priority:=60'],
                          'simulator': ['realtime_priority:=70'],
                          'controller': ['realtime_priority:=65']}
    ordinary = parse_arguments(['--no-record', '--realtime-priority', '0'])
    assert all('realtime_priority:=0' in argv for _, argv in node_commands(ordinary))
    default = parse_arguments(['--no-record'])
    assert not any('realtime_priority' in ' '.join(argv) for _, argv in node_commands(default))


@pytest.mark.parametrize('value', ['100', '-1', 'high'])
def test_a_realtime_priority_out_of_range_is_refused_by_name(capsys, value):
    with pytest.raises(SystemExit) as refused:
        parse_arguments(['--no-record', '--realtime-priority', value])
    assert refused.value.code == 2
    assert '--realtime-priority' in capsys.readouterr().err.strip().splitlines()[-1]


def test_the_recorder_starts_first_with_the_bag_directory(tmp_path):
    options = parse_arguments(['--bag', str(tmp_path / 'run1')])
    (recorder, argv), *_ = node_commands(options)
    assert recorder.name == 'recorder'
    assert argv[-2:] == ['-p', f'output:={tmp_path / "run1"}']
    (tmp_path / 'taken').mkdir()
    with pytest.raises(SystemExit):  # a bag is never overwritten: refused before any start
        parse_arguments(['--bag', str(tmp_path / 'taken')])


@pytest.mark.ros
def test_a_summary_line_that_repeats_the_one_before_is_left_out():
    stream = io.StringIO()
    summaries = SummaryLines(stream)
    for line in ['t = 1 s', 't = 2 s', 't = 2 s', 't = 2 s', 't = 3 s', 't = 2 s']:
        summaries.show(line)
    assert stream.getvalue().splitlines() == ['t = 1 s', 't = 2 s', 't = 3 s', 't = 2 s']


def test_twin_prints_a_live_summary_and_exits_0():
    started = time.monotonic()
    # 4 s of wall clock: room for a DDS discovery that takes a few seconds on a loaded machine.
    # The twin's controller sets the clearances from its schedule at 140 rad/s.
    process = start_twin('--duration', '8', '--real-time-factor', '2',
                         '--namespace', '/twin_summary', '--set', 'excitation_frequency=140')
    code, lines = finish(process, TWIN_TIMEOUT)
    output = '\n'.join(lines)
    assert code == 0, output
    summaries = [SUMMARY_LINE.match(line) for line in lines]
    summaries = [match for match in summaries if match]
    assert len(summaries) >= 2, output
    last = summaries[-1]
    assert float(last.group(1)) == pytest.approx(8.0, abs=0.02)  # ran to --duration
    assert lines.count(last.string) == 1, output  # the end of the run, said once
    # At --real-time-factor, over a whole report period: the last report's covers only what
    # was left of a period when the run ended, a few ticks in tens of milliseconds.
    whole = [match for match in summaries if float(match.group(1)) < 7.5][-1]
    assert float(whole.group(2)) == pytest.approx(2.0, rel=0.1)
    assert 0.0 < float(last.group(3)) < 20.0  # casing p2p [mm]
    from rotor_impact_sim.control import ClearanceSchedule
    scheduled = ClearanceSchedule.from_file(
        REPOSITORY / 'config' / 'clearance_schedule.yaml').clearances(140.0)
    # --set reached the simulator, and the controller's command the stops.
    assert (last.group(5), last.group(6)) == tuple(f'{c * 1e3:.2f}' for c in scheduled)
    assert 'simulator finished' in output
    assert sum("waiting for the simulator's first diagnostics" in line for line in lines) <= 1
    assert time.monotonic() - started < TWIN_TIMEOUT
    bags = list(process.cwd.glob('rotor_impact_sim_*/metadata.yaml'))
    assert len(bags) == 1, output  # the recorder's bag, finalised, where the twin said
    assert f'[twin] bag: {bags[0].parent}' in output


@pytest.mark.ros
def test_twin_stops_its_nodes_on_sigterm_with_exit_code_0():
    process = start_twin('--duration', '0', '--namespace', '/twin_sigterm')
    try:
        deadline = time.monotonic() + TWIN_TIMEOUT
        while not any(SUMMARY_LINE.match(line) for line in process.lines):
            assert process.poll() is None, '\n'.join(process.lines)
            assert time.monotonic() < deadline, '\n'.join(process.lines)
            time.sleep(0.1)
        children = children_of(process.pid)
        assert children, 'the twin has no child processes'
        process.send_signal(signal.SIGTERM)
        code, lines = finish(process, 15.0)
    finally:
        if process.poll() is None:
            process.kill()
    output = '\n'.join(lines)
    assert code == 0, output
    assert 'SIGTERM: stopping' in output
    assert 'Traceback' not in output, output
    for pid in children:
        assert not Path(f'/proc/{pid}').exists() or 'Z' in Path(f'/proc/{pid}/stat').read_text()


@pytest.mark.ros
@pytest.mark.parametrize('moment', ['imports', 'first numba compile'])
def test_ctrl_c_while_the_nodes_load_their_modules_is_a_clean_end(tmp_path, monkeypatch,
                                                                  moment):
    # Beside two busy processes, as on a loaded machine; for the compile, with a numba cache
    # of its own, empty, so that the simulator compiles its model from scratch.
    from rotor_impact_sim.bench.twin import busy_processes
    if moment == 'first numba compile':
        monkeypatch.setenv('NUMBA_CACHE_DIR', str(tmp_path / 'numba_cache'))
    with busy_processes(2):
        process = start_twin('--duration', '0', '--namespace', '/twin_early_stop',
                             '--bag', str(tmp_path / 'bag'))
        try:
            deadline = time.monotonic() + TWIN_TIMEOUT
            while (len(children_of(process.pid)) < 3 if moment == 'imports'  # just started
                   else not any('loading the compiled model' in line for line in process.lines)):
                assert process.poll() is None and time.monotonic() < deadline, process.lines
                time.sleep(0.01)
            process.send_signal(signal.SIGINT)
            code, lines = finish(process, 30.0)
        finally:
            if process.poll() is None:
                process.kill()
    output = '\n'.join(lines)
    assert code == 0, output
    assert 'Traceback' not in output and 'KeyboardInterrupt' not in output, output
    assert 'exit code' not in output and 'killing' not in output, output


CONTROLLER_MODULE = b'rotor_impact_sim.nodes.controller'  # in the command line of its process


@pytest.mark.ros
def test_twin_exits_non_zero_when_a_node_fails():
    # Whatever the twin can check it checks before it starts a node; a node killed from
    # outside is a failure it cannot foresee.
    process = start_twin('--duration', '0', '--namespace', '/twin_failure', '--no-record')
    deadline = time.monotonic() + TWIN_TIMEOUT
    controller = []
    while not controller:
        assert process.poll() is None and time.monotonic() < deadline, process.lines
        controller = [pid for pid in children_of(process.pid)
                      if CONTROLLER_MODULE in Path(f'/proc/{pid}/cmdline').read_bytes()]
        time.sleep(0.1)
    os.kill(controller[0], signal.SIGKILL)
    code, lines = finish(process, TWIN_TIMEOUT)
    output = '\n'.join(lines)
    assert code != 0, output
    assert 'controller failed (killed by SIGKILL)' in output, output


@pytest.mark.ros
def test_nodes_do_not_outlive_a_killed_twin():
    process = start_twin('--duration', '0', '--namespace', '/twin_killed')
    try:
        deadline = time.monotonic() + TWIN_TIMEOUT
        while not children_of(process.pid) or not process.lines:
            assert process.poll() is None and time.monotonic() < deadline, process.lines
            time.sleep(0.1)
        children = children_of(process.pid)
        time.sleep(1.0)
        process.kill()  # no chance to clean up: the children must notice by themselves
        process.wait()
        deadline = time.monotonic() + 10.0
        while any(Path(f'/proc/{pid}').exists() for pid in children):
            assert time.monotonic() < deadline, f'orphaned nodes still running: {children}'
            time.sleep(0.1)
    finally:
        if process.poll() is None:
            process.kill()


@pytest.mark.ros
def test_end_to_end_scenario_runs_the_twin_and_scores_its_bag(tmp_path):
    from rotor_impact_sim.bench import end_to_end
    from rotor_impact_sim.studies.control.scenario import Scenario, scenario_parameters
    scenario = Scenario('short ramp', (1.0, 4.0), (100.0, 110.0), (2.0, 4.0), 'a short ramp')
    params = scenario_parameters()
    argv = end_to_end.twin_command(scenario, params, (0.003, 0.015), None, tmp_path / 'b',
                                   '/e2e')
    assert '--no-controller' in argv and 'upper_clearance=0.003' in argv
    assert 'excitation_profile_times=[1.0, 4.0]' in argv
    run = end_to_end.run_end_to_end('schedule', scenario, params, 0.006, {}, tmp_path, 0)
    log = (tmp_path / 'run_0.log').read_text()
    assert run.exit_code == 0, log
    assert run.expected_states == 2000
    # The simulator waited (start_paused) until the recorder had subscribed: the bag holds the
    # run from its first tick.
    assert run.first_stamp == pytest.approx(1e-3), log
    # Every state the simulator published is in the bag; the rest it skipped and counted.
    assert run.published == run.states_in_bag, (run, log)
    assert run.published + run.skipped_ticks == 4000, (run, log)
    assert 0.0 < run.mean <= run.worst < 0.05
    # The shipped schedule sets the stops apart at 100-110 rad/s, and the twin shows it.
    pairs = [tuple(map(float, m.groups()[-2:])) for m in map(SUMMARY_LINE.match,
                                                             log.splitlines()) if m]
    assert any(abs(upper - lower) > 5.0 for upper, lower in pairs), pairs
    text = end_to_end.markdown(scenario, [{'label': 'schedule', 'in_process_mean': run.mean,
                                           'in_process_worst': run.worst,
                                           'in_process_worst_end': run.worst_end,
                                           'end_to_end': run}], 1.0)
    assert f'| schedule | {run.mean * 1e3:.3f} | {run.worst * 1e3:.3f} |' in text


def test_a_plant_that_is_not_the_model_reaches_the_twin_and_has_its_own_section():
    from rotor_impact_sim.bench import end_to_end
    from rotor_impact_sim.studies.control.plants import PLANTS
    from rotor_impact_sim.studies.control.scenario import scenario_parameters, SCENARIOS
    plant = PLANTS['k_1 +10 %']
    params = plant.parameters(scenario_parameters())
    scenario = SCENARIOS['ramp']
    argv = end_to_end.twin_command(scenario, params, 0.006, {}, plant=plant)
    assert f'suspension_stiffness={params.suspension_stiffness!r}' in argv
    assert params.suspension_stiffness == pytest.approx(1.65e6)
    assert not any(a.startswith('suspension_stiffness=')
                   for a in end_to_end.twin_command(scenario, params, 0.006, {}))

    def row(plant_name, label, mean, worst):
        run = end_to_end.EndToEndRun(label, mean, worst, 20.0, 60000, 60000, 75.0, 0, 70000,
                                     1e-3, 0, 70000)
        return {'plant': plant_name, 'label': label, 'in_process_mean': mean,
                'in_process_worst': worst, 'in_process_worst_end': 20.0, 'end_to_end': run}

    rows = [row('nominal', 'schedule', 1.9e-3, 6.9e-3), row('nominal', 'fixed 8 mm', 6e-3, 1e-2),
            row('k_1 +10 %', 'schedule', 2.4e-3, 7.2e-3),
            row('k_1 +10 %', 'schedule, not adaptive', 3.5e-3, 1.7e-2),
            row('k_1 +10 %', 'fixed 6 mm', 5.2e-3, 1.4e-2),
            row('k_1 +10 %', 'fixed 8 mm', 6e-3, 7.0e-3)]
    text = end_to_end.markdown(scenario, rows, 1.0)
    nominal, other = text.split('## A machine that is not the model: k_1 +10 %')
    assert 'suspension_stiffness x 1.1' in other
    assert '| schedule, not adaptive | 3.500 | 17.000 |' in other and 'not adaptive' not in nominal
    assert 'End to end, the schedule beats the best fixed clearances in both numbers: yes.' \
        in nominal
    # On the plant a fixed 8 mm has the lower worst window: the verdict says so.
    assert ('End to end on k_1 +10 %, the schedule beats the best fixed clearances in both '
            'numbers: NO.') in other
    assert ('End to end on k_1 +10 %, the adaptation lowers both numbers of the schedule as '
            'computed: yes.') in other


def test_the_default_parameters_file_is_found_without_an_ament_environment(monkeypatch):
    from rotor_impact_sim.core import config
    from rotor_impact_sim.tools import twin_parameters
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    # As if installed: no source checkout beside the module, so the ament index is asked.
    monkeypatch.setattr(config, '__file__', '/nonexistent/rotor_impact_sim/core/config.py')
    found = twin_parameters.default_params_file()
    # The venv is a pip install: its share/ holds the file (AMENT_PREFIX_PATH or not).
    installed = Path(sys.prefix) / 'share' / 'rotor_impact_sim' / 'config' / 'params.yaml'
    assert found == (str(installed) if installed.is_file() else None)


def test_shared_files_come_from_the_source_checkout_the_code_runs_from(tmp_path, monkeypatch):
    from rotor_impact_sim.core import config
    module = tmp_path / 'rotor_impact_sim' / 'core' / 'config.py'
    (tmp_path / 'config').mkdir()
    (tmp_path / 'config' / 'params.yaml').write_text('{}\n')
    monkeypatch.setattr(config, '__file__', str(module))
    assert config.share_file('config/params.yaml') == tmp_path / 'config' / 'params.yaml'
    with pytest.raises(FileNotFoundError, match=re.escape(
            'config/missing.yaml not found in: ' + str(tmp_path / 'config' / 'missing.yaml'))):
        config.share_file('config/missing.yaml')


def test_a_child_a_signal_ended_is_said_to_be_killed_not_to_have_a_negative_exit_code():
    from rotor_impact_sim.tools.twin import how_it_ended
    assert how_it_ended(-9) == 'killed by SIGKILL'
    assert how_it_ended(-15) == 'killed by SIGTERM'
    assert how_it_ended(-200) == 'killed by signal 200'
    assert how_it_ended(2) == 'exit code 2'


def test_published_ticks_are_read_from_the_simulators_last_line():
    from rotor_impact_sim.bench.end_to_end import published_ticks
    log = ('[INFO] [1.0] [s.simulator]: running: real_time_factor 1\n'
           '[INFO] [2.0] [s.simulator]: duration reached at t = 70.000000 s: exiting (69389 '
           'ticks published, 611 skipped)\n[twin] simulator finished\n')
    assert published_ticks(log) == (69389, 611)
    assert published_ticks('[twin] simulator failed (exit code 1)\n') is None


@pytest.mark.ros
def test_two_namespaced_twins_started_together_each_record_their_own(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from rotor_impact_sim.bag import BagReader
    twins = {namespace: start_twin('--duration', '2', '--namespace', namespace,
                                   '--no-controller', cwd=str(tmp_path))
             for namespace in ('/rig_a', '/rig_b')}
    for namespace, process in twins.items():
        code, lines = finish(process, TWIN_TIMEOUT)
        assert code == 0, '\n'.join(lines)
    bags = {path.name: path for path in tmp_path.glob('rotor_impact_sim_*') if path.is_dir()}
    assert len(bags) == 2, sorted(bags)
    for namespace, other in (('/rig_a', '/rig_b'), ('/rig_b', '/rig_a')):
        prefix = f'rotor_impact_sim_{namespace.strip("/")}_'
        [name] = [name for name in bags if name.startswith(prefix)]
        with BagReader(str(bags[name])) as bag:
            recorded = set(bag.topics)
            assert f'{namespace}/casing/state' in recorded, recorded
            assert not any(topic.startswith(other + '/') for topic in recorded), recorded
            assert '/diagnostics' in recorded and f'{namespace}/diagnostics' not in recorded
            statuses = {status.name: status.hardware_id
                        for message in bag.messages(['/diagnostics'])
                        for status in deserialize_message(message.data,
                                                          DiagnosticArray).status}
        assert statuses[f'{namespace}/simulator: simulation'] == 'rotor_impact_sim' + namespace


class Seconds:
    """A clock that moves only when the test says."""

    def __init__(self):
        self.t = 50.0

    def __call__(self):
        return self.t


OWN = ['/rig/simulator']
NAMED = ['/rig/simulator', '/rig/simulator']
HALF_NAMED = sorted(['/rig/simulator', UNNAMED_PUBLISHER])


def test_another_publisher_in_the_first_seconds_ends_the_twin_once_it_is_named():
    clock = Seconds()
    watch = NamespaceWatch(clock)
    assert watch.look(OWN, holding=False) is None
    clock.t += 1.0
    assert watch.look(HALF_NAMED, holding=False) is None
    clock.t += NAME_WAIT / 2
    assert watch.look(NAMED, holding=False) == NamespaceWatch.REFUSE


def test_a_publisher_left_unnamed_ends_the_twin_after_the_name_wait():
    clock = Seconds()
    watch = NamespaceWatch(clock)
    assert watch.look(HALF_NAMED, holding=False) is None
    clock.t += NAME_WAIT * 0.99
    assert watch.look(HALF_NAMED, holding=False) is None
    clock.t += NAME_WAIT * 0.02
    assert watch.look(HALF_NAMED, holding=False) == NamespaceWatch.REFUSE


def test_a_crowding_seen_in_the_first_seconds_ends_the_twin_though_named_later():
    clock = Seconds()
    watch = NamespaceWatch(clock)
    clock.t += NAMESPACE_CHECK - 0.1
    assert watch.look(HALF_NAMED, holding=False) is None
    clock.t += 1.0
    assert not watch.checking()
    assert watch.look(NAMED, holding=False) == NamespaceWatch.REFUSE


def test_later_publishers_are_told_of_once_per_set_unless_the_twin_holds_its_simulator():
    clock = Seconds()
    watch = NamespaceWatch(clock)
    assert watch.checking()
    clock.t += NAMESPACE_CHECK
    assert not watch.checking()
    assert watch.look(NAMED, holding=False) == NamespaceWatch.WARN
    assert watch.look(NAMED, holding=False) is None
    third = NAMED + ['/rig/replay']
    assert watch.look(third, holding=False) == NamespaceWatch.WARN
    assert watch.look(OWN, holding=False) is None
    assert watch.look(NAMED, holding=False) == NamespaceWatch.WARN  # back again: told again
    assert watch.look(OWN, holding=True) is None
    assert watch.look(NAMED, holding=True) == NamespaceWatch.REFUSE


def refusal(lines, namespace):
    """Return the line of a twin that ended because its namespace is in use (or fail)."""
    [line] = [line for line in lines if f"[twin] namespace '{namespace}' is in use: " in line]
    assert f'{namespace}/simulator' in line and 'publish its casing/state' in line, line
    return line


@pytest.mark.ros
def test_twins_started_together_in_one_namespace_end_saying_so_and_none_waits_for_ever(
        tmp_path):
    # The second starts while the first holds its simulator: its resume can reach only the
    # first's, which may end before the two are seen together. Each that sees both ends
    # saying so; one that does not runs alone. 15 s, so that on a busy machine, where each
    # takes seconds to load, the two runs surely overlap.
    twins = []
    for name in ('first', 'second'):
        (tmp_path / name).mkdir()
        twins.append(start_twin('--duration', '15', '--namespace', '/crowded_rig',
                                cwd=str(tmp_path / name)))
        time.sleep(1.0)
    codes = []
    for process in twins:
        code, lines = finish(process, TWIN_TIMEOUT)
        output = '\n'.join(lines)
        assert code in (0, 2) and 'Traceback' not in output, output
        if code == 2:
            refusal(lines, '/crowded_rig')
        else:
            assert 'simulator finished' in output, output
        codes.append(code)
    assert 2 in codes


@pytest.mark.ros
def test_a_second_twin_in_a_namespace_in_use_ends_saying_so_and_the_first_runs_on(tmp_path):
    from rotor_impact_sim.bag import BagReader, read_joint_states
    (tmp_path / 'first').mkdir()
    (tmp_path / 'second').mkdir()
    # The first runs until it is stopped: however long the second takes to start on a busy
    # machine, the two overlap.
    first = start_twin('--duration', '0', '--namespace', '/shared_rig',
                       cwd=str(tmp_path / 'first'))

    def simulated():  # s the first twin has run (at real time: less than it has been up)
        times = [float(match.group(1)) for match in map(SUMMARY_LINE.match, first.lines)
                 if match]
        return times[-1] if times else 0.0
    try:
        assert wait_for(lambda: simulated() > NAMESPACE_CHECK or first.poll() is not None,
                        TWIN_TIMEOUT), '\n'.join(first.lines)
        second = start_twin('--duration', '10', '--namespace', '/shared_rig',
                            cwd=str(tmp_path / 'second'))
        code, lines = finish(second, TWIN_TIMEOUT)
        first_ran = simulated()
    finally:
        if first.poll() is None:
            first.send_signal(signal.SIGINT)
        first_code, first_lines = finish(first, TWIN_TIMEOUT)
    output = '\n'.join(lines)
    assert code == 2 and 'Traceback' not in output, output
    refusal(lines, '/shared_rig')
    # The first may or may not see the second's simulator before it goes: it runs on.
    assert first_code == 0, '\n'.join(first_lines)
    [bag] = (tmp_path / 'first').glob('rotor_impact_sim_*')
    casing = read_joint_states(str(bag))['/shared_rig/casing/state'].joint('casing')
    assert casing.t[-1] >= first_ran > NAMESPACE_CHECK
    with BagReader(str(bag)) as reader:  # one publisher's sequence numbers, none twice
        sequences = [m.sequence for m in reader.messages(['/shared_rig/casing/state'])]
    assert len(set(sequences)) == len(sequences) == len(casing.t)
