"""The simulation object: parameters, state and integrator together, advanced in chunks.

`Simulation` is what the simulator node drives (advance to the next tick, change parameters
live); `simulate` runs one whole trajectory for analysis. Neither knows anything about ROS.
"""

from dataclasses import dataclass
from typing import Any, Callable, TYPE_CHECKING

from numba import njit
import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import integrator as _integ
from .model import (baseplate_motion, baseplate_series, constant_profile, contact_force, I_B,
                    I_K1, I_KM, I_MZ, initial_state, switching_functions)
from .parameters import ModelParameters

if TYPE_CHECKING:
    from .excitation import ExcitationProfile

DEFAULT_RTOL = 1e-7
DEFAULT_ATOL = 1e-10
DEFAULT_MAX_STEP = 2e-3  # s; the switch checks inside a step then lie <= 0.5 ms apart

STATE_NAMES = ('casing_position', 'casing_velocity', 'impact_body_position',
               'impact_body_velocity', 'rotor_angle', 'rotor_speed')

# Columns of a tick sample (Simulation.tick_sample): the instant's time, state and the forces
# and signals the twin publishes. SI units: s, m, m/s, rad, rad/s, N, N m.
TICK_COLUMNS = ('t',) + STATE_NAMES + (
    'upper_contact_force',  # F_I1, of the upper stop on the impact body [N]
    'lower_contact_force',  # F_I2, of the lower stop on the impact body [N]
    'baseplate_position', 'baseplate_velocity',  # y_z [m], dy_z/dt [m/s]
    'motor_torque',  # M_Z - k_M dPhi/dt [N m]
    'suspension_force')  # k_1 (Y - y_z) + b (dY - dy_z), on the baseplate [N]
TICK = {name: index for index, name in enumerate(TICK_COLUMNS)}


class SimulationDiverged(RuntimeError):
    """The state left the physical range (non-finite, or |Y|, |Y_t| > 1 m); nothing was kept."""


class IntegrationFailed(RuntimeError):
    """The integrator could not continue (step size underflow or step budget exhausted)."""


@dataclass
class Trajectory:
    """Samples and events of one integrated span. Units: s, m, m/s, rad, rad/s, N, N m.

    state columns are STATE_NAMES; contact_force columns are F_I1 (upper stop) and F_I2 (lower
    stop), the forces on the impact body (the casing feels the opposite); baseplate columns are
    y_z and dy_z/dt. Events: time, stop (+1 upper, -1 lower), kind (1 onset, 0 release) and the
    relative velocity dY_t/dt - dY/dt at that instant.
    """

    t: NDArray[np.float64]
    state: NDArray[np.float64]
    contact_force: NDArray[np.float64]
    baseplate: NDArray[np.float64]
    motor_torque: NDArray[np.float64]
    event_time: NDArray[np.float64]
    event_stop: NDArray[np.int8]
    event_kind: NDArray[np.int8]
    event_rate: NDArray[np.float64]

    @property
    def onset_times(self) -> NDArray[np.float64]:
        """Times of contact onsets (impacts) [s]."""
        onsets: NDArray[np.float64] = self.event_time[self.event_kind == _integ.ONSET]
        return onsets


