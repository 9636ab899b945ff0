"""The Foxglove relay: its core against a real WebSocket client, the node beside a simulator.

The client is the `websockets` package speaking the Foxglove protocol itself (JSON control
messages, binary MessageData frames), independent of the SDK that serves it. The node tests run
the simulator and the relay as real processes and compare what a Foxglove client receives with
what a ROS subscriber in this process receives from the simulator.
"""

import ipaddress
import json
import logging
import socket
import struct
import subprocess
import sys
import threading
import time

from hypothesis import given, strategies as st
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rotor_impact_sim.bag import message_definitions
from rotor_impact_sim.core.processes import isolated_environment
from rotor_impact_sim.interface.codec import decode_joint_state, encode_joint_state, header_stamp
from rotor_impact_sim.live import relay as foxglove_relay
from rotor_impact_sim.live.relay import (check_address, check_port, Relay, RelayConfigurationError,
                                         RelayStartError)
from rotor_impact_sim.tools.twin import parse_arguments
from sensor_msgs.msg import JointState
from test_bag_support import wait_for, wait_for_log
from test_simulator_node import start_node_logged, start_simulator, stop_process
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

SUBPROTOCOL = 'foxglove.sdk.v1'
MESSAGE_DATA = 0x01  # binary opcode: subscription id (u32), timestamp (u64 ns), payload
JOINT_STATE = 'sensor_msgs/msg/JointState'
NAMESPACE = '/fox'
CASING = f'{NAMESPACE}/casing/state'
PUBLISH_RATE = 250.0  # Hz: enough to check every message, light for the Python probe
START_TIMEOUT = 60.0  # s; the first start may compile the core with numba
RECEIVE_TIMEOUT = 10.0  # s for any one expected message


# --- a Foxglove client --------------------------------------------------------------------
class FoxgloveClient:
    """A WebSocket client of a Foxglove server: its serverInfo, channels and message frames."""

    def __init__(self, url, subprotocols=(SUBPROTOCOL,), **options):
        self.connection = connect(url, subprotocols=list(subprotocols), open_timeout=10,
                                  **options)
        self.channels = {}  # topic -> advertised channel (JSON object)
        self.server_info = self._next_text('serverInfo')
        self._next_subscription = 1

    def _next_text(self, op):
        deadline = time.monotonic() + RECEIVE_TIMEOUT
        while True:
            message = self.connection.recv(timeout=max(0.0, deadline - time.monotonic()))
            if isinstance(message, str):
                document = json.loads(message)
                self._note(document)
                if document['op'] == op:
                    return document

    def _note(self, document):
        if document['op'] == 'advertise':
            self.channels.update({channel['topic']: channel for channel in document['channels']})
        elif document['op'] == 'unadvertise':
            gone = set(document['channelIds'])
            self.channels = {t: c for t, c in self.channels.items() if c['id'] not in gone}

    def wait_for_channel(self, topic):
        """Return the channel of a topic, reading advertisements until it comes."""
        deadline = time.monotonic() + START_TIMEOUT
        while topic not in self.channels:
            assert time.monotonic() < deadline, f'{topic} not advertised: {sorted(self.channels)}'
            try:
                self._next_text('advertise')
            except TimeoutError:
                pass
        return self.channels[topic]

    def subscribe(self, topic):
        """Subscribe to a topic's channel; return the subscription id."""
        subscription = self._next_subscription
        self._next_subscription += 1
        self.connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': subscription, 'channelId': self.wait_for_channel(topic)['id']}]}))
        return subscription

    def unsubscribe(self, subscription):
        self.connection.send(json.dumps({'op': 'unsubscribe', 'subscriptionIds': [subscription]}))

    def frames(self, count, timeout=RECEIVE_TIMEOUT):
        """Return the next `count` MessageData frames as (subscription id, timestamp, payload)."""
        found = []
        deadline = time.monotonic() + timeout
        while len(found) < count:
            message = self.connection.recv(timeout=max(0.0, deadline - time.monotonic()))
            if isinstance(message, str):
                self._note(json.loads(message))
            elif message[0] == MESSAGE_DATA:
                subscription, timestamp = struct.unpack_from('<IQ', message, 1)
                found.append((subscription, timestamp, bytes(message[13:])))
        return found

    def close(self):
        self.connection.close()


