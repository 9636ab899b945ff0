"""The `replay` executable: play a bag to its topics on machines without rosbag2.

    replay BAG [--rate R] [--clock [HZ]] [--loop] [--topics NAME ...] [--include RE ...]
           [--exclude RE ...] [--wait-for-subscribers [N]] [--ros-args ...]

BAG is a bag directory (metadata.yaml and .mcap files, as the recorder or `ros2 bag record`
writes them) or a single .mcap file, finalised or not (an unfinished file plays up to its last
complete chunk). Messages are published as the recorded CDR bytes (no decoding), in log-time
order, with the original spacing divided by --rate. Each topic's publisher uses the QoS the
recorded publishers offered (reliable / transient_local only if all of them offered it; the
deepest keep-last depth, at least DEFAULT_DEPTH).

--clock publishes rosgraph_msgs/Clock on /clock at HZ (default 40, as `ros2 bag play --clock`)
for nodes run with use_sim_time, in the time base of the replayed stamps: the stamp of the
latest replayed JointState (a twin's bag: its simulated time), so that a node sees the clock
and the states agree; a bag without JointState topics gets the bag time of the replay position,
as from `ros2 bag play`. A /clock topic in the bag is then not replayed. --loop starts again
at the end until stopped. --wait-for-subscribers holds the start until every replayed topic
has N subscribers (default 1; up to --wait-timeout), so nothing is lost to discovery. Ctrl-C /
SIGTERM stop it (exit code 0); exit code 2: the bag cannot be read or a requested topic is not
in it or has a type that cannot be loaded.
"""

import argparse
import math
import re
import sys
import time

from rotor_impact_sim.bag.message_definitions import import_message_class
from rotor_impact_sim.bag.qos import publisher_policies
from rotor_impact_sim.bag.reader import BagReader
from rotor_impact_sim.core.command_line import (entry_point, EXIT_STOPPED, EXIT_USAGE,
                                                without_ros_arguments)
from rotor_impact_sim.interface import topics
from rotor_impact_sim.interface.codec import CdrError, header_stamp
from rotor_impact_sim.nodes.node_help import interface_text

NODE_NAME = topics.REPLAY_NODE
DEFAULT_CLOCK_RATE = 40.0  # Hz, ros2 bag play's default
DEFAULT_DEPTH = 100  # keep-last depth at least; recorded offers often report depth 0
STAMPED_TYPE = 'sensor_msgs/msg/JointState'  # the states, whose stamps the clock follows
MAX_SLEEP = 0.05  # s; sleeps are cut so signals and /clock ticks are served
ACK_TIMEOUT = 5.0  # s to wait at the end for reliable subscribers to have everything

EXIT_OK = 0


