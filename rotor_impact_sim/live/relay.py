"""The Foxglove relay without ROS: the server, its channels, and which topics clients want.

The relay shows a running twin in Foxglove on a machine without ROS installed: the
`foxglove_relay` node (nodes/foxglove_relay.py) takes the twin's messages serialized and hands
them here, and the WebSocket server of the official Foxglove SDK (foxglove-sdk) sends them on
unchanged. Every channel is what foxglove_bridge would advertise for the topic: the fully
qualified topic name, message encoding `cdr`, the schema named by the ROS type
(`sensor_msgs/msg/JointState`) in encoding `ros2msg` with the complete concatenated message
definition (bag.message_definitions, the text the recorder stores in its bags). Foxglove
decodes them as it decodes foxglove_bridge's, and the same layout serves a live twin and its
bag.

Which topics: the node chooses them (the twin's topics of its namespace, as the recorder
records them by default) and adds each here. Which of them are subscribed in ROS: only those
that a client subscribes to. `Relay.wanted_topics()` names them; the server calls the listener
from its own thread, which only notes the change and wakes the node (the `wake` callable), so
that the node subscribes on the first client subscription and unsubscribes on the last, from
its own thread.

A latched topic (transient_local, e.g. clearance/state) changes rarely: a client that
subscribes while the relay holds its last message gets it at once, sent to that client alone,
as a late-joining ROS subscriber would. The relay holds it from the message's arrival until the
node unsubscribes; whether other clients are subscribed does not tell, since one may leave and
another join (or one client subscribe again) before the node notices either.

What a client makes the SDK log is bounded per client (ClientLogThrottle): the SDK writes a
line for each thing a client asked for that cannot be (a subscribe message naming thousands of
unknown channels is thousands of lines), so at most LOG_BURST lines of one kind from one
client host get through per LOG_PERIOD (a client that reconnects is the same host), and the
next one that does says how many were left out.

Stopping: the SDK's server, stopping, waits for every connection to take its closing frame,
with no limit, and a connection that takes nothing (one that never completes its handshake,
`nc host 8765`; a client that stopped reading, its TCP buffers full) would hold the relay
forever. It waits STOP_TIMEOUT; the port is free by then, and the rest of the SDK's shutdown
is left to a daemon thread, which ends with the connection or with the process.
"""

from dataclasses import dataclass
import ipaddress
import logging
import re
import threading
import time
from typing import Callable, Dict, Optional, Set, Tuple

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener

from rotor_impact_sim.bag import message_definitions

DEFAULT_PORT = 8765  # foxglove_bridge's
DEFAULT_ADDRESS = '127.0.0.1'  # this machine only; 0.0.0.0 opens it to the network
MESSAGE_ENCODING = 'cdr'
STOP_TIMEOUT = 1.0  # s the clients get to take the closing frame (a twin's child gets 5 s)
_HOSTNAME_LABEL = re.compile(r'^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$')
_BIND_ERROR_PREFIX = re.compile(r'^(?:FoxgloveError: )?(?:Failed to bind port: )?')
# The SDK's loggers (Rust module paths) that report on what a client sent.
CLIENT_LOGGERS = ('foxglove.websocket.connected_client', 'foxglove.websocket.server')
LOG_BURST = 5  # lines of one kind from one client host let through per LOG_PERIOD
LOG_PERIOD = 10.0  # s
LOG_KEYS = 1000  # (client host, kind) pairs remembered; the oldest are forgotten beyond
_CLIENT = re.compile(r'^Client (\S+):\d+ ')  # its host, without the port
_NUMBER = re.compile(r'\d+')


