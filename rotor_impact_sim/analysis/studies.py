"""The paper's studies as functions of model parameters.

Maps, responses, optimal clearance, bifurcation diagrams and the character of one motion.
No ROS, no files, no figures here.

Every study returns plain numpy arrays in SI units inside a dict, so the command line, the
reproduction report and the tests all read the same numbers.
"""

import math

import numpy as np

from .clearance_path import (check_selection, DEFAULT_CHANGE_PENALTY, DEFAULT_NEIGHBOURHOOD,
                             neighbourhood_worst, smooth_path)
from .runner import RunSettings
from ..core.parameters import ModelParameters, PARAMETER_SPECS, ParameterError
from ..core.simulation import Simulation
from ..core.sweep import (METRIC_BODY_P2P, METRIC_CASING_P2P, METRIC_RELATIVE_P2P,
                          METRIC_STATUS, METRIC_WINDOW_IMPACTS)

NO_STOPS = 1.0  # m: the largest clearance allowed; the paper's "unlimited movement"
CONVERGENCE_LIMIT = 5e-3  # relative change of p2p allowed when tolerances tighten tenfold
PORTRAIT_SAMPLE_STEP = 2e-5  # s between the samples of motion_character's portrait
SECTION_TOLERANCE = 1e-2  # a period repeats within this fraction of the motion's range
# A recording's p2p window is left out if it holds a gap longer than this fraction of the
# excitation period: a sine's extreme missed by up to half of it is within 1.2 % of the peak.
P2P_GAP_LIMIT = 1 / 20


def rows_for(base, changes):
    """Packed rows for base parameters with each dict of changes (validated)."""
    return np.array([base.replace(**c).to_array() for c in changes])


def _unpack(metrics):
    return {'casing_p2p': metrics[:, METRIC_CASING_P2P], 'body_p2p': metrics[:, METRIC_BODY_P2P],
            'window_impacts': metrics[:, METRIC_WINDOW_IMPACTS].astype(int),
            'status': metrics[:, METRIC_STATUS].astype(int)}


def convergence(runner, rows, settings, metrics, label='convergence check'):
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


def clearance_mass_map(runner, base, clearances, masses, settings, check=True):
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


def frequency_response(runner, base, omegas, series, settings):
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


def optimal_clearance(runner, base, omegas, clearances, settings):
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


def variant_parameters(base, variants):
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


def optimal_clearance_pairs(runner, base, omegas, clearances, settings,
                            neighbourhood=DEFAULT_NEIGHBOURHOOD,
                            change_penalty=DEFAULT_CHANGE_PENALTY, variants=()):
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


def pair_schedule_document(result, base, settings):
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


def schedule_document(result, base, settings):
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


def bifurcation(runner, base, omegas, clearances, settings):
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


