"""Recorder benchmark (not a test): steady twin-like load and bursts, loss and CPU.

    python -m rotor_impact_sim.bench.bag                   # 5 topics x 1 kHz for 60 s
    python -m rotor_impact_sim.bench.bag --duration 10 --bursts 10000 20000 40000 0

Steady phase: the recorder (`python -m rotor_impact_sim.nodes.recorder`, default settings but
the topic list) records --topics JointState topics published at --rate Hz each by a separate
publisher process (rotor_impact_sim.bench.traffic) with the simulator's QoS (reliable, keep last
10) for --duration s. Burst phase: for each total rate in --bursts (messages per second over
all topics, 0 = as fast as the publisher can), the same number of topics for --burst-seconds.

Measured: messages in the bag against messages published (every topic's publisher sequence
numbers are checked for gaps), and the recorder's CPU time over the publishing window from
/proc/<pid>/stat (utime + stime of all its threads, DDS threads included) as a percentage of
one core. The publisher runs on the same 2-core machine, so a burst's achieved rate is limited
by it as well; the report shows the achieved rate next to the requested one.

What limits bursts is the publishers' history depth, not the recorder: a reliable publisher
can resend a sample the transport dropped (when the receiving process was descheduled for a
few ms) only while the sample is still in its history. With the simulator's depth of 10, that
is 2.5 ms at 4 kHz per topic, and on a shared machine bursts above ~20k msg/s lose a few
samples now and then; with --burst-depth 1000 the recorder takes 40k msg/s without loss.
"""

import argparse
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any, Sequence

from rotor_impact_sim.bag.reader import BagReader
from rotor_impact_sim.core.processes import stop_node

RECORDER = 'rotor_impact_sim.nodes.recorder'
TRAFFIC = 'rotor_impact_sim.bench.traffic'
START_TIMEOUT = 60.0  # s
STOP_TIMEOUT = 30.0  # s a process gets to end after SIGINT before it is killed


def cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] of a process and all its threads, from /proc/<pid>/stat."""
    with open(f'/proc/{pid}/stat') as stream:
        fields = stream.read().rsplit(')', 1)[1].split()
    ticks = os.sysconf('SC_CLK_TCK')
    return (int(fields[11]) + int(fields[12])) / ticks  # utime, stime (fields 14, 15)


def _environment() -> dict[str, str]:
    environment = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    environment['PYTHONPATH'] = os.pathsep.join(
        [root] + [p for p in environment.get('PYTHONPATH', '').split(os.pathsep) if p])
    environment.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    environment['PYTHONUNBUFFERED'] = '1'
    return environment


def _start(module: str, arguments: list[str], log_path: Path) -> subprocess.Popen[bytes]:
    with open(log_path, 'w') as log:
        return subprocess.Popen([sys.executable, '-m', module] + arguments, stdout=log,
                                stderr=subprocess.STDOUT, env=_environment())


def _wait_for_text(path: Path, text: str, process: subprocess.Popen[bytes],
                   timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in Path(path).read_text(errors='replace'):
            return True
        if process.poll() is not None:
            return False
        time.sleep(0.02)
    return False


def measure(workdir: Path, name: str, topics: int, rate_per_topic: float, seconds: float,
            raw: bool, compression: str, depth: int = 10) -> dict[str, Any]:
    """Record one load; returns a dict with published, recorded, lost, CPU and rates."""
    names = [f'/bench/{name}/t{k}' for k in range(topics)]
    bag = Path(workdir) / f'bag_{name}'
    recorder_log = Path(workdir) / f'recorder_{name}.log'
    traffic_log = Path(workdir) / f'traffic_{name}.log'
    recorder = _start(RECORDER, ['--ros-args', '-p', f'output:={bag}', '-p',
                                 'topics:=[' + ', '.join(names) + ']',
                                 '-p', f'compression:={compression}'], recorder_log)
    count = max(1, int(round(rate_per_topic * seconds))) if rate_per_topic > 0 else int(
        seconds * 50_000 / topics)
    arguments = [a for n in names for a in ('--topic', f'{n}:JointState')] + [
        '--rate', str(rate_per_topic), '--count', str(count), '--depth', str(depth),
        '--wait-timeout', str(START_TIMEOUT)]
    if raw:
        arguments.append('--raw')
    traffic = _start(TRAFFIC, arguments, traffic_log)
    try:
        if not _wait_for_text(traffic_log, '"started"', traffic, START_TIMEOUT):
            raise RuntimeError(f'the publisher did not start: {traffic_log.read_text()}')
        cpu_start = cpu_seconds(recorder.pid)
        wall_start = time.monotonic()
        traffic.wait(timeout=seconds * 3 + START_TIMEOUT)
        cpu_end = cpu_seconds(recorder.pid)
        wall = time.monotonic() - wall_start
        result = json.loads(traffic_log.read_text().strip().splitlines()[-1])
    finally:
        stop_node(traffic, signal.SIGINT, STOP_TIMEOUT)
        code = stop_node(recorder, signal.SIGINT, STOP_TIMEOUT)
    if code != 0:
        raise RuntimeError(f'recorder exit code {code}: {recorder_log.read_text()}')
    recorded: dict[str, int] = {}
    gaps = 0
    with BagReader(bag) as reader:
        last: dict[str, int] = {}
        for message in reader.messages():
            recorded[message.topic] = recorded.get(message.topic, 0) + 1
            previous = last.get(message.topic)
            if previous is not None and message.sequence != previous + 1:
                gaps += 1
            last[message.topic] = message.sequence
    published = sum(result['published'].values())
    total = sum(recorded.values())
    return {
        'name': name, 'topics': topics, 'publisher_depth': depth,
        'requested_rate': rate_per_topic * topics,
        'achieved_rate': result['rate'], 'seconds': result['elapsed'],
        'published': published, 'recorded': total, 'lost': published - total,
        'sequence_gaps': gaps, 'recorder_cpu_percent': 100.0 * (cpu_end - cpu_start) / wall,
        'bag_bytes': sum(p.stat().st_size for p in bag.glob('*.mcap')),
    }


def describe(result: dict[str, Any]) -> str:
    return (f"{result['name']:>12}: {result['published']:>7} published at "
            f"{result['achieved_rate']:8.0f} msg/s (asked {result['requested_rate'] or 'max'}"
            f"), {result['recorded']:>7} recorded, lost {result['lost']}, gaps "
            f"{result['sequence_gaps']}, recorder CPU {result['recorder_cpu_percent']:5.1f} % "
            f"of a core, bag {result['bag_bytes'] / 1e6:.1f} MB")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; prints one line per phase and the results as JSON."""
    parser = argparse.ArgumentParser(description='Recorder benchmark (loss and CPU).')
    parser.add_argument('--topics', type=int, default=5)
    parser.add_argument('--rate', type=float, default=1000.0, help='Hz per topic (steady)')
    parser.add_argument('--duration', type=float, default=60.0, help='s of steady load')
    parser.add_argument('--bursts', type=float, nargs='*', default=[10000, 20000, 30000, 0],
                        help='total msg/s of each burst; 0 = as fast as possible')
    parser.add_argument('--burst-seconds', type=float, default=5.0)
    parser.add_argument('--burst-depth', type=int, default=10,
                        help='publisher history depth in the bursts (the simulator uses 10)')
    parser.add_argument('--compression', default='zstd', choices=('none', 'zstd', 'lz4'))
    parser.add_argument('--keep', metavar='DIR', help='keep the bags and logs in DIR')
    options = parser.parse_args(argv)
    workdir = Path(options.keep or tempfile.mkdtemp(prefix='recorder_benchmark_'))
    workdir.mkdir(parents=True, exist_ok=True)
    results = []
    try:
        print(f'recorder benchmark on {os.cpu_count()} cores, ROS_DOMAIN_ID='
              f'{os.environ.get("ROS_DOMAIN_ID", "0")}, compression {options.compression}',
              flush=True)
        if options.duration > 0:
            results.append(measure(workdir, 'steady', options.topics, options.rate,
                                   options.duration, raw=False,
                                   compression=options.compression))
            print(describe(results[-1]), flush=True)
        for total in options.bursts:
            name = f'burst_{int(total)}' if total else 'burst_max'
            results.append(measure(workdir, name, options.topics, total / options.topics,
                                   options.burst_seconds, raw=True,
                                   compression=options.compression,
                                   depth=options.burst_depth))
            print(describe(results[-1]), flush=True)
    finally:
        if not options.keep:
            shutil.rmtree(workdir, ignore_errors=True)
    lossless = [r['achieved_rate'] for r in results
                if r['name'].startswith('burst') and r['lost'] == 0 and not r['sequence_gaps']]
    if lossless:
        print(f'highest burst recorded without loss: {max(lossless):.0f} msg/s', flush=True)
    print(json.dumps(results))
    return 0


if __name__ == '__main__':
    sys.exit(main())
