"""The ramp scenario end to end: the real twin in separate processes, scored from its bag.

`analyze control` runs the controller core against the model core in one process. This runs
the product instead: `rotor-impact-twin` (recorder, simulator and controller nodes, each its
own process, DDS between them) at real time with the scenario's excitation profile, once per
configuration, and scores the casing states the recorder wrote, with the same sliding window.
Each end-to-end number stands beside its in-process twin: they differ by what the processes
add (command latency in simulated time, the order states arrive in) and, where the motion is
sensitive, by how that difference grows.

    rotor-impact-bench scenario                 # ramp: schedule, extremum_seeking, inertia
                                                # and the best fixed c_1 = c_2 (mean, worst);
                                                # then the same ramp on PLANT, a machine
                                                # that is not the model
    rotor-impact-bench scenario --docs docs     # also writes docs/control_end_to_end.md

The DDS traffic stays on this machine, in a domain of this run's own (processes.py).
"""

from dataclasses import dataclass, replace
import math
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

import numpy as np
from rotor_impact_sim.control.command_shaper import as_pair
from rotor_impact_sim.control.settings import ControllerSettings
from rotor_impact_sim.core.processes import isolated_environment, spawn
from rotor_impact_sim.interface import topics
from rotor_impact_sim.studies.control.plants import PLANTS
from rotor_impact_sim.studies.control.scenario import (default_schedule, FIXED_CLEARANCES,
                                                       fixed_rows, P2P_WINDOW, run_controlled,
                                                       run_fixed, scenario_parameters, SCENARIOS,
                                                       score, sliding_p2p, TICK)

WALL_MARGIN = 120.0  # s allowed beyond the scenario's duration for start-up and shutdown
# The plant run end to end beside the model: the one whose resonance moves the most (5 rad/s),
# where the schedule as computed fails and the adaptation has to find the shift.
PLANT = 'k_1 +10 %'
NOMINAL = 'nominal'
NOT_ADAPTIVE = 'schedule, not adaptive'


@dataclass(frozen=True)
class EndToEndRun:
    """One configuration through the twin: its scores [m] and what the bag held."""

    label: str
    mean: float
    worst: float
    worst_end: float
    states: int  # casing states in the bag within the scored span
    expected_states: int  # ticks there: one state each unless the simulator skipped it
    wall_seconds: float
    exit_code: int
    states_in_bag: int = 0  # over the whole run
    first_stamp: float = math.nan  # s: the first casing state the recorder got
    skipped_ticks: int = -1  # ticks the simulator skipped (its overruns), -1: unknown
    published: int = -1  # states the simulator published over the run (its log), -1: unknown


def twin_command(scenario, params, clearance, controller=None, bag=None, namespace='',
                 real_time_factor=1.0, plant=PLANTS[NOMINAL]):
    """Return the rotor-impact-twin argv for one configuration.

    params: the scenario's model (scenario_parameters()), with plant's factors applied;
    clearance: c_1 = c_2 or (c_1, c_2) [m] at the start; controller: None (no controller) or
    {ROS parameter: value} for it ({} = its defaults).
    """
    upper, lower = as_pair(clearance)
    values = {'impact_mass': params.impact_mass, 'coupling_damping': params.coupling_damping}
    values.update((name, getattr(params, name)) for name, _ in plant.factors)
    values.update({'upper_clearance': upper, 'lower_clearance': lower,
                   'excitation_profile': 'ramp',
                   'excitation_profile_times': list(scenario.times),
                   'excitation_profile_frequencies': list(scenario.omegas)})
    argv = [sys.executable, '-m', 'rotor_impact_sim.tools.twin',
            '--duration', repr(scenario.t_end), '--real-time-factor', repr(real_time_factor)]
    for name, value in values.items():
        argv += ['--set', f'{name}={value}']
    if namespace:
        argv += ['--namespace', namespace]
    argv += ['--bag', str(bag)] if bag is not None else ['--no-record']
    if controller is None:
        argv.append('--no-controller')
    else:
        for name, value in controller.items():
            argv += ['--controller-set', f'{name}={value}']
    return argv


def _topic(namespace, name):
    return f'{namespace.rstrip("/")}/{name}' if namespace else f'/{name}'


def casing_states(bag, namespace=''):
    """Return (stamps [s], Y [m]) of the casing states in a bag, in stamp order."""
    from rotor_impact_sim.bag import read_joint_states
    topic = _topic(namespace, topics.STATE_TOPICS['casing'])
    series = read_joint_states(bag, [topic])[topic]
    order = np.argsort(series.t, kind='stable')
    return series.t[order], series.position[order, 0]