class ClientLogThrottle(logging.Filter):
    """Let through LOG_BURST lines of each kind per client host per LOG_PERIOD; count the rest.

    A line's client is the host of its leading 'Client <host:port>' (a reconnection has a new
    port); its kind, the text with every number replaced (the channel ids it names). Lines
    that name no client pass. clock() [s] is monotonic (a fake one in tests).
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        super().__init__()
        self._clock = clock
        self._lock = threading.Lock()
        self._seen: Dict[Tuple[str, str], list] = {}  # key -> [period start, passed, dropped]

    def filter(self, record: logging.LogRecord) -> bool:  # noqa: A003 (logging's name)
        """Return whether the record is written; may add the count of those left out."""
        message = record.getMessage()
        client = _CLIENT.match(message)
        if client is None:
            return True
        key = (client.group(1), _NUMBER.sub('#', message))
        now = self._clock()
        with self._lock:
            entry = self._seen.pop(key, None)  # re-inserted last: the dict is oldest-first
            if entry is None or now - entry[0] >= LOG_PERIOD:
                dropped = 0 if entry is None else entry[2]
                entry = [now, 0, 0]
            else:
                dropped = 0
            self._seen[key] = entry
            while len(self._seen) > LOG_KEYS:
                del self._seen[next(iter(self._seen))]
            if entry[1] >= LOG_BURST:
                entry[2] += 1
                return False
            entry[1] += 1
        if entry[1] == LOG_BURST:
            message += f' (further such lines from {key[0]}: at most {LOG_BURST} per ' \
                       f'{LOG_PERIOD:g} s)'
        if dropped:
            message += f' ({dropped} such lines from {key[0]} left out before)'
        record.msg, record.args = message, ()
        return True


_CLIENT_LOG_THROTTLE = ClientLogThrottle()


class RelayConfigurationError(ValueError):
    """A port or address that cannot be; the message says which and why."""


class RelayStartError(RuntimeError):
    """The server could not listen (port in use, address not of this machine); says why."""


def check_port(value) -> int:
    """Return the TCP port as an int; 0 lets the system choose a free one.

    Raises RelayConfigurationError for anything that is not an integer in [0, 65535].
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise RelayConfigurationError(f'port must be an integer in [0, 65535], got {value!r}')
    if not 0 <= value <= 65535:
        raise RelayConfigurationError(f'port must lie in [0, 65535] (0: any free port), got '
                                      f'{value}')
    return value


def check_address(text) -> str:
    """Return the address to listen on: an IPv4 / IPv6 address or a host name.

    Raises RelayConfigurationError for an empty text, an address that is not one
    (`256.1.1.1`) or a host name that cannot be one.
    """
    if not isinstance(text, str) or not text.strip():
        raise RelayConfigurationError(f'address must be an IP address or a host name, got '
                                      f'{text!r}')
    address = text.strip()
    try:
        return str(ipaddress.ip_address(address))
    except ValueError:
        pass
    labels = address.rstrip('.').split('.')
    # All digits and dots is meant as an IPv4 address, which it then is not.
    if (len(address) > 253 or not all(_HOSTNAME_LABEL.match(label) for label in labels)
            or all(label.isdigit() for label in labels)):
        raise RelayConfigurationError(f'address {address!r} is neither an IP address nor a '
                                      'host name')
    return address


def ros_schema(type_name: str) -> foxglove.Schema:
    """Return the schema of a ROS message type as foxglove_bridge advertises it.

    Raises message_definitions.DefinitionNotFound when the type's definition is not installed
    or its name is not a message type's: without a schema Foxglove cannot decode CDR.
    """
    encoding, text = message_definitions.full_text(type_name)
    if encoding == 'unknown':
        raise message_definitions.DefinitionNotFound(f'{type_name}: not a message type')
    return foxglove.Schema(name=type_name, encoding=encoding, data=text.encode('utf-8'))


@dataclass
class RelayedTopic:
    """One ROS topic and the Foxglove channel it is sent on."""

    name: str
    type_name: str
    latched: bool  # transient_local: its last message goes to every client that joins
    channel: foxglove.Channel
    last: Optional[Tuple[bytes, int]] = None  # (data, log time [ns]) of a latched topic

    def forward(self, data: bytes, log_time: int) -> None:
        """Send one serialized message to every client subscribed; log_time in ns."""
        if self.latched:
            # Before sending: a client that subscribes in between is owed it rather than
            # missing it (it may then get it twice; never not at all).
            self.last = (data, log_time)
        self.channel.log(data, log_time=log_time)


