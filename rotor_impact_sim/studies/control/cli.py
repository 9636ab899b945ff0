"""`analyze control`: the closed-loop scenarios, written to docs/control.md and docs/figures/.

Kept here rather than in studies/cli.py, which only registers the subcommand (add_parser)
and hands over (run). The model options common to every `analyze` subcommand set the model
(the scenario then fixes m_t = 25 kg and b_t = 0); the run options --t-end, --window-start,
--rtol, --atol and --scheduler do not apply: the scenarios have their own spans and use the
node's integrator settings, on the local cores.
"""

import json
import os
from pathlib import Path
import time

from rotor_impact_sim.control.settings import ControllerSettings
from rotor_impact_sim.core.command_line import path_argument
from rotor_impact_sim.studies.control.plants import PLANTS
from rotor_impact_sim.studies.control.scenario import (default_schedule, run_scenarios,
                                                       scenario_parameters, SCENARIOS,
                                                       write_numbers)
from rotor_impact_sim.studies.control.steady import STEADY_OMEGAS
from rotor_impact_sim.studies.output import prepare_directory


def add_parser(subparsers):
    """Register `control` on the `analyze` subparsers; return the parser."""
    parser = subparsers.add_parser(
        'control', allow_abbrev=False,
        help='closed-loop scenarios: schedule, extremum seeking, fixed, inertia -> docs/')
    parser.add_argument('--scenarios', default=','.join(SCENARIOS),
                        help=f'comma list of {", ".join(SCENARIOS)} (default all)')
    parser.add_argument('--docs', type=path_argument, default=Path('docs'),
                        help='where control.md and figures/control_*.png go (docs)')
    parser.add_argument('--processes', type=int, default=None,
                        help='worker processes (default: one per core)')
    parser.add_argument('--schedule', type=path_argument, default=None,
                        help='schedule YAML (default the shipped config/clearance_schedule.yaml)')
    parser.add_argument('--plants', default=None,
                        help="instead: the default controller on perturbed plants ('all' or a "
                        f"comma list of {', '.join(PLANTS).replace('%', '%%')}) against the best "
                        "fixed settings for each -> the section 'Plants that are not the model' "
                        'of control.md')
    parser.add_argument('--steady', default=None, metavar='PLANTS',
                        help='instead: omega held from rest at each of --steady-omegas, the '
                        'default controller against the best fixed pair in hindsight, on these'
                        " plants ('all' or a comma list, as --plants) -> the section 'Steady "
                        "speeds' of control.md")
    parser.add_argument('--steady-omegas', default=None, metavar='OMEGAS',
                        help='with --steady: comma list of omega [rad/s], each within 60-190 '
                        '(default: ' + ','.join(f'{w:g}' for w in STEADY_OMEGAS) + ')')
    parser.add_argument('--step-pairs', default=None, metavar='PLANTS',
                        help='instead: every choice of one pair per omega on the step scenario,'
                        " on these plants ('all' or a comma list, as --plants) -> the section"
                        " 'What the step allows a schedule' of control.md")
    return parser


def run(args, params):
    """Run the scenarios the options ask for and write the report; return the exit code."""
    from rotor_impact_sim.studies.control.report import write_report
    names = [name.strip() for name in args.scenarios.split(',') if name.strip()]
    unknown = [name for name in names if name not in SCENARIOS]
    if unknown or not names:
        raise ValueError(f'--scenarios: unknown {", ".join(unknown) or "(empty)"}; known: '
                         f'{", ".join(SCENARIOS)}')
    if args.scheduler:
        raise ValueError('--scheduler: the control scenarios run on the local cores only')
    if args.processes is not None and args.processes < 1:
        raise ValueError(f'--processes must be >= 1, got {args.processes}')
    out = args.out or Path('results') / 'control'
    studies = [option for option, value in (('--plants', args.plants),
                                            ('--step-pairs', args.step_pairs),
                                            ('--steady', args.steady)) if value is not None]
    if len(studies) > 1:
        raise ValueError(f'{" and ".join(studies)}: one at a time, each writes its own section')
    if args.steady_omegas is not None and args.steady is None:
        raise ValueError('--steady-omegas: only with --steady')
    if args.steady is not None:
        return _run_steady(args, params, out)
    if args.plants is not None:
        return _run_plants(args, params, names, out)
    if args.step_pairs is not None:
        return _run_step_pairs(args, params, out)
    settings = ControllerSettings()
    if args.schedule is not None:
        default_schedule(settings, args.schedule)  # refused now, not after the runs
    _prepare_outputs(args.docs, out)
    started = time.perf_counter()
    results = run_scenarios(names, params, settings, args.schedule, args.processes)
    write_numbers(results, out)
    table, verdicts, tracking = write_report(results, args.docs, scenario_parameters(params),
                                             settings, out, args.schedule)
    print(f'{sum(len(r) for r in results.values())} runs in '
          f'{time.perf_counter() - started:.0f} s; wrote {args.docs / "control.md"}')
    for name, rows in table.items():
        print(f'{name}:')
        labels = ('schedule', 'schedule, cliff_aware reading', 'schedule, c_1 = c_2',
                  'extremum_seeking', 'inertia', verdicts.get('best_fixed_mean'),
                  verdicts.get('best_fixed_worst'), verdicts.get('best_fixed_pair_mean'),
                  verdicts.get('best_fixed_pair_worst'))
        for label in dict.fromkeys(labels):
            if label in rows:
                print(f'  {label:32s} mean {rows[label]["mean"] * 1e3:7.3f} mm, worst '
                      f'{rows[label]["worst"] * 1e3:7.3f} mm')
    for name, steps in tracking.items():
        for step in steps:
            print(f'{name}: omega estimate within 1 % {step["settling_time_s"]:.3f} s after the '
                  f'step at {step["step_time_s"]:g} s')
    print(' '.join(f'{k}: {v}' for k, v in verdicts.items()))
    return 0


