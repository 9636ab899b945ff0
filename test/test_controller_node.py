"""Tests of the controller node with real rclpy and DDS, the twin's nodes as separate processes.

The simulator and the controller run as child processes; this process watches them through a
probe node (test_simulator_node.Probe plus the controller's topics). conftest.py gives the
session its own ROS domain id. The closed-loop reference (the same ramp at a fixed clearance)
comes from the model core in this process.
"""

from contextlib import contextmanager
import math
import os
from pathlib import Path
import signal
import threading
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rotor_impact_sim.control import ClearanceSchedule
from rotor_impact_sim.control.learned import LearnedPairs
from rotor_impact_sim.core import ModelParameters
from rotor_impact_sim.interface import ros_conversions as conv, topics
from rotor_impact_sim.studies.control.scenario import run_fixed, Scenario
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool
from test_bag_support import wait_for, wait_for_log
from test_simulator_node import (Probe, start_node_logged, start_simulator, START_TIMEOUT,
                                 stop_process, wait_for_stamp)
import yaml

REPOSITORY = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.ros


def start_controller(log_path, parameters=(), namespace=None):
    """Start the controller node as a child process logging to log_path."""
    return start_node_logged('rotor_impact_sim.nodes.controller', log_path, parameters,
                             namespace)


class ControllerProbe(Probe):
    """The simulator probe plus what the controller publishes, with receipt times."""

    def __init__(self, namespace):
        super().__init__(namespace=namespace)
        self.commands = []  # (receipt time, c_1)
        self.estimates = []  # (receipt time, omega [rad/s])
        self.controller_status = []  # (receipt time, {key: value}, stamp [s])
        self.simulator_status = []  # (receipt time, {key: value})
        self.controller_levels = []  # (level, message) of each controller status
        self.node.create_subscription(
            Float64MultiArray, 'clearance/command',
            lambda m: self._append(self.commands, (time.monotonic(), m.data[0])), 100)
        self.node.create_subscription(
            Float64, 'controller/excitation_frequency',
            lambda m: self._append(self.estimates, (time.monotonic(), m.data)), 100)
        self.namespace = namespace
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                      self._on_controller_diagnostics, 50)

    def _on_controller_diagnostics(self, message):
        for status in message.status:
            values = {kv.key: kv.value for kv in status.values}
            if topics.is_status_of(status.name, self.namespace, topics.CONTROL_TASK):
                self._append(self.controller_status, (time.monotonic(), values,
                                                      conv.seconds_from_stamp(
                                                          message.header.stamp)))
                self._append(self.controller_levels, (status.level, status.message))
            elif topics.is_status_of(status.name, self.namespace, topics.SIMULATION_TASK):
                self._append(self.simulator_status, (time.monotonic(), values))

    def activity(self):
        """Return the controller's latest reported activity, or None."""
        with self.lock:
            return self.controller_status[-1][1]['activity'] if self.controller_status else None

    def series(self, name):
        """Return a copy of a recorded list."""
        with self.lock:
            return list(getattr(self, name))


# --- in this process -------------------------------------------------------------------------
@pytest.mark.parametrize('frame, names, position, velocity', [
    ('', ['baseplate'], [1e-3], [0.25]),  # the simulator's layout: read at fixed offsets
    ('odd frame', ['a', 'bb', 'ccc'], [1.5, 2.0, 3.0], []),
    ('x' * 7, [], [-2.5], [7.0, 8.0]),
])
def test_the_controllers_decoder_reads_what_rclpy_serializes(frame, names, position, velocity):
    # rclpy leaves arbitrary bytes in CDR padding: decoded values are compared, not bytes.
    from rclpy.serialization import serialize_message
    from rotor_impact_sim.interface.codec import CdrError, OneJointState
    from sensor_msgs.msg import JointState
    message = JointState(name=names, position=position, velocity=velocity, effort=[1.0])
    message.header.stamp.sec, message.header.stamp.nanosec = 12, 345678901
    message.header.frame_id = frame
    decoder = OneJointState('baseplate')
    assert decoder.decode(serialize_message(message)) == (
        12_345_678_901, position[0], velocity[0] if velocity else None, 1.0)
    with pytest.raises(CdrError, match='without a position'):
        decoder.decode(serialize_message(JointState()))
    with pytest.raises(CdrError):
        decoder.decode(serialize_message(message)[:20])


