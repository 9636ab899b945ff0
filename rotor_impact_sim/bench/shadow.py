"""Offline benchmark of the shadow on the model, with the real integrator as the machine.

    python -m rotor_impact_sim.bench.shadow                 # everything, ~10 min
    python -m rotor_impact_sim.bench.shadow --unchanged 60  # a shorter no-drift run
    python -m rotor_impact_sim.bench.shadow --figure docs/figures/shadow_drift.png
    python -m rotor_impact_sim.bench.shadow --unchanged 0 --extra-seeds 1 2 3

The machine is core's Simulation at the model's defaults, sampled every millisecond. At
`--change-time` one parameter of the machine changes (a stop worn by 0.5 mm: the real upper
gap grows while the reported clearance stays; k_1 - 5 %; b_t 0 -> 20 N s/m; m_t - 5 %). The
shadow sees what a sensor gives: every displacement with white noise of --noise (5 um), the
baseplate velocity with --velocity-noise, each value lost with probability --drop, each
sample delivered after a latency uniform in [0, --latency] (5 ms), in order of arrival (a
sample overtaken by a later one is stale and left out). Detection delay: the arrival time of
the sample that raised the alarm minus the change time. The unchanged run counts alarms over
--unchanged seconds of simulated time. The cost: Shadow.feed against Simulation.advance_to
per 1-kHz sample, both timed in this run over the same samples (process CPU time).
"""

import argparse
from dataclasses import dataclass
import math
import sys
import time

import numpy as np

from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.core.simulation import Simulation, TICK, TICK_COLUMNS
from rotor_impact_sim.shadow.observer import O_INNOVATION_STD
from rotor_impact_sim.shadow.tracker import Shadow, ShadowSettings

SAMPLE_PERIOD = 1e-3  # s


@dataclass(frozen=True)
class Drift:
    """A change of the machine: its name, the machine's parameters after it, the true answer."""

    name: str
    machine: ModelParameters
    parameter: str  # the candidate that should be named
    new_value: float  # its true new value (for a stop: the true gap) [SI]


def drifts(params: ModelParameters):
    """Return the four drifts of the acceptance criteria, from params."""
    worn = params.upper_clearance + 0.5e-3
    return (Drift('upper stop worn by 0.5 mm', params.replace(upper_clearance=worn),
                  'upper_clearance', worn),
            Drift('k_1 - 5 %', params.scaled(suspension_stiffness=0.95),
                  'suspension_stiffness', 0.95 * params.suspension_stiffness),
            Drift('b_t 0 -> 20 N s/m', params.replace(coupling_damping=20.0),
                  'coupling_damping', 20.0),
            Drift('m_t - 5 %', params.scaled(impact_mass=0.95), 'impact_mass',
                  0.95 * params.impact_mass))


def machine_samples(params, t_end, change_time=None, changed=None):
    """Return the machine's tick rows (TICK_COLUMNS) every SAMPLE_PERIOD up to t_end [s]."""
    sim = Simulation(params)
    n = int(round(t_end / SAMPLE_PERIOD))
    rows = np.empty((n, len(TICK_COLUMNS)))
    for k in range(n):
        t = (k + 1) * SAMPLE_PERIOD
        if changed is not None and abs(sim.t - change_time) < 0.5 * SAMPLE_PERIOD:
            sim.set_parameters(changed)
        sim.advance_to(t, rows[k])
    return rows


def deliveries(rows, rng, noise, velocity_noise, drop, latency):
    """Return (arrival times, measured values) in order of arrival; NaN marks a lost value.

    Columns of the values: stamp, y_z, dy_z, Phi, dPhi, Y.
    """
    n = rows.shape[0]
    values = np.column_stack([
        rows[:, TICK['t']],
        rows[:, TICK['baseplate_position']] + noise * rng.standard_normal(n),
        rows[:, TICK['baseplate_velocity']] + velocity_noise * rng.standard_normal(n),
        rows[:, TICK['rotor_angle']], rows[:, TICK['rotor_speed']],
        rows[:, TICK['casing_position']] + noise * rng.standard_normal(n)])
    for columns in ((1, 2), (3, 4), (5,)):
        lost = rng.random(n) < drop
        for column in columns:
            values[lost, column] = np.nan
    arrival = values[:, 0] + latency * rng.random(n)
    order = np.argsort(arrival, kind='stable')
    return arrival[order], values[order]


