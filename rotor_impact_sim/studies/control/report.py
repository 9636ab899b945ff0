"""docs/control.md and its figures from the closed-loop scenarios (studies.control.scenario).

`analyze control` calls write_report; everything in the page is computed by the run that
writes it (numbers in mm, windows of 1 s), apart from the fixed explanations.
"""

import json
from pathlib import Path
import textwrap

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
from rotor_impact_sim.control.settings import ControllerSettings, SETTINGS  # noqa: E402
from rotor_impact_sim.core.config import read_text_file  # noqa: E402
from rotor_impact_sim.studies.control.plants import kept_section  # noqa: E402
from rotor_impact_sim.studies.control.scenario import (  # noqa: E402
    AFTER_STEP, default_schedule, ES_SPREAD_GOAL, ES_UNSCANNED, ES_VARIANT_PREFIX, FASTER_STOPS,
    FASTER_STOPS_LABEL, fixed_label, fixed_rows, is_later_command, LATER_COMMAND_SUFFIX,
    LATER_COMMANDS, P2P_STRIDE, P2P_WINDOW, scenario_omega, SCENARIOS, seeker_rows, sliding_p2p,
    step_times, summary, TICK, tracking_after_steps, worst_after_steps)
from rotor_impact_sim.studies.control.step_pairs import SECTION as STEP_PAIRS_SECTION  # noqa: E402

MM = 1e3
CONTROLLERS = ('schedule', 'schedule, cliff_aware reading', 'schedule, c_1 = c_2',
               'extremum_seeking')


def _by_label(runs):
    return {run.label: run for run in runs}


def _best_fixed(table, pairs=False):
    fixed = fixed_rows(table, pairs)
    return min(fixed, key=lambda k: fixed[k]['mean']), min(fixed, key=lambda k: fixed[k]['worst'])


