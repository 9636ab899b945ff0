"""The `controller` node: active control of the impact damper's clearance on the twin.

The node is thin: ROS parameters, topics, the watchdog timer and message conversion. All
decisions are made by `rotor_impact_sim.control.ClearanceController` (modes, estimation,
actuator model), the same object the offline scenarios (`analyze control`) drive. SI units
throughout.

Topics (relative names, so a namespace moves the whole twin)
-----------------------------------------------------------
- subscribes `baseplate/state` (sensor_msgs/JointState): the sensor a real machine would
  have; its position and velocity (y_z, dy_z/dt) are the only input of the frequency
  estimate (nothing is read from the simulator's parameters);
- subscribes `casing/state` (JointState): its position (Y) is the feedback of extremum
  seeking and the p2p the node reports;
- subscribes `clearance/state` (std_msgs/Float64MultiArray, latched): where the actuator is
  at start-up, so that the first command moves from there at the rate limit (one with a
  non-finite value is ignored and counted with the unusable states);
- publishes `clearance/command` (Float64MultiArray [c_1, c_2], m) when the command
  changes, again every command_repeat_period [s] (so that a restarted simulator is set again)
  and at once when states come back after the safe timeout. Each command that a state
  produced names that state (ros_conversions.clearance_message), so that the simulator can
  measure the latency;
- publishes `~/excitation_frequency` (std_msgs/Float64, rad/s): the estimate, at
  every control update that has one;
- publishes `/diagnostics` (diagnostic_msgs/DiagnosticArray, status '<fully qualified node
  name>: control', see topics.py):
  mode, activity, estimate, target, command, casing p2p, watchdog; once a second and at once
  when the activity changes. Level OK while running, WARN while waiting, without estimate or
  holding, ERROR in safe;
- subscribes `/diagnostics`, for one thing only: the simulator of its own namespace saying
  that its run is 'finished' (its duration reached). States that stop after that are the end
  of the run, not a lost sensor: the watchdog still goes to the safe clearance, but the
  activity is 'ended' (level OK) and the log says so at INFO instead of an ERROR.

Threads
-------
One thread, served by rclpy's EventsExecutor (rclpy.experimental), which runs each callback as
its event comes in. The states arrive on raw (serialized) subscriptions, and only stamp,
position and velocity are read, at fixed offsets (codec.OneJointState); a command goes out as
soon as the state that completes a control period is in. The timers (watchdog, diagnostics),
the parameter services and clearance/state are served by the same executor.

Why this executor: at 2 x 1000 raw states per second the SingleThreadedExecutor's dispatch of
each message (a wait set, a task and a coroutine per message) costs about half a core on the
project's 2-core machine, the EventsExecutor about a tenth (both measured in a subscriber
process, DDS threads included). In this rclpy its subscription callbacks cannot receive the
message info (a callback with two parameters fails inside the executor), which the controller
does not need, and its spin() busy-waits, so spin() slices the time with
spin_until_future_complete(timeout_sec=SPIN_SLICE), which stays in the executor's own loop. It
handles SIGINT and SIGTERM itself (it shuts the context down, and the loop ends) and does not
support guard conditions (the node has none). Events are handled in their order of arrival:
the simulator publishes a tick's casing state before its baseplate state, so the control update
a baseplate state makes sees the casing state of the same tick.

Timing
------
The control core runs on the states' stamps (simulated time): a control update at every
control_period of stamps, answering the baseplate state that completes it. Each move of the
stops is also bounded by max_rate times the wall time since the update before, so a state
stamped far ahead (or behind) cannot step them; states that come late and in a burst leave the
stops behind rather than catching up faster than max_rate. The watchdog runs
on the steady wall clock (WATCHDOG_PERIOD): when states stop arriving, simulated time stops
with them. After watchdog.hold_after [s] of silence it reports holding (the last command
stays); after watchdog.timeout [s] it moves the command toward safe_clearance at max_rate
(wall clock) and repeats it; when states arrive again it measures afresh and resumes on its
own. A paused simulator therefore also gets the safe clearance.

Commands not in force
---------------------
Each command is a rate-limited step from the one before, taken to be in force. The simulator
reports the clearances in force on clearance/state; when two reports in a row are neither the
latest command nor one sent within the second before (control.in_force), the commands are not
what sets the stops: the simulator refuses them (its max_clearance lower than this
controller's; it warns in its own log) or another node commands it. The controller then warns,
counts it in its diagnostics (level WARN, clearance_mismatches) and continues from the
clearances in force, so its steps and its own limits start from what the stops really are.

One source of states
--------------------
Every second the node asks the graph who publishes the states. Two publishers of a state
topic (a second twin in this namespace, a replay of a bag beside the simulator) interleave two
machines' states: simulated time then goes back at every other state, and the estimate and the
commands follow neither machine. The node warns naming the publishers when that begins, and
reports level ERROR with them (state_sources) until it ends; it keeps controlling, from what
it gets. A mismatch of the stops also names the other publishers of clearance/command (a
second controller).

Parameters
----------
Every setting of control.controller.SETTINGS (mode, clearances, limits, rate, deadband,
estimator.*, extremum_seeking.*, adaptation.*, refinement.*, watchdog.*), plus schedule_file
(default '': the shipped config/clearance_schedule.yaml), learned_schedule_file (default '':
what the refinement learns per omega is kept for this run only; a path: read at start-up if
the file exists, rewritten within a second of each change and at the end), command_repeat_period
and command_every_update (publish at
every control update, changed or not: for the latency benchmark). All are validated together; a
refused change returns the reason and changes nothing; an accepted one applies from the next
update, the command continuing from where it is (bumpless, rate-limited). A bad schedule file
is refused at run time and is fatal at start-up (exit code 2), whatever the mode.

Exit codes: 0 after Ctrl-C or SIGTERM; 2 for an invalid start-up configuration.
"""

