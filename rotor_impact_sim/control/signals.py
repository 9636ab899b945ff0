"""What the controller measures: the excitation frequency and the peak-to-peak of a signal.

Each works on samples (t [s], value) in the order they arrive, in any unit of the value, and
knows nothing about ROS or the model.
"""

from collections import deque
import math
from typing import Deque, Dict, List, Optional, Tuple


# Trusted estimates remembered, for the one from before the latest period (3 crossings).
REFERENCES = 4


class FrequencyEstimator:
    """Excitation frequency [rad/s] from the zero crossings of the baseplate displacement.

    A zero crossing is located between the two samples around it: by the cubic through both
    values and rates when the rates are given (the baseplate's velocity is published with its
    displacement; 0.01 rad of error across a gap of 2 rad of phase), else linearly (0.017 rad
    of error at 1 rad). It counts only once the signal has gone on to beyond +/- hysteresis x
    its recent amplitude (a Schmitt trigger: noise around zero cannot add crossings); the
    amplitude is the peak of |value| decaying with envelope_time [s].

    Each accepted crossing gets a half-period index k. The estimate is pi x (k_last - k_first)
    / (t_last - t_first) over the last `half_periods` half-periods (an even count where it can
    be, so that an offset which makes alternate half-periods unequal cancels).

    Missing samples (a busy machine drops states) must neither fake a crossing nor lose the
    count. A crossing between two samples further apart than max_phase_step [rad] of the
    estimate (default 2 with rates, 1 without) is not located at all. The next crossing then
    gets the index that the estimate predicts, with the parity its direction demands, if the
    prediction is within phase_tolerance half-periods and at most max_skip half-periods ahead
    (before the history is trusted, a sample pair more than 1.5 nominal sample periods apart
    is not used for a crossing);
    otherwise (crossings missed for too long, noise, a big step of omega) the history starts
    afresh (a "break"). A history gives an estimate (is trusted) once it spans two periods with
    every crossing within 5 % of a half-period of the line through the ends of the crossings
    in its direction. The estimate is
    also None while the amplitude is below min_amplitude and once no crossing has come for
    three half-periods (then the history is forgotten).

    On exact signals a step of omega by less than about 30 % is fully seen after
    half_periods / 2 + 1 periods; a larger one breaks the history, and two periods later the
    estimate is back.

    A step is reported sooner, from the last period alone: the three latest crossings, one
    after the other with none missed, whose two half-periods agree to 5 %. A period more than
    step_threshold (relative) but less than a factor 2 off the trusted estimate from before it
    began (made at most step_memory [s] before) starts a step: from then on the latest such
    period is the estimate, until the history holds only crossings from after the step's
    first period (and is trusted), or step_memory has passed. On exact signals a step of
    100 -> 130 or 135 -> 105 rad/s is then seen to 1 % within 0.05-0.09 s, against
    0.12-0.17 s by the history alone, and a step that leaves the history whole is not
    averaged with the omega before it, however long the history.
    The checks are for spurious crossings, which come in quick succession near a true one
    (unequal halves, or a frequency many times too high); an offset of the signal makes the
    halves unequal too, and then steps are seen only by the history. Single periods are as
    noisy as the crossings: with noise above about 15 % of the amplitude on the signal they
    can be 10-20 % off, where the history gives none (step_threshold = 0: steps are seen by
    the history alone). The ramps the controller meets change omega by 0.1 % per period, far
    below the threshold.
    """

    def __init__(self, half_periods: int = 4, hysteresis: float = 0.1,
                 min_amplitude: float = 1e-5, envelope_time: float = 1.0,
                 max_phase_step: Optional[float] = None, phase_tolerance: float = 0.25,
                 max_skip: int = 8, step_threshold: float = 0.1,
                 step_memory: float = 1.0) -> None:
        if not (isinstance(half_periods, int) and half_periods >= 2 and half_periods % 2 == 0):
            raise ValueError(f'half_periods must be an even integer >= 2, got {half_periods!r}')
        if not 0.0 <= hysteresis < 1.0:
            raise ValueError(f'hysteresis must be in [0, 1), got {hysteresis!r}')
        if not (min_amplitude > 0.0 and envelope_time > 0.0):
            raise ValueError('min_amplitude and envelope_time must be > 0')
        if not ((max_phase_step is None or max_phase_step > 0.0) and 0.0 < phase_tolerance < 0.5
                and max_skip >= 1):
            raise ValueError('need max_phase_step > 0, 0 < phase_tolerance < 0.5, max_skip >= 1')
        if not (0.0 <= step_threshold < 1.0 and step_memory >= 0.0):
            raise ValueError('need 0 <= step_threshold < 1 and step_memory >= 0 s')
        self.half_periods = half_periods
        self.hysteresis = hysteresis
        self.min_amplitude = min_amplitude
        self.envelope_time = envelope_time
        self.max_phase_step = max_phase_step
        self.phase_tolerance = phase_tolerance
        self.max_skip = max_skip
        self.step_threshold = step_threshold
        self.step_memory = step_memory
        self.reset()

    def reset(self) -> None:
        """Forget everything (e.g. after the time base restarted)."""
        # (crossing time [s], half-period index, direction +1 / -1)
        self._history: Deque[Tuple[float, int, int]] = deque()
        self._trusted = False
        self._previous: Optional[Tuple[float, float, Optional[float]]] = None  # (t, value, rate)
        self._side = 0  # +1 / -1: the side of the last threshold passed; 0 = none yet
        # latest zero crossing upward / downward [s]
        self._candidate: Dict[int, Optional[float]] = {1: None, -1: None}
        self._nominal_dt = math.inf  # smallest sample spacing seen [s]
        # latest crossings [s], one after the other, none missed
        self._run: Deque[float] = deque(maxlen=3)
        # (crossing [s], omega [rad/s]): the latest trusted estimates, outside steps
        self._references: Deque[Tuple[float, float]] = deque(maxlen=REFERENCES)
        # omega [rad/s] after a step the history has not caught up with; the two times below
        # are those of the step while it is set
        self._step: Optional[float] = None
        self._step_time = 0.0  # s: the crossing that ended the period self._step is from
        self._step_since = 0.0  # s: the first crossing of the period that showed the step
        self.envelope = 0.0
        self.last_time: Optional[float] = None
        self.breaks = 0  # histories started afresh
        self.bridged = 0  # crossings placed across missed ones

    def update(self, t: float, value: float, rate: Optional[float] = None) -> bool:
        """Take one sample (value, and its rate of change if known); True if a crossing ended."""
        accepted = False
        if self._previous is not None:
            t_previous, previous, previous_rate = self._previous
            dt = t - t_previous
            if dt <= 0.0:
                return False  # a repeated or older sample adds nothing
            self._nominal_dt = min(self._nominal_dt, dt)
            self.envelope *= math.exp(-dt / self.envelope_time)
            if previous < 0.0 <= value or previous > 0.0 >= value:
                direction = 1 if value > previous else -1
                current = self._current()
                with_rates = rate is not None and previous_rate is not None
                largest = self.max_phase_step or (2.0 if with_rates else 1.0)
                if (current * dt > largest if current is not None
                        else dt > 1.5 * self._nominal_dt):
                    self._candidate[direction] = None  # its time is unknown: skip it
                elif rate is not None and previous_rate is not None:
                    self._candidate[direction] = t_previous + dt * hermite_root(
                        previous, previous_rate * dt, value, rate * dt)
                else:
                    self._candidate[direction] = (t_previous
                                                  + dt * previous / (previous - value))
        self.envelope = max(self.envelope, abs(value))
        threshold = self.hysteresis * self.envelope
        for side in (1, -1):
            if side * value > threshold and self._side != side:
                crossing = self._candidate[side]
                if crossing is not None and self.envelope >= self.min_amplitude:
                    self._accept(crossing, side)
                    accepted = True
                else:
                    self._run.clear()
                self._candidate = {1: None, -1: None}
                self._side = side
        self._previous = (t, value, rate)
        self.last_time = t
        return accepted

    def _accept(self, crossing: float, direction: int) -> None:
        history = self._history
        if history:
            t_last, k_last, direction_last = history[-1]
            step: Optional[int] = None
            omega = self._provisional()
            if history[-1][1] - history[0][1] < 2:
                # No full period yet (a single half-period is biased by an offset): the next
                # crossing in the other direction is the next half-period, by definition.
                if direction != direction_last:
                    step = 1
            elif omega is not None:  # None: crossings at one instant, no period to predict by
                # Predicted from the last crossing in the same direction where there is one:
                # an offset shifts upward and downward crossings apart, not a whole period.
                same = [(t, k) for t, k, d in history if d == direction]
                t_ref, k_ref = same[-1] if same else (t_last, k_last)
                ahead = (crossing - t_ref) * omega / math.pi
                step = int(round(ahead))
                if step % 2 != (0 if same else 1):
                    step += 1 if ahead > step else -1  # the parity the direction demands
                step -= k_last - k_ref
                if not (1 <= step <= self.max_skip
                        and abs(ahead - (step + k_last - k_ref)) <= self.phase_tolerance):
                    step = None
            if step is None:
                self.breaks += 1
                history.clear()
                self._trusted = False
            else:
                self.bridged += step > 1
                history.append((crossing, k_last + step, direction))
                while history[-1][1] - history[0][1] > self.half_periods:
                    history.popleft()
        if not history:
            history.append((crossing, 0, direction))
        if not self._trusted:
            self._trusted = self._straight()
        self._run.append(crossing)
        self._follow_step(crossing)

    def _last_period(self) -> Optional[float]:
        """Return omega [rad/s] from the latest period if its two halves agree, else None."""
        if len(self._run) < 3:
            return None
        first, second = self._run[1] - self._run[0], self._run[2] - self._run[1]
        if min(first, second) <= 0.0 or abs(first / second - 1.0) > 0.05:
            return None
        return 2.0 * math.pi / (first + second)

    def _reference_before(self, t: float) -> Optional[Tuple[float, float]]:
        """Return the latest trusted (crossing [s], omega) from before t, or None."""
        earlier = [reference for reference in self._references if reference[0] < t]
        return earlier[-1] if earlier else None

    def _follow_step(self, crossing: float) -> None:
        """Start, follow or end a step of omega at an accepted crossing (see the class)."""
        period = self._last_period()
        # The estimate from before the period began: later ones hold part of it already.
        reference = self._reference_before(self._run[0]) if period is not None else None
        ratio = None
        if period is not None and reference is not None:
            ratio = period / reference[1]
            if not 0.5 < ratio < 2.0:
                ratio = period = None
        if self._step is not None:
            if period is not None:
                self._step, self._step_time = period, crossing
            caught_up = self._trusted and self._history[0][0] >= self._step_since
            if caught_up or crossing - self._step_since > self.step_memory:
                self._step = None
        elif (ratio is not None and reference is not None and self.step_threshold > 0.0
              and crossing - reference[0] <= self.step_memory
              and abs(ratio - 1.0) > self.step_threshold):
            self._step, self._step_time, self._step_since = period, crossing, self._run[0]
        if self._step is None:
            trusted = self._current()
            if trusted is not None:
                self._references.append((crossing, trusted))

    def _straight(self) -> bool:
        """Tell whether the history is two periods long and regular.

        Regular: each crossing lies within 5 % of a half-period on the line through the ends
        of its direction's crossings, the two lines have the same slope to 5 %, and they are
        less than 0.4 half-periods out of step (an offset of the signal moves the upward and
        the downward crossings apart by 2 asin(offset / amplitude) / omega).
        """
        history = self._history
        if history[-1][1] - history[0][1] < 4:
            return False
        lines: List[Tuple[float, int, float]] = []
        for direction in (1, -1):
            own = [(t, k) for t, k, d in history if d == direction]
            if len(own) < 2:
                return False
            (t_first, k_first), (t_last, k_last) = own[0], own[-1]
            if t_last <= t_first:
                return False
            half = (t_last - t_first) / (k_last - k_first)
            if any(abs(t - t_first - (k - k_first) * half) > 0.05 * half for t, k in own):
                return False
            lines.append((t_first, k_first, half))
        (t_up, k_up, half_up), (t_down, k_down, half_down) = lines
        if abs(half_up / half_down - 1.0) > 0.05:
            return False
        out_of_step = t_down - (t_up + (k_down - k_up) * half_up)
        return abs(out_of_step) < 0.4 * half_up

    def _current(self) -> Optional[float]:
        """Return the estimate of a trusted history (no staleness check), or None."""
        return self._provisional() if self._trusted else None

    def _provisional(self) -> Optional[float]:
        """Return the estimate from the history so far, trusted or not, or None."""
        history = self._history
        if len(history) < 2:
            return None
        t_last, k_last, _ = history[-1]
        first: Optional[Tuple[float, int]] = None
        for t, k, _ in history:  # oldest first: the longest even span, else the longest
            span = k_last - k
            if span >= 2 and span % 2 == 0:
                first = (t, k)
                break
        if first is None:
            first = history[0][0], history[0][1]
        if k_last == first[1] or t_last <= first[0]:
            return None
        return math.pi * (k_last - first[1]) / (t_last - first[0])

    def estimate(self, t: Optional[float] = None) -> Optional[float]:
        """Return omega [rad/s] at time t (default: the last sample), or None (see class)."""
        if t is None:
            t = self.last_time
        if t is None or self.envelope < self.min_amplitude:  # t None: no sample yet
            return None
        if self._step is not None and t - self._step_time <= 3.0 * math.pi / self._step:
            return self._step
        if not self._trusted:
            return None
        omega = self._provisional()
        if omega is None or t - self._history[-1][0] > 3.0 * math.pi / omega:
            self._history.clear()
            self._trusted = False
            return None
        return omega


