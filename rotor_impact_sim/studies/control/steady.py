"""Steady speeds: omega held from rest, the controller against the best fixed pair in hindsight.

For each omega of the set and each plant of the plants table (control/plants.py), omega is held
for HOLD s from rest and the mean casing p2p over the sliding 1-s windows of SCORED is scored,
for the controller with refinement.mode search, the same without refinement (the default:
schedule alone, adapted), and every fixed pair (c_1, c_2) of the plants' pair grid, c_1 = c_2
included. The best fixed pair is chosen in hindsight, per plant and omega. Also reported,
from the refinement's own record: the settling time (from the start of the run to the search
converging), the probing cost (the mean p2p of the windows that end during the search) and
the number of probes and escapes.

    analyze control --steady all                   # -> the 'Steady speeds' section
    analyze control --steady nominal --steady-omegas 117,123
"""

from dataclasses import dataclass
import math
from multiprocessing import get_context

import numpy as np
from rotor_impact_sim.control.controller import ClearanceController
from rotor_impact_sim.control.refine import HOLDING
from rotor_impact_sim.control.settings import ControllerSettings
from rotor_impact_sim.studies.control.plants import PAIR_GRID, PLANTS
from rotor_impact_sim.studies.control.scenario import (default_schedule, fixed_label,
                                                       run_controlled, run_fixed, Scenario,
                                                       scenario_parameters, score, sliding_p2p)

STEADY_OMEGAS = (65.0, 95.0, 105.0, 117.0, 129.0, 150.0, 180.0)  # rad/s
HOLD = 100.0  # s, from rest
SCORED = (70.0, 100.0)  # s: after the search (settling times below)
GRID_PAIRS = tuple((a, b) for a in PAIR_GRID for b in PAIR_GRID)  # c_1 = c_2 included
GOAL = 1.2  # the controller's mean at most this times the best fixed pair's
CONTROLLERS = (('refinement search', {'refinement_mode': 'search'}),
               ('refinement off', {'refinement_mode': 'off'}))


def steady_scenario(omega: float) -> Scenario:
    """Return the scenario: omega [rad/s] from rest for HOLD s, scored over SCORED."""
    return Scenario(f'steady {omega:g}', (0.0,), (float(omega),), SCORED,
                    f'omega {omega:g} rad/s held for {HOLD:g} s from rest; scored over '
                    f't = {SCORED[0]:g}-{SCORED[1]:g} s')


@dataclass(frozen=True)
class SteadyRow:
    """The scores of one run (casing p2p [m]) and, for a controller, its refinement record."""

    label: str
    mean: float
    settled_s: float = math.nan  # t the search converged [s]; nan: it did not
    probing_mean: float = math.nan  # mean p2p of the windows ending during the search [m]
    probing_span: tuple = (math.nan, math.nan)  # (start, end) of the search [s]
    schedule_p2p: float = math.nan  # the scheduled pair's p2p, measured by the search [m]
    probes: int = 0
    escapes: int = 0


class _Recording(ClearanceController):
    """The controller, noting when its search starts and converges."""

    search_started = None
    search_ended = None

    def control(self, t):
        command = super().control(t)
        refiner = self.refiner
        if refiner is not None:
            if refiner.active and self.search_started is None:
                self.search_started = t
            if refiner.phase == HOLDING and self.search_ended is None:
                self.search_ended = t
        return command


def _run_one(job):
    params, omega, label, kind, argument = job
    scenario = steady_scenario(omega)
    if kind == 'fixed':
        run = run_fixed(params, scenario, argument, label)
        return SteadyRow(label, score(run, scenario)[0])
    settings = ControllerSettings().replace(**argument)
    schedule = default_schedule(settings)
    controller = _Recording(settings, schedule)
    run = run_controlled(params, scenario, settings, schedule, label, controller=controller)
    started, ended = controller.search_started, controller.search_ended
    row = {'label': label, 'mean': score(run, scenario)[0]}
    if controller.refiner is not None and started is not None:
        until = ended if ended is not None else HOLD
        ends, values = sliding_p2p(run.t, run.casing, span=(max(started - 1.0, 0.0), until))
        during = values[ends >= started]
        row.update(settled_s=math.nan if ended is None else ended,
                   probing_mean=float(during.mean()) if during.size else math.nan,
                   probing_span=(started, until), probes=controller.refiner.probes,
                   schedule_p2p=controller.refiner.reference_p2p,
                   escapes=controller.refiner.escapes_total)
    return SteadyRow(**row)