# --- in this process: parameters (node built, not spun) -------------------------------------
def test_declared_defaults_equal_config_controller_yaml():
    from rotor_impact_sim.nodes.controller import ControllerNode
    from rotor_impact_sim.nodes.controller_parameters import default_parameter_values
    params_file = REPOSITORY / 'config' / 'controller.yaml'
    with open(params_file) as stream:
        configured = yaml.safe_load(stream)['/**']['ros__parameters']

    def flatten(mapping, prefix=''):
        for key, value in mapping.items():
            if isinstance(value, dict):
                yield from flatten(value, f'{prefix}{key}.')
            else:
                yield f'{prefix}{key}', value
    configured = dict(flatten(configured))
    defaults = default_parameter_values()
    assert set(configured) == set(defaults)
    context = Context()
    rclpy.init(context=context)
    try:
        built_in = ControllerNode(context=context, namespace='/defaults_check')
        from_file = ControllerNode(context=context, namespace='/file_check',
                                   cli_args=['--ros-args', '--params-file', str(params_file)])
        for name, default in defaults.items():
            value = built_in.get_parameter(name).value
            assert value == default and type(value) is type(default), name
            assert float(configured[name]) == default if not isinstance(default, str) \
                else configured[name] == default, name
            assert from_file.get_parameter(name).value == default, name
            assert type(from_file.get_parameter(name).value) is type(default), name
        assert built_in.describe_parameter('max_rate').floating_point_range
        built_in.destroy_node()
        from_file.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_parameter_changes_are_validated_with_a_reason(tmp_path):
    from rotor_impact_sim.nodes.controller import ControllerNode
    bad_schedule = tmp_path / 'mm.yaml'
    bad_schedule.write_text('schedule:\n- {omega: 100.0, clearance: 6.0}\n')
    context = Context()
    rclpy.init(context=context)
    try:
        node = ControllerNode(context=context, namespace='/parameters_check')
        for name, value, reason in (
                ('mode', 'auto', 'mode must be one of schedule, extremum_seeking'),
                ('fixed_clearance', 0.08, 'outside [min_clearance, max_clearance]'),
                ('schedule_file', str(bad_schedule), 'clearances are in m'),
                ('schedule_file', str(tmp_path / 'none.yaml'), 'cannot read'),
                ('extremum_seeking.window', 5.0, 'must be shorter'),
                ('schedule_policy', 'spline', 'schedule_policy must be one of'),
                ('refinement.min_step', 1e-4, 'must exceed deadband'),
                ('learned_schedule_file', str(bad_schedule), 'learned_schedule_file: '),
                ('learned_schedule_file', str(tmp_path / 'no' / 'l.yaml'), 'does not exist')):
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and reason in result.reason, (name, result.reason)
        assert node.get_parameter('mode').value == 'schedule'
        for name, value in (('mode', 'extremum_seeking'), ('mode', 'fixed'),
                            ('fixed_clearance', 0.004), ('schedule_policy', 'linear')):
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert result.successful, (name, result.reason)
        assert node._controller.settings.mode == 'fixed'
        assert node._controller.settings.fixed_clearance == 0.004
        assert node._controller.schedule.policy == 'linear'
        # A learned file that exists brings its pairs; one that does not yet is written later.
        learned = LearnedPairs()
        learned.learn(117.0, (0.004, 0.006), 5e-4, 2.3e-3)
        learned.write(tmp_path / 'learned.yaml')
        for path in (tmp_path / 'learned.yaml', tmp_path / 'new.yaml'):
            result = node.set_parameters([Parameter('learned_schedule_file', value=str(path))])[0]
            assert result.successful, result.reason
            assert node._controller.learned.nearest(117.0)[1]['pair'] == (0.004, 0.006)
        node._write_learned()
        assert LearnedPairs.read(tmp_path / 'new.yaml').entries == learned.entries
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@contextmanager
def controller_beside_a_sender(namespace):
    """Yield (controller node, a sender node, spin_until(condition)) in one fresh context."""
    from rclpy.executors import SingleThreadedExecutor
    from rotor_impact_sim.nodes.controller import ControllerNode
    context = Context()
    rclpy.init(context=context)
    try:
        node = ControllerNode(context=context, namespace=namespace)
        sender = rclpy.create_node('sender', namespace=namespace, context=context)
        executor = SingleThreadedExecutor(context=context)
        for each in (node, sender):
            executor.add_node(each)

        def spin_until(condition, timeout=10.0):
            end = time.monotonic() + timeout  # a safety net only
            while not condition() and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            return condition()
        yield node, sender, spin_until
        executor.shutdown()
        sender.destroy_node()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_a_clearance_state_with_a_non_finite_value_is_not_taken_as_the_actuators_position(
        capfd):
    with controller_beside_a_sender('/position_check') as (node, sender, spin_until):
        publisher = sender.create_publisher(Float64MultiArray, topics.CLEARANCE_STATE,
                                            conv.latched_qos())
        assert spin_until(lambda: publisher.get_subscription_count() >= 1)
        publisher.publish(conv.clearance_message(math.nan, 0.006))
        assert spin_until(lambda: node._unusable_states == 1 or node._position_known)
        assert node._controller.position is None and not node._position_known
        publisher.publish(conv.clearance_message(0.004, 0.005))  # e.g. the next repeat
        assert spin_until(lambda: node._position_known)
        assert node._controller.position == (0.004, 0.005)
    assert 'clearance/state state with a non-finite value ignored' in capfd.readouterr().err


