"""`rotor-impact-twin`: start the whole digital twin with one command, without ros2 launch.

For machines with only the pip-installed ROS 2 wheels (no ros2cli, no launch). It starts every
node of the twin as a child process (see NODE_PROCESSES: the recorder unless --no-record, the
simulator, the controller unless --no-controller, with --controller-set for its parameters,
and with --foxglove the Foxglove relay, on --foxglove-address:--foxglove-port; with --shadow
the shadow node in <namespace>/shadow, following the simulator with the same model: --params
and the model's --set values).
When it records, the simulator starts paused (start_paused) and the twin resumes it once the
recorder has subscribed to its states, so that the bag holds the run from the first tick. It
prints a one-line summary once a second (one line, wrapped here):

    t = 3.00 s | RTF 1.00 | casing p2p 0.910 mm (last 1 s) | impacts 30.0/s
    | c_1 6.00 mm, c_2 6.00 mm

(simulated time, achieved real-time factor, peak-to-peak casing displacement over the states
published in the last second of wall clock, i.e. the last simulated second at real time,
contact onsets per simulated second, clearances in force). All of it comes from the
simulator's 1-Hz diagnostics and clearance/state: the twin reads none of the 1-kHz states, so
that watching costs next to nothing. Its executor (a SingleThreadedExecutor, which leaves the
twin's own SIGINT / SIGTERM handling alone) is spun only a few times a second.

One twin per namespace: its nodes' names, topics and services are the same in every twin, so
two in one namespace would command each other's stops, record each other's states and resume
each other's simulator. A twin that finds another publisher of its namespace's casing/state
while it holds its simulator or in its first NAMESPACE_CHECK seconds says so and ends (exit
code 2); one that finds it later warns naming the publishers and runs on. It resumes its
simulator once a simulator has reported that it waits (paused), by when its own is in the
graph, unless another twin was holding its simulator meanwhile: then the resume can have
reached only the other's, and the other may end (the same window) before both are seen
together. So, in that window, a simulator first heard after the resume that still reports
only 'paused' is asked again, once a second: the twin never waits for ever.

It ends when the simulator reaches --duration (exit code 0), on Ctrl-C or SIGTERM (children are
stopped with SIGINT, then killed if they do not end within STOP_TIMEOUT; exit code 0 if they
all ended cleanly), or when any child fails (the others are stopped; exit code non-zero). The
Foxglove relay is the exception: it only shows the twin, so when it cannot start (its port in
use, say) it says why in one line and the twin runs on without it.
"""

import argparse
from dataclasses import dataclass
import math
import os
from pathlib import Path
import signal
import sys
import time
from typing import List, Optional

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rotor_impact_sim.core import ParameterError
from rotor_impact_sim.core.command_line import entry_point, EXIT_STOPPED, EXIT_USAGE
from rotor_impact_sim.core.config import read_ros_parameters
from rotor_impact_sim.core.processes import spawn
from rotor_impact_sim.core.text import excerpt
from rotor_impact_sim.interface import topics
from rotor_impact_sim.interface.scheduling_parameters import (DEFAULT_PRIORITIES, twin_priorities,
                                                              TWIN_PRIORITY_STEP)
from rotor_impact_sim.interface.simulator_parameters import MODEL_PARAMETER_NAMES
from rotor_impact_sim.live.relay import (check_address, check_port, DEFAULT_ADDRESS, DEFAULT_PORT,
                                         RelayConfigurationError)
from rotor_impact_sim.nodes.ros_start import StopRequest
from rotor_impact_sim.tools.twin_monitor import NamespaceWatch, SummaryLines, TwinMonitor
from rotor_impact_sim.tools.twin_parameters import (check_controller_configuration,
                                                    check_simulator_configuration,
                                                    default_params_file, ros_argument,
                                                    typed_assignment)
import yaml

STOP_TIMEOUT = 5.0  # s a child gets to end after SIGINT before it is killed
RECORDER_WAIT = 20.0  # s the paused simulator waits for the recorder's subscriptions
SUMMARY_PERIOD = 1.0  # s of wall clock between summary lines
LOOP_PERIOD = 0.25  # s at most between looks at the signals and the children
HOLD_POLL = 0.05  # s between looks at the recorder's subscriptions while the simulator waits
FINAL_REPORT_WAIT = 0.2  # s the twin listens after the end for the simulator's last report


