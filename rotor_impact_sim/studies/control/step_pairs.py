"""What the step scenario allows a schedule of one pair per omega, on each plant.

The step scenario jumps between two omegas. A schedule, however its entries are chosen,
holds one pair (c_1, c_2) at each omega, so over this scenario it is a choice of two pairs:
`first` for the omega the scenario starts at, `second` for the other. This study runs every
such choice from the pair grid of the plants table on each plant, with omega known
STEP_DELAY after each step: the estimator's time to within 1 % of the scenario's steps
(docs/control.md, "Frequency estimate after a step"), where the controller's command then
waits for its next control period as well. The stops then move to the other pair at
max_rate, one move every control_period, as the controller moves them. No controller and no
estimator run. The kick a step gives depends on the timing within a period (a delay of
0.01 s does worse than one of 0.03 s), so the verdict is for this delay.

Per plant: how many choices meet the goal of the plants table there (a lower mean and a
lower worst window than the best fixed c_1 = c_2 and the best fixed pair chosen in hindsight
for that plant); over the plants: whether one choice meets it on all of them. A schedule is
one choice for every plant, so if none does, no schedule of one pair per omega wins the
step on all those plants: it would have to tell them apart.

    analyze control --step-pairs 'nominal,b x2,k_1 +10 %,k_1 -10 %'
"""

import copy
from dataclasses import dataclass
from multiprocessing import get_context
import os

import numpy as np

from rotor_impact_sim.control.settings import ControllerSettings
from rotor_impact_sim.studies.control.plants import best_fixed, PAIR_GRID, PLANTS, run_plants
from rotor_impact_sim.studies.control.scenario import (fixed_rows, scenario_parameters,
                                                       scenario_simulation, SCENARIOS, score,
                                                       step_times, TICK)

STEP_SCENARIO = 'step'
STEP_DELAY = 0.065  # s from a step to the stops' first move
CHOICE_PAIRS = tuple((a, b) for a in PAIR_GRID for b in PAIR_GRID)  # m: c_1 = c_2 included
SECTION = ('<!-- step pairs: written by `analyze control --step-pairs` -->',
           '<!-- /step pairs -->')


@dataclass(frozen=True)
class ChoiceRun:
    """The casing Y [m] and the pair in force [m] at every tick t [s] of one choice's run."""

    t: np.ndarray
    casing: np.ndarray
    clearance: np.ndarray


def two_levels(scenario):
    """Return (the omega the scenario starts at, the other) [rad/s], with its steps.

    Refuses (ValueError) a scenario whose omega is not constant between steps, or that
    takes more or fewer than two values: the study is about one pair per omega.
    """
    steps = step_times(scenario)
    times, omegas = scenario.times, scenario.omegas
    levels = list(dict.fromkeys(omegas))
    constant = all(a == b for k, (a, b) in enumerate(zip(omegas, omegas[1:]))
                   if times[k] != times[k + 1])
    if not steps or not constant or len(levels) != 2:
        raise ValueError(f"scenario '{scenario.name}': needs omega constant between steps and "
                         f'two values, got omegas {list(omegas)} at {list(times)} s')
    return levels[0], levels[1], steps


def _advance(sim, until, tick):
    """Integrate sim to `until` [s]; return (ticks, casing Y) at the ticks passed."""
    first = int(round(sim.t / tick)) + 1
    ticks = tick * np.arange(first, int(round(until / tick)) + 1)
    if ticks.size == 0:
        return ticks, np.empty(0)
    return ticks, sim.advance(ticks[-1], ticks).state[:, 0]


def _segments(sim, pairs, until, tick):
    """Run sim to `until` through (from time [s], pair) segments; return (t, Y, pair) parts."""
    parts = []
    for (_, pair), end in zip(pairs, [p[0] for p in pairs[1:]] + [until]):
        sim.set_clearances(*pair)
        t, y = _advance(sim, end, tick)
        parts.append((t, y, np.tile(pair, (t.size, 1))))
    return parts