def parse_arguments(argv):
    """Parse the command line without its ROS arguments; exits 2 on bad usage."""
    parser = argparse.ArgumentParser(
        prog='replay', description=__doc__.splitlines()[0],
        epilog=interface_text(NODE_NAME), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed factor (2 = twice as fast; default 1)')
    parser.add_argument('--clock', nargs='?', type=float, const=DEFAULT_CLOCK_RATE,
                        default=None, metavar='HZ',
                        help=f'publish /clock at HZ (default {DEFAULT_CLOCK_RATE:g} Hz)')
    parser.add_argument('--loop', action='store_true', help='start again at the end')
    parser.add_argument('--topics', nargs='+', default=None, metavar='NAME',
                        help='replay only these topics')
    parser.add_argument('--include', action='append', default=[], metavar='RE',
                        help='replay only topics matching one of these regular expressions')
    parser.add_argument('--exclude', action='append', default=[], metavar='RE',
                        help='never replay topics matching these regular expressions')
    parser.add_argument('--wait-for-subscribers', nargs='?', type=int, const=1, default=0,
                        metavar='N', help='start once every topic has N subscribers')
    parser.add_argument('--wait-timeout', type=float, default=30.0,
                        help='s to wait for subscribers before starting anyway')
    options = parser.parse_args(argv)
    if not (math.isfinite(options.rate) and options.rate > 0):
        parser.error(f'--rate must be > 0, got {options.rate}')
    if options.clock is not None and not (math.isfinite(options.clock) and options.clock > 0):
        parser.error(f'--clock must be > 0 Hz, got {options.clock}')
    if options.wait_for_subscribers < 0:
        parser.error(f'--wait-for-subscribers must be >= 0, got {options.wait_for_subscribers}')
    # NaN would never time out, and a negative time says nothing a 0 does not.
    if not (math.isfinite(options.wait_timeout) and options.wait_timeout >= 0):
        parser.error(f'--wait-timeout must be >= 0 s, got {options.wait_timeout}')
    try:
        options.include = [re.compile(p) for p in options.include]
        options.exclude = [re.compile(p) for p in options.exclude]
    except re.error as error:
        parser.error(f'invalid regular expression: {error}')
    return options


def select_topics(available, options):
    """Return the recorded topics to replay; ValueError naming a requested one not there."""
    if options.topics:
        missing = [t for t in options.topics if t not in available]
        if missing:
            raise ValueError(f'not in the bag: {", ".join(missing)} (it has: '
                             f'{", ".join(sorted(available))})')
        names = list(options.topics)
    else:
        names = sorted(available)
    if options.include:
        names = [n for n in names if any(p.search(n) for p in options.include)]
    names = [n for n in names if not any(p.search(n) for p in options.exclude)]
    if options.clock is not None:
        names = [n for n in names if n != topics.CLOCK]
    return names


def check_requested_types(available, names, options):
    """Raise ValueError naming a topic asked for by --topics whose type cannot be loaded.

    Of the whole bag, replay plays what it can and warns about the rest; a topic asked for
    by name that cannot be played is bad input, as one that is not in the bag.
    """
    for name in names:
        if name in (options.topics or ()):
            type_name = available[name].type_name
            try:
                import_message_class(type_name)
            except ImportError as error:
                raise ValueError(f'cannot replay {name}: its type {type_name!r} cannot be '
                                 f'loaded ({error})') from None


class Player:
    """Publishes a bag's messages with their timing; see the module docstring."""

    def __init__(self, node, bag, names, options, stop):
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        self.node = node
        self.bag = bag
        self.options = options
        self.stop = stop
        self.publishers = {}
        for name in names:
            info = bag.topics[name]
            try:
                cls = import_message_class(info.type_name)
            except ImportError as error:
                node.get_logger().warning(f'not replaying {name}: cannot load its type '
                                          f'{info.type_name!r} ({error})')
                continue
            reliability, durability, depth = publisher_policies(info.offered_qos_profiles)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=max(depth, DEFAULT_DEPTH),
                reliability=(ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                             else ReliabilityPolicy.BEST_EFFORT),
                durability=(DurabilityPolicy.TRANSIENT_LOCAL
                            if durability == 'transient_local' else DurabilityPolicy.VOLATILE))
            self.publishers[name] = node.create_publisher(cls, name, qos)
        self.clock_publisher = None
        if options.clock is not None:
            from rosgraph_msgs.msg import Clock
            self.clock_publisher = node.create_publisher(Clock, topics.CLOCK, 10)
            self._clock_message = Clock()
        self.published = 0
        # Topics whose stamps give the clock (see the module docstring), and the latest stamp.
        self._stamped = {name for name in self.publishers
                         if bag.topics[name].type_name == STAMPED_TYPE}
        self._latest_stamp = None

    def wait_for_subscribers(self):
        count = self.options.wait_for_subscribers
        if not count:
            return
        deadline = time.monotonic() + self.options.wait_timeout
        while self.stop.signal is None:
            waiting = [n for n, p in self.publishers.items() if p.get_subscription_count() < count]
            if not waiting:
                time.sleep(0.2)  # let the new subscriptions finish matching
                return
            if time.monotonic() > deadline:
                self.node.get_logger().warning(
                    f'starting without subscribers on {", ".join(waiting)} after '
                    f'{self.options.wait_timeout:g} s')
                return
            time.sleep(0.02)

    def _publish_clock(self, bag_time):
        if self._stamped:
            if self._latest_stamp is None:
                return  # no state replayed yet: no time to tell
            bag_time = self._latest_stamp
        stamp = self._clock_message.clock
        stamp.sec, stamp.nanosec = divmod(int(bag_time), 1_000_000_000)
        self.clock_publisher.publish(self._clock_message)

    def play_once(self):
        """Play the bag once from its start; returns False if stopped by a signal."""
        start_time = self.bag.start_time
        end_time = self.bag.end_time
        if start_time is None:
            return True
        rate = self.options.rate
        clock_period = 1.0 / self.options.clock if self.clock_publisher is not None else None
        wall_start = time.perf_counter()
        next_clock = wall_start

        def bag_time_now(now):
            return min(end_time, start_time + (now - wall_start) * rate * 1e9)
        for message in self.bag.messages(list(self.publishers)):
            due = wall_start + (message.log_time - start_time) * 1e-9 / rate
            while True:
                if self.stop.signal is not None:
                    return False
                now = time.perf_counter()
                if clock_period is not None and now >= next_clock:
                    self._publish_clock(bag_time_now(now))
                    next_clock = max(next_clock + clock_period, now)
                if now >= due:
                    break
                wake = due if clock_period is None else min(due, next_clock)
                time.sleep(min(MAX_SLEEP, max(0.0, wake - now)))
            self.publishers[message.topic].publish(message.data)
            self.published += 1
            if message.topic in self._stamped:
                try:
                    self._latest_stamp = header_stamp(message.data)
                except CdrError:
                    pass  # a damaged state gives no time; the clock keeps the last one
        if clock_period is not None:
            self._publish_clock(end_time)
        return True

    def finish(self):
        """Give reliable subscribers time to receive the last messages."""
        from rclpy.duration import Duration
        publishers = list(self.publishers.values())
        if self.clock_publisher is not None:
            publishers.append(self.clock_publisher)  # the last /clock is the end of the bag
        for publisher in publishers:
            publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT))


