"""The paper's sweeps as functions of model parameters.

Maps, responses, optimal clearance (and the schedules it gives) and bifurcation diagrams; the
character of one motion, simulated or recorded, is motion.py's. No ROS, no files, no figures here.

Every study returns plain numpy arrays in SI units inside a dict, so the command line, the
reproduction report and the tests all read the same numbers.
"""

import math
from typing import Sequence

import numpy as np
from rotor_impact_sim.core.parameters import ModelParameters, PARAMETER_SPECS, ParameterError
from rotor_impact_sim.core.sweep import (METRIC_BODY_P2P, METRIC_CASING_P2P, METRIC_RELATIVE_P2P,
                                         METRIC_STATUS, METRIC_WINDOW_IMPACTS)
from rotor_impact_sim.studies.clearance_path import (check_selection, DEFAULT_CHANGE_PENALTY,
                                                     DEFAULT_NEIGHBOURHOOD, neighbourhood_worst,
                                                     smooth_path)
from rotor_impact_sim.studies.motion import poincare_period, SECTION_TOLERANCE
from rotor_impact_sim.studies.runner import Runner, RunSettings

NO_STOPS = 1.0  # m: the largest clearance allowed; the paper's "unlimited movement"
CONVERGENCE_LIMIT = 5e-3  # relative change of p2p allowed when tolerances tighten tenfold


def rows_for(base: ModelParameters, changes: Sequence[dict]) -> np.ndarray:
    """Packed rows for base parameters with each dict of changes (validated)."""
    return np.array([base.replace(**c).to_array() for c in changes])


def _unpack(metrics):
    return {'casing_p2p': metrics[:, METRIC_CASING_P2P], 'body_p2p': metrics[:, METRIC_BODY_P2P],
            'window_impacts': metrics[:, METRIC_WINDOW_IMPACTS].astype(int),
            'status': metrics[:, METRIC_STATUS].astype(int)}


def convergence(runner: Runner, rows: np.ndarray, settings: RunSettings, metrics: np.ndarray,
                label: str = 'convergence check') -> dict:
    """Relative change of casing p2p per run when both tolerances are divided by 10.

    Runs whose change exceeds CONVERGENCE_LIMIT are sensitive to the last digits of the
    integration: chaotic motion, where p2p over a finite window is itself a fluctuating
    quantity, or a graze of a stop. They are reported, not hidden.
    """
    tight, _ = runner.run(rows, settings.tightened(10.0), label=label)
    p2p = metrics[:, METRIC_CASING_P2P]
    change = np.abs(tight[:, METRIC_CASING_P2P] - p2p) / np.maximum(np.abs(p2p), 1e-12)
    return {'relative_change': change, 'converged': change < CONVERGENCE_LIMIT,
            'tight_casing_p2p': tight[:, METRIC_CASING_P2P]}


def clearance_mass_map(runner: Runner, base: ModelParameters, clearances: np.ndarray,
                       masses: np.ndarray, settings: RunSettings, check: bool = True) -> dict:
    """Casing p2p and impact occurrence over clearance c_1 = c_2 x impact mass (Figs. 4-6)."""
    changes = [{'upper_clearance': c, 'lower_clearance': c, 'impact_mass': m}
               for c in clearances for m in masses]
    rows = rows_for(base, changes)
    metrics, _ = runner.run(rows, settings, label='map')
    shape = (len(clearances), len(masses))
    out = {k: v.reshape(shape) for k, v in _unpack(metrics).items()}
    out.update(clearance=np.asarray(clearances, float), impact_mass=np.asarray(masses, float))
    if check:
        conv = convergence(runner, rows, settings, metrics)
        out['relative_change'] = conv['relative_change'].reshape(shape)
    return out


def frequency_response(runner: Runner, base: ModelParameters, omegas: np.ndarray,
                       series: Sequence[tuple], settings: RunSettings) -> dict:
    """p2p of casing and impact body against omega for each labelled dict of changes.

    series: [(label, changes), ...]; e.g. ('no stops', dict(upper_clearance=1.0, ...)).
    """
    labels = [label for label, _ in series]
    changes = [dict(changes, excitation_frequency=w) for _, changes in series for w in omegas]
    metrics, _ = runner.run(rows_for(base, changes), settings, label='response')
    shape = (len(series), len(omegas))
    out = {k: v.reshape(shape) for k, v in _unpack(metrics).items()}
    out.update(omega=np.asarray(omegas, float), labels=labels)
    return out


