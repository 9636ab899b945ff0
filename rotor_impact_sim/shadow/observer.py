"""The shadow's estimator: the twin's integrator as predictor, a fixed Kalman gain as corrector.

Every sample (stamp t_k, normally each millisecond) one compiled call (`observer_tick`):

1. predict: the twin's own integrator (core.integrator.integrate, located impacts included)
   advances the state [Y, dY, Y_t, dY_t, Phi, dPhi] from t_{k-1} to t_k, with the clearances
   the machine reports and, as ground motion, the baseplate sinusoid that the baseplate
   tracker holds at t_{k-1};
2. the baseplate tracker (a three-state extended Kalman filter on y_z, dy_z and omega, the
   ground motion as a harmonic oscillator of slowly varying frequency) takes the measured
   baseplate position and velocity at t_k; the model's ground motion over the next interval
   is the sinusoid through the tracker's estimate, written into the model's excitation
   parameters (amplitude, phase, frequency; the rise envelope made a step), so that core's
   integrator runs unchanged;
3. the rotor's angle and speed are taken as measured (an input to the casing, as the
   baseplate is);
4. correct: the innovation nu = Y_measured - Y_predicted moves the casing and impact-body
   state by K nu, K the steady-state Kalman gain of the linearised free-flight dynamics
   (`design_gain`), and the contact modes are set to agree with the corrected state;
5. the CUSUM of the detector advances on nu / sqrt(S), S the innovation variance the same
   design predicts.

Why a fixed gain and not an ensemble or unscented filter: those propagate 2n + 1 = 13 sigma
points (or an ensemble of tens) through the integrator, at 13 or more times the simulator's
cost per sample, while the shadow must cost no more than the simulator. Between impacts the
casing / impact-body motion is linear and time-invariant, so its Kalman filter converges to a
constant gain; the impacts, the only nonlinearity that matters, are in the predictor, which is
the exact model. The gain is deliberately low (small process noise): the innovation then
carries the difference between machine and model over the observer's time constant instead of
one tick's, which is what makes small drifts visible against 5 um of sensor noise.
"""

from dataclasses import dataclass
import math

from numba import njit
import numpy as np
from scipy import linalg

from .detector import cusum_step
from ..core import integrator as integ
from ..core.model import I_A, I_ALPHA, switching_functions

# 1/s: the model's ground-motion envelope 1 - exp(-rate t) becomes a step: at this rate it is 1
# to double precision from t = 0.04 ms on, so the tracker's sinusoid is the ground motion.
BASEPLATE_ENVELOPE_RATE = 1e6
SLOWEST_TRACKED_FREQUENCY = 1e-3  # rad/s; the tracker's omega is kept above it (sin(w dt)/w)

EVENT_CAPACITY = 64  # contact switches per integrator call (it is called again when full)

# Layout of the measurement row handed to observer_tick; NaN marks a value not received.
M_TIME = 0
M_BASEPLATE_POSITION = 1
M_BASEPLATE_VELOCITY = 2
M_ROTOR_ANGLE = 3
M_ROTOR_SPEED = 4
M_CASING_POSITION = 5
N_MEASUREMENT = 6

# Layout of the observer's own scalars (`shadow_state`).
S_STATISTIC = 0  # the CUSUM g
S_LAST_ZERO = 1  # stamp [s] of the last sample at which g was 0 (the change-time estimate)
S_INNOVATION = 2  # the last innovation [m] (NaN if that sample had no casing measurement)
S_NORMALISED = 3  # the last innovation over its predicted standard deviation
S_PREDICTED = 4  # the casing displacement predicted for the last sample [m]
N_SHADOW_STATE = 5

# Layout of the fixed settings (`settings`).
O_RTOL = 0
O_ATOL = 1
O_MAX_STEP = 2
O_INNOVATION_STD = 3  # sqrt(S) [m]
O_CUSUM_WEIGHT = 4
O_CUSUM_OFFSET = 5
O_BASEPLATE_ACCELERATION_NOISE = 6  # the tracker's process noise [m^2/s^3]
O_FREQUENCY_NOISE = 7  # the tracker's omega random walk [rad^2/s^3]
O_BASEPLATE_POSITION_NOISE = 8  # [m]
O_BASEPLATE_VELOCITY_NOISE = 9  # [m/s]
N_SETTINGS = 10

# Status codes of observer_tick, besides the integrator's (DONE, DIVERGED, ...).
STALE = -1  # the sample's stamp does not lie after the observer's time: nothing was done