def test_foreign_joint_states_without_a_position_or_velocity_are_named_without_a_traceback(
        capfd):
    with controller_beside_a_sender('/layout_check') as (node, sender, spin_until):
        publishers = [sender.create_publisher(JointState, f'{joint}/state', 10)
                      for joint in ('baseplate', 'casing')]
        assert spin_until(lambda: all(p.get_subscription_count() >= 1 for p in publishers))
        for publisher in publishers:  # no position: nothing to read
            publisher.publish(JointState(name=['x']))
        assert spin_until(lambda: node._unusable_states == 2)
        # No velocity: the baseplate's position alone is a sample (the rate is optional).
        sample = JointState(name=['x'], position=[1e-3])
        sample.header.stamp.sec = 3
        publishers[0].publish(sample)
        assert spin_until(lambda: node._controller.last_time == 3.0)
    log = capfd.readouterr().err
    assert 'Traceback' not in log, log
    assert '/state state not usable (JointState without a position)' in log, log  # throttled


# --- separate processes ---------------------------------------------------------------------
def test_bad_schedule_file_at_start_up_exits_with_code_2(tmp_path):
    bad = tmp_path / 'decreasing.yaml'
    bad.write_text('schedule:\n- {omega: 100.0, clearance: 0.004}\n'
                   '- {omega: 90.0, clearance: 0.004}\n')
    fifo = tmp_path / 'fifo.yaml'
    os.mkfifo(fifo)  # without a writer: opening it would wait for ever, deaf to signals
    bomb = tmp_path / 'bomb.yaml'  # 9 ** 9 values in 400 bytes
    bomb.write_text(''.join(f'a{i}: &a{i} [{", ".join([f"*a{i - 1}" if i else "x"] * 9)}]\n'
                            for i in range(9)) + 'schedule: *a8\n')
    deep = tmp_path / 'deep.yaml'
    deep.write_text('schedule: ' + '[' * 20000 + ']' * 20000 + '\n')
    runs = {'decreasing': (bad, 'omega must increase'),
            'missing': (tmp_path / 'missing.yaml', 'cannot read the schedule file'),
            'fifo': (fifo, 'a FIFO, not a regular file'),
            'bomb': (bomb, 'with its aliases expanded it holds more than'),
            'deep': (deep, 'levels deep')}
    processes = {name: start_controller(tmp_path / f'{name}.log',
                                        [('schedule_file', str(path))], f'/bad_{name}')
                 for name, (path, _) in runs.items()}
    try:
        codes = {name: process.wait(timeout=START_TIMEOUT)
                 for name, process in processes.items()}
    finally:
        for process in processes.values():
            stop_process(process, signal.SIGKILL)
    for name, (path, problem) in runs.items():
        text = (tmp_path / f'{name}.log').read_text()
        assert codes[name] == 2, text
        assert 'invalid configuration: schedule_file' in text and str(path) in text, text
        assert problem in text and 'Traceback' not in text, text


def test_a_fifo_set_as_schedule_file_at_run_time_is_refused_and_the_node_runs_on(tmp_path):
    fifo = tmp_path / 'fifo.yaml'
    os.mkfifo(fifo)
    namespace = '/fifo_at_run_time'
    log = tmp_path / 'controller.log'
    process = start_controller(log, namespace=namespace)
    probe = ControllerProbe(namespace)
    try:
        client = probe.node.create_client(SetParameters, 'controller/set_parameters')
        request = SetParameters.Request(parameters=[
            Parameter('schedule_file', value=str(fifo)).to_parameter_msg()])
        result = probe.call(client, request, timeout=START_TIMEOUT).results[0]
        assert not result.successful and 'a FIFO, not a regular file' in result.reason, result
        asked = time.monotonic()
        assert wait_for(lambda: any(received > asked + 1.0 for received, *_ in
                                    probe.series('controller_status')), 10.0), (
            f'no diagnostics after the refusal:\n{log.read_text()}')
        assert process.poll() is None
    finally:
        probe.close()
        code = stop_process(process)
    assert code == 0, log.read_text()


RAMP = Scenario('test ramp', (3.0, 9.0), (100.0, 125.0), (10.5, 12.0), 'short ramp')