def poincare_period(points, relative_tolerance=SECTION_TOLERANCE, scale=None):
    """(k, spread): the smallest k such that the section repeats every k points.

    points: the section, one per period in order; NaN for a period without a point (a gap
    in a recording), so that points k apart stay k periods apart. Points repeat to within
    relative_tolerance of scale [m], the motion's size (its range; default the section's own
    range or largest magnitude): the unbalance's small 12.5 rad/s modulation must not count as
    a new period, and a section taken where the motion passes near zero must not be held to
    a fraction of that small value. k = 0 if no period up to 12 fits.
    """
    points = np.asarray(points, float)
    finite = np.isfinite(points)
    if np.count_nonzero(finite) < 4:
        return 0, math.inf
    if scale is None:
        values = points[finite]
        scale = max(np.ptp(values), np.max(np.abs(values)))
    tolerance = relative_tolerance * max(scale, 1e-12)
    for k in range(1, min(13, points.size // 2 + 1)):
        pairs = finite[k:] & finite[:-k]
        if np.count_nonzero(pairs) < max(k, 2):
            continue
        spread = np.max(np.abs(points[k:][pairs] - points[:-k][pairs]))
        if spread <= tolerance:
            return k, float(spread)
    pairs = finite[1:] & finite[:-1]
    if not np.any(pairs):
        return 0, math.inf
    return 0, float(np.max(np.abs(points[1:][pairs] - points[:-1][pairs])))


def check_character_times(omega: float, t_end: float, transient: float) -> None:
    """Raise ValueError naming the problem if motion_character cannot read this motion."""
    if not omega > 0:
        raise ValueError('the character of the motion needs an excitation frequency > 0')
    if not (0 < transient < t_end and math.isfinite(t_end)):
        raise ValueError(f'need 0 < transient < t_end (finite), got {transient}, {t_end}')


def motion_character(base, t_end=40.0, transient=20.0, output_step=PORTRAIT_SAMPLE_STEP,
                     lyapunov_delta=1e-9, rtol=1e-9, atol=1e-12):
    """Phase portrait, spectrum, Poincare section and a verdict for one parameter set.

    The verdict (periodic kT / quasi-periodic / chaotic) rests on two pieces of evidence:
    the Poincare section (a kT-periodic motion repeats every k points) and the largest
    Lyapunov exponent estimated from a twin run started lyapunov_delta [m] away and
    renormalised every 10 periods (positive: nearby motions part exponentially: chaos).
    """
    omega = base.excitation_frequency
    check_character_times(omega, t_end, transient)
    period = 2 * math.pi / omega
    sim = Simulation(base, rtol=rtol, atol=atol)
    sim.advance(transient)
    samples = transient + np.arange(1, int((t_end - transient) / output_step) + 1) * output_step
    # The section at the excitation's phase 0 (theta = omega t = 2 pi k), as for a recording.
    strobes = period * np.arange(math.floor(transient / period) + 1,
                                 math.floor(t_end / period) + 1)
    strobes = strobes[(strobes > transient) & (strobes <= t_end)]
    all_times = np.union1d(samples, strobes)
    twin = Simulation(base, rtol=rtol, atol=atol)
    twin.set_state(sim.state + np.array([0, 0, lyapunov_delta, 0, 0, 0]), t=sim.t)
    # Lyapunov estimate: both advance in blocks of 10 periods; the twin is pulled back to
    # distance delta along the separation after each block (Benettin's method).
    # Distances in metres: velocities divided by omega; the rotor (angle, speed) is left out.
    scale = np.array([1.0, 1 / omega, 1.0, 1 / omega, 0.0, 0.0])
    used = scale > 0
    log_growth = 0.0
    run_parts = []
    block = 10 * period
    t = sim.t
    while t < t_end - 1e-12:
        t_next = min(t + block, t_end)
        inside = all_times[(all_times > t) & (all_times <= t_next)]
        run_parts.append(sim.advance(t_next, inside))
        twin.advance(t_next)
        separation = (twin.state - sim.state) * scale
        distance = float(np.linalg.norm(separation))
        if distance > 0:
            log_growth += math.log(distance / lyapunov_delta)
            offset = np.zeros(6)
            offset[used] = separation[used] / distance * lyapunov_delta / scale[used]
            twin.set_state(sim.state + offset, t=sim.t)
        t = t_next
    lyapunov = log_growth / (t_end - transient)
    times = np.concatenate([r.t for r in run_parts])
    states = np.concatenate([r.state for r in run_parts])
    onsets = np.concatenate([r.onset_times for r in run_parts])
    strobe_mask = np.isin(times, strobes)
    rel = states[:, 0] - states[:, 2]
    rel_rate = states[:, 1] - states[:, 3]
    fine = np.isin(times, samples)
    section = rel[strobe_mask]
    motion_range = float(np.ptp(rel[fine]))
    k, spread = poincare_period(section, SECTION_TOLERANCE, motion_range)
    frequency, amplitude = spectrum(times[fine], rel[fine])
    if k > 0:
        verdict = f'{k}T periodic'
    elif lyapunov > 0.1 * omega / (2 * math.pi):
        verdict = 'chaotic'
    else:
        verdict = 'quasi-periodic'
    return {'t': times[fine], 'relative': rel[fine], 'relative_rate': rel_rate[fine],
            'casing': states[fine, 0], 'section': section, 'section_rate': rel_rate[strobe_mask],
            'period_count': k, 'section_spread': spread, 'motion_range': motion_range,
            'section_tolerance': SECTION_TOLERANCE * motion_range, 'lyapunov': lyapunov,
            'lyapunov_note': '', 'frequency': frequency, 'amplitude': amplitude,
            'verdict': verdict,
            'impacts_per_second': onsets.size / (t_end - transient),
            'casing_p2p': float(np.ptp(states[fine, 0])), 'omega': omega}


def spectrum(t, signal):
    """Return the one-sided amplitude spectrum, Hann-windowed, of a uniformly sampled signal.

    Returns angular frequency [rad/s] and amplitude in the signal's unit.
    """
    signal = np.asarray(signal, float) - np.mean(signal)
    window = np.hanning(signal.size)
    step = float(t[1] - t[0])
    amplitude = 2 * np.abs(np.fft.rfft(signal * window)) / window.sum()
    frequency = 2 * math.pi * np.fft.rfftfreq(signal.size, step)
    return frequency, amplitude


def sliding_p2p(t, values, window=1.0, step=0.1):
    """(window ends [s], max - min over each window [s] ending there) of a sampled signal."""
    t = np.asarray(t, float)
    values = np.asarray(values, float)
    if t.size < 2 or t[-1] - t[0] < window:
        raise ValueError(f'need at least {window:g} s of samples, got '
                         f'{(t[-1] - t[0]) if t.size else 0:g} s')
    ends = np.arange(t[0] + window, t[-1] + 1e-12, step)
    p2p = np.empty(ends.size)
    for i, end in enumerate(ends):
        inside = values[(t > end - window) & (t <= end)]
        p2p[i] = np.ptp(inside)
    return ends, p2p


def _crossings(t, y, gaps, upward_only=False):
    """Return (crossing times, indices i) of the zero crossings of y between t[i] and t[i+1].

    Only crossings between two consecutive states count: a line across a gap is not motion.
    Each time is located by linear interpolation between the two states.
    """
    below = np.signbit(y)
    change = (below[:-1] & ~below[1:]) if upward_only else (below[:-1] != below[1:])
    i = np.nonzero(change & ~gaps.overlaps(t[:-1], t[1:]))[0]
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i]), i


