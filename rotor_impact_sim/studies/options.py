"""What the `analyze` options mean: ranges, the model parameters and run settings they give.

cli.py builds the parser; this module reads the parsed options (an argparse.Namespace) into
model parameters, run settings and per-command values, and refuses, naming the problem, any
that would fail later (validate), before any work starts.
"""

import argparse
import math
import os
from typing import Optional, Tuple

import numpy as np
from rotor_impact_sim.core.config import load_model_parameters
from rotor_impact_sim.core.parameters import ModelParameters, PARAMETER_SPECS, ParameterError
from rotor_impact_sim.studies import calibration, motion, studies
from rotor_impact_sim.studies.clearance_path import (check_selection, DEFAULT_CHANGE_PENALTY,
                                                     DEFAULT_NEIGHBOURHOOD)
from rotor_impact_sim.studies.runner import check_plan, MAX_RUNS, RunSettings

# Parameters every rclpy node declares besides its own.
ROS_NODE_PARAMETERS = ('use_sim_time', 'start_type_description_service')
OPTIMAL_SEARCH_CLEARANCES = '0.001:0.020:0.001'  # [m] --clearance optimal without --schedule


def parse_range(text: str, name: str) -> np.ndarray:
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


def model_variants(args: argparse.Namespace) -> tuple:
    """Return the model variants --robust-to asks for: ((parameter name, factor), ...)."""
    return tuple(variant for group in args.robust_to or () for variant in group)


def parameter_options(args: argparse.Namespace) -> dict:
    """Return {model parameter: value} of the per-parameter options given (--impact-mass ...)."""
    overrides = {name: getattr(args, name) for name in PARAMETER_SPECS
                 if getattr(args, name, None) is not None}
    if getattr(args, 'gravity_reference', None):
        overrides['gravity_reference'] = args.gravity_reference
    return overrides


def base_parameters(args: argparse.Namespace, **fixed) -> ModelParameters:
    """Model parameters from --params, the per-parameter options and fixed values."""
    overrides = parameter_options(args)
    overrides.update({k: v for k, v in fixed.items() if v is not None})
    if args.params is None:
        return load_model_parameters(**overrides)
    # The simulator's own names (ROS-side modules, so imported only for a --params file).
    from rotor_impact_sim.interface.simulator_parameters import ALL_PARAMETER_NAMES
    from rotor_impact_sim.interface.topics import SIMULATOR_NODE as NODE_NAME
    return load_model_parameters(args.params, node=NODE_NAME,
                                 accepted_names=ALL_PARAMETER_NAMES + ROS_NODE_PARAMETERS,
                                 **overrides)


def settings_from(args: argparse.Namespace, n_poincare: int = 0) -> RunSettings:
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


def fixed_parameters(args: argparse.Namespace) -> dict:
    """Return the model parameters a command sets from options of its own."""
    if args.command == 'map':
        return {'excitation_frequency': args.omega}
    if args.command == 'portrait':
        return {'excitation_frequency': args.omega, 'upper_clearance': args.clearance,
                'lower_clearance': args.clearance}
    return {}


def bifurcation_clearances(args: argparse.Namespace,
                           base: ModelParameters) -> Optional[np.ndarray]:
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
            return args.omegas.size * (args.clearances.size ** 2 * (1 + len(model_variants(args)))
                                       + 1)
        return args.omegas.size * (args.clearances.size + 1)
    if args.command == 'bifurcation':
        searched = 0
        if bifurcation_clearances(args, base) is None:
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
    base = base_parameters(args, **fixed_parameters(args))
    if args.command == 'control':
        return
    if args.command == 'optimal':
        if args.independent_stops:
            check_selection(DEFAULT_NEIGHBOURHOOD if args.neighbourhood is None
                            else args.neighbourhood,
                            DEFAULT_CHANGE_PENALTY if args.change_penalty is None
                            else args.change_penalty)
            studies.variant_parameters(base, model_variants(args))  # in range, or refused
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


def symmetric_schedule_clearances(path: os.PathLike, omegas: np.ndarray) -> np.ndarray:
    """c_1 = c_2 [m] at each omega from a schedule file; refuse one that sets stops apart."""
    from rotor_impact_sim.control.schedule import ClearanceSchedule
    schedule = ClearanceSchedule.from_file(path, policy='linear')
    if schedule.independent_stops:
        raise ValueError(f'{path}: sets c_1 and c_2 apart; a bifurcation diagram here needs '
                         'c_1 = c_2 (e.g. config/clearance_schedule_symmetric.yaml)')
    return np.array([schedule.clearances(w)[0] for w in omegas])


def base_parameter_values(args: argparse.Namespace) -> Tuple[dict, os.PathLike]:
    """Return the simulator's parameters from --params (or config/params.yaml), the options."""
    from rotor_impact_sim.core.config import read_ros_parameters, share_file
    from rotor_impact_sim.interface.topics import SIMULATOR_NODE as NODE_NAME
    path = args.params or share_file('config/params.yaml')
    values = read_ros_parameters(path, NODE_NAME)
    values.update(parameter_options(args))
    return values, path
