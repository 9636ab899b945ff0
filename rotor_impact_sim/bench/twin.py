"""What the real-time twin costs and how it keeps time: quiet and loaded, ordinary and real-time.

    rotor-impact-bench twin                   # 4 runs of 60 s: quiet and beside two busy
                                              # processes, each with ordinary and real-time
    rotor-impact-bench twin --duration 20 --busy 1

`rotor-impact-twin` runs (recorder, simulator, controller, and the launcher with its console
monitor) at real time, publishing at 1 kHz, recording: once with ordinary scheduling
(--realtime-priority 0) and once with the nodes' default real-time priorities, each quiet and
beside the busy processes. Over the steady part of the run (from WARM_UP s after the first
summary line to SETTLE s before the end) each process's CPU time is read from
/proc/<pid>/stat and given in % of one core, and its resident memory (VmRSS) at the end of
that span. Skipped ticks are the simulator's own count at its end ("N ticks published, M
skipped"). The publish-interval jitter is read from the bag: the recorder is a subscriber in
another process, and each message's log time is the middleware's receive time there, so the
jitter is the recorder's view with no probe of ours adding load. The state stamp -> command in
force p99 is the simulator's own measure over the run (the twin's final line): from the
deadline of the state a command answers to the moment its clearances are in the simulation.
Messages lost are the casing states published that the bag does not hold. "Busy" runs start
that many `python -c 'while True: pass'` processes at normal priority beside the twin, so that
the twin competes for the cores.

The middleware floor runs bench/middleware_floor.py's three roles on a quiet machine: the twin's
traffic with none of its work, so the twin's CPU can be read against what rclpy and Fast DDS
cost for the same messages.

The as-fast-as-possible figure runs the simulator alone (real_time_factor 0, states published
every simulated millisecond, nobody subscribed) and divides the simulated time by the wall
time between its 'running' and 'duration reached' log lines.
"""

from contextlib import contextmanager
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import time
from typing import Iterator, Sequence

import numpy as np

from rotor_impact_sim.bench.process_usage import cpu_seconds, descendants, resident_memory
from rotor_impact_sim.core.processes import isolated_environment, spawn, stop_node
from rotor_impact_sim.interface.scheduling_parameters import DEFAULT_PRIORITIES

WARM_UP = 3.0  # s after the first summary line before CPU is measured
SETTLE = 2.0  # s before the end at which the CPU measurement stops
START_TIMEOUT = 120.0  # s; a first start compiles the model
LABELS = (('rotor_impact_sim.nodes.simulator', 'simulator'),
          ('rotor_impact_sim.nodes.controller', 'controller'),
          ('rotor_impact_sim.nodes.recorder', 'recorder'),
          ('rotor_impact_sim.tools.twin', 'launcher + monitor'))
BUSY_LOOP = 'while True: pass'


@contextmanager
def busy_processes(count: int) -> Iterator[list]:
    """Run `count` CPU-bound Python processes (normal priority) for the duration of the block."""
    # SIGKILL when this process ends, however: a loop has nothing to save.
    busy = [spawn([sys.executable, '-c', BUSY_LOOP], death_signal=signal.SIGKILL)
            for _ in range(count)]
    try:
        yield busy
    finally:
        for process in busy:
            process.kill()
            process.wait()


def label(pid: int) -> str:
    """Which part of the twin a process is, from its command line."""
    try:
        command = Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode()
    except OSError:
        return 'gone'
    for module, name in LABELS:
        if module in command:
            return name
    return 'other'


