"""What the twin's traffic costs in rclpy and Fast DDS alone: the floor under the twin's CPU.

    python -m rotor_impact_sim.bench.middleware_floor publisher SECONDS
    python -m rotor_impact_sim.bench.middleware_floor drain SECONDS TOPIC_COUNT
    python -m rotor_impact_sim.bench.middleware_floor react SECONDS TOPIC_COUNT

The publisher does what the simulator's tick thread cannot avoid: it wakes at each absolute
1-ms deadline and publishes the four states, pre-encoded, on the simulator's topics with its
QoS. A subscriber takes what arrives on the first TOPIC_COUNT of those topics and does nothing
with it, the cheapest way rclpy can: `drain` takes it in rounds every DRAIN_PERIOD s, as the
recorder does; `react` runs a callback for each message as it arrives, on the EventsExecutor,
as the controller must. The publisher, a draining subscriber of four topics (the recorder's
share) and a reacting one of two (the controller's) cost together what the middleware costs
for the twin's traffic before any of the twin's own work: `rotor-impact-bench twin` measures
it after the twin and prints the ratio. Each role runs with the real-time priority of the node
whose share it is (--realtime-priority, as core.scheduling applies it; 0 = ordinary), so that
a busy machine does not make the floor look cheaper by delaying it into bursts.
"""

import argparse
import sys
import time

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future
from rotor_impact_sim.core import scheduling
from rotor_impact_sim.interface import ros_conversions as conv
from rotor_impact_sim.interface.codec import OneJointState
from rotor_impact_sim.interface.topics import STATE_TOPICS
from sensor_msgs.msg import JointState

TICK_PERIOD = 1e-3  # s, the twin's publish period at 1 kHz
DRAIN_PERIOD = 0.05  # s between a subscriber's rounds of taking what arrived
STATE_DEPTH = 10  # the simulator's state history depth
QUEUE_DEPTH = 1000  # a subscriber's history depth: the recorder's default, so nothing is lost


def publish(node: Node, seconds: float) -> None:
    """Publish the four states every TICK_PERIOD for `seconds`, as the simulator's tick does."""
    publishers = [(node.create_publisher(JointState, topic, conv.reliable_qos(STATE_DEPTH)),
                   OneJointState(joint)) for joint, topic in STATE_TOPICS.items()]
    start = time.monotonic()
    ticks = int(seconds / TICK_PERIOD)
    for tick in range(1, ticks + 1):
        delay = start + tick * TICK_PERIOD - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        stamp = tick * 1_000_000
        for publisher, codec in publishers:
            publisher.publish(codec.encode(stamp, 0.0, 0.0, 0.0))


def subscribe(node: Node, seconds: float, topic_count: int, react: bool) -> int:
    """Take every message on the first topic_count state topics for `seconds`; the count."""
    taken = 0

    def on_message(_):
        nonlocal taken
        taken += 1

    topics = list(STATE_TOPICS.values())[:topic_count]
    subscriptions = [node.create_subscription(JointState, topic, on_message,
                                              conv.reliable_qos(QUEUE_DEPTH), raw=True)
                     for topic in topics]
    end = time.monotonic() + seconds
    if react:
        executor = EventsExecutor()
        executor.add_node(node)
        while time.monotonic() < end:
            executor.spin_until_future_complete(Future(), timeout_sec=end - time.monotonic())
        return taken
    while time.monotonic() < end:
        time.sleep(DRAIN_PERIOD)
        for subscription in subscriptions:
            while subscription.handle.take_message(subscription.msg_type, True) is not None:
                taken += 1
    return taken


def main(argv: list = None) -> int:
    """Run one role of the floor measurement; see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('role', choices=('publisher', 'drain', 'react'))
    parser.add_argument('seconds', type=float, help='how long to run [s]')
    parser.add_argument('topic_count', type=int, nargs='?', default=len(STATE_TOPICS),
                        choices=range(1, len(STATE_TOPICS) + 1),
                        help='subscribers: how many of the state topics to take')
    parser.add_argument('--realtime-priority', type=int, default=0,
                        help='SCHED_FIFO priority where permitted (0: ordinary scheduling)')
    args = parser.parse_args(argv)
    rclpy.init()
    node = Node(f'middleware_floor_{args.role}')  # no executor: discovery runs in DDS threads
    scheduling.apply(scheduling.SchedulingRequest(args.realtime_priority))
    try:
        if args.role == 'publisher':
            publish(node, args.seconds)
        else:
            taken = subscribe(node, args.seconds, args.topic_count, react=args.role == 'react')
            print(f'taken {taken}', flush=True)
    except KeyboardInterrupt:  # the benchmark stops a subscriber with SIGINT
        pass
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
