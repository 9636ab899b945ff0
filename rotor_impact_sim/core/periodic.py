"""Tasks run at rates of their own on one thread, against a clock; no ROS.

The simulator sends its low-rate views of the latest state (the scene, the casing p2p) from a
thread of their own rather than from rclpy timers: beside the runner's 1-kHz thread, each
wake-up of the node's executor costs about 1 ms of CPU, a plain sleep a small fraction of
that. The clock is injected (core.realtime.MonotonicClock, or a fake one in the tests).

A task at rate f [Hz] is due every 1 / f from when it was set; after a stall (a slow task, a
busy machine) it runs once and is next due a period later, never in a burst to catch up.
Rate 0 stops it. Rates may change from any thread; the change takes effect from then on.
"""

import math
import threading
from typing import Callable, Protocol

IDLE_WAIT = 0.5  # s between looks when no task is due (a change of rate wakes the loop sooner)


class Clock(Protocol):
    """What the tasks and the real-time runner need of a clock; times in s.

    core.realtime.MonotonicClock is one; the tests use fake ones.
    """

    def now(self) -> float:
        """Return the current time."""

    def wait_until(self, deadline: float) -> None:
        """Return at deadline, or sooner after wake()."""

    def wake(self) -> None:
        """End a wait_until() now."""


class PeriodicTasks:
    """Named callbacks at their rates; run() loops in the caller's thread until stop()."""

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        # name -> [period [s], next due time [s], callback]
        self._tasks: dict[str, list] = {}
        self._stopping = False

    def set_rate(self, name: str, rate: float, callback: Callable[[], None]) -> None:
        """Run callback `rate` times a second from now on; rate 0 stops it."""
        if not (math.isfinite(rate) and rate >= 0.0):
            raise ValueError(f'rate of {name} must be finite and >= 0 Hz, got {rate!r}')
        with self._lock:
            if rate == 0.0:
                self._tasks.pop(name, None)
            else:
                self._tasks[name] = [1.0 / rate, self._clock.now() + 1.0 / rate, callback]
        self._clock.wake()

    def run_due(self) -> None:
        """Run every task that is due, then wait until the next one is."""
        now = self._clock.now()
        with self._lock:
            due = [task for task in self._tasks.values() if task[1] <= now]
            for task in due:
                following = task[1] + task[0]
                task[1] = following if following > now else now + task[0]
        for _, _, callback in due:
            callback()
        with self._lock:
            wake = min((task[1] for task in self._tasks.values()),
                       default=self._clock.now() + IDLE_WAIT)
        if not self._stopping:
            self._clock.wait_until(wake)

    def run(self) -> None:
        """Run the tasks until stop()."""
        while not self._stopping:
            self.run_due()

    def stop(self) -> None:
        """Make run() return soon (within one wait)."""
        self._stopping = True
        self._clock.wake()
