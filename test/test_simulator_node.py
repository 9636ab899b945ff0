"""Tests of the simulator node with real rclpy and real DDS between separate processes.

The node under test runs as a child process (`python -m rotor_impact_sim.nodes.simulator`);
this process talks to it through a probe node: topics, the node's parameter services, ~/reset
and ~/pause, and signals. conftest.py gives the session its own ROS domain id.
"""

import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from fuzz_examples import examples
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMessage
from rotor_impact_sim.core import ModelParameters, PARAMETER_SPECS, Simulation
from rotor_impact_sim.core.processes import stop_node
from rotor_impact_sim.core.text import list_text, SHOWN_VALUES
from rotor_impact_sim.interface import ros_conversions as conv, topics
from rotor_impact_sim.interface.codec import split_stamp
from rotor_impact_sim.interface.ros_conversions import (ClearanceCommandError,
                                                        parse_clearance_command)
from rotor_impact_sim.live.scene import (BODY_FREE_COLOR, BODY_SIDE, CASING_HEIGHT, CONTACT_COLOR,
                                         DISPLACEMENT_SCALE, NAMESPACES, STOP_COLOR, STOP_SIZE)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from test_bag_support import wait_for, wait_for_log
from visualization_msgs.msg import MarkerArray
import yaml

REPOSITORY = Path(__file__).resolve().parent.parent
PUBLISH_RATE = 250.0  # Hz for the shared node: enough to check, light for the Python probe
START_TIMEOUT = 60.0  # s; the first start may compile the core with numba
A = 1e-3  # m, default baseplate amplitude
ALPHA = 1.0  # 1/s, default rise rate
K_1 = 1.5e6  # N/m
B = 1.5e3  # N s/m

pytestmark = pytest.mark.ros


# --- helpers --------------------------------------------------------------------------------
def node_environment():
    """Environment for a node process: ours (with the test domain) + the source tree."""
    environment = dict(os.environ)
    paths = [str(REPOSITORY)] + [p for p in environment.get('PYTHONPATH', '').split(os.pathsep)
                                 if p]
    environment['PYTHONPATH'] = os.pathsep.join(paths)
    return environment


def start_node_logged(module, log_path, parameters=(), namespace=None):
    """Start `python -m module --ros-args ...` as a child process logging to log_path."""
    argv = [sys.executable, '-m', module, '--ros-args']
    if namespace:
        argv += ['-r', f'__ns:={namespace}']
    for name, value in parameters:
        argv += ['-p', f'{name}:={value}']
    log = open(log_path, 'w')
    process = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=node_environment())
    log.close()
    return process


def start_simulator(log_path, parameters=(), namespace=None):
    """Start the simulator node as a child process logging to log_path."""
    return start_node_logged('rotor_impact_sim.nodes.simulator', log_path, parameters, namespace)


def stop_process(process, signum=signal.SIGINT, timeout=10.0):
    """Signal a process and wait for it; kill it if it does not end; return its exit code."""
    return stop_node(process, signum, timeout)


PROBE_PRIORITY = 30  # below every node's default: the probe must not delay what it watches


def keep_up_with_real_time_nodes(threads):
    """Run a probe's threads (its executor's, its middleware's) SCHED_FIFO where permitted.

    The nodes run real-time where the system permits it; a probe left with ordinary
    scheduling beside them on a busy machine misses their states, and a test would then read
    the machine's load as the node's behaviour. Elsewhere the probe runs as it is.
    """
    for thread in threads:
        try:
            os.sched_setscheduler(int(thread), os.SCHED_FIFO, os.sched_param(PROBE_PRIORITY))
        except OSError:
            return