def run_twin(duration: float, workdir: Path, twin_arguments: Sequence[str] = ()) -> dict:
    """Run rotor-impact-twin for duration [s] of simulated time; return what was measured.

    twin_arguments: more options for rotor-impact-twin, e.g. ('--set', 'NAME=VALUE').
    """
    bag = workdir / 'bag'
    log_path = workdir / 'twin.log'
    environment = isolated_environment()
    with open(log_path, 'w') as log:
        twin = spawn(
            [sys.executable, '-m', 'rotor_impact_sim.tools.twin', '--duration', str(duration),
             '--bag', str(bag), *twin_arguments], stdout=log, stderr=subprocess.STDOUT,
            env=environment)
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while not re.search(r'^t = ', log_path.read_text(), re.M):
            if twin.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f'the twin did not start:\n{log_path.read_text()[-3000:]}')
            time.sleep(0.1)
        time.sleep(WARM_UP)
        pids = {pid: label(pid) for pid in descendants(twin.pid)}
        start_wall = time.monotonic()
        start_cpu = {pid: cpu_seconds(pid) for pid in pids}
        time.sleep(max(1.0, duration - WARM_UP - SETTLE - 2.0))
        wall = time.monotonic() - start_wall
        cpu, memory = {}, {}
        for pid, name in pids.items():
            if name not in ('other', 'gone'):
                cpu[name] = cpu.get(name, 0.0) + (cpu_seconds(pid) - start_cpu[pid]) / wall
                memory[name] = memory.get(name, 0.0) + resident_memory(pid)
        twin.wait(timeout=duration + 60.0)
    finally:
        stop_node(twin)
    text = log_path.read_text()
    counts = re.findall(r'exiting \((\d+) ticks published, (\d+) skipped\)', text)
    published, skipped = (int(v) for v in counts[-1]) if counts else (-1, -1)
    latency = re.findall(r'command latency p99 ([0-9.]+) ms', text)
    scheduling = re.findall(r'^\[twin\] scheduling: (.*)$', text, re.M)
    jitter = bag_jitter(bag)
    return {'cpu': cpu, 'memory': memory, 'wall': wall, 'published': published,
            'skipped': skipped, 'jitter': jitter, 'exit_code': twin.returncode,
            'command_latency_p99': float(latency[-1]) * 1e-3 if latency else float('nan'),
            'lost': published - jitter['states'] if jitter and published >= 0 else -1,
            'scheduling': scheduling[-1] if scheduling else '?'}


def bag_jitter(bag: Path, period: float = 1e-3) -> dict:
    """p50 / p99 / max [s] of |receive interval - period| of casing/state in the bag."""
    from rotor_impact_sim.bag import read_joint_states
    try:
        series = read_joint_states(str(bag))['/casing/state']
    except (KeyError, OSError, ValueError):
        return {}
    arrival = np.sort(series.log_time) * 1e-9
    deviation = np.abs(np.diff(arrival) - period)
    if deviation.size == 0:
        return {}
    p50, p99 = np.percentile(deviation, [50, 99])
    return {'p50': p50, 'p99': p99, 'max': float(deviation.max()), 'states': int(arrival.size)}


def as_fast_as_possible(simulated: float = 30.0) -> float:
    """Real-time multiple of the simulator alone at real_time_factor 0, publishing at 1 kHz."""
    from rotor_impact_sim.bench.ros import timed_simulator_run
    return timed_simulator_run({'real_time_factor': 0.0, 'publish_rate': 1000.0}, simulated)


def middleware_floor(seconds: float = 12.0) -> dict:
    """CPU share [1 = one core] of each middleware_floor role, over `seconds` of traffic."""
    environment = isolated_environment()
    module = [sys.executable, '-m', 'rotor_impact_sim.bench.middleware_floor']
    # Each role at the priority of the node whose share of the traffic it is.
    roles = {'4 topics drained': ['drain', str(seconds + 4.0), '4', '--realtime-priority',
                                  str(DEFAULT_PRIORITIES['recorder'])],
             '2 topics with a callback each': ['react', str(seconds + 4.0), '2',
                                               '--realtime-priority',
                                               str(DEFAULT_PRIORITIES['controller'])],
             'publisher': ['publisher', str(seconds), '--realtime-priority',
                           str(DEFAULT_PRIORITIES['simulator'])]}
    processes = {}
    try:
        for name, arguments in roles.items():
            processes[name] = spawn(module + arguments, env=environment,
                                    stdout=subprocess.DEVNULL)
        time.sleep(WARM_UP)
        start_wall = time.monotonic()
        start_cpu = {name: cpu_seconds(process.pid) for name, process in processes.items()}
        time.sleep(seconds - WARM_UP - SETTLE)
        wall = time.monotonic() - start_wall
        return {name: (cpu_seconds(process.pid) - start_cpu[name]) / wall
                for name, process in processes.items()}
    finally:
        for process in processes.values():
            stop_node(process)


def report_run(title: str, result: dict) -> None:
    """Print one run's figures."""
    cpu = result['cpu']
    total = sum(cpu.values())
    print(f'  {title}: CPU in % of one core over {result["wall"]:.1f} s: '
          + ', '.join(f'{name} {share * 100:.1f}' for name, share in sorted(cpu.items()))
          + f'; the twin {total * 100:.1f}')
    if result.get('memory'):
        print('    resident memory [MB]: ' + ', '.join(
            f'{name} {size / 1e6:.0f}' for name, size in sorted(result['memory'].items())))
    print(f'    ticks: {result["published"]} published, {result["skipped"]} skipped '
          f'({skipped_share(result) * 100:.2f} %); twin exit code {result["exit_code"]}')
    jitter = result['jitter']
    if jitter:
        print(f'    publish-interval jitter at the recorder (receive time, '
              f'{jitter["states"]} casing states): p50 {jitter["p50"] * 1e3:.3f} ms, '
              f'p99 {jitter["p99"] * 1e3:.3f} ms, max {jitter["max"] * 1e3:.1f} ms')
    if 'command_latency_p99' in result:
        print(f'    state stamp -> command in force p99 '
              f'{result["command_latency_p99"] * 1e3:.2f} ms; casing states lost in the bag '
              f'{result["lost"]}; scheduling: {result["scheduling"]}')