def hermite_root(y0: float, slope0: float, y1: float, slope1: float,
                 iterations: int = 20) -> float:
    """Return s in [0, 1] where the cubic Hermite through (0, y0), (1, y1) crosses zero.

    slope0, slope1: the derivatives with respect to s (rate x interval). y0 and y1 must not
    have the same sign. Newton steps from the linear guess, kept inside a shrinking bracket.
    """
    lo, hi = 0.0, 1.0
    f_lo = y0
    s = y0 / (y0 - y1) if y0 != y1 else 0.5
    for _ in range(iterations):
        s2 = s * s
        s3 = s2 * s
        f = ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * slope0
             + (-2 * s3 + 3 * s2) * y1 + (s3 - s2) * slope1)
        if f == 0.0:
            return s
        if (f < 0.0) == (f_lo < 0.0):
            lo, f_lo = s, f
        else:
            hi = s
        derivative = ((6 * s2 - 6 * s) * y0 + (3 * s2 - 4 * s + 1) * slope0
                      + (-6 * s2 + 6 * s) * y1 + (3 * s2 - 2 * s) * slope1)
        step = s - f / derivative if derivative != 0.0 else 0.5 * (lo + hi)
        s = step if lo < step < hi else 0.5 * (lo + hi)
        if hi - lo < 1e-12:
            break
    return s