class Probe:
    """A node in this process that records what the simulator publishes and calls its services.

    Message lists are appended by the executor thread; read them through snapshot().
    """

    def __init__(self, namespace='/'):
        threads_before = set(os.listdir('/proc/self/task'))
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('test_probe', namespace=namespace, context=self.context)
        self.lock = threading.Lock()
        self.states = {joint: [] for joint in conv.JOINT_NAMES}
        self.clearances = []  # (receipt time, [c_1, c_2])
        self.diagnostics = []  # (receipt time, DiagnosticStatus)
        self.clock = []  # simulated seconds
        self.scenes = []  # (receipt time, MarkerArray)
        self.casing_p2p = []  # (receipt time, m)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for joint in conv.JOINT_NAMES:
            self.node.create_subscription(JointState, f'{joint}/state',
                                          self._recorder(self.states[joint]), 100)
        self.node.create_subscription(
            Float64MultiArray, 'clearance/state',
            lambda m: self._append(self.clearances, (time.monotonic(), list(m.data))), latched)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                      lambda m: self._on_diagnostics(m, namespace), 10)
        self.node.create_subscription(
            ClockMessage, '/clock',
            lambda m: self._append(self.clock, conv.seconds_from_stamp(m.clock)), 100)
        self.node.create_subscription(
            MarkerArray, topics.SCENE_MARKERS, self._recorder(self.scenes), latched)
        self.node.create_subscription(
            Float64, topics.CASING_P2P,
            lambda m: self._append(self.casing_p2p, (time.monotonic(), m.data)), 10)
        self.command = self.node.create_publisher(Float64MultiArray, 'clearance/command', 10)
        self.set_parameters_client = self.node.create_client(
            SetParameters, 'simulator/set_parameters')
        self.get_parameters_client = self.node.create_client(
            GetParameters, 'simulator/get_parameters')
        self.reset_client = self.node.create_client(Trigger, 'simulator/reset')
        self.pause_client = self.node.create_client(SetBool, 'simulator/pause')
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._running = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        keep_up_with_real_time_nodes(set(os.listdir('/proc/self/task')) - threads_before)

    def _on_diagnostics(self, message, namespace):
        """Keep the statuses of this namespace's simulator (/diagnostics is shared)."""
        for status in message.status:
            if topics.is_status_of(status.name, namespace, topics.SIMULATION_TASK):
                self._append(self.diagnostics, (time.monotonic(), status,
                                                conv.seconds_from_stamp(message.header.stamp)))

    def _spin(self):
        while self._running and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _append(self, target, item):
        with self.lock:
            target.append(item)

    def _recorder(self, target):
        def record(message):
            self._append(target, (time.monotonic(), message))
        return record

    def snapshot(self, joint):
        """Arrays (receipt time, stamp [s], position, velocity, effort) received for a joint."""
        with self.lock:
            messages = list(self.states[joint])
        rows = [(received, conv.seconds_from_stamp(m.header.stamp), m.position[0],
                 m.velocity[0], m.effort[0]) for received, m in messages]
        return np.array(rows).reshape(-1, 5)

    def latest_stamp(self, joint='casing'):
        """Stamp [s] of the newest message of a joint, or None."""
        with self.lock:
            if not self.states[joint]:
                return None
            return conv.seconds_from_stamp(self.states[joint][-1][1].header.stamp)

    def latest_clearances(self):
        """Return the newest clearance/state data, or None."""
        with self.lock:
            return self.clearances[-1][1] if self.clearances else None

    def latest_diagnostics(self, after=0.0):
        """(level, message, values) of the newest diagnostics received after `after`, or None."""
        with self.lock:
            if not self.diagnostics or self.diagnostics[-1][0] < after:
                return None
            status = self.diagnostics[-1][1]
        return status.level, status.message, {kv.key: kv.value for kv in status.values}

    def call(self, client, request, timeout=10.0):
        """Call a service and return the response (fails the test on a timeout)."""
        assert client.wait_for_service(timeout_sec=timeout), f'{client.srv_name} not available'
        future = client.call_async(request)
        assert wait_for(future.done, timeout), f'{client.srv_name} did not answer'
        return future.result()

    def set_parameter(self, name, value):
        """Set one parameter of the simulator through its service; return SetParametersResult."""
        message = Parameter(name, value=value).to_parameter_msg()
        request = SetParameters.Request(parameters=[message])
        return self.call(self.set_parameters_client, request).results[0]

    def get_parameter(self, name):
        """Value of one simulator parameter, through its service."""
        response = self.call(self.get_parameters_client, GetParameters.Request(names=[name]))
        return parameter_value_to_python(response.values[0])

    def send_clearance_command(self, values):
        """Publish one clearance/command once the simulator subscribes to it."""
        assert wait_for(lambda: self.command.get_subscription_count() > 0, 10.0)
        message = Float64MultiArray()
        message.data = [float(v) for v in values]
        self.command.publish(message)

    def close(self):
        """Stop spinning and shut the probe's context down."""
        self._running = False
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def wait_for_stamp(probe, stamp, timeout, joint='casing'):
    """Wait until a message of the joint with a stamp >= stamp [s] arrived."""
    return wait_for(lambda: (probe.latest_stamp(joint) or -1.0) >= stamp, timeout)


def baseplate_formula(t, omega=100.0):
    """y_z and dy_z/dt of equation (6) for a constant omega [rad/s] from t = 0."""
    rise = 1.0 - np.exp(-ALPHA * t)
    y = A * rise * np.sin(omega * t)
    dy = A * (ALPHA * np.exp(-ALPHA * t) * np.sin(omega * t) + rise * omega * np.cos(omega * t))
    return y, dy


# --- fixtures -------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def probe():
    probe = Probe()
    yield probe
    probe.close()


@pytest.fixture(scope='module')
def simulator(tmp_path_factory, probe):
    """One simulator process shared by the tests below, at 250 Hz and real time."""
    log_path = tmp_path_factory.mktemp('simulator') / 'simulator.log'
    process = start_simulator(log_path, [('publish_rate', PUBLISH_RATE)])
    try:
        started = wait_for(lambda: all(probe.latest_stamp(j) is not None
                                       for j in conv.JOINT_NAMES) or process.poll() is not None,
                           START_TIMEOUT)
        assert started and process.poll() is None, (
            f'simulator did not start publishing:\n{log_path.read_text()}')
        process.log_path = log_path
        yield process
    finally:
        stop_process(process)


# --- pure conversions -----------------------------------------------------------------------
@pytest.mark.parametrize('data, expected', [
    ([0.004, 0.005], (0.004, 0.005)),
    ([0.003], (0.003, 0.003)),
    ([0.05], (0.05, 0.05)),
])
def test_clearance_command_accepts_one_or_two_values(data, expected):
    assert parse_clearance_command(data, max_clearance=0.05) == expected


@pytest.mark.parametrize('data, problem', [
    ([], 'got 0'),
    ([0.001, 0.002, 0.003], 'got 3'),
    ([math.nan], 'finite'),
    ([0.004, math.inf], 'finite'),
    ([0.0], '> 0'),
    ([-0.002, 0.004], '> 0'),
    ([0.051], 'max_clearance'),
])
def test_clearance_command_refusals_name_the_problem(data, problem):
    with pytest.raises(ClearanceCommandError, match=re.escape(problem)):
        parse_clearance_command(data, max_clearance=0.05)


@settings(max_examples=examples(200), deadline=None)
@given(data=st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=2000))
def test_a_refused_command_is_shown_in_full_up_to_a_few_values_then_cut(data):
    text = list_text(data)
    if len(data) <= SHOWN_VALUES:
        assert text == repr(data)
    else:
        assert text.startswith(repr(data[:SHOWN_VALUES])[:-1] + ', ...')
        assert text.endswith(f'({len(data)} values)]') and len(text) < 300