def _prepare_outputs(docs, out):
    """Create docs/figures and out, or refuse them (ValueError): before the minutes of runs."""
    prepare_directory(docs / 'figures', '--docs')
    prepare_directory(out)


def _plant_names(text, option):
    """Return the plants a comma list names ('all': every one); refuse an unknown name."""
    plants = (list(PLANTS) if text.strip() == 'all'
              else [name.strip() for name in text.split(',') if name.strip()])
    unknown = [name for name in plants if name not in PLANTS]
    if unknown or not plants:
        raise ValueError(f'{option}: unknown {", ".join(repr(n) for n in unknown) or "(empty)"};'
                         f' known: all, {", ".join(PLANTS)}')
    return plants


def _run_plants(args, params, names, out):
    from rotor_impact_sim.studies.control.plants import run_plants, section_markdown, write_section
    plants = _plant_names(args.plants, '--plants')
    if args.schedule is not None:
        raise ValueError('--schedule: the plants comparison runs the shipped schedule only')
    _prepare_outputs(args.docs, out)
    processes = args.processes or os.cpu_count() or 1
    started = time.perf_counter()
    table = run_plants(plants, names, params, processes)
    seconds = time.perf_counter() - started
    lines = section_markdown(table, seconds, processes)
    args.docs.mkdir(parents=True, exist_ok=True)
    write_section(args.docs / 'control.md', lines)
    out.mkdir(parents=True, exist_ok=True)
    (out / 'plants.json').write_text(json.dumps(
        [{'plant': plant, 'scenario': name, 'rows': rows}
         for (plant, name), rows in table.items()], indent=1), encoding='utf-8')
    print('\n'.join(line for line in lines if line.startswith(('|', 'The goal'))))
    print(f'{sum(len(r) for r in table.values())} runs in {seconds:.0f} s; wrote '
          f'{args.docs / "control.md"} (section) and {out / "plants.json"}')
    return 0


def _steady_omegas(text):
    """Return the omegas [rad/s] of --steady-omegas; refuse what is not a number in 60-190."""
    if text is None:
        return STEADY_OMEGAS
    omegas = []
    for item in text.split(','):
        try:
            omega = float(item)
        except ValueError:
            raise ValueError(f'--steady-omegas: {item.strip()!r} is not a number') from None
        if not 60.0 <= omega <= 190.0:
            raise ValueError(f'--steady-omegas: {omega:g} rad/s lies outside 60-190 rad/s (the '
                             "schedule's range)")
        omegas.append(omega)
    return tuple(omegas)


def _run_steady(args, params, out):
    from rotor_impact_sim.studies.control.plants import write_section
    from rotor_impact_sim.studies.control.steady import run_steady, SECTION, section_markdown
    plants = _plant_names(args.steady, '--steady')
    omegas = _steady_omegas(args.steady_omegas)
    if args.schedule is not None:
        raise ValueError('--schedule: the steady study runs the shipped schedule only')
    if args.scenarios != ','.join(SCENARIOS):
        raise ValueError('--scenarios: the steady study runs its own held omegas')
    _prepare_outputs(args.docs, out)
    processes = args.processes or os.cpu_count() or 1
    started = time.perf_counter()
    table = run_steady(plants, omegas, params, processes)
    seconds = time.perf_counter() - started
    lines = section_markdown(table, seconds, processes)
    write_section(args.docs / 'control.md', lines, SECTION)
    (out / 'steady.json').write_text(json.dumps(
        [{'plant': plant, 'omega': omega,
          'rows': {label: vars(row) for label, row in rows.items()}}
         for (plant, omega), rows in table.items()], indent=0), encoding='utf-8')
    print('\n'.join(line for line in lines if line.startswith(('|', 'The goal'))))
    print(f'{sum(len(r) for r in table.values())} runs in {seconds:.0f} s; wrote '
          f'{args.docs / "control.md"} (section) and {out / "steady.json"}')
    return 0


def _run_step_pairs(args, params, out):
    from rotor_impact_sim.studies.control.plants import write_section
    from rotor_impact_sim.studies.control.step_pairs import run_study, SECTION, section_markdown
    plants = _plant_names(args.step_pairs, '--step-pairs')
    if args.schedule is not None:
        raise ValueError('--schedule: the step study runs no schedule, only pairs')
    if args.scenarios != ','.join(SCENARIOS):
        raise ValueError('--scenarios: the step study runs the step scenario only')
    _prepare_outputs(args.docs, out)
    processes = args.processes or os.cpu_count() or 1
    started = time.perf_counter()
    result = run_study(plants, params, processes=processes)
    seconds = time.perf_counter() - started
    lines = section_markdown(result, seconds, processes)
    write_section(args.docs / 'control.md', lines, SECTION)
    (out / 'step_pairs.json').write_text(json.dumps(
        [{'plant': plant, 'first': list(first), 'second': list(second), 'mean': mean,
          'worst': worst}
         for plant, entry in result.items()
         for (first, second), (mean, worst) in entry['choices'].items()], indent=0),
        encoding='utf-8')
    print('\n'.join(line for line in lines if line.startswith(('|', 'Over'))))
    print(f'{sum(len(e["choices"]) for e in result.values())} choices in {seconds:.0f} s; wrote '
          f'{args.docs / "control.md"} (section) and {out / "step_pairs.json"}')
    return 0