def scenario_figure(name, runs, table, path):
    """Plot omega and its estimate, the clearances and the sliding casing p2p against time."""
    scenario = SCENARIOS[name]
    runs = _by_label(runs)
    best_mean, _ = _best_fixed(table)
    fig, (top, middle, bottom) = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True)
    schedule = runs['schedule']
    top.plot(schedule.t, schedule.omega, 'k-', lw=1.2, label='omega (simulator)')
    top.plot(schedule.t, schedule.estimate, 'tab:blue', lw=0.8, ls='--',
             label='estimate (controller, schedule mode)')
    top.set(ylabel='omega [rad/s]')
    top.set_title(textwrap.fill(f'{name}: {scenario.description}', 110), fontsize=9)
    top.legend(fontsize=8, loc='best')
    styles = {'schedule': 'tab:blue', 'schedule, c_1 = c_2': 'tab:purple',
              'extremum_seeking': 'tab:orange', best_mean: 'tab:green', 'inertia': 'tab:gray'}
    for label, colour in styles.items():
        run = runs[label]
        middle.plot(run.t, run.clearance[:, 0] * MM, color=colour, lw=1.0, label=label)
        if (run.clearance[:, 0] != run.clearance[:, 1]).any():
            middle.plot(run.t, run.clearance[:, 1] * MM, color=colour, lw=1.0, ls='--')
        ends, values = sliding_p2p(run.t, run.casing, span=(0.0, scenario.t_end))
        bottom.plot(ends, values * MM, color=colour, lw=1.0,
                    label=f'{label}: mean {table[label]["mean"] * MM:.2f}, worst '
                    f'{table[label]["worst"] * MM:.2f} mm')
    middle.set(ylabel='c_1 (solid), c_2 (dashed) [mm]', yscale='log')
    middle.legend(fontsize=8, loc='best')
    bottom.set(xlabel='simulated time t [s]',
               ylabel=f'casing p2p over the last {P2P_WINDOW:g} s [mm]')
    for axis in (top, middle, bottom):
        axis.axvspan(0.0, scenario.evaluate[0], color='0.9', zorder=0)
    bottom.legend(fontsize=8, loc='upper right')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary_figure(table, path):
    """Mean and worst window p2p of every fixed clearance, with the controllers as lines."""
    names = list(table)
    fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 4.2), squeeze=False)
    for axis, name in zip(axes[0], names):
        rows = table[name]
        fixed = sorted((float(k.split()[1]), v) for k, v in fixed_rows(rows).items())
        c = [f[0] for f in fixed]
        axis.plot(c, [f[1]['mean'] * MM for f in fixed], 'ko-', ms=3,
                  label='fixed c_1 = c_2: mean')
        axis.plot(c, [f[1]['worst'] * MM for f in fixed], 'k^--', ms=3,
                  label='fixed c_1 = c_2: worst')
        pairs = fixed_rows(rows, pairs=True)
        if pairs:
            axis.axhline(min(v['mean'] for v in pairs.values()) * MM, color='tab:green',
                         lw=1.0, label='best fixed pair: mean')
            axis.axhline(min(v['worst'] for v in pairs.values()) * MM, color='tab:green',
                         lw=1.0, ls='--', label='best fixed pair: worst')
        for label, colour in (('schedule', 'tab:blue'), ('schedule, c_1 = c_2', 'tab:purple'),
                              ('extremum_seeking', 'tab:orange'), ('inertia', 'tab:gray')):
            axis.axhline(rows[label]['mean'] * MM, color=colour, lw=1.2, label=f'{label}: mean')
            axis.axhline(rows[label]['worst'] * MM, color=colour, lw=1.2, ls='--',
                         label=f'{label}: worst')
        axis.set(xlabel='fixed clearance [mm]', ylabel='casing p2p, 1-s windows [mm]',
                 title=name, yscale='log')
        axis.legend(fontsize=7, loc='best')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _table_markdown(rows):
    best_mean, best_worst = _best_fixed(rows)
    lines = ['| configuration | mean p2p [mm] | worst 1-s window [mm] | it ends at t [s] (omega'
             ' [rad/s]) | impacts |', '|---|---:|---:|---:|---:|']
    variants = [k for k in rows if k.startswith(ES_VARIANT_PREFIX)]
    variants += [k for k in rows if k.startswith(ES_UNSCANNED)]
    variants += [k for k in rows if is_later_command(k)]
    variants += [k for k in rows if k == FASTER_STOPS_LABEL]
    order = ([k for k in CONTROLLERS if k in rows] + variants + ['inertia']
             + list(fixed_rows(rows)))
    pairs = fixed_rows(rows, pairs=True)
    best_pair_mean = best_pair_worst = None
    if pairs:
        best_pair_mean, best_pair_worst = _best_fixed(rows, pairs=True)
        order += list(dict.fromkeys([best_pair_mean, best_pair_worst]))
    for label in order:
        row = rows[label]
        mean = f'{row["mean"] * MM:.3f}'
        worst = f'{row["worst"] * MM:.3f}'
        if label in (best_mean, best_pair_mean):
            mean = f'**{mean}** (best fixed{" pair" if label == best_pair_mean else ""})'
        if label in (best_worst, best_pair_worst):
            worst = f'**{worst}** (best fixed{" pair" if label == best_pair_worst else ""})'
        where = f'{row["worst_end_s"]:.2f} ({row["worst_end_omega_rad_s"]:.1f})'
        lines.append(f'| {label} | {mean} | {worst} | {where} | {row["impacts"]} |')
    if pairs:
        lines += ['', f'Fixed pairs: every (c_1, c_2) of 1-20 mm with c_1 != c_2 ({len(pairs)}'
                  ' runs, written c_1/c_2); the rows above are the best by mean and by worst'
                  ' window.']
    return '\n'.join(lines)


def _settings_markdown(settings):
    values = settings.as_parameters()
    return ', '.join(f'{s.name} {values[s.name]}{(" " + s.unit) if s.unit else ""}'
                     for s in SETTINGS)


def _names(labels, limit=6):
    labels = list(labels)
    if not labels:
        return 'none'
    shown = ', '.join(labels[:limit])
    return shown + (f' and {len(labels) - limit} more' if len(labels) > limit else '')


