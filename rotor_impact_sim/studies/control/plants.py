"""The controller on plants that are not its model: the scenarios with perturbed parameters.

The default controller is computed for the nominal model (config/clearance_schedule.yaml from
the default parameters, m_t = 25 kg, b_t = 0) and never reads the plant's parameters; each
plant here changes one parameter of the simulated twin. Per plant and scenario it is scored
against the fixed settings chosen in hindsight for that plant: the best c_1 = c_2 and the best
pair (c_1, c_2), each by mean and by worst window, from the grids below (coarser for the
pairs than `analyze control`'s 1-20 mm every 1 mm, to keep the run a few minutes on 2 cores).

    analyze control --plants all        # -> the 'Plants that are not the model' section
    analyze control --plants 'k_1 +10 %,b x2' --scenarios ramp
"""

from dataclasses import dataclass
from multiprocessing import get_context
import os

from rotor_impact_sim.control.settings import ControllerSettings
from rotor_impact_sim.core.config import read_text_file
from rotor_impact_sim.studies.control.scenario import (default_schedule, fixed_label,
                                                       run_controlled, run_fixed,
                                                       scenario_parameters, SCENARIOS, score,
                                                       Scored)


@dataclass(frozen=True)
class Plant:
    """A plant: the scenarios' model with some parameters multiplied by factors."""

    name: str
    factors: tuple  # ((model parameter name, factor), ...)

    def parameters(self, nominal):
        """Return the nominal ModelParameters with this plant's factors applied."""
        return nominal.scaled(**dict(self.factors))


PLANTS = {plant.name: plant for plant in (
    Plant('nominal', ()),
    Plant('k_1 +10 %', (('suspension_stiffness', 1.10),)),
    Plant('k_1 -10 %', (('suspension_stiffness', 0.90),)),
    Plant('k_t +15 %', (('coupling_stiffness', 1.15),)),
    Plant('k_t -15 %', (('coupling_stiffness', 0.85),)),
    Plant('m_t +15 %', (('impact_mass', 1.15),)),
    Plant('m_t -15 %', (('impact_mass', 0.85),)),
    Plant('b x2', (('suspension_damping', 2.0),)),
)}

SYMMETRIC_GRID = tuple(round(1e-3 * k, 6) for k in range(1, 21))  # m: 1-20 mm, every 1 mm
PAIR_GRID = tuple(round(1e-3 * k, 6) for k in (1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20))  # m
PAIRS = tuple((a, b) for a in PAIR_GRID for b in PAIR_GRID if a != b)

# The controllers compared on every plant: (label, settings changes from the defaults).
CONTROLLERS = (
    ('default controller', {}),
    ('schedule, not adaptive', {'schedule_adaptation': 'off'}),
)


def _run_one(job):
    params, scenario, label, kind, argument = job
    if kind == 'controller':
        settings = ControllerSettings().replace(**argument)
        run = run_controlled(params, scenario, settings, default_schedule(settings), label)
    else:
        run = run_fixed(params, scenario, argument, label)
    return Scored(run.label, *score(run, scenario), run.impacts)


def jobs(plant_names, scenario_names, params=None):
    """Return the runs to make: (plant, scenario, job) for every plant x scenario x setting."""
    nominal = scenario_parameters(params)
    entries = [(label, 'controller', changes) for label, changes in CONTROLLERS]
    entries += [(fixed_label(c), 'fixed', c) for c in SYMMETRIC_GRID + PAIRS]
    return [(plant, name, (PLANTS[plant].parameters(nominal), SCENARIOS[name], label, kind,
                           argument))
            for plant in plant_names for name in scenario_names
            for label, kind, argument in entries]


def run_plants(plant_names=tuple(PLANTS), scenario_names=tuple(SCENARIOS), params=None,
               processes=None):
    """Run every setting on every plant and scenario; return {(plant, scenario): {label: row}}.

    row: {'mean': m, 'worst': m, 'worst_end_s': s, 'impacts': n}.
    """
    work = jobs(plant_names, scenario_names, params)
    processes = processes or os.cpu_count() or 1
    if processes > 1:
        with get_context('spawn').Pool(processes) as pool:
            scored = pool.map(_run_one, [job for _, _, job in work], chunksize=4)
    else:
        scored = [_run_one(job) for _, _, job in work]
    table = {}
    for (plant, name, _), row in zip(work, scored):
        table.setdefault((plant, name), {})[row.label] = {
            'mean': row.mean, 'worst': row.worst, 'worst_end_s': row.worst_end,
            'impacts': row.impacts}
    return table


def best_fixed(rows, pairs):
    """Return the labels of the best fixed setting by mean and by worst window.

    pairs: False for c_1 = c_2, True for c_1 != c_2.
    """
    fixed = {k: v for k, v in rows.items() if k.startswith('fixed ') and ('/' in k) == pairs}
    return (min(fixed, key=lambda k: fixed[k]['mean']),
            min(fixed, key=lambda k: fixed[k]['worst']))


