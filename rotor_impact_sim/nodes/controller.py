"""The `controller` node: active control of the impact damper's clearance on the twin.

The node is thin: ROS parameters, topics, the watchdog timer and message conversion. All
decisions are made by `rotor_impact_sim.control.ClearanceController` (modes, estimation,
actuator model), the same object the offline scenarios (`analyze control`) drive. SI units
throughout.

Topics (relative names: a namespace moves the whole twin; the table is in docs/nodes.md)
-------------------------------------------------------------------------------------
In: baseplate/state (y_z, dy_z/dt: the frequency sensor), casing/state (Y: the feedback),
clearance/state (latched: where the stops start; are the commands in force) and /diagnostics
(only the simulator of its namespace reporting its run 'finished': states that stop after
that end the run, activity 'ended'). Out: clearance/command, when it changes, every
command_repeat_period and at once when states come back after the safe timeout, each naming
the state it answers; ~/excitation_frequency at every control update with an estimate;
/diagnostics (controller_diagnostics), once a second and when the activity changes.

Threads
-------
One thread, served by rclpy's EventsExecutor (why, and how it is spun: events_spin), which runs
each callback as its event comes in, timers, parameter services and clearance/state too. The
states arrive raw (serialized); only stamp, position and velocity are read, at fixed offsets
(codec.OneJointState). The simulator publishes a tick's casing state before its baseplate
state, so the control update a baseplate state makes (its command goes out at once) sees the
casing state of the same tick.

Timing
------
The control core runs on the states' stamps (simulated time), a control update at every
control_period of stamps; each move of the stops is also bounded by max_rate times the wall
time since the update before (control.controller, "Times"). The watchdog runs on the steady
wall clock (WATCHDOG_PERIOD), as simulated time stops with the states: holding after
watchdog.hold_after [s] of silence, then toward safe_clearance at max_rate, repeated; states
arriving again resume control, measured afresh. A paused simulator (on /clock) is left alone.

Commands not in force, several sources of states
------------------------------------------------
When two clearance/state reports in a row are neither the latest command nor one sent within
the second before (control.in_force), the simulator refuses the commands (its max_clearance
lower than this controller's) or another node commands it: the node warns, counts it (level
WARN, clearance_mismatches) and continues from the clearances in force. Two publishers of a
state topic (a second twin in this namespace, a replay beside the simulator) interleave two
machines' states: it warns naming them and reports level ERROR (state_sources) while it lasts.

Parameters: their declarations, defaults and checks are controller_parameters'.

Exit codes: 0 after Ctrl-C or SIGTERM; 2 for an invalid start-up configuration.
"""

import math
import sys
import time
import traceback

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rotor_impact_sim.control.controller import ClearanceController
from rotor_impact_sim.control.watchdog import HOLDING, PAUSED, RUNNING, SAFE, WAITING, Watchdog
from rotor_impact_sim.core.realtime import FINISHED
from rotor_impact_sim.core.scheduling import SchedulingInForce
from rotor_impact_sim.interface import ros_conversions as conv, topics
from rotor_impact_sim.interface.codec import CdrError, NANOSECONDS_PER_SECOND, OneJointState
from rotor_impact_sim.interface.parameter_checks import install_parameter_checks
from rotor_impact_sim.interface.scheduling_parameters import (declare_scheduling_parameters,
                                                              DEFAULT_PRIORITIES)
from rotor_impact_sim.nodes.controller_commands import CommandOutput
from rotor_impact_sim.nodes.controller_diagnostics import (control_report, reported_activity,
                                                           sources_change)
from rotor_impact_sim.nodes.controller_parameters import (checked_change, checked_configuration,
                                                          LearnedFile, parameter_declarations,
                                                          parameter_names)
from rotor_impact_sim.nodes.events_spin import spin_in_slices
from rotor_impact_sim.nodes.node_main import destroyed_on_failure, run_node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

NODE_NAME = topics.CONTROLLER_NODE
BASEPLATE_TOPIC = topics.STATE_TOPICS[conv.BASEPLATE]
CASING_TOPIC = topics.STATE_TOPICS[conv.CASING]

