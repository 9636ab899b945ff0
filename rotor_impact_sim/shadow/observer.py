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

All of the observer's state lives in one float64 array (`packed`, layout P_* below), so that a
sample costs one compiled call with few arguments: the shadow's per-sample Python work is what
decides whether it costs less than the simulator. `follow` (the shadow's per-sample entry)
also keeps the samples waiting for reordering and the history ring in compiled code.
"""

from dataclasses import dataclass
import math

from numba import njit
import numpy as np
from scipy import linalg

from .baseplate import (ground_motion_from_tracker, SLOWEST_TRACKED_FREQUENCY,  # noqa: F401
                        tracker_predict, tracker_update)
from .detector import cusum_step
from ..core import integrator as integ
from ..core.model import switching_functions
from ..core.parameters import N_PARAMETERS


# Contact switches per integrator call (it is called again when full); the event record is
# working space inside packed (the observer reads none of it), so a sample allocates nothing.
EVENT_CAPACITY = 8
MAX_STEPS_PER_SAMPLE = 1_000_000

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
S_STARTED = 5  # stamp [s] of the sample the observer (re)started on (NaN: not yet)
S_NEWEST = 6  # the newest stamp fed [s]
S_WAITING = 7  # samples waiting for reordering
S_KEPT = 8  # samples written into the history ring so far
S_STALE = 9  # samples left out (stamp not after the last one taken, or repeated)
S_RESTARTS = 10  # times the observer began again after a failed integration
S_CHECKPOINT = 11  # stamp [s] of the last checkpoint asked for
S_DETECTION = 12  # stamp [s] at which the statistic passed the threshold (NaN: not yet)
S_CHANGE = 13  # the last stamp before it with g = 0 [s] (NaN: no alarm)
S_ATTRIBUTION_ASKED = 14  # 1 once the attribution was asked for
N_SHADOW_STATE = 15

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
O_REORDER_WINDOW = 10  # [s]
O_SETTLE_TIME = 11  # [s]
O_CHECKPOINT_PERIOD = 12  # [s]
O_THRESHOLD = 13
O_ATTRIBUTION_DELAY = 14  # [s]
O_WAITING_ROWS = 15  # rows of follow's `rows` that hold the waiting samples
N_SETTINGS = 16

# Layout of the packed observer: where each array lives in `packed`.
P_X = 0
P_TSTATE = P_X + 6
P_PARAMETERS = P_TSTATE + integ.N_TSTATE
P_PROFILE_T = P_PARAMETERS + N_PARAMETERS
P_PROFILE_OMEGA = P_PROFILE_T + 1
P_PROFILE_THETA = P_PROFILE_OMEGA + 1
P_TRACKER = P_PROFILE_THETA + 1
P_COVARIANCE = P_TRACKER + 3  # the tracker's 3 x 3 covariance, row by row
P_GAIN = P_COVARIANCE + 9
P_SETTINGS = P_GAIN + 4
P_SHADOW_STATE = P_SETTINGS + N_SETTINGS
P_SCRATCH = P_SHADOW_STATE + N_SHADOW_STATE  # the tracker's working space (18)
P_EVENTS = P_SCRATCH + 18  # the integrator's event record: 4 columns of EVENT_CAPACITY
N_PACKED = P_EVENTS + 4 * EVENT_CAPACITY

# Status codes of observer_tick, besides the integrator's (DONE, DIVERGED, ...).
STALE = -1  # the sample's stamp does not lie after the observer's time: nothing was done

# What `follow` asks of its caller (bits), 0 when nothing.
ASK_CHECKPOINT = 1  # keep a copy of packed: the state at its stamp, to replay from
ASK_ATTRIBUTION = 2  # attribution_delay has passed since the alarm
RESTARTED = 4  # the observer began again: the checkpoints before are of another run
REJECTED = 8  # the sample fed was stale and left out


def packed_views(packed):
    """Return a dict of the named arrays inside packed (views: writing them writes packed)."""
    return {'x': packed[P_X:P_TSTATE],
            'tstate': packed[P_TSTATE:P_PARAMETERS],
            'p': packed[P_PARAMETERS:P_PROFILE_T],
            'profile_t': packed[P_PROFILE_T:P_PROFILE_OMEGA],
            'profile_omega': packed[P_PROFILE_OMEGA:P_PROFILE_THETA],
            'profile_theta': packed[P_PROFILE_THETA:P_TRACKER],
            'tracker': packed[P_TRACKER:P_COVARIANCE],
            'tracker_covariance': packed[P_COVARIANCE:P_GAIN].reshape(3, 3),
            'gain': packed[P_GAIN:P_SETTINGS],
            'options': packed[P_SETTINGS:P_SHADOW_STATE],
            'shadow_state': packed[P_SHADOW_STATE:P_SCRATCH]}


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
def set_contact_modes(x, tstate, p):
    """Make the integrator's contact modes agree with the state (after a correction)."""
    upper, lower = switching_functions(x[0], x[1], x[2], x[3], p)
    tstate[integ.T_UPPER] = 1.0 if upper > 0.0 else 0.0
    tstate[integ.T_LOWER] = 1.0 if lower > 0.0 else 0.0


@njit(cache=True, error_model='numpy')
def take_baseplate(measurement, packed):
    """Take a sample's measured baseplate position and velocity into the tracker."""
    tracker = packed[P_TRACKER:P_COVARIANCE]
    covariance = packed[P_COVARIANCE:P_GAIN]
    scratch = packed[P_SCRATCH:P_EVENTS]
    settings = packed[P_SETTINGS:P_SHADOW_STATE]
    if math.isfinite(measurement[M_BASEPLATE_POSITION]):
        tracker_update(tracker, covariance, scratch, 0, measurement[M_BASEPLATE_POSITION],
                       settings[O_BASEPLATE_POSITION_NOISE] ** 2)
    if math.isfinite(measurement[M_BASEPLATE_VELOCITY]):
        tracker_update(tracker, covariance, scratch, 1, measurement[M_BASEPLATE_VELOCITY],
                       settings[O_BASEPLATE_VELOCITY_NOISE] ** 2)
    ground_motion_from_tracker(tracker, measurement[M_TIME], packed[P_PARAMETERS:P_PROFILE_T],
                               packed[P_PROFILE_T:P_PROFILE_OMEGA],
                               packed[P_PROFILE_OMEGA:P_PROFILE_THETA],
                               packed[P_PROFILE_THETA:P_TRACKER])


@njit(cache=True, error_model='numpy')
def observer_start(measurement, packed):
    """Begin (or begin again) at a sample: the measured casing, the impact body beside it."""
    x = packed[P_X:P_TSTATE]
    tstate = packed[P_TSTATE:P_PARAMETERS]
    shadow_state = packed[P_SHADOW_STATE:P_SCRATCH]
    t = measurement[M_TIME]
    tstate[integ.T_TIME] = t
    tstate[integ.T_STEP] = 0.0
    casing = measurement[M_CASING_POSITION]
    for j in range(4):
        x[j] = 0.0
    if math.isfinite(casing):
        x[0] = casing
        x[2] = casing
    if math.isfinite(measurement[M_ROTOR_ANGLE]) and math.isfinite(measurement[M_ROTOR_SPEED]):
        x[4] = measurement[M_ROTOR_ANGLE]
        x[5] = measurement[M_ROTOR_SPEED]
    take_baseplate(measurement, packed)
    set_contact_modes(x, tstate, packed[P_PARAMETERS:P_PROFILE_T])
    shadow_state[S_STATISTIC] = 0.0
    shadow_state[S_LAST_ZERO] = t
    shadow_state[S_PREDICTED] = x[0]
    shadow_state[S_STARTED] = t
    shadow_state[S_CHECKPOINT] = -math.inf


@njit(cache=True, error_model='numpy')
def observer_tick(measurements, row, packed):
    """Process one sample (measurements[row], NaN = not received); return the status.

    Predicts to the sample's stamp with the integrator, takes in the baseplate, rotor and
    casing measurements, and advances the CUSUM (module docstring). Returns STALE for a stamp
    not after the observer's time, else the integrator's status (DONE when all went well; on
    any other the state is left where the integrator stopped and nothing is corrected).
    """
    measurement = measurements[row]
    x = packed[P_X:P_TSTATE]
    tstate = packed[P_TSTATE:P_PARAMETERS]
    p = packed[P_PARAMETERS:P_PROFILE_T]
    settings = packed[P_SETTINGS:P_SHADOW_STATE]
    shadow_state = packed[P_SHADOW_STATE:P_SCRATCH]
    t_new = measurement[M_TIME]
    t_old = tstate[integ.T_TIME]
    if not t_new > t_old:
        return STALE
    # No samples asked of the integrator: empty views (of a 2-D array for the 2-D ones).
    no_times = packed[:0]
    no_samples = measurements[:0]
    events = packed[P_EVENTS:N_PACKED]
    event_t = events[:EVENT_CAPACITY]
    event_stop = events[EVENT_CAPACITY:2 * EVENT_CAPACITY]
    event_kind = events[2 * EVENT_CAPACITY:3 * EVENT_CAPACITY]
    event_rate = events[3 * EVENT_CAPACITY:]
    while True:
        status, _, _ = integ.integrate(
            t_new, x, tstate, p, packed[P_PROFILE_T:P_PROFILE_OMEGA],
            packed[P_PROFILE_OMEGA:P_PROFILE_THETA], packed[P_PROFILE_THETA:P_TRACKER],
            settings[O_RTOL], settings[O_ATOL], settings[O_MAX_STEP], 0.0,
            no_times, no_samples, no_samples, 0, event_t, event_stop, event_kind, event_rate,
            0, MAX_STEPS_PER_SAMPLE, True)
        if status != integ.EVENTS_FULL:
            break
    if status != integ.DONE:
        return status
    tracker_predict(packed[P_TRACKER:P_COVARIANCE], packed[P_COVARIANCE:P_GAIN],
                    packed[P_SCRATCH:P_EVENTS], t_new - t_old,
                    settings[O_BASEPLATE_ACCELERATION_NOISE], settings[O_FREQUENCY_NOISE])
    take_baseplate(measurement, packed)
    if math.isfinite(measurement[M_ROTOR_ANGLE]) and math.isfinite(measurement[M_ROTOR_SPEED]):
        x[4] = measurement[M_ROTOR_ANGLE]
        x[5] = measurement[M_ROTOR_SPEED]
    shadow_state[S_PREDICTED] = x[0]
    measured = measurement[M_CASING_POSITION]
    if math.isfinite(measured):
        innovation = measured - x[0]
        for j in range(4):
            x[j] += packed[P_GAIN + j] * innovation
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


# nogil: the attribution replays windows in a thread of its own beside the node's callbacks.
@njit(cache=True, error_model='numpy', nogil=True)
def observer_run(measurements, packed, innovations):
    """Run observer_tick over rows of measurements; innovations[k] gets each innovation [m].

    Returns the status of the first row that failed (other than STALE), or DONE; the rows
    after a failure are left NaN.
    """
    for k in range(innovations.shape[0]):
        innovations[k] = math.nan
    for k in range(measurements.shape[0]):
        status = observer_tick(measurements, k, packed)
        if status == STALE:
            continue
        if status != integ.DONE:
            return status
        innovations[k] = packed[P_SHADOW_STATE + S_INNOVATION]
    return integ.DONE


@njit(cache=True, error_model='numpy')
def _judge(packed, t):
    """Hold the statistic while settling, latch the alarm; return ASK_ATTRIBUTION when due."""
    state = packed[P_SHADOW_STATE:P_SCRATCH]
    settings = packed[P_SETTINGS:P_SHADOW_STATE]
    if t - state[S_STARTED] < settings[O_SETTLE_TIME]:
        # Not armed: the statistic is held at 0 while the observer converges.
        state[S_STATISTIC] = 0.0
        state[S_LAST_ZERO] = t
        return 0
    if math.isnan(state[S_DETECTION]):
        if state[S_STATISTIC] > settings[O_THRESHOLD]:
            state[S_DETECTION] = t
            state[S_CHANGE] = state[S_LAST_ZERO]
    elif (state[S_ATTRIBUTION_ASKED] == 0.0
          and t - state[S_DETECTION] >= settings[O_ATTRIBUTION_DELAY]):
        state[S_ATTRIBUTION_ASKED] = 1.0
        return ASK_ATTRIBUTION
    return 0


@njit(cache=True, error_model='numpy')
def follow(packed, rows, t, baseplate_position, baseplate_velocity, rotor_angle, rotor_speed,
           casing_position):
    """Feed one sample (t NaN: none, only go on) and take every sample that is due.

    rows (N_MEASUREMENT columns): its first n + 1 = settings[O_WAITING_ROWS] rows hold up to n
    samples waiting for ones stamped earlier, in order of their stamps; each is taken once one
    stamped reorder_window later has been fed, or, when more than n wait, the earliest at once.
    The rows after them are the ring of the samples taken (the history).
    Returns 0, or the ASK_* / RESTARTED / REJECTED bits of what the caller must do; it stops
    at the first sample that asks something, and the caller then calls again with t NaN
    until it returns 0 (before the next sample).
    """
    state = packed[P_SHADOW_STATE:P_SCRATCH]
    settings = packed[P_SETTINGS:P_SHADOW_STATE]
    waiting = rows[:int(settings[O_WAITING_ROWS])]
    history = rows[waiting.shape[0]:]
    count = int(state[S_WAITING])
    if not math.isnan(t):
        if not t > packed[P_TSTATE + integ.T_TIME]:
            state[S_STALE] += 1.0
            return REJECTED
        position = count
        while position > 0 and waiting[position - 1, M_TIME] >= t:
            position -= 1
        if position < count and waiting[position, M_TIME] == t:
            state[S_STALE] += 1.0
            return REJECTED
        for k in range(count, position, -1):
            waiting[k, :] = waiting[k - 1, :]
        row = waiting[position]
        row[M_TIME] = t
        row[M_BASEPLATE_POSITION] = baseplate_position
        row[M_BASEPLATE_VELOCITY] = baseplate_velocity
        row[M_ROTOR_ANGLE] = rotor_angle
        row[M_ROTOR_SPEED] = rotor_speed
        row[M_CASING_POSITION] = casing_position
        count += 1
        state[S_WAITING] = count
        state[S_NEWEST] = max(state[S_NEWEST], t)
    due = state[S_NEWEST] - settings[O_REORDER_WINDOW]
    while count > 0 and (waiting[0, M_TIME] <= due or count >= waiting.shape[0]):
        asked = _take(packed, history, waiting)
        for k in range(count - 1):
            waiting[k, :] = waiting[k + 1, :]
        count -= 1
        state[S_WAITING] = count
        if asked:
            return asked
    return 0


@njit(cache=True, error_model='numpy')
def _take(packed, history, waiting):
    """Take waiting[0] in order; return what the caller must do (0, ASK_*, RESTARTED)."""
    row = waiting[0]
    state = packed[P_SHADOW_STATE:P_SCRATCH]
    settings = packed[P_SETTINGS:P_SHADOW_STATE]
    if math.isnan(state[S_STARTED]):
        observer_start(row, packed)
        return 0
    status = observer_tick(waiting, 0, packed)
    if status == STALE:
        state[S_STALE] += 1.0
        return 0
    kept = int(state[S_KEPT])
    history[kept % history.shape[0], :] = row
    state[S_KEPT] = kept + 1
    if status != integ.DONE:
        state[S_RESTARTS] += 1.0
        observer_start(row, packed)
        return RESTARTED
    t = row[M_TIME]
    asked = _judge(packed, t)
    if t - state[S_CHECKPOINT] >= settings[O_CHECKPOINT_PERIOD]:
        state[S_CHECKPOINT] = t
        asked |= ASK_CHECKPOINT
    return asked