@dataclass(frozen=True)
class NodeProcess:
    """One node of the twin: `python -m rotor_impact_sim.tools.entry_points <module> ...`."""

    name: str
    module: str
    takes_parameters: bool = True
    optional: bool = False  # its end, even a failure, leaves the twin running


# The nodes of the twin, in start order (stopped in reverse order: the recorder last, so the
# bag holds everything the others published).
NODE_PROCESSES = (
    NodeProcess('recorder', 'rotor_impact_sim.nodes.recorder', takes_parameters=False),
    NodeProcess('simulator', 'rotor_impact_sim.nodes.simulator'),
    # The controller runs with its built-in defaults (= config/controller.yaml) and
    # --controller-set; --params and --set are the simulator's.
    NodeProcess('controller', 'rotor_impact_sim.nodes.controller', takes_parameters=False),
    NodeProcess('foxglove_relay', 'rotor_impact_sim.nodes.foxglove_relay',
                takes_parameters=False, optional=True),
    # It only watches the machine, as the relay only shows it: its end leaves the twin running.
    NodeProcess('shadow', 'rotor_impact_sim.nodes.shadow', takes_parameters=False,
                optional=True),
)


def node_commands(options: argparse.Namespace) -> list:
    """Return [(NodeProcess, argv)] for every node of the twin, from the parsed options."""
    parameter_arguments = []
    if options.params:
        parameter_arguments += ['--params-file', options.params]
    overrides = list(options.set or [])
    if any(item.partition('=')[0].strip() == 'duration' for item in overrides):
        raise ValueError('set the duration with --duration, not --set duration=...')
    overrides.append(f'duration={options.duration}')
    if options.hold_for_recorder:
        overrides.append('start_paused=true')
    if options.real_time_factor is not None:
        overrides.append(f'real_time_factor={options.real_time_factor}')
    simulator_overrides = dict(map(typed_assignment, overrides))
    for name, value in simulator_overrides.items():
        parameter_arguments += ['-p', ros_argument(name, value)]
    simulator_values = check_simulator_configuration(options.params, simulator_overrides,
                                                     options.namespace)
    own_arguments = {'recorder': ['-p', f'output:={options.bag}'],
                     'foxglove_relay': ['-p', f'port:={options.foxglove_port}',
                                        '-p', f'address:={options.foxglove_address}']}
    if options.shadow:
        # The simulator's model, nothing of its run: the shadow declares only the model's.
        own_arguments['shadow'] = (
            (['--params-file', options.params] if options.params else [])
            + [argument for name, value in simulator_overrides.items()
               if name in MODEL_PARAMETER_NAMES for argument in ('-p', ros_argument(name, value))]
            + ['-p', f'machine_namespace:={topics.absolute_namespace(options.namespace or "/")}'])
    if options.realtime_priority is not None:
        for name, priority in twin_priorities(options.realtime_priority).items():
            own_arguments.setdefault(name, []).extend(['-p', f'realtime_priority:={priority}'])
    if not options.no_controller:
        from rotor_impact_sim.nodes.controller_parameters import \
            default_parameter_values as controller_defaults
        defaults = controller_defaults()
        controller_overrides = dict(
            typed_assignment(assignment, defaults, '--controller-set')
            for assignment in options.controller_set or [])
        check_controller_configuration(controller_overrides, simulator_values)
        own_arguments.setdefault('controller', []).extend(
            argument for name, value in controller_overrides.items()
            for argument in ('-p', ros_argument(name, value)))
    commands = []
    for node in NODE_PROCESSES:
        if node.name == 'recorder' and options.bag is None:
            continue  # --no-record
        if node.name == 'controller' and options.no_controller:
            continue
        if node.name == 'foxglove_relay' and not options.foxglove:
            continue
        if node.name == 'shadow' and not options.shadow:
            continue
        # Through entry_points: a Ctrl-C during the node's imports is a clean end too.
        argv = [sys.executable, '-m', 'rotor_impact_sim.tools.entry_points', node.module,
                '--ros-args']
        if node.name == 'shadow':
            argv += ['-r', f'__ns:={options.namespace.rstrip("/")}/shadow']
        elif options.namespace:
            argv += ['-r', f'__ns:={options.namespace}']
        if node.takes_parameters:
            argv += parameter_arguments
        argv += own_arguments.get(node.name, [])
        commands.append((node, argv))
    return commands