# --- validators ---------------------------------------------------------------------------
@given(st.integers(min_value=-2 ** 20, max_value=2 ** 20))
def test_ports_are_accepted_exactly_in_the_tcp_range(port):
    if 0 <= port <= 65535:
        assert check_port(port) == port
    else:
        with pytest.raises(RelayConfigurationError, match='port must lie in'):
            check_port(port)


@pytest.mark.parametrize('value', [8765.0, '8765', True, None])
def test_a_port_must_be_an_integer(value):
    with pytest.raises(RelayConfigurationError, match='integer'):
        check_port(value)


@given(st.ip_addresses())
def test_every_ip_address_is_accepted_as_written_canonically(address):
    assert check_address(str(address)) == str(address)


@given(st.text(max_size=300))
def test_any_text_is_an_address_or_refused_by_name(text):
    try:
        address = check_address(text)
    except RelayConfigurationError as error:
        assert 'address' in str(error) and '\n' not in str(error)
    else:
        try:
            assert address == str(ipaddress.ip_address(text.strip()))
        except ValueError:
            assert address == text.strip()  # a host name, as given


@pytest.mark.parametrize('text', ['', '  ', '256.1.1.1', '1.2.3', 'no way', '-host', 'a..b'])
def test_addresses_that_cannot_be_are_refused(text):
    with pytest.raises(RelayConfigurationError, match='address'):
        check_address(text)


@pytest.mark.parametrize('text', ['localhost', 'rig-1.lab', '0.0.0.0', '::1', ' 127.0.0.1 '])
def test_host_names_and_addresses_are_accepted(text):
    assert check_address(text) == text.strip()


def test_the_schema_is_the_definition_the_recorder_stores():
    schema = foxglove_relay.ros_schema(JOINT_STATE)
    encoding, text = message_definitions.full_text(JOINT_STATE)
    assert (schema.name, schema.encoding, schema.data) == (JOINT_STATE, 'ros2msg',
                                                           text.encode())
    assert encoding == 'ros2msg' and '\nMSG: std_msgs/Header\n' in text
    with pytest.raises(message_definitions.DefinitionNotFound):
        foxglove_relay.ros_schema('no_such_msgs/msg/Thing')
    with pytest.raises(message_definitions.DefinitionNotFound):
        foxglove_relay.ros_schema('not a type')


# --- the core against a real client ---------------------------------------------------------
@pytest.fixture
def relay():
    wakes = []
    made = Relay('test relay', '127.0.0.1', 0, wake=lambda: wakes.append(time.monotonic()))
    made.wakes = wakes
    yield made
    made.stop()


def _client_line(text):
    return logging.LogRecord('foxglove.websocket.connected_client', logging.ERROR, __file__, 1,
                             text, (), None)


def test_what_a_client_makes_the_sdk_log_is_bounded_per_client_host():
    now = [0.0]
    throttle = foxglove_relay.ClientLogThrottle(clock=lambda: now[0])

    def passed(text):
        record = _client_line(text)
        return record.getMessage() if throttle.filter(record) else None

    burst = foxglove_relay.LOG_BURST
    first = [passed(f'Client 10.0.0.1:{40000 + k % 3} attempted to subscribe to unknown '
                    f'channel: {k}') for k in range(1000)]  # reconnecting: new ports
    assert sum(line is not None for line in first) == burst
    assert 'at most 5 per 10 s' in first[burst - 1]
    # Another client, and lines that name none, are not held back by it.
    assert passed('Client 10.0.0.2:5000 attempted to subscribe to unknown channel: 1')
    assert passed('Server listening on 127.0.0.1:8765') == 'Server listening on 127.0.0.1:8765'
    now[0] += foxglove_relay.LOG_PERIOD
    again = passed('Client 10.0.0.1:40001 attempted to subscribe to unknown channel: 7')
    assert again.endswith(f'({1000 - burst} such lines from 10.0.0.1 left out before)'), again


