"""`rotor-impact-twin`: start the whole digital twin with one command, without ros2 launch.

For machines with only the pip-installed ROS 2 wheels (no ros2cli, no launch). It starts every
node of the twin as a child process (see NODE_PROCESSES: the recorder unless --no-record, the
simulator, the controller unless --no-controller, with --controller-set for its parameters,
and with --foxglove the Foxglove relay, on --foxglove-address:--foxglove-port).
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
from typing import Callable, Optional, TextIO

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool
import yaml

from . import ros_conversions as conv
from . import simulator_node, topics
from .command_line import entry_point, EXIT_STOPPED, EXIT_USAGE
from .core import ParameterError
from .core.config import read_ros_parameters, share_file
from .core.parameters import is_subnormal, SMALLEST_NORMAL
from .core.realtime import PAUSED
from .core.text import excerpt
from .foxglove_relay import (check_address, check_port, DEFAULT_ADDRESS, DEFAULT_PORT,
                             RelayConfigurationError)
from .processes import spawn
from .ros_start import StopRequest
from .scheduling_parameters import DEFAULT_PRIORITIES, twin_priorities, TWIN_PRIORITY_STEP
from .simulator_parameters import configuration_from, default_parameter_values

STOP_TIMEOUT = 5.0  # s a child gets to end after SIGINT before it is killed
RECORDER_WAIT = 20.0  # s the paused simulator waits for the recorder's subscriptions
# s from the start in which another publisher of the namespace's casing/state ends the twin:
# its own simulator's node is in the graph by then (it is made before the model is loaded).
NAMESPACE_CHECK = 20.0
RECORDER_NODE = 'recorder'  # the recorder's node name (recorder_node.NODE_NAME)
SUMMARY_PERIOD = 1.0  # s of wall clock between summary lines
P2P_WINDOW = simulator_node.DIAGNOSTICS_PERIOD  # s of wall clock each casing_p2p_m covers
LOOP_PERIOD = 0.25  # s at most between looks at the signals and the children
HOLD_POLL = 0.05  # s between looks at the recorder's subscriptions while the simulator waits
HOLD_REPEAT = 1.0  # s between repeated resume requests to a simulator still waiting
FINAL_REPORT_WAIT = 0.2  # s the twin listens after the end for the simulator's last report
# s a second publisher of casing/state may stay unnamed before the twin speaks of it: the graph
# learns a node's name a moment after its endpoints, and later still on a busy machine.
NAME_WAIT = 3.0


@dataclass(frozen=True)
class NodeProcess:
    """One node of the twin, run as `python -m rotor_impact_sim.entry_points <module> ...`."""

    name: str
    module: str
    takes_parameters: bool = True
    optional: bool = False  # its end, even a failure, leaves the twin running


# The nodes of the twin, in start order (stopped in reverse order: the recorder last, so the
# bag holds everything the others published).
NODE_PROCESSES = (
    NodeProcess('recorder', 'rotor_impact_sim.recorder_node', takes_parameters=False),
    NodeProcess('simulator', 'rotor_impact_sim.simulator_node'),
    # The controller runs with its built-in defaults (= config/controller.yaml) and
    # --controller-set; --params and --set are the simulator's.
    NodeProcess('controller', 'rotor_impact_sim.controller_node', takes_parameters=False),
    NodeProcess('foxglove_relay', 'rotor_impact_sim.foxglove_relay_node',
                takes_parameters=False, optional=True),
)


def default_params_file():
    """Return config/params.yaml as share_file finds it, or None if it is nowhere."""
    try:
        return str(share_file(os.path.join('config', 'params.yaml')))
    except FileNotFoundError:
        return None


def typed_assignment(assignment, defaults=None, option='--set'):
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


def ros_parameter_argument(assignment, defaults=None, option='--set'):
    """Turn 'name=value' into the ROS argument 'name:=value' typed like the parameter.

    rcl reads the value as YAML, so floats keep their decimal point or exponent, lists are
    written out, and a string is quoted: rcl's own typing would read 'N', 'on' or '1e3' as a
    boolean or a number, and '' or '[1' not at all. Raises ValueError naming the problem.
    """
    return ros_argument(*typed_assignment(assignment, defaults, option))


def ros_argument(name, value):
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


def check_simulator_configuration(params_file, overrides, namespace=''):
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


def check_controller_configuration(overrides, simulator_values):
    """Refuse, naming the problem, controller settings the controller would refuse.

    overrides: {name: typed value}. The schedule file is read as the controller reads it.
    Also refused: a controller max_clearance above the
    simulator's, whose commands in between the simulator would refuse while the controller
    counts them as in force. Raises ValueError.
    """
    from .controller_node import checked_configuration, default_parameter_values
    values = default_parameter_values()
    values.update(overrides)
    settings, _, _ = checked_configuration(values)
    limit = simulator_values['max_clearance']
    if settings.max_clearance > limit:
        raise ValueError(f"the controller's max_clearance {settings.max_clearance!r} m is above "
                         f"the simulator's {limit!r} m: commands in between would be refused; "
                         "lower --controller-set max_clearance or raise the simulator's")


def node_commands(options):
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
    if options.realtime_priority is not None:
        for name, priority in twin_priorities(options.realtime_priority).items():
            own_arguments.setdefault(name, []).extend(['-p', f'realtime_priority:={priority}'])
    if not options.no_controller:
        from .controller_node import default_parameter_values as controller_defaults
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
        # Through entry_points: a Ctrl-C during the node's imports is a clean end too.
        argv = [sys.executable, '-m', 'rotor_impact_sim.entry_points', node.module,
                '--ros-args']
        if options.namespace:
            argv += ['-r', f'__ns:={options.namespace}']
        if node.takes_parameters:
            argv += parameter_arguments
        argv += own_arguments.get(node.name, [])
        commands.append((node, argv))
    return commands


def child_environment():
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


class TwinMonitor(Node):
    """Condenses the simulator's diagnostics and clearance/state into a summary line."""

    def __init__(self, namespace=''):
        super().__init__('twin_monitor', namespace=namespace or '')
        self.create_subscription(Float64MultiArray, topics.CLEARANCE_STATE,
                                 self._on_clearance, conv.latched_qos())
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 10)
        self._namespace = (namespace or '').rstrip('/')
        self._pause_client = self.create_client(
            SetBool, f'{self._namespace}/{simulator_node.NODE_NAME}/pause')
        self._resumed_at = None  # monotonic time of the first resume request
        self._asked_at = None  # and of the latest
        # Publisher GID of each simulator status heard -> (first heard, only 'paused' so far).
        self._reporters = {}
        self.clearances = None
        self.diagnostics = {}  # key -> value (text) of the simulator's latest status
        self.controller_diagnostics = {}  # and of the controller's
        self.simulator_waiting = False  # a simulator of the namespace has reported 'paused'

    def state_publishers(self):
        """Return the nodes publishing the namespace's casing/state (one per publisher)."""
        return topics.publisher_names(
            self, f'{self._namespace}/{topics.STATE_TOPICS[conv.CASING]}')

    def recorder_subscribed(self):
        """Return True once the recorder subscribes to every state topic of the simulator."""
        for topic in topics.STATE_TOPICS.values():
            readers = self.get_subscriptions_info_by_topic(f'{self._namespace}/{topic}')
            if not any(info.node_name == RECORDER_NODE for info in readers):
                return False
        return True

    def resume_simulator(self):
        """Ask the (paused) simulator to run; return True once the request is sent."""
        if self._resumed_at is not None:
            return True
        if not self._pause_client.service_is_ready():
            return False
        self._pause_client.call_async(SetBool.Request(data=False))
        self._resumed_at = self._asked_at = time.monotonic()
        return True

    def resume_latecomer(self):
        """Ask again, once a second, while a simulator first heard after the resume waits.

        A request reaches the simulators in the graph when it is sent: one sent on another
        twin's simulator's report of waiting, before this twin's own was in the graph, left
        this one paused while the other twin ended.
        """
        now = time.monotonic()
        if (self._resumed_at is None or now - self._asked_at < HOLD_REPEAT
                or not self._pause_client.service_is_ready()):
            return
        if any(paused_only and heard > self._resumed_at
               for heard, paused_only in self._reporters.values()):
            self._pause_client.call_async(SetBool.Request(data=False))
            self._asked_at = now

    def _on_clearance(self, message):
        if len(message.data) == 2:
            self.clearances = (message.data[0], message.data[1])

    def _on_diagnostics(self, message, info):
        for status in message.status:
            if topics.is_status_of(status.name, self._namespace or '/', topics.CONTROL_TASK):
                self.controller_diagnostics = {kv.key: kv.value for kv in status.values}
            if topics.is_status_of(status.name, self._namespace or '/',
                                   topics.SIMULATION_TASK):
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.diagnostics['message'] = status.message
                paused = self.diagnostics.get('state') == PAUSED
                self.simulator_waiting |= paused
                publisher = info.get('publisher_gid')
                key = bytes(publisher['data']) if publisher else None
                heard, paused_only = self._reporters.get(key, (time.monotonic(), True))
                self._reporters[key] = (heard, paused_only and paused)

    def summary(self) -> str:
        """One line: sim time, achieved RTF, casing p2p, impacts/s, clearances."""
        parts = []
        values = self.diagnostics
        if values:
            parts.append(f't = {_number(values.get("sim_time_s"), "{:7.2f}")} s')
            parts.append(f'RTF {_number(values.get("real_time_factor_achieved"), "{:.2f}")}')
            parts.append(f'casing p2p {_number(values.get("casing_p2p_m"), "{:.3f}", 1e3)} mm '
                         f'(last {P2P_WINDOW:g} s)')
            parts.append(f'impacts {_number(values.get("impacts_per_second"), "{:.1f}")}/s')
            skipped = _share(values.get('overruns'), values.get('published_ticks'))
            parts.append(f'ticks skipped {skipped}')
        else:
            parts.append(f'no diagnostics from the simulator on {topics.DIAGNOSTICS}')
        if self.clearances is not None:
            parts.append(f'c_1 {self.clearances[0] * 1e3:.2f} mm, '
                         f'c_2 {self.clearances[1] * 1e3:.2f} mm')
        state = values.get('state')
        if state and state not in ('running', 'finished'):
            parts.append(f'{state}: {values.get("message", "")}')
        return ' | '.join(parts)

    def final_lines(self) -> list:
        """Return the run's totals: the ticks skipped, and how each node was scheduled."""
        lines = []
        values = self.diagnostics
        if 'overruns_total' in values:
            published, skipped = values['published_ticks_total'], values['overruns_total']
            lines.append(f'[twin] ticks: {published} published, {skipped} skipped '
                         f'({_share(skipped, published)}); command latency p99 '
                         f'{_number(values.get("command_latency_p99_total_s"), "{:.2f}", 1e3)}'
                         ' ms')
        scheduled = [f'{name} {_scheduling(found)}' for name, found in
                     (('simulator', values), ('controller', self.controller_diagnostics))
                     if 'scheduling_policy' in found]
        if scheduled:
            lines.append('[twin] scheduling: ' + '; '.join(scheduled))
        return lines


