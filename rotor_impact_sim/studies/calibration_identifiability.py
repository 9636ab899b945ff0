"""Calibration's identifiability: combinations of the fitted parameters a record does not fix.

A record can fix a combination of parameters sharply and leave another loose: displacements
fix the suspended mass m + m_R to a part in 1e5, and how it splits between m and m_R only
through the rotor's unbalance, which barely moves the casing. Such a pair is correlated to
-1 and its valley is straight in the masses but curved in their logarithms, which the fit
works on: the linearised interval along it does not hold, and the fit crawls along it.
Here each direction of the log parameters is tested, at the start of the fit, for whether
the residuals change along it over its would-be interval as the linearisation says; those
that do not are left out of the fit and reported: what the record fixes of the parameters
they move, and that it does not fix them separately.

SI units: those of each parameter (core.parameters.PARAMETER_SPECS).
"""

from dataclasses import dataclass, replace
import math
from typing import Callable, Sequence

import numpy as np
from scipy import stats

from .calibration_statistics import BLIND_COMPONENT, CONFIDENCE, SINGULAR
from ..core.parameters import PARAMETER_SPECS, ParameterError

LINEAR_WIDTH = 1e-3  # a direction fixed to this (in log) is straight over its interval: the
# sharpest feature of the residuals, the lower mode (damped 0.25 %), bends them over a relative
# change of about its damping, and over w of it by about w / (2 x 0.25 %) < CURVATURE_LIMIT
CURVATURE_LIMIT = 0.5  # the quadratic part of the residuals' change at the edge of a
# direction's interval, over its linear part, beyond which the interval does not hold


@dataclass(frozen=True)
class Unidentified:
    """A direction of the log parameters the record does not fix, and what it does fix.

    direction: unit vector in the log of all the fitted parameters; names: those it moves
    (a component beyond BLIND_COMPONENT), moves: those components, values: their values;
    curvature: the quadratic change of the residuals at the edge of the interval the
    linearisation would give it, over the linear change; exponents: the a_i (sum 1) of the
    combination prod p_i^a_i of those parameters that the record does fix, value: its value,
    relative_error: one standard error of its log; correlation: of the first two names'
    log estimates, by the linearisation.
    """

    names: tuple
    direction: tuple
    moves: tuple
    values: tuple
    curvature: float
    exponents: tuple
    value: float
    relative_error: float
    correlation: float

    @property
    def is_sum(self) -> bool:
        """Whether the fixed combination is, to first order, the parameters' sum."""
        units = {PARAMETER_SPECS[name].unit for name in self.names}
        shares = np.array(self.values) / sum(self.values)
        return len(units) == 1 and bool(np.allclose(self.exponents, shares, atol=1e-2))

    def fixed(self) -> str:
        """Return what the record fixes of these parameters, with its 95 % half width."""
        symbols = [PARAMETER_SPECS[name].symbol for name in self.names]
        half = 100 * math.expm1(stats.norm.ppf(0.5 + CONFIDENCE / 2) * self.relative_error)
        if self.is_sum:
            return (f'their sum {" + ".join(symbols)} = {sum(self.values):.6g} '
                    f'{PARAMETER_SPECS[self.names[0]].unit} is identified, to +-{half:.2g} % '
                    '(95 %)')
        product = ' '.join(f'{s}^{a:.3g}' for s, a in zip(symbols, self.exponents))
        return f'the combination {product} = {self.value:.6g} is, to +-{half:.2g} % (95 %)'

    def note(self) -> str:
        """Return the note: not separately identified, and what is."""
        symbols = [PARAMETER_SPECS[name].symbol for name in self.names]
        if len(self.names) == 1:
            return (f'{self.names[0]} is not identifiable from this record: within its '
                    f'would-be interval the residuals bend off the linear change '
                    f'{self.curvature:.3g} times over, so no interval holds; the fit kept its '
                    'start value')
        moves = ' together with '.join(
            f'{symbol} by {d:+.3g} %' for symbol, d in zip(symbols, self.moves))
        return (f'{" and ".join(self.names)} are not separately identified from this record '
                f'(correlation {self.correlation:+.6f}): {self.fixed()}, how they split is '
                f'not: changing {moves} (or any multiple) moves the residuals only along a '
                f'curved valley (at the edge of its would-be interval, {self.curvature:.3g} '
                'times off the linear change), so none of them has an interval, and the fit '
                'kept the split of the start values (measured one of them? give it, and fit '
                'the others)')

    def at(self, values: dict) -> 'Unidentified':
        """Return it with the values of its parameters from values ({name: value})."""
        group = np.array([values[name] for name in self.names], float)
        return replace(self, values=tuple(float(v) for v in group),
                       value=float(np.prod(group ** np.array(self.exponents))))


