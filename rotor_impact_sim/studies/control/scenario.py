"""Closed-loop scenarios without ROS: the controller core against the Simulation, tick by tick.

The same ClearanceController the node runs is fed the baseplate and casing samples at the
node's tick rate (1 kHz, the simulator's default publish_rate); its command takes effect one
tick later, as in the node, whose simulation thread has always integrated one tick ahead when
a command arrives (see the simulator's "Command latency"). Fixed clearances (and the inertia
regime) need no controller and run in one go, sampled at the same ticks.

Each configuration is scored by the casing p2p over a sliding window (1 s, moved in steps of
10 ms) over the scenario's evaluation span: its mean and its worst window.

    analyze control                     # every scenario -> docs/control.md, docs/figures/
    analyze control --scenarios ramp,step --docs /tmp/docs
"""

from collections import deque
from dataclasses import dataclass
import math
from multiprocessing import get_context
import os
from pathlib import Path

import numpy as np
from rotor_impact_sim.control.command_shaper import as_pair
from rotor_impact_sim.control.controller import ClearanceController
from rotor_impact_sim.control.schedule import ClearanceSchedule
from rotor_impact_sim.control.settings import ControllerSettings
from rotor_impact_sim.control.signals import P2P_WINDOW
from rotor_impact_sim.core.config import share_file
from rotor_impact_sim.core.model import excitation_phase, piecewise_linear_profile
from rotor_impact_sim.core.simulation import Simulation
from scipy.ndimage import maximum_filter1d, minimum_filter1d

TICK = 1e-3  # s: the simulator node's default publish period
P2P_STRIDE = 0.01  # s between the ends of two scored windows
FIXED_CLEARANCES = tuple(round(1e-3 * k, 6) for k in range(1, 21))  # m: 1-20 mm
# Every (c_1, c_2) of FIXED_CLEARANCES with c_1 != c_2: the fixed settings a schedule that
# sets the stops independently must also beat.
FIXED_PAIRS = tuple((a, b) for a in FIXED_CLEARANCES for b in FIXED_CLEARANCES if a != b)
SYMMETRIC_SCHEDULE = os.path.join('config', 'clearance_schedule_symmetric.yaml')
ES_START_OFFSETS = (-1e-4, -1e-5, 1e-5, 1e-4)  # m, from extremum_seeking.initial_clearance
ES_VARIANT_PREFIX = 'extremum_seeking, start '
ES_UNSCANNED = 'extremum_seeking without the scan'  # extremum_seeking.scan_step = 0
ES_SPREAD_GOAL = 0.1  # (largest - smallest mean over the starts) / their mean
LATER_COMMANDS = (2, 3)  # ticks from a state to its command's effect, beside the default 1
LATER_COMMAND_SUFFIX = ', command {} ticks later'
STEP_TOLERANCE = 0.01  # relative error of the omega estimate counted as tracking
FASTER_STOPS = 100.0  # max_rate times this: whether the rate limit makes a step's kick
FASTER_STOPS_LABEL = f'schedule, stops {FASTER_STOPS:g} times faster'
AFTER_STEP = 2.0  # s: windows ending this long after a step of omega are that step's


@dataclass(frozen=True)
class Scenario:
    """omega(t) through (time [s], omega [rad/s]) points, scored over evaluate = (from, to)."""

    name: str
    times: tuple
    omegas: tuple
    evaluate: tuple
    description: str

    @property
    def t_end(self):
        """End of the run [s]."""
        return float(self.evaluate[1])


SCENARIOS = {
    'ramp': Scenario(
        'ramp', (10.0, 70.0), (90.0, 160.0), (10.0, 70.0),
        'omega held at 90 rad/s for 10 s (start-up from rest, not scored), then ramping '
        'linearly to 160 rad/s over 60 s; scored over the ramp, t = 10-70 s'),
    'step': Scenario(
        'step', (20.0, 20.0, 40.0, 40.0), (105.0, 135.0, 135.0, 105.0), (10.0, 60.0),
        'omega 105 rad/s, a step to 135 rad/s at t = 20 s and back to 105 rad/s at t = 40 s; '
        'scored over t = 10-60 s'),
    'ramp_down': Scenario(
        'ramp_down', (10.0, 70.0), (160.0, 90.0), (10.0, 70.0),
        'the ramp the other way: 160 rad/s for 10 s, then down to 90 rad/s over 60 s; scored '
        'over t = 10-70 s'),
}