@entry_point('replay', EXIT_STOPPED)
def main(argv=None):
    """Replay a bag; returns the exit code."""
    argv = sys.argv if argv is None else argv
    options = parse_arguments(without_ros_arguments(argv)[1:])
    try:
        bag = BagReader(options.bag)
    except (OSError, ValueError) as error:
        print(f'replay: cannot read {options.bag}: {error}', file=sys.stderr)
        return EXIT_USAGE
    try:
        names = select_topics(bag.topics, options)
        check_requested_types(bag.topics, names, options)
    except ValueError as error:
        print(f'replay: {error}', file=sys.stderr)
        bag.close()
        return EXIT_USAGE
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rotor_impact_sim.nodes.ros_start import (ignore_stop_signals, init_ros, RosArgumentError,
                                                  StopRequest)
    stop = StopRequest()
    stop.install()
    try:
        init_ros(argv, signal_handler_options=SignalHandlerOptions.NO)
    except RosArgumentError as error:
        print(f'replay: {error}', file=sys.stderr)
        bag.close()
        return EXIT_USAGE
    node = rclpy.create_node(NODE_NAME)
    try:
        reported = list(bag.problems)
        for problem in reported:
            node.get_logger().warning(problem)
        player = Player(node, bag, names, options, stop)
        node.get_logger().info(
            f'replaying {len(player.publishers)} topics from {bag.path} '
            f'({bag.message_count} messages, rate {options.rate:g}'
            + (f', /clock at {options.clock:g} Hz' if options.clock is not None else '')
            + (', looping' if options.loop else '') + ')')
        if not player.publishers or bag.message_count == 0:
            node.get_logger().warning('nothing to replay')
            return EXIT_OK
        player.wait_for_subscribers()
        started = time.monotonic()
        while player.play_once() and stop.signal is None:
            if player.published == 0:  # --loop would go round at full speed for ever
                node.get_logger().warning('nothing to replay: the selected topics have no '
                                          'messages')
                break
            if not options.loop:
                break
        if stop.signal is None:
            player.finish()
        for problem in bag.problems[len(reported):]:
            node.get_logger().warning(problem)
        node.get_logger().info(f'replayed {player.published} messages in '
                               f'{time.monotonic() - started:.2f} s')
        return EXIT_OK
    finally:
        bag.close()
        node.destroy_node()
        rclpy.try_shutdown()
        ignore_stop_signals()


if __name__ == '__main__':
    sys.exit(main())
