"""Calibration's verdict: does the model explain the record, and on what do the values rest.

SI units: those of each parameter (core.parameters.PARAMETER_SPECS).
"""

from dataclasses import dataclass
import math
from typing import Callable, Sequence

import numpy as np
from scipy import stats

from .calibration_fit import DIFF_STEP, least_squares_fit, ModelResponse
from .calibration_recording import SensorNoise
from .calibration_statistics import NamedParameter, SINGULAR
from ..core.parameters import PARAMETER_SPECS, ParameterError

LACK_OF_FIT_RATIO = 1.5  # rms residual / the noise's beyond which the model misses the record
SIGNIFICANCE = 1e-3  # of the whiteness and the model structure tests
STRUCTURE_EVALUATIONS_PER_PARAMETER = 5  # of the fit with a candidate freed, from the optimum
STRUCTURE_CANDIDATES = ('coupling_damping', 'eccentricity', 'contact_stiffness',
                        'contact_damping')  # taken as known, and able to change the record
STRUCTURE_STEP = 1e-2  # relative step of a candidate's column (of a reference when it is 0)
STRUCTURE_UNSEEN = 1e-9  # a step moving no residual by this fraction of their rms: unseen
MEASURED = ('excitation_frequency', 'excitation_amplitude', 'excitation_rise_rate',
            'upper_clearance', 'lower_clearance')  # read off the record, never taken as known
KNOWN_STEP = DIFF_STEP  # of a known value's column: the fitted ones' (central_jacobian)
KNOWN_DOUBT = math.log(2.0)  # a value taken as known is assumed within a factor 2 of the truth


@dataclass(frozen=True)
class StructureTest:
    """Whether freeing one parameter taken as known explains the record significantly better.

    rms_free: the rms residual with it fitted too (NaN when not tried: the record does not see
    it, or the linearised step would make it negative); value: its fitted value then.
    """

    name: str
    seen: bool
    rms_free: float
    value: float
    p_value: float  # of the F test of the drop in the residuals' sum of squares (1: no drop)

    @property
    def significant(self) -> bool:
        """Whether the drop is significant at SIGNIFICANCE."""
        return self.p_value < SIGNIFICANCE


@dataclass(frozen=True)
class Verdict:
    """Whether the model explains the record, and whether the intervals are then valid.

    residual_ratio: rms residual / the rms the sensor noise alone would leave (with
    NUMERICAL_FLOOR); whiteness_p: the Ljung-Box p-value of the residuals over frequency;
    held_out_ratio: the same ratio on the bins held out of a second fit.
    """

    explains: bool
    intervals_valid: bool
    noise: SensorNoise
    expected_rms: float
    residual_ratio: float
    whiteness_p: float
    held_out_ratio: float
    structure: tuple
    reasons: tuple
    conditional: tuple = ()  # KnownValue: those the values rest on and the record cannot check
    unidentified: tuple = ()  # Unidentified: combinations of fitted ones the record leaves

    def text(self) -> str:
        """Return the verdict as one line."""
        if not self.explains:
            return ('VERDICT: the model does NOT explain this recording; the intervals are not '
                    'valid: ' + '; '.join(self.reasons))
        if not self.intervals_valid:
            return ('VERDICT: the model explains this recording, but the intervals are not '
                    'valid: ' + '; '.join(self.reasons))
        return ('VERDICT: the model explains this recording: residuals at the noise level '
                f'(x{self.residual_ratio:.2f}), white (p = {self.whiteness_p:.2g}), held-out '
                f'bins x{self.held_out_ratio:.2f}; no parameter taken as known improves it'
                + ''.join(f'; {" and ".join(u.names)} are NOT separately identified (see the '
                          'notes)' for u in self.unidentified)
                + conditional_clause(self.conditional))