class Relay:
    """A Foxglove WebSocket server with a channel per relayed topic; see the module docstring.

    wake() is called, from the server's thread, after every change of what clients want.
    Raises RelayStartError if the server cannot listen on address:port.
    """

    def __init__(self, name: str, address: str = DEFAULT_ADDRESS, port: int = DEFAULT_PORT,
                 wake: Callable[[], None] = lambda: None):
        self._wake = wake
        self._lock = threading.Lock()
        self._topics: Dict[str, RelayedTopic] = {}
        self._demand: Dict[int, Set[int]] = {}  # channel id -> ids of the clients subscribed
        self._late: Set[Tuple[int, int]] = set()  # (channel id, client id) owed the last message
        for logger in CLIENT_LOGGERS:  # once per process, however many relays
            if _CLIENT_LOG_THROTTLE not in logging.getLogger(logger).filters:
                logging.getLogger(logger).addFilter(_CLIENT_LOG_THROTTLE)
        self._context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=name, host=address, port=port, context=self._context,
                server_listener=_Listener(self))
        except RuntimeError as error:  # the SDK's FoxgloveError
            reason = _BIND_ERROR_PREFIX.sub('', str(error))
            raise RelayStartError(f'cannot listen on {address}:{port}: {reason}') from None
        self.address = address
        self.port = self.server.port

    @property
    def url(self) -> str:
        """The address Foxglove opens (Open connection, Foxglove WebSocket)."""
        host = f'[{self.address}]' if ':' in self.address else self.address
        return f'ws://{host}:{self.port}'

    # --- channels (the node's thread) -----------------------------------------------------
    def add_topic(self, name: str, type_name: str, latched: bool) -> RelayedTopic:
        """Advertise a topic to the clients; raises DefinitionNotFound (see ros_schema)."""
        channel = foxglove.Channel(name, schema=ros_schema(type_name),
                                   message_encoding=MESSAGE_ENCODING, context=self._context)
        topic = RelayedTopic(name, type_name, latched, channel)
        with self._lock:
            self._topics[name] = topic
        return topic

    def remove_topic(self, name: str) -> None:
        """Stop advertising a topic; its clients' subscriptions end with it."""
        with self._lock:
            topic = self._topics.pop(name)
            self._demand.pop(topic.channel.id(), None)
        topic.channel.close()

    def topic(self, name: str) -> Optional[RelayedTopic]:
        """Return the relayed topic of that name, or None."""
        return self._topics.get(name)

    def topic_names(self) -> Set[str]:
        """Return the names of every topic advertised."""
        with self._lock:
            return set(self._topics)

    def wanted_topics(self) -> Set[str]:
        """Return the names of the topics at least one client is subscribed to."""
        with self._lock:
            return {topic.name for topic in self._topics.values()
                    if self._demand.get(topic.channel.id())}

    def serve_late_joiners(self) -> None:
        """Send the last message of a latched topic to each client that joined it late."""
        with self._lock:
            owed, self._late = self._late, set()
            by_id = {topic.channel.id(): topic for topic in self._topics.values()}
        for channel_id, client_id in owed:
            topic = by_id.get(channel_id)
            if topic is not None and topic.last is not None:
                data, log_time = topic.last
                topic.channel.log(data, log_time=log_time, sink_id=client_id)

    def stop(self) -> None:
        """Close every channel and stop the server, within STOP_TIMEOUT (module docstring)."""
        for name in self.topic_names():
            self.remove_topic(name)
        stopping = threading.Thread(target=self.server.stop, name='foxglove server stop',
                                    daemon=True)
        stopping.start()
        stopping.join(STOP_TIMEOUT)

    # --- the server's thread ------------------------------------------------------------
    def client_subscribed(self, client_id: int, channel_id: int) -> None:
        """Note a client's subscription to a channel, and wake the node."""
        with self._lock:
            self._demand.setdefault(channel_id, set()).add(client_id)
            if any(topic.last is not None for topic in self._topics.values()
                   if topic.channel.id() == channel_id):
                self._late.add((channel_id, client_id))
        self._wake()

    def client_unsubscribed(self, client_id: int, channel_id: int) -> None:
        """Note that a client left a channel (unsubscribed or disconnected); wake the node."""
        with self._lock:
            clients = self._demand.get(channel_id)
            if clients is not None:
                clients.discard(client_id)
            self._late.discard((channel_id, client_id))
        self._wake()


class _Listener(ServerListener):
    """The SDK's callbacks, handed on to the Relay by ids."""

    def __init__(self, relay: Relay):
        self._relay = relay

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._relay.client_subscribed(client.id, channel.id)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self._relay.client_unsubscribed(client.id, channel.id)