def test_controller_tracks_a_ramp_and_lowers_the_casing_p2p(tmp_path):
    # Twice real time, 500 states per wall second (one per 4 ms of simulated time): light
    # enough for this machine, and the controller sees the twin as it would in real time.
    namespace = '/ramp_case'
    probe = ControllerProbe(namespace)
    # The controller first, so that it sees the ramp from its start.
    controller = start_controller(tmp_path / 'controller.log', namespace=namespace)
    simulator = None
    try:
        assert wait_for_log(tmp_path / 'controller.log', 'mode .schedule.', START_TIMEOUT), \
            (tmp_path / 'controller.log').read_text()
        simulator = start_simulator(
            tmp_path / 'simulator.log',
            [('real_time_factor', 2.0), ('publish_rate', 500.0), ('duration', RAMP.t_end),
             ('excitation_profile', 'ramp'),
             ('excitation_profile_times', str(list(RAMP.times))),
             ('excitation_profile_frequencies', str(list(RAMP.omegas)))], namespace)
        simulator.wait(timeout=START_TIMEOUT + 30.0)
        assert simulator.returncode == 0, (tmp_path / 'simulator.log').read_text()
        time.sleep(0.3)
    finally:
        if simulator is not None:
            stop_process(simulator)
        controller_code = stop_process(controller, signal.SIGTERM)
        probe_data = (probe.snapshot('casing'), probe.series('estimates'),
                      probe.latest_clearances(), probe.series('simulator_status'),
                      probe.series('controller_status'))
        probe.close()
    log = (tmp_path / 'controller.log').read_text()
    assert controller_code == 0 and 'Traceback' not in log, log
    casing, estimates, clearances, simulator_status, controller_status = probe_data

    # The estimate goes out on ~/excitation_frequency at the control updates.
    published = np.array([v for _, v in estimates])
    assert published.size > 500 and np.all(np.isfinite(published))
    assert np.all((published > 0.97 * 90.0) & (published < 1.03 * 160.0))
    # Tracking: the diagnostics carry the estimate with the stamp of the latest state the
    # controller had seen, an exact pairing whatever the delivery does on a busy machine.
    pairs = np.array([(stamp, float(values['omega_estimate_rad_s']))
                      for _, values, stamp in controller_status
                      if stamp > 1.0 and values['omega_estimate_rad_s'] != 'nan'])
    assert len(pairs) >= 5, controller_status[-3:]  # 1 Hz over 6 s of wall time
    error = np.abs(pairs[:, 1] / np.interp(pairs[:, 0], RAMP.times, RAMP.omegas) - 1)
    assert error.max() < 0.01, pairs[np.argsort(error)[-3:]]

    # Against the simulator's own clearance (6 mm) held fixed, on the same ramp (in-process):
    # at 122-125 rad/s the schedule's 1-3 mm leave well under half of the casing motion.
    fixed = run_fixed(ModelParameters(), RAMP, 0.006)
    window = (casing[:, 1] >= RAMP.evaluate[0]) & (casing[:, 1] <= RAMP.evaluate[1])
    assert np.count_nonzero(window) > 0.5 * (RAMP.evaluate[1] - RAMP.evaluate[0]) / 4e-3
    controlled_p2p = np.ptp(casing[window, 2])
    span = (fixed.t >= RAMP.evaluate[0]) & (fixed.t <= RAMP.evaluate[1])
    fixed_p2p = np.ptp(fixed.casing[span])
    assert controlled_p2p < 0.5 * fixed_p2p, (controlled_p2p, fixed_p2p)
    # The shipped schedule's pair at the omega the controller last used (within its
    # omega_hysteresis, 0.5 rad/s, of the final 125 rad/s), up to the deadband (0.2 mm).
    schedule = ClearanceSchedule.from_file(REPOSITORY / 'config' / 'clearance_schedule.yaml')
    misses = [np.abs(np.subtract(schedule.clearances(w), clearances)).max()
              for w in np.linspace(124.5, 125.0, 501)]
    assert min(misses) <= 2e-4 + 1e-9, (clearances, min(misses))

    # Every command named the state it answered, and the simulator matched and timed it.
    last = simulator_status[-1][1]
    assert int(last['command_latency_count_total']) > 10
    assert int(last['command_latency_unmatched_total']) == 0
    assert 0.0 < float(last['command_latency_p99_total_s']) < 1.0


