"""The replay executable, as a separate process, heard by a subscriber node in this process.

The bags are written here with rotor_impact_sim.bag from messages serialized by `rosbags` (an
encoder independent of rclpy), with known receive times, so the replayed bytes and their
spacing can be checked exactly.
"""

import contextlib
import io
import signal
import statistics
import threading

from fuzz_examples import examples
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from rotor_impact_sim.bag import BagWriter, QosProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from test_bag_support import run, start, stop, wait_for

pytestmark = pytest.mark.ros

REPLAY = 'rotor_impact_sim.nodes.replay'
SPACING = 10_000_000  # ns between recorded messages of a topic
COUNT = 60
T0 = 1_750_000_000_000_000_000  # ns, receive time of the first recorded message


def on_the_wire(data):
    """CDR bytes as DDS delivers them: RTPS pads a serialized payload to 4 bytes."""
    return data + bytes(-len(data) % 4)


def cdr_messages():
    """(JointState, String) CDR bytes lists from rosbags' serializer."""
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_KILTED)
    types = store.types
    joints, texts = [], []
    for k in range(COUNT):
        message = types['sensor_msgs/msg/JointState'](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=k, nanosec=k * 1000),
                frame_id='f' * (k % 3)),
            name=['casing'], position=np.array([k * 0.5]), velocity=np.array([-k * 1.0]),
            effort=np.array([], dtype=np.float64))
        joints.append(bytes(store.serialize_cdr(message, 'sensor_msgs/msg/JointState')))
        texts.append(bytes(store.serialize_cdr(types['std_msgs/msg/String'](data=f'text {k}'),
                                               'std_msgs/msg/String')))
    return joints, texts