WATCHDOG_PERIOD = 0.05  # s (steady clock) between watchdog checks
DIAGNOSTICS_PERIOD = 1.0  # s (steady clock)
POSITION_WAIT = 1.0  # s (wall) to wait for clearance/state before commanding without it
STATE_QUEUE = 100  # states queued per topic while a callback runs
WARNING_THROTTLE = 5.0  # s between repeated log lines about short gaps in the states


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
            self._learned_file = LearnedFile(values['learned_schedule_file'], learned.version)
            self._commands = CommandOutput(values['command_repeat_period'],
                                           values['command_every_update'])
            # (settings, schedule, learned) validated, waiting for the post callback
            self._pending = None
            self._watchdog = Watchdog(settings.watchdog_hold_after, settings.watchdog_timeout)
            self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
            self._position_known = False
            self._first_state_wall = None
            self._last_watchdog_wall = None
            self._reported_activity = None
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
        values = {name: self.get_parameter(name).value for name in parameter_names()}
        for parameter in changes:
            values[parameter.name] = parameter.value
        return values

    def _validate_parameter_change(self, changes):
        """Refuse (with the reason) any change that would give an invalid configuration."""
        try:
            self._pending = checked_change(self._parameter_values(changes),
                                           [parameter.name for parameter in changes])
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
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
                self._learned_file = LearnedFile(
                    self.get_parameter('learned_schedule_file').value)
            self._watchdog.hold_after = settings.watchdog_hold_after
            self._watchdog.timeout = settings.watchdog_timeout
            self._commands.repeat_period = self.get_parameter('command_repeat_period').value
            self._commands.every_update = self.get_parameter('command_every_update').value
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
        if not self._position_known:
            self._commands.reported = reported
            self._controller.start(reported)
            self._position_known = True
            return
        if self._commands.agrees(self._wall(), reported):
            return
        others = topics.other_publisher_names(self, self._command_publisher.topic_name)
        self.get_logger().warning(self._commands.mismatch(reported, others),
                                  throttle_duration_sec=WARNING_THROTTLE)
        self._controller.start(reported)
        self._commands.restart()

    def _check_state_sources(self):
        """Warn when a state topic gains a second publisher; say when it is one again."""
        sources = {}
        for topic in (self._baseplate_topic, self._casing_topic):
            names = topics.publisher_names(self, topic)
            if len(names) > 1:
                sources[topic] = names
        warnings, back_to_one = sources_change(self._state_sources, sources)
        for warning in warnings:
            self.get_logger().warning(warning)
        if back_to_one:
            self.get_logger().info(back_to_one)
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
                self._publish_command(command, answered, force=self._commands.every_update)
                estimate = self._controller.omega_estimate()
                if estimate is not None:
                    self._estimate_publisher.publish(Float64(data=estimate))
            self._report_activity_change()
        except Exception:  # no input may take the node down
            self._report_failure('baseplate state not usable', 5.0)

    def spin(self, executor: Executor) -> None:
        """Serve the node until the context shuts down (see "Threads" in the module docstring)."""
        try:
            spin_in_slices(self, executor)
        finally:
            self._write_learned()  # what the last second learnt, too

    # --- commands ---------------------------------------------------------------------
    def _publish_command(self, value, answers_stamp=None, force=False):
        """Publish the command value = (c_1, c_2) [m] if it changed, is due or forced."""
        now = self._wall()
        due = self._commands.due(now, value, force)
        if due is not None:
            self._command_publisher.publish(conv.clearance_message(*due, answers_stamp))
            self._commands.sent(now, due)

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
        try:
            self._learned_file.write(self._controller.learned)
        except OSError as error:  # a full disk or a removed directory: say so, keep controlling
            self.get_logger().error(f'learned_schedule_file: cannot write '
                                    f'{self._learned_file.path}: {error.strerror or error}',
                                    throttle_duration_sec=30.0)

    def _report_activity_change(self):
        activity = self._activity()
        if activity != self._reported_activity:
            self._reported_activity = activity
            self._publish_diagnostics()

    def _activity(self):
        return reported_activity(self._watchdog.state, self._controller.activity,
                                 self._simulation_ended)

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
        values['activity'] = self._activity()
        last = self._watchdog.last_arrival
        values['silence_s'] = math.nan if last is None else self._wall() - last
        values['commands_published'] = self._commands.published
        values['unusable_states'] = self._unusable_states
        values.update(self._commands.values())
        values['schedule_file'] = self._controller.schedule.source
        values['schedule_policy'] = self._controller.schedule.policy
        values['state_sources'] = '; '.join(f'{topic}: {", ".join(names)}'
                                            for topic, names in self._state_sources.items())
        if self.scheduling is not None:
            values.update(self.scheduling.diagnostics())
        return control_report(
            values, self._commands.commands_in_force, bool(self._state_sources),
            topics.status_name(self.get_fully_qualified_name(), topics.CONTROL_TASK),
            topics.hardware_id(self.get_namespace()), self._controller.last_time)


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
