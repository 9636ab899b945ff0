"""Calibration: fit the model's uncertain parameters to a recorded run, with intervals (no ROS).

What a real machine measures is used, and nothing else: the casing's and the baseplate's
displacement at the recorded stamps, and the clearances in force (the machine's own setting).
The method (docs/calibration.md argues each choice):

1. The baseplate motion is read as the model's excitation, A (1 - exp(-alpha t)) sin theta(t),
   with omega(t) = dtheta/dt piecewise linear (knots every KNOT_SPACING s): theta from the
   baseplate's zero crossings between the gaps of the record, never across one (a linear
   least-squares problem), then A and alpha.
2. Features: the response spectrum H(omega) = Y(omega) / y_z(omega), the casing's and the
   baseplate's Fourier transforms over the whole record, at every frequency the excitation
   swept through. For a linear machine from rest it is the transfer function: its peaks are
   the two natural frequencies, their widths the damping, its notch the tuned body's
   sqrt(k_t / m_t); and a ratio does not care how well the excitation was reconstructed.
3. The compiled model is run from rest with that excitation and the trial parameters,
   sampled at the recorded stamps, and the same spectrum is taken of it. The residuals are
   the differences of H, weighted so that sensor noise makes them equally large in every bin.
4. scipy.optimize.least_squares fits the logarithms of the chosen parameters (relative
   steps), from the base values or, for k_1, k_t and m_t, from the undamped two-mass
   machine with the recorded peaks and notch when that fits better: the lower mode is so
   lightly damped (0.25 %) that the residuals have a narrow valley around it. The covariance
   s^2 (J^T J)^-1 of the Jacobian J at the optimum gives simultaneous 95 % intervals: the
   projections of the 95 % confidence region of all the fitted parameters together. A
   direction of the parameters the residuals do not see (a singular value of J next to
   nothing), an interval wider than a factor 2 either way, or the search bound make a
   parameter "not identifiable" or "at the bound": it gets no interval. So does a direction
   along which the residuals leave the linearisation within its would-be interval (the
   masses m and m_R fitted together: their sum is fixed, their split barely): it is found at
   the start, left out of the fit, and a note says what the record fixes of it.
5. The verdict: the rms residual against what the sensor noise alone leaves (stated, or
   estimated from the record), the residuals' whiteness over frequency (Ljung-Box), the
   residuals of bands held out of a refit, and the model structure tests (would freeing a
   parameter taken as known, b_t, e_T, k_c, b_c, lower the residuals significantly?). If any
   fails, the model does not explain the record and no interval is valid.

SI units throughout: s, m, rad, rad/s, kg, N/m, N s/m.
"""

from dataclasses import dataclass, field
import math
import time
from typing import Callable, Optional, Sequence

import numpy as np

from .calibration_excitation import Excitation, excitation_from_baseplate
from .calibration_fit import (central_jacobian, check_fitted_names, DEFAULT_FITTED,
                              least_squares_fit, LOG_BOUND, ModelResponse)
from .calibration_identifiability import identified_basis, unidentified_directions
from .calibration_recording import (CalibrationError, check_sensor_noise, noise_level,
                                    read_recording, record_noise, Recording, SensorNoise,
                                    with_sensor_noise)
from .calibration_report import (interval_text, parameters_file_text, result_table,
                                 yaml_number)
from .calibration_spectrum import (expected_variance, modal_start, modal_start_from_stiffness,
                                   noise_weights, response_spectrum, weighted_residuals)
from .calibration_statistics import (AT_BOUND, expected_rms, FittedParameter, held_out_bins,
                                     HELD_OUT_EVERY, noise_ratio, NOT_IDENTIFIABLE, NOT_VALID,
                                     NUMERICAL_FLOOR, simultaneous_intervals, validation_step,
                                     whiteness_p_value)
from .calibration_verdict import (known_values, KnownValue, LACK_OF_FIT_RATIO,
                                  model_structure_tests, SIGNIFICANCE, STRUCTURE_CANDIDATES,
                                  Verdict)
