"""Benchmarks, separate from the tests: every number is a ratio against a baseline run now.

    rotor-impact-bench                 # all three parts
    rotor-impact-bench core capacity   # only some of them
    rotor-impact-bench realtime --duration 60

core      one 10-s run (omega = 115 rad/s, c = 4 mm, m_t = 25 kg, b_t = 0) against scipy's
          solve_ivp RK45 (rtol 1e-6, max_step 1 ms) on the same compiled right-hand side with
          the contact conditions evaluated the paper's way. Our p2p over [8, 10] s must agree
          to 0.5 % with a converged reference: solve_ivp DOP853 at rtol 1e-10, itself checked
          against our rtol-1e-9 answer (two integrators, REFERENCE_AGREEMENT). The baseline's
          own error (about 0.5 % at rtol 1e-6) is printed, not used as the yardstick.
capacity  the simulator's integration capacity: simulated seconds per wall second when
          advancing tick by tick as the node does (1 kHz ticks), with nothing published,
          both in-process and as the real node with real_time_factor 0 and publishing off.
map       the Fig. 4 map through the analysis tool, with its convergence check, and the
          per-run ratio against one solve_ivp run measured alongside.
realtime  the real node at real_time_factor 1 publishing at 1 kHz, watched by this process
          (another process) over DDS: drift of simulated against wall time and the p99 of
          the publish-interval jitter at the subscriber.
latency   simulator + controller over DDS: from a state's stamp to the command it produced in
          force in the simulator, p99 against the 5 ms target (control/latency.py; not in the
          default set: `rotor-impact-bench latency --duration 30`).
scenario  the controller's ramp scenario end to end: rotor-impact-twin in separate processes
          at real time, scored from its bag, beside the same runs in one process, on the
          model and on a plant with k_1 + 10 % (control/end_to_end.py; not in the default set,
          about 12 minutes; `rotor-impact-bench scenario --docs docs` writes
          docs/control_end_to_end.md).
twin      what the whole twin costs at real time, 1 kHz, recording: each process's CPU in %
          of one core, skipped ticks and jitter, quiet and beside --busy busy processes, the
          middleware floor under them (the same traffic with no work, bench/middleware_floor.py)
          and the simulator as fast as possible (bench/twin.py; not in the default set,
          `rotor-impact-bench twin --duration 60`).
joint-states  what the simulator's publish_joint_states adds: the quiet twin run without it
          and with it, the CPU of each process and the difference (not in the default set,
          `rotor-impact-bench joint-states --duration 30`).
foxglove  what the Foxglove relay costs beside the simulator at 1 kHz: its CPU in % of one core
          with no client, then with one client subscribed to the four state topics
          (bench/foxglove.py; not in the default set, `rotor-impact-bench foxglove
          --duration 10`).
scene     what scene/markers and casing/p2p cost the simulator at real time, 1 kHz: its CPU
          with the scene at 30 Hz and with it off, --duration s each, and the in-process
          cost of one scene and of one tick's p2p feed (bench/ros.py; not in the default
          set, `rotor-impact-bench scene --duration 30`).

--busy N runs the chosen parts beside N CPU-bound processes (`python -c 'while True: pass'`);
the twin part runs once quiet and once beside them (default 2). N is at most MAX_BUSY, and the
busy processes end with this one, however it ends.
"""

import argparse
import math
import os
import statistics
import sys
import time

import numpy as np
from rotor_impact_sim.core import ModelParameters, simulate, Simulation
from rotor_impact_sim.core.command_line import entry_point, path_argument
from rotor_impact_sim.core.model import initial_state
from rotor_impact_sim.core.reference import reference_rhs
from rotor_impact_sim.core.simulation import state_based_rhs

CORE_CASE = {'excitation_frequency': 115.0, 'upper_clearance': 4e-3, 'lower_clearance': 4e-3,
             'impact_mass': 25.0, 'coupling_damping': 0.0}
WINDOW = (8.0, 10.0)
# Most busy processes: enough to load any machine this runs on many times over, few enough
# that a typo (--busy 100000) cannot fork-bomb it.
MAX_BUSY = 64
P2P_AGREEMENT = 5e-3  # relative: ours against the converged reference
# Relative: the reference and our tightest run, two integrators, must agree this closely (a
# tenth of P2P_AGREEMENT) for the reference to count as converged.
REFERENCE_AGREEMENT = 5e-4
REFERENCE_OPTIONS = {'method': 'DOP853', 'rtol': 1e-10, 'atol': 1e-13, 'max_step': 1e-3}


def _window_samples(step=1e-4):
    return np.arange(int(round(WINDOW[0] / step)), int(round(WINDOW[1] / step)) + 1) * step


