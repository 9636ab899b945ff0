"""`analyze`: the paper's computational procedure on the command line.

    analyze map --omega 100                       # Figs. 4-6: p2p over clearance x mass
    analyze response --omegas 60:190:1 --masses 7,8,9
    analyze optimal --omegas 60:190:2             # Figs. 11/12, writes a schedule file
    analyze bifurcation --omegas 60:190:0.5 --clearance optimal
    analyze portrait --omega 185 --clearance 0.001
    analyze bag runs/today                        # a recorded run: p2p over time, spectrum
    analyze calibrate runs/ramp --out fitted.yaml # fit k_1, b, k_t, m_t to a recorded run
    analyze shadow runs/machine --namespace /m1   # when the machine drifted, and what changed
    analyze reproduce                             # docs/REPRODUCTION.md and its figures
    analyze control                               # closed-loop scenarios -> docs/control.md

Every model parameter is an option (--impact-mass 22 ...), defaults from config/params.yaml.
Ranges are START:STOP:STEP (inclusive) or comma lists, in SI units (m, kg, rad/s).
Each command writes a PNG, the numbers (.npz and .csv) and summary.json into --out
(calibrate: the fitted parameters file).
Bad input is refused before any work starts (exit 2), Ctrl-C keeps the finished runs
(exit 130); --debug shows the traceback of an error.
"""

import argparse
from pathlib import Path
import sys
from typing import List, Optional

from rotor_impact_sim.core.command_line import entry_point, path_argument
from rotor_impact_sim.core.parameters import ModelParameters, PARAMETER_SPECS
from rotor_impact_sim.studies import calibration, shadow_command, studies
from rotor_impact_sim.studies.clearance_path import DEFAULT_CHANGE_PENALTY, DEFAULT_NEIGHBOURHOOD
from rotor_impact_sim.studies.commands import (run_bag, run_bifurcation, run_calibrate, run_map,
                                               run_optimal, run_portrait, run_response)
from rotor_impact_sim.studies.control import cli as control_cli
from rotor_impact_sim.studies.options import base_parameters, parse_range, validate
from rotor_impact_sim.studies.output import prepare_directory, prepare_file
from rotor_impact_sim.studies.runner import Interrupted, Runner

MODEL_DOES_NOT_EXPLAIN = 3  # calibrate's exit code: written, but the model misses the record


def _range_type(name):
    return lambda text: parse_range(text, name)