def _share(part, published):
    """'0.2 %': part of part + published (diagnostics texts); '-' if not numbers."""
    try:
        part, total = float(part), float(part) + float(published)
    except (TypeError, ValueError):
        return '-'
    return f'{100.0 * part / total:.1f} %' if total > 0 else '-'


def _scheduling(values: dict) -> str:
    """'SCHED_FIFO 50, memory locked' from a node's diagnostics."""
    policy = values.get('scheduling_policy', '?')
    text = policy if policy == 'SCHED_OTHER' else f'{policy} {values.get("realtime_priority")}'
    if values.get('scheduling_origin') == 'outside':
        text += ' (set from outside)'
    elif values.get('scheduling_origin') == 'refused':
        text += ' (real-time not permitted)'
    text += ', memory locked' if values.get('memory_locked') == 'True' else ''
    return text


class SummaryLines:
    """Prints the summary lines, leaving out one that repeats the line before it.

    The end of a run would otherwise show its last line up to three times: the simulator's
    final report in the loop, again before the twin notices that the simulator has ended,
    and once more after the nodes are stopped.
    """

    def __init__(self, stream: TextIO = sys.stdout):
        self._stream = stream
        self._last = None

    def show(self, line: str) -> None:
        """Print line unless it is the line printed last."""
        if line != self._last:
            print(line, file=self._stream, flush=True)
            self._last = line