def optimal_clearance(runner: Runner, base: ModelParameters, omegas: np.ndarray,
                      clearances: np.ndarray, settings: RunSettings) -> dict:
    """For each omega the clearance c_1 = c_2 of least casing p2p, and the no-stop p2p.

    Returns per omega: the best clearance, its p2p and impacts, and the p2p without stops
    (the impact body as an inertia damper); 'regime' says which of the two is better.
    """
    grid = [{'excitation_frequency': w, 'upper_clearance': c, 'lower_clearance': c}
            for w in omegas for c in list(clearances) + [NO_STOPS]]
    metrics, _ = runner.run(rows_for(base, grid), settings, label='optimal clearance')
    shape = (len(omegas), len(clearances) + 1)
    res = {k: v.reshape(shape) for k, v in _unpack(metrics).items()}
    with_stops = np.where(np.isfinite(res['casing_p2p'][:, :-1]), res['casing_p2p'][:, :-1],
                          np.inf)
    best = np.argmin(with_stops, axis=1)
    idx = np.arange(len(omegas))
    out = {'omega': np.asarray(omegas, float), 'clearance': np.asarray(clearances, float),
           'p2p': res['casing_p2p'][:, :-1], 'body_p2p': res['body_p2p'][:, :-1],
           'impacts': res['window_impacts'][:, :-1],
           'best_clearance': np.asarray(clearances, float)[best],
           'best_p2p': with_stops[idx, best], 'best_impacts': res['window_impacts'][idx, best],
           'no_stop_p2p': res['casing_p2p'][:, -1], 'no_stop_body_p2p': res['body_p2p'][:, -1]}
    out['regime'] = np.where(out['best_impacts'] > 0, 'impact', 'inertia')
    return out


GRID_PARAMETERS = ('excitation_frequency', 'upper_clearance', 'lower_clearance')


def parse_variants(text: str) -> tuple:
    """Parse 'NAME=FACTOR[,FACTOR...]' into ((NAME, FACTOR), ...); ValueError says what is wrong.

    NAME is a model parameter (not one the pair grid sets); each FACTOR a finite number > 0.
    """
    name, separator, factors = text.partition('=')
    name = name.strip()
    if not separator or not name or not factors.strip():
        raise ValueError(f'{text!r}: expected NAME=FACTOR[,FACTOR...], e.g. '
                         'suspension_stiffness=0.9,1.1')
    if name not in PARAMETER_SPECS:
        raise ValueError(f'{text!r}: {name!r} is not a model parameter (one of '
                         f'{", ".join(PARAMETER_SPECS)})')
    if name in GRID_PARAMETERS:
        raise ValueError(f'{text!r}: {name} is set by the grid of omegas and clearances')
    variants = []
    for item in factors.split(','):
        try:
            factor = float(item)
        except ValueError:
            raise ValueError(f'{text!r}: factor {item.strip()!r} is not a number') from None
        if not (math.isfinite(factor) and factor > 0.0):
            raise ValueError(f'{text!r}: factor {item.strip()!r} must be a finite number > 0')
        variants.append((name, factor))
    return tuple(variants)


def variant_parameters(base: ModelParameters, variants: Sequence[tuple]) -> list:
    """Return base with each variant's parameters multiplied: [ModelParameters].

    variants: ((model parameter name, factor), ...), one parameter changed per variant.
    """
    models = []
    for name, factor in variants:
        try:
            models.append(base.scaled(**{name: factor}))
        except ParameterError as error:
            raise ParameterError(f'the variant {name} x {factor:g}: {error}') from None
    return models