def _best_of(repeats, run):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times), result


def bench_core(repeats=5):
    """Part (a): our integrator against solve_ivp RK45 on the same model."""
    from scipy.integrate import solve_ivp

    params = ModelParameters(**CORE_CASE)
    samples = _window_samples()
    simulate(params, 0.01)  # compile (or load the numba cache) outside the timing
    baselines = []
    for label, rhs in (('compiled RHS (ours, conditions per call)', state_based_rhs(params)),
                       ('plain-Python RHS (a transcription)', reference_rhs(params))):
        rhs(0.0, initial_state(params))

        def baseline():
            return solve_ivp(rhs, (0.0, 10.0), initial_state(params), method='RK45',
                             rtol=1e-6, max_step=1e-3, t_eval=samples)

        _, median, run = _best_of(max(1, repeats // 2), baseline)
        baselines.append((label, median, float(np.ptp(run.y[0])), run.nfev))
    print('core: one 10-s run, omega 115 rad/s, c_1 = c_2 = 4 mm, m_t 25 kg, b_t 0; '
          'p2p of Y over [8, 10] s')
    for label, median, p2p, nfev in baselines:
        print(f'  baseline solve_ivp RK45 rtol 1e-6 max_step 1e-3, {label}: '
              f'{median * 1e3:.1f} ms (median), {nfev} evaluations, p2p {p2p * 1e3:.5f} mm')
    reference = float(np.ptp(solve_ivp(state_based_rhs(params), (0.0, 10.0),
                                       initial_state(params), t_eval=samples,
                                       **REFERENCE_OPTIONS).y[0]))
    print(f'  reference solve_ivp DOP853 rtol 1e-10 atol 1e-13 max_step 1e-3: p2p '
          f'{reference * 1e3:.5f} mm')
    base_median, base_p2p = baselines[0][1], baselines[0][2]
    slow_median = baselines[1][1]
    rows = []
    for label, options in (('rtol 1e-6 (as the baseline)', {'rtol': 1e-6, 'atol': 1e-9}),
                           ('default rtol 1e-7', {}),
                           ('rtol 1e-9 (convergence check)', {'rtol': 1e-9, 'atol': 1e-12})):
        best, median, run = _best_of(repeats, lambda: simulate(params, 10.0, samples, **options))
        p2p = float(np.ptp(run.state[:, 0]))
        rows.append((label, median, p2p))
        print(f'  ours {label:31s}: {median * 1e3:8.2f} ms (median of {repeats}), '
              f'p2p {p2p * 1e3:.5f} mm, differs from the reference by '
              f'{abs(p2p / reference - 1) * 100:.4f} %, speed-up x{base_median / median:.0f} '
              f'(x{slow_median / median:.0f} against the plain-Python RHS)')
    print(f'  baseline p2p differs from the reference by '
          f'{abs(base_p2p / reference - 1) * 100:.3f} % (its own error)')
    converged = abs(rows[-1][2] / reference - 1) < REFERENCE_AGREEMENT
    print(f'  reference and our rtol-1e-9 answer agree within {REFERENCE_AGREEMENT * 100:g} %: '
          f'{"yes" if converged else "NO (the reference is not converged)"}')
    ok = converged and all(abs(p2p / reference - 1) < P2P_AGREEMENT for _, _, p2p in rows)
    print(f'  p2p agreement with the reference within {P2P_AGREEMENT * 100:g} %: '
          f'{"yes" if ok else "NO"}')
    return ok


def bench_map():
    """Time the Fig. 4 map (20 clearances x 40 masses at 100 rad/s, 10 s each) and its check."""
    from rotor_impact_sim.studies import studies
    from rotor_impact_sim.studies.runner import Runner, RunSettings
    from scipy.integrate import solve_ivp

    base = ModelParameters()
    clearances = np.arange(1, 21) * 1e-3
    masses = np.arange(1, 41) * 1.0
    settings = RunSettings()
    runner = Runner(progress=False)
    studies.clearance_mass_map(runner, base, clearances[:1], masses[:2], settings, check=False)
    start = time.perf_counter()
    result = studies.clearance_mass_map(runner, base, clearances, masses, settings, check=True)
    wall = time.perf_counter() - start
    change = result['relative_change']
    per_run = wall / (2 * change.size)  # each run is integrated twice (the check)
    params = base.replace(upper_clearance=6e-3, lower_clearance=6e-3)
    rhs = state_based_rhs(params)
    begin = time.perf_counter()
    solve_ivp(rhs, (0.0, 10.0), initial_state(params), method='RK45', rtol=1e-6, max_step=1e-3,
              t_eval=_window_samples())
    ivp = time.perf_counter() - begin
    print(f'map: Fig. 4, 20 x 40 runs of 10 s at 100 rad/s, each run again with tolerances / 10 '
          f'(the convergence check): {wall:.1f} s wall on {os.cpu_count()} cores')
    print(f'  p2p converged (< 0.5 % change) at {np.mean(change < 5e-3) * 100:.1f} % of the grid;'
          f' the rest are sensitive motions (see docs/REPRODUCTION.md)')
    print(f'  per run: {per_run * 1e3:.1f} ms wall; one solve_ivp RK45 run (rtol 1e-6, max_step '
          f'1 ms, c = 6 mm, m_t = 25 kg): {ivp * 1e3:.0f} ms: ratio x{ivp / per_run:.0f}; '
          f'the paper: 120 core-hours for the map, ratio x{120 * 3600 / wall:.0f} in wall time')
    return True


def bench_capacity(seconds=10.0, tick=1e-3):
    """Part (b), in-process: advance tick by tick like the node, nothing published."""
    sim = Simulation(ModelParameters())
    sim.advance(tick)
    start = time.perf_counter()
    n = int(round(seconds / tick))
    for i in range(2, n + 2):
        sim.advance(i * tick)
    wall = time.perf_counter() - start
    print(f'capacity (in-process, {tick * 1e3:g} ms ticks as at 1 kHz publishing, default case): '
          f'{seconds:g} s simulated in {wall:.3f} s wall = x{seconds / wall:.0f} real time')
    return True


@entry_point('rotor-impact-bench')
def main(argv=None):
    """Run the chosen benchmark parts and print their ratios."""
    parser = argparse.ArgumentParser(prog='rotor-impact-bench',
                                     description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('parts', nargs='*',
                        choices=['core', 'map', 'capacity', 'realtime', 'latency', 'scenario',
                                 'twin', 'joint-states', 'foxglove', 'scene', []],
                        help='which parts to run (default all)')
    parser.add_argument('--duration', type=float, default=60.0,
                        help='wall seconds of the real-time part (default 60)')
    parser.add_argument('--repeats', type=int, default=5, help='repeats of each timed run')
    parser.add_argument('--docs', type=path_argument, default=None,
                        help='scenario: also write control_end_to_end.md into this folder')
    parser.add_argument('--busy', type=int, default=None, metavar='N',
                        help='run beside N busy processes (twin: quiet, then beside N; '
                        'default 2)')
    args = parser.parse_args(argv)
    if args.busy is not None and not 0 <= args.busy <= MAX_BUSY:
        parser.error(f'--busy needs a count from 0 to {MAX_BUSY}, got {args.busy}')
    if not (args.duration > 0 and math.isfinite(args.duration)):
        parser.error(f'--duration must be a finite time > 0 s, got {args.duration}')
    if args.repeats < 1:
        parser.error(f'--repeats needs at least 1, got {args.repeats}')
    from rotor_impact_sim.bench.twin import busy_processes
    with busy_processes(args.busy if args.busy and 'twin' not in (args.parts or []) else 0):
        return _run_parts(args)


def _run_parts(args):
    parts = args.parts or ['core', 'map', 'capacity', 'realtime']
    ok = True
    if 'core' in parts:
        ok &= bench_core(args.repeats)
    if 'map' in parts:
        ok &= bench_map()
    if 'capacity' in parts:
        ok &= bench_capacity()
        from rotor_impact_sim.bench.ros import bench_node_capacity
        ok &= bench_node_capacity()
    if 'realtime' in parts:
        from rotor_impact_sim.bench.ros import bench_realtime
        ok &= bench_realtime(args.duration)
    if 'latency' in parts:
        from rotor_impact_sim.bench.latency import measure, report
        ok &= report(measure(args.duration))
    if 'scenario' in parts:
        from rotor_impact_sim.bench import end_to_end
        scenario, rows = end_to_end.compare()
        ok &= end_to_end.report(scenario, rows, docs=args.docs)
    if 'twin' in parts:
        from rotor_impact_sim.bench.twin import bench_twin
        ok &= bench_twin(args.duration, (0, 2 if args.busy is None else args.busy))
    if 'joint-states' in parts:
        from rotor_impact_sim.bench.twin import bench_option
        ok &= bench_option(args.duration, ('--set', 'publish_joint_states=true'),
                           'joint-states')
    if 'foxglove' in parts:
        from rotor_impact_sim.bench.foxglove import bench_foxglove
        ok &= bench_foxglove(args.duration)
    if 'scene' in parts:
        from rotor_impact_sim.bench.ros import bench_scene
        ok &= bench_scene(args.duration)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
