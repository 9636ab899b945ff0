"""The `foxglove_relay` node: the twin live in Foxglove, without ROS on the Foxglove side.

    foxglove_relay                                    # ws://127.0.0.1:8765
    foxglove_relay --ros-args -p port:=8766 -p address:=0.0.0.0 -r __ns:=/machine1

A thin node over rotor_impact_sim.live.relay (server, channels, who wants what): it finds
the twin's topics in the ROS graph, advertises each as a Foxglove channel, and subscribes to a
topic only while at least one Foxglove client is subscribed to its channel, with a raw
subscription whose CDR bytes go to the clients unchanged, stamped with the middleware's
receive time. With no client, or none subscribed to the 1-kHz states, it receives none of them.

Which topics: those of the graph that are the twin's (topics.is_twin_topic: the node's
namespace, and /diagnostics and /clock), visible (no part starting with _), with one type and at
least one publisher; the graph is polled every discovery_period, so topics that appear later
(a controller started after the simulator, /clock with use_sim_time) are advertised from then
on, and a topic whose publishers have all gone is unadvertised. A topic whose type or message
definition is not installed here is left out with a warning: Foxglove could not decode it.

The subscription asks what every publisher can serve (reliable / transient_local only if all
offer it, as rosbag2 and the recorder do), so that clearance/state, latched, arrives at once.

Taking messages: the loop takes every subscription's queue itself, with the message info (its
receive time), in batches as rotor_impact_sim.interface.raw_messages says (the recorder's way),
every BATCH_PERIOD: a client sees them in bursts of that length, shorter than a frame of its
display. Between takes it waits on rclpy's SingleThreadedExecutor, which serves only the
node's services (its parameters) and answers each request as it arrives.

Parameters (read-only: a relay on another port is another relay): port (default 8765, as
foxglove_bridge; 0: any free port), address (default 127.0.0.1: this machine only),
discovery_period [s]. Exit codes: 0 after SIGINT or SIGTERM; 1 if the server cannot listen
(the port is in use, the address is not one of this machine's); 2 for invalid parameters.
Each failure is one line naming the problem.
"""

import math
import sys
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rotor_impact_sim.bag import message_definitions
from rotor_impact_sim.bag.qos import QosProfile, subscription_policies
from rotor_impact_sim.core.command_line import entry_point, EXIT_STOPPED, EXIT_USAGE
from rotor_impact_sim.interface import topics
from rotor_impact_sim.interface.raw_messages import (DrainedByTheLoop, not_dispatched,
                                                     queued_messages, serve_ready)
from rotor_impact_sim.live.relay import (check_address, check_port, DEFAULT_ADDRESS, DEFAULT_PORT,
                                         Relay, RelayConfigurationError, RelayStartError)
from rotor_impact_sim.nodes.ros_start import run_own_loop, StopRequest

NODE_NAME = topics.FOXGLOVE_RELAY_NODE
EXIT_OK = 0
EXIT_CANNOT_LISTEN = 1
EXIT_CONFIGURATION = EXIT_USAGE

QUEUE_DEPTH = 1000  # messages queued per subscription: 1 s of a 1-kHz state
BATCH_PERIOD = 0.02  # s between two takes of the queues (a display frame is 17-33 ms)
MAX_WAIT = 0.1  # s; the loop wakes at least this often (signals are handled between waits)

# name -> (default, description)
PARAMETERS = {
    'port': (DEFAULT_PORT, 'TCP port of the Foxglove WebSocket server (0: any free port)'),
    'address': (DEFAULT_ADDRESS, 'address to listen on (127.0.0.1: this machine only; '
                '0.0.0.0: every interface)'),
    'discovery_period': (0.5, '[s] how often the graph is polled for new and vanished topics'),
}


class ConfigurationError(ValueError):
    """Invalid parameters; the message says which and why."""


def parameter_declarations():
    """(name, default, ParameterDescriptor) of every parameter, as the node declares them."""
    return [(name, default, ParameterDescriptor(description=description, read_only=True))
            for name, (default, description) in PARAMETERS.items()]


def check_discovery_period(value) -> float:
    """Return the discovery period [s]; ConfigurationError unless 0 < value <= 60."""
    if not (isinstance(value, float) and math.isfinite(value) and 0.0 < value <= 60.0):
        raise ConfigurationError(f'discovery_period must be > 0 s and <= 60 s, got {value!r}')
    return value