def test_at_a_steady_omega_the_controller_refines_the_schedule_and_keeps_what_it_learnt(
        tmp_path):
    """Omega held at 123 rad/s: the search beats the scheduled pair and the file keeps it."""
    namespace = '/steady_case'
    learned_path = tmp_path / 'learned.yaml'
    probe = ControllerProbe(namespace)
    controller = start_controller(
        tmp_path / 'controller.log',
        [('refinement.mode', 'search'), ('refinement.settle_time', 1.0),
         ('learned_schedule_file', str(learned_path))],
        namespace)
    simulator = None
    try:
        assert wait_for_log(tmp_path / 'controller.log', 'mode .schedule.', START_TIMEOUT), \
            (tmp_path / 'controller.log').read_text()
        simulator = start_simulator(
            tmp_path / 'simulator.log',
            [('real_time_factor', 2.0), ('publish_rate', 500.0), ('duration', 24.0),
             ('excitation_frequency', 123.0)], namespace)
        simulator.wait(timeout=START_TIMEOUT + 40.0)
        assert simulator.returncode == 0, (tmp_path / 'simulator.log').read_text()
        time.sleep(0.3)
    finally:
        if simulator is not None:
            stop_process(simulator)
        controller_code = stop_process(controller, signal.SIGTERM)
        statuses = probe.series('controller_status')
        probe.close()
    log = (tmp_path / 'controller.log').read_text()
    assert controller_code == 0 and 'Traceback' not in log, log
    phases = {values['refinement_phase'] for _, values, _ in statuses}
    assert 'probing' in phases, phases
    # The file is written as the pairs are learnt (and at the end): a pair better than the
    # schedule's at this omega, read back through the schedule reader's checks.
    learned = LearnedPairs.read(learned_path)
    omega, entry = learned.nearest(123.0)
    assert entry['casing_p2p'] < 0.8 * entry['schedule_p2p'], entry
    schedule = ClearanceSchedule.from_file(REPOSITORY / 'config' / 'clearance_schedule.yaml')
    assert np.abs(np.subtract(entry['pair'], schedule.clearances(omega))).max() >= 5e-4


def test_controller_holds_goes_safe_and_resumes_when_the_simulator_dies(tmp_path):
    namespace = '/fault_case'
    probe = ControllerProbe(namespace)
    simulator = start_simulator(tmp_path / 'simulator.log', [('publish_rate', 250.0)],
                                namespace)
    controller = start_controller(tmp_path / 'controller.log',
                                  [('mode', 'fixed'), ('fixed_clearance', 0.004)], namespace)
    replacement = None
    try:
        assert wait_for(lambda: probe.latest_clearances() == [0.004, 0.004]
                        or simulator.poll() is not None or controller.poll() is not None,
                        START_TIMEOUT), (tmp_path / 'controller.log').read_text()
        assert probe.latest_clearances() == [0.004, 0.004]
        assert wait_for(lambda: probe.activity() == 'running', 5.0)
        simulator.send_signal(signal.SIGKILL)  # no goodbye: the states just stop
        killed = time.monotonic()
        simulator.wait(timeout=5.0)

        # Every reported activity since the kill, in order: on a loaded machine the probe
        # may take 'holding' (0.1-1 s of silence) and 'safe' in one turn, so the latest alone
        # could skip the first.
        def reported():
            return [values['activity'] for received, values, _ in
                    probe.series('controller_status') if received > killed]
        assert wait_for(lambda: 'safe' in reported(), 10.0), reported()
        since = reported()
        assert 'holding' in since and since.index('holding') < since.index('safe'), since
        assert wait_for(lambda: any(abs(c - 0.02) < 1e-12 for r, c in
                                    probe.series('commands') if r > killed), 4.0)
        commands = [(r - killed, c) for r, c in probe.series('commands') if r > killed]
        held = [c for r, c in commands if r < 0.9]
        assert all(c == pytest.approx(0.004) for c in held), commands
        moving = [(r, c) for r, c in commands if c > 0.004 + 1e-9]
        assert moving[0][0] > 0.9  # the safe clearance only after the 1-s timeout
        rising = [c for _, c in moving]
        assert all(c == round(c, 9) for c in rising), rising  # no 0.014000000000000002
        assert rising == sorted(rising) and rising[-1] == pytest.approx(0.02)
        steps = np.diff([0.004] + rising)
        assert steps.max() <= 0.02 * 0.1 + 1e-9  # the rate limit, 20 mm/s at 20 Hz checks

        # A new simulator (from rest, its own 6 mm) is picked up without any help.
        replacement = start_simulator(tmp_path / 'replacement.log', [('publish_rate', 250.0)],
                                      namespace)
        assert wait_for(lambda: probe.activity() == 'running', START_TIMEOUT), \
            (tmp_path / 'controller.log').read_text()
        restarted = probe.latest_stamp()
        assert restarted is not None and restarted < 5.0
        assert wait_for(lambda: probe.latest_clearances() == [0.004, 0.004], 10.0), \
            probe.latest_clearances()
        assert wait_for_stamp(probe, restarted + 0.2, 5.0)
    finally:
        for process in (simulator, replacement):
            if process is not None:
                stop_process(process)
        controller_code = stop_process(controller)
        probe.close()
    log = (tmp_path / 'controller.log').read_text()
    assert controller_code == 0 and 'Traceback' not in log, log
    assert 'commanding the safe clearance 0.02 m' in log and 'resuming control' in log, log
    assert math.isfinite(killed)