@pytest.fixture(scope='module')
def recorded_bag(tmp_path_factory):
    """Write a bag with /replay/joint and /replay/text, COUNT messages each, SPACING apart."""
    directory = tmp_path_factory.mktemp('replay') / 'bag'
    joints, texts = cdr_messages()
    bag = BagWriter(directory)
    joint = bag.add_topic('/replay/joint', 'sensor_msgs/msg/JointState', [QosProfile()])
    text = bag.add_topic('/replay/text', 'std_msgs/msg/String',
                         [QosProfile(reliability='best_effort')])
    for k in range(COUNT):
        bag.write(joint, T0 + k * SPACING, T0 + k * SPACING, joints[k])
        bag.write(text, T0 + k * SPACING + SPACING // 2, T0, texts[k])
    bag.close()
    return directory, {'/replay/joint': joints, '/replay/text': texts}


class Listener:
    """Raw subscriptions to the replayed topics and /clock, spun in a thread."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('replay_listener', context=self.context)
        self.lock = threading.Lock()
        self.messages = {'/replay/joint': [], '/replay/text': []}
        self.clock = []
        # The text topic was recorded from a best-effort publisher, so it is replayed so.
        for topic, cls, reliability in (
                ('/replay/joint', JointState, ReliabilityPolicy.RELIABLE),
                ('/replay/text', String, ReliabilityPolicy.BEST_EFFORT)):
            self.node.create_subscription(cls, topic, self._keeper(topic),
                                          QoSProfile(depth=1000, reliability=reliability),
                                          raw=True)
        self.node.create_subscription(Clock, '/clock', self._on_clock, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _keeper(self, topic):
        def keep(data, info):
            with self.lock:
                self.messages[topic].append((data, info['source_timestamp']))
        return keep

    def _on_clock(self, message):
        with self.lock:
            self.clock.append(message.clock.sec * 10**9 + message.clock.nanosec)

    def _spin(self):
        while self.running:
            self.executor.spin_once(timeout_sec=0.05)

    def count(self, topic):
        with self.lock:
            return len(self.messages[topic])

    def close(self):
        self.running = False
        self.thread.join(timeout=5)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def listener():
    node = Listener()
    yield node
    node.close()


def test_replays_every_message_with_its_timing_rate_and_clock(recorded_bag, listener,
                                                              tmp_path):
    directory, sent = recorded_bag
    process = start(REPLAY, [str(directory), '--rate', '2', '--clock', '50',
                             '--wait-for-subscribers'], tmp_path / 'replay.log')
    process.wait(timeout=60)
    output = (tmp_path / 'replay.log').read_text()
    assert process.returncode == 0, output
    assert wait_for(lambda: listener.count('/replay/text') == COUNT, 5.0), output
    with listener.lock:
        received = {t: list(v) for t, v in listener.messages.items()}
        clock = list(listener.clock)
    for topic, items in sent.items():
        # The recorded bytes, unchanged (but for the middleware's padding).
        assert [data for data, _ in received[topic]] == [on_the_wire(d) for d in items], topic
        # Spacing: the recorded 10 ms at rate 2, measured at the replay's publication times.
        gaps = np.diff([stamp for _, stamp in received[topic]]) * 1e-9
        assert 0.6 * 0.005 < statistics.median(gaps) < 1.5 * 0.005, (topic, gaps)
    # /clock is in the time base of the replayed states' stamps (k s + k us), never backwards.
    stamps = [k * 10**9 + k * 1000 for k in range(COUNT)]
    assert len(clock) >= 5 and clock == sorted(clock)
    assert set(clock) <= set(stamps) and clock[0] <= stamps[10] and clock[-1] == stamps[-1]
    assert 'replayed 120 messages' in output


def test_without_states_the_clock_is_the_bag_time(recorded_bag, listener, tmp_path):
    directory, _ = recorded_bag
    listener.clock.clear()
    process = start(REPLAY, [str(directory), '--rate', '2', '--clock', '50', '--topics',
                             '/replay/text', '--wait-for-subscribers'], tmp_path / 'replay.log')
    process.wait(timeout=60)
    assert process.returncode == 0, (tmp_path / 'replay.log').read_text()
    assert wait_for(lambda: listener.clock and listener.clock[-1] == T0 + (COUNT - 1) * SPACING
                    + SPACING // 2, 5.0)
    with listener.lock:
        clock = list(listener.clock)
    assert T0 <= clock[0] < T0 + 10 * SPACING and clock == sorted(clock)


def test_loops_a_single_file_and_filters_topics(recorded_bag, listener, tmp_path):
    directory, sent = recorded_bag
    process = start(REPLAY, [str(directory / 'bag_0.mcap'), '--loop', '--rate', '5',
                             '--topics', '/replay/joint', '--wait-for-subscribers'],
                    tmp_path / 'replay.log')
    try:
        assert wait_for(lambda: listener.count('/replay/joint') >= 2 * COUNT + 5, 60.0), (
            tmp_path / 'replay.log').read_text()
        graph = dict(listener.node.get_topic_names_and_types())
        publishers = listener.node.get_publishers_info_by_topic('/replay/text')
    finally:
        code = stop(process, signal.SIGINT)
    assert code == 0
    with listener.lock:
        joints = [data for data, _ in listener.messages['/replay/joint']]
        texts = list(listener.messages['/replay/text'])
    expected = [on_the_wire(d) for d in sent['/replay/joint']]
    assert joints[:COUNT] == expected and joints[COUNT:2 * COUNT] == expected
    assert texts == [] and not [p for p in publishers if p.node_name == 'replay']
    assert '/replay/joint' in graph


def test_recorded_names_are_moved_by_remapping_as_with_ros2_bag_play(recorded_bag, listener,
                                                                     tmp_path):
    # Recorded names are absolute, so a namespace moves only the node; a remap moves a topic.
    directory, sent = recorded_bag
    moved = []
    listener.node.create_subscription(JointState, '/machine1/replay/joint',
                                      lambda data, info: moved.append(data),
                                      QoSProfile(depth=1000), raw=True)
    process = start(REPLAY, [str(directory), '--rate', '5', '--topics', '/replay/joint',
                             '--wait-for-subscribers', '--ros-args', '-r', '__ns:=/machine1',
                             '-r', '/replay/joint:=/machine1/replay/joint'],
                    tmp_path / 'replay.log')
    process.wait(timeout=60)
    output = (tmp_path / 'replay.log').read_text()
    assert process.returncode == 0, output
    assert wait_for(lambda: len(moved) == COUNT, 5.0), output
    assert moved == [on_the_wire(d) for d in sent['/replay/joint']]
    assert listener.count('/replay/joint') == 0


def test_refuses_a_missing_bag_or_topic(recorded_bag, tmp_path):
    directory, _ = recorded_bag
    missing = run(REPLAY, [str(tmp_path / 'nothing')])
    assert missing.returncode == 2 and 'cannot read' in missing.stderr
    unknown = run(REPLAY, [str(directory), '--topics', '/not/there'])
    assert unknown.returncode == 2 and 'not in the bag: /not/there' in unknown.stderr
    bad_rate = run(REPLAY, [str(directory), '--rate', '0'])
    assert bad_rate.returncode == 2 and '--rate' in bad_rate.stderr


def test_a_requested_topic_whose_type_is_not_installed_is_refused(recorded_bag, tmp_path):
    directory, sent = recorded_bag
    bag = BagWriter(tmp_path / 'foreign')
    foreign = bag.add_topic('/replay/foreign', 'foreign_msgs/msg/Reading', [QosProfile()])
    text = bag.add_topic('/replay/text', 'std_msgs/msg/String', [QosProfile()])
    for k in range(3):
        bag.write(foreign, T0 + k * SPACING, T0, on_the_wire(b'\x00\x01\x00\x00'))
        bag.write(text, T0 + k * SPACING, T0, sent['/replay/text'][k])
    bag.close()
    requested = run(REPLAY, [str(tmp_path / 'foreign'), '--topics', '/replay/foreign',
                             '/replay/text'])
    assert requested.returncode == 2, requested.stderr
    assert 'cannot replay /replay/foreign' in requested.stderr, requested.stderr
    assert 'foreign_msgs/msg/Reading' in requested.stderr, requested.stderr
    assert 'Traceback' not in requested.stderr
    # Asked for every topic, replay plays what it can and names what it cannot.
    everything = run(REPLAY, [str(tmp_path / 'foreign')])
    assert everything.returncode == 0, everything.stderr
    assert 'not replaying /replay/foreign' in everything.stderr, everything.stderr


def test_looping_topics_without_messages_ends_with_a_warning(recorded_bag, tmp_path):
    _, sent = recorded_bag
    bag = BagWriter(tmp_path / 'quiet')
    bag.add_topic('/replay/quiet', 'std_msgs/msg/String', [QosProfile()])
    text = bag.add_topic('/replay/text', 'std_msgs/msg/String', [QosProfile()])
    bag.write(text, T0, T0, sent['/replay/text'][0])
    bag.close()
    done = run(REPLAY, [str(tmp_path / 'quiet'), '--topics', '/replay/quiet', '--loop'])
    assert done.returncode == 0, done.stderr
    assert 'nothing to replay: the selected topics have no messages' in done.stderr


@settings(max_examples=examples(200), deadline=None)
@given(timeout=st.floats(allow_nan=True, allow_infinity=True),
       count=st.integers(-5, 5))
def test_a_wait_that_could_not_end_or_means_nothing_is_refused(timeout, count):
    from rotor_impact_sim.nodes.replay import parse_arguments
    arguments = ['bag', '--wait-for-subscribers', str(count), '--wait-timeout', repr(timeout)]
    errors = io.StringIO()
    try:
        with contextlib.redirect_stderr(errors):
            options = parse_arguments(arguments)
    except SystemExit as refused:
        assert refused.code == 2
        text = errors.getvalue()
        assert ('--wait-timeout' in text) or ('--wait-for-subscribers' in text), text
        return
    assert 0.0 <= options.wait_timeout < float('inf')
    assert options.wait_for_subscribers == count >= 0