class NamespaceWatch:
    """Decides when other publishers of the namespace's casing/state end the twin or are told of.

    Another publisher seen while the twin holds its simulator, or in its first NAMESPACE_CHECK
    s, ends it (REFUSE); one seen later is told of once per set of publishers (WARN). Either
    waits up to NAME_WAIT s for the graph to name the nodes, so that the message names them.
    """

    REFUSE = 'refuse'
    WARN = 'warn'

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self._clock = clock
        self._check_until = clock() + NAMESPACE_CHECK
        self._crowded_since = None  # clock time since which others publish too
        self._refuse = False  # whether that began while others end the twin
        self._told = []  # the publishers last warned of

    def checking(self) -> bool:
        """Whether the twin is still in its first NAMESPACE_CHECK s."""
        return self._clock() < self._check_until

    def look(self, publishers: list, holding: bool) -> Optional[str]:
        """Return REFUSE, WARN or None for the publishers of casing/state seen now.

        `holding`: the twin holds its simulator for the recorder.
        """
        now = self._clock()
        if len(publishers) < 2:
            self._crowded_since = None
            self._told = []
            return None
        if self._crowded_since is None:
            self._crowded_since = now
            self._refuse = holding or now < self._check_until
        if topics.UNNAMED_PUBLISHER in publishers and now < self._crowded_since + NAME_WAIT:
            return None
        if self._refuse:
            return self.REFUSE
        if publishers == self._told:
            return None
        self._told = list(publishers)
        return self.WARN


def _number(text, style, scale=1.0):
    """Format a diagnostics value (text) times scale; '-' if missing or not a finite number."""
    try:
        value = float(text) * scale
    except (TypeError, ValueError):
        return '-'
    return style.format(value) if math.isfinite(value) else '-'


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


def parse_arguments(argv=None):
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
        from .bag import BagPathError, default_bag_directory, validate_output_directory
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


def start_children(commands):
    """Start every node process; return [(NodeProcess, Popen)].

    Called before rclpy starts any thread: preexec_fn is only safe in a single-threaded parent.
    Each child gets a session of its own so that a Ctrl-C in the terminal reaches the twin
    only, which then stops the children in order.
    """
    return [(node, spawn(argv, env=child_environment(), start_new_session=True,
                         before_exec=_prepare_child))
            for node, argv in commands]


@entry_point('rotor-impact-twin', EXIT_STOPPED)
def main(argv=None):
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