def jobs(plant_names, omegas, params=None):
    """Return the runs: (plant, omega, job) for every plant x omega x configuration."""
    nominal = scenario_parameters(params)
    entries = [(label, 'controller', changes) for label, changes in CONTROLLERS]
    entries += [(fixed_label(pair), 'fixed', pair) for pair in GRID_PAIRS]
    return [(plant, omega, (PLANTS[plant].parameters(nominal), omega, label, kind, argument))
            for plant in plant_names for omega in omegas for label, kind, argument in entries]


def run_steady(plant_names=tuple(PLANTS), omegas=STEADY_OMEGAS, params=None, processes=1):
    """Run every configuration; return {(plant, omega): {label: SteadyRow}}."""
    work = jobs(plant_names, omegas, params)
    if processes > 1:
        with get_context('spawn').Pool(processes) as pool:
            rows = pool.map(_run_one, [job for _, _, job in work], chunksize=4)
    else:
        rows = [_run_one(job) for _, _, job in work]
    table = {}
    for (plant, omega, _), row in zip(work, rows):
        table.setdefault((plant, omega), {})[row.label] = row
    return table


def best_fixed(rows):
    """Return the label of the fixed pair of least mean."""
    fixed = {k: v for k, v in rows.items() if k.startswith('fixed ')}
    return min(fixed, key=lambda k: fixed[k].mean)


SECTION = ('<!-- steady: written by `analyze control --steady` -->', '<!-- /steady -->')


def section_markdown(table, seconds, processes, schedule_means=None):
    """Return the 'Steady speeds' section of docs/control.md (lines)."""
    lines = [SECTION[0], '## Steady speeds', '',
             'Generated by `analyze control --steady all` '
             '(rotor_impact_sim/studies/control/steady.py):'
             f' {len(table)} plant x omega cases, {sum(len(r) for r in table.values())} runs in'
             f' {seconds:.0f} s on {processes} processes. Omega is held for {HOLD:g} s from rest'
             f' and the mean casing p2p over the 1-s windows of t = {SCORED[0]:g}-{SCORED[1]:g}'
             ' s is scored. "controller": the controller with refinement.mode search;'
             ' "refinement off": the same with refinement.mode off, the default (the adapted'
             ' schedule alone). The best'
             ' fixed pair is chosen in hindsight per plant and omega from'
             f' {", ".join(f"{c * 1e3:g}" for c in PAIR_GRID)} mm for each stop'
             f' ({len(GRID_PAIRS)} pairs, c_1 = c_2 included). Goal: the controller at most'
             f' {GOAL:g} x the best fixed pair. "settled": t at which the search converged;'
             ' "probing": the mean p2p of the windows that end between the start of the search'
             " and its convergence, against the scheduled pair's as the search measured it"
             ' first; probes / escapes: as counted by the search.', '',
             '| plant | omega [rad/s] | controller [mm] | refinement off [mm] | best fixed pair'
             ' [mm] | ratio | settled [s] | probing (schedule) [mm] | probes / escapes | goal |',
             '|---|---:|---:|---:|---:|---:|---:|---:|---:|:---:|']
    met = 0
    ratios = []
    for (plant, omega), rows in table.items():
        controller = rows['refinement search']
        best = best_fixed(rows)
        ratio = controller.mean / rows[best].mean
        ratios.append(ratio)
        ok = ratio <= GOAL
        met += ok
        settled = '-' if math.isnan(controller.settled_s) else f'{controller.settled_s:.1f}'
        probing = ('-' if math.isnan(controller.probing_mean)
                   else f'{controller.probing_mean * 1e3:.2f}'
                   f' ({controller.schedule_p2p * 1e3:.2f})')
        lines.append(
            f'| {plant} | {omega:g} | {controller.mean * 1e3:.3f} |'
            f' {rows["refinement off"].mean * 1e3:.3f} |'
            f' {rows[best].mean * 1e3:.3f} ({best.replace("fixed ", "").replace(" mm", "")}) |'
            f' {ratio:.2f} | {settled} | {probing} | {controller.probes} / {controller.escapes} |'
            f' {"yes" if ok else "NO"} |')
    lines += ['', f'The goal is met in {met} of {len(table)} cases; the largest ratio is'
              f' {max(ratios):.2f}, the median {float(np.median(ratios)):.2f}.', '']
    return lines + REFINEMENT_EXPLAINED + [SECTION[1]]


