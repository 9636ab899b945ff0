"""Compiled Dormand-Prince 5(4) integrator with located contact switches.

The contact modes are held fixed inside a step, so each step integrates a smooth system.
After every accepted step the switching functions are checked at the step end and at three
interior points of the dense output (a contact shorter than a step cannot slip through
between two checks); where one has the wrong sign for its mode the crossing is located on the
4th-order dense output by bisection to `EVENT_TIME_TOLERANCE`, then refined by Newton
iterations on real steps from the step's start (the interpolant is less accurate than a step),
the step is cut there, the mode flips and integration restarts from that point. Output samples
come from the dense output at the requested times, so sampling never shortens a step.

`integrate` works on caller-owned buffers so it can be advanced in chunks (the node) or run
whole (analysis) and resumed after an output or event buffer fills up.
"""

import math

from numba import njit
import numpy as np
from numpy.typing import NDArray

from .model import contact_force, I_KC, I_MT, rhs, switching_functions

# Dormand-Prince 5(4) tableau, the error weights and the dense-output polynomial
# (Hairer, Norsett & Wanner; the same constants as scipy's RK45).
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
])
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
_P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408,
     701980252875 / 199316789632],
    [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
])

EVENT_TIME_TOLERANCE = 1e-10  # s, how finely a contact onset or release is located
SWITCH_TOLERANCE = 1e-14  # m, |switching function| at a located switch (~1e-13 s of travel)
DIVERGENCE_LIMIT = 1.0  # m, |Y| or |Y_t| beyond this is a diverged (unphysical) state

# Layout of the integrator's own state array `tstate`.
T_TIME = 0
T_STEP = 1
T_UPPER = 2
T_LOWER = 3
T_STEPS = 4
T_REJECTED = 5
N_TSTATE = 6

# Status codes returned by `integrate`.
DONE = 0
SAMPLES_FULL = 1
EVENTS_FULL = 2
DIVERGED = 3
STEP_UNDERFLOW = 4
STEP_LIMIT = 5

# Event kinds and stops as recorded.
ONSET = 1
RELEASE = 0
UPPER_STOP = 1
LOWER_STOP = -1

_INTERIOR_CHECKS = (0.25, 0.5, 0.75)


@njit(cache=True, error_model='numpy')
def _dense(x0: NDArray[np.float64], k: NDArray[np.float64], h: float, theta: float,
           out: NDArray[np.float64], n_components: int = 6) -> None:
    """Dense-output state at t0 + theta h for the step from x0 with stages k (7, 6).

    Only the first n_components are computed (the switch checks need Y, dY, Y_t, dY_t).
    """
    t2 = theta * theta
    t3 = t2 * theta
    t4 = t3 * theta
    # Row 1 of P is zero (the second stage does not enter the dense output).
    w0 = h * (_P[0, 0] * theta + _P[0, 1] * t2 + _P[0, 2] * t3 + _P[0, 3] * t4)
    w2 = h * (_P[2, 1] * t2 + _P[2, 2] * t3 + _P[2, 3] * t4)
    w3 = h * (_P[3, 1] * t2 + _P[3, 2] * t3 + _P[3, 3] * t4)
    w4 = h * (_P[4, 1] * t2 + _P[4, 2] * t3 + _P[4, 3] * t4)
    w5 = h * (_P[5, 1] * t2 + _P[5, 2] * t3 + _P[5, 3] * t4)
    w6 = h * (_P[6, 1] * t2 + _P[6, 2] * t3 + _P[6, 3] * t4)
    for j in range(n_components):
        out[j] = (x0[j] + w0 * k[0, j] + w2 * k[2, j] + w3 * k[3, j] + w4 * k[4, j]
                  + w5 * k[5, j] + w6 * k[6, j])


