"""The `shadow` node: the twin beside a machine, following its measurements, reporting drift.

The node is thin: ROS parameters, topics and message decoding. Everything it decides is
done by `rotor_impact_sim.shadow` (the observer, the detector, the attribution), driven
through shadow.follower.Follower, the same object `analyze shadow` feeds from a bag: a shadow
following a replay of a bag reports what the offline command reports on it. SI units.

Topics
------
- subscribes `<machine_namespace>/baseplate/state`, `rotor/state`, `casing/state`
  (sensor_msgs/JointState, raw: stamp, position, velocity) and `clearance/state`
  (std_msgs/Float64MultiArray, latched): the machine's measurements, nothing else. The
  machine's parameters and services are never read: on a real machine there are none;
- publishes, in its own namespace, `casing/state`, `impact_body/state`, `rotor/state`,
  `baseplate/state`: the prediction, one JointState per joint as the simulator publishes
  them (ros_conversions), stamped with the sample's stamp, at every sample taken; the
  baseplate is the tracker's estimate of the ground motion;
- publishes `casing/innovation` (sensor_msgs/JointState, joint 'casing', position only):
  the measured minus the predicted casing displacement [m]. A JointState because it carries
  the stamp of the sample it belongs to (a Float64 has none, and at 1 kHz an innovation
  without its stamp cannot be set beside the measurement), and every reader of the twin's
  states (recorder, analyze, Foxglove, plots) reads it as it is;
- publishes `/diagnostics`, status `<node>: shadow` (topics.status_name), hardware_id of
  the machine's namespace: level OK while the machine behaves like the model (message
  'following', or 'settling' while the detector is not yet armed), WARN once it drifted
  ('drift'), STALE before any measurement. Keys: statistic, threshold, detection_time_s,
  change_time_s, parameter, change, new_value, estimate, and the counts; with
  recalibrate_on_drift also recalibration. Once a second and at once when the level changes.

Threads
-------
One thread serves the subscriptions and timers (rclpy's EventsExecutor, as the controller:
three raw 1-kHz topics). The attribution after an alarm takes about half a second of CPU: the
sample that makes it due leaves a job (copies of the window, Shadow.defer_attribution) that a
worker thread runs, its compiled replays without the GIL (observer.observer_run is nogil);
samples go on being taken meanwhile, and a timer takes the result back into the node's
thread. The recalibration runs in the same worker, as a child process (shadow_calibration).

Parameters
----------
The model's, as the simulator declares them (give the node the simulator's params file:
`--params-file config/params.yaml`); machine_namespace (read-only); recalibrate_on_drift.
A change of a model parameter starts the shadow again with the new model (alarm cleared).
Exit codes: 0 after Ctrl-C or SIGTERM; 2 for an invalid start-up configuration.
"""

from concurrent.futures import ThreadPoolExecutor
import math
import queue
import sys
import traceback

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future
from rotor_impact_sim.core import ModelParameters
from rotor_impact_sim.core.model import I_C1, I_C2
from rotor_impact_sim.interface import ros_conversions as conv, topics
from rotor_impact_sim.interface.codec import (CdrError, decode_float64_multi_array,
                                              encode_joint_state, NANOSECONDS_PER_SECOND,
                                              OneJointState)
from rotor_impact_sim.interface.parameter_checks import install_parameter_checks
from rotor_impact_sim.interface.simulator_parameters import (CLEARANCE_NAMES,
                                                             model_parameter_descriptor,
                                                             MODEL_PARAMETER_NAMES)
from rotor_impact_sim.nodes.node_main import destroyed_on_failure, run_node
from rotor_impact_sim.nodes.shadow_calibration import recalibrate
from rotor_impact_sim.shadow.follower import (BASEPLATE, CASING, Follower, ROTOR,
                                              status_values)
from rotor_impact_sim.shadow.tracker import OK, SETTLING, Shadow, WARN
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