def test_the_end_of_a_simulated_run_is_not_reported_as_a_lost_sensor(tmp_path):
    namespace = '/end_case'
    probe = ControllerProbe(namespace)
    controller = start_controller(tmp_path / 'controller.log',
                                  [('mode', 'fixed'), ('fixed_clearance', 0.004)], namespace)
    # Paused until the controller listens: on a loaded machine discovery can outlast the run.
    # The simulator's own view of the graph can still lag the probe's, so its first states
    # may miss the controller: the run lasts long enough for some to arrive all the same.
    simulator = start_simulator(tmp_path / 'simulator.log',
                                [('publish_rate', 250.0), ('duration', 4.0),
                                 ('start_paused', True)], namespace)
    try:
        assert wait_for(lambda: probe.node.count_subscribers(f'{namespace}/casing/state') >= 2,
                        START_TIMEOUT)
        assert probe.call(probe.pause_client, SetBool.Request(data=False)).success
        assert simulator.wait(timeout=START_TIMEOUT + 10.0) == 0, \
            (tmp_path / 'simulator.log').read_text()
        assert wait_for(lambda: probe.activity() == 'ended', 5.0), probe.activity()
        assert wait_for(lambda: any(abs(c - 0.02) < 1e-12 for _, c in probe.series('commands')),
                        5.0)  # still the safe clearance once the machine stops
    finally:
        stop_process(simulator)
        controller_code = stop_process(controller)
        probe.close()
    log = (tmp_path / 'controller.log').read_text()
    assert controller_code == 0 and 'Traceback' not in log, log
    assert 'the simulation has ended: commanding the safe clearance 0.02 m' in log, log
    assert '[ERROR]' not in log, log


class StatePublisher:
    """Baseplate and casing states from the probe's node at `rate` [Hz], in a thread.

    `source(k)` -> (stamp [s], baseplate y_z [m], dy_z/dt [m/s], casing Y [m]) of the k-th
    state; a test swaps it to change what the sensors say.
    """

    def __init__(self, probe, source, rate=500.0):
        qos = conv.reliable_qos(10)
        self.publishers = {joint: probe.node.create_publisher(JointState, f'{joint}/state', qos)
                           for joint in ('baseplate', 'casing')}
        self.source, self.period, self.running = source, 1.0 / rate, True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        k = 0
        while self.running:
            stamp, position, rate, casing = self.source(k)
            seconds = math.floor(stamp)
            header = Time(sec=int(seconds), nanosec=min(int((stamp - seconds) * 1e9), 999999999))
            for joint, values in (('baseplate', (position, rate)), ('casing', (casing, 0.0))):
                message = JointState(name=[joint], position=[values[0]], velocity=[values[1]],
                                     effort=[0.0])
                message.header.stamp = header
                self.publishers[joint].publish(message)
            k += 1
            time.sleep(self.period)

    def stop(self):
        self.running = False
        self.thread.join(timeout=5.0)


def sensor_state(k, offset=0.0):
    """Return the k-th of 500 states a second from sensors on a 100-rad/s excitation."""
    t = offset + k / 500.0
    return t, 1e-3 * math.sin(100.0 * t), 0.1 * math.cos(100.0 * t), 0.0


def start_fixed_controller(tmp_path, namespace):
    """Return (probe, its log path, the process) of a controller in mode fixed at 4 mm."""
    probe = ControllerProbe(namespace)
    log_path = tmp_path / 'controller.log'
    controller = start_controller(log_path, [('mode', 'fixed'), ('fixed_clearance', 0.004)],
                                  namespace)
    return probe, log_path, controller


