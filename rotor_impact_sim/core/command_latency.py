"""How long a clearance command takes to be in force after the state it answers; no ROS.

A clearance command may name the state it answers (its stamp). The runner remembers each
handed-over tick's deadline and measures, per command, the wall-clock time from that deadline
to the moment the new clearances are in the Simulation, and in simulated time how much later
than the stamp they start acting (at least one tick: the runner integrates a tick ahead).
Median and p99 are per report period (exact, from the period's samples); the run's p99 is
read from a histogram of LATENCY_BIN-wide bins up to 0.1 s (beyond: the largest latency), so
it is exact to a bin however long the run.
"""

from collections import deque
from typing import Sequence

STAMP_MEMORY = 4096  # handed-over ticks remembered for matching a command to its state
LATENCY_BIN = 5e-5  # s: the run's command latencies are counted in bins this wide ...
LATENCY_BINS = 2000  # ... up to 0.1 s, for an exact-to-a-bin p99 over the whole run


class CommandLatency:
    """Latency from a handed-over state to the command that answers it being in force."""

    def __init__(self) -> None:
        # (stamp [ns], deadline [s]) of the latest handed-over ticks
        self._deadlines: deque[tuple[int, float]] = deque(maxlen=STAMP_MEMORY)
        self._period: list[float] = []  # s (clock), deadline -> in force, this period
        # s (simulated), stamp -> the command acts, this period
        self._effect_delay: list[float] = []
        self._histogram = [0] * (LATENCY_BINS + 1)  # whole run; the last bin: beyond
        self._max = 0.0
        self.unmatched = 0  # commands whose state is not remembered (total)

    def published(self, stamp_ns: int, deadline: float) -> None:
        """Remember that the state stamped stamp_ns was due at deadline."""
        self._deadlines.append((stamp_ns, deadline))

    def forget_states(self) -> None:
        """Forget the remembered states (after a reset their stamps repeat)."""
        self._deadlines.clear()

    def applied(self, answered_ns: int, now: float, sim_time: float) -> None:
        """Count a command answering the state answered_ns [ns], in force at now / sim_time."""
        deadline = next((wall for stamp, wall in reversed(self._deadlines)
                         if stamp == answered_ns), None)
        if deadline is None:
            self.unmatched += 1
            return
        latency = now - deadline
        self._period.append(latency)
        self._effect_delay.append(sim_time - answered_ns * 1e-9)
        self._histogram[min(max(int(latency / LATENCY_BIN), 0), LATENCY_BINS)] += 1
        self._max = max(self._max, latency)

    def report(self) -> dict[str, float]:
        """Statistics of this period and of the run; starts a new period."""
        period = sorted(self._period)
        delay = sorted(self._effect_delay)
        self._period, self._effect_delay = [], []
        return {'count': len(period), 'p50': quantile(period, 0.5),
                'p99': quantile(period, 0.99), 'max': period[-1] if period else 0.0,
                'effect_delay_p99': quantile(delay, 0.99), 'unmatched_total': self.unmatched,
                'count_total': sum(self._histogram),
                'p99_total': self._histogram_quantile(0.99), 'max_total': self._max}

    def _histogram_quantile(self, fraction: float) -> float:
        """Return the upper edge [s] of the quantile's bin (the max beyond the last bin)."""
        total = sum(self._histogram)
        if total == 0:
            return 0.0
        running = 0
        for index, count in enumerate(self._histogram[:-1]):
            running += count
            if running >= fraction * total:
                return (index + 1) * LATENCY_BIN
        return self._max


def quantile(ordered: Sequence[float], fraction: float) -> float:
    """Return the fraction-quantile of a sorted list (the sample at or above it); 0 if empty."""
    if not ordered:
        return 0.0
    return ordered[min(len(ordered) - 1, int(fraction * len(ordered)))]
