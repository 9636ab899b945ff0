"""A machine's states, one topic at a time, made into the Shadow's samples: node and bag alike.

The shadow node and `analyze shadow` both hand every state they get to one Follower, which
groups them by stamp and feeds the Shadow; so a shadow following a replay of a bag and the
offline command on that bag drive the same core with the same samples.

A sample is fed as soon as its three states (baseplate, rotor, casing) are in. When a stamp
completes, the stamps before it still waiting are fed first, without the states they miss
(lost on the way). Each topic arrives in the order of its stamps (one publisher on a reliable
topic; a bag in its log order), so the samples fed, and their order, depend only on which
states arrived, not on how the three topics interleave. A stamp that waits longer than
`patience` [s] of newer stamps is fed as it is: a topic the machine does not publish at all
must not hold every sample back. Clearances apply from the next sample fed.

Simulated time going back by more than RESTART_JUMP (a simulator reset or restarted, a replay
started again) begins the shadow afresh: the alarm is cleared and it settles again.
"""

import math
from typing import Callable, Optional

from .tracker import AttributionJob, Shadow, ShadowStatus

BASEPLATE = 'baseplate'
ROTOR = 'rotor'
CASING = 'casing'
PARTS = (BASEPLATE, ROTOR, CASING)
RESTART_JUMP = 1.0  # s: a stamp this far before the last one taken is a new run
NANOSECONDS = 1e-9  # s per ns


class Follower:
    """Feed a Shadow from states given one at a time (module docstring). SI units, ns stamps."""

    def __init__(self, shadow: Shadow, patience: float = 0.5,
                 on_restart: Optional[Callable[[float], None]] = None):
        if not (math.isfinite(patience) and patience > 0.0):
            raise ValueError(f'patience must be a positive number of seconds, got {patience!r}')
        self.shadow = shadow
        self.patience_ns = int(round(patience / NANOSECONDS))
        self.on_restart = on_restart
        self._waiting = {}  # stamp [ns] -> [baseplate, rotor, casing], None until it arrives
        self._newest = None  # the newest stamp given [ns]
        self.samples = 0  # fed
        self.incomplete = 0  # of them, fed without some state
        self.restarts = 0

    def state(self, part: str, stamp_ns: int, position: float,
              velocity: Optional[float] = None) -> int:
        """Take one state of a part (PARTS; positions in m or rad, velocities per s): fed count.

        A value that is not finite is a state not received (a sensor fault is not a motion).
        """
        index = PARTS.index(part)
        values = (position, velocity)
        needed = values[:1] if part == CASING else values
        if not all(v is not None and math.isfinite(v) for v in needed):
            return 0
        if self._newest is not None and self.shadow.t - stamp_ns * NANOSECONDS > RESTART_JUMP:
            self._restart(stamp_ns)
        entry = self._waiting.get(stamp_ns)
        if entry is None:
            entry = self._waiting[stamp_ns] = [None, None, None]
        entry[index] = position if part == CASING else values
        if self._newest is None or stamp_ns > self._newest:
            self._newest = stamp_ns
        fed = 0
        if None not in entry:
            fed += self._feed_through(stamp_ns)
        overdue = self._newest - self.patience_ns
        if self._waiting and min(self._waiting) < overdue:
            fed += self._feed_through(max(s for s in self._waiting if s < overdue))
        return fed

    def clearances(self, upper: float, lower: float) -> None:
        """Take the clearances c_1, c_2 [m] the machine reports (ValueError if unusable)."""
        self.shadow.set_clearances(upper, lower)

    def take_job(self) -> Optional[AttributionJob]:
        """Return the attribution due (to run, then Shadow.take_attribution), or None."""
        job, self.shadow.pending_attribution = self.shadow.pending_attribution, None
        return job

    def _feed_through(self, last_ns: int) -> int:
        """Feed every waiting stamp up to last_ns, in order; return how many."""
        stamps = sorted(s for s in self._waiting if s <= last_ns)
        for stamp in stamps:
            baseplate, rotor, casing = self._waiting.pop(stamp)
            self.incomplete += None in (baseplate, rotor, casing)
            self.shadow.feed(stamp * NANOSECONDS, baseplate=baseplate, rotor=rotor,
                             casing=casing)
            self.samples += 1
        return len(stamps)

    def _restart(self, stamp_ns: int) -> None:
        self.restarts += 1
        self._waiting.clear()
        self._newest = None
        self.shadow.rebase(self.shadow.params, t=-math.inf)
        if self.on_restart is not None:
            self.on_restart(stamp_ns * NANOSECONDS)


def status_values(status: ShadowStatus) -> dict:
    """Return the keys of a ShadowStatus as the node's diagnostics and analyze shadow give them.

    Times [s] are stamps, NaN before they exist; change and new_value as Attribution has them.
    """
    attribution = status.attribution
    return {'statistic': status.statistic, 'threshold': status.threshold,
            'detection_time_s': _or_nan(status.detection_time),
            'change_time_s': _or_nan(status.change_time),
            'parameter': '' if attribution is None else attribution.parameter,
            'change': math.nan if attribution is None else attribution.change,
            'new_value': math.nan if attribution is None else attribution.new_value,
            'estimate': '' if attribution is None else attribution.describe()}


def _or_nan(value: Optional[float]) -> float:
    return math.nan if value is None else value