def test_non_finite_sensors_end_in_the_safe_clearance_and_foreign_states_log_little(tmp_path):
    probe, log_path, controller = start_fixed_controller(tmp_path, '/sensor_case')
    states = StatePublisher(probe, sensor_state)
    try:
        assert wait_for(lambda: probe.activity() == 'running' or controller.poll() is not None,
                        START_TIMEOUT), log_path.read_text()

        # Only NaN from the sensors: not an arrival, so hold, then go safe.
        silenced = time.monotonic()
        states.source = lambda k: (10.0 + k / 500.0, math.nan, math.nan, math.nan)
        assert wait_for(lambda: probe.activity() == 'safe', 3.0), probe.activity()
        assert wait_for(lambda: any(abs(c - 0.02) < 1e-12 for r, c in
                                    probe.series('commands') if r > silenced), 3.0)

        # Two publishers' time bases interleaved: a restart per message, a log line per 5 s.
        states.source = lambda k: sensor_state(k // 2, offset=20.0 if k % 2 else 100.0)
        assert wait_for(lambda: probe.activity() == 'running', 3.0), probe.activity()
        time.sleep(2.0)
    finally:
        states.stop()
        code = stop_process(controller)
        probe.close()
    log = log_path.read_text()
    assert code == 0 and 'Traceback' not in log, log
    assert 1 <= log.count('non-finite value ignored') <= 2, log
    assert 'commanding the safe clearance 0.02 m' in log
    assert 1 <= log.count('simulated time went back') <= 2, log


def test_commands_not_in_force_are_reported_and_control_continues_from_the_stops(tmp_path):
    """clearance/state from a stand-in simulator that refuses every command, then applies them."""
    probe, log_path, controller = start_fixed_controller(tmp_path, '/in_force_case')
    reports = probe.node.create_publisher(Float64MultiArray, 'clearance/state',
                                          conv.latched_qos())
    reports.publish(conv.clearance_message(0.006, 0.006))
    states = StatePublisher(probe, sensor_state)

    def latest():
        with probe.lock:
            return probe.controller_status[-1][1] if probe.controller_status else {}

    try:
        assert wait_for(lambda: probe.activity() == 'running' or controller.poll() is not None,
                        START_TIMEOUT), log_path.read_text()
        # Refusing: the stops stay at 6 mm, reported once a second as the simulator does.
        assert wait_for(lambda: reports.publish(conv.clearance_message(0.006, 0.006))
                        or latest().get('commands_in_force') == 'False', 10.0, 1.0), latest()
        assert int(latest()['clearance_mismatches']) >= 1
        assert float(latest()['reported_upper_m']) == 0.006
        assert wait_for(lambda: probe.series('controller_levels')[-1][0]
                        == DiagnosticStatus.WARN, 3.0)
        assert 'commands not in force' in probe.series('controller_levels')[-1][1]
        # Continuing from the stops: after reaching 4 mm the steps start again at 6 mm.
        commanded = [c for _, c in probe.series('commands')]
        reached = next(k for k, c in enumerate(commanded) if c < 0.0041)
        assert max(commanded[reached:]) > 0.0055, commanded
        # Applying: each command reported as it arrives; the controller is in force again.
        probe.node.create_subscription(
            Float64MultiArray, 'clearance/command',
            lambda m: reports.publish(conv.clearance_message(m.data[0], m.data[1])), 10)
        assert wait_for(lambda: latest().get('commands_in_force') == 'True', 10.0), latest()
        assert wait_for(lambda: probe.series('controller_levels')[-1][0]
                        == DiagnosticStatus.OK, 3.0)
    finally:
        states.stop()
        code = stop_process(controller)
        probe.close()
    log = log_path.read_text()
    assert code == 0 and 'Traceback' not in log, log
    assert 'not the commanded 0.004 m, 0.004 m: the simulator refuses the commands' in log, log


def test_on_sim_time_a_paused_simulator_is_a_pause_and_a_stopped_one_a_fault(tmp_path):
    from std_srvs.srv import SetBool
    namespace = '/sim_time_case'
    probe = ControllerProbe(namespace)
    simulator = start_simulator(tmp_path / 'simulator.log',
                                [('publish_rate', 250.0), ('publish_clock', 'true')], namespace)
    controller = start_controller(tmp_path / 'controller.log',
                                  [('mode', 'fixed'), ('fixed_clearance', 0.004),
                                   ('use_sim_time', 'true')], namespace)
    try:
        assert wait_for(lambda: probe.activity() == 'running', START_TIMEOUT), \
            (tmp_path / 'controller.log').read_text()
        assert wait_for(lambda: probe.latest_clearances() == [0.004, 0.004], 5.0)
        assert probe.call(probe.pause_client, SetBool.Request(data=True)).success
        paused = time.monotonic()
        assert wait_for(lambda: probe.activity() == 'paused', 2.0), probe.activity()
        time.sleep(2.0)  # twice the watchdog's timeout
        assert probe.activity() == 'paused'
        assert all(c == pytest.approx(0.004) for r, c in probe.series('commands') if r > paused)
        assert probe.call(probe.pause_client, SetBool.Request(data=False)).success
        assert wait_for(lambda: probe.activity() == 'running', 3.0), probe.activity()
        assert probe.latest_clearances() == [0.004, 0.004]  # as they were: nothing pushed
        stop_process(simulator)  # gone: no publisher, the clock stopped for good
        assert wait_for(lambda: probe.activity() == 'safe', 5.0), probe.activity()
    finally:
        stop_process(simulator)
        code = stop_process(controller)
        probe.close()
    log = (tmp_path / 'controller.log').read_text()
    assert code == 0 and 'Traceback' not in log, log


def test_states_from_two_publishers_are_named_and_reported_as_an_error(tmp_path):
    """A second machine's states on the same topics (a second twin, a replay) is said aloud."""
    namespace = '/two_sources_case'
    probe, log_path, controller = start_fixed_controller(tmp_path, namespace)
    states = StatePublisher(probe, sensor_state)
    second = None

    def latest():
        with probe.lock:
            return (probe.controller_levels[-1], probe.controller_status[-1][1]) \
                if probe.controller_status else ((None, ''), {})

    try:
        assert wait_for(lambda: probe.activity() == 'running' or controller.poll() is not None,
                        START_TIMEOUT), log_path.read_text()
        assert wait_for(lambda: latest()[0][0] == DiagnosticStatus.OK, 3.0), latest()
        assert latest()[1]['state_sources'] == ''
        second = StatePublisher(probe, lambda k: sensor_state(k, offset=50.0))
        assert wait_for(lambda: latest()[0][0] == DiagnosticStatus.ERROR, 5.0), latest()
        (_, message), values = latest()
        assert 'states from several publishers' in message, message
        probe_name = f'{namespace}/test_probe'
        assert values['state_sources'] == '; '.join(
            f'{namespace}/{joint}/state: {probe_name}, {probe_name}'
            for joint in ('baseplate', 'casing')), values
        # The second source goes: one publisher again, level OK again.
        second.stop()
        for publisher in second.publishers.values():
            probe.node.destroy_publisher(publisher)
        assert wait_for(lambda: latest()[0][0] == DiagnosticStatus.OK, 5.0), latest()
        assert latest()[1]['state_sources'] == ''
    finally:
        states.stop()
        if second is not None:
            second.stop()
        code = stop_process(controller)
        probe.close()
    log = log_path.read_text()
    assert code == 0 and 'Traceback' not in log, log
    assert (f'{namespace}/baseplate/state has 2 publishers ({probe_name}, {probe_name}): the '
            'states of two sources are mixed') in log, log
    assert 'the states have one publisher again' in log, log


def test_states_stamped_far_ahead_or_behind_never_step_the_stops(tmp_path):
    """One state, clock tick and diagnostics report from a second publisher out of time."""
    from rosgraph_msgs.msg import Clock
    namespace = '/stamp_case'
    max_rate = 1e-4  # m/s: a slow ramp from 6 mm toward 20 mm
    probe = ControllerProbe(namespace)
    log_path = tmp_path / 'controller.log'
    reports = probe.node.create_publisher(Float64MultiArray, 'clearance/state',
                                          conv.latched_qos())
    reports.publish(conv.clearance_message(0.006, 0.006))
    clock = probe.node.create_publisher(Clock, '/clock', 10)
    diagnostics = probe.node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
    launched = time.monotonic()
    controller = start_controller(log_path, [('mode', 'fixed'), ('fixed_clearance', 0.02),
                                             ('max_rate', max_rate), ('use_sim_time', 'true')],
                                  namespace)

    def stamp(seconds):
        whole = math.floor(seconds)
        return Time(sec=int(whole), nanosec=min(int((seconds - whole) * 1e9), 999999999))

    def in_step(k):
        t, position, rate, casing = sensor_state(k)
        clock.publish(Clock(clock=stamp(t)))
        return t, position, rate, casing

    states = StatePublisher(probe, in_step)
    try:
        assert wait_for(lambda: probe.activity() == 'running' or controller.poll() is not None,
                        START_TIMEOUT), log_path.read_text()
        assert wait_for(lambda: probe.series('commands'), 5.0)
        for far in (1e6, -1e6):  # ahead, then behind
            shifted = states.source
            states.source = lambda k: (lambda s: (s[0] + far,) + s[1:])(in_step(k))
            time.sleep(0.01)  # a few states out of time
            states.source = shifted
            late = DiagnosticArray(status=[DiagnosticStatus(
                name=topics.status_name(f'{namespace}/simulator', topics.SIMULATION_TASK),
                message='running')])
            late.header.stamp = stamp(far)
            diagnostics.publish(late)
            clock.publish(Clock(clock=stamp(far)))
            time.sleep(1.0)
        # rclpy refuses a /clock before 1970 inside its time source; the node goes on. (Its
        # /clock queue keeps one message: sent until it is seen between the regular ones.)
        assert wait_for(lambda: clock.publish(Clock(clock=stamp(-1e6)))
                        or 'refused by rclpy was ignored: Seconds value' in log_path.read_text(),
                        10.0, 0.2), log_path.read_text()
        assert wait_for(lambda: probe.activity() == 'running', 3.0), probe.activity()
    finally:
        states.stop()
        code = stop_process(controller)
        probe.close()
    elapsed = time.monotonic() - launched  # the most wall time the stops could move in
    commanded = [c for _, c in probe.series('commands')]
    log = log_path.read_text()
    assert code == 0 and 'Traceback' not in log, log
    # The stamps alone would have allowed the whole 14 mm at once.
    assert max(commanded) <= 0.006 + max_rate * elapsed + 1e-9, (elapsed, commanded)