import math
import os
from pathlib import Path
import sys
import time
import traceback

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future
from rotor_impact_sim.control import (ClearanceController, ClearanceSchedule, ControllerSettings,
                                      ScheduleError, SETTINGS, Watchdog)
from rotor_impact_sim.control.controller import HOLDING, PAUSED, RUNNING, SAFE, WAITING
from rotor_impact_sim.control.in_force import InForceCheck
from rotor_impact_sim.control.refine import LearnedPairs
from rotor_impact_sim.core.config import share_file
from rotor_impact_sim.core.realtime import FINISHED
from rotor_impact_sim.core.scheduling import SchedulingInForce
from rotor_impact_sim.interface import ros_conversions as conv, topics
from rotor_impact_sim.interface.codec import CdrError, NANOSECONDS_PER_SECOND, OneJointState
from rotor_impact_sim.interface.parameter_checks import install_parameter_checks
from rotor_impact_sim.interface.scheduling_parameters import (declare_scheduling_parameters,
                                                              DEFAULT_PRIORITIES)
from rotor_impact_sim.nodes.node_main import destroyed_on_failure, run_node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

NODE_NAME = topics.CONTROLLER_NODE
BASEPLATE_TOPIC = topics.STATE_TOPICS[conv.BASEPLATE]
CASING_TOPIC = topics.STATE_TOPICS[conv.CASING]
DEFAULT_SCHEDULE = os.path.join('config', 'clearance_schedule.yaml')

WATCHDOG_PERIOD = 0.05  # s (steady clock) between watchdog checks
DIAGNOSTICS_PERIOD = 1.0  # s (steady clock)
POSITION_WAIT = 1.0  # s (wall) to wait for clearance/state before commanding without it
COMMAND_RESOLUTION = 1e-9  # m; smaller changes of the command are not published
COMMAND_DECIMALS = 9  # decimals of a metre kept in a command: COMMAND_RESOLUTION
STATE_QUEUE = 100  # states queued per topic while a callback runs
WARNING_THROTTLE = 5.0  # s between repeated log lines about short gaps in the states
SPIN_SLICE = 1.0  # s (wall) the executor runs before the loop looks at the context again
ENDED = 'ended'  # the activity once the simulator has reported the end of its run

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

