"""Whether the clearances reported in force are the ones this controller commanded.

The controller rate-limits each command from the one before, which it takes to be in force.
Nothing tells it when a command is refused: a simulator with a lower max_clearance refuses
every command above it with a warning in its own log, and another node may command the
stops too. The simulator reports the clearances in force on clearance/state at each change
and once a second; a report that is neither the latest command nor one sent shortly before it
says the commands are not what sets the stops.

Times are the caller's clock [s] (the node's steady clock), clearances [m]. No ROS here.
"""

from collections import deque
from typing import Deque, Tuple

from .command_shaper import as_pair, Clearance, Pair

REPORT_LAG = 1.0  # s: a report may still show a command sent this long before it
TOLERANCE = 1e-9  # m: the commands' resolution (the node rounds them to it)
STRIKES = 2  # disagreeing reports in a row that make a mismatch: one may be a stale sample


class InForceCheck:
    """Compare each clearance/state report with the commands sent before it."""

    def __init__(self, lag: float = REPORT_LAG, tolerance: float = TOLERANCE) -> None:
        if not lag > 0.0 or not tolerance >= 0.0:
            raise ValueError(f'need lag > 0 s and tolerance >= 0 m, got {lag!r}, {tolerance!r}')
        self.lag = float(lag)
        self.tolerance = float(tolerance)
        # (time, (c_1, c_2)), oldest first; the latest is always kept
        self._sent: Deque[Tuple[float, Pair]] = deque()
        self._strikes = 0
        self.mismatches = 0  # reports that were found to disagree, since the start

    def sent(self, now: float, clearance: Clearance) -> None:
        """Note a command (c_1, c_2) (or one value for both) sent at now."""
        self._sent.append((float(now), as_pair(clearance)))
        self._forget(now)

    def reset(self) -> None:
        """Forget the commands: the next report is taken as it comes (a new position)."""
        self._sent.clear()
        self._strikes = 0

    def agrees(self, now: float, clearance: Clearance) -> bool:
        """Take a report of the clearances in force at now; False if the commands are not.

        False once STRIKES reports in a row were neither the latest command nor one sent
        within lag before the report; the count then starts again. Before any command there is
        nothing to disagree with.
        """
        self._forget(now)
        reported = as_pair(clearance)
        if not self._sent or any(self._close(reported, pair) for _, pair in self._sent):
            self._strikes = 0
            return True
        self._strikes += 1
        if self._strikes < STRIKES:
            return True
        self._strikes = 0
        self.mismatches += 1
        return False

    def is_latest(self, clearance: Clearance) -> bool:
        """Whether clearance (c_1, c_2) is the latest command sent, to the tolerance."""
        return bool(self._sent) and self._close(as_pair(clearance), self._sent[-1][1])

    def _close(self, a: Pair, b: Pair) -> bool:
        return all(abs(x - y) <= self.tolerance for x, y in zip(a, b))

    def _forget(self, now: float) -> None:
        while len(self._sent) > 1 and self._sent[0][0] < now - self.lag:
            self._sent.popleft()
