"""The integrator: order of accuracy, located contact switches, chunking, phase, divergence."""

import numba
import numpy as np
import pytest

from rotor_impact_sim.core import (ModelParameters, simulate, Simulation, SimulationDiverged)
from rotor_impact_sim.core.integrator import ONSET, RELEASE, UPPER_STOP
from rotor_impact_sim.core.model import (baseplate_motion, initial_state,
                                         piecewise_linear_profile, switching_functions)

from rotor_impact_sim.core.reference import reference_rhs


def test_fitted_convergence_order_is_five():
    """Fixed steps on a smooth (contact-free) run: the error falls as h^5 for Dormand-Prince."""
    p = ModelParameters(upper_clearance=0.5, lower_clearance=0.5, excitation_frequency=120.0)
    exact = simulate(p, 1.0, sample_times=np.array([1.0]), rtol=1e-13, atol=1e-16).state[0]
    steps = np.array([2e-3, 1e-3, 5e-4, 2.5e-4])
    errors = []
    for h in steps:
        end = Simulation(p, fixed_step=h).advance(1.0).state[0]
        errors.append(abs(end[0] - exact[0]) + abs(end[2] - exact[2]))
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 4.6 < order < 5.4, (order, errors)


def test_error_falls_with_the_tolerance():
    p = ModelParameters(upper_clearance=0.5, lower_clearance=0.5)
    exact = simulate(p, 2.0, sample_times=np.array([2.0]), rtol=1e-13, atol=1e-16).state[0, 0]
    errors = [abs(simulate(p, 2.0, sample_times=np.array([2.0]), rtol=rtol,
                           atol=rtol * 1e-3).state[0, 0] - exact)
              for rtol in (1e-6, 1e-8, 1e-10)]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-10


@numba.njit
def _rk4_step(f, t, x, h):
    k1 = np.array(f(t, x))
    k2 = np.array(f(t + h / 2, x + h / 2 * k1))
    k3 = np.array(f(t + h / 2, x + h / 2 * k2))
    k4 = np.array(f(t + h, x + h * k3))
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@numba.njit
def _brute_force_onsets(f, x0, t_free, t_end, h, c_1, c_2):
    """Classical RK4 with fixed steps on the state-based reference model.

    Steps of 10 us up to t_free (before any contact, where the model is smooth), then of h.
    Returns the times where Y_t - Y crosses c_1 upward or -c_2 downward (contact onsets),
    interpolated linearly between the two steps that straddle each crossing.
    """
    x = x0.copy()
    coarse = 1e-5
    n_coarse = int(round(t_free / coarse))
    for i in range(n_coarse):
        x = _rk4_step(f, i * coarse, x, coarse)
    onsets = []
    t0 = n_coarse * coarse
    for i in range(int(round((t_end - t0) / h))):
        t = t0 + i * h
        x_new = _rk4_step(f, t, x, h)
        before = x[2] - x[0]
        after = x_new[2] - x_new[0]
        if before <= c_1 < after:
            onsets.append(t + h * (c_1 - before) / (after - before))
        if before >= -c_2 > after:
            onsets.append(t + h * (-c_2 - before) / (after - before))
        x = x_new
    return np.array(onsets)


@pytest.mark.parametrize('contact_damping, rtol, tolerance', [
    (0.0, 1e-8, 1e-7),     # default tolerances: onsets within 0.1 us
    (0.0, 1e-12, 1e-9),    # tight tolerances: within 1 ns
    (3e3, 1e-8, 3e-7),     # paper's b_c: bounded by the brute force's own error, see below
])
def test_contact_onsets_match_brute_force_fine_step_solution(contact_damping, rtol, tolerance):
    """Located onsets agree with a fixed-step RK4 solution at h = 0.1 us.

    With b_c = 0 the contact force is continuous at onset and the brute force converges (its
    h and h/2 answers agree to ~1e-11 s). With the paper's b_c the force jumps by b_c times
    the impact velocity at onset; a fixed step straddling it is only first-order accurate, and
    the brute force's own spread between h and h/2 is ~1e-7 s, which bounds that comparison.
    """
    p = ModelParameters(contact_damping=contact_damping)
    t_free, t_end = 1.3, 1.7  # impacts start at 1.34 s; ~10 of them
    f = numba.njit(reference_rhs(p))
    brute = _brute_force_onsets(f, initial_state(p), t_free, t_end, 1e-7,
                                p.upper_clearance, p.lower_clearance)
    located = simulate(p, t_end, sample_times=np.array([t_end]), rtol=rtol,
                       atol=rtol * 1e-3).onset_times
    assert located.size >= 8
    assert located.size == brute.size
    assert np.max(np.abs(located - brute)) < tolerance


def test_switches_sit_on_the_switching_surface():
    """At each located onset or release the switching function is zero to within 1 ns of travel."""
    p = ModelParameters(coupling_damping=500.0, excitation_frequency=115.0,
                        upper_clearance=4e-3, lower_clearance=4e-3)
    run = simulate(p, 3.0, sample_times=np.array([3.0]))
    sim = Simulation(p)
    times = run.event_time
    assert np.any(run.event_kind == ONSET) and np.any(run.event_kind == RELEASE)
    states = sim.advance(3.0, times).state
    for x, stop, rate in zip(states, run.event_stop, run.event_rate):
        upper, lower = switching_functions(x[0], x[1], x[2], x[3], sim.p)
        value = upper if stop == UPPER_STOP else lower
        assert abs(value) < 1e-9 * max(abs(rate), 1e-3) + 1e-12