def skipped_ticks(bag, namespace=''):
    """Return the simulator's overruns_total in the last diagnostics of a bag, or -1.

    An overrun is a tick the simulator skipped (published no state for) because its deadline
    had passed: a state the bag cannot have, unlike one the recorder lost.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from rotor_impact_sim.bag import BagReader
    total = -1
    with BagReader(bag) as reader:
        topic = topics.DIAGNOSTICS
        if topic not in reader.topics:
            return total
        for message in reader.messages([topic]):
            for status in deserialize_message(message.data, DiagnosticArray).status:
                for item in status.values:
                    if item.key == 'overruns_total':
                        total = int(float(item.value))
    return total


def published_ticks(log_text):
    """Return (published, skipped) from the simulator's last line in a twin log, or None.

    The simulator says at its end 'duration reached at t = ... s: exiting (N ticks published,
    M skipped)': the exact count the bag is checked against (its diagnostics, once a
    second, miss the last fraction of a second).
    """
    found = re.findall(r'exiting \((\d+) ticks published, (\d+) skipped\)', log_text)
    return (int(found[-1][0]), int(found[-1][1])) if found else None


def run_end_to_end(label, scenario, params, clearance, controller, workdir, index,
                   real_time_factor=1.0, log=None, plant=PLANTS[NOMINAL]):
    """Run one configuration through the twin (params: plant's); return an EndToEndRun.

    A run that times out, fails or leaves no usable states is returned with NaN scores (and
    its exit code, -1 for a timeout) rather than raised: the other configurations go on.
    """
    bag = Path(workdir) / f'run_{index}'
    log_path = Path(workdir) / f'run_{index}.log'
    namespace = f'/scenario_{index}'
    argv = twin_command(scenario, params, clearance, controller, bag, namespace,
                        real_time_factor, plant)
    lo, hi = scenario.evaluate
    expected = int(round((hi - lo) / TICK))
    started = time.monotonic()
    with open(log_path, 'w', encoding='utf-8') as output:
        twin = spawn(argv, env=isolated_environment(), stdout=output, stderr=subprocess.STDOUT)
    try:
        exit_code = twin.wait(timeout=scenario.t_end / max(real_time_factor, 1e-3)
                              + WALL_MARGIN)
    except subprocess.TimeoutExpired:
        twin.kill()  # its nodes die with it
        twin.wait()
        exit_code = -1
    finally:
        if twin.poll() is None:  # interrupted while waiting
            twin.kill()
            twin.wait()
    wall = time.monotonic() - started
    failed = EndToEndRun(label, math.nan, math.nan, math.nan, 0, expected, wall, exit_code)
    try:
        t, y = casing_states(bag, namespace)
    except (OSError, ValueError, KeyError) as error:
        if log:
            log(f'{label}: no casing states in {bag}: {error}')
        return failed
    if t.size == 0 or t[0] > lo + P2P_WINDOW or t[-1] < hi - TICK:
        if log:
            log(f'{label}: the bag does not cover the scored span {lo:g}-{hi:g} s')
        return replace(failed, states_in_bag=int(t.size))
    ends, values = sliding_p2p(t, y, span=scenario.evaluate)
    worst = int(np.argmax(values))
    scored = int(np.count_nonzero((t > lo + TICK / 2) & (t < hi + TICK / 2)))
    counts = published_ticks(log_path.read_text(encoding='utf-8', errors='replace'))
    published, skipped = counts if counts is not None else (-1, skipped_ticks(bag, namespace))
    return EndToEndRun(label, float(values.mean()), float(values[worst]), float(ends[worst]),
                       scored, expected, wall, exit_code, int(t.size), float(t[0]), skipped,
                       published)


def configurations(params, scenario, settings, nominal=True):
    """In-process runs of the compared configurations; return {label: (run, start, controller)}.

    On the model (nominal): the schedule, extremum seeking and the inertia regime; on another
    plant: the schedule (adaptive, the default) and the schedule as computed. The fixed
    clearances are all c_1 = c_2 of 1-20 mm; only the best by mean and by worst window go on
    to the twin (the pairs c_1 != c_2 are left to `analyze control`).
    """
    schedule = default_schedule(settings)
    start = (params.upper_clearance, params.lower_clearance)
    chosen = {'schedule': (run_controlled(params, scenario, settings, schedule, 'schedule'),
                           start, {})}
    if nominal:
        chosen['extremum_seeking'] = (run_controlled(
            params, scenario, settings.replace(mode='extremum_seeking'), None,
            'extremum_seeking'), start, {'mode': 'extremum_seeking'})
        chosen['inertia'] = (run_fixed(params, scenario, settings.inertia_clearance,
                                       'inertia'), settings.inertia_clearance, None)
    else:
        chosen[NOT_ADAPTIVE] = (run_controlled(
            params, scenario, settings.replace(schedule_adaptation='off'), schedule,
            NOT_ADAPTIVE), start, {'schedule_adaptation': 'off'})
    table = {}
    fixed = {}
    for clearance in FIXED_CLEARANCES:
        run = run_fixed(params, scenario, clearance)
        fixed[run.label] = (run, clearance)
        mean, worst, _ = score(run, scenario)
        table[run.label] = {'mean': mean, 'worst': worst}
    rows = fixed_rows(table)
    for label in dict.fromkeys([min(rows, key=lambda k: rows[k]['mean']),
                                min(rows, key=lambda k: rows[k]['worst'])]):
        run, clearance = fixed[label]
        chosen[label] = (run, clearance, None)
    return chosen


def compare(scenario_name='ramp', real_time_factor=1.0, workdir=None, log=print,
            plants=(NOMINAL, PLANT)):
    """Run every configuration in-process and through the twin; return the rows (dicts).

    Each row names its plant (PLANTS); the controller is always the default one, computed
    for the nominal model.
    """
    scenario = SCENARIOS[scenario_name]
    settings = ControllerSettings()
    rows = []
    with tempfile.TemporaryDirectory(prefix='rotor_scenario_') as scratch:
        workdir = Path(workdir or scratch)
        workdir.mkdir(parents=True, exist_ok=True)
        for name in plants:
            plant = PLANTS[name]
            params = plant.parameters(scenario_parameters())
            chosen = configurations(params, scenario, settings, nominal=name == NOMINAL)
            for label, (run, clearance, controller) in chosen.items():
                mean, worst, worst_end = score(run, scenario)
                log(f'{name}, {label}: in-process {mean * 1e3:.3f} / {worst * 1e3:.3f} mm; '
                    f'running the twin for {scenario.t_end:g} s of simulated time ...')
                e2e = run_end_to_end(label, scenario, params, clearance, controller, workdir,
                                     len(rows), real_time_factor, log, plant)
                log(f'{name}, {label}: end to end {e2e.mean * 1e3:.3f} / '
                    f'{e2e.worst * 1e3:.3f} mm, {e2e.states} of {e2e.expected_states} casing '
                    f'states, exit {e2e.exit_code}, {e2e.wall_seconds:.0f} s')
                rows.append({'plant': name, 'label': label, 'in_process_mean': mean,
                             'in_process_worst': worst, 'in_process_worst_end': worst_end,
                             'end_to_end': e2e})
    return scenario, rows


def markdown(scenario, rows, real_time_factor):
    """Return docs/control_end_to_end.md for the rows of compare()."""
    lines = [
        '# The ramp scenario end to end: separate processes, scored from the bag', '',
        'Generated by `rotor-impact-bench scenario --docs docs` (control/end_to_end.py); do not'
        ' edit by hand.', '',
        f'`rotor-impact-twin` (recorder, simulator and controller nodes, each its own process,'
        f' Fast DDS on this machine) at real_time_factor {real_time_factor:g}, publishing at'
        f' 1 kHz, {scenario.description}; m_t = 25 kg, b_t = 0, every other parameter and'
        ' the controller settings at their defaults. The casing states in the recorded bag'
        f' are scored by the casing p2p over a sliding 1-s window (10 ms steps) over t ='
        f' {scenario.evaluate[0]:g}-{scenario.evaluate[1]:g} s, as in docs/control.md, and'
        ' beside each the same configuration in one process (the runner of `analyze'
        ' control`).'
        ' Fixed clearances run without the controller; the two shown are the best c_1 = c_2'
        ' of 1-20 mm in-process, by mean and by worst window.']
    plants = list(dict.fromkeys(row.get('plant', NOMINAL) for row in rows))
    for name in plants:
        own = [row for row in rows if row.get('plant', NOMINAL) == name]
        if name != NOMINAL:
            factors = ', '.join(f'{parameter} x {factor:g}'
                                for parameter, factor in PLANTS[name].factors)
            lines += ['', f'## A machine that is not the model: {name}', '',
                      f'The same ramp on a twin with {factors}; the controller is the default'
                      ' one, computed for the model (config/clearance_schedule.yaml) and never'
                      ' told the plant. "schedule, not adaptive" is the same schedule with'
                      ' schedule_adaptation off; the fixed clearances are the best for this'
                      ' plant, chosen in hindsight.']
        lines += [''] + _table(scenario, own) + [''] + _verdicts(name, own)
    runs = [row['end_to_end'] for row in rows]
    if all(run.published >= 0 for run in runs):
        lost = sum(run.published - run.states_in_bag for run in runs)
        lines.append(f'States the simulator published that are not in the bag, over all runs:'
                     f' {lost}.')
    else:
        lines.append('States published: not known for every run (a run did not reach its'
                     ' duration, or its log lacks the count).')
    firsts = [run.first_stamp for run in runs if math.isfinite(run.first_stamp)]
    if firsts and max(firsts) <= 1.5 * TICK:
        start = ('Every bag starts at the first tick: the twin starts the simulator paused and'
                 ' resumes it once the recorder has subscribed to its states.')
    else:
        start = ('Not every bag starts at the first tick (the first states came before the'
                 ' recorder had subscribed).')
    lines += ['', 'Published + skipped = ticks: the simulator never sends a late tick as a'
              ' burst but skips it and counts it (its overruns, also in its diagnostics). '
              + start, '',
              'Where the two columns differ: the processes put the command 1-3 ms of'
              ' simulated time after the state that produced it (one tick in the in-process'
              ' runner) and the node integrates tick by tick, so a motion that is sensitive to'
              ' small differences (chaotic, or a controller on a multi-stable regime) follows'
              ' another path; docs/control.md shows how far extremum seeking moves for starts'
              ' 0.01-0.1 mm apart. The inertia regime is linear and agrees to the last digit.']
    return '\n'.join(lines) + '\n'


def _table(scenario, rows):
    lines = ['| configuration | end to end: mean [mm] | worst [mm] | in one process: mean [mm] |'
             ' worst [mm] | casing states in the bag | published by the simulator | ticks it'
             ' skipped | ticks | first state in the bag [s] | twin exit code |',
             '|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    ticks = int(round(scenario.t_end / TICK))
    for row in rows:
        e2e = row['end_to_end']
        lines.append(
            f'| {row["label"]} | {e2e.mean * 1e3:.3f} | {e2e.worst * 1e3:.3f} |'
            f' {row["in_process_mean"] * 1e3:.3f} | {row["in_process_worst"] * 1e3:.3f} |'
            f' {e2e.states_in_bag} | {_count(e2e.published)} | {_count(e2e.skipped_ticks)} |'
            f' {ticks} | {e2e.first_stamp:.3f} | {e2e.exit_code} |')
    return lines


def _verdicts(plant, rows):
    """Return the end-to-end comparisons that matter on this plant, one line each."""
    by_label = {row['label']: row['end_to_end'] for row in rows}
    fixed = [row['end_to_end'] for row in rows if row['label'].startswith('fixed')]
    where = '' if plant == NOMINAL else f' on {plant}'
    lines = []

    def beats(a, b):
        return a.mean < b.mean and a.worst < b.worst

    if 'schedule' in by_label and fixed:
        beaten = all(beats(by_label['schedule'], f) for f in fixed)
        lines.append(f'End to end{where}, the schedule beats the best fixed clearances in both'
                     f' numbers: {"yes" if beaten else "NO"}.')
    if 'extremum_seeking' in by_label and 'inertia' in by_label:
        beaten = beats(by_label['extremum_seeking'], by_label['inertia'])
        lines.append(f'End to end{where}, extremum_seeking beats the inertia regime in both'
                     f' numbers: {"yes" if beaten else "NO"}.')
    if 'schedule' in by_label and NOT_ADAPTIVE in by_label:
        beaten = beats(by_label['schedule'], by_label[NOT_ADAPTIVE])
        lines.append(f'End to end{where}, the adaptation lowers both numbers of the schedule as'
                     f' computed: {"yes" if beaten else "NO"}.')
    return lines


def _count(value):
    return str(value) if value >= 0 else 'unknown'


def report(scenario, rows, real_time_factor=1.0, docs=None):
    """Print the comparison (and write docs/control_end_to_end.md); return True if complete."""
    text = markdown(scenario, rows, real_time_factor)
    print(text)
    if docs is not None:
        path = Path(docs) / 'control_end_to_end.md'
        path.write_text(text, encoding='utf-8')
        print(f'wrote {path}')
    return all(row['end_to_end'].exit_code == 0 and row['end_to_end'].states > 0
               and row['end_to_end'].published == row['end_to_end'].states_in_bag
               for row in rows)


__all__ = ['compare', 'EndToEndRun', 'markdown', 'report', 'twin_command']