def _acceptance(ramp, verdicts, settings):
    yes = {True: 'yes', False: 'NO'}
    schedule = ramp['schedule']
    lines = ['## Acceptance (ramp)', '']
    for key, what in (('', 'fixed clearance c_1 = c_2 (1-20 mm)'),
                      ('_pair', 'fixed pair c_1 != c_2 (1-20 mm each; the stricter test)')):
        best_mean = verdicts[f'best_fixed{key}_mean']
        best_worst = verdicts[f'best_fixed{key}_worst']
        lines.append(
            f'- schedule ({schedule["mean"] * MM:.3f} / {schedule["worst"] * MM:.3f} mm) better'
            f' than the best {what}: best mean {best_mean} ({ramp[best_mean]["mean"] * MM:.3f}'
            f' mm), best worst window {best_worst} ({ramp[best_worst]["worst"] * MM:.3f} mm):'
            f' {yes[verdicts[f"schedule_beats_best_fixed{key}"]]}; settings the schedule does'
            f' not beat in both numbers:'
            f' {_names(verdicts[f"fixed{key}_not_dominated_by_schedule"])}')
    es, inertia = ramp['extremum_seeking'], ramp['inertia']
    losing = _names(verdicts['extremum_seeking_not_beating_inertia'])
    lines += [f'- extremum_seeking better than the inertia regime, mean and worst:'
              f' {yes[verdicts["extremum_seeking_beats_inertia"]]} (extremum_seeking'
              f' {es["mean"] * MM:.3f} / {es["worst"] * MM:.3f} mm; inertia'
              f' {inertia["mean"] * MM:.3f} / {inertia["worst"] * MM:.3f} mm); starts that do'
              f' not beat the inertia regime in both: {losing}']
    for key, scanned, what in (('', True, 'with its opening scan (the default)'),
                               ('_without_scan', False, 'without the scan')):
        seekers = list(seeker_rows(ramp, scanned).values())
        spread = verdicts[f'extremum_seeking_spread{key}']
        lines.append(
            f'- extremum_seeking {what}, from {len(seekers)} starts within 0.1 mm of'
            f' {settings.extremum_seeking_initial_clearance * MM:g} mm: its mean spans'
            f' {min(v["mean"] for v in seekers) * MM:.2f}-'
            f'{max(v["mean"] for v in seekers) * MM:.2f} mm (a spread of {spread:.0%} of its'
            f' mean; goal at most {ES_SPREAD_GOAL:.0%}:'
            f' {yes[spread <= ES_SPREAD_GOAL]}) and its worst window'
            f' {min(v["worst"] for v in seekers) * MM:.2f}-'
            f'{max(v["worst"] for v in seekers) * MM:.2f} mm')
    return lines + ['']


def _mean_worst(rows, label):
    row = rows.get(label)
    return 'n/a' if row is None else f'{row["mean"] * MM:.2f} / {row["worst"] * MM:.2f}'


