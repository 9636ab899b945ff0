"""An independent plain-Python transcription of the paper's equations (1)-(6): tests, baselines.

Written straight from the paper and MODEL.md, sharing no code with the compiled model, so
that agreement between the two is evidence that the compiled model says what the paper says.
The contact forces are evaluated from conditions (3) and (5) at every call, as the equations
state them, with no modes and no event location.
"""

import math
from typing import Any, Callable, Sequence

from numpy.typing import ArrayLike
from scipy.integrate import solve_ivp

from .parameters import ModelParameters

G = 9.81

State = tuple[float, float, float, float, float, float]


def reference_rhs(params: ModelParameters) -> Callable[[float, Sequence[float]], State]:
    """Return f(t, x) for solve_ivp, for a ModelParameters-like object (constant omega)."""
    m, m_r, m_t = params.casing_mass, params.rotor_mass, params.impact_mass
    k_1, b, k_t, b_t = (params.suspension_stiffness, params.suspension_damping,
                        params.coupling_stiffness, params.coupling_damping)
    j_rt, e_t, m_z, k_m = (params.rotor_inertia, params.eccentricity, params.motor_torque,
                           params.motor_slope)
    alpha, omega, amp = (params.excitation_rise_rate, params.excitation_frequency,
                         params.excitation_amplitude)
    k_c, b_c, c_1, c_2 = (params.contact_stiffness, params.contact_damping,
                          params.upper_clearance, params.lower_clearance)
    # From equilibrium the springs' preload cancels gravity on the translational bodies only.
    g = G if params.gravity_reference == 'absolute' else 0.0

    def f(t: float, x: Sequence[float]) -> State:
        y, dy, yt, dyt, phi, dphi = x
        y_z = amp * (1 - math.exp(-alpha * t)) * math.sin(omega * t)
        dy_z = amp * (alpha * math.exp(-alpha * t) * math.sin(omega * t)
                      + (1 - math.exp(-alpha * t)) * omega * math.cos(omega * t))
        f_i1 = -k_c * (yt - y - c_1) - b_c * (dyt - dy)
        if not (yt - y - c_1 > 0 and f_i1 < 0):
            f_i1 = 0.0
        f_i2 = -k_c * (yt - y + c_2) - b_c * (dyt - dy)
        if not (yt - y + c_2 < 0 and f_i2 > 0):
            f_i2 = 0.0
        # (m+m_R) Y'' + m_R e_T cos(Phi) Phi'' = r1 ;  m_R e_T cos(Phi) Y'' + J Phi'' = r3
        r1 = (m_r * e_t * dphi ** 2 * math.sin(phi) - b * (dy - dy_z) + b_t * (dyt - dy)
              - k_1 * (y - y_z) - k_t * (y - yt) - (m + m_r) * g - f_i1 - f_i2)
        r3 = -m_r * G * e_t * math.cos(phi) + m_z - k_m * dphi  # in both references
        a11, a12, a22 = m + m_r, m_r * e_t * math.cos(phi), j_rt + m_r * e_t ** 2
        det = a11 * a22 - a12 * a12  # Cramer's rule on the 2x2 mass matrix
        ddy = (r1 * a22 - a12 * r3) / det
        ddphi = (a11 * r3 - a12 * r1) / det
        ddyt = (f_i1 + f_i2 - k_t * (yt - y) - b_t * (dyt - dy) - m_t * g) / m_t
        return (dy, ddy, dyt, ddyt, dphi, ddphi)

    return f


def reference_solution(params: ModelParameters, x0: ArrayLike, t_end: float,
                       t_eval: ArrayLike | None, method: str = 'DOP853', rtol: float = 1e-10,
                       atol: float = 1e-13, max_step: float = 1e-4) -> Any:
    """Integrate the reference model with scipy's solve_ivp; returns the OdeResult."""
    return solve_ivp(reference_rhs(params), (0.0, t_end), x0, method=method, t_eval=t_eval,
                     rtol=rtol, atol=atol, max_step=max_step)
