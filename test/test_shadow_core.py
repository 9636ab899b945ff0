"""The shadow's estimator against exact linear solutions, and its detector's stated numbers."""

import math

import numpy as np

from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.shadow.detector import (average_run_length, cusum_run, DetectorSettings,
                                              increment_coefficients,
                                              threshold_for_run_length)
from rotor_impact_sim.shadow.observer import free_flight_matrices
from rotor_impact_sim.shadow.observer import O_INNOVATION_STD
from rotor_impact_sim.shadow.tracker import Shadow, ShadowSettings

# No unbalance and stops 1 m away: the model is linear, its steady response to the ground's
# sinusoid is exact in closed form.
LINEAR = ModelParameters(eccentricity=0.0, upper_clearance=1.0, lower_clearance=1.0,
                         coupling_damping=50.0)
OMEGA = LINEAR.excitation_frequency
AMPLITUDE = LINEAR.excitation_amplitude


def exact_response(t):
    """Steady casing displacement and ground motion (y_z, dy_z) of the linear model at t."""
    a, b_in = free_flight_matrices(LINEAR)
    # The ground acts on the casing through k_1 and b: F = k_1 y_z + b dy_z.
    force = (LINEAR.suspension_stiffness + 1j * OMEGA * LINEAR.suspension_damping) * AMPLITUDE
    amplitudes = np.linalg.solve(1j * OMEGA * np.eye(4) - a, b_in[:, 0] * force)
    states = np.imag(amplitudes[:, None] * np.exp(1j * OMEGA * np.atleast_1d(t))[None, :])
    return states, AMPLITUDE * np.sin(OMEGA * t), AMPLITUDE * OMEGA * np.cos(OMEGA * t)


def follow_linear(noise, seconds, seed=1, start_exact=False):
    rng = np.random.default_rng(seed)
    shadow = Shadow(LINEAR, ShadowSettings(settle_time=seconds, reorder_window=0.0))
    shadow.set_clearances(1.0, 1.0)
    t = 10.0 + np.arange(1, int(seconds * 1000) + 1) * 1e-3
    states, y_z, dy_z = exact_response(t)
    casing = states[0]
    predicted = np.empty(t.size)
    innovations = np.empty(t.size)
    for k in range(t.size):
        if k == 1 and start_exact:
            shadow.x[:4] = states[:, 0]
        shadow.feed(t[k], (y_z[k] + noise * rng.standard_normal(),
                           dy_z[k] + 100 * noise * rng.standard_normal()),
                    (0.0, 0.0), casing[k] + noise * rng.standard_normal())
        predicted[k] = shadow.predicted_casing
        innovations[k] = shadow.innovation
    return shadow, casing, predicted, innovations


def test_estimator_stays_on_the_exact_linear_response():
    # Started on it, the integrator's prediction and the tracker's ground motion keep the
    # observer on the closed-form response: innovations at the integrator's accuracy.
    _, casing, predicted, _ = follow_linear(noise=0.0, seconds=2.0, start_exact=True)
    assert np.max(np.abs(predicted[1:] - casing[1:])) < 1e-5 * np.max(np.abs(casing))


def test_estimator_converges_onto_the_exact_linear_response():
    # Started with the impact body at rest, the error decays with the observer's time scale.
    _, casing, predicted, _ = follow_linear(noise=0.0, seconds=6.0)
    first = np.max(np.abs(predicted[:500] - casing[:500]))
    last = np.max(np.abs(predicted[-500:] - casing[-500:]))
    assert last < 0.02 * first


def test_estimator_innovation_is_white_with_the_designed_variance():
    shadow, casing, predicted, innovations = follow_linear(noise=5e-6, seconds=8.0)
    normalised = innovations[3000:] / shadow.options[O_INNOVATION_STD]
    assert abs(np.var(normalised) - 1.0) < 0.1
    assert abs(np.corrcoef(normalised[1:], normalised[:-1])[0, 1]) < 0.1
    # The prediction is better than the sensor: its error is below the 5-um noise.
    assert np.std(predicted[3000:] - casing[3000:]) < 5e-6


def test_arl_markov_chain_matches_monte_carlo():
    design_ratio, threshold = 10.0, 3.0
    weight, offset = increment_coefficients(design_ratio)
    rng = np.random.default_rng(28)
    lengths = []
    for _ in range(400):
        _, alarm = cusum_run(rng.standard_normal(200_000), weight, offset, threshold)
        assert alarm >= 0
        lengths.append(alarm + 1)
    predicted = average_run_length(threshold, design_ratio)
    spread = np.std(lengths) / math.sqrt(len(lengths))
    assert abs(np.mean(lengths) - predicted) < 4 * spread
    assert abs(average_run_length(threshold, design_ratio, cells=800) - predicted) < (
        0.01 * predicted)


def test_detection_delay_on_a_synthetic_variance_step():
    settings = DetectorSettings()
    weight, offset = settings.coefficients()
    threshold = settings.threshold()
    rng = np.random.default_rng(5)
    change, ratio = 5000, 20.0
    delays = []
    for _ in range(200):
        series = rng.standard_normal(change + 2000)
        series[change:] *= math.sqrt(ratio)
        _, alarm = cusum_run(series, weight, offset, threshold)
        assert alarm >= change  # no false alarm before the change in these short runs
        delays.append(alarm - change + 1)
    # The ARL from g = 0 at the changed variance bounds the mean delay from g near 0.
    expected = average_run_length(threshold, settings.design_ratio, ratio)
    assert 0.8 * expected < np.mean(delays) < 1.2 * expected


def test_threshold_gives_the_stated_false_alarm_run_length():
    threshold = threshold_for_run_length(1e5, 4.0, variance=1.1)
    assert abs(average_run_length(threshold, 4.0, 1.1) / 1e5 - 1.0) < 1e-4
