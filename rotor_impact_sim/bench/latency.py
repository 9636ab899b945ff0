"""Latency of the closed loop over DDS: from a state's stamp to the command in force.

    python -m rotor_impact_sim.bench.latency                 # 30 s, real time, 1 kHz
    python -m rotor_impact_sim.bench.latency --duration 60 --changes-only
    rotor-impact-bench latency

What is measured, and by whom: the simulator (real time, publish_rate 1 kHz) and the
controller run as two processes, talking over DDS as in the twin. Each command the controller
publishes names the state that produced it (its stamp, see ros_conversions.clearance_message).
The simulator measures, per command, the wall-clock time from that state's tick deadline (the
moment the state was due out) to the moment the new clearances are in its Simulation, and the
simulated time from the stamp to where the new clearances start acting. It reports them per
second in its diagnostics (count, p50, p99, max); this process only collects those reports.

The number to quote is the p99 of the simulator's histogram of every latency of the run, in
50-us bins (from the first measured command, start-up included, so if anything pessimistic;
exact to the next 50 us above). Per second the reports also give count, p50, p99 and max; the
largest per-second p99 bounds the p99 of the whole measurement from above (in every second at
most 1 % of the samples exceed that second's p99, so at most 1 % of all exceed the largest).

By default the controller publishes at every control update (command_every_update: 100
commands per simulated second, each measured); with --changes-only it publishes as in
operation, only when the command changes (extremum seeking's perturbation then moves it a few
times a second). The path measured is the same either way.
"""

import argparse
import os
import statistics
import sys
import time

from rotor_impact_sim.core.processes import isolated_environment, start_node, stop_node
from rotor_impact_sim.interface import topics

TARGET_P99 = 5e-3  # s, the p99 the closed loop must meet at 1 kHz
START_TIMEOUT = 60.0  # s; a first start may compile the model


def measure(duration=30.0, rate=1000.0, every_update=True, mode='extremum_seeking'):
    """Run simulator + controller for duration [s] of wall clock; return the latency summary.

    Returns a dict: per-second reports (count, p50, p99, max in s), totals and the bound on
    the p99 (see the module docstring). Raises RuntimeError if a node fails or no command
    was measured.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    environment = isolated_environment()
    namespace = f'/latency_{os.getpid()}'
    controller = start_node('rotor_impact_sim.nodes.controller',
                            {'mode': mode, 'command_every_update': str(every_update).lower()},
                            namespace, environment)
    simulator = start_node('rotor_impact_sim.nodes.simulator',
                           {'publish_rate': rate, 'real_time_factor': 1.0}, namespace, environment)
    reports = []
    controller_status = {}
    rclpy.init()
    node = rclpy.create_node('latency_probe', namespace=namespace)

    def on_diagnostics(message):
        for status in message.status:
            values = {item.key: item.value for item in status.values}
            if topics.is_status_of(status.name, namespace, topics.SIMULATION_TASK):
                reports.append(values)
            elif topics.is_status_of(status.name, namespace, topics.CONTROL_TASK):
                controller_status.update(values)

    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, 50)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while not any(int(r.get('command_latency_count', 0)) for r in reports):
            for process, name in ((simulator, 'simulator'), (controller, 'controller')):
                if process.poll() is not None:
                    raise RuntimeError(f'{name} ended with exit code {process.returncode}: '
                                       f'{process.stderr.read()[-2000:]}')
            if time.monotonic() > deadline:
                raise RuntimeError('no measured command within the start-up timeout')
            executor.spin_once(timeout_sec=0.1)
        reports.clear()  # the first second may be partial
        end = time.monotonic() + duration
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
            if simulator.poll() is not None or controller.poll() is not None:
                raise RuntimeError('a node ended during the measurement')
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        codes = {'controller': stop_node(controller), 'simulator': stop_node(simulator)}
    measured = [r for r in reports if int(r.get('command_latency_count', 0)) > 0]
    if not measured:
        raise RuntimeError('no command latency was reported')

    def column(key):
        return [float(r[key]) for r in measured]
    return {
        'seconds': len(measured),
        'commands': sum(int(r['command_latency_count']) for r in measured),
        'unmatched_total': int(measured[-1]['command_latency_unmatched_total']),
        'p50_median_s': statistics.median(column('command_latency_p50_s')),
        'p99_bound_s': max(column('command_latency_p99_s')),
        'p99_median_s': statistics.median(column('command_latency_p99_s')),
        'p99_total_s': float(measured[-1]['command_latency_p99_total_s']),
        'count_total': int(measured[-1]['command_latency_count_total']),
        'max_s': max(column('command_latency_max_s')),
        'effect_delay_p99_bound_s': max(column('command_effect_delay_p99_s')),
        'overruns': sum(int(r['overruns']) for r in measured),
        'publish_lateness_p99_max_s': max(column('publish_lateness_p99_s')),
        'controller_commands': controller_status.get('commands_published'),
        'exit_codes': codes,
        'rate_hz': rate,
        'every_update': every_update,
        'mode': mode,
    }


def report(result):
    """Print the summary of measure(); return True if the run's p99 meets the target."""
    ok = result['p99_total_s'] <= TARGET_P99
    print(f"latency, state stamp -> command in force in the simulator ({result['mode']}, "
          f"{'every control update' if result['every_update'] else 'changes only'}, states "
          f"at {result['rate_hz']:g} Hz, real time):")
    print(f"  {result['commands']} commands over {result['seconds']} s; unmatched "
          f"{result['unmatched_total']}; simulator overruns {result['overruns']}")
    print(f"  p99 {result['p99_total_s'] * 1e3:.2f} ms over all {result['count_total']} "
          'measured commands (50-us bins, start-up included); p50 '
          f"{result['p50_median_s'] * 1e3:.3f} ms (median of the per-second p50s); per-second "
          f"p99: median {result['p99_median_s'] * 1e3:.3f} ms, largest "
          f"{result['p99_bound_s'] * 1e3:.3f} ms; max {result['max_s'] * 1e3:.3f} ms")
    print('  in simulated time the new clearance acts <= '
          f"{result['effect_delay_p99_bound_s'] * 1e3:.3f} ms (p99 bound) after the stamp")
    print(f"  target p99 <= {TARGET_P99 * 1e3:g} ms: {'met' if ok else 'NOT met'}; exit codes "
          f"{result['exit_codes']}")
    return ok


def main(argv=None):
    """Command line: measure and print; exit code 0 if the target is met, 1 if not."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=30.0,
                        help='wall seconds measured (default 30)')
    parser.add_argument('--rate', type=float, default=1000.0,
                        help="the simulator's publish_rate [Hz] (default 1000)")
    parser.add_argument('--changes-only', action='store_true',
                        help='the controller publishes only changed commands, as in operation')
    parser.add_argument('--mode', default='extremum_seeking',
                        help="the controller's mode (default extremum_seeking)")
    args = parser.parse_args(argv)
    if not args.duration > 0 or not args.rate > 0:
        parser.error('--duration and --rate must be > 0')
    try:
        result = measure(args.duration, args.rate, not args.changes_only, args.mode)
    except RuntimeError as error:
        print(f'latency: {error}', file=sys.stderr)
        return 2
    return 0 if report(result) else 1


if __name__ == '__main__':
    sys.exit(main())
