"""Wall-clock supervision of the incoming states, and the states it reports.

When states stop arriving, simulated time stops with them, so the watchdog runs on the wall
clock: after hold_after [s] of silence the last command is held, after timeout [s] the safe
clearance is commanded, and the next state resumes control.
"""

from typing import Optional

# Watchdog states, also the controller's reported activity when not running.
WAITING = 'waiting'  # no state received yet
RUNNING = 'running'
HOLDING = 'holding'  # states stopped arriving: the last command is held
SAFE = 'safe'  # states stopped for longer than the timeout: the safe clearance is commanded
PAUSED = 'paused'  # states and simulated time stopped together: the clearances are left alone


class Watchdog:
    """Wall-clock supervision of the incoming states: waiting, running, holding, safe.

    hold_after, timeout [s]: silence after which it reports holding (the last command is
    kept) and safe (the safe clearance is commanded). feed() after holding or safe resumes.
    """

    def __init__(self, hold_after: float, timeout: float) -> None:
        self.hold_after = float(hold_after)
        self.timeout = float(timeout)
        self.last_arrival: Optional[float] = None
        self.state = WAITING

    def feed(self, wall: float) -> bool:
        """Note a state arriving at wall time [s]; return True if that ends a silence (resume)."""
        resumed = self.state in (HOLDING, SAFE)
        self.last_arrival = wall
        self.state = RUNNING
        return resumed

    def check(self, wall: float) -> str:
        """Return the state at wall time [s] (moves to holding / safe as the silence grows)."""
        if self.last_arrival is None:
            return self.state
        silence = wall - self.last_arrival
        if silence >= self.timeout:
            self.state = SAFE
        elif silence >= self.hold_after:
            self.state = HOLDING
        return self.state