def child_environment() -> dict:
    """Return the environment for the children: ours, with this package surely importable.

    PYTHONSAFEPATH: `python -m` would otherwise put the working directory first on sys.path,
    and a file there named like a module (a message package the recorder imports, say) would
    run in place of the real one.
    """
    environment = dict(os.environ)
    environment['PYTHONSAFEPATH'] = '1'
    package_parent = str(Path(__file__).resolve().parent.parent)
    paths = [p for p in environment.get('PYTHONPATH', '').split(os.pathsep) if p]
    if package_parent not in paths:
        environment['PYTHONPATH'] = os.pathsep.join([package_parent] + paths)
    return environment


def _stop_children(children):
    """SIGINT every running child (last started first), kill those that do not end in time.

    SIGINT is sent again every LOOP_PERIOD to every child still running: one still loading its
    modules ignores it (_prepare_child) until it has its own handler.
    """
    deadline = time.monotonic() + STOP_TIMEOUT
    running = [(node, process) for node, process in reversed(children)
               if process.poll() is None]
    while running and time.monotonic() < deadline:
        for _, process in running:
            process.send_signal(signal.SIGINT)
        end = min(deadline, time.monotonic() + LOOP_PERIOD)
        while running and time.monotonic() < end:
            time.sleep(HOLD_POLL)
            running = [(node, process) for node, process in running if process.poll() is None]
    for node, process in running:
        print(f'[twin] {node.name} did not stop within {STOP_TIMEOUT:g} s: killing it',
              file=sys.stderr, flush=True)
        process.kill()
        process.wait()


