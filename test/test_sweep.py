"""The compiled parallel sweep gives exactly what single runs give."""

import numpy as np
import pytest

from rotor_impact_sim.core import ModelParameters, peak_to_peak, simulate
from rotor_impact_sim.core.integrator import DONE
from rotor_impact_sim.core.sweep import (METRIC_BODY_P2P, METRIC_CASING_P2P,
                                         METRIC_RELATIVE_P2P, METRIC_STATUS,
                                         METRIC_WINDOW_IMPACTS, pack, run_rows)


def test_sweep_rows_equal_single_runs():
    cases = [ModelParameters(),
             ModelParameters(impact_mass=8.0, upper_clearance=0.02, lower_clearance=0.02),
             ModelParameters(gravity_reference='absolute', lower_clearance=2e-3,
                             excitation_frequency=130.0, coupling_damping=500.0)]
    metrics, _ = run_rows(pack(cases))
    for row, p in zip(metrics, cases):
        run = simulate(p, 10.0)
        assert row[METRIC_STATUS] == DONE
        assert row[METRIC_CASING_P2P] == pytest.approx(peak_to_peak(run), rel=1e-9)
        assert row[METRIC_BODY_P2P] == pytest.approx(peak_to_peak(run, column=2), rel=1e-9)
        window = run.t >= 8.0
        assert row[METRIC_RELATIVE_P2P] == pytest.approx(
            np.ptp(run.state[window, 0] - run.state[window, 2]), rel=1e-9)
        onsets = run.onset_times
        assert row[METRIC_WINDOW_IMPACTS] == np.count_nonzero(onsets >= 8.0)
    assert metrics[1, METRIC_WINDOW_IMPACTS] == 0  # the tuned inertia damper never hits


def test_poincare_section_of_a_damped_linear_run_is_one_point():
    """No contact, b_t = 500, no unbalance: the steady state is 1T-periodic."""
    p = ModelParameters(eccentricity=0.0, coupling_damping=500.0, excitation_rise_rate=20.0,
                        upper_clearance=0.5, lower_clearance=0.5)
    _, section = run_rows(pack([p]), n_poincare=20)
    assert section.shape == (1, 20)
    assert np.ptp(section[0]) < 1e-6 * np.max(np.abs(section[0])) + 1e-12


def test_poincare_section_is_taken_at_the_excitations_phase_zero():
    """The section holds Y - Y_t at t = kT, the last multiples of the period up to t_end.

    At the same phase for every omega, whatever t_end is, so that a bifurcation diagram's
    branches join up across omega.
    """
    t_end = 10.0
    for omega in (100.0, 101.0):
        p = ModelParameters(excitation_frequency=omega)
        period = 2 * np.pi / omega
        assert abs(t_end / period - round(t_end / period)) > 0.05  # t_end is not a kT
        _, section = run_rows(pack([p]), t_end=t_end, n_poincare=5)
        strobes = period * np.arange(np.floor(t_end / period) - 4, np.floor(t_end / period) + 1)
        run = simulate(p, t_end, sample_times=strobes)
        assert section[0] == pytest.approx(run.state[:, 0] - run.state[:, 2], rel=1e-6,
                                           abs=1e-9)


def test_window_must_end_at_t_end():
    with pytest.raises(ValueError, match='must end at t_end'):
        run_rows(pack([ModelParameters()]), t_end=10.0, window=(8.0, 9.0))


def test_the_last_window_sample_is_at_t_end_not_a_rounding_error_past_it():
    # 0.2 + 100 * 1e-3 = 0.30000000000000004: a sample the integration would never reach.
    p = ModelParameters(impact_mass=8.0, upper_clearance=0.004, lower_clearance=0.004)
    samples = np.minimum(0.2 + np.arange(101) * 1e-3, 0.3)
    run = simulate(p, 0.3, sample_times=samples)
    for _ in range(3):
        # Memory full of huge numbers for the sweep's arrays to be given, as after other work.
        poison = np.full(1 << 16, 1e300)
        del poison
        metrics, _ = run_rows(pack([p]), t_end=0.3, window=(0.2, 0.3), sample_step=1e-3)
        assert metrics[0, METRIC_STATUS] == DONE
        for metric, column in ((METRIC_CASING_P2P, 0), (METRIC_BODY_P2P, 2)):
            assert metrics[0, metric] == pytest.approx(
                peak_to_peak(run, window=(0.2, 0.3), column=column), rel=1e-9)


def test_strobe_instants_before_the_start_are_nan_not_leftover_memory():
    period = 2 * np.pi / ModelParameters().excitation_frequency
    _, section = run_rows(pack([ModelParameters()]), t_end=0.3, window=(0.2, 0.3),
                          n_poincare=int(0.3 / period) + 5)
    assert np.all(np.isnan(section[0, :4])) and np.all(np.isfinite(section[0, -4:]))
