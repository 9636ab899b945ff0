"""The `recorder` node: records topics into MCAP bags that rosbag2, Foxglove and rosbags open.

    ros2 run rotor_impact_sim recorder --ros-args -p output:=runs/today
    recorder --ros-args -p output:=runs/today -p "include:=['^/casing/']" -p compression:=lz4

What it records: every topic in the graph by default (hidden topics only with include_hidden),
or the names in `topics`, narrowed by the regular expressions in `include` (a topic must match
one, re.search as in rosbag2's --regex) and `exclude` (it must match none). The graph is polled
every discovery_period, so topics that appear later are recorded from then on. A topic needs a
publisher to be recorded (its QoS decides the subscription's); a topic with several types is
skipped with a warning.

How: messages are taken as serialized CDR (raw subscriptions: no decoding), stamped with the
middleware's receive time (MCAP log time) and the publisher's source time (publish time), and
written by rotor_impact_sim.bag (ROS-free). Each topic's channel carries the QoS every publisher
offered when recording started (offered_qos_profiles) and the type hash (topic_type_hash); the
subscription asks for what all of them can serve (reliable / transient_local only if all offer
it, as rosbag2 does) with a deep queue (queue_depth) so a busy moment does not drop data.

Taking messages: the loop takes every recorded subscription's queue itself, with the message
info (receive time, source time, sequence number), in batches as
rotor_impact_sim.interface.raw_messages says, and lets messages queue for BATCH_PERIOD between
two takes: at the twin's 4 topics x 1 kHz that is about 9 % of one core all told, DDS threads
included, the same as draining a wait set of our own (rotor_impact_sim.bench.bag measures it).
Between takes it waits on rclpy's SingleThreadedExecutor, which serves only the node's services
(its parameters among them) and use_sim_time's /clock: a request is answered as soon as it
arrives, however busy the topics. rclpy.experimental.EventsExecutor, cheaper per message,
cannot be used for the topics: in this rclpy its subscription callbacks cannot receive the
message info (a callback with two parameters fails inside the executor), and the bag needs it.
Graph discovery and flushing are the loop's.

Loss: a message the middleware dropped on the way (a queue that overflowed) leaves a gap in
its publisher's sequence numbers. The message info names the publisher (its endpoint GID), so
the recorder counts the gaps of each publisher of a topic apart, warns while recording
(throttled) and names the topics and counts in its final line. The numbers of two publishers
on one topic (a second twin, a replay beside the simulator) interleave; taken as one series
they would be gaps of thousands that no one lost.

Durability: the bag is flushed every flush_period (whole chunks handed to the OS), so SIGKILL
loses at most about that much (default 0.5 s); `rotor-impact-bag-repair BAG` finalises such a
bag. SIGINT and SIGTERM: the node stops subscribing, drains what the middleware has already
received, finalises the bag (summary, metadata.yaml) and exits 0. Exit code 1: the recording
failed (a full disk: the file is cut back to its last complete chunk and closed, metadata.yaml
written, the error says so; a disk with less than min_free_space left is treated as full before
it is). Exit code 2: invalid parameters or output path, or less than min_free_space free when
it starts (nothing is created); an existing output is never overwritten or added to.
"""

import math
import signal
import sys
import time
from typing import Callable, List, Optional

from rclpy.exceptions import (InvalidParameterTypeException, ParameterException,
                              ParameterUninitializedException)
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rotor_impact_sim.bag import message_definitions
from rotor_impact_sim.bag.bag_writer import BagPathError, BagWriter
from rotor_impact_sim.bag.mcap_writer import BagWriteError
from rotor_impact_sim.bag.qos import subscription_policies
from rotor_impact_sim.core.command_line import entry_point, EXIT_STOPPED
from rotor_impact_sim.interface import topics
from rotor_impact_sim.interface.raw_messages import (DrainedByTheLoop, not_dispatched,
                                                     queued_messages, serve_ready)
from rotor_impact_sim.interface.scheduling_parameters import (declare_scheduling_parameters,
                                                              DEFAULT_PRIORITIES)
from rotor_impact_sim.nodes.recorded_topic import qos_from_rclpy, RecordedTopic
from rotor_impact_sim.nodes.recorder_parameters import (check_configuration, ConfigurationError,
                                                        EXIT_CONFIGURATION, NODE_NAME,
                                                        parameter_declarations, selected)
from rotor_impact_sim.nodes.ros_start import run_own_loop, StopRequest

EXIT_OK = 0
EXIT_RECORDING_FAILED = 1