def verdict(rows, label='default controller'):
    """Return (beats the best c_1 = c_2, beats the best pair): mean and worst both lower."""
    row = rows[label]
    answers = []
    for pairs in (False, True):
        by_mean, by_worst = best_fixed(rows, pairs)
        answers.append(row['mean'] < rows[by_mean]['mean']
                       and row['worst'] < rows[by_worst]['worst'])
    return tuple(answers)


SECTION_START = '<!-- plants: written by `analyze control --plants` -->'
SECTION_END = '<!-- /plants -->'


def section_markdown(table, seconds, processes):
    """Return the 'Plants that are not the model' section of docs/control.md (lines)."""
    plants = list(dict.fromkeys(plant for plant, _ in table))
    names = list(dict.fromkeys(name for _, name in table))
    lines = [SECTION_START, '## Plants that are not the model', '',
             'Generated by `analyze control --plants all` '
             '(rotor_impact_sim/studies/control/plants.py):'
             f' {len(table)} plant x scenario cases, {sum(len(r) for r in table.values())} runs'
             f' in {seconds:.0f} s on {processes} processes. Each plant changes one parameter'
             ' of the twin; the controller is always the default one, computed for the nominal'
             " model (config/clearance_schedule.yaml) and never told the plant's parameters."
             ' The fixed settings are chosen in hindsight for each plant and scenario: c_1 = c_2'
             f' from {_grid_text(SYMMETRIC_GRID)} mm, pairs c_1 != c_2 from'
             f' {_grid_text(PAIR_GRID)} mm each ({len(PAIRS)} pairs; coarser than the 1-mm grid'
             ' of the tables above, so a finer grid could find a slightly better pair). Numbers:'
             ' casing p2p, mean / worst 1-s window [mm]. "goal": the default controller below'
             ' the best c_1 = c_2 and the best pair in both the mean and the worst window.', '',
             '| plant | scenario | default controller | schedule, not adaptive | best c_1 = c_2:'
             ' mean; worst | best pair: mean; worst | goal |',
             '|---|---|---:|---:|---:|---:|:---:|']
    met = 0
    for plant in plants:
        for name in names:
            rows = table.get((plant, name))
            if rows is None:
                continue
            symmetric, pair = verdict(rows)
            met += symmetric and pair
            cells = [_pair_text(rows[label]) for label, _ in CONTROLLERS]
            for pairs in (False, True):
                by_mean, by_worst = best_fixed(rows, pairs)
                cells.append(f'{rows[by_mean]["mean"] * 1e3:.2f} ({_short(by_mean)});'
                             f' {rows[by_worst]["worst"] * 1e3:.2f} ({_short(by_worst)})')
            goal = 'yes' if symmetric and pair else (
                'NO' if not (symmetric or pair) else
                ('NO (pair)' if symmetric else 'NO (c_1 = c_2)'))
            lines.append(f'| {plant} | {name} | ' + ' | '.join(cells) + f' | {goal} |')
    lines += ['', f'The goal is met in {met} of {len(table)} cases.', '']
    return lines + ADAPTATION_EXPLAINED + [SECTION_END]