@dataclass
class Run:
    """Samples of one run at the ticks (SI units): time, casing Y, omega and what was set.

    clearance: (ticks, 2), c_1 and c_2 in force.
    """

    label: str
    t: np.ndarray
    casing: np.ndarray
    omega: np.ndarray
    clearance: np.ndarray
    estimate: np.ndarray
    impacts: int


@dataclass(frozen=True)
class Scored:
    """Only the scores of a run (casing p2p [m]: mean and worst window) and its impacts."""

    label: str
    mean: float
    worst: float
    worst_end: float
    impacts: int


def scenario_parameters(base=None):
    """Return the scenarios' model: base (default config/params.yaml), m_t = 25 kg, b_t = 0."""
    from rotor_impact_sim.core.config import load_model_parameters
    base = base if base is not None else load_model_parameters()
    return base.replace(impact_mass=25.0, coupling_damping=0.0)


def scenario_simulation(params, scenario, clearance):
    """Return a Simulation of params from rest at clearance [m], omega(t) the scenario's."""
    upper, lower = as_pair(clearance)
    sim = Simulation(params.replace(upper_clearance=upper, lower_clearance=lower))
    sim.set_excitation_profile(*piecewise_linear_profile(scenario.times, scenario.omegas))
    return sim


def run_fixed(params, scenario, clearance, label=None, tick=TICK):
    """Run the scenario with clearance [m] (c_1 = c_2, or a pair) throughout; return a Run."""
    sim = scenario_simulation(params, scenario, clearance)
    ticks = tick * np.arange(1, int(round(scenario.t_end / tick)) + 1)
    trajectory = sim.advance(scenario.t_end, ticks)
    omega = np.array([sim.excitation_frequency_now(t) for t in ticks])
    return Run(label or fixed_label(clearance), ticks, trajectory.state[:, 0], omega,
               np.tile(as_pair(clearance), (ticks.size, 1)), np.full(ticks.shape, math.nan),
               int(trajectory.onset_times.size))


def run_controlled(params, scenario, settings, schedule=None, label=None, tick=TICK,
                   initial_clearance=None, command_delay=1, controller=None):
    """Run the scenario closed loop, the controller updated at every tick; return a Run.

    controller: the ClearanceController to run (default: a new one of settings and schedule),
    for a caller that reads what it learnt or recorded.

    The simulator starts at initial_clearance [m] (c_1 = c_2 or a pair; default: the model
    parameters' c_1 and c_2), the controller is told so (as the node learns it from
    clearance/state), and each command takes effect command_delay ticks (default one, as in
    the node) after the state it answers.
    """
    if not (isinstance(command_delay, int) and command_delay >= 1):
        raise ValueError(f'command_delay must be a whole number of ticks >= 1, got '
                         f'{command_delay!r}')
    in_force = as_pair((params.upper_clearance, params.lower_clearance)
                       if initial_clearance is None else initial_clearance)
    sim = scenario_simulation(params, scenario, in_force)
    controller = controller or ClearanceController(settings, schedule)
    controller.start(in_force)
    count = int(round(scenario.t_end / tick))
    t = np.empty(count)
    casing = np.empty(count)
    omega = np.empty(count)
    clearance = np.empty((count, 2))
    estimate = np.full(count, math.nan)
    pending = deque()  # (the tick it takes effect at, command)
    impacts = 0
    for k in range(count):
        t_k = (k + 1) * tick
        trajectory = sim.advance(t_k)
        impacts += int(trajectory.onset_times.size)
        while pending and pending[0][0] <= k:
            command = pending.popleft()[1]
            if command != in_force:
                sim.set_clearances(*command)
                in_force = command
        y = float(trajectory.state[-1, 0])
        controller.observe(t_k, baseplate=float(trajectory.baseplate[-1, 0]), casing=y,
                           baseplate_rate=float(trajectory.baseplate[-1, 1]))
        command = controller.control(t_k)
        if command is not None:
            pending.append((k + command_delay, command))
        value = controller.estimator.estimate(t_k)
        t[k], casing[k], clearance[k] = t_k, y, in_force
        omega[k] = sim.excitation_frequency_now(t_k)
        if value is not None:
            estimate[k] = value
    return Run(label or settings.mode, t, casing, omega, clearance, estimate, impacts)


