"""The compiled model against exact solutions, an independent transcription and invariants.

Every number here comes from a real integration; tolerances are stated where they are used.
"""

import numpy as np
import pytest

from rotor_impact_sim.core import ModelParameters, peak_to_peak, simulate, Simulation
from rotor_impact_sim.core.model import energy, initial_state

from rotor_impact_sim.core.reference import reference_solution

NO_STOPS = {'upper_clearance': 0.5, 'lower_clearance': 0.5}  # far beyond any swing: no contact


def linear_steady_amplitudes(p, omega):
    """Complex amplitudes (casing, impact body) of the no-contact linear system, base A sin wt.

    With e_T = 0 the rotor decouples and the translational equations are exactly linear.
    """
    jw = 1j * omega
    m1 = p.casing_mass + p.rotor_mass
    k_t = p.coupling_stiffness + jw * p.coupling_damping
    dynamic = np.array([
        [-omega ** 2 * m1 + jw * p.suspension_damping + p.suspension_stiffness + k_t, -k_t],
        [-k_t, -omega ** 2 * p.impact_mass + k_t]])
    force = np.array([(p.suspension_stiffness + jw * p.suspension_damping)
                      * p.excitation_amplitude, 0.0])
    return np.linalg.solve(dynamic, force)


@pytest.mark.parametrize('omega, impact_mass, coupling_damping', [
    (100.0, 25.0, 0.0), (100.0, 8.0, 0.0), (115.0, 6.0, 0.0), (146.0, 25.0, 500.0),
    (60.0, 25.0, 500.0)])
def test_no_contact_response_is_the_closed_form_steady_state(omega, impact_mass,
                                                             coupling_damping):
    """Started on the exact steady state, the run must stay on it: p2p within 0.5 %.

    Starting from rest instead would test the transient too: with b_t = 0 the mode where the
    impact body swings against the casing is hardly damped and lasts past 10 s (the paper's
    quasi-periodic regime), so the closed-form *steady* response is compared from its own
    initial state, with the ground motion at full amplitude from t = 0 (alpha = 1e6 1/s).
    """
    p = ModelParameters(eccentricity=0.0, excitation_frequency=omega, impact_mass=impact_mass,
                        coupling_damping=coupling_damping, excitation_rise_rate=1e6, **NO_STOPS)
    casing, body = linear_steady_amplitudes(p, omega)  # Y = Im(X exp(i omega t))
    sim = Simulation(p)
    x0 = initial_state(p)
    x0[0:4] = [casing.imag, omega * casing.real, body.imag, omega * body.real]
    sim.set_state(x0)
    run = sim.advance(10.0, np.arange(1, 100_001) * 1e-4)
    assert run.onset_times.size == 0
    exact = np.imag(np.outer(np.exp(1j * omega * run.t), [casing, body]))
    window = run.t >= 8.0
    assert peak_to_peak(run) == pytest.approx(2 * abs(casing), rel=5e-3, abs=1e-9)
    assert peak_to_peak(run, column=2) == pytest.approx(2 * abs(body), rel=5e-3)
    deviation = np.max(np.abs(run.state[window][:, [0, 2]] - exact[window]), axis=0)
    assert np.all(deviation <= 1e-3 * 2 * abs(body) + 1e-9)


def test_default_unbalance_leaves_the_linear_response_at_omega():
    """With the rotor coupled (e_T = 2 mm), the part of Y at omega is still the linear answer.

    The rotor adds a 12.5 rad/s component; projecting Y onto sin/cos(omega t) over a whole
    number of periods of both separates the two.
    """
    omega = 100.0
    p = ModelParameters(excitation_frequency=omega, excitation_rise_rate=20.0, **NO_STOPS)
    run = simulate(p, 10.0)
    window = (run.t > 10.0 - 2 * np.pi / 12.5 * 4) & (run.t <= 10.0)  # 8 rotor periods
    t, y = run.t[window], run.state[window, 0]
    measured = 2 * abs(np.mean(y * np.exp(-1j * omega * t)))
    expected = abs(linear_steady_amplitudes(p.replace(eccentricity=0.0), omega)[0])
    assert measured == pytest.approx(expected, rel=5e-3)
    assert run.state[-1, 5] == pytest.approx(p.motor_torque / p.motor_slope, rel=1e-3)


@pytest.mark.parametrize('changes', [
    {},  # the paper's impact regime at omega = 100 rad/s, c = 6 mm, m_t = 25 kg
    {'excitation_frequency': 115.0, 'upper_clearance': 4e-3, 'lower_clearance': 4e-3,
     'coupling_damping': 500.0},
    {'excitation_frequency': 120.0, 'upper_clearance': 5e-3, 'lower_clearance': 5e-3,
     'gravity_reference': 'absolute', 'impact_mass': 22.0, 'coupling_damping': 500.0},
    dict(impact_mass=8.0, **NO_STOPS),
])
def test_p2p_agrees_with_solve_ivp_on_independent_transcription(changes):
    """solve_ivp (DOP853, rtol 1e-10) on a plain-Python transcription of the paper's equations.

    Only cases whose p2p is insensitive to the tolerances qualify: in a chaotic regime (e.g.
    omega = 150, c = 1 mm) two correct solvers part ways after ~1 s and p2p differs by 10 %.

    The reference evaluates conditions (3) and (5) inside the right-hand side, the paper's way,
    with max_step 1 ms; ours locates each switch. p2p over [8, 10] s within 0.5 %.
    """
    p = ModelParameters().replace(**changes)
    samples = np.arange(1, 100_001) * 1e-4
    ours = simulate(p, 10.0, sample_times=samples, rtol=1e-10, atol=1e-13)
    ref = reference_solution(p, initial_state(p), 10.0, samples, max_step=1e-3)
    assert ref.success
    window = samples >= 8.0
    for column in (0, 2):
        ours_p2p = np.ptp(ours.state[window, column])
        ref_p2p = np.ptp(ref.y[column][window])
        assert ours_p2p == pytest.approx(ref_p2p, rel=5e-3), column


def conservative_parameters(**changes):
    """No damping anywhere, no motor, no ground motion: the energy must stay constant."""
    return ModelParameters(suspension_damping=0.0, coupling_damping=0.0, contact_damping=0.0,
                           motor_torque=0.0, motor_slope=0.0, excitation_amplitude=0.0,
                           **changes)


@pytest.mark.parametrize('gravity_reference', ['equilibrium', 'absolute'])
def test_energy_is_conserved_through_impacts(gravity_reference):
    p = conservative_parameters(gravity_reference=gravity_reference)
    sim = Simulation(p, rtol=1e-11, atol=1e-14)
    x0 = initial_state(p)
    x0[0] += 1e-3  # casing displaced, impact body thrown at 0.6 m/s, rotor spinning
    x0[3] += 0.6
    x0[5] = 10.0
    sim.set_state(x0)
    e0 = energy(x0, p)
    run = sim.advance(10.0, np.linspace(0.01, 10.0, 1000))
    assert run.onset_times.size > 100  # the test is only meaningful with many impacts
    drift = np.max(np.abs(energy(run.state, p) - e0)) / e0
    assert drift < 1e-6


def test_the_core_benchmark_passes_its_own_check_against_a_converged_reference(capsys):
    # The check must not take a baseline less accurate than its threshold as the truth.
    from rotor_impact_sim.bench.core import bench_core
    passed = bench_core(repeats=1)
    output = capsys.readouterr().out
    assert passed, output
    assert 'p2p agreement with the reference within 0.5 %: yes' in output, output
