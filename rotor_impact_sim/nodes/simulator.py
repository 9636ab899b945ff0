"""The `simulator` node: the model's real-time runner on ROS 2.

Wiring only. Pacing, the running / paused / diverged / finished states, reset and the counters
are `core.realtime.RealTimeRunner`'s (its docstring has the policies: absolute deadlines,
skip-and-count, re-anchor on a slip); what an excitation profile means is
`core.excitation`'s; the layout of the published messages is `codec`'s; what each published
field means is in `ros_conversions`. SI units throughout.

Threads: the runner ticks in a thread of its own and publishes each tick's four states (and
/clock) as serialized messages; the main thread runs the executor: clearance commands,
~/reset and ~/pause, parameter changes and the 1 Hz diagnostics. The runner's thread also
keeps each tick's sample and feeds the casing position into a sliding peak-to-peak; a third
thread sends the two low-rate views of the latest state, scene/markers (at scene_rate, drawn
by `scene`) and casing/p2p (at CASING_P2P_RATE), paced by core.periodic (not rclpy timers,
whose wake-ups cost far more CPU beside the runner's thread).

Parameters: their schema and validation are simulator_parameters'. Every change is validated
as a whole new configuration and refused with the reason, or put in force from the current
simulated time. gravity_reference moves the origin of the coordinates, so a change of it
waits for the next ~/reset. While the profile is not 'constant', excitation_frequency alone may
not change (it would be ignored); the profile's arrays are checked against each other only
when used, so with `ros2 param set` (one at a time) switch to 'constant', set the arrays, then
the kind, or set all three atomically.

A clearance command goes straight to the runner; the clearance parameters then mirror what is
in force, so that `ros2 param get` stays true.

Other publishers: every second the node asks the graph who else publishes its casing/state
(a second simulator in the namespace, a replay of a bag) and, while it publishes it, /clock
(another twin's simulator): their readers then get two machines' states or two time bases.
It warns naming them when that begins and reports level WARN with them (shared_topics).

Exit codes: 0 after Ctrl-C, SIGTERM or `duration`; 1 after an internal error; 2 for an invalid
start-up configuration.
"""

import math
import sys
import threading
import time
from typing import List, Optional

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMessage
from rotor_impact_sim.control.signals import P2P_WINDOW, SlidingPeakToPeak
from rotor_impact_sim.core import ParameterError, Simulation
from rotor_impact_sim.core.excitation import ExcitationProfile
from rotor_impact_sim.core.periodic import PeriodicTasks
from rotor_impact_sim.core.realtime import FAILED, FINISHED, MonotonicClock, RealTimeRunner
from rotor_impact_sim.core.scheduling import SchedulingInForce, ThreadPolicy
from rotor_impact_sim.core.text import list_text
from rotor_impact_sim.interface import ros_conversions as conv, topics
from rotor_impact_sim.interface.codec import (encode_clock, encode_marker_array, JointStates,
                                              NANOSECONDS_PER_SECOND, OneJointState, split_stamp)
from rotor_impact_sim.interface.parameter_checks import install_parameter_checks
from rotor_impact_sim.interface.scheduling_parameters import (declare_scheduling_parameters,
                                                              DEFAULT_PRIORITIES)
from rotor_impact_sim.interface.simulator_parameters import (ALL_PARAMETER_NAMES, CLEARANCE_NAMES,
                                                             configuration_from,
                                                             parameter_declarations,
                                                             PROFILE_PARAMETERS)
from rotor_impact_sim.live.scene import build_scene
from rotor_impact_sim.nodes.node_main import destroyed_on_failure, run_node
from rotor_impact_sim.nodes.simulator_diagnostics import (diagnostic_status, diagnostic_values,
                                                          ERROR, OK, run_description, WARN)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

NODE_NAME = topics.SIMULATOR_NODE

DIAGNOSTICS_PERIOD = 1.0  # s (steady clock), also the period of clearance/state repeats
GIL_SWITCH_INTERVAL = 2e-4  # s; Python's 5 ms default would let the executor delay a tick
WARNING_THROTTLE = 2.0  # s between repeated warnings (refused commands, slips)
MATCH_WAIT = 2.0  # s the first tick after a paused start waits for subscribers to match
MATCH_POLL = 0.01  # s between two looks at the matches
FINAL_REPORT_WAIT = 0.5  # s the last diagnostics may take to be acknowledged at the end
CASING_P2P_RATE = 10.0  # Hz (monotonic clock) of casing/p2p, the p2p over P2P_WINDOW of states


