"""Equations of motion (1)-(6) of the paper, compiled with numba.

State vector x = [Y, dY/dt, Y_t, dY_t/dt, Phi, dPhi/dt]: casing displacement [m] and velocity
[m/s], impact-body displacement and velocity, rotor angle [rad] (continuous) and speed [rad/s].

Contacts are described by a *mode* per stop (in contact or not) that the integrator holds
constant over a step, so that the right-hand side it sees is smooth; the integrator switches a
mode exactly where the paper's conditions (3) and (5) change truth value. Both conditions fold
into one continuous switching function per stop (`switching_functions`), positive exactly when
that stop pushes.

The baseplate excitation is y_z = A (1 - exp(-alpha t)) sin(theta(t)) with the phase
theta = integral of omega dt, so the signal stays continuous when omega changes. omega(t) is
piecewise linear through breakpoints (profile_t, profile_omega) with the phase profile_theta
at each breakpoint; it is held constant before the first and after the last one.
"""

import math

from numba import njit
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .parameters import GRAVITY, I_ABSOLUTE_GRAVITY, INDEX, ModelParameters

# The excitation profile: breakpoint times [s], omegas [rad/s] and phases [rad].
Profile = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]

I_M = INDEX['casing_mass']
I_MR = INDEX['rotor_mass']
I_MT = INDEX['impact_mass']
I_K1 = INDEX['suspension_stiffness']
I_J = INDEX['rotor_inertia']
I_B = INDEX['suspension_damping']
I_KT = INDEX['coupling_stiffness']
I_BT = INDEX['coupling_damping']
I_ET = INDEX['eccentricity']
I_MZ = INDEX['motor_torque']
I_KM = INDEX['motor_slope']
I_ALPHA = INDEX['excitation_rise_rate']
I_A = INDEX['excitation_amplitude']
I_KC = INDEX['contact_stiffness']
I_BC = INDEX['contact_damping']
I_C1 = INDEX['upper_clearance']
I_C2 = INDEX['lower_clearance']


def constant_profile(omega: float, t_ref: float = 0.0, theta_ref: float = 0.0) -> Profile:
    """Excitation profile arrays for a constant omega whose phase is theta_ref at t_ref."""
    return (np.array([float(t_ref)]), np.array([float(omega)]), np.array([float(theta_ref)]))


def piecewise_linear_profile(times: ArrayLike, omegas: ArrayLike, t_ref: float = 0.0,
                             theta_ref: float = 0.0) -> Profile:
    """Profile arrays for omega linear between (times[k], omegas[k]); theta(t_ref) = theta_ref.

    t_ref must lie at or before times[0]; omega is omegas[0] before the first breakpoint.
    Two breakpoints at the same time make a step in omega (the phase stays continuous).
    """
    times = np.asarray(times, dtype=float)
    omegas = np.asarray(omegas, dtype=float)
    if times.ndim != 1 or times.shape != omegas.shape or times.size == 0:
        raise ValueError(f'need equally long, non-empty lists of times and omegas, got '
                         f'{times.size} times and {omegas.size} omegas')
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(omegas))):
        raise ValueError('excitation profile: times and omegas must be finite')
    if np.any(np.diff(times) < 0) or times[0] < t_ref:
        raise ValueError(f'excitation profile: times must not decrease nor start before '
                         f'{t_ref} s, got {times.tolist()}')
    if np.any(omegas < 0):
        raise ValueError(f'excitation profile: omegas must be >= 0 rad/s, got {omegas.tolist()}')
    thetas = np.empty_like(times)
    thetas[0] = theta_ref + omegas[0] * (times[0] - t_ref)
    for k in range(1, len(times)):
        thetas[k] = thetas[k - 1] + 0.5 * (omegas[k - 1] + omegas[k]) * (times[k] - times[k - 1])
    return times, omegas, thetas