def skipped_share(result: dict) -> float:
    """Skipped ticks as a share of all ticks of a run (nan if unknown)."""
    ticks = result['published'] + result['skipped']
    return result['skipped'] / ticks if ticks > 0 and result['skipped'] >= 0 else float('nan')


SCHEDULING_RUNS = (('ordinary', ('--realtime-priority', '0')), ('real-time', ()))


def bench_twin(duration: float = 60.0, busy_counts: Sequence[int] = (0, 2)) -> bool:
    """Run the twin quiet and loaded, ordinary and real-time; print CPU, skips, jitter, speed."""
    print(f'twin: rotor-impact-twin, real time, 1 kHz, recording, {duration:g} s per run, '
          f'{os.cpu_count()} cores')
    ok, results = True, {}
    for count in busy_counts:
        for scheduling, arguments in SCHEDULING_RUNS:
            with busy_processes(count), tempfile.TemporaryDirectory() as workdir:
                result = run_twin(duration, Path(workdir), arguments)
            load = 'quiet' if count == 0 else f'{count} busy'
            results[(load, scheduling)] = result
            report_run(f'{load}, {scheduling} scheduling', result)
            ok &= result['exit_code'] == 0
    floor = middleware_floor()
    floor_total = sum(floor.values())
    print('  middleware floor, the same traffic with no work (bench/middleware_floor.py, quiet, '
          'real-time): '
          + ', '.join(f'{name} {share * 100:.1f}' for name, share in floor.items())
          + f'; together {floor_total * 100:.1f} % of one core')
    print_table(results, floor_total)
    speed = as_fast_as_possible()
    print(f'  as fast as possible (real_time_factor 0, states every simulated 1 ms, nobody '
          f'subscribed): x{speed:.1f} real time')
    return ok


def print_table(results: dict, floor_total: float) -> None:
    """Print the runs side by side, as the README's table shows them."""
    columns = list(results)
    rows = (
        ('ticks skipped [%]', lambda r: f'{skipped_share(r) * 100:.2f}'),
        ('jitter p99 at the recorder [ms]',
         lambda r: f'{r["jitter"]["p99"] * 1e3:.2f}' if r['jitter'] else '-'),
        ('state stamp -> command in force p99 [ms]',
         lambda r: f'{r["command_latency_p99"] * 1e3:.2f}'),
        ('casing states lost in the bag', lambda r: f'{r["lost"]}'),
        ('CPU of the twin [% of one core]', lambda r: f'{sum(r["cpu"].values()) * 100:.1f}'),
        ('... against the middleware floor',
         lambda r: f'x{sum(r["cpu"].values()) / floor_total:.2f}' if floor_total > 0 else '-'),
        ('resident memory of the twin [MB]',
         lambda r: f'{sum(r.get("memory", {}).values()) / 1e6:.0f}'))
    print('  | | ' + ' | '.join(f'{load}, {scheduling}' for load, scheduling in columns)
          + ' |')
    print('  |---|' + '---|' * len(columns))
    for title, cell in rows:
        print(f'  | {title} | ' + ' | '.join(cell(results[column]) for column in columns)
              + ' |')


def bench_option(duration: float, twin_arguments: Sequence[str], what: str) -> bool:
    """Run the quiet twin without, then with twin_arguments; print what they add in CPU."""
    print(f'{what}: rotor-impact-twin, real time, 1 kHz, recording, {duration:g} s per run, '
          f'without and with {" ".join(twin_arguments)}')
    results = []
    for arguments in ((), tuple(twin_arguments)):
        with tempfile.TemporaryDirectory() as workdir:
            results.append(run_twin(duration, Path(workdir), arguments))
        report_run('with' if arguments else 'without', results[-1])
    without, with_option = (result['cpu'] for result in results)
    added = {name: with_option.get(name, 0.0) - without.get(name, 0.0)
             for name in sorted(set(without) | set(with_option))}
    print('  added by the option, in % of one core: '
          + ', '.join(f'{name} {share * 100:+.1f}' for name, share in added.items())
          + f'; the twin {sum(added.values()) * 100:+.1f}')
    return all(result['exit_code'] == 0 for result in results)
