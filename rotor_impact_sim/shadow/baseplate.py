"""The shadow's baseplate tracker: the measured ground motion as a sinusoid for the model.

A three-state extended Kalman filter on y_z, dy_z and omega (the ground motion as a harmonic
oscillator of slowly varying frequency); its sinusoid from a sample's stamp on is written into
the model's excitation parameters (observer.py, step 2 of its tick).
"""

import math

from numba import njit

from ..core.model import I_A, I_ALPHA

# 1/s: the model's ground-motion envelope 1 - exp(-rate t) becomes a step: at this rate it is 1
# to double precision from t = 0.04 ms on, so the tracker's sinusoid is the ground motion.
BASEPLATE_ENVELOPE_RATE = 1e6
SLOWEST_TRACKED_FREQUENCY = 1e-3  # rad/s; the tracker's omega is kept above it (sin(w dt)/w)


@njit(cache=True, error_model='numpy')
def tracker_predict(tracker, covariance, scratch, period, acceleration_noise,
                    frequency_noise):
    """Advance the baseplate tracker [y_z, dy_z, omega] and its covariance by period [s].

    covariance is the 3 x 3 matrix row by row (9,), scratch 18 values of working space.
    """
    y, v, w = tracker[0], tracker[1], max(tracker[2], SLOWEST_TRACKED_FREQUENCY)
    c = math.cos(w * period)
    s = math.sin(w * period)
    jac = scratch[:9]
    product = scratch[9:18]
    jac[0] = c
    jac[1] = s / w
    jac[2] = -y * s * period + v * (c * period / w - s / (w * w))
    jac[3] = -w * s
    jac[4] = c
    jac[5] = -y * (s + w * c * period) - v * s * period
    jac[6] = 0.0
    jac[7] = 0.0
    jac[8] = 1.0
    tracker[0] = y * c + v * s / w
    tracker[1] = -y * w * s + v * c
    tracker[2] = w
    for i in range(3):
        for k in range(3):
            product[3 * i + k] = (jac[3 * i] * covariance[k] + jac[3 * i + 1] * covariance[3 + k]
                                  + jac[3 * i + 2] * covariance[6 + k])
    for i in range(3):
        for k in range(3):
            covariance[3 * i + k] = (product[3 * i] * jac[3 * k]
                                     + product[3 * i + 1] * jac[3 * k + 1]
                                     + product[3 * i + 2] * jac[3 * k + 2])
    covariance[4] += acceleration_noise * period
    covariance[8] += frequency_noise * period


@njit(cache=True, error_model='numpy')
def tracker_update(tracker, covariance, scratch, component, value, noise_variance):
    """Take one measured component (0: y_z [m], 1: dy_z [m/s]) into the tracker."""
    innovation = value - tracker[component]
    variance = covariance[4 * component] + noise_variance
    gain = scratch[:3]
    row = scratch[3:6]
    for i in range(3):
        gain[i] = covariance[3 * i + component] / variance
        row[i] = covariance[3 * component + i]
    for i in range(3):
        tracker[i] += gain[i] * innovation
        for j in range(3):
            covariance[3 * i + j] -= gain[i] * row[j]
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
