"""When the controller node sends a clearance command, and whether the commands are in force.

No ROS here: CommandOutput says which command to publish (a changed one, an unchanged one every
repeat_period [s], or one forced), rounded to COMMAND_RESOLUTION, and keeps what was sent and
what clearance/state reported, for control.in_force's check and the diagnostics. Times are the
node's wall clock [s], clearances (c_1, c_2) [m].
"""

import math
from typing import Dict, List, Optional, Sequence

from rotor_impact_sim.control.command_shaper import Pair
from rotor_impact_sim.control.in_force import InForceCheck

COMMAND_RESOLUTION = 1e-9  # m; smaller changes of the command are not published
COMMAND_DECIMALS = 9  # decimals of a metre kept in a command: COMMAND_RESOLUTION


class CommandOutput:
    """What goes out on clearance/command, and what came back on clearance/state."""

    def __init__(self, repeat_period: float, every_update: bool) -> None:
        self.repeat_period = repeat_period  # s between repeats of an unchanged command
        self.every_update = every_update  # publish at every control update, changed or not
        self.last_published: Optional[Pair] = None
        self.last_publish_wall: Optional[float] = None
        self.published = 0
        self.in_force = InForceCheck()
        self.reported: Optional[Pair] = None  # (c_1, c_2) [m] of the latest clearance/state
        self.commands_in_force = True  # the latest reports agreed with the commands

    def due(self, now: float, value: Sequence[float], force: bool = False) -> Optional[Pair]:
        """Return value rounded to the resolution if it is to be published now, else None."""
        changed = (self.last_published is None
                   or max(abs(a - b) for a, b in zip(value, self.last_published))
                   > COMMAND_RESOLUTION)
        repeat = (self.last_publish_wall is None
                  or now - self.last_publish_wall >= self.repeat_period)
        if not (changed or repeat or force):
            return None
        # To the resolution: rate-limited steps leave float noise (0.014000000000000002 m).
        upper, lower = (round(c, COMMAND_DECIMALS) for c in value)
        return upper, lower

    def sent(self, now: float, value: Pair) -> None:
        """Note that value (from due()) was published at now."""
        self.last_published = value
        self.last_publish_wall = now
        self.published += 1
        self.in_force.sent(now, value)

    def agrees(self, now: float, reported: Pair) -> bool:
        """Take a clearance/state report; False if it says the commands are not in force.

        After False the caller continues from the reported clearances and calls restart().
        """
        self.reported = reported
        if self.in_force.agrees(now, reported):
            self.commands_in_force |= self.in_force.is_latest(reported)
            return True
        self.commands_in_force = False
        return False

    def mismatch(self, reported: Pair, others: List[str]) -> str:
        """Return the warning of a report that disagrees; others: other nodes commanding."""
        commanded = self.last_published or (math.nan, math.nan)
        also = f' (clearance/command is also published by {", ".join(others)})' if others else ''
        return (f'clearance/state reports c_1 = {reported[0]!r} m, c_2 = {reported[1]!r} m in '
                f'force, not the commanded {commanded[0]!r} m, {commanded[1]!r} m: the simulator '
                "refuses the commands (is its max_clearance below this controller's?) or another "
                f'node commands it{also}; continuing from the clearances in force '
                f'({self.in_force.mismatches} times so far)')

    def restart(self) -> None:
        """Forget the commands sent: the stops are where the last report says."""
        self.in_force.reset()

    def values(self) -> Dict[str, object]:
        """Return the diagnostics' values of the commands (SI units), in their order."""
        published = self.last_published or (math.nan, math.nan)
        reported = self.reported or (math.nan, math.nan)
        return {'last_command_upper_m': published[0], 'last_command_lower_m': published[1],
                'clearance_mismatches': self.in_force.mismatches,
                'commands_in_force': self.commands_in_force,
                'reported_upper_m': reported[0], 'reported_lower_m': reported[1]}