def test_stamps_round_trip_to_the_nanosecond():
    # As the simulator stamps a tick: simulated seconds rounded to ns, split as a Time.
    for seconds in (0.0, 0.001, 1.5, 12.345678901, 1e5 + 0.25):
        sec, nanosec = split_stamp(round(seconds * 1e9))
        assert 0 <= nanosec < 1_000_000_000
        assert abs(sec + nanosec * 1e-9 - seconds) < 1e-9 * max(1.0, seconds / 1e5)
    assert split_stamp(round(0.001 * 1e9)) == (0, 1_000_000)


# --- parameters and defaults (node built in this process, not spun) --------------------------
class _Yaml12Loader(yaml.SafeLoader):
    """PyYAML with YAML 1.2 floats: '1.5e6' is a number, as ROS's own parser reads it."""


_Yaml12Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?$'),
    list('-+0123456789.'))


def test_declared_defaults_equal_config_params_yaml():
    from rotor_impact_sim.interface.simulator_parameters import ALL_PARAMETER_NAMES
    from rotor_impact_sim.nodes.simulator import SimulatorNode
    params_file = REPOSITORY / 'config' / 'params.yaml'
    with open(params_file) as stream:
        configured = yaml.load(stream, Loader=_Yaml12Loader)['/**']['ros__parameters']
    assert set(configured) == set(ALL_PARAMETER_NAMES)
    context = Context()
    rclpy.init(context=context)
    try:
        built_in = SimulatorNode(context=context, namespace='/defaults_check')
        # The same file read by ROS itself (rcl's YAML parser), as `ros2 launch` would pass it.
        from_file = SimulatorNode(context=context, namespace='/file_check',
                                  cli_args=['--ros-args', '--params-file', str(params_file)])
        for name in ALL_PARAMETER_NAMES:
            default = built_in.get_parameter(name).value
            assert default == configured[name] and type(default) is type(configured[name]), name
            assert from_file.get_parameter(name).value == default, name
            assert type(from_file.get_parameter(name).value) is type(default), name
        for name, spec in PARAMETER_SPECS.items():
            descriptor = built_in.describe_parameter(name)
            assert spec.symbol in descriptor.description and spec.unit in descriptor.description
            assert descriptor.floating_point_range, name
        built_in.destroy_node()
        from_file.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