@njit(cache=True, error_model='numpy')
def _dp_step(t: float, x: NDArray[np.float64], step: float, k: NDArray[np.float64],
             x_new: NDArray[np.float64], x_tmp: NDArray[np.float64], p: NDArray[np.float64],
             profile_t: NDArray[np.float64], profile_omega: NDArray[np.float64],
             profile_theta: NDArray[np.float64], upper_active: bool,
             lower_active: bool) -> None:
    """One Dormand-Prince step of size step from (t, x); k[0] must hold f(t, x).

    Fills the stages k[1..6] (k[6] = f at the new point) and x_new.
    """
    # Unrolled: numba does not unroll loops over the tableau, and this runs ~10^4 times/s.
    a10 = 1 / 5
    a20, a21 = 3 / 40, 9 / 40
    a30, a31, a32 = 44 / 45, -56 / 15, 32 / 9
    a40, a41, a42, a43 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
    a50, a51, a52, a53, a54 = (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176,
                               -5103 / 18656)
    b0, b2, b3, b4, b5 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
    k0 = k[0]
    k1 = k[1]
    k2 = k[2]
    k3 = k[3]
    k4 = k[4]
    k5 = k[5]
    for j in range(6):
        x_tmp[j] = x[j] + step * a10 * k0[j]
    rhs(t + 0.2 * step, x_tmp, p, profile_t, profile_omega, profile_theta,
        upper_active, lower_active, k1)
    for j in range(6):
        x_tmp[j] = x[j] + step * (a20 * k0[j] + a21 * k1[j])
    rhs(t + 0.3 * step, x_tmp, p, profile_t, profile_omega, profile_theta,
        upper_active, lower_active, k2)
    for j in range(6):
        x_tmp[j] = x[j] + step * (a30 * k0[j] + a31 * k1[j] + a32 * k2[j])
    rhs(t + 0.8 * step, x_tmp, p, profile_t, profile_omega, profile_theta,
        upper_active, lower_active, k3)
    for j in range(6):
        x_tmp[j] = x[j] + step * (a40 * k0[j] + a41 * k1[j] + a42 * k2[j] + a43 * k3[j])
    rhs(t + 8 / 9 * step, x_tmp, p, profile_t, profile_omega, profile_theta,
        upper_active, lower_active, k4)
    for j in range(6):
        x_tmp[j] = x[j] + step * (a50 * k0[j] + a51 * k1[j] + a52 * k2[j] + a53 * k3[j]
                                  + a54 * k4[j])
    rhs(t + step, x_tmp, p, profile_t, profile_omega, profile_theta,
        upper_active, lower_active, k5)
    for j in range(6):
        x_new[j] = x[j] + step * (b0 * k0[j] + b2 * k2[j] + b3 * k3[j] + b4 * k4[j]
                                  + b5 * k5[j])
    rhs(t + step, x_new, p, profile_t, profile_omega, profile_theta,
        upper_active, lower_active, k[6])


@njit(cache=True, error_model='numpy')
def _record_event(event_t: NDArray[np.float64], event_stop: NDArray[np.int8],
                  event_kind: NDArray[np.int8], event_rate: NDArray[np.float64], index: int,
                  t: float, stop: int, now_active: bool, rel_rate: float) -> int:
    event_t[index] = t
    event_stop[index] = stop
    event_kind[index] = ONSET if now_active else RELEASE
    event_rate[index] = rel_rate
    return index + 1


@njit(cache=True, error_model='numpy')
def _switch_value(x: NDArray[np.float64], p: NDArray[np.float64], upper: bool) -> float:
    su, sl = switching_functions(x[0], x[1], x[2], x[3], p)
    return su if upper else sl


@njit(cache=True, error_model='numpy')
def _switch_values(x: NDArray[np.float64], p: NDArray[np.float64]) -> tuple[float, float]:
    return switching_functions(x[0], x[1], x[2], x[3], p)


@njit(cache=True, error_model='numpy')
def _wrong_sign(value: float, active: bool) -> bool:
    """Tell whether the mode disagrees with the condition (active iff value > 0)."""
    return (value > 0.0) != active