def _frequency_from_crossings(crossings):
    """Return omega [rad/s] from the zero crossings [s] of a sine over a stretch.

    A spectral peak over a 2-s record is only good to 2 pi / 2 s = 3 rad/s; counting half
    periods between the first and last crossing is good to a small fraction of a sample
    interval over the whole span. The count is the span over the usual half period, rounded,
    so a crossing lost in a gap does not change it.
    """
    if crossings.size < 3:
        raise ValueError('the baseplate record has too few zero crossings to read omega')
    span = crossings[-1] - crossings[0]
    half_periods = round(span / float(np.median(np.diff(crossings))))
    return float(math.pi * half_periods / span)


def _run_series(series_by_topic, prefix, topic, name):
    from .recorded_runs import namespace_hint
    key = prefix + topic
    if key not in series_by_topic:
        raise ValueError(f'the bag has no {key} (JointState topics: '
                         f'{", ".join(sorted(series_by_topic)) or "none"})'
                         + namespace_hint(series_by_topic, key, topic))
    return series_by_topic[key].joint(name)


def recorded_motion(series_by_topic, namespace='', window=1.0, last=2.0, run=None):
    """Read a recorded run offline: p2p over time, portrait, spectrum and section.

    series_by_topic: {topic: JointStateSeries} as bag.read_joint_states returns it, with the
    simulator's casing/state, impact_body/state and baseplate/state. A recording of several
    runs (recorded_runs.split_runs) is read in run `run` (from 1) or else its longest, and
    'run_note' says so. Stretches without states (dropped ticks) are 'gaps' and are read as
    nothing: a p2p window that holds one is NaN, the portrait is broken there, the spectrum is
    that of the longest stretch between gaps (none if it is shorter than 16 states), and no
    section point is taken across one.
    omega is read off the baseplate's zero crossings; the portrait, spectrum and section use
    the last `last` seconds. The section is taken at the excitation's phase 0 (the baseplate's
    upward zero crossings), so it does not depend on where the record happens to end.
    """
    from .recorded_runs import choose_run, find_gaps, gap_free_stretches, split_runs
    prefix = '/' + namespace.strip('/') + '/' if namespace.strip('/') else '/'
    runs = split_runs({'casing': _run_series(series_by_topic, prefix, 'casing/state', 'casing'),
                       'impact_body': _run_series(series_by_topic, prefix,
                                                  'impact_body/state', 'impact_body'),
                       'baseplate': _run_series(series_by_topic, prefix, 'baseplate/state',
                                                'baseplate')})
    chosen, run_note = choose_run(runs, run)
    t = chosen.t
    if t.size < 16:
        raise ValueError(f'only {t.size} casing, impact-body and baseplate states share a '
                         f'stamp in {chosen.describe()}')
    casing, body, base = (chosen.joints[k] for k in ('casing', 'impact_body', 'baseplate'))
    gaps = find_gaps(t)
    rel = casing.position - body.position
    rel_rate = casing.velocity - body.velocity
    tail = np.nonzero(t >= t[-1] - last)[0]
    t_tail = t[tail]
    tail_gaps = find_gaps(t_tail, gaps.step)
    baseplate = base.position[tail] - np.mean(base.position[tail])
    omega = _frequency_from_crossings(_crossings(t_tail, baseplate, tail_gaps)[0])
    period = 2 * math.pi / omega
    ends, p2p = sliding_p2p(t, casing.position, window, max(window / 10, gaps.step))
    # A window is left out if a gap in it could hide the extreme of a period.
    long_gaps = gaps.longer_than(P2P_GAP_LIMIT * period)
    p2p[long_gaps.overlaps(ends - window, ends)] = np.nan
    first, stop = max(gap_free_stretches(t_tail, tail_gaps), key=lambda ab: ab[1] - ab[0])
    stretch = tail[first:stop]
    if stretch.size >= 16:
        frequency, amplitude = spectrum(t[stretch], rel[stretch])
        spectrum_span = float(t[stretch][-1] - t[stretch][0])
    else:  # no stretch long enough to be uniformly sampled: no spectrum, and the figure says so
        frequency = amplitude = np.empty(0)
        spectrum_span = 0.0
    strobes, at = _crossings(t_tail, baseplate, tail_gaps, upward_only=True)
    fraction = (strobes - t_tail[at]) / (t_tail[at + 1] - t_tail[at])
    # Each point at its period's place, NaN for a period whose crossing fell in a gap.
    order = np.rint((strobes - strobes[:1]) / period).astype(int)
    section = np.full(order[-1] + 1 if order.size else 0, np.nan)
    section_rate = section.copy()
    r, rr = rel[tail], rel_rate[tail]
    section[order] = r[at] + fraction * (r[at + 1] - r[at])
    section_rate[order] = rr[at] + fraction * (rr[at + 1] - rr[at])
    motion_range = float(np.ptp(rel[tail]))
    k, spread = poincare_period(section, SECTION_TOLERANCE, motion_range)
    points = np.count_nonzero(np.isfinite(section))
    if k:
        verdict = f'{k}T periodic'
    elif points < 4:
        verdict = f'unknown: {points} section points outside the gaps (4 needed)'
    else:
        verdict = 'not periodic (no period up to 12T)'
    return {'t': t_tail, 'relative': r, 'relative_rate': rr,
            'window_end': ends, 'casing_p2p': p2p, 'frequency': frequency,
            'amplitude': amplitude, 'omega': omega, 'section': section,
            'section_rate': section_rate, 'period_count': k, 'section_spread': spread,
            'motion_range': motion_range, 'section_tolerance': SECTION_TOLERANCE * motion_range,
            'verdict': verdict, 'lyapunov': math.nan,
            'lyapunov_note': 'none: a recording has no second run started nearby to '
            'measure it by (analyze portrait computes one)',
            'states': int(t.size), 'run': chosen.number, 'runs': len(runs),
            'run_note': run_note or '', 'gap_start': gaps.start, 'gap_end': gaps.end,
            'missing_states': gaps.missing, 'missing_share': gaps.share(t.size),
            'gaps_note': gaps.describe(),
            'spectrum_span': spectrum_span}


def default_settings(**changes):
    """Return the paper's reading: 10 s from rest, p2p over [8, 10] s, every 0.1 ms."""
    return RunSettings(**changes)


__all__ = ['bifurcation', 'check_character_times', 'clearance_mass_map', 'convergence',
           'default_settings',
           'recorded_motion', 'sliding_p2p',
           'frequency_response', 'motion_character', 'ModelParameters', 'optimal_clearance',
           'optimal_clearance_pairs', 'pair_schedule_document', 'poincare_period',
           'schedule_document', 'spectrum']
