"""Where the plant's resonance really is: a shift of the schedule's omega axis, from the casing.

The schedule is computed for a model; a plant with another suspension stiffness, damper or
mass has its resonance elsewhere (k_1 +10 %: 103.5 -> 108.6 rad/s), and a schedule read at
the measured omega then sets the one-sided pair in the wrong place. The schedule file also
holds, per entry, the casing p2p of the model without stop contact (no_stop_casing_p2p, from
rest at constant omega, for every entry). Where the model's pair leaves the body free
(entries without impacts), the casing's measured p2p is the plant's free response. Below a
resonance the model's free p2p rises steeply with omega (stiffness-controlled: 1.8 -> 18.5
mm over 60-108 rad/s for the default parameters), so a measured p2p p at omega reads as the
model's omega_p = P^-1(p) on that rising branch (omega_p may lie beyond the free entries,
where the schedule sets impacts: a plant with its resonance lower answers at 90 rad/s what
the model would at 95), and

    shift = omega - omega_p    (> 0: the plant responds like the model at a lower omega,
                                i.e. its resonance is higher)

Only rising branches are read: above the resonance (156-190 rad/s) the free p2p is ten
times flatter (1.7 -> 0.9 mm) and depends more on the other parameters than on where the
resonance is (k_1 +10 % reads there as -10 rad/s, the wrong sign).

One parameter, from a measurement the controller has anyway (casing p2p, omega from the
baseplate): the schedule is read at omega - shift. The measured shift is low-pass filtered
(time_constant), taken only where it means something (below) and bounded (max_shift). It
is applied once settled (it has moved by less than half the deadzone, at least SETTLED, for
a time_constant) and only beyond the deadzone, so that the model's own plant keeps the
schedule as it is.
Settled first, because applying it moves where the schedule is read: a plant whose
resonance is 5 rad/s lower gets, at 90 rad/s, the model's 95-rad/s pair, which impacts and
ends the free response the estimate comes from; applied while still converging, it would
stop short of the shift.

A measurement counts only if the body is free in the model where the schedule is read (the
entries around omega - shift have no impacts) and, over the whole p2p window before it, the
clearances did not move and omega stayed within omega_band; p outside the rising branch's
range says only that the plant is outside the model's range, and is not used.
"""

import math
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from .command_shaper import Pair
from .schedule import free_between, Values

SETTLED = 0.1  # rad/s: the least change that counts as not settled (deadzone 0 still settles)


class ResonanceShiftEstimator:
    """The shift [rad/s] of the plant's omega axis against the schedule's model.

    omegas [rad/s], free_p2p [m]: the schedule's entries and the model's casing p2p without
    stop contact there; free: per entry, True where the model's pair leaves the body free (no
    impacts).
    window [s]: the p2p window the measurements come from; time_constant [s], max_shift,
    deadzone and omega_band [rad/s]: see the module docstring.
    """

    def __init__(self, omegas: Values, free_p2p: Values, free: Union[Sequence[bool], np.ndarray],
                 window: float, time_constant: float, max_shift: float, deadzone: float,
                 omega_band: float) -> None:
        self.omegas = np.asarray(omegas, dtype=float)
        self.free_p2p = np.asarray(free_p2p, dtype=float)
        self.free = np.asarray(free, dtype=bool)
        self.window = float(window)
        self.time_constant = float(time_constant)
        self.max_shift = float(max_shift)
        self.deadzone = float(deadzone)
        self.omega_band = float(omega_band)
        self.branches = _rising_branches(self.free_p2p)
        self.estimate = 0.0
        self.shift = 0.0  # applied [rad/s]
        self.updates = 0
        # converged: the estimate has moved by less than SETTLED over a time_constant (finer
        # than the settling that applies it: within half the deadzone).
        self.converged = False
        # (t [s], estimate [rad/s]) it has stayed near since
        self._settling: Tuple[Optional[float], float] = (None, 0.0)
        self._converging: Tuple[Optional[float], float] = (None, 0.0)  # the same, to SETTLED
        self.restart()

    def restart(self) -> None:
        """Forget the conditions of the current window (not the estimate): time restarted."""
        self._last_time: Optional[float] = None
        # (t [s], omega [rad/s]) since which omega stayed in the band
        self._anchor: Optional[Tuple[float, float]] = None
        self._moved_at: Optional[float] = None  # t [s] the clearances last moved
        self._position: Optional[Pair] = None
        self._settling = (None, self.estimate)
        self._converging = (None, self.estimate)

    def update(self, t: float, omega: float, p2p: Optional[float],
               position: Optional[Pair]) -> float:
        """Take omega [rad/s], the casing p2p [m] over the window and the clearances at t [s].

        position None: the stops are not known yet, and nothing is measured. Returns the shift
        to apply [rad/s].
        """
        dt = 0.0 if self._last_time is None else max(t - self._last_time, 0.0)
        self._last_time = t
        moved_at = self._moved_at
        if moved_at is None or position != self._position:
            self._position, self._moved_at = position, t
            moved_at = t
        anchor = self._anchor
        if anchor is None or abs(omega - anchor[1]) > self.omega_band:
            anchor = self._anchor = (t, omega)
        measured = self._measure(omega, p2p)
        steady = (position is not None and t - moved_at >= self.window
                  and t - anchor[0] >= self.window)
        if measured is not None and steady and dt > 0.0:
            gain = 1.0 - math.exp(-dt / self.time_constant)
            self.estimate += gain * (measured - self.estimate)
            self.estimate = min(max(self.estimate, -self.max_shift), self.max_shift)
            self.updates += 1
        since, near = self._settling
        if since is None or abs(self.estimate - near) > max(0.5 * self.deadzone, SETTLED):
            self._settling = (t, self.estimate)
        elif t - since >= self.time_constant:
            self.shift = self.estimate if abs(self.estimate) > self.deadzone else 0.0
        since, near = self._converging
        if since is None or abs(self.estimate - near) > SETTLED:
            self._converging = (t, self.estimate)
            self.converged = False
        elif t - since >= self.time_constant:
            self.converged = True
        return self.shift

    def measures_at(self, omega: float) -> bool:
        """Whether a p2p at omega [rad/s] would count (the model's body free where read)."""
        return self._free_at(omega - self.shift)

    def _measure(self, omega: float, p2p: Optional[float]) -> Optional[float]:
        """Return the shift p2p says at omega, or None where it says nothing."""
        if p2p is None or not math.isfinite(p2p):
            return None
        model_omega = omega - self.shift
        if not self._free_at(model_omega):
            return None
        for low, high in self.branches:
            if not self.omegas[low] <= model_omega <= self.omegas[high]:
                continue
            omegas = self.omegas[low:high + 1]
            values = self.free_p2p[low:high + 1]
            if not values.min() <= p2p <= values.max():
                return None
            return omega - float(np.interp(p2p, values, omegas))
        return None

    def _free_at(self, omega: float) -> bool:
        """Return True if the entries the schedule is read from at omega leave the body free."""
        return free_between(self.omegas, self.free, omega)


def _rising_branches(values: np.ndarray) -> List[Tuple[int, int]]:
    """Return [(first, last) entry index] of the runs over which values rise strictly.

    Non-finite values break runs; runs of one entry are dropped (no slope to read).
    """
    branches: List[Tuple[int, int]] = []
    first = 0
    for index in range(1, values.size + 1):
        if index == values.size or not values[index] > values[index - 1]:
            if index - 1 > first and np.all(np.isfinite(values[first:index])):
                branches.append((first, index - 1))
            first = index
    return branches