class Simulation:
    """The 3-DOF model with its state, integrated with located contact switches.

    rtol, atol: error tolerances of the adaptive steps; max_step [s] caps a step;
    fixed_step [s] > 0 turns error control off (for convergence studies only);
    locate_switches=False switches contact modes only at step ends, as the paper's solver did
    (for comparison only: the switch times are then wrong by up to a step).
    """

    def __init__(self, params: ModelParameters | None = None, rtol: float = DEFAULT_RTOL,
                 atol: float = DEFAULT_ATOL, max_step: float = DEFAULT_MAX_STEP,
                 fixed_step: float = 0.0, locate_switches: bool = True) -> None:
        if not (0.0 < rtol < 1.0) or not (atol > 0.0):
            raise ValueError(f'need 0 < rtol < 1 and atol > 0, got rtol={rtol}, atol={atol}')
        if not (max_step > 0.0):
            raise ValueError(f'max_step must be > 0 s, got {max_step}')
        self.rtol = float(rtol)
        self.atol = float(atol)
        self.max_step = float(max_step)
        self.fixed_step = float(fixed_step)
        self.locate_switches = bool(locate_switches)
        self._event_capacity = 4096
        # The tick path (advance_to) runs a thousand times a second: one compiled call with
        # few arguments, since each argument costs time to hand over to numba.
        self._tick_options = np.array([self.rtol, self.atol, self.max_step, self.fixed_step])
        self.reset(params if params is not None else ModelParameters())

    # --- state -------------------------------------------------------------------------
    def reset(self, params: ModelParameters | None = None) -> None:
        """Start again at t = 0 from rest at equilibrium (optionally with new parameters)."""
        if params is not None:
            self._set_params(params)
        self.x = initial_state(self.params)
        self.tstate = np.zeros(_integ.N_TSTATE)
        self.profile = constant_profile(self.params.excitation_frequency)
        self._update_modes()
        self.impact_count = 0

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return float(self.tstate[_integ.T_TIME])

    @property
    def state(self) -> NDArray[np.float64]:
        """Copy of the state [Y, dY, Y_t, dY_t, Phi, dPhi] (SI)."""
        return self.x.copy()

    @property
    def contact_modes(self) -> tuple[bool, bool]:
        """(upper, lower): which stops are in contact now."""
        return bool(self.tstate[_integ.T_UPPER]), bool(self.tstate[_integ.T_LOWER])

    @property
    def steps(self) -> int:
        """Accepted steps since the last reset."""
        return int(self.tstate[_integ.T_STEPS])

    def set_state(self, x: ArrayLike, t: float | None = None) -> None:
        """Replace the state [Y, dY, Y_t, dY_t, Phi, dPhi] (and optionally the time t [s])."""
        x = np.asarray(x, dtype=float)
        if x.shape != (6,) or not np.all(np.isfinite(x)):
            raise ValueError(f'state must be 6 finite numbers, got {x!r}')
        self.x[:] = x
        if t is not None:
            self.tstate[_integ.T_TIME] = float(t)
        self._update_modes()

    def _set_params(self, params: ModelParameters) -> None:
        if not isinstance(params, ModelParameters):
            raise TypeError(f'expected ModelParameters, got {type(params).__name__}')
        self.params = params
        self.p = params.to_array()

    def _update_modes(self) -> None:
        upper, lower = switching_functions(self.x[0], self.x[1], self.x[2], self.x[3], self.p)
        self.tstate[_integ.T_UPPER] = 1.0 if upper > 0.0 else 0.0
        self.tstate[_integ.T_LOWER] = 1.0 if lower > 0.0 else 0.0

    def set_parameters(self, params: ModelParameters) -> None:
        """Change parameters from now on; the excitation phase stays continuous.

        A change of gravity_reference moves the origin of the coordinates, so it takes effect
        only through reset(); here it is an error.
        """
        if params.gravity_reference != self.params.gravity_reference:
            raise ValueError('gravity_reference changes the coordinates: use reset(params)')
        if params.excitation_frequency != self.params.excitation_frequency:
            self.set_excitation_profile(*constant_profile(
                params.excitation_frequency, self.t, self.excitation_phase()))
        self._set_params(params)
        self._update_modes()

    def set_clearances(self, upper: float, lower: float) -> None:
        """Change the clearances c_1, c_2 [m] from now on (validated)."""
        self.set_parameters(self.params.replace(upper_clearance=upper, lower_clearance=lower))

    def set_excitation_profile(self, times: ArrayLike, omegas: ArrayLike,
                               thetas: ArrayLike) -> None:
        """Use a piecewise-linear omega(t) (see model.piecewise_linear_profile) from now on."""
        self.profile = (np.ascontiguousarray(times, dtype=float),
                        np.ascontiguousarray(omegas, dtype=float),
                        np.ascontiguousarray(thetas, dtype=float))

    def apply_excitation(self, profile: 'ExcitationProfile') -> None:
        """Put an ExcitationProfile (core.excitation) in force from now, phase-continuous."""
        self.set_excitation_profile(*profile.arrays(self.t, self.excitation_phase()))

    def excitation_phase(self, t: float | None = None) -> float:
        """Phase theta [rad] of the baseplate motion at t (default now)."""
        from .model import excitation_phase
        return excitation_phase(self.t if t is None else t, *self.profile)[0]

    def excitation_frequency_now(self, t: float | None = None) -> float:
        """Return the excitation frequency omega [rad/s] in force at t (default now)."""
        from .model import excitation_phase
        return excitation_phase(self.t if t is None else t, *self.profile)[1]

    # --- integration -------------------------------------------------------------------
    def advance(self, t_end: float, sample_times: ArrayLike | None = None,
                max_steps: int = 10_000_000) -> Trajectory:
        """Integrate to t_end [s] and return the Trajectory sampled at sample_times.

        sample_times (ascending, within [t, t_end]) default to just t_end. On divergence the
        state is left at the last good step and SimulationDiverged is raised; samples past it
        are NaN.
        """
        t_end = float(t_end)
        if not t_end >= self.t:
            raise ValueError(f't_end {t_end} lies before the current time {self.t}')
        if sample_times is None:
            sample_times = np.array([t_end])
        sample_times = np.ascontiguousarray(sample_times, dtype=float)
        n = sample_times.shape[0]
        sample_state = np.full((n, 6), np.nan)
        sample_force = np.zeros((n, 2))
        events: list[NDArray[Any]] = [np.empty(0)] * 4
        sample_index = 0
        while True:
            cap = self._event_capacity
            ev_t = np.empty(cap)
            ev_stop = np.empty(cap, dtype=np.int8)
            ev_kind = np.empty(cap, dtype=np.int8)
            ev_rate = np.empty(cap)
            status, sample_index, n_events = _integ.integrate(
                t_end, self.x, self.tstate, self.p, *self.profile,
                self.rtol, self.atol, self.max_step, self.fixed_step,
                sample_times, sample_state, sample_force, sample_index,
                ev_t, ev_stop, ev_kind, ev_rate, 0, max_steps, self.locate_switches)
            chunk: tuple[NDArray[Any], ...] = (ev_t[:n_events], ev_stop[:n_events],
                                               ev_kind[:n_events], ev_rate[:n_events])
            events = [np.concatenate((a, b)) for a, b in zip(events, chunk)]
            if status == _integ.EVENTS_FULL:
                continue
            break
        self._raise_for(status, max_steps)
        event_stop = events[1].astype(np.int8)
        event_kind = events[2].astype(np.int8)
        self.impact_count += int(np.count_nonzero(event_kind == _integ.ONSET))
        return self._trajectory(sample_times, sample_state, sample_force,
                                events[0], event_stop, event_kind, events[3])

    def advance_to(self, t_end: float, out: NDArray[np.float64] | None = None,
                   max_steps: int = 10_000_000) -> int:
        """Integrate to t_end [s] and write the instant reached into out (TICK_COLUMNS).

        The tick path of the real-time runner: the same integration as advance(), in one
        compiled call with no per-call arrays and no record of events. Returns the number of
        impacts (contact onsets) on the way. Raises as advance(); SimulationDiverged also for
        a state that is not finite.
        """
        if out is None:
            out = np.empty(len(TICK_COLUMNS))
        status, impacts, finite = _advance_tick(
            float(t_end), self.x, self.tstate, self.p, *self.profile, self._tick_options,
            max_steps, self.locate_switches, out)
        self.impact_count += impacts
        self._raise_for(_integ.DIVERGED if not finite else status, max_steps)
        return impacts

    def _raise_for(self, status: int, max_steps: int) -> None:
        """Raise SimulationDiverged or IntegrationFailed for an integrator status not DONE."""
        if status == _integ.DIVERGED:
            raise SimulationDiverged(
                f'state diverged near t = {self.t:.6f} s (|Y| or |Y_t| > '
                f'{_integ.DIVERGENCE_LIMIT} m or not finite); check the parameters')
        if status != _integ.DONE:
            raise IntegrationFailed(
                {_integ.STEP_UNDERFLOW: 'step size underflow',
                 _integ.STEP_LIMIT: f'more than {max_steps} steps'}.get(status, str(status))
                + f' at t = {self.t:.6f} s')

    def tick_sample(self, out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Return the current instant as one row of TICK_COLUMNS (written into out if given)."""
        if out is None:
            out = np.empty(len(TICK_COLUMNS))
        upper, lower = self.contact_modes
        _fill_tick_sample(self.t, self.x, self.p, *self.profile, upper, lower, out)
        return out

    def _trajectory(self, t: NDArray[np.float64], state: NDArray[np.float64],
                    force: NDArray[np.float64], ev_t: NDArray[np.float64],
                    ev_stop: NDArray[np.int8], ev_kind: NDArray[np.int8],
                    ev_rate: NDArray[np.float64]) -> Trajectory:
        base = baseplate_series(t, self.p, *self.profile)
        torque = self.params.motor_torque - self.params.motor_slope * state[:, 5]
        return Trajectory(t, state, force, base, torque, ev_t, ev_stop, ev_kind, ev_rate)

    def sample(self) -> Trajectory:
        """Return the current instant as a one-row Trajectory (no events)."""
        from .model import contact_force
        upper, lower = self.contact_modes
        force = np.array([contact_force(self.x, self.p, upper, lower)])
        empty = np.empty(0)
        return self._trajectory(np.array([self.t]), self.x[None, :].copy(), force,
                                empty, empty.astype(np.int8), empty.astype(np.int8), empty)


@njit(cache=True, error_model='numpy')
def _fill_tick_sample(t: float, x: NDArray[np.float64], p: NDArray[np.float64],
                      profile_t: NDArray[np.float64], profile_omega: NDArray[np.float64],
                      profile_theta: NDArray[np.float64], upper: bool, lower: bool,
                      out: NDArray[np.float64]) -> bool:
    """Write the instant (t, x) as a row of TICK_COLUMNS into out; True if x is finite."""
    out[0] = t
    out[1:7] = x
    f_upper, f_lower = contact_force(x, p, upper, lower)
    y_z, dy_z = baseplate_motion(t, p, profile_t, profile_omega, profile_theta)
    out[7] = f_upper
    out[8] = f_lower
    out[9] = y_z
    out[10] = dy_z
    out[11] = p[I_MZ] - p[I_KM] * x[5]
    out[12] = p[I_K1] * (x[0] - y_z) + p[I_B] * (x[1] - dy_z)
    return bool(np.all(np.isfinite(x)))


TICK_EVENT_CAPACITY = 256  # events per integration call on the tick path (it loops when full)


@njit(cache=True, error_model='numpy')
def _advance_tick(t_end: float, x: NDArray[np.float64], tstate: NDArray[np.float64],
                  p: NDArray[np.float64], profile_t: NDArray[np.float64],
                  profile_omega: NDArray[np.float64], profile_theta: NDArray[np.float64],
                  options: NDArray[np.float64], max_steps: int, locate_switches: bool,
                  out: NDArray[np.float64]) -> tuple[int, int, bool]:
    """Integrate to t_end, then fill out; return (status, impacts, state finite)."""
    no_times = np.empty(0)
    no_states = np.empty((0, 6))
    no_forces = np.empty((0, 2))
    event_t = np.empty(TICK_EVENT_CAPACITY)
    event_stop = np.empty(TICK_EVENT_CAPACITY, dtype=np.int8)
    event_kind = np.empty(TICK_EVENT_CAPACITY, dtype=np.int8)
    event_rate = np.empty(TICK_EVENT_CAPACITY)
    impacts = 0
    while True:
        status, _, n_events = _integ.integrate(
            t_end, x, tstate, p, profile_t, profile_omega, profile_theta,
            options[0], options[1], options[2], options[3], no_times, no_states, no_forces,
            0, event_t, event_stop, event_kind, event_rate, 0, max_steps, locate_switches)
        for i in range(n_events):
            if event_kind[i] == _integ.ONSET:
                impacts += 1
        if status != _integ.EVENTS_FULL:
            break
    finite = _fill_tick_sample(tstate[_integ.T_TIME], x, p, profile_t, profile_omega,
                               profile_theta, tstate[_integ.T_UPPER] > 0.5,
                               tstate[_integ.T_LOWER] > 0.5, out)
    return status, impacts, finite


def simulate(params: ModelParameters | None = None, t_end: float = 10.0,
             sample_times: ArrayLike | None = None, output_step: float = 1e-4,
             **options: Any) -> Trajectory:
    """Integrate from rest to t_end [s]; samples at sample_times or every output_step [s]."""
    sim = Simulation(params, **options)
    if sample_times is None:
        sample_times = np.arange(1, int(round(t_end / output_step)) + 1) * output_step
    return sim.advance(t_end, sample_times)


def peak_to_peak(trajectory: Trajectory, window: tuple[float, float] = (8.0, 10.0),
                 column: int = 0) -> float:
    """Return max - min of a state column over the window [s] (MODEL.md's definition)."""
    lo, hi = window
    mask = (trajectory.t >= lo) & (trajectory.t <= hi)
    if not np.any(mask):
        raise ValueError(f'no samples in the window {window}')
    values = trajectory.state[mask, column]
    return float(values.max() - values.min())


def state_based_rhs(params: ModelParameters
                    ) -> Callable[[float, NDArray[np.float64]], NDArray[np.float64]]:
    """Return f(t, x) for scipy's solve_ivp, contact conditions evaluated at every call.

    The compiled model with conditions (3), (5) checked inside the right-hand side, as the
    paper does, instead of located switches.

    The baseline the benchmarks compare against; constant omega only.
    """
    from .model import rhs
    p = params.to_array()
    profile = constant_profile(params.excitation_frequency)

    def f(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        upper, lower = switching_functions(x[0], x[1], x[2], x[3], p)
        dx = np.empty(6)
        rhs(t, x, p, *profile, upper > 0.0, lower > 0.0, dx)
        return dx

    return f