def unidentified_directions(residuals: Callable, x: np.ndarray, at_x: np.ndarray,
                            jacobian: np.ndarray, names: Sequence[str], values: np.ndarray,
                            noise_rms: float) -> list:
    """Return the Unidentified directions of the log parameters x (two runs per one tested).

    jacobian: of residuals at x (at_x: there); values: the parameters there; noise_rms: of
    the residuals the noise alone leaves. Each direction v_k of the SVD of J, singular value
    s_k, would get the half width w = q noise_rms / s_k in the simultaneous 95 % region (q
    as simultaneous_intervals); the residuals at x +- w v_k give the quadratic part of the
    change over it. Where that is more than CURVATURE_LIMIT of the linear part, w s_k, the
    linearised interval does not describe the record along v_k. A direction J does not see
    at all (s_k next to nothing), or that it would give no interval anyway (w > log 2), is
    left to simultaneous_intervals; one fixed to within LINEAR_WIDTH is not stepped (no
    runs): it is straight over so short an interval.
    """
    m, n = jacobian.shape
    _, singular, vt = np.linalg.svd(jacobian, full_matrices=False)
    quantile = math.sqrt(n * float(stats.f.ppf(CONFIDENCE, n, m - n)))
    found = []
    for k in range(n):
        if singular[k] <= SINGULAR * singular[0]:
            continue
        width = quantile * noise_rms / singular[k]
        if not LINEAR_WIDTH < width <= math.log(2.0):  # linear, or no interval either way
            continue
        try:
            up, down = residuals(x + width * vt[k]), residuals(x - width * vt[k])
        except ParameterError:
            continue
        curvature = (float(np.linalg.norm((up + down - 2 * at_x) / 2))
                     / (width * singular[k]))
        if curvature > CURVATURE_LIMIT:
            found.append((vt[k], curvature))
    unidentified = []
    for direction, curvature in found:
        involved = np.abs(direction) > BLIND_COMPONENT
        columns = jacobian[:, involved]
        _, group_singular, group_vt = np.linalg.svd(columns, full_matrices=False)
        strong = group_vt[0] * np.sign(np.sum(group_vt[0]))
        exponents = strong / np.sum(strong)
        # The standard error of log prod p^a, a = strong / sum(strong): the strong
        # direction's coordinate z, over sum(strong), with z's error noise_rms / s_0.
        error = noise_rms / group_singular[0] / abs(float(np.sum(strong)))
        covariance = np.linalg.pinv(columns.T @ columns)
        scale = np.sqrt(np.abs(np.diag(covariance)))
        correlation = (float(covariance[0, 1] / (scale[0] * scale[1]))
                       if covariance.shape[0] > 1 else math.nan)
        group_values = np.asarray(values, float)[involved]
        unidentified.append(Unidentified(
            tuple(str(name) for name in np.array(names)[involved]),
            tuple(float(d) for d in direction), tuple(float(d) for d in direction[involved]),
            tuple(float(v) for v in group_values), curvature,
            tuple(float(a) for a in exponents),
            float(np.prod(group_values ** exponents)), error, correlation))
    return unidentified


def identified_basis(unidentified: Sequence[Unidentified], n: int) -> np.ndarray:
    """Return an orthonormal basis (n x k) of the directions orthogonal to the unidentified."""
    if not unidentified:
        return np.eye(n)
    loose = np.array([u.direction for u in unidentified]).T
    complete, _ = np.linalg.qr(np.column_stack((loose, np.eye(n))))
    return complete[:, len(unidentified):n]