def optimal_clearance_pairs(runner: Runner, base: ModelParameters, omegas: np.ndarray,
                            clearances: np.ndarray, settings: RunSettings,
                            neighbourhood: int = DEFAULT_NEIGHBOURHOOD,
                            change_penalty: float = DEFAULT_CHANGE_PENALTY,
                            variants: Sequence[tuple] = ()) -> dict:
    """For each omega a pair (c_1, c_2) from independent stops, chosen to be robust.

    Runs every omega x c_1 x c_2 of the grid from rest (and the no-stop reference), then
    picks per omega the pair of clearance_path: the worst p2p of each cell's neighbourhood,
    joined over omega by the smooth path (see that module). The paper fixes c_1 = c_2 "for
    simplicity"; a controller that sets each stop can do better, most of all below the
    resonance, where one stop alone damps and two make the motion violent.

    variants ((parameter name, factor), ...): models the machine may be instead of base (a
    parameter known to +/- 10 %, say). The grid is run for each as well, and a pair is scored
    by its mean p2p over base and the variants: a cliff a few per cent of stiffness or mass
    away moves the best cell of one model onto it, and the mean keeps the choice off it.
    The entries' p2p, impacts and no-stop p2p stay those of base, the model the controller
    reads them as.
    """
    check_selection(neighbourhood, change_penalty)  # before the runs, not after
    models = [base] + variant_parameters(base, variants)
    clearances = np.asarray(clearances, float)
    n = clearances.size
    k = len(omegas)
    grid = [{'excitation_frequency': w, 'upper_clearance': a, 'lower_clearance': b}
            for w in omegas for a in clearances for b in clearances]
    free = [{'excitation_frequency': w, 'upper_clearance': NO_STOPS,
             'lower_clearance': NO_STOPS} for w in omegas]
    rows = np.concatenate([rows_for(models[0], grid + free)]
                          + [rows_for(model, grid) for model in models[1:]])
    metrics, _ = runner.run(rows, settings, label='optimal clearance pairs')
    res = _unpack(metrics)
    p2p = res['casing_p2p'][:k * n * n].reshape(k, n, n)
    impacts = res['window_impacts'][:k * n * n].reshape(k, n, n)
    no_stop = res['casing_p2p'][k * n * n:k * n * n + k]
    variant_p2p = res['casing_p2p'][k * n * n + k:].reshape(len(variants), k, n, n)
    design = np.concatenate([p2p[np.newaxis], variant_p2p]).mean(axis=0)
    robust = neighbourhood_worst(design, neighbourhood)
    upper, lower = smooth_path(robust, clearances, clearances, change_penalty)
    idx = np.arange(k)
    return {'omega': np.asarray(omegas, float), 'clearance': clearances, 'p2p': p2p,
            'impacts': impacts, 'design_p2p': design, 'neighbourhood_worst_p2p': robust,
            'best_upper_clearance': clearances[upper],
            'best_lower_clearance': clearances[lower],
            'best_p2p': p2p[idx, upper, lower],
            'best_neighbourhood_worst_p2p': robust[idx, upper, lower],
            'best_impacts': impacts[idx, upper, lower],
            'no_stop_p2p': no_stop,
            'neighbourhood': int(neighbourhood), 'change_penalty': float(change_penalty),
            'variants': tuple((str(name), float(factor)) for name, factor in variants)}


def _settings_entry(settings):
    return {'t_end': settings.t_end, 'window': [settings.window_start, settings.t_end],
            'rtol': settings.rtol, 'atol': settings.atol}


