"""docs/control.md and its figures from the closed-loop scenarios (control.scenario).

`analyze control` calls write_report; everything in the page is computed by the run that
writes it (numbers in mm, windows of 1 s), apart from the fixed explanations.
"""

import json
from pathlib import Path
import textwrap

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

from .controller import ControllerSettings, SETTINGS  # noqa: E402
from .scenario import (P2P_STRIDE, P2P_WINDOW, SCENARIOS, sliding_p2p, summary,  # noqa: E402
                       TICK, tracking_after_steps)

MM = 1e3
CONTROLLERS = ('schedule', 'schedule, linear interpolation', 'extremum_seeking')


def _by_label(runs):
    return {run.label: run for run in runs}


def _best_fixed(table):
    fixed = {k: v for k, v in table.items() if k.startswith('fixed')}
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
    styles = {'schedule': 'tab:blue', 'schedule, linear interpolation': 'tab:cyan',
              'extremum_seeking': 'tab:orange', best_mean: 'tab:green', 'inertia': 'tab:gray'}
    for label, colour in styles.items():
        run = runs[label]
        middle.plot(run.t, run.clearance * MM, color=colour, lw=1.0, label=label)
        ends, values = sliding_p2p(run.t, run.casing, span=(0.0, scenario.t_end))
        bottom.plot(ends, values * MM, color=colour, lw=1.0,
                    label=f'{label}: mean {table[label]["mean"] * MM:.2f}, worst '
                    f'{table[label]["worst"] * MM:.2f} mm')
    middle.set(ylabel='clearance c_1 = c_2 [mm]', yscale='log')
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
        fixed = sorted((float(k.split()[1]), v) for k, v in rows.items() if k.startswith('fixed'))
        c = [f[0] for f in fixed]
        axis.plot(c, [f[1]['mean'] * MM for f in fixed], 'ko-', ms=3, label='fixed: mean')
        axis.plot(c, [f[1]['worst'] * MM for f in fixed], 'k^--', ms=3, label='fixed: worst')
        for label, colour in (('schedule', 'tab:blue'), ('extremum_seeking', 'tab:orange'),
                              ('inertia', 'tab:gray')):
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
    lines = ['| configuration | mean p2p [mm] | worst 1-s window [mm] | impacts |',
             '|---|---:|---:|---:|']
    order = list(CONTROLLERS) + ['inertia'] + [k for k in rows if k.startswith('fixed')]
    for label in order:
        row = rows[label]
        mean = f'{row["mean"] * MM:.3f}'
        worst = f'{row["worst"] * MM:.3f}'
        if label == best_mean:
            mean = f'**{mean}** (best fixed)'
        if label == best_worst:
            worst = f'**{worst}** (best fixed)'
        lines.append(f'| {label} | {mean} | {worst} | {row["impacts"]} |')
    return '\n'.join(lines)


def _settings_markdown(settings):
    values = settings.as_parameters()
    return ', '.join(f'{s.name} {values[s.name]}{(" " + s.unit) if s.unit else ""}'
                     for s in SETTINGS)


def _shortcomings(ramp):
    best_mean, best_worst = _best_fixed(ramp)
    return [
        '## Where the controllers fall short, and what was tried', '',
        f'- The worst window of the schedule on the ramp ({ramp["schedule"]["worst"] * MM:.2f}'
        f' mm) is the passage of the resonance at 96-99 rad/s: the schedule holds 7 mm there'
        ' (the optimum from rest at 98 rad/s), the body starts impacting at about 97.5 rad/s'
        f' and the onset kicks the casing. {best_worst.capitalize()} lets the impacts start'
        ' later, at about'
        f' 99 rad/s, with a smaller kick ({ramp[best_worst]["worst"] * MM:.2f} mm), but its'
        f' mean is {ramp[best_worst]["mean"] * MM:.2f} mm. So against the best worst window'
        ' of any fixed clearance the acceptance is missed; against any single fixed clearance'
        ' the schedule is better in both numbers except that one.',
        '- Tried (once, not rerun by this command): a finer schedule, omega every 0.5 rad/s'
        ' and clearances every 0.5 mm over 88-112 rad/s (`analyze optimal --omegas'
        ' 88:112:0.5 --clearances 0.0005:0.020:0.0005`) spliced into the shipped one. The ramp'
        ' then gave 2.12 / 12.34 mm (cliff_aware) and 2.73 / 18.61 mm (linear): no better. The'
        ' onset transient is not in a map of steady states from rest, whatever its resolution.',
        f'- From about 133 to 158 rad/s on the ramp {best_mean} (the best fixed mean) leaves'
        " 0.4-1.1 mm, the schedule's 1 mm 0.7-2.0 mm: once impacting, the 2-mm impact"
        ' regime goes on as omega rises, while from rest at 2 mm the body does not reach the stops'
        ' there, so the schedule (every run from rest) cannot know it. A schedule computed by'
        ' continuation (each omega started from the state of the previous one) could; that is'
        ' a change to `analyze optimal`, not made here.',
        '- extremum_seeking: its worst windows are at 94-97 rad/s (about 15 mm): perturbing'
        ' +/-0.5 mm around 6 mm it slips into the violent impact regime below 96 rad/s before'
        ' the measured p2p can lead it out; elsewhere the perturbation costs short bumps of'
        ' p2p every half period (1 s). It needs no model and still beats the inertia regime.',
        '- step: after the step down (135 -> 105 rad/s) the estimate needs about 0.15 s (the'
        ' history breaks on a 22 % jump) and the clearance 0.25 s (1 -> 6 mm at 20 mm/s):'
        " that transient is the schedule's worst window there.",
        '']


