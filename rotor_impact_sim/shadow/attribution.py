"""Which parameter changed, and to what: the innovations refitted, one candidate at a time.

After an alarm the shadow replays a window of the measurements it kept (from its estimate of
the change time to some time after the alarm) through its own observer, with one candidate
parameter moved, and finds the value that minimises the sum of squared innovations over the
window. The candidate whose best value explains the innovations best (the lowest residual sum
of squares, i.e. the largest generalised likelihood ratio against the unchanged model under
white innovations of known variance) is named, with that value.

This is the regression of the innovation window on the prediction's sensitivity to each
candidate, carried to convergence: the sensitivities of an impacting motion hold only over
small changes (an impact a fraction of a millisecond earlier changes all that follows), so the
fit evaluates the integrator at each trial value instead of extrapolating a finite-difference
slope; a coarse grid over the candidate's range first, then a bounded scalar search around the
best grid point.

The candidates are the faults the shadow is asked to tell apart; each has a range and the
form its estimate is reported in:

- upper_clearance / lower_clearance: a stop worn or shifted, an offset [m] added to the
  clearance the machine reports;
- suspension_stiffness (k_1), impact_mass (m_t): a factor on the model's value;
- coupling_damping (b_t): a value [N s/m] (the model's may be 0).
"""

from dataclasses import dataclass
import math
from typing import Callable, Tuple

import numpy as np
from scipy import optimize

from ..core.model import I_BT, I_C1, I_C2, I_K1, I_MT

OFFSET = 'offset'  # the estimate is added to the reported value
FACTOR = 'factor'  # the estimate multiplies the model's value
VALUE = 'value'  # the estimate replaces the model's value
GRID_POINTS = 9  # coarse grid over a candidate's range before the local search
SEARCH_EVALUATIONS = 12  # at most, for the bounded search around the best grid point


@dataclass(frozen=True)
class Candidate:
    """One parameter the attribution may name: where it lives and how it may move."""

    name: str  # the model parameter's name
    packed_index: int  # its index in ModelParameters.to_array()
    form: str  # OFFSET, FACTOR or VALUE
    low: float  # range of the offset [m], factor [1] or value (in the parameter's unit)
    high: float
    unit: str

    def packed_value(self, nominal: float, change: float) -> float:
        """Return the parameter's value in the packed array for a trial change."""
        if self.form == OFFSET:
            return nominal + change
        if self.form == FACTOR:
            return nominal * change
        return change

    def unchanged(self, nominal: float) -> float:
        """Return the change that leaves the parameter as the model has it."""
        return {OFFSET: 0.0, FACTOR: 1.0}.get(self.form, nominal)


CANDIDATES = (
    Candidate('upper_clearance', I_C1, OFFSET, -2e-3, 2e-3, 'm'),
    Candidate('lower_clearance', I_C2, OFFSET, -2e-3, 2e-3, 'm'),
    Candidate('suspension_stiffness', I_K1, FACTOR, 0.8, 1.2, ''),
    Candidate('coupling_damping', I_BT, VALUE, 0.0, 200.0, 'N s/m'),
    Candidate('impact_mass', I_MT, FACTOR, 0.8, 1.2, ''),
)


@dataclass(frozen=True)
class Attribution:
    """The outcome: the candidate named, its change and new value, and how well each fitted.

    change: the offset [m], factor or value found (Candidate.form); new_value: the parameter's
    value that implies (for a clearance, the reported clearance plus the offset, at the window's
    end); fits: (name, change, residual sum of squares [m^2]) of every candidate;
    unchanged_rss [m^2]: the residual of the model as it is.
    """

    parameter: str
    form: str
    change: float
    new_value: float
    fits: Tuple[Tuple[str, float, float], ...]
    unchanged_rss: float

    def describe(self) -> str:
        """Return the estimate in words, e.g. 'suspension_stiffness x 0.950 (1.43e+06)'."""
        if self.form == OFFSET:
            return (f'{self.parameter} {self.change * 1e3:+.3f} mm '
                    f'(now {self.new_value * 1e3:.3f} mm)')
        if self.form == FACTOR:
            return f'{self.parameter} x {self.change:.3f} (now {self.new_value:.4g})'
        return f'{self.parameter} = {self.new_value:.4g}'


def attribute(residual: Callable[[int, float], float], nominal: np.ndarray,
              candidates: Tuple[Candidate, ...] = CANDIDATES) -> Attribution:
    """Name the candidate whose best value minimises residual(packed_index, packed_value).

    residual replays the window with one packed parameter set to a value and returns the sum of
    squared innovations [m^2]; nominal is the packed parameter array the model runs with.
    """
    unchanged_rss = residual(candidates[0].packed_index,
                             float(nominal[candidates[0].packed_index]))
    fits = []
    for candidate in candidates:
        base = float(nominal[candidate.packed_index])

        def cost(change, candidate=candidate, base=base):
            return residual(candidate.packed_index, candidate.packed_value(base, change))

        grid = np.linspace(candidate.low, candidate.high, GRID_POINTS)
        values = np.array([cost(change) for change in grid])
        best = int(np.argmin(values))
        low = grid[max(best - 1, 0)]
        high = grid[min(best + 1, GRID_POINTS - 1)]
        search = optimize.minimize_scalar(
            cost, bounds=(low, high), method='bounded',
            options={'maxiter': SEARCH_EVALUATIONS, 'xatol': 1e-4 * (high - low)})
        change, rss = (float(search.x), float(search.fun)) if search.fun < values[best] else (
            float(grid[best]), float(values[best]))
        fits.append((candidate.name, change, rss))
    index = int(np.argmin([rss for _, _, rss in fits]))
    winner = candidates[index]
    change = fits[index][1]
    new_value = winner.packed_value(float(nominal[winner.packed_index]), change)
    if not math.isfinite(new_value):
        raise ValueError(f'attribution found no finite value for {winner.name}')
    return Attribution(winner.name, winner.form, change, new_value, tuple(fits),
                       unchanged_rss)
