"""Model-free extremum seeking: find the clearance of least casing p2p by trying.

A two-point (square-wave) perturbation: the clearance is center + a and center - a in turn,
each for half_period [s]; at the end of each half the cost (the casing p2p over a window that
ends there, measured by the caller) is read, and two consecutive halves give the slope
estimate (J(+) - J(-)) / (2a). The center moves against it by step x (J(+) - J(-)) / max(J(+),
J(-)): the relative difference, so that neither the cost's unit nor its scale (unknown on a
machine nobody has modelled) sets the gain, and a move is at most `step` [m]. A steady drift
of the cost (omega ramping) enters consecutive halves with alternating signs and cancels over
two of them.

Why a square wave rather than the textbook sinusoid with a high-pass filter and demodulation:
the cost is a windowed max - min, which reacts to a clearance change only after the
mechanical transient and the window have passed. Holding each side for a half period and
reading the cost at its end measures each side cleanly, with half_period > window + transient.

The opening scan: the impact regimes are multi-stable, so a seeker started at one clearance
can settle on a poor branch that its small probes never leave, and where it ends depends on
where it began. So it first tries each clearance of a fixed grid (`scan`, from the open end
toward the closed one), each for a half period, reads each one's cost the same way, and
starts seeking from the best. It does that again after every restart (a gap in the samples,
a reset): what it learnt belonged to another state of the machine. Where it starts is then
the grid's doing, not the initial clearance's.
"""

import math
from typing import List, Optional, Sequence, Tuple


def scan_levels(top: float, spacing: float, lower: float) -> Tuple[float, ...]:
    """Return the opening scan's clearances: top, top - spacing, ... down to lower [m].

    None (an empty scan) when spacing is 0.
    """
    if spacing <= 0.0 or top < lower:
        return ()  # the rounding allowance below must not put a level under lower
    count = int(math.floor((top - lower) / spacing + 1e-9)) + 1
    return tuple(top - k * spacing for k in range(max(count, 0)))


class ExtremumSeeker:
    """Two-point perturbation extremum seeking on a cost read at the end of each half period.

    initial, amplitude, step, lower, upper in the clearance's unit (m); half_period in s;
    scan: the clearances tried first, in order (see the module docstring; empty: none).
    """

    def __init__(self, initial: float, amplitude: float, half_period: float, step: float,
                 lower: float, upper: float, scan: Sequence[float] = ()) -> None:
        if not (amplitude > 0.0 and half_period > 0.0 and step >= 0.0):
            raise ValueError('need amplitude > 0, half_period > 0 and step >= 0, got '
                             f'{amplitude!r}, {half_period!r}, {step!r}')
        if not upper - lower > 2.0 * amplitude:
            raise ValueError(f'the range [{lower!r}, {upper!r}] must be wider than twice the '
                             f'amplitude {amplitude!r}')
        self.amplitude = float(amplitude)
        self.half_period = float(half_period)
        self.step = float(step)
        self.lower = float(lower) + self.amplitude
        self.upper = float(upper) - self.amplitude
        self.center = self._clamp(float(initial))
        self.scan = tuple(min(max(float(level), float(lower)), float(upper)) for level in scan)
        self.restart()

    def _clamp(self, value: float) -> float:
        return min(max(value, self.lower), self.upper)

    def restart(self, center: Optional[float] = None) -> None:
        """Start afresh, with the scan if there is one (keeps the center unless given).

        After a gap or a reset.
        """
        if center is not None:
            self.center = self._clamp(float(center))
        self._scan_left = list(self.scan)
        self._scan_costs: List[Tuple[float, float]] = []  # (cost, clearance) of each level
        self.sign = 1
        self._half_end: Optional[float] = None
        self._previous_cost: Optional[float] = None
        self.last_slope = math.nan  # relative slope of the last estimate (dimensionless)
        self.estimates = 0

    @property
    def scanning(self) -> bool:
        """Whether the opening scan is still under way."""
        return bool(self._scan_left)

    @property
    def target(self) -> float:
        """The clearance to command now: the scan's level, or center +/- amplitude."""
        if self._scan_left:
            return self._scan_left[0]
        return self.center + self.sign * self.amplitude

    def update(self, t: float, cost: Optional[float]) -> float:
        """Advance to time t [s] with the current cost (None: not measurable); return target.

        At the end of each half period the cost is taken as that half's; a half without a
        cost breaks the pair (the next slope needs two measured halves in a row).
        """
        half_end = self._half_end
        if half_end is None:
            self._half_end = t + self.half_period
            return self.target
        if t < half_end:
            return self.target
        if t > half_end + self.half_period:
            # A gap of more than a half period (no samples): this half is not comparable with
            # the last, so start the pairing again from here.
            self._previous_cost = None
            half_end = t
        measured = cost if cost is not None and math.isfinite(cost) and cost >= 0.0 else None
        if self._scan_left:
            self._scan_step(measured)
        else:
            if measured is None:
                self._previous_cost = None
            else:
                previous = self._previous_cost
                if previous is not None and max(measured, previous) > 0.0:
                    slope = self.sign * (measured - previous) / max(measured, previous)
                    self.center = self._clamp(self.center - self.step * slope)
                    self.last_slope = slope
                    self.estimates += 1
                self._previous_cost = measured
            self.sign = -self.sign
        self._half_end = half_end + self.half_period
        return self.target

    def _scan_step(self, cost: Optional[float]) -> None:
        """End one level of the scan with its cost (None: not measured)."""
        level = self._scan_left.pop(0)
        if cost is not None:
            self._scan_costs.append((cost, level))
        if not self._scan_left and self._scan_costs:
            self.center = self._clamp(min(self._scan_costs)[1])