LEVELS = {RUNNING: DiagnosticStatus.OK, WAITING: DiagnosticStatus.WARN,
          'no_estimate': DiagnosticStatus.WARN, HOLDING: DiagnosticStatus.WARN,
          SAFE: DiagnosticStatus.ERROR, PAUSED: DiagnosticStatus.OK,
          ENDED: DiagnosticStatus.OK}


def setting_descriptor(setting):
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


def parameter_declarations():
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


def default_parameter_values():
    """Built-in defaults of every parameter of the node (= config/controller.yaml)."""
    values = ControllerSettings().as_parameters()
    values.update({name: spec[0] for name, spec in NODE_PARAMETERS.items()})
    return values


def resolve_schedule_path(value):
    """Return the schedule file to read for the parameter value ('' = the shipped one)."""
    if value:
        return os.path.expanduser(value)
    return str(share_file(DEFAULT_SCHEDULE))


def load_schedule(path_value, settings):
    """Read the schedule file with the settings' policy; ScheduleError names the problem."""
    try:
        path = resolve_schedule_path(path_value)
    except FileNotFoundError as error:
        raise ScheduleError(f'the shipped schedule is missing: {error}') from None
    return ClearanceSchedule.from_file(path, policy=settings.schedule_policy)


def load_learned(path_value, settings):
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


def check_node_values(values):
    """Raise ValueError naming the problem if a node-only parameter is bad."""
    if not isinstance(values['command_every_update'], bool):
        raise ValueError('command_every_update must be true or false')
    period = values['command_repeat_period']
    low, high = NODE_PARAMETERS['command_repeat_period'][1:3]
    if not (math.isfinite(period) and low <= period <= high):
        raise ValueError(f'command_repeat_period must lie in [{low:g}, {high:g}] s, got '
                         f'{period!r}')


def checked_configuration(values):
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


