"""The actuator model of one stop: limits, deadband (hysteresis) and a maximum rate of change.

Every target the controller computes passes a CommandShaper per stop before it is commanded:
it is clamped to [lower, upper], taken up only if it differs from the one being approached by
more than the deadband [m] (so a wandering target cannot make the stops chatter), and
approached at most at max_rate [m/s].
"""

import math
from typing import Optional, Sequence, Tuple, Union

import numpy as np

Pair = Tuple[float, float]  # (c_1, c_2) [m]: the upper and the lower stop
Clearance = Union[float, Sequence[float], np.ndarray]  # a pair, or one value for both stops


class CommandShaper:
    """The actuator model: limits, deadband (hysteresis) and a maximum rate of change."""

    def __init__(self, lower: float, upper: float, max_rate: float, deadband: float,
                 position: Optional[float] = None) -> None:
        self.lower = float(lower)
        self.upper = float(upper)
        self.max_rate = float(max_rate)
        self.deadband = float(deadband)
        self.reset(position)

    def reset(self, position: Optional[float] = None) -> None:
        """Put the actuator at position [m] (None: unknown, the first target is taken as is)."""
        self.position: Optional[float] = None if position is None else self.clamp(position)
        self.goal: Optional[float] = self.position

    def clamp(self, value: float) -> float:
        """Return value limited to [lower, upper]."""
        return min(max(float(value), self.lower), self.upper)

    def update(self, target: float, dt: float) -> float:
        """Move toward target [m] for dt [s]; return the new position [m]."""
        target = self.clamp(target)
        if self.position is None or self.goal is None:
            self.position = self.goal = target
            return target
        if abs(target - self.goal) > self.deadband:
            self.goal = target
        largest = self.max_rate * max(dt, 0.0)
        remaining = self.goal - self.position
        if abs(remaining) <= largest:
            self.position = self.goal  # exactly, not within rounding
        else:
            self.position += math.copysign(largest, remaining)
        return self.position


def as_pair(value: Clearance) -> Pair:
    """Return (c_1, c_2) [m] from a pair (tuple, list, array) or one value for both stops."""
    if isinstance(value, (int, float)):
        return float(value), float(value)
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        return float(array), float(array)
    upper, lower = array
    return float(upper), float(lower)