def pair_schedule_document(result: dict, base: ModelParameters, settings: RunSettings) -> dict:
    """Return the optimal_clearance_pairs result as the schedule the controller loads."""
    entries = []
    for k, w in enumerate(result['omega']):
        entries.append({'omega': float(w),
                        'upper_clearance': float(result['best_upper_clearance'][k]),
                        'lower_clearance': float(result['best_lower_clearance'][k]),
                        'casing_p2p': float(result['best_p2p'][k]),
                        'neighbourhood_worst_casing_p2p':
                            float(result['best_neighbourhood_worst_p2p'][k]),
                        'impacts_in_window': int(result['best_impacts'][k]),
                        'no_stop_casing_p2p': float(result['no_stop_p2p'][k])})
    variants = result['variants']
    scored = ('casing p2p' if not variants else
              f'mean casing p2p over the model below and {len(variants)} variants of it '
              '(selection: robust_to)')
    selection = {'neighbourhood': result['neighbourhood'],
                 'change_penalty': result['change_penalty']}
    if variants:
        selection['robust_to'] = [{name: factor} for name, factor in variants]
    return {
        'description': 'Clearances c_1 (upper) and c_2 (lower) [m] for each excitation '
        'frequency omega [rad/s], the stops set independently: per omega the pair whose '
        'neighbourhood (+/- neighbourhood grid steps in c_1 and c_2) has the least worst '
        f'{scored}, joined over omega by the path of least p2p + change_penalty x clearance '
        "moved; p2p over the window below, from rest; each entry's p2p and impacts are the "
        "model's.",
        'units': {'omega': 'rad/s', 'upper_clearance': 'm', 'lower_clearance': 'm',
                  'casing_p2p': 'm', 'change_penalty': 'm p2p per m moved'},
        'parameters': base.as_dict(),
        'settings': _settings_entry(settings),
        # Robust entries joined by a smooth path are meant to be interpolated.
        'policy': 'linear',
        'selection': selection,
        'clearances_tried': [float(c) for c in result['clearance']],
        'schedule': entries}


def schedule_document(result: dict, base: ModelParameters, settings: RunSettings) -> dict:
    """Return the optimal-clearance result as the schedule the controller loads (a dict)."""
    entries = []
    for w, c, p2p, impacts, free in zip(result['omega'], result['best_clearance'],
                                        result['best_p2p'], result['best_impacts'],
                                        result['no_stop_p2p']):
        entries.append({'omega': float(w), 'clearance': float(c), 'casing_p2p': float(p2p),
                        'impacts_in_window': int(impacts), 'no_stop_casing_p2p': float(free)})
    return {
        'description': 'Clearance c_1 = c_2 [m] of least casing p2p [m] for each excitation '
        'frequency omega [rad/s]; p2p over the window below, from rest.',
        'units': {'omega': 'rad/s', 'clearance': 'm', 'casing_p2p': 'm'},
        'parameters': base.as_dict(),
        'settings': _settings_entry(settings),
        # Per-omega optima from rest: cliffs lie just above them (control/schedule.py).
        'policy': 'cliff_aware',
        'clearances_tried': [float(c) for c in result['clearance']],
        'schedule': entries}


def bifurcation(runner: Runner, base: ModelParameters, omegas: np.ndarray,
                clearances: np.ndarray, settings: RunSettings) -> dict:
    """Stroboscopic samples of Y - Y_t (once per excitation period) against omega.

    clearances: one value per omega (c_1 = c_2), e.g. the optimal clearance of each omega as
    in the paper's Figs. 13/14. Returns the samples (at the excitation's phase 0, t = kT), the
    same divided by the clearance, and each omega's period k (0: none up to 12), for which the
    section must repeat within SECTION_TOLERANCE of the range of Y - Y_t over the window.
    """
    if settings.n_poincare < 1:
        raise ValueError('a bifurcation diagram needs n_poincare >= 1')
    clearances = np.broadcast_to(np.asarray(clearances, float), np.shape(omegas))
    changes = [{'excitation_frequency': w, 'upper_clearance': c, 'lower_clearance': c}
               for w, c in zip(omegas, clearances)]
    metrics, sections = runner.run(rows_for(base, changes), settings, label='bifurcation')
    out = _unpack(metrics)
    relative_p2p = metrics[:, METRIC_RELATIVE_P2P]
    out.update(omega=np.asarray(omegas, float), clearance=np.array(clearances),
               section=sections, normalised=sections / clearances[:, None],
               relative_p2p=relative_p2p,
               periodicity=np.array([poincare_period(s, SECTION_TOLERANCE, scale)[0]
                                     if np.isfinite(scale) else 0
                                     for s, scale in zip(sections, relative_p2p)]))
    return out


def default_settings(**changes) -> RunSettings:
    """Return the paper's reading: 10 s from rest, p2p over [8, 10] s, every 0.1 ms."""
    return RunSettings(**changes)


__all__ = ['bifurcation', 'clearance_mass_map', 'convergence', 'default_settings',
           'frequency_response', 'ModelParameters', 'optimal_clearance',
           'optimal_clearance_pairs', 'pair_schedule_document', 'schedule_document']
