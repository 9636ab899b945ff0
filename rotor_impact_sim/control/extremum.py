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
"""

import math


class ExtremumSeeker:
    """Two-point perturbation extremum seeking on a cost read at the end of each half period.

    initial, amplitude, step, lower, upper in the clearance's unit (m); half_period in s.
    """

    def __init__(self, initial, amplitude, half_period, step, lower, upper):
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
        self.restart()

    def _clamp(self, value):
        return min(max(value, self.lower), self.upper)

    def restart(self, center=None):
        """Start perturbing afresh (keeps the center unless given): after a gap or a reset."""
        if center is not None:
            self.center = self._clamp(float(center))
        self.sign = 1
        self._half_end = None
        self._previous_cost = None
        self.last_slope = math.nan  # relative slope of the last estimate (dimensionless)
        self.estimates = 0

    @property
    def target(self):
        """The clearance to command now: center +/- amplitude."""
        return self.center + self.sign * self.amplitude

    def update(self, t, cost):
        """Advance to time t [s] with the current cost (None: not measurable); return target.

        At the end of each half period the cost is taken as that half's; a half without a
        cost breaks the pair (the next slope needs two measured halves in a row).
        """
        if self._half_end is None:
            self._half_end = t + self.half_period
            return self.target
        if t < self._half_end:
            return self.target
        if t > self._half_end + self.half_period:
            # A gap of more than a half period (no samples): this half is not comparable with
            # the last, so start the pairing again from here.
            self._previous_cost = None
            self._half_end = t
        if cost is None or not math.isfinite(cost) or cost < 0.0:
            self._previous_cost = None
        else:
            previous = self._previous_cost
            if previous is not None and max(cost, previous) > 0.0:
                slope = self.sign * (cost - previous) / max(cost, previous)
                self.center = self._clamp(self.center - self.step * slope)
                self.last_slope = slope
                self.estimates += 1
            self._previous_cost = cost
        self.sign = -self.sign
        self._half_end += self.half_period
        return self.target