def subscription_qos(publishers) -> QoSProfile:
    """Return the QoS that hears every one of these publishers (rclpy TopicEndpointInfo)."""
    offered = [QosProfile(reliability=p.qos_profile.reliability.name.lower(),
                          durability=p.qos_profile.durability.name.lower())
               for p in publishers]
    reliability, durability = subscription_policies(offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
        reliability=(ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


class FoxgloveRelayNode(Node):
    """ROS side of the relay: parameters, graph discovery, subscriptions; see the module."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        try:
            values = self._declare_parameters()
            port = check_port(values['port'])
            address = check_address(values['address'])
            self._discovery_period = check_discovery_period(values['discovery_period'])
        except (ConfigurationError, RelayConfigurationError):
            # Now, while the context lives: left to the garbage collector after rclpy's
            # shutdown, a half-built node can crash the process as it ends.
            self.destroy_node()
            raise
        self._drained = DrainedByTheLoop()  # the subscriptions: the loop takes them
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self)
        self._wake = self.create_guard_condition(self._update_subscriptions)
        try:
            self.relay = Relay(f'rotor_impact_sim {self.get_fully_qualified_name()}', address,
                               port, wake=self._wake.trigger)
        except RelayStartError:
            self._executor.shutdown()
            self.destroy_node()
            raise
        self._receiving = {}  # topic name -> (rclpy Subscription, message class)
        self._warned = set()
        self._forwarded = 0  # messages sent, to tell whether a round sent any
        self.get_logger().info(f'Foxglove WebSocket server at {self.relay.url} (open it in '
                               'Foxglove: Open connection, Foxglove WebSocket)')

    def _declare_parameters(self):
        values = {}
        for name, default, descriptor in parameter_declarations():
            try:
                self.declare_parameter(name, default, descriptor)
            except InvalidParameterTypeException as error:
                raise ConfigurationError(f'{name}: {error}') from None
            values[name] = self.get_parameter(name).value
        return values

    def _warn_once(self, key, text):
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    # --- discovery ----------------------------------------------------------------------
    def discover(self):
        """Advertise the twin's topics that have publishers; unadvertise those gone."""
        present = set()
        namespace = self.get_namespace()
        for name, types in self.get_topic_names_and_types():
            if topic_or_service_is_hidden(name) or not topics.is_twin_topic(name, namespace):
                continue
            if len(types) != 1:
                self._warn_once(('types', name), f'not relaying {name}: it has several types '
                                f'({", ".join(types)})')
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue
            present.add(name)
            topic = self.relay.topic(name)
            if topic is not None and topic.type_name != types[0]:
                self._remove(name)  # the publishers now carry another type
                topic = None
            if topic is None:
                self._add(name, types[0], publishers)
        for name in self.relay.topic_names() - present:
            self._remove(name)
        self._update_subscriptions()

    def _add(self, name, type_name, publishers):
        try:
            message_definitions.import_message_class(type_name)
            latched = subscription_qos(publishers).durability == DurabilityPolicy.TRANSIENT_LOCAL
            self.relay.add_topic(name, type_name, latched)
        except (ImportError, message_definitions.DefinitionNotFound) as error:
            self._warn_once(('type', name, type_name),
                            f'not relaying {name}: its type {type_name} is not installed here '
                            f'({error})')
            return
        self.get_logger().info(f'advertising {name} [{type_name}]')

    def _remove(self, name):
        if name in self._receiving:
            self.destroy_subscription(self._receiving.pop(name)[0])
        self.relay.remove_topic(name)
        self.get_logger().info(f'{name}: no publisher any more, unadvertised')

    # --- subscriptions ------------------------------------------------------------------
    def _update_subscriptions(self):
        """Subscribe to the topics clients want and to no other (the relay's wake-up)."""
        wanted = self.relay.wanted_topics()
        for name in set(self._receiving) - wanted:
            self.destroy_subscription(self._receiving.pop(name)[0])
            self.relay.topic(name).last = None  # a later subscription hears the latched anew
            self.get_logger().info(f'{name}: no client subscribed, unsubscribed')
        for name in wanted - set(self._receiving):
            self._subscribe(name)
        self.relay.serve_late_joiners()

    def _subscribe(self, name):
        topic = self.relay.topic(name)
        publishers = self.get_publishers_info_by_topic(name)
        if not publishers:
            return  # gone since discovery, which unadvertises it next
        message_class = message_definitions.import_message_class(topic.type_name)
        subscription = self.create_subscription(
            message_class, name, not_dispatched, subscription_qos(publishers), raw=True,
            callback_group=self._drained)
        self._receiving[name] = (subscription, message_class)
        self.get_logger().info(f'{name}: a client subscribed, subscribed')

    def _forward_queued(self, name):
        """Send what is queued on a topic's subscription, up to a batch."""
        subscription, message_class = self._receiving[name]
        forward = self.relay.topic(name).forward
        sent = 0
        try:
            for data, info in queued_messages(subscription, message_class):
                forward(data, info['received_timestamp'] or time.time_ns())
                sent += 1
        finally:
            self._forwarded += sent

    # --- the loop -----------------------------------------------------------------------
    def run(self, stop):
        """Relay until stop.signal is set; return the exit code."""
        next_discovery = next_take = time.monotonic()
        while stop.signal is None:
            now = time.monotonic()
            if now >= next_discovery:
                self._guarded(self.discover)
                next_discovery = now + self._discovery_period
            if now >= next_take:
                for name in list(self._receiving):
                    self._forward_queued(name)
                next_take = now + BATCH_PERIOD
            wait = min(next_discovery, next_take) - time.monotonic()
            serve_ready(self._executor, min(MAX_WAIT, max(0.0, wait)))
        return EXIT_OK

    def _guarded(self, action):
        """Run a periodic chore; an error in it is logged, not fatal (it runs again soon)."""
        try:
            action()
        except Exception as error:  # e.g. a node leaving the graph mid-query
            self.get_logger().warning(f'discovering topics failed ({type(error).__name__}: '
                                      f'{error}); trying again', throttle_duration_sec=10.0)

    def close(self):
        """Stop the server and the executor, now, while the context lives."""
        self.relay.stop()
        self._executor.shutdown()


@entry_point(NODE_NAME, EXIT_STOPPED)
def main(args=None):
    """Run the relay; return the exit code (0 ok, 1 cannot listen, 2 configuration)."""
    return run_own_loop(NODE_NAME, FoxgloveRelayNode, StopRequest(), args, [
        ((ConfigurationError, RelayConfigurationError), 'invalid configuration: ',
         EXIT_CONFIGURATION),
        ((RelayStartError,), '', EXIT_CANNOT_LISTEN)],
        summary=__doc__.splitlines()[0], declarations=parameter_declarations)


if __name__ == '__main__':
    sys.exit(main())