@njit(cache=True, error_model='numpy')
def excitation_phase(t: float, profile_t: NDArray[np.float64], profile_omega: NDArray[np.float64],
                     profile_theta: NDArray[np.float64]) -> tuple[float, float]:
    """Return (theta, omega) at time t for the piecewise-linear omega profile."""
    n = profile_t.shape[0]
    if t <= profile_t[0]:
        return profile_theta[0] + profile_omega[0] * (t - profile_t[0]), profile_omega[0]
    if t >= profile_t[n - 1]:
        return (profile_theta[n - 1] + profile_omega[n - 1] * (t - profile_t[n - 1]),
                profile_omega[n - 1])
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if profile_t[mid] <= t:
            lo = mid
        else:
            hi = mid
    dt = t - profile_t[lo]
    slope = (profile_omega[hi] - profile_omega[lo]) / (profile_t[hi] - profile_t[lo])
    return (profile_theta[lo] + profile_omega[lo] * dt + 0.5 * slope * dt * dt,
            profile_omega[lo] + slope * dt)


@njit(cache=True, error_model='numpy')
def baseplate_motion(t: float, p: NDArray[np.float64], profile_t: NDArray[np.float64],
                     profile_omega: NDArray[np.float64],
                     profile_theta: NDArray[np.float64]) -> tuple[float, float]:
    """Return the baseplate displacement y_z [m] and velocity [m/s] at time t, equation (6)."""
    theta, omega = excitation_phase(t, profile_t, profile_omega, profile_theta)
    decay = math.exp(-p[I_ALPHA] * t)
    envelope = 1.0 - decay
    amplitude = p[I_A]
    y_z = amplitude * envelope * math.sin(theta)
    dy_z = amplitude * (p[I_ALPHA] * decay * math.sin(theta) + envelope * omega * math.cos(theta))
    return y_z, dy_z