def test_chunked_advance_matches_one_whole_run():
    """Advancing tick by tick (the node's way) gives the same trajectory as one call."""
    p = ModelParameters(excitation_frequency=115.0, upper_clearance=4e-3, lower_clearance=4e-3)
    ticks = np.arange(1, 2001) * 1e-3
    tight = {'rtol': 1e-10, 'atol': 1e-13}
    whole = simulate(p, 2.0, sample_times=ticks, **tight)
    sim = Simulation(p, **tight)
    chunked = np.array([sim.advance(t).state[0] for t in ticks])
    # Both runs are within tolerance of the truth but cut steps differently, and ~40 impacts
    # amplify that: agreement to 1e-5 of the 1 mm amplitude.
    assert np.max(np.abs(chunked[:, 0] - whole.state[:, 0])) < 1e-8
    assert sim.impact_count == whole.onset_times.size


def test_frequency_change_keeps_the_baseplate_continuous():
    p = ModelParameters()
    sim = Simulation(p)
    sim.advance(1.234)
    before = baseplate_motion(sim.t, sim.p, *sim.profile)
    sim.set_parameters(p.replace(excitation_frequency=150.0))
    after = baseplate_motion(sim.t, sim.p, *sim.profile)
    assert after[0] == pytest.approx(before[0], abs=1e-15)
    run = sim.advance(1.3, np.linspace(1.2341, 1.3, 200))
    zero_crossings = np.count_nonzero(np.diff(np.sign(run.baseplate[:, 0])) != 0)
    assert abs(zero_crossings - 150.0 * (1.3 - 1.234) / np.pi) <= 1.0


def test_piecewise_linear_ramp_phase_is_the_integral_of_omega():
    times, omegas, thetas = piecewise_linear_profile([0.0, 2.0, 3.0], [90.0, 110.0, 110.0])
    assert thetas[1] == pytest.approx(200.0)  # integral of 90 -> 110 over 2 s
    assert thetas[2] == pytest.approx(310.0)
    sim = Simulation(ModelParameters())
    sim.set_excitation_profile(times, omegas, thetas)
    assert sim.excitation_frequency_now(1.0) == pytest.approx(100.0)
    assert sim.excitation_phase(1.0) == pytest.approx(95.0)


def test_step_in_omega_keeps_the_phase_continuous():
    times, omegas, thetas = piecewise_linear_profile([0.0, 1.0, 1.0], [100.0, 100.0, 120.0])
    sim = Simulation(ModelParameters())
    sim.set_excitation_profile(times, omegas, thetas)
    assert sim.excitation_phase(1.0 - 1e-9) == pytest.approx(100.0, abs=1e-6)
    assert sim.excitation_phase(1.0 + 1e-9) == pytest.approx(100.0, abs=1e-6)
    assert sim.excitation_frequency_now(1.5) == 120.0
    assert sim.excitation_phase(1.5) == pytest.approx(160.0)
    with pytest.raises(ValueError, match='must not decrease'):
        piecewise_linear_profile([1.0, 0.5], [100.0, 110.0])
    with pytest.raises(ValueError, match='>= 0 rad/s'):
        piecewise_linear_profile([0.0], [-1.0])


def test_divergence_raises_and_keeps_the_last_good_state():
    """A 1 m ground motion near resonance throws the casing past 1 m: refused, state kept."""
    p = ModelParameters(excitation_amplitude=1.0, excitation_rise_rate=100.0,
                        upper_clearance=0.9, lower_clearance=0.9)
    sim = Simulation(p)
    sim.advance(0.01)
    t_before = sim.t
    with pytest.raises(SimulationDiverged, match='diverged') as info:
        sim.advance(5.0)
    assert t_before < sim.t < 5.0  # stopped at the last good step, not at the call's start
    assert f'{sim.t:.6f}' in str(info.value)
    assert np.all(np.isfinite(sim.state)) and abs(sim.state[0]) <= 1.0


def test_a_zero_length_advance_returns_the_current_state():
    sim = Simulation(ModelParameters())
    sim.advance(0.01)
    now = sim.advance(sim.t)
    assert np.array_equal(now.state[0], sim.state)
    assert now.t[0] == sim.t


def test_reset_returns_to_rest_at_equilibrium():
    p = ModelParameters(gravity_reference='absolute', lower_clearance=1e-3)
    sim = Simulation(p)
    sim.advance(0.5)
    sim.reset()
    assert sim.t == 0.0 and sim.impact_count == 0
    assert np.array_equal(sim.state, initial_state(p))
    # A 25 kg body sags 3.07 mm > c_2: it starts resting on the lower stop, in equilibrium.
    assert sim.contact_modes == (False, True)
    rest = sim.advance(0.05, np.array([0.05])).state[0]
    assert rest[2] - rest[0] == pytest.approx(initial_state(p)[2] - initial_state(p)[0],
                                              abs=1e-6)


def test_a_full_event_buffer_resumes_without_losing_events():
    p = ModelParameters()
    whole = simulate(p, 3.0, sample_times=np.array([3.0]))
    sim = Simulation(p)
    sim._event_capacity = 3  # forces many refills: at least two slots per step are needed
    refilled = sim.advance(3.0)
    assert whole.event_time.size > 20
    assert np.array_equal(refilled.event_time, whole.event_time)
    assert np.array_equal(refilled.event_kind, whole.event_kind)