from .recorded_runs import find_gaps
from ..core.parameters import ModelParameters, PARAMETER_SPECS
from ..core.simulation import IntegrationFailed, SimulationDiverged

# The calibration's public names, wherever they are defined (analysis.cli, the study, tests).
__all__ = ['AT_BOUND', 'calibrate', 'Calibration', 'CalibrationError', 'check_fitted_names',
           'check_sensor_noise', 'DEFAULT_FITTED', 'Excitation', 'excitation_from_baseplate',
           'FittedParameter', 'interval_text', 'KnownValue', 'LACK_OF_FIT_RATIO', 'noise_level',
           'noise_ratio', 'NOT_IDENTIFIABLE', 'NOT_VALID', 'PARAMETER_SPECS',
           'parameters_file_text', 'read_recording', 'record_noise', 'Recording',
           'result_table', 'SensorNoise', 'SIGNIFICANCE', 'STRUCTURE_CANDIDATES',
           'whiteness_p_value', 'with_sensor_noise', 'yaml_number']

MAX_EVALUATIONS_PER_PARAMETER = 40  # runs the optimiser may take per fitted parameter


@dataclass
class Calibration:
    """The result of a fit: parameters, the fitted model, how well it fits and the verdict."""

    parameters: list
    fitted_model: ModelParameters
    excitation: Excitation
    rms_residual: float  # rms of the weighted residuals of H
    initial_rms_residual: float
    residual_count: int
    simulations: int
    wall_time: float  # s
    impacts: int  # contact onsets in the fitted model's run
    correlation: np.ndarray
    frequency_range: tuple  # rad/s of the bins fitted
    jacobian: np.ndarray  # of the residuals in the log parameters, at the optimum
    residuals: np.ndarray  # at the optimum
    verdict: Verdict
    frequency: np.ndarray  # rad/s of the bins, for the residuals' figure
    noise_variance: np.ndarray  # of each part of each bin's residual, from the noise alone
    notes: list = field(default_factory=list)

    def by_name(self) -> dict:
        """Return {name: FittedParameter}."""
        return {p.name: p for p in self.parameters}