# --- the running node -----------------------------------------------------------------------
def test_publishes_four_joint_states_stamped_with_simulation_time(probe, simulator):
    # Discovery can take a few seconds on a loaded machine, so wait for 2.6 s of data.
    with probe.lock:
        first_stamp = conv.seconds_from_stamp(probe.states['baseplate'][0][1].header.stamp)
    assert wait_for_stamp(probe, max(3.0, first_stamp + 2.6), 30.0, 'baseplate')
    data = {joint: probe.snapshot(joint) for joint in conv.JOINT_NAMES}
    with probe.lock:
        first = {joint: probe.states[joint][0][1] for joint in conv.JOINT_NAMES}
    for joint, message in first.items():
        assert list(message.name) == [joint]
        assert len(message.position) == len(message.velocity) == len(message.effort) == 1
    period = 1.0 / PUBLISH_RATE
    for joint, rows in data.items():
        steps = np.diff(rows[:, 1])
        assert np.all(steps > 0), f'{joint} stamps not increasing'
        ticks = np.round(steps / period)
        assert np.all(ticks >= 1) and np.allclose(steps, ticks * period, atol=1e-9), joint
        # Gaps are skipped ticks (overruns) or messages this process was too busy to take;
        # a loaded 2-core machine shows ~10 %, so only a systematic loss fails.
        assert np.mean(ticks == 1) > 0.7, f'{joint}: too many missed ticks'

    # Simulated time runs with the wall clock (real_time_factor 1): the offset between receipt
    # and stamp stays put. Its lower envelope, the least delay over half a second, is the
    # pure latency: a backlog of this process after discovery only adds to it. A slip of the
    # simulator (re-anchored after a stall, as designed) is in its diagnostics.
    base = data['baseplate']
    steady = base[base[:, 1] > max(0.5, first_stamp + 0.3)]
    offset = steady[:, 0] - steady[:, 1]
    span = steady[-1, 1] - steady[0, 1]
    early = steady[:, 1] < steady[0, 1] + 0.5
    late = steady[:, 1] > steady[-1, 1] - 0.5
    drift = np.min(offset[late]) - np.min(offset[early])
    assert wait_for(lambda: probe.latest_diagnostics() is not None, 5.0)
    slipped = float(probe.latest_diagnostics()[2]['slip_time_total_s'])
    assert span > 2.0 and abs(drift) < 0.02 * span + slipped, (drift, span, slipped)

    # The baseplate is exactly equation (6) at the stamped time: stamps are simulation time.
    y, dy = baseplate_formula(base[:, 1])
    np.testing.assert_allclose(base[:, 2], y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(base[:, 3], dy, rtol=0, atol=1e-10)
    late = base[base[:, 1] > base[-1, 1] - 0.2]
    assert 0.9e-3 < np.max(np.abs(late[:, 2])) <= 1.0e-3  # ~1 mm once the rise is over

    # Efforts: the contact force acts on casing and impact body with opposite signs; the
    # baseplate carries the suspension force; the rotor the motor torque M_Z - k_M dPhi/dt.
    by_stamp = {joint: {round(row[1] * 1e9): row for row in rows} for joint, rows in data.items()}
    common = set.intersection(*(set(s) for s in by_stamp.values()))
    assert len(common) > 100
    for key in common:
        casing, impact = by_stamp['casing'][key], by_stamp['impact_body'][key]
        rotor, plate = by_stamp['rotor'][key], by_stamp['baseplate'][key]
        assert casing[4] == -impact[4]
        suspension = K_1 * (casing[2] - plate[2]) + B * (casing[3] - plate[3])
        assert plate[4] == pytest.approx(suspension, rel=1e-9, abs=1e-9)
        assert rotor[4] == pytest.approx(100.0 - 8.0 * rotor[3], rel=1e-12, abs=1e-12)
        assert 0.0 < rotor[3] < 13.0  # runs up towards M_Z / k_M = 12.5 rad/s
        assert abs(casing[2]) < 0.05 and abs(impact[2]) < 0.05
    assert np.any(data['impact_body'][:, 4] != 0.0), 'no contact force seen in 3 s'

    # Diagnostics carry the casing p2p over the states of their period (about one second),
    # for monitors that do not read the 1-kHz states: some run of consecutive states has it.
    asked = time.monotonic()
    assert wait_for(lambda: probe.latest_diagnostics(after=asked + 0.2) is not None, 5.0)
    p2p = float(probe.latest_diagnostics()[2]['casing_p2p_m'])
    received = probe.snapshot('casing')
    casing = received[:, 2]
    runs = [np.ptp(np.lib.stride_tricks.sliding_window_view(casing, n), axis=1)
            for n in range(int(0.8 * PUBLISH_RATE), int(1.2 * PUBLISH_RATE))]
    nearest = min(np.min(np.abs(run - p2p)) for run in runs)
    if nearest > 1e-5 * p2p:
        # On a loaded machine this probe can lose states (a gap in their stamps), one of
        # which may hold the extreme the simulator saw: then only close, not exact.
        recent = received[received[:, 1] > received[-1, 1] - 2.0, 1]
        assert np.any(np.diff(recent) > 1.5 / PUBLISH_RATE), (nearest, p2p)
        assert nearest <= 0.02 * p2p, (nearest, p2p)


def test_joint_states_carries_the_four_joints_as_their_own_topics_do(probe, simulator):
    combined = []
    probe.node.create_subscription(JointState, topics.JOINT_STATES,
                                   probe._recorder(combined), 100)
    assert probe.set_parameter('publish_joint_states', True).successful
    assert wait_for(lambda: len(combined) >= 200, 10.0), len(combined)
    assert probe.set_parameter('publish_joint_states', False).successful
    time.sleep(0.5)
    with probe.lock:
        messages = [message for _, message in combined]
        per_joint = {joint: {(m.header.stamp.sec, m.header.stamp.nanosec): m
                             for _, m in probe.states[joint]} for joint in conv.JOINT_NAMES}
    compared = 0
    for message in messages:
        assert list(message.name) == list(conv.JOINT_NAMES)
        stamp = (message.header.stamp.sec, message.header.stamp.nanosec)
        if not all(stamp in per_joint[joint] for joint in conv.JOINT_NAMES):
            continue  # a per-joint message the probe has not received yet
        for index, joint in enumerate(conv.JOINT_NAMES):
            own = per_joint[joint][stamp]
            assert (message.position[index], message.velocity[index], message.effort[index]) \
                == (own.position[0], own.velocity[0], own.effort[0])
        compared += 1
    assert compared >= 100
    count = len(combined)
    time.sleep(0.3)
    assert len(combined) == count  # switched off


def test_clearance_state_is_latched_for_late_joiners(probe, simulator):
    received = []
    late_node = rclpy.create_node('late_joiner', context=probe.context)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    late_node.create_subscription(Float64MultiArray, 'clearance/state',
                                  lambda m: received.append(list(m.data)), latched)
    probe.executor.add_node(late_node)
    try:
        assert wait_for(lambda: received, 5.0)
        assert received[0] == [0.006, 0.006]
    finally:
        probe.executor.remove_node(late_node)
        late_node.destroy_node()


def nanoseconds(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_scene_markers_show_the_states_of_the_same_stamp(probe, simulator):
    c_1, c_2 = probe.get_parameter('upper_clearance'), probe.get_parameter('lower_clearance')
    with probe.lock:
        start = len(probe.scenes)
    assert wait_for(lambda: len(probe.scenes) >= start + 15, 10.0), 'no scene/markers'
    time.sleep(0.2)  # the states of those stamps were published before them
    with probe.lock:
        scenes = [message for _, message in probe.scenes[start:]]
    rows = {joint: {round(row[1] * 1e9): row for row in probe.snapshot(joint)}
            for joint in ('casing', 'impact_body', 'rotor', 'baseplate')}
    s = DISPLACEMENT_SCALE
    matched = 0
    for message in scenes:
        assert tuple(marker.ns for marker in message.markers) == NAMESPACES
        assert {(marker.id, marker.header.frame_id) for marker in message.markers} == {
            (0, 'base')}
        drawn = {marker.ns: marker for marker in message.markers}
        stamp = nanoseconds(drawn['casing'].header.stamp)
        if not all(stamp in by_stamp for by_stamp in rows.values()):
            continue  # a state this process was too busy to take
        matched += 1
        y = rows['casing'][stamp][2]
        y_t, contact = rows['impact_body'][stamp][2], rows['impact_body'][stamp][4]
        phi, y_z = rows['rotor'][stamp][2], rows['baseplate'][stamp][2]

        def height(part):
            return drawn[part].pose.position.z

        assert height('casing') == pytest.approx(CASING_HEIGHT + s * y, abs=1e-12)
        assert height('impact_body') == pytest.approx(CASING_HEIGHT + s * y_t, abs=1e-12)
        assert height('baseplate') == pytest.approx(s * y_z, abs=1e-12)
        assert height('upper_stop') - STOP_SIZE[2] / 2 == pytest.approx(
            CASING_HEIGHT + s * (y + c_1) + BODY_SIDE / 2, abs=1e-12)
        assert height('lower_stop') + STOP_SIZE[2] / 2 == pytest.approx(
            CASING_HEIGHT + s * (y - c_2) - BODY_SIDE / 2, abs=1e-12)
        rotor, unbalance = drawn['rotor'].pose.position, drawn['unbalance'].pose.position
        angle = math.atan2(unbalance.z - rotor.z, unbalance.x - rotor.x)
        assert math.cos(angle - phi) == pytest.approx(1.0, abs=1e-12)

        def color(part):
            value = drawn[part].color
            return (value.r, value.g, value.b, value.a)

        # The impact body's effort is F_I1 + F_I2: negative while the upper stop pushes.
        assert color('impact_body') == (CONTACT_COLOR if contact else BODY_FREE_COLOR)
        assert color('upper_stop') == (CONTACT_COLOR if contact < 0.0 else STOP_COLOR)
        assert color('lower_stop') == (CONTACT_COLOR if contact > 0.0 else STOP_COLOR)
    assert matched >= len(scenes) // 2, (matched, len(scenes))
    # From the latest tick at a visual rate, not one scene per tick.
    stamps = [nanoseconds(message.markers[0].header.stamp) for message in scenes]
    states = [key for key in rows['casing'] if stamps[0] <= key <= stamps[-1]]
    assert len(set(stamps)) == len(stamps) and len(stamps) < len(states) / 2
    assert (probe.get_parameter('upper_clearance'), probe.get_parameter('lower_clearance')) == (
        c_1, c_2)


def test_casing_p2p_is_the_peak_to_peak_of_the_last_second_of_states(probe, simulator):
    with probe.lock:
        start = len(probe.casing_p2p)
    assert wait_for(lambda: len(probe.casing_p2p) >= start + 6, 5.0), 'no casing/p2p'
    time.sleep(0.2)
    with probe.lock:
        values = [value for _, value in probe.casing_p2p[start:]]
    casing = probe.snapshot('casing')
    stamps, positions = casing[:, 1], casing[:, 2]
    # Each value is max - min of Y over the states of one second of simulated time, [t - 1, t]
    # with t a state's stamp; the window's first stamp, rounded, may be in or out.
    windows = set()
    for end in range(len(stamps)):
        for side in ('left', 'right'):
            first = np.searchsorted(stamps[:end + 1], stamps[end] - 1.0, side=side)
            if stamps[end] - stamps[first] > 0.99:
                windows.add(float(np.ptp(positions[first:end + 1])))
    matched = sum(value in windows for value in values)
    # A state this process was too busy to take may have been a window's extreme.
    assert matched > len(values) / 2, (values, len(windows))


def test_scene_rate_zero_publishes_no_scene(probe, simulator):
    assert probe.set_parameter('scene_rate', 0.0).successful
    try:
        time.sleep(0.3)  # a scene sent before the change arrives
        with probe.lock:
            count = len(probe.scenes)
        assert wait_for_stamp(probe, probe.latest_stamp() + 1.0, 5.0)
        assert len(probe.scenes) == count
    finally:
        assert probe.set_parameter('scene_rate', 30.0).successful
    assert wait_for(lambda: len(probe.scenes) > count, 3.0), 'the scene did not come back'


def test_refuses_bad_clearance_commands_and_keeps_running(probe, simulator):
    bad_commands = [[math.nan, 0.006], [math.inf], [-0.001], [0.0], [0.004, 0.004, 0.004], [],
                    [0.06], [0.004, 0.07], [1e-320], [0.004, 5e-324]]
    received_before = len(probe.clearances)
    for command in bad_commands:
        probe.send_clearance_command(command)
        time.sleep(0.05)
    sent = time.monotonic()

    def all_refused():
        report = probe.latest_diagnostics(after=sent)
        return report and int(report[2]['refused_clearance_commands']) >= len(bad_commands)
    assert wait_for(all_refused, 3.0), probe.latest_diagnostics()
    assert simulator.poll() is None
    with probe.lock:
        since = [data for _, data in probe.clearances[received_before:]]
    assert all(data == [0.006, 0.006] for data in since), since
    assert probe.latest_clearances() == [0.006, 0.006]
    stamp = probe.latest_stamp()
    assert wait_for_stamp(probe, stamp + 0.1, 2.0), 'states stopped after bad commands'
    log = simulator.log_path.read_text()
    assert 'refused clearance command' in log and 'must be finite' in log


def test_good_clearance_command_takes_effect(probe, simulator):
    probe.send_clearance_command([0.004, 0.005])
    assert wait_for(lambda: probe.latest_clearances() == [0.004, 0.005], 3.0)
    assert probe.get_parameter('upper_clearance') == 0.004
    assert probe.get_parameter('lower_clearance') == 0.005
    probe.send_clearance_command([0.006])
    assert wait_for(lambda: probe.latest_clearances() == [0.006, 0.006], 3.0)
    report_after = time.monotonic()
    assert wait_for(lambda: probe.latest_diagnostics(after=report_after), 2.5)
    assert float(probe.latest_diagnostics()[2]['upper_clearance_m']) == 0.006


def test_valid_parameter_change_takes_effect_continuously(probe, simulator):
    result = probe.set_parameter('excitation_frequency', 120.0)
    assert result.successful, result.reason
    # The probe's latest state when the answer came: on a loaded machine the probe lags the
    # simulator, so where the change took effect is read off the states themselves.
    changed_at = probe.latest_stamp('baseplate')

    def explained():
        """(stamps, explained by 100 rad/s, by 120 rad/s) of the states since the change."""
        window = probe.snapshot('baseplate')
        window = window[window[:, 1] > changed_at - 0.2]
        # y_z = A r sin(theta), dy_z = A (alpha (1 - r) sin(theta) + r omega cos(theta)), with
        # r the rise: at the omega in force sin^2 + cos^2 is 1 at every sample, whatever phase.
        t, y, dy = window[:, 1], window[:, 2], window[:, 3]
        rise = 1.0 - np.exp(-ALPHA * t)
        sine = y / (A * rise)

        def at(omega):
            cosine = (dy - A * ALPHA * (1.0 - rise) * sine) / (A * rise * omega)
            return np.abs(sine ** 2 + cosine ** 2 - 1.0) <= 1e-9
        return t, at(100.0), at(120.0)

    assert wait_for(lambda: np.any(explained()[2][-50:]), 10.0), 'the change never took effect'
    assert wait_for_stamp(probe, probe.latest_stamp('baseplate') + 0.2, 3.0, 'baseplate')
    base = probe.snapshot('baseplate')
    t, old, new = explained()
    switch = int(np.argmax(new & ~old))  # the first state only 120 rad/s explains
    assert new[switch] and not old[switch]
    assert np.all(old[:switch]) and np.all(new[switch:]), 'not one lasting change'
    # The excitation stays continuous through the change: no step between samples.
    switched_at = t[switch]
    around = base[(base[:, 1] > switched_at - 0.2) & (base[:, 1] < switched_at + 0.2)]
    step_bound = A * 120.0 * np.diff(around[:, 1]) * 1.05
    assert np.all(np.abs(np.diff(around[:, 2])) <= step_bound)

    result = probe.set_parameter('real_time_factor', 2.0)
    assert result.successful, result.reason
    time.sleep(0.2)
    start_wall = time.monotonic()
    time.sleep(2.0)
    # Simulated seconds per wall second: the slope of the stamps against their receipt times
    # over 2 s, which a busy machine's late and then bunched deliveries do not tilt as they
    # tilt a ratio of two single samples.
    casing = probe.snapshot('casing')
    window = casing[casing[:, 0] > start_wall]
    rate = np.polyfit(window[:, 0], window[:, 1], 1)[0]
    assert rate == pytest.approx(2.0, rel=0.1)

    result = probe.set_parameter('publish_clock', True)
    assert result.successful, result.reason
    assert wait_for(lambda: len(probe.clock) > 20, 3.0), 'no /clock'
    with probe.lock:
        clock = list(probe.clock)
    assert np.all(np.diff(clock) > 0)
    # /clock is the states' time: its latest value is a state's stamp (the probe's states may
    # lag its /clock on a busy machine, so it waits for them first).
    assert wait_for_stamp(probe, clock[-1], 3.0)
    stamps = probe.snapshot('casing')[:, 1]
    assert np.min(np.abs(stamps - clock[-1])) < 1e-6
    for name, value in (('publish_clock', False), ('real_time_factor', 1.0),
                        ('excitation_frequency', 100.0)):
        assert probe.set_parameter(name, value).successful


@pytest.mark.parametrize('name, value, reason', [
    ('impact_mass', -1.0, 'impact_mass'),
    ('impact_mass', 0.0, 'impact_mass (m_t) must be > 0 kg'),
    ('impact_mass', 'heavy', 'type'),
    ('suspension_stiffness', math.nan, 'suspension_stiffness'),
    ('upper_clearance', 0.06, 'max_clearance'),
    ('max_clearance', 0.004, 'exceeds max_clearance'),
    ('gravity_reference', 'sideways', 'gravity_reference'),
    ('real_time_factor', -1.0, 'real_time_factor'),
    ('real_time_factor', 5e-324, 'real_time_factor must be 0 or >= 1e-06'),
    ('publish_rate', 5e-324, 'publish_rate must be 0 or >= 1e-06'),
    ('scene_rate', -1.0, 'scene_rate'),
    ('scene_rate', 1000.0, 'scene_rate'),
    ('scene_rate', math.nan, 'scene_rate'),
    ('scene_rate', 5e-324, 'scene_rate must be 0 (no scene) or >= 1e-06 Hz'),
])
def test_invalid_parameter_is_refused_with_a_reason(probe, simulator, name, value, reason):
    before = probe.get_parameter(name)
    result = probe.set_parameter(name, value)
    assert not result.successful
    assert reason in result.reason
    assert probe.get_parameter(name) == before
    assert simulator.poll() is None


def test_a_duration_already_past_is_refused_and_the_run_goes_on(probe, simulator):
    before = probe.get_parameter('duration')
    assert wait_for_stamp(probe, 0.01, timeout=10.0)  # the simulated time is past 1 ms
    result = probe.set_parameter('duration', 0.001)
    assert not result.successful
    assert 'duration 0.001 s is already past: the simulated time is' in result.reason
    assert probe.get_parameter('duration') == before
    assert simulator.poll() is None


def test_diagnostics_are_stamped_in_simulated_time_as_the_states_are(probe, simulator):
    asked = time.monotonic()
    assert wait_for(lambda: probe.latest_diagnostics(after=asked), 2.5)
    with probe.lock:
        _, status, stamp = probe.diagnostics[-1]
    values = {kv.key: kv.value for kv in status.values}
    assert stamp == pytest.approx(float(values['sim_time_s']), rel=1e-5, abs=1e-5)
    assert abs(stamp - probe.latest_stamp()) < 2.0  # the states' time base, not 1970 + wall
    assert status.name == '/simulator: simulation' and status.hardware_id == 'rotor_impact_sim'


def test_start_paused_is_read_only_after_the_start(probe, simulator):
    result = probe.set_parameter('start_paused', True)
    assert not result.successful and 'read-only' in result.reason.lower(), result.reason
    assert probe.get_parameter('start_paused') is False


def test_an_integer_for_a_float_parameter_is_the_same_number(probe, simulator):
    try:
        assert probe.set_parameter('impact_mass', 20).successful
        assert probe.get_parameter('impact_mass') == 20.0
        assert isinstance(probe.get_parameter('impact_mass'), float)
    finally:
        assert probe.set_parameter('impact_mass', 25.0).successful
    assert not probe.set_parameter('impact_mass', 'heavy').successful
    assert wait_for(lambda: 'refused: impact_mass must be a floating-point number, e.g. '
                    "impact_mass:=25.0; got 'heavy'" in simulator.log_path.read_text(), 2.0)


def test_gravity_reference_change_waits_for_reset(probe, simulator):
    assert probe.set_parameter('gravity_reference', 'absolute').successful
    asked = time.monotonic()
    assert wait_for(lambda: probe.latest_diagnostics(after=asked), 2.5)
    values = probe.latest_diagnostics()[2]
    assert values['gravity_reference'] == 'equilibrium'
    assert values['gravity_reference_pending'] == 'absolute'
    try:
        response = probe.call(probe.reset_client, Trigger.Request())
        assert response.success, response.message
        assert wait_for(lambda: (probe.latest_stamp() or 1.0) < 0.5, 3.0)
        # From the unstretched springs the casing starts at -(m + m_R + m_t) g / k_1 and
        # moves on as the model says (the first state this probe saw may not be the first).
        casing = probe.snapshot('casing')
        restart = np.nonzero(np.diff(casing[:, 1]) < 0)[0][-1] + 1
        first = casing[restart]
        assert first[1] < 0.1
        in_force = {name: probe.get_parameter(name) for name in ModelParameters().as_dict()}
        model = Simulation(ModelParameters(**in_force))
        assert model.state[0] == pytest.approx(-(100.0 + 40.0 + 25.0) * 9.81 / K_1, rel=1e-12)
        model.advance_to(first[1])
        assert first[2] == pytest.approx(model.state[0], rel=1e-6, abs=1e-9)
    finally:
        assert probe.set_parameter('gravity_reference', 'equilibrium').successful
        assert probe.call(probe.reset_client, Trigger.Request()).success


def test_reset_restarts_simulation_time(probe, simulator):
    assert wait_for_stamp(probe, 0.5, 3.0)
    response = probe.call(probe.reset_client, Trigger.Request())
    assert response.success, response.message
    answered = time.monotonic()
    assert wait_for(lambda: (probe.latest_stamp() or 1.0) < 0.3, 2.0)
    assert wait_for_stamp(probe, 0.3, 2.0)
    casing = probe.snapshot('casing')
    after = casing[casing[:, 0] > answered]
    restart = np.nonzero(np.diff(after[:, 1]) < 0)[0]
    after = after[restart[-1] + 1:] if len(restart) else after  # a tick in flight may precede
    assert after[0, 1] < 0.1
    assert np.all(np.diff(after[:, 1]) > 0)
    assert abs(after[0, 2]) < 1e-4  # from rest at equilibrium


def test_pause_stops_time_and_resume_continues(probe, simulator):
    response = probe.call(probe.pause_client, SetBool.Request(data=True))
    assert response.success, response.message
    time.sleep(0.3)
    paused_stamp = probe.latest_stamp()
    asked = time.monotonic()
    time.sleep(1.1)
    assert probe.latest_stamp() == paused_stamp, 'stamps kept advancing while paused'
    level, message, values = probe.latest_diagnostics(after=asked)
    assert values['state'] == 'paused' and level == DiagnosticStatus.OK
    response = probe.call(probe.pause_client, SetBool.Request(data=False))
    assert response.success, response.message
    resumed_at = time.monotonic()
    assert wait_for_stamp(probe, paused_stamp + 0.2, 2.0)
    casing = probe.snapshot('casing')
    resumed = casing[casing[:, 0] > resumed_at]
    assert resumed[0, 1] - paused_stamp < 0.05  # continues where it stopped, no jump


def test_falling_behind_is_reported_in_diagnostics(probe, simulator):
    # 1000 x real time is more than any machine integrates: 4 s of simulated time per tick.
    # How ticks are skipped and the time base re-anchored is test_realtime's (a fake clock);
    # here: that the node reports it and keeps running.
    assert probe.set_parameter('real_time_factor', 1000.0).successful
    asked = time.monotonic()
    try:
        def slipping():
            report = probe.latest_diagnostics(after=asked + 1.0)
            return report and int(report[2]['slips_total']) > 0
        assert wait_for(slipping, 5.0), probe.latest_diagnostics()
        level, message, values = probe.latest_diagnostics()
        assert level == DiagnosticStatus.WARN and 'running behind' in message, message
        assert int(values['overruns_total']) > 0
        assert 0.0 < float(values['real_time_factor_achieved']) < 1000.0
        assert simulator.poll() is None
    finally:
        assert probe.set_parameter('real_time_factor', 1.0).successful
    assert probe.call(probe.reset_client, Trigger.Request()).success
    assert wait_for(lambda: (probe.latest_stamp() or 1.0) < 0.3, 2.0)


def test_divergence_is_never_published_and_reset_recovers(probe, simulator):
    for name, value in (('upper_clearance', 0.05), ('lower_clearance', 0.05),
                        ('excitation_frequency', 103.5), ('excitation_amplitude', 0.9)):
        assert probe.set_parameter(name, value).successful
    try:
        def diverged():
            report = probe.latest_diagnostics()
            return report and report[2]['state'] == 'diverged'
        assert wait_for(diverged, 10.0), probe.latest_diagnostics()
        level, message, _ = probe.latest_diagnostics()
        assert level == DiagnosticStatus.ERROR and 'diverged' in message
        stopped_stamp = probe.latest_stamp()
        time.sleep(0.5)
        assert probe.latest_stamp() == stopped_stamp
        for joint in ('casing', 'impact_body'):
            positions = probe.snapshot(joint)[:, 2]
            assert np.all(np.isfinite(positions)) and np.all(np.abs(positions) <= 1.0)
        assert not probe.call(probe.pause_client, SetBool.Request(data=False)).success
        assert 'simulation stopped' in simulator.log_path.read_text()
    finally:
        for name, value in (('excitation_amplitude', 0.001), ('excitation_frequency', 100.0),
                            ('upper_clearance', 0.006), ('lower_clearance', 0.006)):
            assert probe.set_parameter(name, value).successful
    response = probe.call(probe.reset_client, Trigger.Request())
    assert response.success and 'running' in response.message
    assert wait_for(lambda: (probe.latest_stamp() or 1.0) < 0.3, 2.0)
    assert wait_for_stamp(probe, 0.3, 2.0)


def test_sigterm_ends_the_node_with_exit_code_0(simulator):
    simulator.send_signal(signal.SIGTERM)
    try:
        code = simulator.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        pytest.fail('simulator did not end within 5 s of SIGTERM')
    log = simulator.log_path.read_text()
    assert code == 0, log
    assert 'Traceback' not in log, log


# --- separate processes ---------------------------------------------------------------------
def test_ctrl_c_and_duration_end_the_node_with_exit_code_0(tmp_path):
    runs = {
        'sigint': start_simulator(tmp_path / 'sigint.log', [('publish_rate', 50.0)],
                                  namespace='/sigint_case'),
        'paced': start_simulator(tmp_path / 'paced.log', [('duration', 1.5)],
                                 namespace='/paced_case'),
        'fast': start_simulator(tmp_path / 'fast.log',
                                [('real_time_factor', 0.0), ('duration', 20.0),
                                 ('publish_rate', 100.0), ('publish_clock', True)],
                                namespace='/fast_case'),
    }
    logs = {name: tmp_path / f'{name}.log' for name in runs}
    try:
        assert wait_for_log(logs['sigint'], r'running:', START_TIMEOUT), logs['sigint'].read_text()
        runs['sigint'].send_signal(signal.SIGINT)
        for name, process in runs.items():
            process.wait(timeout=30.0)
    finally:
        for process in runs.values():
            stop_process(process, signal.SIGKILL)
    texts = {name: path.read_text() for name, path in logs.items()}
    for name, process in runs.items():
        assert process.returncode == 0, f'{name}:\n{texts[name]}'
        assert 'Traceback' not in texts[name], texts[name]

    def log_time(text, pattern):
        return float(re.search(r'\[(\d+\.\d+)\] \[[^\]]*simulator\]: ' + pattern, text).group(1))
    paced = log_time(texts['paced'], 'duration reached') - log_time(texts['paced'], 'running')
    assert 1.5 <= paced < 2.0  # real time
    assert 'duration reached at t = 20.000000 s' in texts['fast']
    fast = log_time(texts['fast'], 'duration reached') - log_time(texts['fast'], 'running')
    assert fast < 10.0  # 20 s of simulated time, as fast as possible


def test_another_twins_clock_and_a_foreign_casing_state_are_named(tmp_path):
    """Two simulators with publish_clock, and a second publisher of casing/state, said aloud."""
    namespace = '/shared_clock_a'
    probe = Probe(namespace=namespace)
    simulators = [start_simulator(tmp_path / f'{name}.log',
                                  [('publish_rate', 100.0), ('publish_clock', True)],
                                  namespace=f'/shared_clock_{name}') for name in ('a', 'b')]
    foreign = None

    def shared():
        latest = probe.latest_diagnostics()
        return (None, None) if latest is None else (latest[0], latest[2]['shared_topics'])

    try:
        clock = '/clock: /shared_clock_b/simulator'
        assert wait_for(lambda: shared() == (DiagnosticStatus.WARN, clock), START_TIMEOUT), \
            shared()
        assert 'other nodes publish its topics' in probe.latest_diagnostics()[1]
        foreign = probe.node.create_publisher(JointState, 'casing/state', 10)
        both = f'{namespace}/casing/state: {namespace}/test_probe; {clock}'
        assert wait_for(lambda: shared() == (DiagnosticStatus.WARN, both), 5.0), shared()
        stop_process(simulators[1])
        probe.node.destroy_publisher(foreign)
        assert wait_for(lambda: shared() == (DiagnosticStatus.OK, ''), 5.0), shared()
    finally:
        codes = [stop_process(process) for process in simulators]
        probe.close()
    log = (tmp_path / 'a.log').read_text()
    assert codes == [0, 0] and 'Traceback' not in log, log
    assert '/clock is also published by /shared_clock_b/simulator: its readers get' in log, log
    assert (f'{namespace}/casing/state is also published by {namespace}/test_probe') in log, log
    assert 'no other node publishes these topics now' in log, log


@pytest.mark.parametrize('parameter, problem', [
    (('impact_mass', '-1.0'), 'impact_mass'),
    (('impact_mass', '25'), 'impact_mass'),
    (('upper_clearance', '0.08'), 'max_clearance'),
    (('impact_mass', '0.0001'), 'too fast to simulate in real time'),
    (('scene_rate', '-5.0'), 'scene_rate'),
    (('publish_clock', '1'), 'publish_clock (it takes a boolean, e.g. true)'),
])
def test_invalid_configuration_exits_with_code_2(tmp_path, parameter, problem):
    log_path = tmp_path / 'bad.log'
    process = start_simulator(log_path, [parameter], namespace='/bad_case')
    try:
        code = process.wait(timeout=START_TIMEOUT)
    finally:
        stop_process(process, signal.SIGKILL)
    text = log_path.read_text()
    assert code == 2, text
    assert 'invalid configuration' in text and problem in text, text
    assert 'Traceback' not in text, text