def follow(shadow, arrival, values, stop_after_attribution=False):
    """Feed the deliveries to the shadow; return (record (n, 3), first alarm arrival or None).

    record columns: stamp, innovation [m], statistic of the latest sample processed (samples
    wait reorder_window); NaN rows where a delivery processed none.
    """
    record = np.full((values.shape[0], 3), np.nan)
    alarm = None
    last = None
    for k in range(values.shape[0]):
        t, y_z, dy_z, phi, dphi, casing = values[k]
        taken = shadow.feed(t, None if math.isnan(y_z) and math.isnan(dy_z) else (y_z, dy_z),
                            None if math.isnan(phi) else (phi, dphi),
                            None if math.isnan(casing) else casing)
        if not taken or shadow.t == last:
            continue
        last = shadow.t
        record[k] = (last, shadow.innovation, shadow.statistic)
        status = shadow.status()
        if alarm is None and status.detection_time is not None:
            alarm = arrival[k]
        if stop_after_attribution and status.attribution is not None:
            return record[:k + 1], alarm
    return record, alarm


def cost_ratio(params, seconds=20.0, block=200):
    """Return (shadow us/sample, simulator us/sample, ratio): feed against advance_to.

    The same samples, fed as a node's callbacks hold them (Python floats). The two alternate
    in blocks of `block` samples, so that a change in the machine's load falls on both alike;
    process CPU time. The figures are medians over the blocks (each block's ratio for the
    ratio), so that a burst of other work on a busy machine does not decide them.
    """
    rows = machine_samples(params, seconds)
    samples = [(row[0], (row[TICK['baseplate_position']], row[TICK['baseplate_velocity']]),
                (row[TICK['rotor_angle']], row[TICK['rotor_speed']]),
                row[TICK['casing_position']]) for row in rows.tolist()]
    shadow = Shadow(params, ShadowSettings(settle_time=seconds))
    shadow.set_clearances(params.upper_clearance, params.lower_clearance)
    sim = Simulation(params)
    out = np.empty(len(TICK_COLUMNS))
    costs = []
    for first in range(0, rows.shape[0] - block + 1, block):
        start = time.process_time()
        for k in range(first, first + block):
            sim.advance_to((k + 1) * SAMPLE_PERIOD, out)
        middle = time.process_time()
        for t, baseplate, rotor, casing in samples[first:first + block]:
            shadow.feed(t, baseplate, rotor, casing)
        costs.append((time.process_time() - middle, middle - start))
    follower, simulator = (1e6 * np.median(column) / block for column in np.array(costs).T)
    ratio = float(np.median([f / s for f, s in costs if s > 0.0]))
    return follower, simulator, ratio


def warm_up(params):
    """Compile everything once, so that no timing includes numba's compilation."""
    cost_ratio(params, seconds=0.4)


def drift_case(params, drift, args, rng):
    """Run one drift; return (result dict, record, change time)."""
    t_end = args.change_time + args.horizon
    rows = machine_samples(params, t_end, args.change_time, drift.machine)
    arrival, values = deliveries(rows, rng, args.noise, args.velocity_noise, args.drop,
                                 args.latency)
    shadow = Shadow(params)
    shadow.set_clearances(params.upper_clearance, params.lower_clearance)
    record, alarm = follow(shadow, arrival, values, stop_after_attribution=True)
    status = shadow.status()
    named = status.attribution.parameter if status.attribution else None
    result = {'drift': drift.name,
              'delay': None if alarm is None else alarm - args.change_time,
              'change_estimate': status.change_time,
              'named': named, 'right': named == drift.parameter,
              'estimate': status.attribution.describe() if status.attribution else None,
              'true': drift.new_value, 'stale': shadow.stale}
    return result, record


def unchanged_case(params, args, rng):
    """Run the machine unchanged for args.unchanged s; return (alarms, max statistic, stats)."""
    shadow = Shadow(params)
    shadow.set_clearances(params.upper_clearance, params.lower_clearance)
    chunk = 60.0
    alarms = 0
    top = 0.0
    sums = np.zeros(2)
    done = 0.0
    sim = Simulation(params)
    while done < args.unchanged - 1e-9:
        span = min(chunk, args.unchanged - done)
        n = int(round(span / SAMPLE_PERIOD))
        rows = np.empty((n, len(TICK_COLUMNS)))
        for k in range(n):
            sim.advance_to(done + (k + 1) * SAMPLE_PERIOD, rows[k])
        arrival, values = deliveries(rows, rng, args.noise, args.velocity_noise, args.drop,
                                     args.latency)
        record, _ = follow(shadow, arrival, values)
        status = shadow.status()
        if status.detection_time is not None:
            alarms += 1
            shadow.rebase(params)
            shadow.set_clearances(params.upper_clearance, params.lower_clearance)
        armed = record[:, 0] > shadow.settings.settle_time
        normalised = record[armed, 1] / shadow.options[O_INNOVATION_STD]
        normalised = normalised[np.isfinite(normalised)]
        sums += (normalised.size, float(np.dot(normalised, normalised)))
        top = max(top, float(np.nanmax(record[armed, 2])) if np.any(armed) else 0.0)
        done += span
    return alarms, top, sums[1] / max(sums[0], 1.0), shadow


