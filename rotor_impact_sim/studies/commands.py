"""The work of each `analyze` command: run its study, write its figure, numbers and summary.

Each run_<command>(args, runner, out) reads the parsed options (options.py has validated them),
runs the study through the Runner and writes into the folder out: a PNG, the numbers (.npz and
.csv) and summary.json, printing the summary short. run_calibrate writes the fitted parameters
file out.
"""

import argparse
import json
import math
from pathlib import Path
import sys
import time

import numpy as np
from rotor_impact_sim.studies import calibration, figures, motion, studies
from rotor_impact_sim.studies.clearance_path import DEFAULT_CHANGE_PENALTY, DEFAULT_NEIGHBOURHOOD
from rotor_impact_sim.studies.options import (base_parameter_values, base_parameters,
                                              bifurcation_clearances, fixed_parameters,
                                              model_variants, OPTIMAL_SEARCH_CLEARANCES,
                                              parse_range, settings_from)
from rotor_impact_sim.studies.output import replace_atomically
from rotor_impact_sim.studies.runner import Runner
import yaml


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


def run_map(args: argparse.Namespace, runner: Runner, out: Path) -> None:
    base = base_parameters(args, **fixed_parameters(args))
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


def run_response(args: argparse.Namespace, runner: Runner, out: Path) -> None:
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


def run_optimal(args: argparse.Namespace, runner: Runner, out: Path) -> None:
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


def run_optimal_pairs(args: argparse.Namespace, runner: Runner, out: Path) -> None:
    base = base_parameters(args)
    settings = settings_from(args)
    if args.neighbourhood is None:
        args.neighbourhood = DEFAULT_NEIGHBOURHOOD
    if args.change_penalty is None:
        args.change_penalty = DEFAULT_CHANGE_PENALTY
    result = studies.optimal_clearance_pairs(runner, base, args.omegas, args.clearances,
                                             settings, args.neighbourhood,
                                             args.change_penalty, model_variants(args))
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
                               for name, factor in model_variants(args)) + '.\n')
        yaml.safe_dump(studies.pair_schedule_document(result, base, settings), stream,
                       sort_keys=False)
    _summary(out, {'schedule': str(schedule), 'entries': len(result['omega']),
                   'mean_casing_p2p_m': float(np.mean(result['best_p2p'])),
                   'one_sided_entries': int(np.sum(
                       np.abs(result['best_upper_clearance'] - result['best_lower_clearance'])
                       > 0.0))})


def run_bifurcation(args: argparse.Namespace, runner: Runner, out: Path) -> None:
    base = base_parameters(args)
    settings = settings_from(args, n_poincare=args.periods)
    clearances = bifurcation_clearances(args, base)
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


def run_portrait(args: argparse.Namespace, runner: Runner, out: Path) -> None:
    base = base_parameters(args, **fixed_parameters(args))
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


def run_bag(args: argparse.Namespace, runner: Runner, out: Path) -> None:
    from rotor_impact_sim.bag import read_joint_states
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


def _progress_line(text):
    print(f'\r{text}    ', end='', file=sys.stderr, flush=True)


def run_calibrate(args: argparse.Namespace, out: Path) -> 'calibration.Calibration':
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