@dataclass(frozen=True)
class ObserverDesign:
    """The noise levels the gain and the tracker are designed for. SI units.

    sensor_noise [m]: standard deviation of the casing and baseplate displacement sensors;
    baseplate_velocity_noise [m/s]: of the baseplate velocity; casing_force_noise and
    impact_force_noise [N]: standard deviation of the force, held over one sample, that the
    model misses on the casing and on the impact body (the process noise: small means a slow,
    model-trusting observer); baseplate_acceleration_noise [m/s^2 per sqrt(Hz)] and
    frequency_noise [rad/s per sqrt(s)]: how fast the tracker lets the ground motion's
    amplitude and frequency wander; sample_period [s]: the nominal interval between samples.
    """

    sensor_noise: float = 5e-6
    baseplate_velocity_noise: float = 5e-4
    casing_force_noise: float = 3.0
    impact_force_noise: float = 0.05
    baseplate_acceleration_noise: float = 2e-4
    frequency_noise: float = 0.02
    sample_period: float = 1e-3

    def __post_init__(self):
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be a positive number, got {value!r}')


def free_flight_matrices(params):
    """Return (A, B) of the casing / impact-body motion without contact, x = [Y, dY, Y_t, dY_t].

    dx/dt = A x + B [F_casing, F_body]: the rotor's mass rides on the casing (its coupling
    through e_T cos(Phi) is neglected, e_T m_R / (m + m_R) = 0.06 % at the defaults), the
    ground motion is left out (an input the tracker supplies exactly).
    """
    casing = params.casing_mass + params.rotor_mass
    body = params.impact_mass
    k1, b = params.suspension_stiffness, params.suspension_damping
    kt, bt = params.coupling_stiffness, params.coupling_damping
    a = np.array([[0.0, 1.0, 0.0, 0.0],
                  [-(k1 + kt) / casing, -(b + bt) / casing, kt / casing, bt / casing],
                  [0.0, 0.0, 0.0, 1.0],
                  [kt / body, bt / body, -kt / body, -bt / body]])
    b_in = np.array([[0.0, 0.0], [1.0 / casing, 0.0], [0.0, 0.0], [0.0, 1.0 / body]])
    return a, b_in


def discretise(a, b_in, period):
    """Return (Phi, Gamma): exact discretisation over period with the input held constant."""
    n, m = b_in.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b_in
    exponential = linalg.expm(block * period)
    return exponential[:n, :n], exponential[:n, n:]


def design_gain(params, design=ObserverDesign()):
    """Return (K (4,), innovation standard deviation [m]) of the steady-state Kalman filter.

    On the sampled free-flight dynamics with the casing displacement measured: the prior
    covariance P solves the discrete algebraic Riccati equation, S = H P H^T + R and
    K = P H^T / S, applied as x += K (Y_measured - Y_predicted).
    """
    phi, gamma = discretise(*free_flight_matrices(params), design.sample_period)
    forces = np.diag([design.casing_force_noise ** 2, design.impact_force_noise ** 2])
    process = gamma @ forces @ gamma.T
    measure = np.array([[1.0, 0.0, 0.0, 0.0]])
    noise = np.array([[design.sensor_noise ** 2]])
    prior = linalg.solve_discrete_are(phi.T, measure.T, process, noise)
    innovation_variance = float((measure @ prior @ measure.T + noise)[0, 0])
    gain = (prior @ measure.T)[:, 0] / innovation_variance
    return gain, math.sqrt(innovation_variance)


@njit(cache=True, error_model='numpy')
def tracker_predict(tracker, covariance, period, acceleration_noise, frequency_noise):
    """Advance the baseplate tracker [y_z, dy_z, omega] and its covariance by period [s]."""
    y, v, w = tracker[0], tracker[1], max(tracker[2], SLOWEST_TRACKED_FREQUENCY)
    c = math.cos(w * period)
    s = math.sin(w * period)
    jac = np.zeros((3, 3))
    jac[0, 0] = c
    jac[0, 1] = s / w
    jac[0, 2] = -y * s * period + v * (c * period / w - s / (w * w))
    jac[1, 0] = -w * s
    jac[1, 1] = c
    jac[1, 2] = -y * (s + w * c * period) - v * s * period
    jac[2, 2] = 1.0
    tracker[0] = y * c + v * s / w
    tracker[1] = -y * w * s + v * c
    tracker[2] = w
    new = jac @ covariance @ jac.T
    new[1, 1] += acceleration_noise * period
    new[2, 2] += frequency_noise * period
    covariance[:, :] = new


@njit(cache=True, error_model='numpy')
def tracker_update(tracker, covariance, component, value, noise_variance):
    """Take one measured component (0: y_z [m], 1: dy_z [m/s]) into the tracker."""
    innovation = value - tracker[component]
    variance = covariance[component, component] + noise_variance
    gain = covariance[:, component] / variance
    for i in range(3):
        tracker[i] += gain[i] * innovation
    row = covariance[component, :].copy()
    for i in range(3):
        for j in range(3):
            covariance[i, j] -= gain[i] * row[j]
    tracker[2] = max(tracker[2], SLOWEST_TRACKED_FREQUENCY)


@njit(cache=True, error_model='numpy')
def ground_motion_from_tracker(tracker, t, p, profile_t, profile_omega, profile_theta):
    """Write the tracker's sinusoid from time t into the model's excitation (p and profile)."""
    y, v, w = tracker[0], tracker[1], tracker[2]
    p[I_A] = math.sqrt(y * y + (v / w) ** 2)
    p[I_ALPHA] = BASEPLATE_ENVELOPE_RATE
    profile_t[0] = t
    profile_omega[0] = w
    profile_theta[0] = math.atan2(y, v / w)