def draw(path, cases, change_time, threshold):
    """Write the figure: innovation and statistic through each drift."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    figure, axes = pyplot.subplots(2, len(cases), figsize=(3.2 * len(cases), 5.0),
                                   sharex=True, squeeze=False)
    for column, (result, record) in enumerate(cases):
        # Only the shown span, 1 s before the change on: the start-up transient, far larger,
        # would otherwise set the innovation's axis and flatten the drift.
        keep = np.isfinite(record[:, 0]) & (record[:, 0] >= change_time - 1.0)
        t = record[keep, 0] - change_time
        innovation = 1e6 * record[keep, 1]
        top, bottom = axes[0, column], axes[1, column]
        top.plot(t, innovation, lw=0.5)
        reach = 1.1 * float(np.nanmax(np.abs(innovation)))
        top.set_ylim(-reach, reach)
        top.set_title(result['drift'], fontsize=9)
        bottom.semilogy(t, np.maximum(record[keep, 2], 1e-2), lw=0.8)
        bottom.axhline(threshold, color='r', lw=0.8, ls='--')
        for axis in (top, bottom):
            axis.axvline(0.0, color='k', lw=0.6, ls=':')
            axis.set_xlim(-1.0, t[-1])
        bottom.set_xlabel('t - change time [s]')
    axes[0, 0].set_ylabel('innovation [um]')
    axes[1, 0].set_ylabel('CUSUM statistic (threshold dashed)')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    pyplot.close(figure)


def main(argv=None):
    """Run the benchmark and print its numbers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--noise', type=float, default=5e-6, help='displacement noise [m]')
    parser.add_argument('--velocity-noise', type=float, default=5e-4,
                        help='baseplate velocity noise [m/s]')
    parser.add_argument('--drop', type=float, default=0.02,
                        help='probability that a value is lost')
    parser.add_argument('--latency', type=float, default=5e-3, help='largest latency [s]')
    parser.add_argument('--change-time', type=float, default=30.0, help='[s]')
    parser.add_argument('--horizon', type=float, default=12.0,
                        help='simulated seconds after the change at most [s]')
    parser.add_argument('--unchanged', type=float, default=1800.0,
                        help='simulated seconds of unchanged operation [s] (0: skip)')
    parser.add_argument('--cost-seconds', type=float, default=20.0)
    parser.add_argument('--seed', type=int, default=28)
    parser.add_argument('--figure', default=None, help='write the figure here (PNG)')
    parser.add_argument('--extra-seeds', type=int, nargs='*', default=[],
                        help='run the four drifts again with these seeds; print right/4')
    args = parser.parse_args(argv)
    params = ModelParameters()
    rng = np.random.default_rng(args.seed)
    warm_up(params)
    follower, simulator, ratio = cost_ratio(params, args.cost_seconds)
    print(f'cost per 1-kHz sample (medians over blocks): shadow {follower:.2f} us, '
          f'simulator {simulator:.2f} us, ratio {ratio:.3f}')
    threshold = Shadow(params).threshold
    print(f'threshold {threshold:.3f} (24 h between false alarms at variance <= 1.1)')
    cases = []
    right = 0
    for drift in drifts(params):
        result, record = drift_case(params, drift, args, rng)
        cases.append((result, record))
        right += result['right']
        delay = 'not detected' if result['delay'] is None else f'{result["delay"]:.4f} s'
        print(f'{result["drift"]}: delay {delay}, change estimated at '
              f'{result["change_estimate"]}, named {result["named"]} '
              f'({"right" if result["right"] else "wrong"}): {result["estimate"]}; '
              f'true {result["true"]:.6g}; stale samples {result["stale"]}')
        sys.stdout.flush()
    print(f'named right: {right} of {len(cases)}')
    for seed in args.extra_seeds:
        seed_rng = np.random.default_rng(seed)
        named = [drift_case(params, drift, args, seed_rng)[0] for drift in drifts(params)]
        print(f'seed {seed}: named right {sum(r["right"] for r in named)} of {len(named)} ('
              + ', '.join(f'{r["named"]} after {r["delay"]:.3f} s' if r['delay'] is not None
                          else 'not detected' for r in named) + ')')
        sys.stdout.flush()
    if args.figure:
        draw(args.figure, cases, args.change_time, threshold)
        print(f'figure: {args.figure}')
    if args.unchanged > 0.0:
        start = time.monotonic()
        alarms, top, variance, _ = unchanged_case(params, args, rng)
        print(f'unchanged {args.unchanged:g} s: {alarms} alarm(s), largest statistic '
              f'{top:.2f} (threshold {threshold:.2f}), whitened innovation variance '
              f'{variance:.4f} ({time.monotonic() - start:.0f} s wall)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