def sliding_p2p(t, y, window=P2P_WINDOW, stride=P2P_STRIDE, span=None):
    """Return (window end times [s], max - min of y over each window) within span."""
    lo, hi = span if span is not None else (t[0], t[-1])
    ends = np.arange(lo + window, hi + 1e-9, stride)
    left = np.searchsorted(t, ends - window - 1e-12, side='left')
    right = np.searchsorted(t, ends + 1e-12, side='right')
    widths = right - left
    if ends.size and widths.min() < 1:
        raise ValueError(f'the {window:g}-s window ending at {ends[np.argmin(widths)]:g} s '
                         'holds no sample')
    values = np.empty(ends.size)
    # A running max and min per window width, in C: a scored run has thousands of windows of
    # a thousand samples each, and the regular ticks give them one or two widths.
    for width in np.unique(widths):
        chosen = widths == width
        centre = left[chosen] + width // 2  # the filters' window [centre - width // 2, ...)
        values[chosen] = (maximum_filter1d(y, width)[centre]
                          - minimum_filter1d(y, width)[centre])
    return ends, values


def score(run, scenario):
    """Return (mean, worst, end of the worst window) over the scenario's sliding windows.

    mean, worst: casing p2p [m]; the end of the worst window: t [s].
    """
    ends, values = sliding_p2p(run.t, run.casing, span=scenario.evaluate)
    worst = int(np.argmax(values))
    return float(values.mean()), float(values[worst]), float(ends[worst])


def step_times(scenario):
    """Return the times [s] of the scenario's steps of omega (two breakpoints at one time)."""
    times = scenario.times
    return [float(a) for a, b in zip(times, times[1:]) if a == b]


def tracking_after_steps(run, scenario, tolerance=STEP_TOLERANCE):
    """Return, for each step of omega, how well the estimate followed it.

    Per step: the seconds until the estimate stays within tolerance (relative), and the
    largest relative error from 2 s after the step to the next step (or the end).
    """
    steps = step_times(scenario)
    results = []
    for index, t_step in enumerate(steps):
        until = steps[index + 1] if index + 1 < len(steps) else run.t[-1]
        after = (run.t > t_step) & (run.t < until)
        error = np.abs(run.estimate[after] - run.omega[after]) / run.omega[after]
        bad = ~(error <= tolerance)  # NaN (no estimate) counts as not tracking
        settle = (run.t[after][np.nonzero(bad)[0][-1]] - t_step) if bad.any() else 0.0
        later = run.t[after] >= t_step + 2.0
        results.append({'step_time_s': t_step, 'settling_time_s': float(settle),
                        'worst_error_after_2s': float(np.nanmax(error[later]))
                        if np.any(later) else math.nan})
    return results


def worst_after_steps(run, scenario, within=AFTER_STEP):
    """Return, per step of omega, (step time [s], worst casing p2p [m] just after it).

    Just after: the windows that end within `within` [s] after the step.
    """
    steps = step_times(scenario)
    result = []
    for t_step in steps:
        ends, values = sliding_p2p(run.t, run.casing, span=(t_step - P2P_WINDOW, t_step + within))
        result.append((t_step, float(values[ends > t_step].max())))
    return result


def scenario_omega(scenario, t):
    """Return the scenario's omega [rad/s] at t [s], as the model has it."""
    return float(excitation_phase(t, *piecewise_linear_profile(scenario.times,
                                                               scenario.omegas))[1])


def fixed_rows(rows, pairs=False):
    """Return the rows of fixed c_1 = c_2 (or, pairs=True, of fixed c_1 != c_2) settings."""
    return {k: v for k, v in rows.items()
            if k.startswith('fixed ') and ('/' in k) == bool(pairs)}