# The span of every casing peak-to-peak the twin publishes, reports and scores.
P2P_WINDOW = 1.0  # s


class SlidingPeakToPeak:
    """max - min of a signal over the last `window` [s], updated sample by sample in O(1).

    value() is None until the samples cover a whole window.
    """

    def __init__(self, window: float) -> None:
        if not window > 0.0:
            raise ValueError(f'window must be > 0 s, got {window!r}')
        self.window = float(window)
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self._maxima: Deque[Tuple[float, float]] = deque()  # (t, value), values decreasing
        self._minima: Deque[Tuple[float, float]] = deque()  # (t, value), values increasing
        self._first: Optional[float] = None
        self._last: Optional[float] = None

    def add(self, t: float, value: float) -> None:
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
    def full(self) -> bool:
        """True once the samples span a whole window."""
        first, last = self._first, self._last
        return first is not None and last is not None and last - first >= self.window * (1 - 1e-9)

    def value(self) -> Optional[float]:
        """Return max - min over the last window, or None if it is not covered yet."""
        if not self.full:
            return None
        return self._maxima[0][1] - self._minima[0][1]


class WindowPeakToPeak:
    """max - min of a signal over one window [start, start + window] [s], its running value.

    The running value can only grow as the window fills: a caller comparing it with a bound
    may stop as soon as it passes.
    """

    def __init__(self, start: float, window: float) -> None:
        self.start = start
        self.end = start + window
        self.high = -math.inf
        self.low = math.inf

    def add(self, t: float, value: float) -> None:
        """Take one sample at time t [s]; samples outside the window are left out."""
        if self.start <= t <= self.end + 1e-9:
            self.high = max(self.high, value)
            self.low = min(self.low, value)

    def running(self) -> float:
        """Return max - min of the samples so far (0 before the first)."""
        return self.high - self.low if self.high >= self.low else 0.0

    def done(self, t: float) -> bool:
        """Whether the window has ended at t [s], with at least one sample in it."""
        return t >= self.end - 1e-9 and self.high >= self.low