@njit(cache=True, error_model='numpy')
def integrate(t_end: float, x: NDArray[np.float64], tstate: NDArray[np.float64],
              p: NDArray[np.float64], profile_t: NDArray[np.float64],
              profile_omega: NDArray[np.float64], profile_theta: NDArray[np.float64],
              rtol: float, atol: float, max_step: float, fixed_step: float,
              sample_t: NDArray[np.float64], sample_state: NDArray[np.float64],
              sample_force: NDArray[np.float64], sample_index: int,
              event_t: NDArray[np.float64], event_stop: NDArray[np.int8],
              event_kind: NDArray[np.int8], event_rate: NDArray[np.float64], event_index: int,
              max_steps: int, locate_switches: bool = True) -> tuple[int, int, int]:
    """Advance x (6,) from tstate[T_TIME] to t_end in place.

    Samples: for each sample_t[i] (ascending) with i >= sample_index that falls inside the
    integrated span, row i of sample_state (n, 6) and sample_force (n, 2: F_I1, F_I2 in N)
    is written. Events: each located mode switch is appended at event_index (time, stop
    UPPER_STOP / LOWER_STOP, kind ONSET / RELEASE, relative velocity dY_t - dY in m/s).
    fixed_step > 0 disables error control (for convergence studies). locate_switches=False is
    the paper's method, for comparison only: the conditions are checked after each step and a
    mode changes from the next step on, wherever inside the step the condition changed.
    Returns (status, next sample index, next event index).
    """
    k = np.empty((7, 6))
    k_event = np.empty((7, 6))
    x_new = np.empty(6)
    x_mid = np.empty(6)
    x_tmp = np.empty(6)
    t = tstate[T_TIME]
    upper_active = tstate[T_UPPER] > 0.5
    lower_active = tstate[T_LOWER] > 0.5
    h = tstate[T_STEP]
    if fixed_step > 0.0:
        h = fixed_step
    elif h <= 0.0:
        h = min(max_step, 1e-4)
    contact_time_scale = 0.1 * math.sqrt(p[I_MT] / p[I_KC])
    n_samples = sample_t.shape[0]
    n_event_slots = event_t.shape[0]
    while sample_index < n_samples and sample_t[sample_index] < t:
        sample_index += 1
    while sample_index < n_samples and sample_t[sample_index] == t:
        # A sample at the start of the span is the current state itself.
        for j in range(6):
            sample_state[sample_index, j] = x[j]
        f_up, f_low = contact_force(x, p, upper_active, lower_active)
        sample_force[sample_index, 0] = f_up
        sample_force[sample_index, 1] = f_low
        sample_index += 1
    rhs(t, x, p, profile_t, profile_omega, profile_theta, upper_active, lower_active, k[0])
    status = DONE
    steps_here = 0
    while t < t_end:
        if steps_here >= max_steps:
            status = STEP_LIMIT
            break
        if event_index + 2 > n_event_slots:  # room for both stops switching in one step
            status = EVENTS_FULL
            break
        remaining = t_end - t
        step = min(h, max_step, remaining) if fixed_step <= 0.0 else min(h, remaining)
        if remaining - step < 1e-12 * max(1.0, abs(t_end)):
            step = remaining
        _dp_step(t, x, step, k, x_new, x_tmp, p, profile_t, profile_omega, profile_theta,
                 upper_active, lower_active)
        steps_here += 1
        if fixed_step <= 0.0:
            err = 0.0
            e0, e2, e3, e4, e5, e6 = _E[0], _E[2], _E[3], _E[4], _E[5], _E[6]
            for j in range(6):
                acc = (e0 * k[0, j] + e2 * k[2, j] + e3 * k[3, j] + e4 * k[4, j]
                       + e5 * k[5, j] + e6 * k[6, j])
                scale = atol + rtol * max(abs(x[j]), abs(x_new[j]))
                ratio = step * acc / scale
                err += ratio * ratio
            err = math.sqrt(err / 6.0)
            if not math.isfinite(err):
                err = 1e10
            if err > 1.0:
                h = step * max(0.2, 0.9 * err ** -0.2)
                tstate[T_REJECTED] += 1
                if h < 1e-14 * max(1.0, abs(t)):
                    status = STEP_UNDERFLOW
                    break
                continue
            if err == 0.0:
                h = step * 10.0
            else:
                h = step * min(10.0, max(0.2, 0.9 * err ** -0.2))
        # --- did a contact condition change inside the accepted step? ---
        theta_lo = 0.0
        theta_hi = -1.0
        n_checks = len(_INTERIOR_CHECKS) + 1 if locate_switches else 0
        for c in range(n_checks):
            theta = _INTERIOR_CHECKS[c] if c < len(_INTERIOR_CHECKS) else 1.0
            if theta < 1.0:
                _dense(x, k, step, theta, x_mid, 4)
            else:
                for j in range(6):
                    x_mid[j] = x_new[j]
            su, sl = _switch_values(x_mid, p)
            if _wrong_sign(su, upper_active) or _wrong_sign(sl, lower_active):
                theta_hi = theta
                break
            theta_lo = theta
        switched_upper = False
        switched_lower = False
        if not locate_switches:
            su, sl = _switch_values(x_new, p)
            switched_upper = _wrong_sign(su, upper_active)
            switched_lower = _wrong_sign(sl, lower_active)
        elif theta_hi > 0.0:
            # Bracket the earliest wrong sign on the dense output by bisection ...
            tolerance = EVENT_TIME_TOLERANCE / step
            while theta_hi - theta_lo > tolerance:
                theta = 0.5 * (theta_lo + theta_hi)
                _dense(x, k, step, theta, x_mid, 4)
                su, sl = _switch_values(x_mid, p)
                if _wrong_sign(su, upper_active) or _wrong_sign(sl, lower_active):
                    theta_hi = theta
                else:
                    theta_lo = theta
            _dense(x, k, step, theta_hi, x_mid)
            su, sl = _switch_values(x_mid, p)
            on_upper = _wrong_sign(su, upper_active)
            # ... then, since the 4th-order interpolant is less accurate than a step, refine
            # the crossing with Newton iterations on real steps (slope from the interpolant).
            _dense(x, k, step, theta_hi - 1e-3, x_tmp)
            slope = (_switch_value(x_mid, p, on_upper) - _switch_value(x_tmp, p, on_upper)) / (
                1e-3 * step)
            for j in range(6):
                k_event[0, j] = k[0, j]
            cut = theta_hi * step
            computed = -1.0
            for _ in range(4):
                _dp_step(t, x, cut, k_event, x_new, x_tmp, p, profile_t, profile_omega,
                         profile_theta, upper_active, lower_active)
                computed = cut
                value = _switch_value(x_new, p, on_upper)
                if abs(value) <= SWITCH_TOLERANCE or slope == 0.0 or not math.isfinite(slope):
                    break
                correction = value / slope
                if not (0.0 < cut - correction <= step):
                    break
                cut -= correction
            if computed != cut:
                _dp_step(t, x, cut, k_event, x_new, x_tmp, p, profile_t, profile_omega,
                         profile_theta, upper_active, lower_active)
            for i in range(7):
                for j in range(6):
                    k[i, j] = k_event[i, j]
            step = cut
            su, sl = _switch_values(x_new, p)
            switched_upper = on_upper
            switched_lower = not on_upper
            if on_upper and _wrong_sign(sl, lower_active):
                switched_lower = True
        if (not math.isfinite(x_new[0]) or not math.isfinite(x_new[2])
                or abs(x_new[0]) > DIVERGENCE_LIMIT or abs(x_new[2]) > DIVERGENCE_LIMIT
                or not math.isfinite(x_new[5])):
            status = DIVERGED  # x and t stay at the last good point
            break
        # --- samples inside (t, t + step] come from this step's dense output ---
        t_next = t + step
        while sample_index < n_samples and sample_t[sample_index] <= t_next:
            theta = (sample_t[sample_index] - t) / step
            _dense(x, k, step, theta, x_mid)
            for j in range(6):
                sample_state[sample_index, j] = x_mid[j]
            f_up, f_low = contact_force(x_mid, p, upper_active, lower_active)
            sample_force[sample_index, 0] = f_up
            sample_force[sample_index, 1] = f_low
            sample_index += 1
        for j in range(6):
            x[j] = x_new[j]
        t = t_next
        tstate[T_STEPS] += 1
        if switched_upper or switched_lower:
            rel_rate = x[3] - x[1]
            if switched_upper:
                upper_active = not upper_active
                event_index = _record_event(event_t, event_stop, event_kind, event_rate,
                                            event_index, t, UPPER_STOP, upper_active, rel_rate)
            if switched_lower:
                lower_active = not lower_active
                event_index = _record_event(event_t, event_stop, event_kind, event_rate,
                                            event_index, t, LOWER_STOP, lower_active, rel_rate)
            rhs(t, x, p, profile_t, profile_omega, profile_theta,
                upper_active, lower_active, k[0])
            if (upper_active or lower_active) and fixed_step <= 0.0:
                # The step proposed in free flight is far too long for a contact lasting
                # ~pi/sqrt(k_c/m_t); starting at a tenth of its time scale saves rejections.
                h = min(h, contact_time_scale)
        else:
            for j in range(6):
                k[0, j] = k[6, j]
    tstate[T_TIME] = t
    if fixed_step <= 0.0:
        tstate[T_STEP] = h
    tstate[T_UPPER] = 1.0 if upper_active else 0.0
    tstate[T_LOWER] = 1.0 if lower_active else 0.0
    return status, sample_index, event_index