class ControllerNode(Node):
    """ROS 2 front end of the ClearanceController; see the module docstring."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        with destroyed_on_failure(self):
            self._declare_parameters()
            self.scheduling_request = declare_scheduling_parameters(
                self, DEFAULT_PRIORITIES[NODE_NAME])
            self.scheduling = None  # what is in force, once the process is scheduled
            install_parameter_checks(self)
            values = self._parameter_values()
            settings, schedule, learned = checked_configuration(values)
            # The wall clock bounds every move too: a state stamped far ahead must not step
            # the stops (see control.controller, "Times").
            self._controller = ClearanceController(settings, schedule, clock=self._wall,
                                                   learned=learned)
            self._learned_path = values['learned_schedule_file']
            self._learned_written = learned.version
            self._repeat_period = values['command_repeat_period']
            self._every_update = values['command_every_update']
            # (settings, schedule, learned) validated, waiting for the post callback
            self._pending = None
            self._watchdog = Watchdog(settings.watchdog_hold_after, settings.watchdog_timeout)
            self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
            self._position_known = False
            self._first_state_wall = None
            self._last_published = None
            self._last_publish_wall = None
            self._last_watchdog_wall = None
            self._reported_activity = None
            self._commands_published = 0
            self._in_force = InForceCheck()
            self._reported_clearance = None  # (c_1, c_2) [m] of the latest clearance/state
            self._commands_in_force = True  # the latest reports agreed with the commands
            self._unusable_states = 0  # states (clearance/state too) with a non-finite value
            self._last_simulated_time = None  # ns on the node's clock at the last watchdog look
            self._simulation_ended = False  # the simulator reported its run 'finished'
            self._state_sources = {}  # state topic -> its publishers, if more than one

            state_qos = conv.reliable_qos(STATE_QUEUE)
            command_qos = conv.reliable_qos(10)
            self._command_publisher = self.create_publisher(
                Float64MultiArray, topics.CLEARANCE_COMMAND, command_qos)
            self._estimate_publisher = self.create_publisher(
                Float64, topics.EXCITATION_ESTIMATE, command_qos)
            self._diagnostics_publisher = self.create_publisher(
                DiagnosticArray, topics.DIAGNOSTICS, command_qos)
            # Raw (serialized) states, of which only stamp, position and velocity are read: about
            # 40 % less CPU than rclpy's full decoding at 2 x 1000 states per second.
            self._baseplate_codec = OneJointState(conv.BASEPLATE)
            self._casing_codec = OneJointState(conv.CASING)
            self._baseplate_topic = self.create_subscription(
                JointState, BASEPLATE_TOPIC, self._on_baseplate, state_qos,
                raw=True).topic_name
            self._casing_topic = self.create_subscription(
                JointState, CASING_TOPIC, self._on_casing, state_qos, raw=True).topic_name
            self.create_subscription(Float64MultiArray, topics.CLEARANCE_STATE,
                                     self._on_clearance_state, conv.latched_qos())
            self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                     self._on_diagnostics, command_qos)
            self.add_on_set_parameters_callback(self._validate_parameter_change)
            self.add_post_set_parameters_callback(self._apply_parameter_change)
            # Steady clock: the watchdog must run when simulated time (/clock) has stopped.
            self.create_timer(WATCHDOG_PERIOD, self._on_watchdog_timer, clock=self._steady_clock)
            self.create_timer(DIAGNOSTICS_PERIOD, self._on_diagnostics_timer,
                              clock=self._steady_clock)
            self.get_logger().info(
                f"mode '{settings.mode}', schedule {schedule.source} ({len(schedule.omegas)} "
                f'entries, {schedule.omega_range[0]:g}-{schedule.omega_range[1]:g} rad/s, policy '
                f"'{schedule.policy}')")

    # --- parameters -------------------------------------------------------------------
    def _declare_parameters(self):
        for name, default, descriptor in parameter_declarations():
            self.declare_parameter(name, default, descriptor)

    def _parameter_values(self, changes=()):
        names = [setting.name for setting in SETTINGS] + list(NODE_PARAMETERS)
        values = {name: self.get_parameter(name).value for name in names}
        for parameter in changes:
            values[parameter.name] = parameter.value
        return values

    @staticmethod
    def _setting_values(values):
        return {setting.name: values[setting.name] for setting in SETTINGS}

    def _validate_parameter_change(self, changes):
        """Refuse (with the reason) any change that would give an invalid configuration."""
        try:
            values = self._parameter_values(changes)
            settings = ControllerSettings.from_parameters(self._setting_values(values))
            check_node_values(values)
            names = {parameter.name for parameter in changes}
            schedule = None
            if names & {'schedule_file', 'schedule_policy'}:
                schedule = load_schedule(values['schedule_file'], settings)
            learned = None
            if 'learned_schedule_file' in names:
                try:
                    learned = load_learned(values['learned_schedule_file'], settings)
                except ValueError as error:
                    raise ValueError(f'learned_schedule_file: {error}') from None
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._pending = (settings, schedule, learned)
        return SetParametersResult(successful=True)

    def _apply_parameter_change(self, changes):
        """Put an accepted change into force (after the node stored the new values)."""
        try:
            if self._pending is None:
                return
            settings, schedule, learned = self._pending
            self._pending = None
            old_mode = self._controller.settings.mode
            self._controller.configure(settings, schedule)
            if learned is not None:
                # A file that exists brings what it holds; a new one gets what is known now.
                if learned.entries:
                    self._controller.use_learned(learned)
                self._learned_path = self.get_parameter('learned_schedule_file').value
                self._learned_written = None
            self._watchdog.hold_after = settings.watchdog_hold_after
            self._watchdog.timeout = settings.watchdog_timeout
            self._repeat_period = self.get_parameter('command_repeat_period').value
            self._every_update = self.get_parameter('command_every_update').value
            if settings.mode != old_mode:
                self.get_logger().info(f"mode '{old_mode}' -> '{settings.mode}'")
            if schedule is not None:
                self.get_logger().info(f'schedule {schedule.source} ({len(schedule.omegas)} '
                                       f"entries, policy '{schedule.policy}')")
        except Exception:  # validated already; if this still fails, say so but keep running
            self.get_logger().error('could not apply a parameter change:\n'
                                    + traceback.format_exc())

    def _report_failure(self, what, throttle):
        """Log the exception being handled, throttled; nothing once the context is shut down.

        After Ctrl-C a callback already under way can fail to publish ("publisher's context
        is invalid"): that is the end of the run, not a fault of the input.
        """
        if self.context.ok():
            self.get_logger().error(f'{what}:\n{traceback.format_exc()}',
                                    throttle_duration_sec=throttle)

    # --- states -----------------------------------------------------------------------
    def _wall(self):
        return time.monotonic()

    def _state_arrived(self):
        """Feed the watchdog; after the safe timeout, measure afresh and re-send the command."""
        now = self._wall()
        if self._first_state_wall is None:
            self._first_state_wall = now
        was = self._watchdog.state
        self._watchdog.feed(now)
        self._simulation_ended = False  # states again: a new run
        if was == SAFE:
            self._controller.resume()
            self.get_logger().info('states are back: resuming control')
            self._republish()
        elif was == HOLDING:
            self.get_logger().debug('states are back after a short gap: continuing')

    def _on_diagnostics(self, message):
        """Note the simulator of this namespace reporting the end of its run."""
        for status in message.status:
            if topics.is_status_of(status.name, self.get_namespace(), topics.SIMULATION_TASK):
                self._simulation_ended = status.message == FINISHED

    def _on_clearance_state(self, message):
        # A non-finite position would stay in the rate-limited command for good (every
        # step from NaN is NaN); the simulator repeats clearance/state every second.
        if len(message.data) < 1 or not self._usable(topics.CLEARANCE_STATE, *message.data):
            return
        data = [float(value) for value in message.data]
        reported = (data[0], data[1]) if len(data) >= 2 else (data[0], data[0])
        self._reported_clearance = reported
        if not self._position_known:
            self._controller.start(reported)
            self._position_known = True
            return
        if self._in_force.agrees(self._wall(), reported):
            self._commands_in_force |= self._in_force.is_latest(reported)
            return
        self._commands_in_force = False
        commanded = self._last_published
        self.get_logger().warning(
            f'clearance/state reports c_1 = {reported[0]!r} m, c_2 = {reported[1]!r} m in force, '
            f'not the commanded {commanded[0]!r} m, {commanded[1]!r} m: the simulator refuses '
            "the commands (is its max_clearance below this controller's?) or another node "
            f'commands it{self._other_commanders()}; continuing from the clearances in force '
            f'({self._in_force.mismatches} times so far)', throttle_duration_sec=WARNING_THROTTLE)
        self._controller.start(reported)
        self._in_force.reset()

    def _other_commanders(self):
        """Return ' (clearance/command is also published by ...)', or '' if by no other node."""
        names = topics.other_publisher_names(self, self._command_publisher.topic_name)
        return f' (clearance/command is also published by {", ".join(names)})' if names else ''

    def _check_state_sources(self):
        """Warn when a state topic gains a second publisher; say when it is one again."""
        sources = {}
        for topic in (self._baseplate_topic, self._casing_topic):
            names = topics.publisher_names(self, topic)
            if len(names) > 1:
                sources[topic] = names
        for topic, names in sources.items():
            if self._state_sources.get(topic) != names:
                self.get_logger().warning(
                    f'{topic} has {len(names)} publishers ({", ".join(names)}): the states of '
                    'two sources are mixed, and the estimate and the commands follow neither; '
                    'give each twin a namespace of its own, and replay a bag only where no '
                    'simulator publishes')
        if self._state_sources and not sources:
            self.get_logger().info('the states have one publisher again')
        self._state_sources = sources

    def _usable(self, topic, *values):
        """Return False (with a throttled warning) if a state carries a non-finite value.

        Such a state is not an arrival: it does not feed the watchdog, so a sensor that gives
        only NaN ends in the safe clearance like a silent one. None is a value the message
        does not carry (a JointState without velocities): not a fault.
        """
        if all(value is None or math.isfinite(value) for value in values):
            return True
        self._unusable_states += 1
        self.get_logger().warning(
            f'{topic} state with a non-finite value ignored ({", ".join(map(str, values))}); '
            f'{self._unusable_states} so far', throttle_duration_sec=WARNING_THROTTLE)
        return False

    def _decoded(self, codec, topic, data):
        """(stamp_ns, position, velocity, effort) of a raw state, or None with a warning.

        A JointState without a position, or bytes that are none (another publisher's layout
        or type), is bad input named in one throttled line, counted like the non-finite ones.
        """
        try:
            return codec.decode(data)
        except CdrError as error:
            self._unusable_states += 1
            self.get_logger().warning(
                f'{topic} state not usable ({error}); {self._unusable_states} so far',
                throttle_duration_sec=WARNING_THROTTLE)
            return None

    def _on_casing(self, data):
        try:
            decoded = self._decoded(self._casing_codec, CASING_TOPIC, data)
            if decoded is None:
                return
            stamp, position, _, _ = decoded
            if not self._usable(CASING_TOPIC, position):
                return
            self._state_arrived()
            self._controller.observe(stamp * 1e-9, casing=position)
        except Exception:  # no input may take the node down
            self._report_failure('casing state not usable', 5.0)

    def _on_baseplate(self, data):
        try:
            decoded = self._decoded(self._baseplate_codec, BASEPLATE_TOPIC, data)
            if decoded is None:
                return
            stamp, position, rate, _ = decoded
            if not self._usable(BASEPLATE_TOPIC, position, rate):
                return
            self._state_arrived()
            t = stamp * 1e-9
            restarts = self._controller.restarts
            self._controller.observe(t, baseplate=position, baseplate_rate=rate)
            if self._controller.restarts != restarts:
                # Throttled: a second publisher on the topic, or states out of order, would
                # otherwise make a line per message.
                self.get_logger().info(f'simulated time went back to {t:.3f} s (simulator '
                                       'reset or restarted): measuring afresh '
                                       f'({self._controller.restarts} times so far)',
                                       throttle_duration_sec=WARNING_THROTTLE)
            if not self._position_known:
                if self._wall() - self._first_state_wall < POSITION_WAIT:
                    return  # the latched clearance/state is probably on its way
                self._position_known = True  # start from the first target instead
            command = self._controller.control(t)
            if command is not None:
                # The command names its state (an unsigned second count): not one stamped
                # before 1970, which only a foreign publisher sends.
                answered = None if stamp < 0 else Time(sec=stamp // NANOSECONDS_PER_SECOND,
                                                       nanosec=stamp % NANOSECONDS_PER_SECOND)
                self._publish_command(command, answered, force=self._every_update)
                estimate = self._controller.omega_estimate()
                if estimate is not None:
                    self._estimate_publisher.publish(Float64(data=estimate))
            self._report_activity_change()
        except Exception:  # no input may take the node down
            self._report_failure('baseplate state not usable', 5.0)

    def spin(self, executor: Executor) -> None:
        """Serve the node until the context shuts down (see "Threads" in the module docstring)."""
        try:
            while rclpy.ok(context=self.context):
                try:
                    # A future of its own per slice: the executor keeps a callback on it.
                    executor.spin_until_future_complete(Future(), timeout_sec=SPIN_SLICE)
                except ExternalShutdownException:
                    raise
                except Exception as error:
                    # The node's own callbacks catch what they raise, so this came from
                    # rclpy's handling of an input: its time source takes /clock on
                    # use_sim_time, and a /clock before 1970 (negative seconds) raises there.
                    # One bad message must not end the control.
                    if self.context.ok():
                        self.get_logger().error(
                            f'a message refused by rclpy was ignored: {error}',
                            throttle_duration_sec=WARNING_THROTTLE)
        finally:
            self._write_learned()  # what the last second learnt, too

    # --- commands ---------------------------------------------------------------------
    def _publish_command(self, value, answers_stamp=None, force=False):
        """Publish the command value = (c_1, c_2) [m] if it changed, is due or forced."""
        now = self._wall()
        changed = (self._last_published is None
                   or max(abs(a - b) for a, b in zip(value, self._last_published))
                   > COMMAND_RESOLUTION)
        due = (self._last_publish_wall is None
               or now - self._last_publish_wall >= self._repeat_period)
        if not (changed or due or force):
            return
        # To the resolution: rate-limited steps leave float noise (0.014000000000000002 m).
        value = tuple(round(c, COMMAND_DECIMALS) for c in value)
        self._command_publisher.publish(conv.clearance_message(*value, answers_stamp))
        self._last_published = value
        self._last_publish_wall = now
        self._commands_published += 1
        self._in_force.sent(now, value)

    def _republish(self):
        position = self._controller.position
        if position is not None:
            self._publish_command(position, force=True)

    def _simulation_paused(self):
        """Whether the states stopped because simulated time stopped (use_sim_time only).

        On /clock, a paused simulator stops the clock and its states together and is still
        there to publish them: that is a pause, not a lost sensor, and the clearances must be
        left as they are for the resume. A simulator that is gone no longer publishes the
        states, and the watchdog goes on to hold and then to the safe clearance.
        """
        if not self.get_parameter('use_sim_time').value:
            return False
        simulated = self.get_clock().now().nanoseconds
        stopped = simulated == self._last_simulated_time
        self._last_simulated_time = simulated
        return stopped and self.count_publishers(self._casing_topic) > 0

    def _on_watchdog_timer(self):
        try:
            now = self._wall()
            dt = 0.0 if self._last_watchdog_wall is None else now - self._last_watchdog_wall
            self._last_watchdog_wall = now
            if self._watchdog.state != WAITING and self._simulation_paused():
                self._watchdog.feed(now)  # time stands still: nothing is overdue
                self._controller.activity = PAUSED
                self._report_activity_change()
                return
            was = self._watchdog.state
            state = self._watchdog.check(now)
            if state != was and state == HOLDING:
                self.get_logger().info(
                    f'no states for {self._watchdog.hold_after:g} s: holding the last command',
                    throttle_duration_sec=WARNING_THROTTLE)
            if state != was and state == SAFE:
                safe = self._controller.settings.safe_clearance
                if self._simulation_ended:
                    self.get_logger().info(f'the simulation has ended: commanding the safe '
                                           f'clearance {safe:g} m')
                else:
                    self.get_logger().error(f'no states for {self._watchdog.timeout:g} s: '
                                            f'commanding the safe clearance {safe:g} m')
            if state == SAFE:
                self._publish_command(self._controller.fail_safe(dt))
            elif state in (RUNNING, HOLDING) and self._controller.position is not None:
                self._publish_command(self._controller.position)  # repeats only
            if state == HOLDING:
                self._controller.activity = HOLDING
            self._report_activity_change()
        except Exception:
            self._report_failure('watchdog failed', 5.0)

    # --- diagnostics ------------------------------------------------------------------
    def _on_diagnostics_timer(self):
        try:
            self._check_state_sources()
        except Exception:  # a node leaving the graph mid-query: looked at again in a second
            self._report_failure('looking at the publishers of the states failed', 10.0)
        self._write_learned()
        self._publish_diagnostics()

    def _write_learned(self):
        """Write the learned pairs to learned_schedule_file if they changed since last time."""
        learned = self._controller.learned
        if not self._learned_path or not learned.entries or (
                learned.version == self._learned_written):
            return
        try:
            learned.write(os.path.expanduser(self._learned_path))
            self._learned_written = learned.version
        except OSError as error:  # a full disk or a removed directory: say so, keep controlling
            self.get_logger().error(f'learned_schedule_file: cannot write {self._learned_path}:'
                                    f' {error.strerror or error}', throttle_duration_sec=30.0)

    def _report_activity_change(self):
        activity = self._activity()
        if activity != self._reported_activity:
            self._reported_activity = activity
            self._publish_diagnostics()

    def _activity(self):
        state = self._watchdog.state
        if state in (HOLDING, SAFE) and self._simulation_ended:
            return ENDED
        if state in (WAITING, HOLDING, SAFE):
            return state
        return self._controller.activity

    def on_scheduled(self, in_force: SchedulingInForce) -> None:
        """Note what the process runs with (node_main), for the diagnostics."""
        self.scheduling = in_force

    def _publish_diagnostics(self):
        try:
            self._diagnostics_publisher.publish(self._diagnostics())
        except Exception:  # reporting must not stop the control
            self._report_failure('diagnostics failed', 10.0)

    def _diagnostics(self):
        values = dict(self._controller.status())
        activity = self._activity()
        values['activity'] = activity
        last = self._watchdog.last_arrival
        values['silence_s'] = math.nan if last is None else self._wall() - last
        values['commands_published'] = self._commands_published
        values['unusable_states'] = self._unusable_states
        published = ((math.nan, math.nan) if self._last_published is None
                     else self._last_published)
        values['last_command_upper_m'], values['last_command_lower_m'] = published
        values['clearance_mismatches'] = self._in_force.mismatches
        values['commands_in_force'] = self._commands_in_force
        reported = self._reported_clearance or (math.nan, math.nan)
        values['reported_upper_m'], values['reported_lower_m'] = reported
        values['schedule_file'] = self._controller.schedule.source
        values['schedule_policy'] = self._controller.schedule.policy
        values['state_sources'] = '; '.join(f'{topic}: {", ".join(names)}'
                                            for topic, names in self._state_sources.items())
        if self.scheduling is not None:
            values.update(self.scheduling.diagnostics())
        status = DiagnosticStatus(
            name=topics.status_name(self.get_fully_qualified_name(), topics.CONTROL_TASK),
            hardware_id=topics.hardware_id(self.get_namespace()))
        status.level = LEVELS.get(activity, DiagnosticStatus.WARN)
        status.message = f'{values["mode"]}: {activity}'
        if not self._commands_in_force:
            status.level = max(status.level, DiagnosticStatus.WARN)
            status.message += ' (commands not in force: see clearance_mismatches)'
        if self._state_sources:
            status.level = DiagnosticStatus.ERROR
            status.message += ' (states from several publishers: see state_sources)'
        status.values = conv.key_values(values)
        report = DiagnosticArray(status=[status])
        # The stamp of the latest state: simulated time, the twin's one time base.
        latest = round((self._controller.last_time or 0.0) * NANOSECONDS_PER_SECOND)
        report.header.stamp = Time(sec=latest // NANOSECONDS_PER_SECOND,
                                   nanosec=latest % NANOSECONDS_PER_SECOND)
        return report


def main(args=None):
    """Run the controller node until Ctrl-C or SIGTERM; return the exit code.

    Exit codes: 0 after Ctrl-C or SIGTERM; 2 for an invalid configuration (including a bad
    schedule file).
    """
    def run(node, executor):
        node.spin(executor)
        return 0

    return run_node(NODE_NAME, ControllerNode, run, args=args, number_example='0.006',
                    executor_class=EventsExecutor,
                    summary=__doc__.splitlines()[0], declarations=parameter_declarations)


if __name__ == '__main__':
    sys.exit(main())