LEVELS = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN, ERROR: DiagnosticStatus.ERROR}


class SimulatorNode(Node):
    """ROS 2 front end of the real-time runner; see the module docstring."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        with destroyed_on_failure(self):
            for name, default, parameter_descriptor in parameter_declarations():
                self.declare_parameter(name, default, parameter_descriptor)
            self.scheduling_request = declare_scheduling_parameters(
                self, DEFAULT_PRIORITIES[NODE_NAME])
            self.scheduling = None  # what is in force, once the process is scheduled
            self._thread_policy = None
            install_parameter_checks(self)
            values = self._parameter_values()
            params, settings, excitation = configuration_from(values)
            self._max_clearance = values['max_clearance']
            self._mirroring = False  # set while the clearance parameters follow a command
            self._refused_commands = 0
            self._last_refusal = ''
            self._await_matching = bool(values['start_paused'])

            state_qos = conv.reliable_qos(10)
            self._state_publishers = [
                (self.create_publisher(JointState, topics.STATE_TOPICS[joint], state_qos),
                 OneJointState(joint)) for joint in conv.JOINT_NAMES]
            self._clearance_publisher = self.create_publisher(
                Float64MultiArray, topics.CLEARANCE_STATE, conv.latched_qos())
            self._diagnostics_publisher = self.create_publisher(
                DiagnosticArray, topics.DIAGNOSTICS, state_qos)
            self._state_qos = state_qos
            self._clock_publisher = None
            self._publish_clock = False
            self._joint_states = JointStates(conv.JOINT_NAMES)
            self._joint_states_publisher = None
            self._publish_joint_states = False
            self._switch_optional_topics(values)

            # The latest tick, as (sample row, ModelParameters in force), set by the runner's
            # thread; the scene and casing/p2p publish only when it has changed.
            self._latest_tick = None
            self._scene_tick = self._p2p_tick = None
            self._scene_frame = topics.scene_frame(self.get_namespace())
            # A viewer that joins while the run is paused still gets the machine: latched.
            self._scene_publisher = self.create_publisher(
                MarkerArray, topics.SCENE_MARKERS, conv.latched_qos())
            self._views = PeriodicTasks(MonotonicClock())
            self._views_thread = None
            self._p2p_publisher = self.create_publisher(Float64, topics.CASING_P2P, state_qos)
            self._casing_window = SlidingPeakToPeak(P2P_WINDOW)  # simulated time
            self._casing_window_lock = threading.Lock()  # the views thread reads it
            self._casing_time = -math.inf  # s, of the latest state in the window

            self._runner = RealTimeRunner(Simulation(params), settings, excitation,
                                          self._publish_tick, self._on_notice,
                                          paused=values['start_paused'],
                                          on_pacing=self._on_pacing)
            self.create_subscription(Float64MultiArray, topics.CLEARANCE_COMMAND,
                                     self._on_clearance_command, state_qos)
            self.create_service(Trigger, '~/reset', self._on_reset)
            self.create_service(SetBool, '~/pause', self._on_pause)
            self.add_on_set_parameters_callback(self._validate_parameter_change)
            self.add_post_set_parameters_callback(self._apply_parameter_change)
            # The steady clock: the node is the source of simulated time and must keep
            # reporting while paused or when someone sets use_sim_time.
            self.create_timer(DIAGNOSTICS_PERIOD, self._on_diagnostics_timer,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
            self._shared_topics = {}  # topic -> the other nodes publishing it
            self._views.set_rate('casing_p2p', CASING_P2P_RATE,
                                 self._sending(self._publish_casing_p2p))
            self._scene_view = self._sending(self._publish_scene)
            self._views.set_rate('scene', values['scene_rate'], self._scene_view)
            self.finished_guard = self.create_guard_condition(lambda: None)
            self._thread = None
            self._publish_clearance_state()

    # --- scheduling -------------------------------------------------------------------
    def on_scheduled(self, in_force: SchedulingInForce) -> None:
        """Note what the process runs with (node_main), for the diagnostics and the pacing."""
        self.scheduling = in_force
        self._thread_policy = ThreadPolicy('simulation', in_force)

    def _on_pacing(self, paced: bool) -> None:
        """Runner's thread: leave real-time while it runs unpaced (real_time_factor 0)."""
        if self._thread_policy is None:
            return
        note = self._thread_policy.restore() if paced else self._thread_policy.ordinary()
        if note:
            self.get_logger().info(f'scheduling: {note}')

    # --- parameters -------------------------------------------------------------------
    def _parameter_values(self, changes=()):
        values = {name: self.get_parameter(name).value for name in ALL_PARAMETER_NAMES}
        values.update((parameter.name, parameter.value) for parameter in changes)
        return values

    def _validate_parameter_change(self, changes):
        """Refuse (with the reason) any change that would give an invalid configuration."""
        if self._mirroring:
            return SetParametersResult(successful=True)  # already in force
        try:
            current = self._parameter_values()
            _, settings, excitation = configuration_from(self._parameter_values(changes))
            excitation.check_change_from(configuration_from(current)[2])
            if any(parameter.name == 'duration' for parameter in changes):
                self._runner.check_settings(settings)
        except (ParameterError, ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameter_change(self, changes):
        """Put an accepted change into force (called after the node stored the new values)."""
        if self._mirroring:
            return
        names = {parameter.name for parameter in changes}
        values = self._parameter_values()
        params, settings, excitation = configuration_from(values)
        profile_changed = bool(names & (set(PROFILE_PARAMETERS) | {'excitation_frequency'}))
        self._runner.set_parameters(params, excitation if profile_changed else None)
        self._runner.configure(settings)
        self._max_clearance = values['max_clearance']
        running = self._runner.params.gravity_reference
        if 'gravity_reference' in names and params.gravity_reference != running:
            self.get_logger().info(f"gravity_reference '{params.gravity_reference}' will take "
                                   f"effect at the next ~/reset (running with '{running}')")
        self._switch_optional_topics(values)
        if names & set(CLEARANCE_NAMES):
            self._publish_clearance_state()
        if 'scene_rate' in names:
            self._views.set_rate('scene', values['scene_rate'], self._scene_view)

    def _switch_optional_topics(self, values):
        """Publish /clock and joint_states or not; a publisher is made when first needed."""
        if values['publish_clock'] and self._clock_publisher is None:
            self._clock_publisher = self.create_publisher(ClockMessage, topics.CLOCK,
                                                          self._state_qos)
        if values['publish_joint_states'] and self._joint_states_publisher is None:
            self._joint_states_publisher = self.create_publisher(
                JointState, topics.JOINT_STATES, self._state_qos)
        self._publish_clock = values['publish_clock']
        self._publish_joint_states = values['publish_joint_states']

    def _mirror_clearances(self, upper, lower):
        """Make the clearance parameters show what a command put in force."""
        self._mirroring = True
        try:
            self.set_parameters([Parameter('upper_clearance', Parameter.Type.DOUBLE, upper),
                                 Parameter('lower_clearance', Parameter.Type.DOUBLE, lower)])
        finally:
            self._mirroring = False

    # --- topics and services ----------------------------------------------------------
    def _publish_tick(self, sample):
        """Publish one tick's states (runner thread; sample: a row of TICK_COLUMNS)."""
        row = sample.tolist()
        values = conv.joint_values(row)
        t, casing_position = row[0], values[0][0]  # TICK_COLUMNS begin with t; casing Y [m]
        stamp = round(t * 1e9)
        try:
            for (publisher, codec), fields in zip(self._state_publishers, values):
                publisher.publish(codec.encode(stamp, *fields))
            if self._publish_joint_states:
                self._joint_states_publisher.publish(
                    self._joint_states.encode(stamp, *zip(*values)))
            if self._publish_clock:
                self._clock_publisher.publish(encode_clock(stamp))
        except Exception:  # noqa: B902 -- rclpy raises RCLError once the context is gone
            if self.context.ok():
                raise
            self._runner.stop()  # Ctrl-C or SIGTERM shut the context down: a normal end
            return
        with self._casing_window_lock:
            if t <= self._casing_time:  # a ~/reset: the new run's times start again at 0
                self._casing_window.reset()
            self._casing_time = t
            self._casing_window.add(t, casing_position)
        self._latest_tick = (row, self._runner.params)  # the clearances of this instant

    def _sending(self, publish):
        """Wrap a view's publish: once Ctrl-C or SIGTERM has shut rclpy down, stop the views."""
        def send():
            try:
                publish()
            except Exception:  # noqa: B902 -- rclpy raises RCLError once the context is gone
                if self.context.ok():
                    raise
                self._views.stop()
        return send

    def _publish_scene(self):
        """Publish the scene of the latest tick, if there is one it has not shown (views)."""
        tick = self._latest_tick
        if tick is None or tick is self._scene_tick:
            return
        self._scene_tick = tick
        row, params = tick
        self._scene_publisher.publish(encode_marker_array(build_scene(
            row, params.upper_clearance, params.lower_clearance, self._scene_frame)))

    def _publish_casing_p2p(self):
        """Publish the casing p2p over the last P2P_WINDOW of states, once they span it."""
        tick = self._latest_tick
        if tick is None or tick is self._p2p_tick:
            return
        self._p2p_tick = tick
        with self._casing_window_lock:
            p2p = self._casing_window.value()
        if p2p is not None:
            self._p2p_publisher.publish(Float64(data=p2p))

    def _on_notice(self, level, text):
        """Log the runner's news; the end of the run wakes the main loop."""
        logger = self.get_logger()
        if level == 'warning':
            logger.warning(text, throttle_duration_sec=WARNING_THROTTLE)
        else:
            {'info': logger.info, 'error': logger.error, 'fatal': logger.fatal}[level](text)
        if self.finished:
            self.finished_guard.trigger()

    def _on_clearance_command(self, message):
        """Set c_1, c_2 from clearance/command; refuse bad commands with a throttled warning."""
        try:
            upper, lower = conv.parse_clearance_command(message.data, self._max_clearance)
            in_force = self._runner.params
            unchanged = (upper, lower) == (in_force.upper_clearance, in_force.lower_clearance)
            self._runner.set_clearances(upper, lower, conv.answered_stamp_nanoseconds(message))
        except (conv.ClearanceCommandError, ParameterError) as error:
            self._refused_commands += 1
            self._last_refusal = str(error)
            params = self._runner.params
            self.get_logger().warning(
                f'refused clearance command {list_text(message.data)}: {error}; keeping '
                f'c_1 = {params.upper_clearance!r} m, c_2 = {params.lower_clearance!r} m',
                throttle_duration_sec=WARNING_THROTTLE)
            return
        if not unchanged:  # a repeated command changes nothing to show
            self._mirror_clearances(upper, lower)
            self._publish_clearance_state()

    def _on_reset(self, request, response):
        """Start again at t = 0 from rest with the parameters in force (~/reset)."""
        params, _, excitation = configuration_from(self._parameter_values())
        response.success = True
        response.message = self._runner.reset(params, excitation)
        self.get_logger().info(response.message)
        return response

    def _on_pause(self, request, response):
        """Pause (data = true) or resume (data = false) the simulation (~/pause)."""
        if request.data:
            response.success, response.message = self._runner.pause()
        else:
            # After a paused start the first tick waits for the subscribers already in the
            # graph (a recorder) to be matched: a state sent before its match is lost to them.
            gate = self._wait_for_matching if self._await_matching else None
            response.success, response.message = self._runner.resume(gate)
            self._await_matching = self._await_matching and not response.success
        return response

    def _wait_for_matching(self):
        """Wait until each state publisher has matched every subscriber the graph lists."""
        end = time.monotonic() + MATCH_WAIT
        while not all(publisher.get_subscription_count()
                      >= self.count_subscribers(publisher.topic_name)
                      for publisher, _ in self._state_publishers):
            if time.monotonic() > end:
                self.get_logger().warning(
                    f'not every subscriber of the states matched within {MATCH_WAIT:g} s: '
                    'starting anyway (they may miss the first states)')
                return
            time.sleep(MATCH_POLL)

    # --- diagnostics ------------------------------------------------------------------
    def _publish_clearance_state(self):
        params = self._runner.params
        self._clearance_publisher.publish(
            conv.clearance_message(params.upper_clearance, params.lower_clearance))

    def _on_diagnostics_timer(self):
        try:
            self._check_shared_topics()
        except Exception as error:  # a node leaving the graph mid-query: again in a second
            self.get_logger().warning(f'looking at the graph failed ({error})',
                                      throttle_duration_sec=10.0)
        self.publish_diagnostics()

    def _check_shared_topics(self):
        """Warn when another node begins to publish casing/state (or /clock, while ours)."""
        watched = [publisher.topic_name for publisher, codec in self._state_publishers
                   if codec.name == conv.CASING]
        if self._publish_clock:
            watched.append(self._clock_publisher.topic_name)
        shared = {}
        for topic in watched:
            names = topics.other_publisher_names(self, topic)
            if names:
                shared[topic] = names
        for topic, names in shared.items():
            if self._shared_topics.get(topic) != names:
                self.get_logger().warning(
                    f'{topic} is also published by {", ".join(names)}: its readers get the '
                    "messages of both (two machines' states, or two time bases); give each "
                    'twin a namespace of its own and publish_clock to one simulator at most')
        if self._shared_topics and not shared:
            self.get_logger().info('no other node publishes these topics now')
        self._shared_topics = shared

    def publish_diagnostics(self) -> None:
        """Publish clearance/state and the diagnostics (every second, and at the end)."""
        self._publish_clearance_state()
        self._diagnostics_publisher.publish(self._diagnostics())

    def publish_final_report(self) -> None:
        """Publish the diagnostics of the end and wait (briefly) until subscribers have them."""
        self.publish_diagnostics()
        self._diagnostics_publisher.wait_for_all_acked(Duration(seconds=FINAL_REPORT_WAIT))

    def _diagnostics(self):
        report = self._runner.report()
        values = diagnostic_values(report, self.get_parameter('gravity_reference').value,
                                   self._refused_commands, self._last_refusal,
                                   self._shared_topics)
        if self.scheduling is not None:
            values.update(self.scheduling.diagnostics())
        level, message = diagnostic_status(report, self._shared_topics)
        status = DiagnosticStatus(
            name=topics.status_name(self.get_fully_qualified_name(), topics.SIMULATION_TASK),
            hardware_id=topics.hardware_id(self.get_namespace()), level=LEVELS[level],
            message=message, values=conv.key_values(values))
        diagnostics = DiagnosticArray(status=[status])
        # Simulated time, the time base of everything the twin publishes (see the README).
        sec, nanosec = split_stamp(round(report.sim_time * NANOSECONDS_PER_SECOND))
        diagnostics.header.stamp = Time(sec=sec, nanosec=nanosec)
        return diagnostics

    # --- the run ----------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        """True once the node should end (duration reached or internal failure)."""
        return self._runner.state in (FINISHED, FAILED)

    @property
    def exit_code(self) -> int:
        """0 after a normal end (signal, duration), 1 after an internal failure."""
        return 1 if self._runner.state == FAILED else 0

    def describe_run(self) -> str:
        """Return a one-line description of the run settings, for the start-up log."""
        return run_description(self._runner.state, self._runner.settings)

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) everything a tick calls, before pacing."""
        scratch = Simulation(self._runner.params)
        scratch.advance_to(1e-3)
        scratch.set_clearances(scratch.params.upper_clearance, scratch.params.lower_clearance)
        scratch.apply_excitation(ExcitationProfile('ramp', 100.0, (0.0, 1.0), (100.0, 101.0)))
        scratch.advance_to(2e-3)
        scratch.tick_sample()

    def start(self) -> None:
        """Start ticking in a thread of the runner's own, and the views in another."""
        self._thread = threading.Thread(target=self._runner.run, name='simulation',
                                        daemon=True)
        self._thread.start()
        self._views_thread = threading.Thread(target=self._views.run, name='views',
                                              daemon=True)
        self._views_thread.start()

    def stop(self) -> None:
        """Stop ticking and the views, and wait for their threads."""
        self._runner.stop()
        self._views.stop()
        for thread in (self._thread, self._views_thread):
            if thread is not None:
                thread.join(timeout=5.0)


def main(args: Optional[List[str]] = None) -> int:
    """Run the simulator node until Ctrl-C, SIGTERM or `duration`; return the exit code."""
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)

    def prepare(node):
        # Before the process is scheduled: a compile must not run real-time.
        node.get_logger().info('loading the compiled model (the first start after an install '
                               'compiles it, which can take a while; later starts are quick)')
        started = time.perf_counter()
        node.warm_up()
        node.get_logger().info(f'model ready in {time.perf_counter() - started:.1f} s')

    def run(node, executor):
        node.get_logger().info(node.describe_run())
        # At once, not a period later: rotor-impact-twin resumes a paused start on this report.
        node.publish_diagnostics()
        node.start()
        while not node.finished:
            executor.spin_once(timeout_sec=DIAGNOSTICS_PERIOD)
        node.publish_final_report()
        return node.exit_code

    def close(node):
        node.stop()
        return node.exit_code

    return run_node(NODE_NAME, SimulatorNode, run, close, args, number_example='25.0',
                    prepare=prepare,
                    summary=__doc__.splitlines()[0], declarations=parameter_declarations)


if __name__ == '__main__':
    sys.exit(main())