def _schedule_explained(table):
    ramp = table.get('ramp', {})

    def row(label):
        if label not in ramp:
            return 'not run'
        return f'{ramp[label]["mean"] * MM:.2f} / {ramp[label]["worst"] * MM:.2f} mm'

    linear, cliff_aware = ramp.get('schedule'), ramp.get('schedule, cliff_aware reading')
    cliff_aware_worse = not (linear and cliff_aware and all(
        cliff_aware[key] <= linear[key] for key in ('mean', 'worst')))

    return [
        '## The schedule: two stops set independently', '',
        'The paper fixes c_1 = c_2 "for simplicity"; the actuator here sets each stop, and the'
        ' shipped config/clearance_schedule.yaml uses that (`analyze optimal'
        ' --independent-stops --robust-to ...`, its first line gives the whole command; figure'
        ' below). It runs every omega (60-190 rad/s, every 2) x c_1 x c_2 (1-20 mm each) from'
        ' rest, for the model and for seven variants of it, and picks per omega a pair by three'
        ' rules:',
        '',
        '- for the machine, not the model: a pair is scored by its mean casing p2p over the'
        ' model and the variants k_1 x 0.9 and x 1.1, k_t and m_t x 0.85 and x 1.15, and b x 2'
        ' (one parameter changed in each), because the best cell of the model often lies a'
        ' few per cent of stiffness or mass from a cliff: on m_t -15 % the 3/15 mm that is best'
        ' for the model at 94 rad/s gives 15.8 mm, and 5/15 mm gives 2.1 mm (both from rest);',
        '- robust, not best: each pair is scored by the worst of that score over its'
        ' neighbourhood (c_1 and c_2 each +/- 1 mm), because the best cell of a map from rest'
        ' often lies next to a cliff (the impact regime lost, or a violent one started) that a'
        ' ramp, a step or a command 1 mm off falls over;',
        '- smooth: the pairs are joined over omega by the path of least total score plus 1 mm'
        ' of p2p per mm of clearance moved (dynamic programming over all 400 pairs, the same'
        ' path whichever way omega is swept).',
        '',
        'The result is one-sided at 94-112 rad/s, through the resonance: one stop at 1-4 mm,'
        " the other at 17 mm, damps the model's casing to 1.2-3.2 mm from rest, while at"
        ' 92-96 rad/s any c_1 = c_2 that lets the body impact is violent (15-20 mm) and the'
        ' best c_1 = c_2 is the free motion (6.5-8.3 mm). At 100-130 rad/s the robust pairs'
        ' give up some steady p2p on the model against the best c_1 = c_2 from rest (1.2-2.7'
        ' mm against 0.5-2.2 mm), the price of standing on a plateau that the variants share.'
        ' The penalty was chosen, for the schedule of the model alone, from a sweep of the path'
        ' on the ramp, the ramp down, the step and ramps of 30 s and 120 s, open loop (omega'
        ' known, the stops rate-limited, no estimator): 0.6-2.0 mm per mm gave worst windows of'
        ' 6.7-7.7 mm in every one of them; 0.1, 0.3 and 3.0 gave 9-12 mm in some. That sweep'
        ' is not rerun by this command; closed loop, with the estimator, the numbers are the'
        ' tables above (the step is worse, see below).',
        '',
        'The variants are the plants of the table "Plants that are not the model" below, so'
        ' that table is their own test; the mean rather than the worst over the variants was'
        ' chosen on it too (the worst lost the ramp on k_t -15 %: 12.01 mm). So the schedule'
        ' was also run, against the schedule of the model alone (`analyze optimal'
        ' --independent-stops`), on eight plants outside that set: k_1 +/-5 %, k_t +8 %,'
        ' m_t -8 %, b x 1.5, and k_1 +5 % with m_t -10 %, k_1 -5 % with k_t +10 %, m_t +10 %'
        ' with b x 1.5 (runs outside this report, not repeated here). In the 24 plant x'
        ' scenario runs its mean was lower in 23; its worst window was lower in 17, the same in'
        ' 2 and higher in 5, by 0.44 mm at most (b x 1.5, ramp down: 6.76 against 6.32 mm),'
        ' while the falls were up to 9 mm (m_t -8 %, ramp down: 6.93 against 16.38 mm; k_1 -5'
        ' %, ramp: 7.27 against 13.57 mm). One of them stays bad: k_1 +5 % with m_t -10 %, ramp'
        ' down, 16.34 mm (16.43 mm with the schedule of the model alone).',
        '',
        '![optimal pairs](figures/optimal_pairs.png)',
        '',
        "How the entries are read: the file says `policy: linear` (the controller's"
        " schedule_policy 'file' follows it): robust entries joined by a smooth path are meant"
        ' to be interpolated. The row "schedule, cliff_aware reading" reads the same file with'
        f' the c_1 = c_2 rule of control/schedule.py ({row("schedule, cliff_aware reading")}'
        f' on the ramp against {row("schedule")}): between an entry without impacts and one'
        ' with, it takes the latter at once, so on the way up it closes a stop to the next'
        " entry's optimum up to 2 rad/s before that optimum holds"
        + (' (see where its worst window ends)' if cliff_aware_worse else
           '; on this schedule that does as well or better on the ramp, and the default'
           " stays the file's linear reading, which the plants table below was run with (read"
           ' cliff_aware, the shipped schedule loses the ramp down on k_1 +10 % and on m_t -15'
           ' %: 16.87 and 16.74 mm, from runs outside this report)')
        + '.'
        ' The row "schedule, c_1 = c_2" is the paper\'s kind of'
        ' schedule (config/clearance_schedule_symmetric.yaml, from `analyze reproduce`, read'
        f' cliff_aware): {row("schedule, c_1 = c_2")} on the ramp. Its worst window is the'
        ' passage of the resonance at 96-99 rad/s, where the body starts impacting from a large'
        ' free motion and the onset kicks the casing; a finer c_1 = c_2 schedule and one by'
        ' continuation from slow ramps were tried and did not remove that kick.',
        '']


