"""The refinement's constants (RefinerSettings), and the bound on a probe's cost they give.

SteadyRefiner (refine.py) searches around the scheduled pair with these; the controller
node's refinement.* parameters are the fields whose defaults REFINER_DEFAULTS holds, the rest
comes from the actuator's settings. bound() is how long a probe can leave the machine on a
violent branch (see refine.py, "Coexisting solutions and hysteresis"). Times in s, clearances
in m.
"""

from dataclasses import dataclass
from typing import List

# The probes of a round, (stop index, sign): c_1 +/-, c_2 +/- (bound() counts them).
DIRECTIONS = ((0, 1), (0, -1), (1, 1), (1, -1))


@dataclass(frozen=True)
class RefinerSettings:
    """The search's constants (see refine.py); lower/upper: the actuator's range [m]."""

    settle_time: float = 20.0
    omega_band: float = 1.0
    step: float = 1e-3
    min_step: float = 5e-4
    transient: float = 0.5
    window: float = 2.0
    margin: float = 0.03
    lost_ratio: float = 1.3
    max_escapes: int = 3
    scan_step: float = 1e-3  # 0: no scan
    scan_to: float = 8e-3
    lower: float = 0.001
    upper: float = 0.05
    # The stops count as at a pair within this [m]: the actuator's deadband, which keeps a
    # wandering scheduled pair from being taken up exactly.
    tolerance: float = 2e-4

    def bound(self, max_rate: float) -> float:
        """Return the longest time [s] a probe can leave the machine on a worse branch.

        Per event: the rest of the scan (or of a round, at most five probes), a confirmation,
        the escape's two stays and its return, each a move across the actuator's range at
        max_rate [m/s], a transient and a window; there are at most max_escapes + 1 such
        events per visit to a steady omega.
        """
        move = (self.upper - self.lower) / max_rate
        probe = move + self.transient + self.window
        return (max(2 * len(self.scan_levels()), len(DIRECTIONS) + 1) + 4) * probe

    def scan_levels(self) -> List[float]:
        """Return the clearances [m] of the scan: lower + scan_step ... scan_to."""
        levels = []
        if self.scan_step > 0.0:
            level = self.lower + self.scan_step
            while level <= self.scan_to + 1e-12:
                levels.append(level)
                level += self.scan_step
        return levels


REFINER_DEFAULTS = RefinerSettings()  # the node's refinement.* defaults are these