@njit(cache=True, error_model='numpy')
def set_contact_modes(x, tstate, p):
    """Make the integrator's contact modes agree with the state (after a correction)."""
    upper, lower = switching_functions(x[0], x[1], x[2], x[3], p)
    tstate[integ.T_UPPER] = 1.0 if upper > 0.0 else 0.0
    tstate[integ.T_LOWER] = 1.0 if lower > 0.0 else 0.0


@njit(cache=True, error_model='numpy')
def observer_tick(measurement, x, tstate, p, profile_t, profile_omega, profile_theta,
                  tracker, tracker_covariance, gain, settings, shadow_state, max_steps):
    """Process one sample (a measurement row, NaN = not received); return the status.

    Predicts to the sample's stamp with the integrator, takes in the baseplate, rotor and
    casing measurements, and advances the CUSUM (module docstring). Returns STALE for a stamp
    not after the observer's time, else the integrator's status (DONE when all went well; on
    any other the state is left where the integrator stopped and nothing is corrected).
    """
    t_new = measurement[M_TIME]
    t_old = tstate[integ.T_TIME]
    if not t_new > t_old:
        return STALE
    no_times = np.empty(0)
    no_states = np.empty((0, 6))
    no_forces = np.empty((0, 2))
    event_t = np.empty(EVENT_CAPACITY)
    event_stop = np.empty(event_t.shape[0], dtype=np.int8)
    event_kind = np.empty(event_t.shape[0], dtype=np.int8)
    event_rate = np.empty(event_t.shape[0])
    while True:
        status, _, _ = integ.integrate(
            t_new, x, tstate, p, profile_t, profile_omega, profile_theta,
            settings[O_RTOL], settings[O_ATOL], settings[O_MAX_STEP], 0.0,
            no_times, no_states, no_forces, 0, event_t, event_stop, event_kind, event_rate,
            0, max_steps, True)
        if status != integ.EVENTS_FULL:
            break
    if status != integ.DONE:
        return status
    tracker_predict(tracker, tracker_covariance, t_new - t_old,
                    settings[O_BASEPLATE_ACCELERATION_NOISE], settings[O_FREQUENCY_NOISE])
    if math.isfinite(measurement[M_BASEPLATE_POSITION]):
        tracker_update(tracker, tracker_covariance, 0, measurement[M_BASEPLATE_POSITION],
                       settings[O_BASEPLATE_POSITION_NOISE] ** 2)
    if math.isfinite(measurement[M_BASEPLATE_VELOCITY]):
        tracker_update(tracker, tracker_covariance, 1, measurement[M_BASEPLATE_VELOCITY],
                       settings[O_BASEPLATE_VELOCITY_NOISE] ** 2)
    ground_motion_from_tracker(tracker, t_new, p, profile_t, profile_omega, profile_theta)
    if math.isfinite(measurement[M_ROTOR_ANGLE]) and math.isfinite(measurement[M_ROTOR_SPEED]):
        x[4] = measurement[M_ROTOR_ANGLE]
        x[5] = measurement[M_ROTOR_SPEED]
    shadow_state[S_PREDICTED] = x[0]
    measured = measurement[M_CASING_POSITION]
    if math.isfinite(measured):
        innovation = measured - x[0]
        for j in range(4):
            x[j] += gain[j] * innovation
        set_contact_modes(x, tstate, p)
        normalised = innovation / settings[O_INNOVATION_STD]
        shadow_state[S_INNOVATION] = innovation
        shadow_state[S_NORMALISED] = normalised
        statistic = cusum_step(shadow_state[S_STATISTIC], normalised,
                               settings[O_CUSUM_WEIGHT], settings[O_CUSUM_OFFSET])
        shadow_state[S_STATISTIC] = statistic
        if statistic == 0.0:
            shadow_state[S_LAST_ZERO] = t_new
    else:
        shadow_state[S_INNOVATION] = math.nan
        shadow_state[S_NORMALISED] = math.nan
    return status


@njit(cache=True, error_model='numpy')
def observer_run(measurements, x, tstate, p, profile_t, profile_omega, profile_theta,
                 tracker, tracker_covariance, gain, settings, shadow_state, max_steps,
                 innovations):
    """Run observer_tick over rows of measurements; innovations[k] gets each innovation [m].

    Returns the status of the first row that failed (other than STALE), or DONE; the rows
    after a failure are left NaN.
    """
    for k in range(innovations.shape[0]):
        innovations[k] = math.nan
    for k in range(measurements.shape[0]):
        status = observer_tick(measurements[k], x, tstate, p, profile_t, profile_omega,
                               profile_theta, tracker, tracker_covariance, gain, settings,
                               shadow_state, max_steps)
        if status == STALE:
            continue
        if status != integ.DONE:
            return status
        innovations[k] = shadow_state[S_INNOVATION]
    return integ.DONE