def _moves(held, target, t_step, delay, settings):
    """Return the (from time [s], pair) a step puts in force: held for delay, then moving."""
    plan = [(t_step, held)]
    t = t_step + delay
    now, target = np.array(held, float), np.array(target, float)
    limit = settings.max_rate * settings.control_period
    while np.any(now != target):
        # The last move lands on target itself, not on a sum within an ulp of it.
        now = np.where(np.abs(target - now) <= limit, target,
                       now + np.clip(target - now, -limit, limit))
        plan.append((t, (float(now[0]), float(now[1]))))
        t += settings.control_period
    return plan


def choice_run(params, scenario, first, second, settings=None, delay=STEP_DELAY, tick=TICK,
               start=None):
    """Run the scenario with `first` at its starting omega and `second` at the other.

    params: the plant's ModelParameters; first, second: (c_1, c_2) [m]; delay [s]: from each
    step to the stops' first move; start: first_stretch's result for these params and
    `first`, to share among choices of the same first pair. Returns a ChoiceRun.
    """
    settings = settings or ControllerSettings()
    start_omega, other_omega, steps = two_levels(scenario)
    pair_for = {start_omega: tuple(first), other_omega: tuple(second)}
    if start is None:
        start = first_stretch(params, scenario, first, tick)
    sim, head = copy.deepcopy(start[0]), start[1]
    parts = [head]
    in_force = tuple(first)
    for index, t_step in enumerate(steps):
        until = steps[index + 1] if index + 1 < len(steps) else scenario.t_end
        omega = float(sim.excitation_frequency_now(t_step + 0.5 * tick))
        plan = [p for p in _moves(in_force, pair_for[omega], t_step, delay, settings)
                if p[0] < until]
        parts += _segments(sim, plan, until, tick)
        in_force = plan[-1][1]
    t, y, clearance = (np.concatenate([p[k] for p in parts]) for k in range(3))
    return ChoiceRun(t, y, clearance)


def first_stretch(params, scenario, first, tick=TICK):
    """Run up to the first step with `first`; return (the simulation, its (t, Y, pair))."""
    sim = scenario_simulation(params, scenario, first)
    t, y = _advance(sim, step_times(scenario)[0], tick)
    return sim, (t, y, np.tile(first, (t.size, 1)))


def _scores_for_first(job):
    """Score every second pair after one first pair (their runs share the first stretch)."""
    params, first, seconds, settings = job
    scenario = SCENARIOS[STEP_SCENARIO]
    start = first_stretch(params, scenario, first)
    scores = []
    for second in seconds:
        run = choice_run(params, scenario, first, second, settings, start=start)
        mean, worst, _ = score(run, scenario)
        scores.append((mean, worst))
    return scores


def run_study(plant_names, params=None, settings=None, pairs=CHOICE_PAIRS, processes=None):
    """Run every choice and the fixed settings on each plant.

    Returns {plant: {'choices': {(first, second): (mean, worst)}, 'fixed': {label: row}}},
    casing p2p [m]; the fixed rows are the plants table's own (plants.run_plants).
    """
    settings = settings or ControllerSettings()
    nominal = scenario_parameters(params)
    choice_jobs = [(plant, (PLANTS[plant].parameters(nominal), first, pairs, settings))
                   for plant in plant_names for first in pairs]
    processes = processes or os.cpu_count() or 1
    if processes > 1:
        with get_context('spawn').Pool(processes) as pool:
            choice_scores = pool.map(_scores_for_first, [j for _, j in choice_jobs])
    else:
        choice_scores = [_scores_for_first(j) for _, j in choice_jobs]
    table = run_plants(plant_names, (STEP_SCENARIO,), params, processes)
    result = {plant: {'choices': {}, 'fixed': {
        **fixed_rows(table[plant, STEP_SCENARIO]),
        **fixed_rows(table[plant, STEP_SCENARIO], pairs=True)}} for plant in plant_names}
    for (plant, (_, first, seconds, _)), scores in zip(choice_jobs, choice_scores):
        for second, value in zip(seconds, scores):
            result[plant]['choices'][(first, second)] = value
    return result