@njit(cache=True, error_model='numpy')
def baseplate_series(times: NDArray[np.float64], p: NDArray[np.float64],
                     profile_t: NDArray[np.float64], profile_omega: NDArray[np.float64],
                     profile_theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return an (n, 2) array of baseplate displacement and velocity at each of times."""
    out = np.empty((times.shape[0], 2))
    for i in range(times.shape[0]):
        out[i, 0], out[i, 1] = baseplate_motion(times[i], p, profile_t, profile_omega,
                                                profile_theta)
    return out


@njit(cache=True, error_model='numpy')
def contact_force(x: NDArray[np.float64], p: NDArray[np.float64], upper_active: bool,
                  lower_active: bool) -> tuple[float, float]:
    """Return (F_I1, F_I2) [N], the forces of the upper and lower stop on the impact body.

    Each is applied only when that stop's mode is active; the integrator keeps the modes equal
    to conditions (3) and (5) of the paper.
    """
    rel = x[2] - x[0]
    rel_rate = x[3] - x[1]
    upper = 0.0
    lower = 0.0
    if upper_active:
        upper = -p[I_KC] * (rel - p[I_C1]) - p[I_BC] * rel_rate
    if lower_active:
        lower = -p[I_KC] * (rel + p[I_C2]) - p[I_BC] * rel_rate
    return upper, lower


@njit(cache=True, error_model='numpy')
def switching_functions(y: float, dy: float, y_t: float, dy_t: float,
                        p: NDArray[np.float64]) -> tuple[float, float]:
    """Continuous functions of the state, > 0 exactly when condition (3) / (5) holds [m].

    Upper stop: penetration d = Y_t - Y - c_1 and force -k_c d - b_c (dY_t - dY) < 0 both hold
    iff min(d, d + (b_c/k_c)(dY_t - dY)) > 0; the lower stop likewise with the signs mirrored.
    """
    rel = y_t - y
    rel_rate = dy_t - dy
    lag = p[I_BC] / p[I_KC]
    upper = rel - p[I_C1]
    lower = -rel - p[I_C2]
    return min(upper, upper + lag * rel_rate), min(lower, lower - lag * rel_rate)


@njit(cache=True, error_model='numpy')
def rhs(t: float, x: NDArray[np.float64], p: NDArray[np.float64], profile_t: NDArray[np.float64],
        profile_omega: NDArray[np.float64], profile_theta: NDArray[np.float64],
        upper_active: bool, lower_active: bool, dx: NDArray[np.float64]) -> None:
    """Write dx/dt into dx, for the contact modes given."""
    y_z, dy_z = baseplate_motion(t, p, profile_t, profile_omega, profile_theta)
    y = x[0]
    dy = x[1]
    y_t = x[2]
    dy_t = x[3]
    phi = x[4]
    dphi = x[5]
    m_r = p[I_MR]
    e_t = p[I_ET]
    upper, lower = contact_force(x, p, upper_active, lower_active)
    impact = upper + lower
    coupling = p[I_KT] * (y_t - y) + p[I_BT] * (dy_t - dy)
    gravity_on = p[I_ABSOLUTE_GRAVITY]
    cos_phi = math.cos(phi)
    force_y = (m_r * e_t * dphi * dphi * math.sin(phi) - p[I_B] * (dy - dy_z)
               - p[I_K1] * (y - y_z) + coupling - impact
               - gravity_on * (p[I_M] + m_r) * GRAVITY)
    torque = -m_r * GRAVITY * e_t * cos_phi + p[I_MZ] - p[I_KM] * dphi
    m11 = p[I_M] + m_r
    m12 = m_r * e_t * cos_phi
    m22 = p[I_J] + m_r * e_t * e_t
    det = m11 * m22 - m12 * m12
    dx[0] = dy
    dx[1] = (m22 * force_y - m12 * torque) / det
    dx[2] = dy_t
    dx[3] = (impact - coupling - gravity_on * p[I_MT] * GRAVITY) / p[I_MT]
    dx[4] = dphi
    dx[5] = (m11 * torque - m12 * force_y) / det


@njit(cache=True, error_model='numpy')
def initial_state_packed(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """initial_state() for a packed parameter array (the form compiled sweeps use)."""
    x = np.zeros(6)
    x[4] = -0.5 * math.pi
    if p[I_ABSOLUTE_GRAVITY] > 0.5:
        m_t = p[I_MT]
        x[0] = -(p[I_M] + p[I_MR] + m_t) * GRAVITY / p[I_K1]
        sag = m_t * GRAVITY / p[I_KT]
        if sag <= p[I_C2]:
            rel = -sag
        else:
            rel = -(m_t * GRAVITY + p[I_KC] * p[I_C2]) / (p[I_KT] + p[I_KC])
        x[2] = x[0] + rel
    return x


def initial_state(params: ModelParameters) -> NDArray[np.float64]:
    """Return the state at rest at static equilibrium, unbalance hanging down (MODEL.md).

    With gravity measured from equilibrium that is the origin. With the literal ('absolute')
    reading the springs carry the weights: the casing sits at -(m + m_R + m_t) g / k_1 and the
    impact body below it by m_t g / k_t, or resting on the lower stop if that sag exceeds c_2.
    """
    return initial_state_packed(params.to_array())


def energy(x: ArrayLike, params: ModelParameters) -> NDArray[np.float64] | float:
    """Mechanical energy [J] of the conservative system (no damping, motor or ground motion).

    Kinetic energy of the coupled casing-rotor pair and the impact body, plus the suspension,
    coupling and contact springs and the rotor's gravity potential; used to check the integrator.
    Works on one state (6,) or on rows of states (n, 6).
    """
    x = np.asarray(x, dtype=float)
    y, dy, y_t, dy_t, phi, dphi = (x[..., i] for i in range(6))
    p = params
    kinetic = (0.5 * (p.casing_mass + p.rotor_mass) * dy ** 2
               + p.rotor_mass * p.eccentricity * np.cos(phi) * dy * dphi
               + 0.5 * (p.rotor_inertia + p.rotor_mass * p.eccentricity ** 2) * dphi ** 2
               + 0.5 * p.impact_mass * dy_t ** 2)
    rel = y_t - y
    upper = np.maximum(rel - p.upper_clearance, 0.0)
    lower = np.maximum(-rel - p.lower_clearance, 0.0)
    potential = (0.5 * p.suspension_stiffness * y ** 2 + 0.5 * p.coupling_stiffness * rel ** 2
                 + 0.5 * p.contact_stiffness * (upper ** 2 + lower ** 2)
                 + p.rotor_mass * GRAVITY * p.eccentricity * np.sin(phi))
    if p.gravity_reference == 'absolute':
        potential = potential + GRAVITY * \
            ((p.casing_mass + p.rotor_mass) * y + p.impact_mass * y_t)
    total: NDArray[np.float64] | float = kinetic + potential
    return total