def conditional_clause(conditional: Sequence) -> str:
    """Return '; the values ... are conditional on ...' for the known values, '' if none."""
    if not conditional:
        return ''
    given = ', '.join(f'{known.symbol} = {known.value:.6g} {known.unit}' for known in conditional)
    return (f'; the values and their intervals are CONDITIONAL on {given} as given, which this '
            'record cannot check (see the notes)')


@dataclass(frozen=True)
class KnownValue(NamedParameter):
    """A parameter taken as known that the fitted values rest on, and what the record says of it.

    moves[i]: d log(machine's value i) / d log(this), the fitted ones' at the record's optimum:
    were this value x (relative) higher on the machine than given, the machine's value i
    would lie x moves[i] from the fitted one. shown: the smallest such x (in log) whose trace
    the fitted ones cannot take up and the residuals would show (F test at SIGNIFICANCE),
    inf if none.
    """

    name: str
    value: float
    fitted: tuple  # the names of the fitted parameters, in the order of moves
    moves: tuple
    shown: float

    def note(self) -> str:
        """Return what the fitted values owe to this value, as a note."""
        if math.isfinite(self.shown) and self.shown < KNOWN_DOUBT:
            checked = (f'it shows in the residuals only when wrong by more than '
                       f'{100 * math.expm1(self.shown):.3g} %')
        else:
            checked = 'no error in it shows in the residuals: the fitted values take it up'
        moved = ', '.join(f'{PARAMETER_SPECS[n].symbol} {m:+.3g} %'
                          for n, m in zip(self.fitted, self.moves))
        return (f'the values are conditional on {self.name} ({self.symbol}) = '
                f'{self.value:.6g} {self.unit} as given, which this record cannot check '
                f'({checked}); for each 1 % that {self.symbol} is higher on the machine, its '
                f'{moved} from the fitted, and no interval holds that (measured a value better '
                'than this one, e.g. a static k_1? give it and fit this one in its place: '
                'docs/calibration.md)')


def known_values(fit_model: ModelResponse, residual_of: Callable, names: Sequence[str],
                 log_estimate: np.ndarray, residuals: np.ndarray, jacobian: np.ndarray,
                 half_widths: np.ndarray, noise_rms: float) -> list:
    """Return the KnownValue of each positive parameter taken as known that the values rest on.

    Each one's column of the Jacobian (two runs, central differences as the fit's own,
    jacobian, of the fitted ones), regressed on the fitted ones' columns, gives
    how the fitted values move with it (the regression's coefficients, negated) and what is
    left that they cannot take up; from that the smallest error of it the residuals would
    show, against the residuals' variance or the noise's where it is larger. It is returned
    when an error the record would not show, at most a factor 2 (KNOWN_DOUBT), could move a
    fitted value by more than its interval's half width (half_widths, in log): the intervals
    then hold only if it is right. A column that moves no residual is not returned: the
    values do not rest on it (k_c, b_c without impacts).
    """
    fitted = fit_model.parameters(log_estimate)
    sum_squares = float(residuals @ residuals)
    m = residuals.size
    dof = m - len(names)
    variance = max(sum_squares / dof, noise_rms ** 2, 1e-300)
    critical = float(stats.f.isf(SIGNIFICANCE, 1, dof))
    known = []
    for name, spec in PARAMETER_SPECS.items():
        value = getattr(fitted, name)
        if name in names or name in MEASURED or spec.minimum != 0.0 or not value > 0:
            continue
        try:
            up, down = (residual_of(fitted.replace(**{name: value * math.exp(step)}))
                        for step in (KNOWN_STEP, -KNOWN_STEP))
        except ParameterError:
            continue
        column = (up - down) / (2 * KNOWN_STEP)
        if np.max(np.abs(column * KNOWN_STEP)) < STRUCTURE_UNSEEN * math.sqrt(sum_squares / m):
            continue
        coefficients, *_ = np.linalg.lstsq(jacobian, column, rcond=None)
        left = float(np.sum((column - jacobian @ coefficients) ** 2))
        shown = math.sqrt(critical * variance / left) if left > 0 else math.inf
        moves = -coefficients
        if np.any(np.abs(moves) * min(shown, KNOWN_DOUBT) > half_widths):
            known.append(KnownValue(name, float(value), tuple(names),
                                    tuple(float(x) for x in moves), shown))
    return known


