"""What the controller measures: the excitation frequency and a sliding peak-to-peak.

Both work on samples (t [s], value) in the order they arrive, in any unit of the value, and
know nothing about ROS or the model.
"""

from collections import deque
import math


class FrequencyEstimator:
    """Excitation frequency [rad/s] from the zero crossings of the baseplate displacement.

    A zero crossing is located by linear interpolation between the two samples around it. It
    counts only once the signal has gone on to beyond +/- hysteresis x its recent amplitude
    (a Schmitt trigger: noise around zero cannot add crossings); the amplitude is the peak of
    |value| decaying with envelope_time [s]. The estimate is pi x n / (time spanned by n
    half-periods) over the last `half_periods` accepted crossings (n even, so that an offset
    which makes alternate half-periods unequal cancels). It is None before two half-periods,
    while the amplitude is below min_amplitude, and once no crossing has come for three times
    the last half-period; then the crossings are forgotten, so that a fresh estimate
    does not average across the gap. On exact signals a step in omega is fully seen after
    half_periods / 2 + 1 periods.
    """

    def __init__(self, half_periods=4, hysteresis=0.1, min_amplitude=1e-5, envelope_time=1.0):
        if not (isinstance(half_periods, int) and half_periods >= 2 and half_periods % 2 == 0):
            raise ValueError(f'half_periods must be an even integer >= 2, got {half_periods!r}')
        if not 0.0 <= hysteresis < 1.0:
            raise ValueError(f'hysteresis must be in [0, 1), got {hysteresis!r}')
        if not (min_amplitude > 0.0 and envelope_time > 0.0):
            raise ValueError('min_amplitude and envelope_time must be > 0')
        self.half_periods = half_periods
        self.hysteresis = hysteresis
        self.min_amplitude = min_amplitude
        self.envelope_time = envelope_time
        self.reset()

    def reset(self):
        """Forget everything (e.g. after the time base restarted)."""
        self._crossings = deque(maxlen=self.half_periods + 1)
        self._previous = None  # (t, value)
        self._side = 0  # +1 / -1: the side of the last threshold passed; 0 = none yet
        self._candidate = {1: None, -1: None}  # latest zero crossing upward / downward [s]
        self.envelope = 0.0
        self.last_time = None

    def update(self, t, value):
        """Take one sample; return True if it completed a crossing."""
        accepted = False
        if self._previous is not None:
            t_previous, previous = self._previous
            dt = t - t_previous
            if dt <= 0.0:
                return False  # a repeated or older sample adds nothing
            self.envelope *= math.exp(-dt / self.envelope_time)
            if previous < 0.0 <= value or previous > 0.0 >= value:
                direction = 1 if value > previous else -1
                self._candidate[direction] = t_previous + dt * previous / (previous - value)
        self.envelope = max(self.envelope, abs(value))
        threshold = self.hysteresis * self.envelope
        for side in (1, -1):
            if side * value > threshold and self._side != side:
                crossing = self._candidate[side]
                if crossing is not None and self.envelope >= self.min_amplitude:
                    self._crossings.append(crossing)
                    accepted = True
                self._candidate = {1: None, -1: None}
                self._side = side
        self._previous = (t, value)
        self.last_time = t
        return accepted

    def estimate(self, t=None):
        """Return omega [rad/s] at time t (default: the last sample), or None (see class)."""
        if t is None:
            t = self.last_time
        crossings = self._crossings
        if len(crossings) < 3 or self.envelope < self.min_amplitude:
            return None
        if t - crossings[-1] > 3.0 * (crossings[-1] - crossings[-2]):
            self._crossings.clear()
            return None
        count = len(crossings) - 1
        if count % 2:
            count -= 1
        span = crossings[-1] - crossings[-1 - count]
        return math.pi * count / span if span > 0.0 else None


class SlidingPeakToPeak:
    """max - min of a signal over the last `window` [s], updated sample by sample in O(1).

    value() is None until the samples cover a whole window.
    """

    def __init__(self, window):
        if not window > 0.0:
            raise ValueError(f'window must be > 0 s, got {window!r}')
        self.window = float(window)
        self.reset()

    def reset(self):
        """Forget every sample."""
        self._maxima = deque()  # (t, value), values decreasing
        self._minima = deque()  # (t, value), values increasing
        self._first = None
        self._last = None

    def add(self, t, value):
        """Take one sample at time t [s]; samples must come in time order."""
        if self._last is not None and t <= self._last:
            return
        if self._first is None:
            self._first = t
        self._last = t
        while self._maxima and self._maxima[-1][1] <= value:
            self._maxima.pop()
        self._maxima.append((t, value))
        while self._minima and self._minima[-1][1] >= value:
            self._minima.pop()
        self._minima.append((t, value))
        oldest = t - self.window
        while self._maxima[0][0] < oldest:
            self._maxima.popleft()
        while self._minima[0][0] < oldest:
            self._minima.popleft()

    @property
    def full(self):
        """True once the samples span a whole window."""
        return self._first is not None and self._last - self._first >= self.window * (1 - 1e-9)

    def value(self):
        """Return max - min over the last window, or None if it is not covered yet."""
        if not self.full:
            return None
        return self._maxima[0][1] - self._minima[0][1]