def goal(fixed):
    """Return (mean, worst) [m] a choice must stay below: the best fixed settings' least."""
    labels = best_fixed(fixed, False) + best_fixed(fixed, True)
    return (min(fixed[label]['mean'] for label in labels[0::2]),
            min(fixed[label]['worst'] for label in labels[1::2]))


def closest_choice(result):
    """Return (choice, excess): the choice whose largest ratio to a plant's goal is least.

    excess: that ratio (mean or worst over the goal's, the larger, on the plant where it is
    largest); below 1 the choice meets the goal on every plant.
    """
    goals = {plant: goal(entry['fixed']) for plant, entry in result.items()}
    choices = next(iter(result.values()))['choices']
    ratio = {choice: max(max(result[p]['choices'][choice][k] / goals[p][k] for k in (0, 1))
                         for p in result)
             for choice in choices}
    best = min(ratio, key=ratio.get)
    return best, ratio[best]


def section_markdown(result, seconds, processes):
    """Return the section 'What the step allows a schedule' of docs/control.md (lines)."""
    start_omega, other_omega, _ = two_levels(SCENARIOS[STEP_SCENARIO])
    count = len(next(iter(result.values()))['choices'])
    lines = [SECTION[0], '## What the step allows a schedule', '',
             'Generated by `analyze control --step-pairs` (rotor_impact_sim/control/'
             f'step_pairs.py) in {seconds:.0f} s on {processes} processes. A schedule holds one'
             f' pair at each omega, so over the step scenario it is a choice of two: `first` at'
             f' {start_omega:g} rad/s, `second` at {other_omega:g} rad/s. Every choice from'
             f' {_grid(PAIR_GRID)} mm each ({count} choices) is run on each plant, with omega'
             f' known {STEP_DELAY:g} s after each step (the estimate is within 1 % of it after'
             ' 0.060-0.064 s, above) and the stops then moved to the other pair at max_rate,'
             ' one move every control_period; no controller, no estimator. The kick of a step'
             ' depends on the timing within a period, so the verdict is for this delay.'
             ' The goal is that of the table above: a lower mean and a lower worst window than'
             ' the best fixed c_1 = c_2 and the best fixed pair for that plant. Casing p2p,'
             ' mean / worst 1-s window [mm].', '',
             '| plant | goal: below (mean; worst) | choices meeting it | the choice of least'
             ' worst window (first; second) |', '|---|---:|---:|---:|']
    for plant, entry in result.items():
        mean_goal, worst_goal = goal(entry['fixed'])
        meets = [c for c, (m, w) in entry['choices'].items() if m < mean_goal and w < worst_goal]
        best = min(entry['choices'], key=lambda c: entry['choices'][c][1])
        lines.append(f'| {plant} | {mean_goal * 1e3:.2f}; {worst_goal * 1e3:.2f} | '
                     f'{len(meets)} of {count} | {_pair(best[0])}; {_pair(best[1])}: '
                     f'{_mm(entry["choices"][best])} |')
    choice, excess = closest_choice(result)
    joint = ('meets the goal on all of them' if excess < 1.0 else
             f'is {(excess - 1.0) * 100:.1f} % over the goal on one of them')
    lines += ['', f'Over these {len(result)} plants the closest choice, {_pair(choice[0])} at'
              f' {start_omega:g} rad/s and {_pair(choice[1])} at {other_omega:g} rad/s, {joint}'
              ' (the largest ratio of its mean or worst window to that of the goal, over the'
              ' plants).' + ('' if excess < 1.0 else
                             ' So no schedule of one pair per omega wins the step on all of'
                             ' them, whatever the rule that picks its entries: it would have'
                             ' to tell the plants apart.'), '', SECTION[1]]
    return lines


def _grid(grid):
    return ', '.join(f'{c * 1e3:g}' for c in grid)


def _pair(pair):
    return f'{pair[0] * 1e3:g}/{pair[1] * 1e3:g}'


def _mm(scores):
    return f'{scores[0] * 1e3:.2f} / {scores[1] * 1e3:.2f}'