NODE_NAME = topics.SHADOW_NODE
STATE_QUEUE = 1000  # states queued per topic (1 s at 1 kHz) while the node is busy
DIAGNOSTICS_PERIOD = 1.0  # s (steady clock)
SPIN_SLICE = 1.0  # s (wall) the executor runs before the loop looks at the context again
RESULT_POLL = 0.05  # s (steady clock) between looks for the worker's results
WARNING_THROTTLE = 5.0  # s between repeated log lines about unusable messages
NODE_PARAMETERS = {
    'machine_namespace': ('/', 'namespace of the machine followed (its baseplate/state, '
                          'rotor/state, casing/state, clearance/state); never the node itself'),
    'recalibrate_on_drift': (False, 'on drift, also run the calibration (analyze calibrate) '
                             'on the recent window, and report its result'),
}
LEVELS = {OK: DiagnosticStatus.OK, SETTLING: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN}
MESSAGES = {OK: 'following', SETTLING: 'settling', WARN: 'drift'}


def parameter_declarations():
    """(name, default, ParameterDescriptor) of every parameter, as the node declares them."""
    declarations = []
    for name, value in ModelParameters().as_dict().items():
        descriptor = model_parameter_descriptor(name)
        if name in CLEARANCE_NAMES:  # the simulator's max_clearance is not the shadow's
            descriptor.additional_constraints = descriptor.additional_constraints.replace(
                ', <= max_clearance', '')
        declarations.append((name, value, descriptor))
    default, description = NODE_PARAMETERS['machine_namespace']
    declarations.append(('machine_namespace', default, ParameterDescriptor(
        name='machine_namespace', type=ParameterType.PARAMETER_STRING, read_only=True,
        description=description, additional_constraints='a ROS namespace')))
    default, description = NODE_PARAMETERS['recalibrate_on_drift']
    declarations.append(('recalibrate_on_drift', default, ParameterDescriptor(
        name='recalibrate_on_drift', type=ParameterType.PARAMETER_BOOL,
        description=description)))
    return declarations


def machine_namespace(value, own_namespace: str) -> str:
    """Return machine_namespace made absolute; ValueError if it is not one or the node's own."""
    if not isinstance(value, str):
        raise ValueError(f'machine_namespace must be a string, got {value!r}')
    absolute = topics.absolute_namespace(value or '/')
    if absolute.rstrip('/') == own_namespace.rstrip('/'):
        raise ValueError(f'machine_namespace {absolute!r} is the node namespace itself: its '
                         'predictions would go out on the topics of the machine; run the shadow '
                         'in a namespace of its own (__ns:=/shadow)')
    return absolute


def model_from(values: dict) -> ModelParameters:
    """Return the ModelParameters of the parameter values (ParameterError names a bad one)."""
    return ModelParameters(**{name: values[name] for name in MODEL_PARAMETER_NAMES})