def write_report(results, docs, params, settings=None, out=None):
    """Write docs/control.md, docs/figures/control_*.png (and out/summary.json); return table."""
    settings = settings or ControllerSettings()
    docs = Path(docs)
    (docs / 'figures').mkdir(parents=True, exist_ok=True)
    table, verdicts = summary(results)
    for name, runs in results.items():
        scenario_figure(name, runs, table[name], docs / 'figures' / f'control_{name}.png')
    summary_figure(table, docs / 'figures' / 'control_summary.png')
    tracking = {}
    for name, runs in results.items():
        steps = tracking_after_steps(_by_label(runs)['schedule'], SCENARIOS[name])
        if steps:
            tracking[name] = steps
    text = [
        '# Active clearance control on the twin: closed-loop scenarios',
        '',
        'Generated by `analyze control` (rotor_impact_sim/control/scenario.py and report.py);'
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
        f' the body never reaches a stop) run the same scenario without a controller.',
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
                 ' the mean over the last 4 half-periods (control/signals.py; schedule-mode'
                 ' run). The issue asks for 1 % within 2 s.', '',
                 '| scenario | step at [s] | within 1 % after [s] | worst error 2 s after'
                 ' the step, until the next |', '|---|---:|---:|---:|']
        for name, steps in tracking.items():
            for step in steps:
                text.append(f'| {name} | {step["step_time_s"]:g} | '
                            f'{step["settling_time_s"]:.3f} | '
                            f'{step["worst_error_after_2s"] * 100:.2g} % |')
        text.append('')
    if 'ramp' in table:
        ramp = table['ramp']
        best_mean, best_worst = _best_fixed(ramp)
        yes = {True: 'yes', False: 'NO'}
        undominated = ', '.join(verdicts['fixed_not_dominated_by_schedule'])
        text += [
            '## Acceptance (ramp)', '',
            f'- schedule better than the fixed clearance with the best mean ({best_mean}: '
            f'{ramp[best_mean]["mean"] * MM:.3f} / {ramp[best_mean]["worst"] * MM:.3f} mm),'
            f' mean and worst: {yes[verdicts["schedule_beats_fixed_of_best_mean"]]} (schedule'
            f' {ramp["schedule"]["mean"] * MM:.3f} / {ramp["schedule"]["worst"] * MM:.3f} mm)',
            f'- schedule better than the best fixed mean and, separately, the best fixed worst'
            f' window ({best_worst}: {ramp[best_worst]["worst"] * MM:.3f} mm):'
            f' {yes[verdicts["schedule_beats_best_fixed"]]}; fixed clearances the schedule does'
            f' not beat in both: {undominated or "none"}',
            f'- extremum_seeking better than the inertia regime, mean and worst:'
            f' {yes[verdicts["extremum_seeking_beats_inertia"]]} (extremum_seeking'
            f' {ramp["extremum_seeking"]["mean"] * MM:.3f} /'
            f' {ramp["extremum_seeking"]["worst"] * MM:.3f} mm; inertia'
            f' {ramp["inertia"]["mean"] * MM:.3f} / {ramp["inertia"]["worst"] * MM:.3f} mm)',
            '']
    text += [
        '## How the schedule is read between its entries, and why', '',
        '`schedule_policy: cliff_aware` (the default) against plain linear interpolation'
        ' (the row "schedule, linear interpolation"). The optimal-clearance data show two'
        ' kinds of entry. Where the best run had impacts, the p2p rises gently below the'
        ' optimal clearance and jumps just above it (the impact regime is lost), and the'
        ' optimum falls as omega rises: between two such entries the smaller clearance is the'
        ' safe side. Where the best run had no impacts, the entry is only the smallest of a tie'
        ' (every larger clearance gave the same p2p, the stops untouched from rest), while a'
        ' smaller one can start a violent impact regime (92-96 rad/s: 15-20 mm against 6-8 mm);'
        ' there the controller keeps the clearance in force if it is larger. Read linearly,'
        ' the entries put the clearance between an optimum and the cliff above it whenever the'
        ' optimum moves, which costs little on the way up in omega but a lot on the way down'
        ' (the "ramp_down" scenario). An earlier version that replaced every no-impact entry'
        ' by the inertia clearance was dropped: above 155 rad/s it opened the stops under a'
        ' body still impacting at 1 mm, and the release cost a 5 mm transient.', '']
    if 'ramp' in table:
        text += _shortcomings(table['ramp'])
    (docs / 'control.md').write_text('\n'.join(text), encoding='utf-8')
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / 'summary.json').write_text(json.dumps(
            {'table': table, 'verdicts': verdicts, 'tracking': tracking}, indent=2,
            default=float), encoding='utf-8')
    return table, verdicts, tracking