# Fixed text: how the search works and the workflow around it; the numbers are the table's.
REFINEMENT_EXPLAINED = [
    '### The search at a steady omega', '',
    "The mode 'schedule' refines its own pair (setting refinement.mode = search;"
    " 'off', the default, gives the schedule alone); control/refine.py, SteadyRefiner:", '',
    '- Once omega has stayed within refinement.omega_band = 1 rad/s for refinement.settle_time'
    ' = 20 s, the stops are at the scheduled pair and the adaptation has converged where it'
    " measures (its free-response readings need the schedule's stops), the scheduled pair is"
    " measured (the reference), then a scan: the pairs of the scheduled pair's line (its"
    ' larger stop kept, the other at 2-8 mm, nearest first, nothing beyond a violent one) and'
    ' of the diagonal c_1 = c_2 at 2-8 mm, until one wins (the best pair can lie far from the'
    ' scheduled one, with every pair between them worse: 6/6 against 1/17 mm at 105 rad/s);'
    ' then a compass search from it: the best pair so far +/-'
    ' refinement.step = 1 mm on one stop, each probe held for refinement.transient = 0.5 s and'
    ' measured over refinement.window = 2 s, taken if its p2p is lower by refinement.margin ='
    ' 3 %; a move that won is tried again twice as long (up to 4 mm), the step halves after a'
    ' round without a winner, and below refinement.min_step = 0.5 mm the best is held (and'
    ' watched). A probe that cannot win any more (max - min only grows as the window fills)'
    ' is dropped after a quarter of its window. When omega leaves the band the schedule takes'
    ' over again. The stops always move through the actuator model, at max_rate. Why 20 s:'
    ' with 3 s, the search ran during the holds of the scenarios above and lost the step on'
    ' every plant in its mean or worst window (nominal: 1.70 / 7.96 against 1.49 / 7.17 mm)'
    ' and the ramp on k_1 -10 % (worst window 7.09 against 4.75 mm: probing during the 10-s'
    ' hold at 90 rad/s), from runs outside this report; with 20 s it never starts in them.',
    '- Coexisting branches: the impact regimes are multi-stable, and coming back to a pair'
    ' need not bring back the branch measured there. A probe whose running p2p passes'
    " refinement.lost_ratio = 1.3 x the best's and the scheduled pair's is violent: it is"
    ' dropped at once, never tried again in that visit, nor anything beyond it on its line, and'
    ' the best pair is confirmed. A confirmation (after every failed round, and all along while'
    ' holding) that finds the machine violent at the best pair sends the stops back through the'
    ' scheduled pair, whose branch the search started from, then through the pair the best was'
    ' reached from when it was taken, and back (an escape; a lost scheduled pair is left'
    ' through stops the body cannot reach); a best pair'
    ' lost without a violent probe just before is itself given up for the pair taken before'
    ' it. After refinement.max_escapes = 3 escapes in a visit the search holds its best'
    ' without probing, and if that too is lost it commands the schedule until omega moves.'
    ' So a violent branch that probing enters is left within the rest of the scan or a round,'
    ' a confirmation and an escape, every move counted across the whole actuator range: 89 s'
    ' with the defaults (RefinerSettings.bound; most of it windows that a violent branch cuts'
    ' short),'
    ' at most max_escapes + 1 times a visit. test/test_refine.py checks that bound on a'
    ' synthetic machine with two branches and hysteresis.',
    '- Learning: each pair taken and each converged search is kept per omega (LearnedPairs);'
    ' at the next visit within refinement.omega_band of a learned omega the learned pair is'
    ' tried first, and the search goes on from it with the smallest step. The node keeps them'
    ' across runs in learned_schedule_file (read at start-up, rewritten within a second of a'
    ' change and at the end) as YAML that the schedule reader also reads: omega,'
    ' upper_clearance, lower_clearance, the measured casing_p2p and schedule_casing_p2p, and'
    ' the resonance shift the adaptation applied.',
    '', '### Robust by default, optimal once identified', '',
    'The shipped schedule is robust: chosen for the model and seven variants of it, it gives'
    ' up steady p2p on any one machine to stand where they all do well. The search above'
    ' recovers part of that on the machine itself, by trying. When the machine has been'
    ' identified, the schedule can be made for it instead:', '',
    '1. record a calibration run and fit the model to it: `rotor-impact-twin --params'
    ' config/calibration_run.yaml --duration 60 --bag calibration_run --no-controller`, then'
    ' `analyze calibrate calibration_run --out fitted.yaml` (docs/calibration.md: k_1, b, k_t'
    ' and m_t to within a fraction of a per cent on the twin);',
    '2. compute the pairs of that model: `analyze optimal --params fitted.yaml'
    ' --independent-stops --schedule fitted_schedule.yaml` (the model alone, without'
    ' --robust-to: the machine is now known; about 75 s on 2 cores);',
    '3. run the controller with it: `schedule_file:=fitted_schedule.yaml` (and'
    ' `learned_schedule_file:=learned.yaml` to keep what the search still finds on top).',
    '',
    "The search then starts from the fitted model's own optimum rather than from the robust"
    ' pair.',
    '']
