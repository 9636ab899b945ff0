"""`analyze`: the paper's computational procedure on the command line.

    analyze map --omega 100                       # Figs. 4-6: p2p over clearance x mass
    analyze response --omegas 60:190:1 --masses 7,8,9
    analyze optimal --omegas 60:190:2             # Figs. 11/12, writes a schedule file
    analyze bifurcation --omegas 60:190:0.5 --clearance optimal
    analyze portrait --omega 185 --clearance 0.001
    analyze bag runs/today                        # a recorded run: p2p over time, spectrum
    analyze calibrate runs/ramp --out fitted.yaml # fit k_1, b, k_t, m_t to a recorded run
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
import json
import math
from pathlib import Path
import sys
import time

import numpy as np
import yaml

from . import calibration, figures, motion, studies
from .clearance_path import check_selection, DEFAULT_CHANGE_PENALTY, DEFAULT_NEIGHBOURHOOD
from .output import prepare_directory, prepare_file, replace_atomically
from .runner import check_plan, Interrupted, MAX_RUNS, Runner, RunSettings
from ..command_line import entry_point, path_argument
from ..control import cli as control_cli
from ..core.config import load_model_parameters
from ..core.parameters import ModelParameters, PARAMETER_SPECS, ParameterError

# Parameters every rclpy node declares besides its own.
ROS_NODE_PARAMETERS = ('use_sim_time', 'start_type_description_service')
MODEL_DOES_NOT_EXPLAIN = 3  # calibrate's exit code: written, but the model misses the record
OPTIMAL_SEARCH_CLEARANCES = '0.001:0.020:0.001'  # [m] --clearance optimal without --schedule


def parse_range(text, name):
    """'a:b:step' (inclusive of b) or 'a,b,c' -> sorted float array without repeats.

    Errors name the option.
    """
    try:
        if ':' in text:
            parts = [float(v) for v in text.split(':')]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if not all(map(math.isfinite, parts)):
                raise argparse.ArgumentTypeError(f'{name}: non-finite value in {text!r}')
            if not step > 0:
                raise argparse.ArgumentTypeError(f'{name}: step must be > 0 in {text!r}')
            if stop < start:
                raise argparse.ArgumentTypeError(
                    f'{name}: reversed range {text!r} (stop {stop:g} < start {start:g})')
            spans = (stop - start) / step  # may overflow to inf: a count beyond any limit
            if not spans + 1 <= MAX_RUNS:
                count = (f'{math.floor(spans + 1e-9) + 1}' if math.isfinite(spans)
                         else 'too many')
                raise argparse.ArgumentTypeError(
                    f'{name}: {text!r} has {count} values; at most {MAX_RUNS}: use a '
                    'larger step')
            count = math.floor(spans + 1e-9) + 1
            values = start + step * np.arange(count)
        else:
            values = np.unique([float(v) for v in text.split(',') if v.strip()])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'{name}: {text!r} is not START:STOP:STEP or a comma list of numbers') from None
    if values.size == 0:
        raise argparse.ArgumentTypeError(f'{name}: empty range {text!r}')
    if not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f'{name}: non-finite value in {text!r}')
    return values


def _range_type(name):
    return lambda text: parse_range(text, name)


def _variants_type(text):
    try:
        return studies.parse_variants(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _variants(args):
    """Return the model variants --robust-to asks for: ((parameter name, factor), ...)."""
    return tuple(variant for group in args.robust_to or () for variant in group)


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


def build_parser():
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
    for name, p in sub.choices.items():
        if name != 'calibrate':
            _add_common(p)
    return parser


def _names_type(text):
    try:
        return calibration.check_fitted_names(
            [name.strip() for name in text.split(',') if name.strip()])
    except calibration.CalibrationError as error:
        raise argparse.ArgumentTypeError(f'--fit: {error}') from None


def parameter_options(args):
    """Return {model parameter: value} of the per-parameter options given (--impact-mass ...)."""
    overrides = {name: getattr(args, name) for name in PARAMETER_SPECS
                 if getattr(args, name, None) is not None}
    if getattr(args, 'gravity_reference', None):
        overrides['gravity_reference'] = args.gravity_reference
    return overrides


def base_parameters(args, **fixed):
    """Model parameters from --params, the per-parameter options and fixed values."""
    overrides = parameter_options(args)
    overrides.update({k: v for k, v in fixed.items() if v is not None})
    if args.params is None:
        return load_model_parameters(**overrides)
    # The simulator's own names (ROS-side modules, so imported only for a --params file).
    from ..simulator_node import NODE_NAME
    from ..simulator_parameters import ALL_PARAMETER_NAMES
    return load_model_parameters(args.params, node=NODE_NAME,
                                 accepted_names=ALL_PARAMETER_NAMES + ROS_NODE_PARAMETERS,
                                 **overrides)


def settings_from(args, n_poincare=0):
    """Return the RunSettings the run options ask for."""
    return RunSettings(t_end=args.t_end, window_start=args.window_start, rtol=args.rtol,
                       atol=args.atol, n_poincare=n_poincare)


def _check_values(name, values, low, high, unit):
    bad = values[~((values >= low) & (values <= high))]
    if bad.size:
        raise ValueError(f'{name}: {bad[0]:g} {unit} is outside [{low:g}, {high:g}] {unit}')


def _validate_axes(args):
    """Refuse bad sweep axes before any work starts (the parameters validate themselves)."""
    for name, key in (('--clearances', 'upper_clearance'), ('--masses', 'impact_mass'),
                      ('--omegas', 'excitation_frequency'),
                      ('--coupling-dampings', 'coupling_damping')):
        values = getattr(args, name[2:].replace('-', '_'), None)
        if values is not None:
            spec = PARAMETER_SPECS[key]
            low = np.nextafter(spec.minimum, 1) if not spec.minimum_inclusive else spec.minimum
            _check_values(name, values, low, spec.maximum, spec.unit)


def _fixed_parameters(args):
    """Return the model parameters a command sets from options of its own."""
    if args.command == 'map':
        return {'excitation_frequency': args.omega}
    if args.command == 'portrait':
        return {'excitation_frequency': args.omega, 'upper_clearance': args.clearance,
                'lower_clearance': args.clearance}
    return {}


def _bifurcation_clearances(args, base):
    """c_1 = c_2 [m] per omega for `bifurcation`, or None when they are to be computed."""
    if args.clearance != 'optimal':
        if args.schedule:
            raise ValueError(f'--schedule is read only with --clearance optimal, and '
                             f'--clearance is {args.clearance!r}: give one of the two')
        try:
            clearance = float(args.clearance)
        except ValueError:
            raise ValueError(f'--clearance: {args.clearance!r} is neither a number [m] '
                             'nor "optimal"') from None
        try:
            base.replace(upper_clearance=clearance, lower_clearance=clearance)
        except ParameterError as error:
            raise ParameterError(f'--clearance: {error}') from None
        return np.full(args.omegas.shape, clearance)
    if args.schedule:
        return symmetric_schedule_clearances(args.schedule, args.omegas)
    return None


def _planned_runs(args, base):
    """How many runs the command asks for (the convergence check's included)."""
    if args.command == 'map':
        return args.clearances.size * args.masses.size * (1 if args.no_check else 2)
    if args.command == 'response':
        sizes = [len(v) if v is not None else 1
                 for v in (args.masses, args.coupling_dampings, args.clearances)]
        return sizes[0] * sizes[1] * (sizes[2] + int(args.no_stops)) * args.omegas.size
    if args.command == 'optimal':
        if args.independent_stops:  # each model's grid, + the no-stop reference
            return args.omegas.size * (args.clearances.size ** 2 * (1 + len(_variants(args)))
                                       + 1)
        return args.omegas.size * (args.clearances.size + 1)
    if args.command == 'bifurcation':
        searched = 0
        if _bifurcation_clearances(args, base) is None:
            searched = parse_range(OPTIMAL_SEARCH_CLEARANCES, 'clearances').size + 1
        return args.omegas.size * (1 + searched)
    return 0


def validate(args: argparse.Namespace) -> None:
    """Refuse, naming the problem, anything in args that would fail later; runs nothing.

    Raises ValueError (ParameterError), MemoryError (too much asked) or FileNotFoundError.
    """
    _validate_axes(args)
    if args.command in ('bag', 'calibrate'):
        if not args.bag.exists():
            raise FileNotFoundError(f'no bag at {args.bag}')
        if args.run is not None and args.run < 1:
            raise ValueError(f'--run {args.run}: runs are counted from 1')
        if args.command == 'calibrate':
            base = base_parameters(args)
            for name in args.fit:
                if not getattr(base, name) > 0:
                    raise ValueError(
                        f'--fit {name}: it is {getattr(base, name):g} in the base parameters; '
                        'the fit works on a log scale and needs a positive start '
                        f'(--{name.replace("_", "-")} VALUE)')
            calibration.check_sensor_noise(args.add_sensor_noise, args.seed)
            if args.sensor_noise is not None:
                calibration.check_sensor_noise(args.sensor_noise, 0)
        return
    if args.command == 'reproduce':
        return
    base = base_parameters(args, **_fixed_parameters(args))
    if args.command == 'control':
        return
    if args.command == 'optimal':
        if args.independent_stops:
            check_selection(DEFAULT_NEIGHBOURHOOD if args.neighbourhood is None
                            else args.neighbourhood,
                            DEFAULT_CHANGE_PENALTY if args.change_penalty is None
                            else args.change_penalty)
            studies.variant_parameters(base, _variants(args))  # in range, or refused
        else:
            for name, value in (('--neighbourhood', args.neighbourhood),
                                ('--change-penalty', args.change_penalty),
                                ('--robust-to', args.robust_to)):
                if value is not None:
                    raise ValueError(f'{name} applies only with --independent-stops')
    if args.command == 'portrait':
        motion.check_character_times(base.excitation_frequency, args.t_end, args.transient)
        # One run whose samples are kept every PORTRAIT_SAMPLE_STEP after the transient.
        check_plan(1, RunSettings(t_end=args.t_end, window_start=args.transient,
                                  sample_step=motion.PORTRAIT_SAMPLE_STEP), concurrent=1)
        return
    if args.command == 'bifurcation' and args.periods < 1:
        raise ValueError(f'--periods {args.periods}: a bifurcation diagram needs at least one '
                         'stroboscopic point per omega')
    settings = settings_from(args, n_poincare=args.periods if args.command == 'bifurcation'
                             else 0)
    check_plan(_planned_runs(args, base), settings)


def _save_numbers(path, **arrays):
    with replace_atomically(path) as stream:
        np.savez(stream, **arrays)


def _write_table(path, header, columns):
    with replace_atomically(path, 'w', encoding='utf-8') as stream:
        np.savetxt(stream, np.column_stack(columns), delimiter=',', header=','.join(header),
                   comments='')


def _short(value):
    """Return a value of the summary as a few characters: 4 significant digits."""
    if isinstance(value, (float, np.floating)):
        return f'{float(value):.4g}'
    if isinstance(value, (list, tuple)):
        if len(value) <= 4 and all(not isinstance(v, (dict, list, tuple)) for v in value):
            return '[' + ', '.join(_short(v) for v in value) + ']'
        return f'{len(value)} entries (summary.json)'
    if isinstance(value, dict):
        return ', '.join(f'{k} {_short(v)}' for k, v in value.items())
    return str(value)


def _summary(out, payload):
    """Write payload to summary.json whole, and print it short: a line per entry."""
    with replace_atomically(out / 'summary.json', 'w', encoding='utf-8') as stream:
        json.dump(payload, stream, indent=2, default=float)
    for key, value in payload.items():
        print(f'{key}: {_short(value)}')


def run_map(args, runner, out):
    base = base_parameters(args, **_fixed_parameters(args))
    settings = settings_from(args)
    start = time.perf_counter()
    result = studies.clearance_mass_map(runner, base, args.clearances, args.masses, settings,
                                        check=not args.no_check)
    wall = time.perf_counter() - start
    _save_numbers(out / 'map.npz', **result)
    cc, mm = np.meshgrid(result['clearance'], result['impact_mass'], indexing='ij')
    columns = [cc.ravel(), mm.ravel(), result['casing_p2p'].ravel(),
               result['body_p2p'].ravel(), result['window_impacts'].ravel()]
    header = ['clearance_m', 'impact_mass_kg', 'casing_p2p_m', 'body_p2p_m', 'window_impacts']
    if 'relative_change' in result:
        columns.append(result['relative_change'].ravel())
        header.append('p2p_change_tightened')
    _write_table(out / 'map.csv', header, columns)
    figures.map_figure(result, base.excitation_frequency, out / 'map.png')
    p2p = result['casing_p2p']
    best = np.unravel_index(np.nanargmin(p2p), p2p.shape)
    free = result['window_impacts'] == 0
    payload = {'omega': base.excitation_frequency, 'runs': int(p2p.size), 'wall_time_s': wall,
               'window': [settings.window_start, settings.t_end],
               'best': {'clearance': result['clearance'][best[0]],
                        'impact_mass': result['impact_mass'][best[1]], 'casing_p2p': p2p[best],
                        'impacts': int(result['window_impacts'][best])}}
    if np.any(free):
        fbest = np.unravel_index(np.nanargmin(np.where(free, p2p, np.inf)), p2p.shape)
        payload['best_without_impacts'] = {
            'clearance': result['clearance'][fbest[0]],
            'impact_mass': result['impact_mass'][fbest[1]], 'casing_p2p': p2p[fbest]}
    if 'relative_change' in result:
        change = result['relative_change']
        payload['convergence'] = {
            'limit': studies.CONVERGENCE_LIMIT,
            'converged_fraction': float(np.mean(change < studies.CONVERGENCE_LIMIT)),
            'max_relative_change': float(np.nanmax(change)),
            # Every one: the figure counts them all, and summary.json holds the whole.
            'not_converged': [{'clearance': float(result['clearance'][i]),
                               'impact_mass': float(result['impact_mass'][j]),
                               'relative_change': float(change[i, j])}
                              for i, j in zip(*np.nonzero(
                                  ~(change < studies.CONVERGENCE_LIMIT)))]}
    _summary(out, payload)


def _series(args, base):
    masses = args.masses if args.masses is not None else [base.impact_mass]
    clearances = args.clearances if args.clearances is not None else [base.upper_clearance]
    dampings = (args.coupling_dampings if args.coupling_dampings is not None
                else [base.coupling_damping])
    series = []
    for m in masses:
        for b in dampings:
            stops = [(f'c = {c * 1e3:g} mm', c) for c in clearances]
            if args.no_stops:
                stops.append(('no stops', studies.NO_STOPS))
            for text, c in stops:
                series.append((f'm_t = {m:g} kg, b_t = {b:g}, {text}',
                               {'impact_mass': m, 'coupling_damping': b, 'upper_clearance': c,
                                'lower_clearance': c}))
    return series


def run_response(args, runner, out):
    base = base_parameters(args)
    series = _series(args, base)
    result = studies.frequency_response(runner, base, args.omegas, series, settings_from(args))
    _save_numbers(out / 'response.npz', **{k: v for k, v in result.items() if k != 'labels'},
                  labels=np.array(result['labels']))
    header = ['omega_rad_s'] + [f'{kind} [{label}]' for label in result['labels']
                                for kind in ('casing_p2p_m', 'body_p2p_m', 'impacts')]
    columns = [result['omega']]
    for i in range(len(series)):
        columns += [result['casing_p2p'][i], result['body_p2p'][i], result['window_impacts'][i]]
    _write_table(out / 'response.csv', header, columns)
    figures.response_figure(result, out / 'response.png', 'p2p against omega')
    # A series whose every run failed (said on stderr by the runner) has no minimum: None.
    payload = {'series': [{'label': label,
                           'min_casing_p2p': float(np.nanmin(row)) if ran else None,
                           'at_omega': float(result['omega'][np.nanargmin(row)]) if ran else None}
                          for label, row in zip(result['labels'], result['casing_p2p'])
                          for ran in [bool(np.any(np.isfinite(row)))]]}
    _summary(out, payload)


def run_optimal(args, runner, out):
    if args.independent_stops:
        return run_optimal_pairs(args, runner, out)
    base = base_parameters(args)
    settings = settings_from(args)
    result = studies.optimal_clearance(runner, base, args.omegas, args.clearances, settings)
    _save_numbers(out / 'optimal.npz', **result)
    _write_table(out / 'optimal.csv',
                 ['omega_rad_s', 'best_clearance_m', 'best_casing_p2p_m', 'impacts',
                  'no_stop_casing_p2p_m'],
                 [result['omega'], result['best_clearance'], result['best_p2p'],
                  result['best_impacts'], result['no_stop_p2p']])
    figures.optimal_figure(result, out / 'optimal.png',
                           f'm_t = {base.impact_mass:g} kg, b_t = {base.coupling_damping:g}')
    schedule = args.schedule or out / 'schedule.yaml'
    with replace_atomically(schedule, 'w', encoding='utf-8') as stream:
        yaml.safe_dump(studies.schedule_document(result, base, settings), stream,
                       sort_keys=False)
    below = result['omega'][result['no_stop_p2p'] < 2 * base.excitation_amplitude]
    _summary(out, {'schedule': str(schedule),
                   'no_stops_below_ground_from_omega': float(below.min()) if below.size
                   else None,
                   'entries': len(result['omega'])})


def run_optimal_pairs(args, runner, out):
    base = base_parameters(args)
    settings = settings_from(args)
    if args.neighbourhood is None:
        args.neighbourhood = DEFAULT_NEIGHBOURHOOD
    if args.change_penalty is None:
        args.change_penalty = DEFAULT_CHANGE_PENALTY
    result = studies.optimal_clearance_pairs(runner, base, args.omegas, args.clearances,
                                             settings, args.neighbourhood,
                                             args.change_penalty, _variants(args))
    _save_numbers(out / 'optimal_pairs.npz', **result)
    _write_table(out / 'optimal_pairs.csv',
                 ['omega_rad_s', 'upper_clearance_m', 'lower_clearance_m', 'casing_p2p_m',
                  'neighbourhood_worst_casing_p2p_m', 'impacts', 'no_stop_casing_p2p_m'],
                 [result['omega'], result['best_upper_clearance'],
                  result['best_lower_clearance'], result['best_p2p'],
                  result['best_neighbourhood_worst_p2p'], result['best_impacts'],
                  result['no_stop_p2p']])
    figures.optimal_pairs_figure(result, out / 'optimal_pairs.png',
                                 f'm_t = {base.impact_mass:g} kg, b_t = '
                                 f'{base.coupling_damping:g}')
    schedule = args.schedule or out / 'schedule.yaml'
    with replace_atomically(schedule, 'w', encoding='utf-8') as stream:
        stream.write(f'# Written by `analyze optimal --independent-stops` for omega '
                     f'{args.omegas[0]:g}-{args.omegas[-1]:g} rad/s and '
                     f'{args.clearances.size} clearances per stop, '
                     f'{args.clearances[0]:g}-{args.clearances[-1]:g} m'
                     + ''.join(f', --robust-to {name}={factor:g}'
                               for name, factor in _variants(args)) + '.\n')
        yaml.safe_dump(studies.pair_schedule_document(result, base, settings), stream,
                       sort_keys=False)
    _summary(out, {'schedule': str(schedule), 'entries': len(result['omega']),
                   'mean_casing_p2p_m': float(np.mean(result['best_p2p'])),
                   'one_sided_entries': int(np.sum(
                       np.abs(result['best_upper_clearance'] - result['best_lower_clearance'])
                       > 0.0))})


def symmetric_schedule_clearances(path, omegas):
    """c_1 = c_2 [m] at each omega from a schedule file; refuse one that sets stops apart."""
    from ..control.schedule import ClearanceSchedule
    schedule = ClearanceSchedule.from_file(path, policy='linear')
    if schedule.independent_stops:
        raise ValueError(f'{path}: sets c_1 and c_2 apart; a bifurcation diagram here needs '
                         'c_1 = c_2 (e.g. config/clearance_schedule_symmetric.yaml)')
    return np.array([schedule.clearances(w)[0] for w in omegas])


def run_bifurcation(args, runner, out):
    base = base_parameters(args)
    settings = settings_from(args, n_poincare=args.periods)
    clearances = _bifurcation_clearances(args, base)
    if clearances is None:
        opt = studies.optimal_clearance(runner, base, args.omegas,
                                        parse_range(OPTIMAL_SEARCH_CLEARANCES, '--clearances'),
                                        settings)
        clearances = opt['best_clearance']
    result = studies.bifurcation(runner, base, args.omegas, clearances, settings)
    _save_numbers(out / 'bifurcation.npz', **result)
    figures.bifurcation_figure(result, out / 'bifurcation.png',
                               f'm_t = {base.impact_mass:g} kg, b_t = {base.coupling_damping:g}')
    counts = {str(k): int(np.sum(result['periodicity'] == k))
              for k in np.unique(result['periodicity'])}
    _summary(out, {'periodicity_counts': counts, 'note': '0 = no period up to 12T'})


def run_portrait(args, runner, out):
    base = base_parameters(args, **_fixed_parameters(args))
    result = motion.motion_character(base, t_end=args.t_end, transient=args.transient)
    _save_numbers(out / 'portrait.npz', **result)
    figures.portrait_figure(result, out / 'portrait.png',
                            f'omega = {base.excitation_frequency:g} rad/s, c = '
                            f'{base.upper_clearance * 1e3:g} mm')
    _summary(out, {'verdict': result['verdict'], 'period_count': result['period_count'],
                   'poincare_spread_m': result['section_spread'],
                   'poincare_tolerance_m': result['section_tolerance'],
                   'lyapunov_per_s': result['lyapunov'],
                   'impacts_per_second': result['impacts_per_second'],
                   'casing_p2p_m': result['casing_p2p']})


def run_bag(args, runner, out):
    from ..bag import read_joint_states
    result = motion.recorded_motion(read_joint_states(args.bag), args.namespace,
                                    window=args.window, last=args.last, run=args.run)
    _save_numbers(out / 'bag.npz', **result)
    _write_table(out / 'casing_p2p.csv', ['window_end_s', 'casing_p2p_m'],
                 [result['window_end'], result['casing_p2p']])
    title = f'recorded run: {args.bag}' + (f' (run {result["run"]} of {result["runs"]})'
                                           if result['runs'] > 1 else '')
    figures.recorded_figure(result, out / 'bag.png', title)
    p2p = result['casing_p2p']
    read = np.isfinite(p2p)
    payload = {'bag': str(args.bag), 'run': result['run'], 'runs': result['runs']}
    if result['run_note']:
        payload['run_note'] = result['run_note']
    payload.update({
        'states': result['states'], 'missing_states': result['missing_states'],
        'missing_share': result['missing_share'], 'gaps': result['gaps_note'],
        'omega_from_baseplate': result['omega'],
        # None when every window holds a long gap (a run that skipped many ticks).
        'casing_p2p_last_window_m': float(p2p[read][-1]) if np.any(read) else None,
        'casing_p2p_max_m': float(np.max(p2p[read])) if np.any(read) else None,
        'p2p_windows_read': f'{np.count_nonzero(read)} of {p2p.size} (the others hold a gap)',
        'verdict': result['verdict'], 'period_count': result['period_count'],
        'poincare_spread_m': result['section_spread'],
        'poincare_tolerance_m': result['section_tolerance'],
        'lyapunov': result['lyapunov_note']})
    _summary(out, payload)


def base_parameter_values(args):
    """Return the simulator's parameters from --params (or config/params.yaml), the options."""
    from ..core.config import read_ros_parameters, share_file
    from ..simulator_node import NODE_NAME
    path = args.params or share_file('config/params.yaml')
    values = read_ros_parameters(path, NODE_NAME)
    values.update(parameter_options(args))
    return values, path


def _progress_line(text):
    print(f'\r{text}    ', end='', file=sys.stderr, flush=True)


def run_calibrate(args, out):
    """Fit, print the table and write the parameters file; return the Calibration."""
    base = base_parameters(args)
    recording, notes = calibration.read_recording(
        args.bag, args.namespace, (base.upper_clearance, base.lower_clearance), args.run)
    if args.sensor_noise is None:
        noise = calibration.record_noise(recording)
    else:
        noise = calibration.SensorNoise(args.sensor_noise, args.sensor_noise, 'stated')
    if args.add_sensor_noise > 0:
        recording = calibration.with_sensor_noise(recording, args.add_sensor_noise, args.seed)
        notes.append(f'added white noise of {args.add_sensor_noise:g} m rms to the positions '
                     f'(seed {args.seed})')
        noise = calibration.SensorNoise(math.hypot(noise.casing, args.add_sensor_noise),
                                        math.hypot(noise.baseplate, args.add_sensor_noise),
                                        f'{noise.source}, with the added')
    show = not args.no_progress and sys.stderr.isatty()
    result = calibration.calibrate(recording, base, args.fit, progress=_progress_line if show
                                   else None, noise=noise)
    if show:
        print(file=sys.stderr)
    values, base_path = base_parameter_values(args)
    text = calibration.parameters_file_text(values, result, str(args.bag), str(base_path),
                                            notes)
    with replace_atomically(out, 'w', encoding='utf-8') as stream:
        stream.write(text)
    excitation = result.excitation
    print(f'{args.bag}: {recording.t.size} states over {recording.t[-1]:.1f} s; excitation '
          f'A = {excitation.amplitude * 1e3:.4g} mm, alpha = {excitation.rise_rate:.3g} 1/s, '
          f'omega {np.min(excitation.knot_omegas):.1f}-{np.max(excitation.knot_omegas):.1f} '
          f'rad/s; clearances {recording.upper_clearance * 1e3:g}, '
          f'{recording.lower_clearance * 1e3:g} mm')
    print(calibration.result_table(result))
    print(f'{result.residual_count // 2} frequencies, {result.frequency_range[0]:.1f}-'
          f'{result.frequency_range[1]:.1f} rad/s; rms residual {result.initial_rms_residual:.3g} '
          f'at the start, {result.rms_residual:.3g} fitted; {result.simulations} runs in '
          f'{result.wall_time:.1f} s')
    for note in notes + result.notes:
        print(f'note: {note}')
    print(result.verdict.text())
    if args.figure:
        figures.calibration_residuals_figure(result, args.figure,
                                             f'analyze calibrate {args.bag}')
    return result


def _work(args, out):
    """Validate, then run the command; return its exit code."""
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
        from .reproduce import reproduce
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
def main(argv=None):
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
