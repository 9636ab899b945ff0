"""The calibration's fit: the Jacobian's steps, and combinations a record does not fix.

The records are short fast ramps (12 s, 30 -> 160 rad/s) as in test_calibration.py.
"""

import math

import numpy as np
import pytest
from rotor_impact_sim.core.excitation import ExcitationProfile
from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.core.simulation import TICK
from rotor_impact_sim.studies import calibration, calibration_study
from rotor_impact_sim.studies.calibration_fit import (central_jacobian, DIFF_STEP,
                                                      least_squares_fit, LOG_BOUND)
from rotor_impact_sim.studies.calibration_identifiability import (identified_basis,
                                                                  unidentified_directions)

SECONDS = 12.0
RAMP = ExcitationProfile('ramp', 100.0, (0.0, SECONDS), (30.0, 160.0))
NOISE = 1e-6  # m rms
DAMPING = 0.0025  # of the sharp resonance below: the lower mode's
OMEGA = np.linspace(0.95, 1.05, 400)
TRUE_LOG = np.array([0.004, -0.03])


def resonance(log_change):
    """Return the complex response of a resonance at exp(x0 / 2) scaled by exp(x1)."""
    peak = np.exp(log_change[0] / 2)
    return np.exp(log_change[1]) / (peak ** 2 - OMEGA ** 2 + 2j * DAMPING * peak * OMEGA)


RECORDED = resonance(TRUE_LOG)


def resonance_residuals(log_change):
    difference = resonance(log_change) - RECORDED
    return np.concatenate((difference.real, difference.imag))


def resonance_jacobian(log_change):
    """Return the exact Jacobian of resonance_residuals."""
    peak = np.exp(log_change[0] / 2)
    response = resonance(log_change)
    by_peak = -response ** 2 / np.exp(log_change[1]) * (peak ** 2 + 1j * DAMPING * peak * OMEGA)
    return np.column_stack([np.concatenate((c.real, c.imag)) for c in (by_peak, response)])


def test_the_fit_steps_every_parameter_by_diff_step_wherever_it_starts():
    # least_squares' diff_step is relative to |x|: from x = 0 it stepped by 1.5e-8.
    tried = []

    def counted(log_change):
        tried.append(np.array(log_change, float))
        return resonance_residuals(log_change)

    fit = least_squares_fit(counted, np.zeros(2), 40)
    assert fit.x == pytest.approx(TRUE_LOG, abs=1e-9)
    offsets = np.array(tried) - tried[0]
    for k in range(2):
        unit = np.eye(2)[k]
        for sign in (1, -1):
            assert np.any(np.all(np.isclose(offsets, sign * DIFF_STEP * unit, rtol=0,
                                            atol=1e-15), axis=1)), (k, sign)
    moved = np.abs(offsets[1:])
    assert np.all((moved == 0) | (moved > DIFF_STEP / 2)), np.min(moved[moved > 0])


def test_the_fit_s_jacobian_is_exact_to_its_truncation_at_a_sharp_resonance():
    fit = least_squares_fit(resonance_residuals, np.zeros(2), 40)
    exact = resonance_jacobian(fit.x)
    error = np.linalg.norm(fit.jac - exact, axis=0) / np.linalg.norm(exact, axis=0)
    # Central differences: of the order of (DIFF_STEP / DAMPING)^2; a forward difference of
    # the same step errs by the order of DIFF_STEP / DAMPING, 0.4 % here.
    forward = np.column_stack([(resonance_residuals(fit.x + DIFF_STEP * unit)
                                - resonance_residuals(fit.x)) / DIFF_STEP
                               for unit in np.eye(2)])
    forward_error = np.linalg.norm(forward - exact, axis=0) / np.linalg.norm(exact, axis=0)
    assert np.all(error < 1e-4), error
    assert forward_error[0] > 1e-3 and np.all(error < forward_error / 30)