def test_a_subscribe_to_thousands_of_unknown_channels_logs_a_few_lines(relay):
    lines = []
    handler = logging.Handler()
    handler.emit = lambda record: lines.append(record.getMessage())
    logger = logging.getLogger('foxglove.websocket.connected_client')
    logger.addHandler(handler)
    try:
        for _ in range(2):  # and again, from a new connection
            client = FoxgloveClient(relay.url)
            client.connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                {'id': k, 'channelId': 100000 + k} for k in range(5000)]}))  # ~170 kB
            with pytest.raises(ConnectionClosed):  # the SDK drops such a client
                while True:
                    client.connection.recv(timeout=RECEIVE_TIMEOUT)
    finally:
        logger.removeHandler(handler)
    unknown = [line for line in lines if 'unknown channel' in line]
    assert 1 <= len(unknown) <= foxglove_relay.LOG_BURST, lines


def test_only_foxglove_sdk_v1_is_spoken(relay):
    client = FoxgloveClient(relay.url, subprotocols=('foxglove.websocket.v1', SUBPROTOCOL))
    assert client.connection.subprotocol == SUBPROTOCOL
    assert client.server_info['name'] == 'test relay'
    client.close()
    # The older name of the protocol alone is refused (foxglove_bridge before the SDK took it).
    with pytest.raises(InvalidStatus):
        connect(relay.url, subprotocols=['foxglove.websocket.v1'], open_timeout=10)


def test_a_topic_is_wanted_from_the_first_subscription_to_the_last(relay):
    relay.add_topic(CASING, JOINT_STATE, latched=False)
    first, second = FoxgloveClient(relay.url), FoxgloveClient(relay.url)
    channel = first.wait_for_channel(CASING)
    assert (channel['encoding'], channel['schemaName'], channel['schemaEncoding']) == (
        'cdr', JOINT_STATE, 'ros2msg')
    assert channel['schema'] == message_definitions.full_text(JOINT_STATE)[1]
    assert relay.wanted_topics() == set()
    subscription = first.subscribe(CASING)
    assert wait_for(lambda: relay.wanted_topics() == {CASING}, RECEIVE_TIMEOUT)
    woken = len(relay.wakes)
    other = second.subscribe(CASING)
    assert wait_for(lambda: len(relay.wakes) > woken, RECEIVE_TIMEOUT)
    second.unsubscribe(other)
    second.close()  # a disconnect ends its subscriptions too
    first.connection.ping().wait(RECEIVE_TIMEOUT)
    assert relay.wanted_topics() == {CASING}
    data = encode_joint_state(1_500_000_000, ['casing'], [1e-3], [0.1], [0.0])
    relay.topic(CASING).forward(data, 42)
    assert first.frames(1) == [(subscription, 42, data)]
    first.unsubscribe(subscription)
    assert wait_for(lambda: relay.wanted_topics() == set(), RECEIVE_TIMEOUT)
    first.close()


def test_a_late_joiner_of_a_latched_topic_gets_its_last_message_alone(relay):
    topic = '/fox/clearance/state'
    relay.add_topic(topic, 'std_msgs/msg/Float64MultiArray', latched=True)
    early, late = FoxgloveClient(relay.url), FoxgloveClient(relay.url)
    early_subscription = early.subscribe(topic)
    assert wait_for(lambda: relay.wanted_topics() == {topic}, RECEIVE_TIMEOUT)
    data = b'\x00\x01\x00\x00latched'
    relay.topic(topic).forward(data, 7)
    assert early.frames(1) == [(early_subscription, 7, data)]
    late_subscription = late.subscribe(topic)
    assert wait_for(lambda: len(relay.wakes) >= 2, RECEIVE_TIMEOUT)
    relay.serve_late_joiners()
    assert late.frames(1) == [(late_subscription, 7, data)]
    with pytest.raises(TimeoutError):
        early.frames(1, timeout=0.5)  # no second copy for the client that had it
    early.close()
    late.close()