def _variants_type(text):
    try:
        return studies.parse_variants(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _add_model_options(parser):
    model = parser.add_argument_group('model parameters (SI; default config/params.yaml)')
    model.add_argument('--params', type=path_argument,
                       help='a ROS parameters YAML file to start from')
    for name, spec in PARAMETER_SPECS.items():
        model.add_argument('--' + name.replace('_', '-'), dest=name, type=float,
                           metavar=spec.unit.replace(' ', ''),
                           help=f'{spec.symbol} [{spec.unit}]: {spec.description}')
    model.add_argument('--gravity-reference', dest='gravity_reference',
                       choices=['equilibrium', 'absolute'])


def _add_common(parser):
    _add_model_options(parser)
    run = parser.add_argument_group('runs')
    run.add_argument('--t-end', type=float, default=10.0, help='simulated time [s] (10)')
    run.add_argument('--window-start', type=float, default=8.0,
                     help='p2p is read over [window start, t_end] [s] (8)')
    # Ten times the integrator's defaults (1e-7, 1e-10): a sweep runs thousands of runs, and
    # map's convergence check reruns each at the integrator's defaults to show where it matters.
    run.add_argument('--rtol', type=float, default=1e-6,
                     help="relative tolerance (1e-6, ten times the simulator's 1e-7: sweeps "
                     'are many runs; map checks each at 1e-7)')
    run.add_argument('--atol', type=float, default=1e-9,
                     help="absolute tolerance [m] (1e-9, ten times the simulator's 1e-10)")
    run.add_argument('--out', type=path_argument, help='output folder (default results/<command>)')
    run.add_argument('--scheduler', metavar='ADDRESS',
                     help='send the runs to this Dask scheduler instead of local cores')
    run.add_argument('--no-progress', action='store_true', help='no progress bar')
    run.add_argument('--debug', action='store_true',
                     help='show the traceback of an error, not only its message')


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog='analyze', description=__doc__.split('\n\n')[0], allow_abbrev=False,
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    sub = parser.add_subparsers(dest='command', required=True)

    p = sub.add_parser(
        'map', allow_abbrev=False,
        help='p2p and impact occurrence over clearance x impact mass')
    p.add_argument('--omega', type=float, default=None, help='excitation frequency [rad/s]')
    p.add_argument('--clearances', type=_range_type('--clearances'),
                   default=parse_range('0.001:0.020:0.001', 'clearances'), help='[m]')
    p.add_argument('--masses', type=_range_type('--masses'),
                   default=parse_range('1:40:1', 'masses'), help='[kg]')
    p.add_argument('--no-check', action='store_true',
                   help='skip the convergence check (tolerances tightened tenfold)')

    p = sub.add_parser(
        'response', allow_abbrev=False,
        help='p2p against omega for several settings')
    p.add_argument('--omegas', type=_range_type('--omegas'),
                   default=parse_range('60:190:1', 'omegas'), help='[rad/s]')
    p.add_argument('--masses', type=_range_type('--masses'), help='impact masses [kg]')
    p.add_argument('--clearances', type=_range_type('--clearances'),
                   help='clearances c_1 = c_2 [m] (default: the parameter value)')
    p.add_argument('--coupling-dampings', type=_range_type('--coupling-dampings'),
                   help='b_t values [N s/m]')
    p.add_argument('--no-stops', action='store_true',
                   help='also the impact body without stops (unlimited movement)')

    p = sub.add_parser(
        'optimal', allow_abbrev=False,
        help='the clearance of least casing p2p against omega')
    p.add_argument('--omegas', type=_range_type('--omegas'),
                   default=parse_range('60:190:2', 'omegas'), help='[rad/s]')
    p.add_argument('--clearances', type=_range_type('--clearances'),
                   default=parse_range('0.001:0.020:0.001', 'clearances'), help='[m]')
    p.add_argument('--schedule', type=path_argument,
                   help='write the schedule YAML here (default <out>/schedule.yaml)')
    p.add_argument('--independent-stops', action='store_true',
                   help='search c_1 x c_2 (the paper: c_1 = c_2) and write a schedule of '
                   'robust pairs (config/clearance_schedule.yaml is one)')
    p.add_argument('--neighbourhood', type=int, default=None,
                   help='with --independent-stops: score each pair by the worst p2p within '
                   f'this many grid steps of it (default {DEFAULT_NEIGHBOURHOOD})')
    p.add_argument('--change-penalty', type=float, default=None,
                   help='with --independent-stops: m of p2p per m of clearance moved between '
                   f'two omegas (default {DEFAULT_CHANGE_PENALTY:g})')
    p.add_argument('--robust-to', metavar='NAME=FACTOR[,FACTOR...]', action='append',
                   type=_variants_type, default=None,
                   help='with --independent-stops: also run the grid for the model with this '
                   'parameter times each factor (repeat for others; e.g. '
                   'suspension_stiffness=0.9,1.1), and score each pair by its mean p2p over '
                   'the model and these variants')

    p = sub.add_parser(
        'bifurcation', allow_abbrev=False,
        help='Y - Y_t once per period against omega')
    p.add_argument('--omegas', type=_range_type('--omegas'),
                   default=parse_range('60:190:1', 'omegas'), help='[rad/s]')
    p.add_argument('--clearance', default='optimal',
                   help="c_1 = c_2 [m], or 'optimal' (from --schedule, else computed)")
    p.add_argument('--schedule', type=path_argument, help='schedule YAML for --clearance optimal')
    p.add_argument('--periods', type=int, default=40, help='stroboscopic points per omega')

    p = sub.add_parser(
        'portrait', allow_abbrev=False,
        help='phase portrait, spectrum and the motion character')
    p.add_argument('--omega', type=float, help='excitation frequency [rad/s]')
    p.add_argument('--clearance', type=float, help='c_1 = c_2 [m]')
    p.add_argument('--transient', type=float, default=5.0,
                   help='seconds left out before the portrait (5)')

    p = sub.add_parser(
        'bag', allow_abbrev=False,
        help='casing p2p over time, portrait and spectrum of a recorded run (rosbag2 MCAP)')
    p.add_argument('bag', type=path_argument,
                   help='bag directory or .mcap file written by the recorder')
    p.add_argument('--namespace', default='', help="the twin's namespace, if any")
    p.add_argument('--window', type=float, default=1.0, help='p2p window [s] (1)')
    p.add_argument('--last', type=float, default=2.0,
                   help='seconds at the end for portrait, spectrum and section (2)')
    p.add_argument('--run', type=int, default=None, metavar='N',
                   help='of a recording that holds several runs (a reset, a restart, two '
                   'simulators on one topic), read run N (from 1; default the longest)')

    calibrate = sub.add_parser(
        'calibrate', allow_abbrev=False,
        help='fit k_1, b, k_t, m_t (or --fit ...) to a recorded run, with 95 %% intervals')
    calibrate.add_argument('bag', type=path_argument,
                           help='bag directory or .mcap file of a run from rest, best a ramp '
                           'of omega through the resonances (docs/calibration.md)')
    calibrate.add_argument('--namespace', default='', help="the twin's namespace, if any")
    calibrate.add_argument('--run', type=int, default=None, metavar='N',
                           help='of a recording that holds several runs (a reset, a restart, '
                           'two simulators on one topic), fit to run N (from 1; default the '
                           'longest)')
    calibrate.add_argument('--out', type=path_argument,
                           help='the fitted parameters file (default '
                           'results/calibrate/fitted_params.yaml)')
    calibrate.add_argument('--fit', type=_names_type,
                           default=','.join(calibration.DEFAULT_FITTED),
                           help='comma list of the model parameters to fit (default '
                           f'{",".join(calibration.DEFAULT_FITTED)})')
    calibrate.add_argument('--add-sensor-noise', type=float, default=0.0, metavar='M',
                           help='add white noise of M m rms to the recorded positions '
                           "first: a real machine's sensors on a twin's exact record")
    calibrate.add_argument('--seed', type=int, default=0, help='of the added noise (0)')
    calibrate.add_argument('--sensor-noise', type=float, metavar='M',
                           help="the rms noise of the machine's displacement sensors [m], if "
                           'known (default: estimated from the record); the verdict compares '
                           'the residuals with it')
    calibrate.add_argument('--figure', type=path_argument, metavar='PNG',
                           help='also draw the residuals over frequency, in units of the '
                           "noise's, into this PNG")
    calibrate.add_argument('--no-progress', action='store_true', help='no progress line')
    calibrate.add_argument('--debug', action='store_true',
                           help='show the traceback of an error, not only its message')
    _add_model_options(calibrate)

    p = sub.add_parser(
        'reproduce', allow_abbrev=False,
        help='regenerate docs/REPRODUCTION.md and its figures')
    p.add_argument('--docs', type=path_argument, default=Path('docs'), help='docs folder (docs)')
    control_cli.add_parser(sub)
    _add_model_options(shadow_command.add_parser(sub))
    for name, p in sub.choices.items():
        if name not in ('calibrate', 'shadow'):
            _add_common(p)
    return parser


def _names_type(text):
    try:
        return calibration.check_fitted_names(
            [name.strip() for name in text.split(',') if name.strip()])
    except calibration.CalibrationError as error:
        raise argparse.ArgumentTypeError(f'--fit: {error}') from None


def _work(args, out):
    """Validate, then run the command; return its exit code."""
    if args.command == 'shadow':  # it checks its own input (shadow_command.run)
        return shadow_command.run(args, base_parameters(args))
    validate(args)
    if args.command == 'calibrate':
        prepare_file(out, '--out')
        if args.figure:
            prepare_file(args.figure, '--figure')
        result = run_calibrate(args, out)
        print(f'wrote {out}', file=sys.stderr)
        return 0 if result.verdict.explains else MODEL_DOES_NOT_EXPLAIN
    if args.command == 'control':
        return control_cli.run(args, base_parameters(args))
    progress = False if args.no_progress else None
    if args.command == 'reproduce':
        from rotor_impact_sim.studies.reproduce import reproduce
        prepare_directory(args.docs / 'figures', '--docs')
        with Runner(cache_dir=Path('results') / '.cache', scheduler=args.scheduler,
                    progress=False) as runner:
            reproduce(args.docs, runner)
        return 0
    prepare_directory(out)
    if args.command == 'optimal' and args.schedule is not None:
        prepare_file(args.schedule, '--schedule')
    with Runner(cache_dir=out / '.cache', scheduler=args.scheduler,
                progress=progress) as runner:
        if args.scheduler:
            runner.client()  # an unreachable scheduler is bad input: refused before the runs
        {'map': run_map, 'response': run_response, 'optimal': run_optimal,
         'bifurcation': run_bifurcation, 'portrait': run_portrait,
         'bag': run_bag}[args.command](args, runner, out)
    print(f'wrote {out}/', file=sys.stderr)
    return 0


@entry_point('analyze')
def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of `analyze` (console script and `ros2 run rotor_impact_sim analyze`).

    Exit 0 done, 2 bad input (the message names it), 130 Ctrl-C (finished runs are kept),
    1 a file that could not be written or read during the work; calibrate: 3 fitted and
    written, but the model does not explain the recording (MODEL_DOES_NOT_EXPLAIN).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    out = args.out or Path('results') / args.command
    if args.command == 'calibrate' and args.out is None:
        out = out / 'fitted_params.yaml'
    prefix = f'analyze {args.command}'
    line_break = '\n' if sys.stderr.isatty() else ''  # a progress bar leaves its line open
    try:
        return _work(args, out)
    except Interrupted as stop:
        print(f'{line_break}{prefix}: {stop}', file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        cache = out / '.cache'
        kept = (f'finished runs are kept in {cache}; the same command resumes'
                if cache.is_dir() else 'nothing was kept')
        print(f'{line_break}{prefix}: interrupted: {kept}', file=sys.stderr)
        return 130
    except (ValueError, MemoryError, FileNotFoundError) as error:
        if args.debug:
            raise
        print(f'{prefix}: error: {error or "out of memory"}', file=sys.stderr)
        return 2
    except OSError as error:
        if args.debug:
            raise
        print(f'{prefix}: error: {error}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())

__all__ = ['main', 'ModelParameters']