def parse_arguments(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Command-line options of rotor-impact-twin."""
    parser = argparse.ArgumentParser(
        prog='rotor-impact-twin',
        description='Start the rotor impact-damper digital twin and print a live summary.')
    parser.add_argument('--duration', type=float, default=10.0,
                        help='simulated seconds to run, 0 = until Ctrl-C (default 10)')
    parser.add_argument('--params', metavar='FILE', default=None,
                        help="ROS parameter file (default: the package's config/params.yaml)")
    parser.add_argument('--set', action='append', metavar='NAME=VALUE',
                        help='override one parameter, e.g. --set impact_mass=22 (repeatable)')
    parser.add_argument('--real-time-factor', type=float, default=None,
                        help='simulated seconds per wall-clock second, 0 = as fast as possible')
    parser.add_argument('--namespace', default='',
                        help='ROS namespace for all nodes of the twin (default: none)')
    parser.add_argument('--bag', metavar='DIR', default=None,
                        help='bag directory to record into, must not exist (default: '
                             'rotor_impact_sim[_<namespace>]_<date>-<time> in the working '
                             'directory)')
    parser.add_argument('--no-record', action='store_true', help='do not record a bag')
    parser.add_argument('--controller-set', action='append', metavar='NAME=VALUE',
                        help='set one controller parameter, e.g. --controller-set '
                        'mode=extremum_seeking (repeatable)')
    parser.add_argument('--no-controller', action='store_true',
                        help='run without the controller (the clearances stay as set)')
    parser.add_argument('--realtime-priority', type=int, default=None, metavar='N',
                        help='SCHED_FIFO priority of the simulator, where the system permits '
                             f'it; the controller and the recorder {TWIN_PRIORITY_STEP} and '
                             f'{2 * TWIN_PRIORITY_STEP} lower; 0 = ordinary scheduling '
                             "(default: each node's own, "
                             + ', '.join(f'{name} {priority}'
                                         for name, priority in DEFAULT_PRIORITIES.items())
                             + ')')
    parser.add_argument('--shadow', action='store_true',
                        help='also start the shadow node in <namespace>/shadow: the model '
                             'beside the simulator, following its measurements (docs/shadow.md)')
    parser.add_argument('--foxglove', action='store_true',
                        help='also start the Foxglove relay: the twin live in Foxglove at '
                             f'ws://{DEFAULT_ADDRESS}:{DEFAULT_PORT} (Open connection, '
                             'Foxglove WebSocket)')
    parser.add_argument('--foxglove-port', type=int, default=None, metavar='PORT',
                        help=f'TCP port of the Foxglove relay (default {DEFAULT_PORT}; '
                             'implies --foxglove)')
    parser.add_argument('--foxglove-address', default=None, metavar='ADDRESS',
                        help=f'address the Foxglove relay listens on (default {DEFAULT_ADDRESS}:'
                             ' this machine only; 0.0.0.0: every interface; implies --foxglove)')
    options = parser.parse_args(argv)
    if options.no_controller and options.controller_set:
        parser.error('--controller-set and --no-controller exclude each other')
    if options.namespace:
        try:
            options.namespace = topics.absolute_namespace(options.namespace)
        except ValueError as error:
            parser.error(f'--namespace: {error}')
    # Recording: the simulator starts paused and the twin resumes it once the recorder has
    # subscribed to its states, so that the bag holds the run from t = 0. Unless the user
    # asked for start_paused, whose choice it then is to resume.
    asked_paused = any(item.partition('=')[0].strip() == 'start_paused'
                       for item in options.set or [])
    options.hold_for_recorder = not options.no_record and not asked_paused
    if options.no_record:
        options.bag = None
    else:
        from rotor_impact_sim.bag import (BagPathError, default_bag_directory,
                                          validate_output_directory)
        if options.bag is None:
            options.bag = default_bag_directory(options.namespace or '/')
        try:
            options.bag = str(validate_output_directory(options.bag))
        except BagPathError as error:
            parser.error(f'--bag: {error}')
    if options.realtime_priority is not None and not 0 <= options.realtime_priority <= 99:
        parser.error(f'--realtime-priority must be 0 (ordinary scheduling) or 1-99, got '
                     f'{options.realtime_priority}')
    if not (math.isfinite(options.duration) and options.duration >= 0.0):
        parser.error(f'--duration must be >= 0 s, got {options.duration}')
    if options.params is None:
        options.params = default_params_file()
    else:
        # Refused here, before any process starts or any bag is made; the simulator would
        # refuse it too, but only after the recorder had begun a bag of nothing.
        try:
            read_ros_parameters(options.params)
        except FileNotFoundError:
            parser.error(f'--params: no such file {excerpt(options.params)}')
        except (OSError, UnicodeDecodeError, yaml.YAMLError, ParameterError) as error:
            text = ' '.join(str(error).split())
            parser.error(f'--params: {text}' if options.params in text
                         else f'--params: {options.params}: {text}')
    options.foxglove = (options.foxglove or options.foxglove_port is not None
                        or options.foxglove_address is not None)
    for option, check, default in (('port', check_port, DEFAULT_PORT),
                                   ('address', check_address, DEFAULT_ADDRESS)):
        value = getattr(options, f'foxglove_{option}')
        try:
            setattr(options, f'foxglove_{option}', check(default if value is None else value))
        except RelayConfigurationError as error:
            parser.error(f'--foxglove-{option}: {error}')
    try:
        options.commands = node_commands(options)
    except ValueError as error:
        parser.error(str(error))
    return options


def how_it_ended(returncode: int) -> str:
    """Return 'exit code 2' or, for a child a signal ended, 'killed by SIGKILL'."""
    if returncode < 0:
        try:
            return f'killed by {signal.Signals(-returncode).name}'
        except ValueError:
            return f'killed by signal {-returncode}'
    return f'exit code {returncode}'


def _prepare_child():
    """Run in each child before exec (after processes.spawn's SIGTERM-when-the-twin-dies).

    A node installs its own SIGINT handler once its modules are loaded (ros_start.StopRequest),
    a second or more after its start; a SIGINT before that would end it in a KeyboardInterrupt
    traceback and exit code -2. Ignored, it stays ignored across exec until then, and
    _stop_children repeats it.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def start_children(commands: list) -> list:
    """Start every node process; return [(NodeProcess, Popen)].

    Called before rclpy starts any thread: preexec_fn is only safe in a single-threaded parent.
    Each child gets a session of its own so that a Ctrl-C in the terminal reaches the twin
    only, which then stops the children in order.
    """
    return [(node, spawn(argv, env=child_environment(), start_new_session=True,
                         before_exec=_prepare_child))
            for node, argv in commands]


@entry_point('rotor-impact-twin', EXIT_STOPPED)
def main(argv: Optional[List[str]] = None) -> int:
    """Run the twin; return 0 after a clean end, non-zero if a node failed."""
    options = parse_arguments(argv)
    stop = StopRequest()
    previous_handlers = stop.install()
    print(f'[twin] parameters: {options.params or "built-in defaults"}; duration '
          f'{options.duration:g} s (0 = until Ctrl-C)', flush=True)
    children = start_children(options.commands)
    exit_code = 0
    monitor = None
    summaries = SummaryLines()
    executor = None
    try:
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        monitor = TwinMonitor(options.namespace)
        executor = SingleThreadedExecutor()
        executor.add_node(monitor)
        next_summary = time.monotonic() + SUMMARY_PERIOD
        said_waiting = False
        left = set()  # optional nodes that have ended (and been reported)
        hold_until = time.monotonic() + RECORDER_WAIT if options.hold_for_recorder else None
        watch = NamespaceWatch()
        while stop.signal is None:
            # Python runs the signal handler only when the wait returns: LOOP_PERIOD bounds it.
            longest = HOLD_POLL if hold_until is not None else LOOP_PERIOD
            executor.spin_once(timeout_sec=min(longest,
                                               max(0.0, next_summary - time.monotonic())))
            publishers = monitor.state_publishers()
            verdict = watch.look(publishers, holding=hold_until is not None)
            if verdict == watch.REFUSE:
                print(f"[twin] namespace '{options.namespace or '/'}' is in use: "
                      f'{", ".join(publishers)} publish its casing/state (another twin, '
                      'simulator or replay publishes there), and two twins in one namespace '
                      'mix their states, commands and bags; start this one with --namespace '
                      'NAME', file=sys.stderr, flush=True)
                exit_code = EXIT_USAGE
                break
            if verdict == watch.WARN:
                print(f'[twin] {", ".join(publishers)} publish casing/state in this '
                      "twin's namespace: the summary, the controller and the bag mix "
                      'their states', file=sys.stderr, flush=True)
            if hold_until is None and watch.checking():
                monitor.resume_latecomer()
            if hold_until is not None:
                ready = monitor.recorder_subscribed()
                if (monitor.simulator_waiting and (ready or time.monotonic() > hold_until)
                        and monitor.resume_simulator()):
                    if not ready:
                        print(f'[twin] the recorder did not subscribe within {RECORDER_WAIT:g}'
                              ' s: starting the simulation anyway', file=sys.stderr, flush=True)
                    hold_until = None
            if time.monotonic() >= next_summary:
                next_summary += SUMMARY_PERIOD
                if monitor.diagnostics:
                    summaries.show(monitor.summary())
                elif not said_waiting:  # once: the first start compiles for a while
                    print(f"[twin] waiting for the simulator's first diagnostics on "
                          f'{topics.DIAGNOSTICS}: it loads its compiled model first (the first '
                          'start after an install compiles it, about 15-30 s; later starts '
                          'take a second or two)', flush=True)
                    said_waiting = True
            for node, process in children:
                if node.optional and node not in left and process.poll() is not None:
                    left.add(node)
                    print(f'[twin] {node.name} ended ({how_it_ended(process.returncode)}); the '
                          'twin runs on without it', file=sys.stderr, flush=True)
            ended = [(node, process.returncode) for node, process in children
                     if not node.optional and process.poll() is not None]
            if ended:
                failed = [(node, code) for node, code in ended if code != 0]
                for node, code in failed:
                    print(f'[twin] {node.name} failed ({how_it_ended(code)})',
                          file=sys.stderr, flush=True)
                    exit_code = code if code > 0 else 1
                if not failed:
                    print(f'[twin] {ended[0][0].name} finished', flush=True)
                break
        if stop.signal is not None:
            print(f'[twin] {signal.Signals(stop.signal).name}: stopping', flush=True)
        end = time.monotonic() + FINAL_REPORT_WAIT
        while time.monotonic() < end:  # the simulator's report of its end is on its way
            executor.spin_once(timeout_sec=0.05)
    finally:
        _stop_children(children)
        for node, process in children:
            if exit_code == 0 and process.returncode != 0 and not node.optional:
                print(f'[twin] {node.name} ended with exit code {process.returncode}',
                      file=sys.stderr, flush=True)
                exit_code = process.returncode if process.returncode > 0 else 1
        if executor is not None:
            executor.shutdown()  # now, not in its finaliser once the context is gone
        if monitor is not None:
            summaries.show(monitor.summary())
            for line in monitor.final_lines():
                print(line, flush=True)
            monitor.destroy_node()
        if options.bag is not None and Path(options.bag).is_dir():
            print(f'[twin] bag: {options.bag} (replay {options.bag}; analyze bag '
                  f'{options.bag}; after a crash: rotor-impact-bag-repair {options.bag})',
                  flush=True)
        rclpy.try_shutdown()
        for signum, handler in previous_handlers.items():
            signal.signal(signum, handler)
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