# s from the start of one round of the loop to the next: messages queue meanwhile, so that each
# round (two wait sets and one dispatch per ready topic) takes a batch.
BATCH_PERIOD = 0.05
# A round that took more than this fraction of queue_depth from one topic starts the next at
# once: at that rate a pause would let the queue overflow.
BUSY_FILL = 0.25
MAX_WAIT = 0.1  # s; the loop wakes at least this often (signals are handled between waits)
LOSS_WARNING_THROTTLE = 5.0  # s between warnings about messages lost on the way
# s: stop signals this soon after the first are one request (launch passes a Ctrl-C on within
# milliseconds; a person pressing it again takes longer).
SAME_REQUEST = 1.0
UNSUPPORTED_SEQUENCE = 2 ** 63  # rmw reports an unknown sequence number as UINT64_MAX


class RecorderStopRequest(StopRequest):
    """A stop request that says, at a second request, that the bag is still being finalised.

    Signals within SAME_REQUEST of the first are that same request: under `ros2 launch` one
    Ctrl-C reaches the node twice, from the terminal (to the whole process group) and from
    launch passing it on. clock() [s] is monotonic. Installed before rclpy starts, so that
    none is missed.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        super().__init__()
        self._clock = clock
        self._first = None  # clock() at the first stop signal

    def __call__(self, signum: int, frame: object) -> None:
        now = self._clock()
        if self._first is None:
            self._first = now
        elif now - self._first > SAME_REQUEST:
            print(f'[{NODE_NAME}] {signal.Signals(signum).name} again: still finalising the '
                  'bag, please wait', file=sys.stderr, flush=True)
        super().__call__(signum, frame)


class RecorderNode(Node):
    """ROS side of the recorder: parameters, graph discovery, subscriptions; see the module."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        try:
            self.config = check_configuration(self._declare_parameters(), self.get_name(),
                                              self.get_namespace())
            try:
                self.scheduling_request = declare_scheduling_parameters(
                    self, DEFAULT_PRIORITIES[NODE_NAME])
            except (ValueError, ParameterException) as error:
                raise ConfigurationError(str(error)) from None
        except ConfigurationError:
            # Now, while the context lives: left to the garbage collector after rclpy's
            # shutdown, a half-built node can crash the process (SIGSEGV) as it ends.
            self.destroy_node()
            raise
        try:
            self.bag = BagWriter(
                self.config.output, compression=self.config.compression,
                chunk_size=self.config.chunk_size, max_file_size=self.config.max_bag_size,
                max_file_duration=int(round(self.config.max_bag_duration * 1e9)),
                min_free_space=self.config.min_free_space)
        except (BagPathError, ValueError, OSError) as error:
            raise ConfigurationError(f'output: {error}') from None
        self.topics = {}  # name -> RecordedTopic
        self._ignored = set()  # topics not selected, or not recordable (warned once)
        self._warned = set()
        self._written = 0  # messages written, to tell whether a take found any
        self._largest_take = 0  # most messages one topic's take wrote in the current round
        self._drained = DrainedByTheLoop()  # the recorded subscriptions: the loop takes them
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self)
        self.failure = None
        self.get_logger().info(
            f'recording to {self.bag.directory} (compression {self.config.compression}, '
            f'flush every {self.config.flush_period:g} s'
            + (f', split at {self.config.max_bag_size} bytes' if self.config.max_bag_size
               else '')
            + (f', split every {self.config.max_bag_duration:g} s'
               if self.config.max_bag_duration else '')
            + f'); topics: {self._selection_text()}')

    def _declare_parameters(self):
        values = {}
        for name, default, descriptor in parameter_declarations():
            try:
                if default == []:
                    self.declare_parameter(name, Parameter.Type.STRING_ARRAY, descriptor)
                    try:
                        values[name] = list(self.get_parameter(name).value)
                    except ParameterUninitializedException:
                        values[name] = []
                else:
                    self.declare_parameter(name, default, descriptor)
                    values[name] = self.get_parameter(name).value
            except InvalidParameterTypeException as error:
                raise ConfigurationError(f'{name}: {error}') from None
        return values

    def _selection_text(self):
        if self.config.topics:
            parts = [', '.join(self.config.topics)]
        elif self.config.include or self.config.namespace == '/':
            parts = ['all']
        else:  # as selected() chooses them
            parts = [f'those in {self.config.namespace}, {topics.DIAGNOSTICS} and {topics.CLOCK}']
        if self.config.include:
            parts.append('include ' + ' | '.join(p.pattern for p in self.config.include))
        if self.config.exclude:
            parts.append('exclude ' + ' | '.join(p.pattern for p in self.config.exclude))
        return '; '.join(parts)

    def _warn_once(self, key, text):
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    # --- discovery ----------------------------------------------------------------------
    def discover(self) -> None:
        """Start recording selected topics that have publishers; check new publishers."""
        for name, types in self.get_topic_names_and_types():
            topic = self.topics.get(name)
            if topic is not None:
                self._check_publishers(topic)
                continue
            if name in self._ignored:
                continue
            if not selected(self.config, name):
                self._ignored.add(name)
                continue
            if len(types) != 1:
                self._warn_once(('types', name), f'not recording {name}: it has several types '
                                f'({", ".join(types)})')
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if publishers:
                self._start_topic(name, types[0], publishers)

    def _start_topic(self, name, type_name, publishers):
        try:
            msg_type = message_definitions.import_message_class(type_name)
        except ImportError as error:
            self._ignored.add(name)
            self.get_logger().warning(f'not recording {name}: cannot load its type '
                                      f'{type_name} ({error})')
            return
        offered = [qos_from_rclpy(p.qos_profile) for p in publishers]
        reliability, durability = subscription_policies(offered)
        type_hash = getattr(publishers[0], 'topic_type_hash', '')
        try:
            definition = message_definitions.full_text(type_name)
        except message_definitions.DefinitionNotFound as error:
            definition = ('unknown', '')
            self.get_logger().warning(f'{name}: no message definition for {type_name} '
                                      f'({error}); recording it without one')
        channel_id = self.bag.add_topic(name, type_name, offered, str(type_hash or ''),
                                        definition)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.config.queue_depth,
            reliability=(ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                         else ReliabilityPolicy.BEST_EFFORT),
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if durability == 'transient_local'
                        else DurabilityPolicy.VOLATILE))
        topic = RecordedTopic(name, type_name, msg_type, channel_id, None, reliability,
                              durability, {bytes(p.endpoint_gid) for p in publishers})
        topic.subscription = self.create_subscription(
            msg_type, name, not_dispatched, qos, raw=True, callback_group=self._drained)
        self.topics[name] = topic
        self.get_logger().info(f'recording {name} [{type_name}] from {len(publishers)} '
                               f'publisher(s), subscribed {reliability}/{durability}')

    def _check_publishers(self, topic):
        for publisher in self.get_publishers_info_by_topic(topic.name):
            gid = bytes(publisher.endpoint_gid)
            if gid in topic.publishers:
                continue
            topic.publishers.add(gid)
            offered = qos_from_rclpy(publisher.qos_profile)
            problems = []
            if publisher.topic_type != topic.type_name:
                problems.append(f'publishes {publisher.topic_type}, and the topic is recorded '
                                f'as {topic.type_name} (one type per topic, as in rosbag2)')
            if topic.reliability == 'reliable' and offered.reliability != 'reliable':
                problems.append(f'offers {offered.reliability}, the recorder subscribed '
                                'reliable')
            if topic.durability == 'transient_local' and offered.durability != 'transient_local':
                problems.append(f'offers {offered.durability}, the recorder subscribed '
                                'transient_local')
            if problems:
                self.get_logger().warning(
                    f'{topic.name}: a new publisher ({publisher.node_namespace.rstrip("/")}/'
                    f'{publisher.node_name}) {" and ".join(problems)}: its messages cannot be '
                    'recorded by this subscription; restart the recorder to include it')

    # --- taking messages ------------------------------------------------------------------
    def _take_queued(self, topic):
        """Write what is queued on a recorded topic's subscription, up to a batch."""
        write = self.bag.write
        channel_id = topic.channel_id
        written = 0
        try:
            for data, info in queued_messages(topic.subscription, topic.msg_type):
                log_time = info['received_timestamp'] or time.time_ns()
                sequence = info.get('publication_sequence_number') or 0
                publisher = info.get('publisher_gid')
                if sequence >= UNSUPPORTED_SEQUENCE:
                    sequence = 0
                elif topic.note_sequence(sequence, publisher['data'] if publisher else None):
                    self.get_logger().warning(
                        f'{topic.name}: messages were lost before they reached the recorder '
                        f'({topic.lost} so far, from gaps in the sequence numbers)',
                        throttle_duration_sec=LOSS_WARNING_THROTTLE)
                write(channel_id, log_time, info['source_timestamp'] or log_time, data,
                      sequence & 0xFFFFFFFF)
                written += 1
        finally:
            topic.messages += written
            self._written += written
            self._largest_take = max(self._largest_take, written)

    def close(self) -> None:
        """Shut the node's executor down now, not in its finaliser after the context."""
        self._executor.shutdown()

    def take(self) -> int:
        """Write what is queued on every recorded subscription; the number of messages."""
        before = self._written
        self._largest_take = 0
        for topic in list(self.topics.values()):
            self._take_queued(topic)
        return self._written - before

    # --- the loop -----------------------------------------------------------------------
    def run(self, stop: StopRequest) -> int:
        """Record until stop.signal is set, duration passes or writing fails; exit code."""
        config = self.config
        started = time.monotonic()
        deadline = started + config.duration if config.duration > 0 else math.inf
        next_discovery = started
        next_flush = started + config.flush_period
        next_take = started
        try:
            while stop.signal is None:
                now = time.monotonic()
                if now >= deadline:
                    self.get_logger().info(f'duration {config.duration:g} s reached')
                    break
                if now >= next_discovery:
                    self._guarded('discovering topics', self.discover)
                    next_discovery = now + config.discovery_period
                if now >= next_flush:
                    self.bag.flush()
                    self.bag.check_free_space()
                    next_flush = max(next_flush + config.flush_period, now)
                if now >= next_take:
                    self.take()
                    # A queue a quarter full after BATCH_PERIOD is taken again at once.
                    busy = self._largest_take >= BUSY_FILL * config.queue_depth
                    next_take = now if busy else now + BATCH_PERIOD
                wait = min(next_take, next_discovery, next_flush, deadline) - time.monotonic()
                serve_ready(self._executor, min(MAX_WAIT, max(0.0, wait)))
            if stop.signal is not None:
                self.get_logger().info(f'{signal.Signals(stop.signal).name}: finalising the bag')
            self._drain_all()
        except BagWriteError as error:
            self.failure = error
            self.get_logger().error(f'recording stopped: {error}')
        return self._finish()

    def _guarded(self, what, action):
        """Run a periodic chore; an error in it is logged, not fatal (it runs again soon)."""
        try:
            action()
        except BagWriteError:
            raise
        except Exception as error:  # e.g. a node leaving the graph mid-query
            self.get_logger().warning(f'{what} failed ({type(error).__name__}: {error}); '
                                      'trying again', throttle_duration_sec=10.0)

    def _drain_all(self):
        """After a stop request: write what the middleware has already received, then stop.

        Nothing is waited for: at 1 kHz there is never a quiet moment to wait for, and a
        stop is a stop. Each subscription's queue is emptied, then the subscription goes.
        """
        for topic in self.topics.values():
            before = None
            while topic.messages != before:  # a batch at a time, until none is left
                before = topic.messages
                self._take_queued(topic)
            self.destroy_subscription(topic.subscription)

    def _finish(self):
        """Finalise the bag and report; returns the exit code."""
        code = EXIT_OK if self.failure is None else EXIT_RECORDING_FAILED
        try:
            info = self.bag.close()
        except BagWriteError as error:
            info = self.bag.info()
            if self.failure is None:
                self.get_logger().error(f'finalising the bag failed: {error}')
            code = EXIT_RECORDING_FAILED
        lost = self.bag.lost_messages
        finalised = all(_is_finalised(path) for path in self.bag.file_paths)
        received = sum(t.messages for t in self.topics.values())
        summary = (f'bag {self.bag.directory}: {info.message_count} messages on '
                   f'{len(info.topics)} topics in {len(info.files)} file(s)')
        missing = ', '.join(f'{t.name} {t.lost}' for t in self.topics.values() if t.lost)
        if code == EXIT_OK and missing:
            self.get_logger().warning(f'{summary}; lost before they reached the recorder (gaps '
                                      f'in the sequence numbers): {missing}')
        elif code == EXIT_OK:
            self.get_logger().info(summary)
        else:
            if finalised:
                state = 'the files are finalised'
            elif not self.bag.directory.is_dir():
                state = 'the bag directory is gone, and what was recorded with it'
            else:
                state = (f'not finalised: run rotor-impact-bag-repair {self.bag.directory} '
                         'once there is space')
            self.get_logger().error(f'{summary}; {received} received, {lost} lost in the '
                                    f'failed write; {state}')
        return code


def _is_finalised(path):
    from rotor_impact_sim.bag.mcap_file import McapFile
    try:
        mcap_file = McapFile(path)
    except (OSError, ValueError):
        return False
    try:
        return mcap_file.finalised
    finally:
        mcap_file.close()


@entry_point('recorder', EXIT_STOPPED)
def main(args: Optional[List[str]] = None) -> int:
    """Run the recorder; returns the exit code (0 ok, 1 recording failed, 2 configuration)."""
    return run_own_loop(NODE_NAME, RecorderNode, RecorderStopRequest(), args,
                        [((ConfigurationError,), 'invalid configuration: ', EXIT_CONFIGURATION)],
                        summary=__doc__.splitlines()[0], declarations=parameter_declarations)


if __name__ == '__main__':
    sys.exit(main())