def _after_steps_text(kicks):
    return ', '.join(f'{worst * MM:.2f} mm after the step at t = {t:g} s' for t, worst in kicks)


SAME_KICK = 0.9  # faster stops' worst kick at least this fraction of it: the same kick


def _rate_limit_text(limited, faster):
    """Return whether the rate limit makes the kicks after the steps, from both runs' kicks."""
    worst_limited = max(worst for _, worst in limited)
    worst_faster = max(worst for _, worst in faster)
    if worst_faster >= SAME_KICK * worst_limited:
        return 'the rate limit does not make the kicks.'
    return (f'the rate limit makes part of the kicks (the faster stops lower the worst of them'
            f' by {(1 - worst_faster / worst_limited) * 100:.0f} %), not all of them.')


def _following_text(tracking):
    """Return the sentence on how soon the estimate follows the steps, from the tracking."""
    settling = [step['settling_time_s'] for steps in (tracking or {}).values() for step in steps]
    if not settling:
        return ''
    span = (f'{min(settling):.3f} s' if round(min(settling), 3) == round(max(settling), 3)
            else f'{min(settling):.3f}-{max(settling):.3f} s')
    return f' The estimate follows a step to 1 % within {span} (below).'


def _shortcomings(table, after_steps=None, tracking=None, schedule_used=None):
    """after_steps: {label: worst_after_steps(...)} of the step scenario's runs.

    schedule_used: the ClearanceSchedule the runs read (default: the shipped one).
    """
    lines = ['## Where the controllers fall short', '']
    step = table.get('step')
    after_steps = after_steps or {}
    if step is not None:
        _, best_worst = _best_fixed(step)
        _, best_pair_worst = _best_fixed(step, pairs=True)
        schedule = step['schedule']
        fixed = {**fixed_rows(step), **fixed_rows(step, pairs=True)}
        lowest = all(schedule['mean'] < v['mean'] for v in fixed.values())
        # The pair in force when omega steps down: the schedule's for the omega before.
        step_down = step_times(SCENARIOS['step'])[-1]
        omega_before = scenario_omega(SCENARIOS['step'], step_down - TICK)
        omega_after = scenario_omega(SCENARIOS['step'], step_down + TICK)
        schedule_used = schedule_used or default_schedule(ControllerSettings())
        before = schedule_used.clearances(omega_before)
        held = fixed_label(before)
        one = step.get(held)
        text = (
            f'- step: the schedule\'s worst window ({schedule["worst"] * MM:.2f} mm, ending at'
            f' t = {schedule["worst_end_s"]:.2f} s) is above that of the best fixed c_1 = c_2'
            f' there ({best_worst}, {step[best_worst]["worst"] * MM:.2f} mm) and of the best'
            f' fixed pair ({best_pair_worst}, {step[best_pair_worst]["worst"] * MM:.2f} mm); its'
            f' mean ({schedule["mean"] * MM:.2f} mm) is'
            f' {"below" if lowest else "not below"} that of every fixed setting.')
        if 'schedule' in after_steps:
            text += (' Its worst windows just after the steps (ending within'
                     f' {AFTER_STEP:g} s of them): {_after_steps_text(after_steps["schedule"])}.')
        if FASTER_STOPS_LABEL in after_steps and FASTER_STOPS_LABEL in step:
            faster = step[FASTER_STOPS_LABEL]
            text += (
                f' With the stops {FASTER_STOPS:g} times faster than max_rate (the row'
                f' "{FASTER_STOPS_LABEL}": {faster["mean"] * MM:.2f} /'
                f' {faster["worst"] * MM:.2f} mm) they are'
                f' {_after_steps_text(after_steps[FASTER_STOPS_LABEL])}: '
                + _rate_limit_text(after_steps['schedule'], after_steps[FASTER_STOPS_LABEL])
                + _following_text(tracking)
                + ' In that time the stops are those set for the omega before the'
                ' step, and the casing is kicked from the motion they leave: at the step down,'
                f" the {omega_before:g}-rad/s entry's {held[len('fixed '):]} meeting"
                f' {omega_after:g} rad/s'
                + (f' ({held}: {one["worst"] * MM:.2f} mm, ending at t ='
                   f' {one["worst_end_s"]:.2f} s)' if one else '')
                + '. Winning the step needs pairs chosen for how they take a jump of omega,'
                ' not only for their steady state from rest; how far one pair per omega can'
                ' go on the plants is the section "What the step allows a schedule" below.')
        lines.append(text)
    ramp = table.get('ramp')
    if ramp is not None:
        unscanned = seeker_rows(ramp, scanned=False)
        best_start = min(unscanned, key=lambda k: unscanned[k]['mean'])
        worst_start = max(unscanned, key=lambda k: unscanned[k]['mean'])
        lines.append(
            f'- extremum_seeking ({ramp["extremum_seeking"]["mean"] * MM:.2f} /'
            f' {ramp["extremum_seeking"]["worst"] * MM:.2f} mm on the ramp) keeps c_1 = c_2,'
            ' tries 8, 7, ... 1 mm for a second each (its opening scan, during the hold at'
            ' 90 rad/s), then perturbs the best of them by +/-0.5 mm every second; below'
            ' 96 rad/s it slips into the violent impact regime before the measured p2p can'
            ' lead it out. It needs no model and beats the inertia regime, never the'
            ' schedule. Without the scan its numbers are luck: the impact regimes are'
            ' multi-stable, and from some starts it settles on a poor branch at 7-8 mm that its'
            f' +/-0.5-mm probes cannot leave ({best_start}:'
            f' {unscanned[best_start]["mean"] * MM:.2f} /'
            f' {unscanned[best_start]["worst"] * MM:.2f} mm; {worst_start}:'
            f' {unscanned[worst_start]["mean"] * MM:.2f} /'
            f' {unscanned[worst_start]["worst"] * MM:.2f} mm). Whatever the start, the scan'
            ' runs the same grid, so every start gives the same run; the price is that'
            " it no longer finds the lucky start's branch. It removes the dependence on the"
            ' start, not on every small difference: with each command taking effect '
            + ' or '.join(f'{d}' for d in LATER_COMMANDS) + ' ticks after its state instead'
            ' of one, extremum seeking gives '
            + ', '.join(_mean_worst(ramp, f'extremum_seeking{LATER_COMMAND_SUFFIX.format(d)}')
                        for d in LATER_COMMANDS)
            + ' mm, the schedule '
            + ', '.join(_mean_worst(ramp, f'schedule{LATER_COMMAND_SUFFIX.format(d)}')
                        for d in LATER_COMMANDS)
            + ' mm.')
    lines.append(
        '- Every schedule here comes from runs from rest at constant omega; a transient that'
        ' only a moving omega produces is seen in these scenarios, not designed against.')
    return lines + ['']