def _structure_reference(name, params):
    """Return a value of the parameter's own scale, to step from when it is 0 in the model."""
    if name == 'coupling_damping':  # the tuned body's critical damping
        return 2 * math.sqrt(params.coupling_stiffness * params.impact_mass)
    if name == 'contact_damping':
        return 2 * math.sqrt(params.contact_stiffness * params.impact_mass)
    return PARAMETER_SPECS[name].maximum * 1e-6


def model_structure_tests(fit_model, residual_of, names, log_estimate, residuals, jacobian,
                          free, noise_rms):
    """Test whether freeing each of STRUCTURE_CANDIDATES not fitted lowers the residuals.

    First the score test, linearised at the optimum: the candidate's column of the Jacobian,
    less its projection on the fitted ones, gives the drop in the sum of squares one
    Gauss-Newton step would make (one run per candidate). A column the record does not see
    (no impacts: no contact parameter acts) ends the test there. Where the step is
    significant by the F test, the parameter is freed and the whole fit repeated from the
    optimum plus that step, and the F test of the drop it makes is the answer. The drop is
    measured against the residuals' variance, or that of the noise (noise_rms, with the
    NUMERICAL_FLOOR) where it is larger: below the noise no drop means anything.
    """
    fitted = fit_model.parameters(log_estimate)
    sum_squares = float(residuals @ residuals)
    m = residuals.size
    dof = m - len(names)
    basis = np.zeros((m, 0))
    if np.any(free):  # the columns' span; none across a combination left out of the fit
        left, singular, _ = np.linalg.svd(jacobian[:, free], full_matrices=False)
        basis = left[:, singular > SINGULAR * singular[0]]
    tests = []
    for name in STRUCTURE_CANDIDATES:
        if name in names:
            continue
        value = getattr(fitted, name)
        step = STRUCTURE_STEP * (value if value > 0 else _structure_reference(name, fitted))
        try:
            column = (residual_of(fitted.replace(**{name: value + step})) - residuals) / step
        except ParameterError:
            continue
        column -= basis @ (basis.T @ column)
        power = float(column @ column)
        if power == 0 or (np.max(np.abs(column * step))
                          < STRUCTURE_UNSEEN * math.sqrt(sum_squares / m)):
            tests.append(StructureTest(name, False, math.nan, math.nan, 1.0))
            continue
        change = -float(column @ residuals) / power
        drop = float(column @ residuals) ** 2 / power
        start = value + change
        f_linear = drop / max((sum_squares - drop) / dof, noise_rms ** 2, 1e-300)
        if not (start > 0 and stats.f.sf(f_linear, 1, dof) < SIGNIFICANCE):
            tests.append(StructureTest(name, True, math.nan, math.nan,
                                       float(stats.f.sf(f_linear, 1, dof)) if start > 0
                                       else 1.0))
            continue
        wider = ModelResponse(fitted.replace(**{name: start}), fit_model.recording,
                              fit_model.excitation, fit_model.spectrum, names + (name,))
        fit = least_squares_fit(lambda x: residual_of(wider.parameters(x)),
                                np.zeros(len(names) + 1),
                                STRUCTURE_EVALUATIONS_PER_PARAMETER * (len(names) + 1),
                                LACK_OF_FIT_RATIO * noise_rms)
        fit_model.runs += wider.runs
        free_sum = float(fit.fun @ fit.fun)
        f_value = max(sum_squares - free_sum, 0.0) / max(free_sum / dof, noise_rms ** 2,
                                                         1e-300)
        tests.append(StructureTest(name, True, math.sqrt(free_sum / m),
                                   float(wider.start[-1] * math.exp(fit.x[-1])),
                                   float(stats.f.sf(f_value, 1, dof))))
    return tests