def fixed_label(clearance):
    """Return 'fixed 6 mm' for c_1 = c_2, 'fixed 3/15 mm' for (c_1, c_2)."""
    upper, lower = as_pair(clearance)
    if upper != lower:
        return f'fixed {upper * 1e3:g}/{lower * 1e3:g} mm'
    return f'fixed {upper * 1e3:g} mm'


def default_schedule(settings, path=None):
    """Read config/clearance_schedule.yaml (or path) with the settings' policy."""
    path = path or share_file(os.path.join('config', 'clearance_schedule.yaml'))
    return ClearanceSchedule.from_file(path, policy=settings.schedule_policy)


def configurations(settings=None):
    """Return the compared configurations: [(label, kind, argument)].

    kind 'controller' (argument: settings and a schedule file, None = the default), 'fixed'
    (c_1 = c_2 [m]) or 'fixed_pair' ((c_1, c_2) [m], kept as scores only: there are 380).
    """
    settings = settings or ControllerSettings()
    entries = [
        ('schedule', 'controller', (settings.replace(mode='schedule'), None)),
        ('schedule, cliff_aware reading', 'controller',
         (settings.replace(mode='schedule', schedule_policy='cliff_aware'), None)),
        ('schedule, c_1 = c_2', 'controller',
         (settings.replace(mode='schedule'), SYMMETRIC_SCHEDULE)),
        ('extremum_seeking', 'controller', (settings.replace(mode='extremum_seeking'), None)),
    ]
    # Without its opening scan extremum seeking is sensitive to where it starts (multi-stable
    # impact regimes): the same run from starts 0.01-0.1 mm off, with the scan and without it,
    # shows how much of its numbers is luck.
    seeking = settings.replace(mode='extremum_seeking')
    unscanned = seeking.replace(extremum_seeking_scan_step=0.0)
    entries.append((ES_UNSCANNED, 'controller', (unscanned, None)))
    for offset in ES_START_OFFSETS:
        start = settings.extremum_seeking_initial_clearance + offset
        if not settings.min_clearance <= start <= settings.max_clearance:
            continue
        for prefix, base in ((ES_VARIANT_PREFIX, seeking), (f'{ES_UNSCANNED}, start ', unscanned)):
            entries.append((f'{prefix}{start * 1e3:g} mm', 'controller',
                            (base.replace(extremum_seeking_initial_clearance=start), None)))
    # A command a tick or two later (the real twin's processes take 1-3 ms) shows what else
    # of the numbers a multi-stable regime leaves to chance.
    for delay in LATER_COMMANDS:
        for label, base in (('schedule', settings.replace(mode='schedule')),
                            ('extremum_seeking', seeking)):
            entries.append((f'{label}{LATER_COMMAND_SUFFIX.format(delay)}', 'controller',
                            (base, None, delay)))
    # The stops moving 100 times faster than max_rate (2 m/s, no real actuator): what is left
    # of a kick after a step of omega is not the rate limit's doing.
    entries.append((FASTER_STOPS_LABEL, 'controller',
                    (settings.replace(mode='schedule',
                                      max_rate=settings.max_rate * FASTER_STOPS), None)))
    entries += [
        ('inertia', 'fixed', settings.inertia_clearance),
    ]
    entries += [(fixed_label(c), 'fixed', c) for c in FIXED_CLEARANCES]
    entries += [(fixed_label(c), 'fixed_pair', c) for c in FIXED_PAIRS]
    return entries


def _run_one(job):
    params, scenario, label, kind, argument, schedule_path = job
    if kind == 'fixed':
        return run_fixed(params, scenario, argument, label)
    if kind == 'fixed_pair':
        run = run_fixed(params, scenario, argument, label)
        return Scored(run.label, *score(run, scenario), run.impacts)
    settings, own_schedule, *delay = argument
    schedule = None
    if settings.mode == 'schedule':
        path = share_file(own_schedule) if own_schedule is not None else schedule_path
        schedule = default_schedule(settings, path)
    return run_controlled(params, scenario, settings, schedule, label,
                          command_delay=delay[0] if delay else 1)