class ShadowNode(Node):
    """ROS 2 front end of the shadow; see the module docstring."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        with destroyed_on_failure(self):
            for name, default, descriptor in parameter_declarations():
                self.declare_parameter(name, default, descriptor)
            install_parameter_checks(self)
            values = self._parameter_values()
            self._machine = machine_namespace(values['machine_namespace'],
                                              self.get_namespace())
            self._recalibrate = bool(values['recalibrate_on_drift'])
            self._pending_model = None  # validated, waiting for the post callback
            self.shadow = Shadow(model_from(values), defer_attribution=True)
            self.follower = Follower(self.shadow, on_restart=self._on_restart)
            self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix='attribution')
            self._results = queue.SimpleQueue()  # (kind, job, result) from the worker
            self._recalibration = ''  # its last outcome, for the diagnostics
            self._reported_level = None
            self._published_t = -math.inf
            self._unusable = 0
            self._codecs = {joint: OneJointState(joint) for joint in conv.JOINT_NAMES}
            qos = conv.reliable_qos(10)
            self._state_publishers = {
                joint: self.create_publisher(JointState, topics.STATE_TOPICS[joint], qos)
                for joint in conv.JOINT_NAMES}
            self._innovation_publisher = self.create_publisher(
                JointState, topics.CASING_INNOVATION, qos)
            self._diagnostics_publisher = self.create_publisher(
                DiagnosticArray, topics.DIAGNOSTICS, qos)
            self.add_on_set_parameters_callback(self._validate_parameter_change)
            self.add_post_set_parameters_callback(self._apply_parameter_change)
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=steady)
            self.create_timer(RESULT_POLL, self._take_results, clock=steady)

    def _machine_topic(self, name: str) -> str:
        return f'{self._machine.rstrip("/")}/{name}'

    def subscribe(self) -> None:
        """Compile the shadow's code, then subscribe to the machine (prepare, in node_main).

        Subscribed only now: a replay waiting for subscribers must not start while the first
        samples would queue behind the compile.
        """
        warm = Shadow(self.shadow.params)
        for k in range(3):
            warm.feed(k * 1e-3, (0.0, 0.0), (0.0, 0.0), 0.0)
        state_qos = conv.reliable_qos(STATE_QUEUE)
        for part, joint in ((BASEPLATE, conv.BASEPLATE), (ROTOR, conv.ROTOR),
                            (CASING, conv.CASING)):
            self.create_subscription(
                JointState, self._machine_topic(topics.STATE_TOPICS[joint]),
                self._state_callback(part, self._codecs[joint]), state_qos, raw=True)
        self.create_subscription(Float64MultiArray, self._machine_topic(topics.CLEARANCE_STATE),
                                 self._on_clearance, conv.latched_qos(), raw=True)
        self.get_logger().info(f'following the machine in {self._machine} (threshold '
                               f'{self.shadow.threshold:.4g})')

    # --- parameters -------------------------------------------------------------------
    def _parameter_values(self, changes=()):
        values = {name: self.get_parameter(name).value
                  for name, _, _ in parameter_declarations()}
        values.update({parameter.name: parameter.value for parameter in changes})
        return values

    def _validate_parameter_change(self, changes):
        """Refuse (with the reason) a change that gives an invalid model; change nothing."""
        try:
            values = self._parameter_values(changes)
            if not isinstance(values['recalibrate_on_drift'], bool):
                raise ValueError('recalibrate_on_drift must be true or false')
            names = {parameter.name for parameter in changes}
            model = model_from(values) if names & set(MODEL_PARAMETER_NAMES) else None
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._pending_model = model
        return SetParametersResult(successful=True)

    def _apply_parameter_change(self, changes):
        """Put an accepted change into force: a new model starts the shadow again."""
        try:
            self._recalibrate = self.get_parameter('recalibrate_on_drift').value
            model, self._pending_model = self._pending_model, None
            if model is not None:
                self.shadow.rebase(model)
                self.get_logger().info('new model: following afresh (the alarm is cleared)')
                self._publish_diagnostics()
        except Exception:  # validated already; if this still fails, say so but keep running
            self.get_logger().error('could not apply a parameter change:\n'
                                    + traceback.format_exc())

    # --- measurements -----------------------------------------------------------------
    def _state_callback(self, part, codec):
        def on_state(data):
            try:
                stamp, position, velocity, _ = codec.decode(data)
            except CdrError as error:
                self._unusable += 1
                self.get_logger().warning(f'{part} state not usable ({error}); '
                                          f'{self._unusable} so far',
                                          throttle_duration_sec=WARNING_THROTTLE)
                return
            try:
                if self.follower.state(part, stamp, position, velocity):
                    self._after_samples()
            except Exception:  # no input may take the node down
                self.get_logger().error(f'{part} state failed:\n{traceback.format_exc()}',
                                        throttle_duration_sec=WARNING_THROTTLE)
        return on_state

    def _on_clearance(self, data):
        try:
            values = decode_float64_multi_array(data)
            upper, lower = (values[0], values[1]) if len(values) >= 2 else (values[0],) * 2
            self.follower.clearances(upper, lower)
        except (CdrError, IndexError, ValueError) as error:
            self._unusable += 1
            self.get_logger().warning(f'clearance/state not usable ({error or "empty"})',
                                      throttle_duration_sec=WARNING_THROTTLE)

    def _on_restart(self, t):
        self.get_logger().info(f'the time of the machine went back to {t:.3f} s (a reset or a new '
                               'run): following afresh')

    def _after_samples(self):
        """Publish the prediction and the innovation; hand a due attribution to the worker."""
        shadow = self.shadow
        t = shadow.t
        if t > self._published_t:
            self._published_t = t
            self._publish_prediction(round(t * NANOSECONDS_PER_SECOND))
        job = self.follower.take_job()
        if job is not None:
            window = shadow.kept_rows(-math.inf, t) if self._recalibrate else None
            self._worker.submit(self._work, job, window, shadow.params,
                                (shadow.p[I_C1], shadow.p[I_C2]))
        level = shadow.status().level
        if level != self._reported_level:
            if level == WARN:
                status = shadow.status()
                self.get_logger().warning(
                    f'drift detected at t = {status.detection_time:.3f} s (statistic '
                    f'{status.statistic:.4g} > {status.threshold:.4g}; change estimated at '
                    f't = {status.change_time:.3f} s); attributing')
            self._publish_diagnostics()

    def _publish_prediction(self, stamp):
        x = self.shadow.x
        tracker = self.shadow.tracker
        for joint, (position, velocity) in ((conv.CASING, (x[0], x[1])),
                                            (conv.IMPACT_BODY, (x[2], x[3])),
                                            (conv.ROTOR, (x[4], x[5])),
                                            (conv.BASEPLATE, (tracker[0], tracker[1]))):
            # No efforts: the forces are the simulator's outputs, not the shadow's estimate.
            self._state_publishers[joint].publish(self._codecs[joint].encode(
                stamp, float(position), float(velocity), math.nan))
        innovation = self.shadow.innovation
        if math.isfinite(innovation):
            self._innovation_publisher.publish(
                encode_joint_state(stamp, [conv.CASING], [innovation], [], []))

    # --- the worker -------------------------------------------------------------------
    def _work(self, job, window, params, clearances):
        """Run in the worker thread: the attribution, then the recalibration if asked."""
        try:
            self._results.put(('attribution', job, job.run()))
        except Exception as error:  # reported by the node's thread
            self._results.put(('attribution', job, error))
        if window is not None:
            self._results.put(('recalibration', job, recalibrate(window, params, clearances)))

    def _take_results(self):
        while True:
            try:
                kind, job, result = self._results.get_nowait()
            except queue.Empty:
                return
            if kind == 'recalibration':
                self._recalibration = result
                self.get_logger().info(f'recalibration: {result}')
            elif isinstance(result, Exception):
                self.get_logger().error(f'the attribution failed: {result}')
            elif self.shadow.take_attribution(job, result):
                self.get_logger().warning(f'most likely changed: {result.describe()}')
            self._publish_diagnostics()

    # --- diagnostics ------------------------------------------------------------------
    def _publish_diagnostics(self):
        try:
            self._diagnostics_publisher.publish(self._diagnostics())
        except Exception:  # reporting must not stop the following
            if self.context.ok():
                self.get_logger().error(f'diagnostics failed:\n{traceback.format_exc()}',
                                        throttle_duration_sec=10.0)

    def _diagnostics(self):
        shadow = self.shadow
        status = shadow.status()
        values = status_values(status)
        values.update({'machine_namespace': self._machine, 'samples': self.follower.samples,
                       'incomplete_samples': self.follower.incomplete, 'stale': shadow.stale,
                       'observer_restarts': shadow.restarts, 'unusable_messages': self._unusable})
        if self._recalibrate or self._recalibration:
            values['recalibration'] = self._recalibration or 'on drift'
        report = DiagnosticStatus(
            name=topics.status_name(self.get_fully_qualified_name(), topics.SHADOW_TASK),
            hardware_id=topics.hardware_id(self._machine))
        if self.follower.samples == 0:
            report.level, report.message = DiagnosticStatus.STALE, 'no measurements yet'
        else:
            report.level = LEVELS[status.level]
            report.message = MESSAGES[status.level]
            if status.attribution is not None:
                report.message += f': {status.attribution.describe()}'
        self._reported_level = status.level
        report.values = conv.key_values(values)
        array = DiagnosticArray(status=[report])
        latest = max(0, round(shadow.t * NANOSECONDS_PER_SECOND)) if self.follower.samples else 0
        array.header.stamp = Time(sec=latest // NANOSECONDS_PER_SECOND,
                                  nanosec=latest % NANOSECONDS_PER_SECOND)
        return array

    def close(self) -> int:
        """End the worker (an attribution under way is left to finish with the process)."""
        self._worker.shutdown(wait=False, cancel_futures=True)
        return 0


def main(args=None):
    """Run the shadow node until Ctrl-C or SIGTERM; return the exit code (0, or 2)."""
    def run(node, executor):
        # A future of its own per slice: EventsExecutor's spin() busy-waits (nodes/controller).
        while rclpy.ok(context=node.context):
            executor.spin_until_future_complete(Future(), timeout_sec=SPIN_SLICE)
        return 0

    return run_node(NODE_NAME, ShadowNode, run, close=lambda node: node.close(), args=args,
                    number_example='0.006', executor_class=EventsExecutor,
                    prepare=lambda node: node.subscribe(),
                    summary=__doc__.splitlines()[0], declarations=parameter_declarations)


if __name__ == '__main__':
    sys.exit(main())