def calibrate(recording: Recording, base: ModelParameters,
              names: Sequence[str] = DEFAULT_FITTED,
              progress: Optional[Callable[[str], None]] = None,
              noise: Optional[SensorNoise] = None, structure: bool = True) -> Calibration:
    """Fit the named parameters of base to the recording, and judge the fit (see the module).

    noise: the sensors' noise; None: estimated from the record. structure: run the model
    structure tests (model_structure_tests).
    """
    names = check_fitted_names(names)
    started = time.perf_counter()
    if noise is None:
        noise = record_noise(recording)
    excitation = excitation_from_baseplate(recording.t, recording.baseplate)
    spectrum = response_spectrum(recording, excitation)
    if spectrum.bins.size < 2 * len(names):
        raise CalibrationError(f'only {spectrum.bins.size} frequencies with excitation; '
                               f'{len(names)} parameters need at least {2 * len(names)}')
    recorded = spectrum.ratios(recording.t, recording.casing, recording.baseplate)
    if not np.all(np.isfinite(recorded)) or np.any(recorded == 0):
        raise CalibrationError('the casing does not respond at some excited frequency: the '
                               'response ratio is undefined')
    model = ModelResponse(base, recording, excitation, spectrum, names)
    weights = noise_weights(spectrum, recording.t, excitation, recorded)
    failed = np.full(2 * spectrum.bins.size, 1e3)  # far from any fit: the step shrinks

    def residual_of(params):
        try:
            return weighted_residuals(model.spectrum_of(params), recorded, weights)
        except (SimulationDiverged, IntegrationFailed):
            return failed

    def residuals(log_change):
        values = residual_of(model.parameters(log_change))
        if progress is not None:
            progress(f'run {model.runs}: rms residual {np.sqrt(np.mean(values ** 2)):.3g}')
        return values

    notes = []
    gaps = find_gaps(recording.t)
    if gaps.count:
        notes.append(f'{100 * gaps.share(recording.t.size):.1f} % of the states are missing '
                     f'({gaps.describe()}): fitted to the {recording.t.size} states held; the '
                     'excitation is read between the gaps, never across one, and the noise '
                     'the verdict expects is that of the states held')
    initial = residuals(np.zeros(len(names)))
    start, at_start = np.zeros(len(names)), initial
    if 'casing_mass' in names and 'suspension_stiffness' not in names:
        guess = modal_start_from_stiffness(spectrum, recorded, model.base)
    else:
        guess = modal_start(spectrum, recorded, model.base.suspended_mass)
    if guess and set(guess) <= set(names):
        candidate = np.array([math.log(guess[n] / s) if n in guess else 0.0
                              for n, s in zip(names, model.start)])
        candidate = np.clip(candidate, -0.9 * LOG_BOUND, 0.9 * LOG_BOUND)
        at_candidate = residuals(candidate)
        if np.mean(at_candidate ** 2) < np.mean(initial ** 2):
            start, at_start = candidate, at_candidate
            notes.append('started from the peaks and the notch of the recorded spectrum')
    # The verdict's limit on the residuals is known before the fit: a fit that cannot come
    # down to it stops (least_squares_fit).
    variance = expected_variance(spectrum, recording, recorded, weights, noise)
    limit = LACK_OF_FIT_RATIO * expected_rms(np.concatenate((variance, variance)), len(names))
    evaluations = MAX_EVALUATIONS_PER_PARAMETER * len(names)
    # Combinations the record does not fix are left where the start puts them.
    first_jacobian = central_jacobian(residuals, start, at_start)
    unidentified = unidentified_directions(residuals, start, at_start, first_jacobian, names,
                                           model.start * np.exp(start), limit / LACK_OF_FIT_RATIO)
    fit = least_squares_fit(residuals, start, evaluations, limit,
                            identified_basis(unidentified, len(names)), first_jacobian)
    estimate = model.start * np.exp(fit.x)
    at_bound = np.abs(fit.x) >= LOG_BOUND * (1 - 1e-6)
    fitted, correlation = simultaneous_intervals(fit.jac, fit.fun, estimate, names, ~at_bound)
    fitted_model = model.parameters(fit.x)
    model.run(fitted_model)  # the impacts of the fitted run
    impacts = model.last_impacts
    if fit.status <= 0:
        notes.append(f'the optimiser stopped without converging: {fit.message}')
    for name in np.array(names)[at_bound]:
        notes.append(f'{name} stopped at the search bound (a factor {math.exp(LOG_BOUND):g} '
                     'from its start): it has no interval; start closer (--params)')
    unidentified = [direction.at(dict(zip(names, estimate))) for direction in unidentified]
    notes += [direction.note() for direction in unidentified]
    loose = {name for direction in unidentified for name in direction.names}
    for p in fitted:
        if p.status == NOT_IDENTIFIABLE and p.name not in loose:
            notes.append(f'{p.name} is not identifiable from this record: it has no interval')
    rms = float(np.sqrt(np.mean(fit.fun ** 2)))

    # The verdict: the residuals against the noise, their whiteness, held-out bins.
    ratio, expected = noise_ratio(fit.fun, np.concatenate((variance, variance)), len(names))
    reasons = []
    if ratio > LACK_OF_FIT_RATIO:
        reasons.append(f'the rms residual {rms:.3g} is {ratio:.3g} times what the sensor noise '
                       f'({noise.text()}) leaves, {expected:.3g}')
    whiteness = whiteness_p_value(fit.fun, variance)
    if whiteness < SIGNIFICANCE and rms > NUMERICAL_FLOOR:
        reasons.append(f'the residuals are not white over frequency (Ljung-Box p = '
                       f'{whiteness:.2g}): the model misses a shape of the spectrum')
    held_out = held_out_bins(spectrum.frequency)
    train = np.concatenate((~held_out, ~held_out))
    tested = residuals(validation_step(fit.jac, fit.fun, train, fit.x))[~train]
    held_out_ratio, _ = noise_ratio(tested, np.concatenate((variance, variance))[~train], 0)
    if held_out_ratio > LACK_OF_FIT_RATIO:
        reasons.append(f'fitted without one band in {HELD_OUT_EVERY}, the model misses the '
                       f'held-out bands by {held_out_ratio:.3g} times the noise')
    bound_names = [str(name) for name in np.array(names)[at_bound]]
    if bound_names:
        reasons.append(f'{", ".join(bound_names)} stopped at the search bound: the others '
                       'adjusted to where it stopped (start closer: '
                       + ' '.join(f'--{n.replace("_", "-")} VALUE' for n in bound_names) + ')')
    tests = []
    if structure and not bound_names:  # first a fit that reaches its optimum
        tests = model_structure_tests(model, residual_of, names, fit.x, fit.fun, fit.jac,
                                      ~at_bound, expected)
    better = [test for test in tests if test.significant]
    for test in sorted(better, key=lambda test: test.rms_free)[:1]:
        wider = ','.join(names + (test.name,))
        reasons.append(
            f'freeing {test.name} ({PARAMETER_SPECS[test.name].symbol}), taken as known, '
            f'lowers the rms residual from {rms:.3g} to {test.rms_free:.3g} (F test p = '
            f'{test.p_value:.2g}): fit it too, --fit {wider} '
            f'--{test.name.replace("_", "-")} {test.value:.4g}')
    explains = not reasons
    converged = fit.status > 0 or bool(reasons)  # a fit that gave up has failed already
    if not converged:
        reasons.append(f'the optimiser did not reach an optimum in {evaluations} evaluations '
                       '(parameters the record barely tells apart?): the intervals, which '
                       'linearise the residuals there, would not hold')
    if explains and rms < NUMERICAL_FLOOR:
        reasons.append(f'the residuals (rms {rms:.2g}) are far below any sensor noise: the '
                       'record looks noise-free (a twin record?), and the intervals would '
                       'measure only the integration error (docs/calibration.md: noise-free '
                       'records; --add-sensor-noise adds the noise of a sensor)')
    conditional = ()
    if not reasons:  # the intervals hold if what they rest on is right: is it checked?
        half_widths = np.array([math.log(p.high / p.value) if p.has_interval else math.inf
                                for p in fitted])
        conditional = tuple(known_values(model, residual_of, names, fit.x, fit.fun, fit.jac,
                                         half_widths, expected))
        notes += [known.note() for known in conditional]
    verdict = Verdict(explains, not reasons, noise, expected, ratio, whiteness,
                      held_out_ratio, tuple(tests), tuple(reasons), conditional,
                      tuple(unidentified))
    if not verdict.intervals_valid:
        fitted = [FittedParameter(p.name, p.value, math.nan, math.nan, p.relative_error,
                                  p.status or NOT_VALID) for p in fitted]
    if impacts:
        notes.append(f'the fitted run has {impacts} impacts: with impacts the '
                     'response depends sharply on the parameters; record with the stops wide '
                     'open for a cleaner fit')
    return Calibration(
        parameters=fitted, fitted_model=fitted_model, excitation=excitation,
        rms_residual=rms,
        initial_rms_residual=float(np.sqrt(np.mean(initial ** 2))),
        residual_count=int(fit.fun.size), simulations=model.runs,
        wall_time=time.perf_counter() - started, impacts=impacts,
        correlation=correlation,
        frequency_range=(float(spectrum.frequency.min()), float(spectrum.frequency.max())),
        jacobian=fit.jac, residuals=fit.fun, verdict=verdict, frequency=spectrum.frequency,
        noise_variance=variance, notes=notes)
