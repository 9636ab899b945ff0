"""The benchmark parts that need the real node and DDS (see benchmark.py for the overview).

The simulator runs as its own process (`python -m rotor_impact_sim.nodes.simulator`, DDS kept
on this machine: see processes.py); this process is the other side: a subscriber, or a reader
of the node's diagnostics.
"""

import os
import signal
import time

import numpy as np

from rotor_impact_sim.core.processes import start_node, stop_node


def _start_simulator(parameters):
    return start_node('rotor_impact_sim.nodes.simulator', parameters)


def _stop(process):
    stop_node(process, signal.SIGTERM)


def _diagnostic_values(message):
    values = {}
    for status in message.status:
        for item in status.values:
            values[item.key] = item.value
    return values


def _spin_until(node, executor, predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not predicate():
        executor.spin_once(timeout_sec=0.05)
    return predicate()


def timed_simulator_run(parameters: dict, simulated: float) -> float:
    """Run the simulator node alone for `simulated` s; return simulated / wall seconds.

    The wall time is read from the node's own log: from its 'running' line to its 'duration
    reached' line. RuntimeError if the run could not be timed.
    """
    import re

    process = _start_simulator(dict(parameters, duration=simulated))
    try:
        _, log = process.communicate(timeout=600)
    finally:
        _stop(process)
    stamps = {}
    for line in log.splitlines():
        found = re.search(r'\[(\d+\.\d+)\].*?: (running|duration reached)', line)
        if found:
            stamps[found.group(2)] = float(found.group(1))
    if len(stamps) != 2 or process.returncode != 0:
        raise RuntimeError(f'could not time the run (exit {process.returncode}):\n'
                           f'{log[-2000:]}')
    return simulated / (stamps['duration reached'] - stamps['running'])


def bench_node_capacity(simulated: float = 600.0) -> bool:
    """Part (b): the node's integration capacity, real_time_factor 0 and nothing published.

    Measured from the node's own log: the wall time between its 'running' line and its
    'duration reached' line, for `simulated` seconds of the default case.
    """
    from rotor_impact_sim.core import ModelParameters, Simulation
    from rotor_impact_sim.core.realtime import UNPUBLISHED_CHUNK

    try:
        node_capacity = timed_simulator_run({'real_time_factor': 0.0, 'publish_rate': 0.0},
                                            simulated)
    except RuntimeError as error:
        print(f'capacity (node): {error}')
        return False
    sim = Simulation(ModelParameters())
    sim.advance(UNPUBLISHED_CHUNK)
    chunks = int(round(60.0 / UNPUBLISHED_CHUNK))
    start = time.perf_counter()
    for i in range(2, chunks + 2):
        sim.advance(i * UNPUBLISHED_CHUNK)
    in_process = 60.0 / (time.perf_counter() - start)
    print(f'capacity (node, real_time_factor 0, publish_rate 0, default case, {simulated:g} s): '
          f'x{node_capacity:.0f} real time; the same chunks ({UNPUBLISHED_CHUNK * 1e3:g} ms) '
          f'in-process: x{in_process:.0f}; node / in-process {node_capacity / in_process:.2f}')
    return True


def bench_realtime(duration: float = 60.0, rate: float = 1000.0) -> bool:
    """Part (c): drift and subscriber-side jitter at real_time_factor 1, 1 kHz, for duration."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    process = _start_simulator({'real_time_factor': 1.0, 'publish_rate': rate})
    rclpy.init()
    node = rclpy.create_node('realtime_probe')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stamps, received, callback_times = [], [], []

    def on_state(message, info):
        callback_times.append(time.monotonic())
        stamps.append(message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec)
        received.append(1e-9 * info['received_timestamp'])

    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(JointState, 'casing/state', on_state, qos)
    try:
        if not _spin_until(node, executor, lambda: len(stamps) > 0, 120):
            print('realtime: no states received within 120 s')
            return False
        first = len(stamps)
        end = time.monotonic() + duration
        while time.monotonic() < end and process.poll() is None:
            executor.spin_once(timeout_sec=0.01)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
        _stop(process)
    stamp = np.array(stamps[first:])
    arrival = np.array(received[first:])
    callback = np.array(callback_times[first:])
    period = 1.0 / rate
    drift = (stamp[-1] - stamp[0]) / (arrival[-1] - arrival[0]) - 1.0
    jitter = np.abs(np.diff(arrival) - period)
    callback_jitter = np.abs(np.diff(callback) - period)
    gaps = np.count_nonzero(np.diff(stamp) > 1.5 * period)
    print(f'realtime: real_time_factor 1, {rate:g} Hz, {duration:g} s watched from another '
          f'process: {stamp.size} states')
    print(f'  drift of simulated against wall time: {drift * 100:+.4f} % (target within 0.1 %)')
    p50, p99 = np.percentile(jitter, [50, 99]) * 1e3
    print(f'  publish-interval jitter at the subscriber (DDS receive time): p50 {p50:.3f} ms, '
          f'p99 {p99:.3f} ms, max {jitter.max() * 1e3:.2f} ms (target p99 <= 1 ms)')
    print(f'  the same at the Python callback: p99 {np.percentile(callback_jitter, 99) * 1e3:.3f}'
          f' ms; states skipped (gaps in stamps): {gaps}')
    load = os.getloadavg()[0]
    print(f'  load average during the run: {load:.2f} on {os.cpu_count()} cores')
    return True


def _simulator_threads(pid, before, after, wall):
    """[(part, share of one core)] of the simulator's threads between two readings."""
    python = sorted((int(tid) for tid, (name, _) in after.items()
                     if name.startswith('python') and int(tid) != pid))
    parts = dict(zip(python[-2:], ('runner', 'views')))
    shares = {}
    for tid, (name, seconds) in after.items():
        part = ('main' if int(tid) == pid else parts.get(int(tid))
                or ('middleware' if name.startswith('dds') else 'other'))
        spent = seconds - before.get(tid, (name, 0.0))[1]
        shares[part] = shares.get(part, 0.0) + spent / wall
    return [(part, shares[part]) for part in ('runner', 'views', 'main', 'middleware', 'other')
            if part in shares]


def bench_scene(duration: float = 30.0, rate: float = 1000.0,
                scene_rate: float = 30.0) -> bool:
    """Measure what scene/markers and casing/p2p cost the simulator at real time, `rate` Hz.

    Two runs of the simulator node for `duration` s each, one at scene_rate and one with the
    scene off (scene_rate 0), watched by a subscriber in this process to scene/markers and
    casing/p2p (raw: nothing decoded here); the simulator's CPU is read from /proc over the
    steady part of each run, in all and per thread: the main thread (the executor), the
    runner's and the views' (the node's two Python threads, in the order it starts them) and
    the middleware's (named dds.* by Fast DDS). The views thread's share is the cost of the
    views themselves, less disturbed by other work than the difference of the two runs.
    Beside them, in this process, the cost of building and encoding one scene and of one
    tick's feed of the sliding p2p, as shares of one core at those rates.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64
    from visualization_msgs.msg import MarkerArray

    from rotor_impact_sim.interface import ros_conversions as conv
    from rotor_impact_sim.interface import topics
    from rotor_impact_sim.interface.codec import encode_marker_array
    from rotor_impact_sim.control.signals import SlidingPeakToPeak
    from rotor_impact_sim.core import ModelParameters, Simulation
    from rotor_impact_sim.bench.process_usage import cpu_seconds, thread_cpu_seconds
    from rotor_impact_sim.live.scene import build_scene

    shares = {}
    rclpy.init()
    node = rclpy.create_node('scene_probe')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    received = {'scenes': 0, 'p2p': 0}

    def count(key):
        return lambda message: received.__setitem__(key, received[key] + 1)

    node.create_subscription(MarkerArray, topics.SCENE_MARKERS, count('scenes'),
                             conv.latched_qos(), raw=True)
    node.create_subscription(Float64, topics.CASING_P2P, count('p2p'), 10, raw=True)
    try:
        for label, value in (('scene on', scene_rate), ('scene off', 0.0)):
            process = _start_simulator({'real_time_factor': 1.0, 'publish_rate': rate,
                                        'scene_rate': value})
            try:
                if not _spin_until(node, executor, lambda: received['p2p'] > 0, 120):
                    print(f'scene: no casing/p2p within 120 s ({label})')
                    return False
                before = dict(received)
                start_wall, start_cpu = time.monotonic(), cpu_seconds(process.pid)
                start_threads = thread_cpu_seconds(process.pid)
                end = start_wall + duration
                while time.monotonic() < end and process.poll() is None:
                    executor.spin_once(timeout_sec=0.05)
                wall = time.monotonic() - start_wall
                shares[label] = (cpu_seconds(process.pid) - start_cpu) / wall
                threads = _simulator_threads(process.pid, start_threads,
                                             thread_cpu_seconds(process.pid), wall)
                counts = {key: (received[key] - before[key]) / wall for key in received}
                print(f'scene: simulator at {rate:g} Hz, scene_rate {value:g}: CPU '
                      f'{shares[label] * 100:.1f} % of one core over {wall:.0f} s ('
                      + ', '.join(f'{name} {share * 100:.1f}' for name, share in threads)
                      + f'); received {counts["scenes"]:.1f} scenes/s, {counts["p2p"]:.1f} '
                      'p2p/s')
            finally:
                _stop(process)
            received.update(scenes=0, p2p=0)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    difference = shares['scene on'] - shares['scene off']
    print(f'  the scene costs the simulator {difference * 100:+.1f} points of one core '
          f'(load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)')
    sim = Simulation(ModelParameters())
    sim.advance_to(0.5)
    row = sim.tick_sample().tolist()
    repeats = 2000
    start = time.perf_counter()
    for _ in range(repeats):
        encode_marker_array(build_scene(row, 0.006, 0.006, 'base'))
    per_scene = (time.perf_counter() - start) / repeats
    window = SlidingPeakToPeak(1.0)
    samples = (1e-3 * np.sin(0.1 * np.arange(20 * repeats))).tolist()
    start = time.perf_counter()
    for k, value in enumerate(samples):
        window.add(k * 1e-3, value)
    per_tick = (time.perf_counter() - start) / len(samples)
    print(f'  in-process: one scene built and encoded in {per_scene * 1e6:.0f} us = '
          f'{per_scene * scene_rate * 100:.2f} % of one core at {scene_rate:g} Hz; the p2p '
          f'feed {per_tick * 1e6:.2f} us per tick = {per_tick * rate * 100:.2f} % at '
          f'{rate:g} Hz')
    return True