def test_a_client_subscribing_again_before_the_node_notices_gets_the_latched_message(relay):
    # Unsubscribed and subscribed again (or one client leaving as another joins) before the
    # node handles the first change: the relay never stopped receiving the topic, so the
    # transient_local publisher sends nothing new, and the client is owed the last message.
    topic = '/fox/clearance/state'
    relay.add_topic(topic, 'std_msgs/msg/Float64MultiArray', latched=True)
    client = FoxgloveClient(relay.url)
    first = client.subscribe(topic)
    assert wait_for(lambda: relay.wanted_topics() == {topic}, RECEIVE_TIMEOUT)
    relay.serve_late_joiners()  # as the node does on subscribing: nothing received yet
    data = b'\x00\x01\x00\x00latched'
    relay.topic(topic).forward(data, 7)
    assert client.frames(1) == [(first, 7, data)]
    woken = len(relay.wakes)
    client.unsubscribe(first)
    second = client.subscribe(topic)
    assert wait_for(lambda: len(relay.wakes) >= woken + 2, RECEIVE_TIMEOUT)
    assert relay.wanted_topics() == {topic}
    relay.serve_late_joiners()
    assert client.frames(1) == [(second, 7, data)]
    client.close()


def silent_connection(relay):
    """Open a TCP connection that never completes the WebSocket handshake (`nc host port`)."""
    return socket.create_connection(('127.0.0.1', relay.port), timeout=RECEIVE_TIMEOUT)


def stalled_client(relay):
    """Open a client subscribed to a state that stops reading once its TCP buffers are full."""
    stalled = socket.create_connection(('127.0.0.1', relay.port), timeout=RECEIVE_TIMEOUT)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    # The client's own queue holds one frame; then it leaves the socket unread, and sends no
    # keepalive ping whose failure would close it.
    FoxgloveClient(relay.url, sock=stalled, max_queue=1, ping_interval=None).subscribe(CASING)
    assert wait_for(lambda: relay.wanted_topics() == {CASING}, RECEIVE_TIMEOUT)
    message = bytes(65536)
    for log_time in range(200):  # 13 MB, more than both ends' TCP buffers hold
        relay.topic(CASING).forward(message, log_time)
    return stalled


@pytest.mark.parametrize('open_connection', [silent_connection, stalled_client])
def test_the_relay_stops_with_a_client_that_takes_nothing(open_connection):
    relay = Relay('stopping', '127.0.0.1', 0)
    relay.add_topic(CASING, JOINT_STATE, latched=False)
    connection = open_connection(relay)
    stopping = threading.Thread(target=relay.stop, daemon=True)
    stopping.start()
    stopping.join(foxglove_relay.STOP_TIMEOUT + START_TIMEOUT)
    stopped = not stopping.is_alive()
    connection.close()  # which ends the SDK's wait for it, if it still waits
    assert stopped
    # The port is free at once: a relay started again right away listens on it.
    Relay('again', '127.0.0.1', relay.port).stop()


def test_a_port_in_use_is_one_line_naming_it():
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(RelayStartError) as refused:
            Relay('busy', '127.0.0.1', port)
    text = str(refused.value)
    assert text.startswith(f'cannot listen on 127.0.0.1:{port}: ') and '\n' not in text
    assert 'in use' in text.lower(), text