def test_at_a_search_bound_the_difference_is_one_sided_inwards_and_as_exact():
    tried = []

    def counted(log_change):
        tried.append(np.array(log_change, float))
        return resonance_residuals(log_change)

    at_bound = np.array([LOG_BOUND, -LOG_BOUND])
    jacobian = central_jacobian(counted, at_bound)
    assert np.all(np.abs(np.array(tried)) <= LOG_BOUND)
    exact = resonance_jacobian(at_bound)
    error = np.linalg.norm(jacobian - exact, axis=0) / np.linalg.norm(exact, axis=0)
    assert np.all(error < 1e-6), error


# Fitting both masses: the record fixes their sum, not how it splits


@pytest.fixture(scope='module')
def nominal_record():
    run, _ = calibration_study.calibration_run()
    rows = calibration_study.simulated_ticks(run, RAMP, SECONDS)
    record = calibration.Recording(rows[1:, TICK['t']], rows[1:, TICK['casing_position']],
                                   rows[1:, TICK['baseplate_position']], 0.05, 0.05)
    return calibration.with_sensor_noise(record, NOISE, 1)


def test_both_masses_are_reported_not_separately_identified_and_their_sum_is(
        nominal_record):
    base = ModelParameters()
    result = calibration.calibrate(nominal_record, base, ('casing_mass', 'rotor_mass'))
    verdict = result.verdict
    # Not a misfit: the residuals are at the noise level, and no value on the valley.
    assert verdict.explains and verdict.intervals_valid, verdict.text()
    assert 'NOT separately identified' in verdict.text()
    assert all(p.status == calibration.NOT_IDENTIFIABLE for p in result.parameters)
    (valley,) = verdict.unidentified
    assert valley.names == ('casing_mass', 'rotor_mass') and valley.is_sum
    assert valley.correlation < -0.9999
    values = result.by_name()
    assert values['casing_mass'].value + values['rotor_mass'].value == pytest.approx(
        base.suspended_mass, rel=1e-4)
    assert values['casing_mass'].value / values['rotor_mass'].value == pytest.approx(
        base.casing_mass / base.rotor_mass, rel=1e-3)  # the start's split, kept
    note = next(n for n in result.notes if 'not separately identified' in n)
    assert 'their sum m + m_R = 140 kg is identified, to +-' in note
    assert 'how they split is not' in note
    # The fit does not crawl along the valley.
    assert result.simulations < 80, result.simulations
    text = calibration.parameters_file_text(base.as_dict(), result, 'bag', 'base.yaml')
    lines = text.split('\n')
    assert note in ' '.join(line[2:] for line in lines[:lines.index('/**:')])
    assert math.isnan(result.correlation[0, 1])  # no covariance of the pair: the note's


@pytest.mark.parametrize('curved', [True, False])
def test_only_a_valley_that_bends_off_the_linearisation_is_left_out(curved):
    # The record fixes 0.7 p_0 + 0.3 p_1 sharply and p_0 / p_1 loosely: in log parameters the
    # valley of a sum is curved; that of a product (log-linear) is straight and keeps its
    # interval.
    def residuals(log_change):
        fixed = (0.7 * np.exp(log_change[0]) + 0.3 * np.exp(log_change[1]) - 1 if curved
                 else 0.7 * log_change[0] + 0.3 * log_change[1])
        return np.concatenate((np.full(50, 1e3 * fixed),
                               np.full(50, 1e-2 * (log_change[0] - log_change[1]))))

    x = np.zeros(2)
    at_x = residuals(x)
    jacobian = central_jacobian(residuals, x, at_x)
    names = ('casing_mass', 'rotor_mass')
    found = unidentified_directions(residuals, x, at_x, jacobian, names, [70.0, 30.0], 1e-3)
    if not curved:
        assert found == []
        return
    (valley,) = found
    assert valley.names == names and valley.curvature > 100
    assert valley.is_sum and valley.exponents == pytest.approx([0.7, 0.3], abs=1e-6)
    assert valley.correlation < -0.999
    # The fit moves only across it, and keeps the start along it.
    basis = identified_basis(found, 2)
    fit = least_squares_fit(lambda c: residuals(c) + 1e-3, x, 40, basis=basis)
    assert np.dot(fit.x, valley.direction) == pytest.approx(0.0, abs=1e-12)
    assert np.all(fit.jac @ np.array(valley.direction) == pytest.approx(0.0, abs=1e-9))