def write_report(results, docs, params, settings=None, out=None, schedule_path=None):
    """Write docs/control.md, docs/figures/control_*.png (and out/summary.json); return table.

    schedule_path: the schedule file the runs read (default: the shipped one).
    """
    settings = settings or ControllerSettings()
    docs = Path(docs)
    (docs / 'figures').mkdir(parents=True, exist_ok=True)
    table, verdicts = summary(results)
    for name, runs in results.items():
        scenario_figure(name, runs, table[name], docs / 'figures' / f'control_{name}.png')
    summary_figure(table, docs / 'figures' / 'control_summary.png')
    after_steps = {}
    if 'step' in results:
        by_label = _by_label(results['step'])
        after_steps = {label: worst_after_steps(by_label[label], SCENARIOS['step'])
                       for label in ('schedule', FASTER_STOPS_LABEL) if label in by_label}
    tracking = {}
    for name, runs in results.items():
        steps = tracking_after_steps(_by_label(runs)['schedule'], SCENARIOS[name])
        if steps:
            tracking[name] = steps
    text = [
        '# Active clearance control on the twin: closed-loop scenarios',
        '',
        'Generated by `analyze control` (rotor_impact_sim/studies/control/scenario.py and '
        'report.py);'
        ' do not edit by hand.',
        '',
        f'The controller core (`rotor_impact_sim.control`, the same code the `controller` node'
        f' runs) against the model core, in one process, tick by tick at {1 / TICK:g} Hz (the'
        f" simulator node's default publish rate): each tick the controller gets the baseplate"
        f' displacement (its frequency sensor) and the casing displacement (feedback), and its'
        f' command takes effect one tick later, as in the node. Model: the default parameters'
        f' (config/params.yaml) with m_t = {params.impact_mass:g} kg, b_t ='
        f' {params.coupling_damping:g} N s/m, from rest at c_1 = c_2 ='
        f' {params.upper_clearance * MM:g} mm. Controller: the default settings'
        f' ({_settings_markdown(settings)}); schedule = config/clearance_schedule.yaml.'
        f' Fixed clearances and the inertia regime (c = {settings.inertia_clearance * MM:g} mm:'
        f' the body never reaches a stop) run the same scenario without a controller. The ramp'
        f' run end to end, the nodes in separate processes and scored from the recorded bag, is'
        f' [control_end_to_end.md](control_end_to_end.md) (`rotor-impact-bench scenario`).',
        '',
        f'Score: the casing p2p, max(Y) - min(Y), over a sliding {P2P_WINDOW:g}-s window moved'
        f' in steps of {P2P_STRIDE * 1e3:g} ms, over the scored span of each scenario; its mean'
        f' and its worst window. Impacts: contact onsets over the whole run.',
        '',
    ]
    for name in results:
        scenario = SCENARIOS[name]
        text += [f'## {name}', '', scenario.description + '.', '', _table_markdown(table[name]),
                 '', f'![{name}](figures/control_{name}.png)', '']
    text += ['## Summary', '', '![summary](figures/control_summary.png)', '']
    if tracking:
        text += ['## Frequency estimate after a step', '',
                 'Zero crossings of the baseplate displacement, located by the cubic through'
                 ' displacement and velocity, counted by half-period index, with hysteresis;'
                 ' the mean over the last 4 half-periods, and after a step (the last period'
                 ' more than 10 % off) the last period alone until that mean has caught up'
                 ' (control/signals.py; schedule-mode run). The target is 1 % within 2 s.', '',
                 '| scenario | step at [s] | within 1 % after [s] | worst error 2 s after'
                 ' the step, until the next |', '|---|---:|---:|---:|']
        for name, steps in tracking.items():
            for step in steps:
                text.append(f'| {name} | {step["step_time_s"]:g} | '
                            f'{step["settling_time_s"]:.3f} | '
                            f'{step["worst_error_after_2s"] * 100:.2g} % |')
        text.append('')
    if 'ramp' in table:
        text += _acceptance(table['ramp'], verdicts, settings)
    text += _schedule_explained(table)
    text += _shortcomings(table, after_steps, tracking,
                          default_schedule(settings, schedule_path))
    page = docs / 'control.md'
    # The sections of `analyze control --plants` and `--step-pairs`: kept as they are.
    before = read_text_file(page) if page.exists() else ''
    kept = kept_section(before) + kept_section(before, STEP_PAIRS_SECTION)
    page.write_text('\n'.join(text + kept).rstrip('\n') + '\n', encoding='utf-8')
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / 'summary.json').write_text(json.dumps(
            {'table': table, 'verdicts': verdicts, 'tracking': tracking}, indent=2,
            default=float), encoding='utf-8')
    return table, verdicts, tracking