# Fixed text: the design and what the runs above show; the numbers quoted here that are not
# in the table come from runs this command does not repeat, and say so.
ADAPTATION_EXPLAINED = [
    '### The adaptive schedule', '',
    "The default mode 'schedule' is made adaptive (setting schedule_adaptation = omega_shift,"
    " the default; 'off' gives the schedule as computed) rather than a new mode: the"
    " correction is zero on the model's own plant (the nominal rows equal the non-adaptive"
    ' ones), so it costs nothing where the schedule is right, and the node and its users keep'
    ' the mode they know. How it works (control/adaptation.py, ResonanceShiftEstimator):',
    '',
    "- The schedule file holds, per entry, the model's casing p2p without stop contact"
    ' (no_stop_casing_p2p). Below the resonance it rises steeply with omega (1.8 -> 18.5 mm'
    ' over 60-108 rad/s). Where the schedule leaves the body free in the model (60-92 rad/s:'
    " 7-10/17 mm), the measured casing p2p p at omega (the estimator's, from the baseplate) reads"
    " as the model's omega_p = P^-1(p) on that rising branch, and shift = omega - omega_p: > 0"
    " when the plant's resonance is higher. The schedule is then read at omega - shift. One"
    " parameter; the controller never sees the plant's parameters.",
    '- A window counts only if the clearances did not move and omega stayed within'
    " adaptation.omega_band = 2 rad/s over it (the schedule's entry spacing; the 1.17"
    ' rad/s/s ramps pass, a step does not), and p lies within the branch.',
    "- adaptation.time_constant = 2 s: the low-pass of the estimate; the ramp's 10-s hold at"
    ' 90 rad/s is 5 time constants, and the beat of the start-up from rest is averaged.'
    ' adaptation.max_shift = 10 rad/s: twice the 5.1 rad/s by which k_1 +10 % moves the'
    ' resonance. adaptation.deadzone = 1.5 rad/s: an estimate within it is not applied; the'
    " nominal ramp's start-up from rest reads up to 1.11 rad/s, and the schedule's entries"
    ' are 2 rad/s apart. The estimate is applied once settled (moved by less than half the'
    ' deadzone for a time constant): applying it moves where the schedule is read, and for a'
    ' plant with its resonance lower that is into the impacting entries, which ends the free'
    ' response it is measured from (applied at once, with the schedule of the model alone,'
    ' k_1 -10 % stopped at -2 rad/s and its ramp worst window rose to 11.7 mm).',
    '- Only rising branches: above the resonance (156-190 rad/s) the free p2p is ten times'
    " flatter and the model's 1/2-mm pair there barely stays free; k_1 +10 % read there as"
    ' -10 rad/s, the wrong sign.',
    '',
    'What the schedule and the adaptation each do:',
    '',
    '- The schedule is designed for the model and for variants of it with the parameters of'
    ' these plants (see "The schedule: two stops set independently" above), so this table is'
    ' also the test of that choice; the schedule computed for the model alone (`analyze'
    ' optimal --independent-stops` without `--robust-to`) met the goal in 12 of these 24'
    ' cases: m_t -15 % then failed all three scenarios (ramp 3.38 / 16.06 mm, ramp down'
    ' 3.37 / 16.53 mm: at 94-101 rad/s the one-sided pair 3/15 and 1/14 mm falls into a'
    ' violent regime on that plant), and the ramp down failed on k_1 +10 % (3.99 / 16.57 mm).'
    ' Both sets of runs are outside this table and are not repeated here.',
    '- With that schedule the adaptation matters less, but still wins a case: on k_1 -10 %'
    ' it takes the ramp from 1.69 / 8.63 mm to 1.37 / 4.75 mm (the best pair: 7.32 mm). On'
    ' k_1 +10 % and b x2 the ramp meets the goal without it and it costs a little there'
    ' (k_1 +10 %: 2.35 / 7.14 against 2.31 / 6.96 mm; b x2: 1.88 / 6.74 against 1.77 / 6.26'
    ' mm).',
    '',
    'What it does not reach:',
    '',
    '- The ramp down on k_1 -10 %: its worst window (7.96 mm) is above that of the best pair'
    ' (15/2 mm, 6.90 mm). The ramp down and the step start at 160 and 105 rad/s and meet no'
    ' free entry below the resonance before they pass it, so there the adaptive rows equal'
    ' the non-adaptive ones until the end of the ramp down. Above the resonance, in the'
    " impacting entries, the measured p2p against the schedule's casing_p2p carries the sign"
    ' of the shift; two prototypes that read a shift from it (a conversion with the slope of'
    ' the free response, and a sign integrator) each fixed one plant and made another worse,'
    ' with constants picked on these very plants, so neither is used (runs with the schedule'
    ' of the model alone, not repeated here).',
    '- The step fails on every plant, the nominal one included: the worst window ends within'
    ' a quarter second after a step, while the stops of the entry for the omega before it'
    ' still meet the new one (at the step down, the 135-rad/s entry meets 105 rad/s). The'
    ' estimate follows the step within 0.06 s; the stops, at max_rate, take longer. The'
    ' section "What the step allows a schedule" below runs every choice of one pair per omega'
    ' on four of these plants (`analyze control --step-pairs`): each plant has choices that'
    ' win its step, and none wins it on all four. So no schedule of one pair per omega,'
    ' whatever rule computes it, wins the step on every plant. A controller that did would'
    ' have to tell the plants apart before the step, from 20 s at one omega and one pair, and'
    ' then hold pairs computed for that plant; computing them takes minutes on 2 cores (the'
    ' pair map 75 s, that study about 7 minutes a plant), not seconds.',
    '']


def _grid_text(grid):
    return ', '.join(f'{c * 1e3:g}' for c in grid)


def _pair_text(row):
    return f'{row["mean"] * 1e3:.2f} / {row["worst"] * 1e3:.2f}'


def _short(label):
    return label.replace('fixed ', '').replace(' mm', '')


def kept_section(text, markers=(SECTION_START, SECTION_END)):
    """Return the section between markers (start, end) found in a control.md text, or []."""
    start, end = text.find(markers[0]), text.find(markers[1])
    if start < 0 or end < start:
        return []
    return text[start:end + len(markers[1])].split('\n')


def write_section(path, lines, markers=(SECTION_START, SECTION_END)):
    """Put the section (between markers) into the page at path, replacing it or appended."""
    text = read_text_file(path) if path.exists() else ''
    old = kept_section(text, markers)
    block = '\n'.join(lines)
    if old:
        text = text.replace('\n'.join(old), block)
    else:
        text = text.rstrip('\n') + '\n\n' + block + '\n'
    path.write_text(text, encoding='utf-8')