# --- the node beside a real simulator --------------------------------------------------------
class Probe:
    """A ROS subscriber of the simulator's casing state in this process, keyed by stamp."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context, args=[])
        self.node = rclpy.create_node('foxglove_probe', context=self.context)
        self.lock = threading.Lock()
        self.casing = {}  # stamp [ns] -> JointState
        self.node.create_subscription(JointState, CASING, self._on_casing, 1000)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._running = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while self._running and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_casing(self, message):
        stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        with self.lock:
            self.casing[stamp] = message

    def received(self):
        with self.lock:
            return dict(self.casing)

    def relay_subscribes(self, topic):
        """Whether the relay node holds a subscription to the topic."""
        return any(info.node_name == 'foxglove_relay'
                   for info in self.node.get_subscriptions_info_by_topic(topic))

    def close(self):
        self._running = False
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def start_relay(log_path, parameters=(('port', 0),), namespace=NAMESPACE):
    return start_node_logged('rotor_impact_sim.nodes.foxglove_relay', log_path, parameters,
                             namespace)


@pytest.fixture(scope='module')
def twin(tmp_path_factory):
    """Run a simulator and a relay in NAMESPACE beside a probe; yield (relay url, probe)."""
    directory = tmp_path_factory.mktemp('foxglove')
    simulator = start_simulator(directory / 'simulator.log',
                                [('publish_rate', PUBLISH_RATE), ('duration', 0.0)], NAMESPACE)
    relay_log = directory / 'relay.log'
    relay_process = start_relay(relay_log)
    probe = Probe()
    try:
        found = wait_for_log(relay_log, r'server at (ws://127\.0\.0\.1:\d+)', START_TIMEOUT)
        assert found, relay_log.read_text()
        assert wait_for(lambda: probe.received(), START_TIMEOUT), (
            directory / 'simulator.log').read_text()
        yield found.group(1), probe
    finally:
        probe.close()
        relay_code = stop_process(relay_process)
        stop_process(simulator)
        assert relay_code == 0, relay_log.read_text()


@pytest.mark.ros
def test_the_twins_topics_are_advertised_as_foxglove_bridge_would(twin):
    url, probe = twin
    client = FoxgloveClient(url)
    try:
        assert client.server_info['name'] == f'rotor_impact_sim {NAMESPACE}/foxglove_relay'
        for joint in ('casing', 'impact_body', 'rotor', 'baseplate'):
            channel = client.wait_for_channel(f'{NAMESPACE}/{joint}/state')
            assert (channel['encoding'], channel['schemaName'], channel['schemaEncoding']) == (
                'cdr', JOINT_STATE, 'ros2msg')
            assert channel['schema'] == message_definitions.full_text(JOINT_STATE)[1]
        client.wait_for_channel(f'{NAMESPACE}/clearance/state')
        client.wait_for_channel('/diagnostics')
        # Another namespace's topics are not this twin's (the probe's /parameter_events).
        assert all(topic.startswith(NAMESPACE + '/') or topic == '/diagnostics'
                   for topic in client.channels), sorted(client.channels)
        # Connected, subscribed to nothing: the relay receives none of the states.
        assert not probe.relay_subscribes(CASING)
    finally:
        client.close()


@pytest.mark.ros
def test_a_client_receives_the_ros_messages_unchanged(twin):
    url, probe = twin
    client = FoxgloveClient(url)
    try:
        subscription = client.subscribe(CASING)
        assert wait_for(lambda: probe.relay_subscribes(CASING), RECEIVE_TIMEOUT)
        frames = client.frames(200)
        after = time.time_ns()
        assert {frame[0] for frame in frames} == {subscription}
        assert wait_for(lambda: header_stamp(frames[-1][2]) in probe.received(), RECEIVE_TIMEOUT)
        received = probe.received()
        compared = 0
        for _, timestamp, payload in frames:
            assert timestamp <= after  # the relay's receive time
            stamp, frame_id, names, position, velocity, effort = decode_joint_state(payload)
            message = received.get(stamp)
            if message is None:
                continue  # the probe joined after this one was published
            compared += 1
            assert (frame_id, names) == (message.header.frame_id, tuple(message.name))
            assert (position, velocity, effort) == (tuple(message.position),
                                                    tuple(message.velocity),
                                                    tuple(message.effort))
        assert compared >= 150
        # Wall-clock receive times (after 2001), not the states' simulated stamps, in order.
        timestamps = [timestamp for _, timestamp, _ in frames]
        assert timestamps == sorted(timestamps) and timestamps[0] > 10 ** 18
        client.unsubscribe(subscription)
        # The last subscription gone, the relay stops receiving the states.
        assert wait_for(lambda: not probe.relay_subscribes(CASING), RECEIVE_TIMEOUT)
    finally:
        client.close()


@pytest.mark.ros
def test_a_second_client_coming_and_going_does_not_disturb_the_first(twin):
    url, probe = twin
    first = FoxgloveClient(url)
    stamps = []
    reading = threading.Event()
    reading.set()

    def read():
        while reading.is_set():
            try:
                stamps.extend(header_stamp(payload) for _, _, payload in first.frames(1, 1.0))
            except TimeoutError:
                pass

    first.subscribe(CASING)
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert wait_for(lambda: len(stamps) > 10, RECEIVE_TIMEOUT)
        start = stamps[-1]
        for _ in range(5):
            second = FoxgloveClient(url)
            second.subscribe(CASING)
            assert second.frames(5)
            second.close()
            visitor = FoxgloveClient(url)  # one that only looks at the channels
            visitor.close()
        end_count = len(stamps)
        assert wait_for(lambda: len(stamps) > end_count + 50, RECEIVE_TIMEOUT)
    finally:
        reading.clear()
        reader.join(timeout=5.0)
        first.close()
    end = stamps[-1]
    seen = set(stamps)
    published = {stamp for stamp in probe.received() if start <= stamp <= end}
    assert len(published) > 50
    missing = sorted(published - seen)
    assert not missing, f'{len(missing)} of {len(published)} states missing, from {missing[0]}'
    assert stamps == sorted(stamps)  # in order, none twice


def relay_output(*parameters):
    """Run a relay that should refuse to start; return (exit code, output)."""
    argv = [sys.executable, '-m', 'rotor_impact_sim.nodes.foxglove_relay', '--ros-args']
    for name, value in parameters:
        argv += ['-p', f'{name}:={value}']
    done = subprocess.run(argv, env=isolated_environment(), capture_output=True, text=True,
                          timeout=START_TIMEOUT)
    return done.returncode, (done.stdout + done.stderr).strip()


@pytest.mark.ros
@pytest.mark.parametrize('parameters, named', [
    ((('port', 70000),), 'port must lie in [0, 65535]'),
    ((('port', 'abc'),), 'port'),
    ((('address', '256.1.1.1'),), "address '256.1.1.1' is neither"),
    ((('discovery_period', -1.0),), 'discovery_period'),
])
def test_bad_parameters_are_one_line_and_exit_2(parameters, named):
    code, output = relay_output(*parameters)
    assert code == 2, output
    assert len(output.splitlines()) == 1 and named in output, output


@pytest.mark.ros
def test_a_port_in_use_ends_the_relay_with_one_line_and_exit_1():
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        code, output = relay_output(('port', port))
    assert code == 1, output
    assert len(output.splitlines()) == 1, output
    assert f'cannot listen on 127.0.0.1:{port}' in output and 'in use' in output.lower()


@pytest.mark.ros
def test_a_stop_signal_ends_the_relay_with_a_connection_that_never_handshakes(tmp_path):
    log_path = tmp_path / 'relay.log'
    relay = start_relay(log_path)
    try:
        found = wait_for_log(log_path, r'server at ws://127\.0\.0\.1:(\d+)', START_TIMEOUT)
        assert found, log_path.read_text()
        with socket.create_connection(('127.0.0.1', int(found.group(1)))):
            code = stop_process(relay, timeout=foxglove_relay.STOP_TIMEOUT + START_TIMEOUT)
    finally:
        stop_process(relay)
    assert code == 0, log_path.read_text()


@pytest.mark.parametrize('option, value, named', [
    ('--foxglove-port', '70000', '--foxglove-port: port must lie in'),
    ('--foxglove-port', 'x', "invalid int value: 'x'"),
    ('--foxglove-address', '256.1.1.1', "--foxglove-address: address '256.1.1.1'"),
])
def test_the_twins_bad_foxglove_options_are_one_line(capsys, option, value, named):
    with pytest.raises(SystemExit) as refused:
        parse_arguments(['--no-record', option, value])
    assert refused.value.code == 2
    assert named in capsys.readouterr().err.strip().splitlines()[-1]


def test_the_twin_starts_the_relay_only_when_asked():
    assert 'foxglove_relay' not in [node.name for node, _ in
                                    parse_arguments(['--no-record']).commands]
    commands = {node.name: argv for node, argv in parse_arguments(
        ['--no-record', '--foxglove-port', '9000', '--namespace', 'rig']).commands}
    assert commands['foxglove_relay'][-6:] == ['-r', '__ns:=/rig', '-p', 'port:=9000',
                                               '-p', 'address:=127.0.0.1']


@pytest.mark.ros
def test_the_twin_runs_on_when_its_relay_cannot_listen():
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run(
            [sys.executable, '-m', 'rotor_impact_sim.tools.twin', '--duration', '2',
             '--real-time-factor', '2', '--no-record', '--no-controller',
             '--namespace', '/fox_busy', '--foxglove-port', str(port)],
            env=isolated_environment(), capture_output=True, text=True, timeout=180)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert f'cannot listen on 127.0.0.1:{port}' in output, output
    assert '[twin] foxglove_relay ended (exit code 1); the twin runs on without it' in output
    assert 'simulator finished' in output and 'Traceback' not in output, output