def run_scenarios(names=tuple(SCENARIOS), params=None, settings=None, schedule_path=None,
                  processes=None):
    """Run every configuration on every named scenario; return {name: [Run, ...]}."""
    params = scenario_parameters(params)
    jobs = [(params, SCENARIOS[name], label, kind, argument, schedule_path)
            for name in names for label, kind, argument in configurations(settings)]
    processes = processes or os.cpu_count() or 1
    if processes > 1:
        with get_context('spawn').Pool(processes) as pool:
            runs = pool.map(_run_one, jobs, chunksize=1)
    else:
        runs = [_run_one(job) for job in jobs]
    results = {name: [] for name in names}
    for job, run in zip(jobs, runs):
        results[job[1].name].append(run)
    return results


def summary(results):
    """Return {scenario: {label: {'mean': m, 'worst': m, 'impacts': n}}} and the verdicts."""
    table = {}
    for name, runs in results.items():
        scenario = SCENARIOS[name]
        table[name] = {}
        for run in runs:
            mean, worst, worst_end = ((run.mean, run.worst, run.worst_end)
                                      if isinstance(run, Scored) else score(run, scenario))
            table[name][run.label] = {
                'mean': mean, 'worst': worst, 'impacts': run.impacts, 'worst_end_s': worst_end,
                'worst_end_omega_rad_s': scenario_omega(scenario, worst_end)}
    verdicts = {}
    if 'ramp' in table:
        ramp = table['ramp']
        schedule = ramp['schedule']

        def beats(row):
            return schedule['mean'] < row['mean'] and schedule['worst'] < row['worst']

        for key in ('', '_pair'):
            fixed = fixed_rows(ramp, pairs=bool(key))
            best_mean = min(fixed, key=lambda k: fixed[k]['mean'])
            best_worst = min(fixed, key=lambda k: fixed[k]['worst'])
            verdicts[f'best_fixed{key}_mean'] = best_mean
            verdicts[f'best_fixed{key}_worst'] = best_worst
            # Strictly: below the best fixed mean and below the best fixed worst window, which
            # may belong to two different settings; then, every fixed setting beaten in both.
            verdicts[f'schedule_beats_best_fixed{key}'] = bool(
                schedule['mean'] < fixed[best_mean]['mean']
                and schedule['worst'] < fixed[best_worst]['worst'])
            verdicts[f'fixed{key}_not_dominated_by_schedule'] = [
                k for k, v in fixed.items() if not beats(v)]
        seekers = seeker_rows(ramp)
        for key, rows in (('', seekers), ('_without_scan', seeker_rows(ramp, scanned=False))):
            means = [v['mean'] for v in rows.values()]
            verdicts[f'extremum_seeking_spread{key}'] = (max(means) - min(means)) / (
                sum(means) / len(means))
        verdicts['extremum_seeking_beats_inertia'] = bool(
            ramp['extremum_seeking']['mean'] < ramp['inertia']['mean']
            and ramp['extremum_seeking']['worst'] < ramp['inertia']['worst'])
        verdicts['extremum_seeking_not_beating_inertia'] = [
            k for k, v in seekers.items()
            if not (v['mean'] < ramp['inertia']['mean']
                    and v['worst'] < ramp['inertia']['worst'])]
    return table, verdicts


def seeker_rows(rows, scanned=True):
    """Return the rows of extremum seeking from its several starts, with the scan or without."""
    return {k: v for k, v in rows.items() if k.startswith('extremum_seeking')
            and k.startswith(ES_UNSCANNED) != scanned and not is_later_command(k)}


def is_later_command(label):
    """Whether a configuration's label is of a run with its commands LATER_COMMANDS late."""
    return any(label.endswith(LATER_COMMAND_SUFFIX.format(delay)) for delay in LATER_COMMANDS)


def write_numbers(results, out):
    """Write each run's samples (.npz) into out (the fixed pairs have their scores only)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, runs in results.items():
        runs = [run for run in runs if isinstance(run, Run)]  # Scored: in summary.json
        np.savez_compressed(
            out / f'{name}.npz', labels=np.array([r.label for r in runs]),
            t=runs[0].t, omega=runs[0].omega, casing=np.array([r.casing for r in runs]),
            clearance=np.array([r.clearance for r in runs]),
            estimate=np.array([r.estimate for r in runs]))
