r"""Deterministic test traffic: publish known messages, log exactly what was sent.

    python -m rotor_impact_sim.bench.traffic --topic /a:JointState --topic /b:String \\
        --rate 1000 --count 2000 --log sent.bin

The recorder's tests and benchmark run this in a process of its own, so the recorder is
measured against real DDS traffic from another process. Each tick publishes one message on
every topic (like the simulator, which publishes all its states at each tick). --log writes
each published message serialized (rclpy's serialize_message), so a test can
compare a bag with what was sent message for message. JointState header stamps are set to the
wall-clock time of publication (CLOCK_REALTIME, ns), which the SIGKILL test uses.

--variety makes every message different (varying array lengths, empty fields, long and
non-ASCII strings, extreme floats) to exercise CDR alignment in readers; without it the
messages look like the simulator's (one joint, three values).

The module is importable without ROS (read_log()); rclpy is only imported to publish.
"""

import argparse
import json
import os
import random
import signal
import struct
import sys
import time
from typing import Any, BinaryIO, Sequence

TYPES = {
    'JointState': ('sensor_msgs.msg', 'JointState', 'sensor_msgs/msg/JointState'),
    'String': ('std_msgs.msg', 'String', 'std_msgs/msg/String'),
    'Float64MultiArray': ('std_msgs.msg', 'Float64MultiArray', 'std_msgs/msg/Float64MultiArray'),
}
_LOG_RECORD = struct.Struct('<HI')  # topic index, data length
_LOG_MAGIC = b'TRAFFIC1\n'
_STAMP = struct.Struct('<iI')  # JointState header.stamp right after the CDR header


def parse_topic(text: str) -> tuple[str, str]:
    """'/name:Type' -> ('/name', 'Type'); the type defaults to JointState."""
    name, _, type_key = text.partition(':')
    type_key = type_key or 'JointState'
    if type_key not in TYPES:
        raise argparse.ArgumentTypeError(f'unknown type {type_key!r}; known: {", ".join(TYPES)}')
    if not name.startswith('/'):
        raise argparse.ArgumentTypeError(f'topic {name!r} must be absolute')
    return name, type_key


def read_log(path: str | os.PathLike[str]
             ) -> tuple[dict[str, str], dict[str, list[bytes]]]:
    """({topic: type name}, {topic: [bytes, ...]}) of a log written with --log."""
    with open(path, 'rb') as stream:
        if stream.readline() != _LOG_MAGIC:
            raise ValueError(f'{path}: not a traffic log')
        header = json.loads(stream.readline())
        topics = [t for t, _ in header['topics']]
        sent: dict[str, list[bytes]] = {t: [] for t in topics}
        while True:
            prefix = stream.read(_LOG_RECORD.size)
            if len(prefix) < _LOG_RECORD.size:
                break
            index, length = _LOG_RECORD.unpack(prefix)
            sent[topics[index]].append(stream.read(length))
    return {t: TYPES[k][2] for t, k in header['topics']}, sent


def _message(cls: type, type_key: str, topic_index: int, k: int, variety: bool,
             size: int | None = None) -> Any:
    rng = random.Random(topic_index * 1_000_003 + k)
    message = cls()
    if type_key == 'JointState':
        if not variety:
            message.name = [f'joint_{topic_index}']
            message.position = [rng.uniform(-1e-3, 1e-3)]
            message.velocity = [rng.uniform(-1.0, 1.0)]
            message.effort = [rng.uniform(-100.0, 100.0)]
            return message
        joints = k % 4
        message.header.frame_id = 'frame' * (k % 3)
        message.name = [f'j{topic_index}_{i}' + 'x' * ((i + k) % 5) for i in range(joints)]
        special = [0.0, -0.0, 1e-308, -1.7976931348623157e308, 5e-324, 1.0 / 3.0]
        values = [special[(k + i) % len(special)] if (k + i) % 7 == 0
                  else rng.uniform(-1e3, 1e3) for i in range(joints)]
        message.position = values
        message.velocity = [] if k % 5 == 1 else [rng.gauss(0.0, 1.0) for _ in range(joints)]
        message.effort = [] if k % 5 == 0 else [rng.uniform(-1.0, 1.0) for _ in range(joints)]
    elif type_key == 'String':
        alphabet = 'abcXYZ019 éü✓ß\t'
        if size is not None:
            message.data = ''.join(rng.choice('abcdefgh') for _ in range(size))
            return message
        length = 0 if k % 11 == 0 else rng.randrange(1, 300 if variety else 20)
        message.data = ''.join(rng.choice(alphabet) for _ in range(length))
    else:
        from std_msgs.msg import MultiArrayDimension
        count = k % 9 if variety else 2
        message.layout.dim = [MultiArrayDimension(label='d' * (k % 4), size=count,
                                                  stride=count)]
        message.layout.data_offset = k % 3
        message.data = [rng.uniform(-1.0, 1.0) for _ in range(count)]
    return message


