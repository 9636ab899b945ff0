"""The shadow node between real processes, and `analyze shadow` on the same recording.

A replay of a recorded machine whose upper stop wears (shadow_bags) is followed by the shadow
node over real DDS; its /diagnostics must name what the offline command names on that bag.
"""

import json
import threading

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from shadow_bags import CHANGE_TIME, WEAR, write_drift_bag
from test_bag_support import run, start, stop, wait_for

pytestmark = pytest.mark.ros

SHADOW = 'rotor_impact_sim.nodes.shadow'
REPLAY = 'rotor_impact_sim.nodes.replay'
ANALYZE = 'rotor_impact_sim.studies.cli'
COMPARED = ('detection_time_s', 'change_time_s', 'parameter', 'change', 'new_value', 'estimate')


@pytest.fixture(scope='module')
def drift_bag(tmp_path_factory):
    """Write the recording; return it with what `analyze shadow` says of it (summary.json)."""
    directory = tmp_path_factory.mktemp('shadow')
    bag = directory / 'machine'
    write_drift_bag(bag)
    done = run(ANALYZE, ['shadow', str(bag), '--namespace', '/machine', '--out',
                         str(directory / 'out')], timeout=600.0)
    assert done.returncode == 0, done.stderr
    return bag, json.loads((directory / 'out' / 'summary.json').read_text())


def test_analyze_shadow_names_the_worn_stop(drift_bag):
    _, summary = drift_bag
    assert summary['drift'] is True
    assert CHANGE_TIME < summary['detection_time_s'] < CHANGE_TIME + 1.0
    assert summary['parameter'] == 'upper_clearance'
    assert abs(summary['change'] - WEAR) < 0.05e-3


def test_analyze_shadow_refuses_a_bag_without_the_machine(drift_bag, tmp_path):
    bag, _ = drift_bag
    done = run(ANALYZE, ['shadow', str(bag), '--namespace', '/other', '--out', str(tmp_path)])
    assert done.returncode == 2
    assert 'no messages on /other/baseplate/state' in done.stderr
    missing = run(ANALYZE, ['shadow', str(tmp_path / 'none'), '--out', str(tmp_path)])
    assert missing.returncode == 2 and 'no such bag' in missing.stderr


class DiagnosticsListener:
    """The shadow's latest status on /diagnostics, heard in a thread of this process."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('shadow_listener', context=self.context)
        self.latest = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_message, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _on_message(self, message):
        for status in message.status:
            if status.name == '/shadow/shadow: shadow':
                self.latest = {'level': status.level, 'message': status.message,
                               **{pair.key: pair.value for pair in status.values}}

    def _spin(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # the context went down under the executor
                return

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(5.0)


def formatted(value):
    """Return a summary value as the diagnostics carry it (ros_conversions.key_values)."""
    if isinstance(value, float):
        return f'{value:.6g}'
    return 'nan' if value is None else str(value)


def test_shadow_following_a_replay_reports_what_analyze_shadow_reports(drift_bag, tmp_path):
    bag, summary = drift_bag
    listener = DiagnosticsListener()
    shadow = start(SHADOW, ['--ros-args', '-r', '__ns:=/shadow', '-p',
                            'machine_namespace:=/machine'], tmp_path / 'shadow.log')
    replay = None
    try:
        # The node subscribes once its code is compiled; the replay waits for that.
        # At half speed, so that a busy machine does not make the node lose states.
        replay = start(REPLAY, [str(bag), '--rate', '0.5', '--wait-for-subscribers', '1',
                                '--wait-timeout', '300'], tmp_path / 'replay.log')
        assert wait_for(lambda: listener.latest.get('parameter') or shadow.poll() is not None,
                        timeout=600.0), (tmp_path / 'shadow.log').read_text()
        assert shadow.poll() is None, (tmp_path / 'shadow.log').read_text()
        heard = listener.latest
        # Every state arrived: the node took the samples the command took.
        assert (heard['incomplete_samples'], heard['stale']) == ('0', '0'), heard
        assert heard['level'] == b'\x01'  # WARN
        assert {key: heard[key] for key in COMPARED} == {
            key: formatted(summary[key]) for key in COMPARED}
        assert replay.wait(timeout=300.0) == 0
    finally:
        if replay is not None and replay.poll() is None:
            stop(replay)
        assert stop(shadow) == 0, (tmp_path / 'shadow.log').read_text()
        listener.close()


def test_help_names_the_parameters_and_topics():
    done = run(SHADOW, ['--help'])
    assert done.returncode == 0
    for text in ('machine_namespace', 'recalibrate_on_drift', 'casing/innovation',
                 '<machine_namespace>/casing/state', 'suspension_stiffness'):
        assert text in done.stdout
    assert '<= max_clearance' not in done.stdout


def test_unknown_argument_is_refused():
    done = run(SHADOW, ['--machine', '/m'])
    assert done.returncode == 2
    assert "unknown argument '--machine'" in done.stderr + done.stdout


@pytest.mark.parametrize('arguments, reason', [
    (['-r', '__ns:=/m1', '-p', 'machine_namespace:=/m1'], 'node namespace itself'),
    (['-r', '__ns:=/shadow', '-p', 'machine_namespace:=/no space'], 'not a ROS namespace'),
    (['-r', '__ns:=/shadow', '-p', 'impact_mass:=-1.0'], 'impact_mass'),
])
def test_a_bad_configuration_is_refused_at_start_up(arguments, reason):
    done = run(SHADOW, ['--ros-args'] + arguments, timeout=120.0)
    assert done.returncode == 2, done.stdout + done.stderr
    assert reason in done.stdout + done.stderr
