"""The character of one motion: phase portrait, spectrum, Poincare section and a verdict.

motion_character runs the model for one parameter set (with a nearby twin run for the largest
Lyapunov exponent); recorded_motion reads the same from a recorded run, gaps and all, and its
casing p2p over time. No ROS, no files, no figures here; results are dicts of numpy arrays in
SI units, as studies.py's.
"""

import math
from typing import Optional, Tuple

import numpy as np

from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.core.simulation import Simulation

PORTRAIT_SAMPLE_STEP = 2e-5  # s between the samples of motion_character's portrait
SECTION_TOLERANCE = 1e-2  # a period repeats within this fraction of the motion's range
# A recording's p2p window is left out if it holds a gap longer than this fraction of the
# excitation period: a sine's extreme missed by up to half of it is within 1.2 % of the peak.
P2P_GAP_LIMIT = 1 / 20


def poincare_period(points: np.ndarray, relative_tolerance: float = SECTION_TOLERANCE,
                    scale: Optional[float] = None) -> Tuple[int, float]:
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


def motion_character(base: ModelParameters, t_end: float = 40.0, transient: float = 20.0,
                     output_step: float = PORTRAIT_SAMPLE_STEP, lyapunov_delta: float = 1e-9,
                     rtol: float = 1e-9, atol: float = 1e-12) -> dict:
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


def spectrum(t: np.ndarray, signal: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Return the one-sided amplitude spectrum, Hann-windowed, of a uniformly sampled signal.

    Returns angular frequency [rad/s] and amplitude in the signal's unit.
    """
    signal = np.asarray(signal, float) - np.mean(signal)
    window = np.hanning(signal.size)
    step = float(t[1] - t[0])
    amplitude = 2 * np.abs(np.fft.rfft(signal * window)) / window.sum()
    frequency = 2 * math.pi * np.fft.rfftfreq(signal.size, step)
    return frequency, amplitude


def sliding_p2p(t: np.ndarray, values: np.ndarray, window: float = 1.0,
                step: float = 0.1) -> Tuple[np.ndarray, np.ndarray]:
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
    from rotor_impact_sim.studies.recorded_runs import namespace_hint
    key = prefix + topic
    if key not in series_by_topic:
        raise ValueError(f'the bag has no {key} (JointState topics: '
                         f'{", ".join(sorted(series_by_topic)) or "none"})'
                         + namespace_hint(series_by_topic, key, topic))
    return series_by_topic[key].joint(name)


def recorded_motion(series_by_topic: dict, namespace: str = '', window: float = 1.0,
                    last: float = 2.0, run: Optional[int] = None) -> dict:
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
    from rotor_impact_sim.studies.recorded_runs import (choose_run, find_gaps, gap_free_stretches,
                                                        split_runs)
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


__all__ = ['check_character_times', 'motion_character', 'poincare_period', 'recorded_motion',
           'sliding_p2p', 'spectrum']