def main(argv: Sequence[str] | None = None) -> int:
    """Publish the traffic; prints one JSON line with what was published."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--topic', action='append', type=parse_topic, required=True,
                        help='/name[:Type] (JointState, String, Float64MultiArray); repeatable')
    parser.add_argument('--rate', type=float, default=1000.0,
                        help='ticks per second (one message per topic each); 0 = flat out')
    parser.add_argument('--count', type=int, default=1000, help='ticks to publish')
    parser.add_argument('--reliability', choices=('reliable', 'best_effort'),
                        default='reliable')
    parser.add_argument('--durability', choices=('volatile', 'transient_local'),
                        default='volatile')
    parser.add_argument('--depth', type=int, default=10, help='publisher history depth')
    parser.add_argument('--variety', action='store_true', help='every message different')
    parser.add_argument('--size', type=int, default=None,
                        help='String messages of this many characters (ASCII)')
    parser.add_argument('--log', help='write every published message to this file')
    parser.add_argument('--raw', action='store_true',
                        help='publish pre-serialized bytes (cheaper; for the benchmark)')
    parser.add_argument('--wait-subscribers', type=int, default=1,
                        help='wait until every topic has this many subscriptions')
    parser.add_argument('--wait-for', action='append', metavar='TOPIC',
                        help='only these topics need the subscriptions (repeatable)')
    parser.add_argument('--wait-timeout', type=float, default=30.0)
    parser.add_argument('--settle', type=float, default=0.3,
                        help='s to wait after matching before publishing')
    parser.add_argument('--node-name', default=None)
    options = parser.parse_args(argv)

    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions

    stop: list[int] = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda number, frame: stop.append(number))
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(options.node_name or f'traffic_{os.getpid()}')
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=options.depth,
        reliability=(ReliabilityPolicy.RELIABLE if options.reliability == 'reliable'
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if options.durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))
    classes: dict[str, type] = {}
    publishers = []
    for name, type_key in options.topic:
        module, class_name, _ = TYPES[type_key]
        cls = getattr(__import__(module, fromlist=[class_name]), class_name)
        classes[name] = cls
        publishers.append((name, type_key, node.create_publisher(cls, name, qos)))

    # Messages are built before publishing starts (building them costs more than publishing).
    # Message objects are published the normal way, so the bytes on the wire are what any
    # node sends; the log holds serialize_message() of each, which deserializes to the same
    # message (its buffer can carry a few bytes of slack beyond the CDR data, the wire does
    # not). --raw publishes pre-serialized bytes instead: cheaper, for the benchmark.
    messages: dict[str, list[Any]] = {}
    for index, (name, type_key, _) in enumerate(publishers):
        count = options.count if options.variety else 1  # else one message, re-sent
        messages[name] = [_message(classes[name], type_key, index, k, options.variety,
                                   options.size)
                          for k in range(count)]
    serialized: dict[str, list[bytes]] = {}
    if options.raw:
        serialized = {name: [serialize_message(m) for m in items]
                      for name, items in messages.items()}

    watched = [p for name, _, p in publishers
               if not options.wait_for or name in options.wait_for]

    def matched() -> int:
        return min((p.get_subscription_count() for p in watched), default=0)
    deadline = time.monotonic() + options.wait_timeout
    while matched() < options.wait_subscribers and time.monotonic() < deadline and not stop:
        time.sleep(0.02)
    time.sleep(options.settle)

    log: BinaryIO | None = None
    if options.log:
        log = open(options.log, 'wb')
        log.write(_LOG_MAGIC + json.dumps({'topics': [[n, k] for n, k, _ in publishers]})
                  .encode() + b'\n')
    published = {name: 0 for name, _, _ in publishers}
    print(json.dumps({'started': True, 'matched': matched()}), flush=True)
    start_wall = time.time_ns()
    start = time.perf_counter()
    period = 1.0 / options.rate if options.rate > 0 else 0.0
    pack_stamp = _STAMP.pack_into
    tick = 0
    while tick < options.count and not stop:
        if period:
            delay = start + tick * period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        for index, (name, type_key, publisher) in enumerate(publishers):
            items = messages[name]
            position = tick % len(items)
            sec, nanosec = divmod(time.time_ns(), 1_000_000_000)
            if options.raw:
                data = serialized[name][position]
                if type_key == 'JointState':
                    stamped = bytearray(data)
                    pack_stamp(stamped, 4, sec, nanosec)
                    data = bytes(stamped)
                publisher.publish(data)
            else:
                message = items[position]
                if type_key == 'JointState':
                    message.header.stamp.sec = sec
                    message.header.stamp.nanosec = nanosec
                publisher.publish(message)
                if log is not None:
                    data = serialize_message(message)
            published[name] += 1
            if log is not None:
                log.write(_LOG_RECORD.pack(index, len(data)) + data)
        tick += 1
    elapsed = time.perf_counter() - start
    end_wall = time.time_ns()
    if log is not None:
        log.close()
    acked = True
    if options.reliability == 'reliable' and not stop:
        from rclpy.duration import Duration
        for _, _, publisher in publishers:
            acked = publisher.wait_for_all_acked(Duration(seconds=10.0)) and acked
    print(json.dumps({'published': published, 'matched': matched(), 'acked': acked,
                      'start_wall_ns': start_wall, 'end_wall_ns': end_wall,
                      'elapsed': elapsed,
                      'rate': sum(published.values()) / elapsed if elapsed > 0 else 0.0,
                      'stopped_by_signal': bool(stop)}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
