"""Running a Simulation against a clock: the tick schedule, its states and counters; no ROS.

`RealTimeRunner` owns a `Simulation` and hands each tick's sample (one row of
simulation.TICK_COLUMNS) to a callback; the simulator node publishes it. Everything about time
is here, with the clock injected, so the policies below are tested exactly with a fake clock.

Real-time pacing (real_time_factor > 0)
---------------------------------------
Tick k after the anchor (t0 wall, s0 simulated) is due at the deadline ``t0 + k / publish_rate``
and shows the simulated time ``s0 + real_time_factor * k / publish_rate``: deadlines are
absolute, so simulated time does not drift from the clock. Each tick is integrated first, then
the runner waits for its deadline and hands the sample over. The anchor moves only on start,
resume, reset and a change of real_time_factor or publish_rate (which continue from the last
deadline), so each of those continues seamlessly.

Falling behind: ticks whose deadlines have passed are skipped and counted, never handed over
late in a burst. The runner moves on to the next tick still in the future and integrates the
whole missed span in one go, so simulated time keeps up with the clock. A sample that is ready
only after its deadline goes out at once, alone; how late is the `lag`. If a sample is ready
more than LAG_LIMIT after its deadline, the time base is re-anchored at the present (a "slip":
simulated time falls behind the clock by that much, for good). The final tick of a run with a
duration is the one that reaches the duration: it is never skipped, so that the run ends there.
Published + skipped = ticks, always.

As fast as possible (real_time_factor 0): no waiting; a tick every 1 / publish_rate of
simulated time. publish_rate 0 hands nothing over and integrates in chunks of
UNPUBLISHED_CHUNK of simulated time (paced when real_time_factor > 0).

States
------
running, paused (no ticks; resume continues without a jump in simulated time), diverged (the
state left the physical range; nothing of it is handed over; reset recovers), finished (the
duration is reached) and failed (an internal error). Reset starts again at t = 0 from rest.
Changes of clearances, model parameters and the excitation profile take effect between two
integration chunks, from the current simulated time on.

Command latency: see core.command_latency.
"""

from dataclasses import fields, replace
import math
import threading
import time
import traceback
from typing import Callable, Literal, Optional

import numpy as np
from numpy.typing import NDArray

from .command_latency import CommandLatency, quantile
from .excitation import ExcitationProfile
from .parameters import ModelParameters
from .periodic import Clock
from .run_records import RunReport, RunSettings, TickCounters
from .simulation import IntegrationFailed, Simulation, SimulationDiverged, TICK

RUNNING = 'running'
PAUSED = 'paused'
DIVERGED = 'diverged'
FINISHED = 'finished'
FAILED = 'failed'

LAG_LIMIT = 0.1  # s; a sample ready later than this after its deadline re-anchors the time base
UNPUBLISHED_CHUNK = 0.01  # s of simulated time per integration chunk when publish_rate = 0
MAX_LOCKED_SPAN = 0.05  # s of simulated time integrated per hold of the lock, so that commands
# and parameter changes never wait long, even when a big span is caught up after a hiccup
IDLE_WAIT = 0.05  # s between looks while not running (a change wakes the runner sooner)
WAKE_SLICE = 0.02  # s, the longest a wait sleeps before it looks for a wake-up
DURATION_TOLERANCE = 1e-12  # s; a run this close to its duration has reached it
TICK_TOLERANCE = 1e-9  # of a tick: rounding, not a tick, when counting ticks to the duration


class MonotonicClock:
    """The real clock: monotonic seconds, and waits that wake() cuts short.

    A wait sleeps in slices of at most WAKE_SLICE and looks for a wake-up between them: on
    this kind of machine a plain sleep costs about half as much CPU as waiting on a
    threading.Event, and a thousand waits a second make that count.
    """

    def __init__(self) -> None:
        self._woken = False

    def now(self) -> float:
        """Seconds on the monotonic clock."""
        return time.monotonic()

    def wait_until(self, deadline: float) -> None:
        """Sleep until deadline [s], or until soon after wake() is called."""
        while not self._woken:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            time.sleep(min(remaining, WAKE_SLICE))
        self._woken = False

    def wake(self) -> None:
        """End the current (or the next) wait within WAKE_SLICE."""
        self._woken = True


class RealTimeRunner:
    """A Simulation paced against a clock, ticking a callback; see the module docstring.

    on_tick(sample) receives each tick's sample (a row of TICK_COLUMNS, reused: copy what
    is kept). on_notice(level, text) hears of slips ('warning'), divergence ('error'), the
    end ('info') and internal failures ('fatal'). on_pacing(paced) is called in the runner's
    thread before the first tick and whenever the run starts or stops waiting for deadlines
    (real_time_factor 0 is unpaced), so that a real-time thread can leave its policy while it
    never sleeps. Every method may be called from any thread; run() loops in the caller's
    thread until stop() or the end.
    """

    def __init__(self, simulation: Simulation, settings: RunSettings,
                 excitation: ExcitationProfile, on_tick: Callable[[NDArray[np.float64]], None],
                 on_notice: Callable[[str, str], None] = lambda level, text: None,
                 clock: Optional[Clock] = None, paused: bool = False,
                 on_pacing: Callable[[bool], None] = lambda paced: None) -> None:
        self._sim = simulation
        self._settings = settings
        self._excitation = excitation
        self._sim.apply_excitation(excitation)
        self._on_tick = on_tick
        self._on_notice = on_notice
        self._on_pacing = on_pacing
        self._paced: Optional[bool] = None  # whether the last tick waited for a deadline
        self._clock: Clock = clock or MonotonicClock()
        self._lock = threading.Lock()
        self._state = PAUSED if paused else RUNNING
        self._reason = ''
        self._stopping = False
        self._generation = 0  # incremented by every reset: a sample from before it is dropped
        # How the next tick re-anchors: None (it does not), 'now' or 'continue'.
        self._reanchor: Optional[Literal['now', 'continue']] = 'now'
        # Called (unlocked) before the first tick after resume.
        self._before_next_tick: Optional[Callable[[], None]] = None
        self._anchor = (0.0, 0.0)  # (clock, simulated time) of tick 0
        self._tick = 0  # index of the last tick accounted for since the anchor
        self._tick_time = simulation.t  # simulated time of that tick
        self._last_deadline: Optional[float] = None
        self._sample = np.empty(len(TICK))
        self._tally = _Tally()
        self._reported = (self._clock.now(), TickCounters())
        self._lag = self._lag_max = 0.0
        self._lateness: list[float] = []
        self._casing = [math.inf, -math.inf]
        self.latency = CommandLatency()

    # --- what others see ------------------------------------------------------------------
    @property
    def state(self) -> str:
        """running, paused, diverged, finished or failed."""
        return self._state

    @property
    def params(self) -> ModelParameters:
        """The model parameters in force."""
        return self._sim.params

    @property
    def settings(self) -> RunSettings:
        """The run settings in force."""
        return self._settings

    @property
    def counters(self) -> TickCounters:
        """The run's counts so far."""
        with self._lock:
            return self._tally.snapshot()

    def report(self) -> RunReport:
        """Snapshot of the run; the period values cover the time since the last report."""
        now = self._clock.now()
        with self._lock:
            previous_wall, previous = self._reported
            totals = self._tally.snapshot()
            self._reported = (now, totals)
            lateness = sorted(self._lateness)
            report = RunReport(
                state=self._state, reason=self._reason, sim_time=self._sim.t,
                params=self._sim.params, excitation=self._excitation,
                excitation_frequency=self._sim.excitation_frequency_now(),
                settings=self._settings, total=totals, period=totals.minus(previous),
                period_wall=now - previous_wall,
                lag=self._lag, lag_max=self._lag_max, lateness_p99=quantile(lateness, 0.99),
                casing_min=self._casing[0] if self._casing[0] <= self._casing[1] else math.nan,
                casing_max=self._casing[1] if self._casing[0] <= self._casing[1] else math.nan,
                latency=self.latency.report())
            self._lateness = []
            self._lag_max = 0.0
            self._casing = [math.inf, -math.inf]
        return report

    # --- changes ----------------------------------------------------------------------------
    def set_clearances(self, upper: float, lower: float,
                       answers_stamp_ns: Optional[int] = None) -> None:
        """Put c_1, c_2 [m] in force now (ParameterError if invalid; nothing changes then)."""
        with self._lock:
            in_force = self._sim.params
            if (upper, lower) != (in_force.upper_clearance, in_force.lower_clearance):
                self._sim.set_clearances(upper, lower)
            if answers_stamp_ns is not None:
                self.latency.applied(answers_stamp_ns, self._clock.now(), self._sim.t)

    def set_parameters(self, params: ModelParameters,
                       excitation: Optional[ExcitationProfile] = None) -> None:
        """Put model parameters (and an excitation profile) in force from now.

        gravity_reference moves the origin of the coordinates: a new one waits for reset().
        A new excitation_frequency without a profile applies to the constant profile only
        (ValueError under another one). A profile's times count from now.
        """
        with self._lock:
            running = self._sim.params.gravity_reference
            if params.gravity_reference != running:
                params = params.replace(gravity_reference=running)
            omega_changed = params.excitation_frequency != self._sim.params.excitation_frequency
            if excitation is None and omega_changed:
                excitation = replace(self._excitation, frequency=params.excitation_frequency)
                excitation.check_change_from(self._excitation)
            if params != self._sim.params:
                self._sim.set_parameters(params)
            if excitation is not None:
                self._excitation = excitation
                self._sim.apply_excitation(excitation)

    def check_settings(self, settings: RunSettings) -> None:
        """Refuse settings that would end the run the moment they took effect.

        A duration at or before the simulated time reached would end it at once: most likely a
        slip of the pen, and the rest of the run would be lost. Raises ValueError saying so.
        """
        with self._lock:
            now = self._sim.t
        if 0.0 < settings.duration <= now:
            raise ValueError(f'duration {settings.duration:g} s is already past: the simulated '
                             f'time is {now:.3f} s; set a later time, or 0 for no limit')

    def configure(self, settings: RunSettings) -> None:
        """Pace anew: the next tick continues from the last deadline at the new rate."""
        with self._lock:
            previous, self._settings = self._settings, settings
            if (settings.real_time_factor != previous.real_time_factor
                    or settings.publish_rate != previous.publish_rate):
                self._reanchor = self._reanchor or 'continue'
        self._clock.wake()

    def reset(self, params: ModelParameters, excitation: ExcitationProfile) -> str:
        """Start again at t = 0 from rest (clears a divergence; a paused run stays paused)."""
        with self._lock:
            self._sim.reset(params)
            self._excitation = excitation
            self._sim.apply_excitation(excitation)
            self._generation += 1
            self._tick_time = 0.0
            self._reanchor = 'now'
            self.latency.forget_states()
            if self._state in (DIVERGED, FAILED):
                self._state, self._reason = RUNNING, ''
            state = self._state
        self._clock.wake()
        return f"reset to t = 0 s ({state}, gravity_reference '{params.gravity_reference}')"

    def pause(self) -> tuple[bool, str]:
        """Pause; return (done, message)."""
        with self._lock:
            t = self._sim.t
            if self._state == RUNNING:
                self._state = PAUSED
                result = True, f'paused at t = {t:.6f} s'
            elif self._state == PAUSED:
                result = True, f'already paused at t = {t:.6f} s'
            else:
                result = False, f'cannot pause: {self._state}'
        self._clock.wake()
        return result

    def resume(self, before_first_tick: Optional[Callable[[], None]] = None) -> tuple[bool, str]:
        """Resume where the run stopped; return (done, message).

        before_first_tick, if given, runs in the runner's thread before the next tick (the
        node waits there for its subscribers to match); the time base starts after it.
        """
        with self._lock:
            t = self._sim.t
            if self._state == PAUSED:
                self._state = RUNNING
                self._reanchor = 'now'
                self._before_next_tick = before_first_tick
                result = True, f'resumed at t = {t:.6f} s'
            elif self._state == RUNNING:
                result = True, f'already running, t = {t:.6f} s'
            else:
                result = False, f'cannot resume: {self._state} {self._reason}'.strip()
        self._clock.wake()
        return result

    def stop(self) -> None:
        """Make run() return soon (within one wait)."""
        self._stopping = True
        self._clock.wake()

    # --- the loop ---------------------------------------------------------------------------
    def run(self) -> None:
        """Tick until stop(), the duration or a failure."""
        try:
            while not self._stopping and self._state not in (FINISHED, FAILED):
                self.step()
        except Exception:  # noqa: B902 -- reported, then the owner ends with an error
            with self._lock:
                self._state, self._reason = FAILED, 'internal error'
            self._on_notice('fatal', 'simulation failed:\n' + traceback.format_exc())

    def step(self) -> None:
        """One pass of the loop: one tick, or one idle wait while not running."""
        with self._lock:
            state = self._state
            gate, self._before_next_tick = self._before_next_tick, None
        if state != RUNNING:
            self._clock.wait_until(self._clock.now() + IDLE_WAIT)
            return
        if gate is not None:
            gate()
            with self._lock:
                self._reanchor = 'now'
        settings = self._settings
        if self._tick_time >= settings.limit - DURATION_TOLERANCE:
            self._finish()
            return
        publishing = settings.publish_rate > 0.0
        rtf = settings.real_time_factor
        if (rtf > 0.0) is not self._paced:
            self._paced = rtf > 0.0
            self._on_pacing(self._paced)
        if rtf == 0.0:
            span = 1.0 / settings.publish_rate if publishing else UNPUBLISHED_CHUNK
            period = 0.0
        else:
            period = 1.0 / settings.publish_rate if publishing else UNPUBLISHED_CHUNK / rtf
            span = rtf * period
        with self._lock:
            generation = self._generation
            target, deadline = self._plan(period, span, settings.limit)
        if not self._integrate(target, generation):
            return
        ready = self._clock.now()
        if deadline is not None and not self._wait_for(deadline, generation):
            return
        if self._hand_over(target, generation, deadline, publishing) and deadline is not None:
            late = ready - deadline
            if late > LAG_LIMIT:
                with self._lock:
                    self._tally.slips += 1
                    self._tally.slip_time += late
                    self._reanchor = 'now'
                self._on_notice('warning', (
                    f'integration fell {late:.3f} s behind the wall clock: time base '
                    f're-anchored (real_time_factor {rtf:g} is more than this machine '
                    'sustains here)'))

    def _plan(self, period: float, span: float, limit: float) -> tuple[float, Optional[float]]:
        """(target [s], deadline or None) of the next tick, skipping those past due (locked)."""
        now = self._clock.now()
        reanchor, self._reanchor = self._reanchor, None
        if reanchor is not None:
            # After a change of pace, go on from the last deadline if it is recent, so that
            # simulated time stays continuous with the clock; else from now.
            last = self._last_deadline
            if reanchor == 'continue' and last is not None and now - last < period:
                wall0 = last
            else:
                wall0 = now
            self._anchor, self._tick = (wall0, self._tick_time), 0
        wall0, sim0 = self._anchor
        due = self._tick + 1
        if period > 0.0 and wall0 + due * period < now:
            due = int(math.floor((now - wall0) / period)) + 1  # the next tick still ahead
        if math.isfinite(limit):  # the tick that reaches the duration is never skipped
            last_tick = math.ceil((limit - sim0) / span - TICK_TOLERANCE)
            due = min(due, max(self._tick + 1, last_tick))
        skipped = due - self._tick - 1
        if skipped:
            self._tally.skipped += skipped
            self._tick = due - 1
            self._tick_time = sim0 + (due - 1) * span
        target = min(sim0 + due * span, limit)
        return target, (wall0 + (target - sim0) * period / span if period > 0.0 else None)

    def _wait_for(self, deadline: float, generation: int) -> bool:
        """Wait for the deadline; False if the tick is not to be handed over now.

        A pause keeps the integrated tick: it goes out after the resume. A reset drops it.
        """
        while not self._stopping:
            if self._clock.now() >= deadline:
                return True
            self._clock.wait_until(deadline)
            with self._lock:
                if generation != self._generation or self._state != RUNNING:
                    return False
        return False

    def _integrate(self, target: float, generation: int) -> bool:
        """Integrate to target [s] in locked pieces; False if the tick is to be dropped.

        A stop request is honoured between pieces: at a slow publish_rate one tick spans
        minutes of integration, which Ctrl-C must not wait for.
        """
        while True:
            with self._lock:
                if (generation != self._generation or self._state != RUNNING
                        or self._stopping):
                    return False
                started = self._clock.now()
                t_before = self._sim.t
                piece_end = min(target, t_before + MAX_LOCKED_SPAN)
                reason: Optional[str] = None
                try:
                    impacts = (self._sim.advance_to(piece_end, self._sample)
                               if piece_end > t_before else 0)
                except (SimulationDiverged, IntegrationFailed) as error:
                    reason = str(error)
                    self._state, self._reason = DIVERGED, reason
                else:
                    tally = self._tally
                    tally.impacts += impacts
                    tally.simulated += self._sim.t - t_before
                    tally.integration_wall += self._clock.now() - started
                    done = piece_end >= target
            if reason is not None:
                self._on_notice('error', f'simulation stopped: {reason}; call ~/reset')
                return False
            if done:
                return True

    def _hand_over(self, target: float, generation: int, deadline: Optional[float],
                   publishing: bool) -> bool:
        """Hand the integrated tick over (under the lock); False if a reset dropped it."""
        with self._lock:
            if generation != self._generation:
                return False
            sample = self._sample
            if sample[TICK['t']] != self._sim.t:  # not integrated by this tick (a resume)
                self._sim.tick_sample(sample)
            self._tick += 1
            self._tick_time = target
            now = self._clock.now()
            if publishing:
                self._on_tick(sample)
                self._tally.published += 1
                casing = sample[TICK['casing_position']]
                if casing < self._casing[0]:
                    self._casing[0] = casing
                if casing > self._casing[1]:
                    self._casing[1] = casing
                self.latency.published(round(target * 1e9), now if deadline is None
                                       else deadline)
            if deadline is not None:
                self._last_deadline = deadline
                lateness = self._clock.now() - deadline
                self._lateness.append(lateness)
                self._lag = max(lateness, 0.0)
                self._lag_max = max(self._lag_max, self._lag)
        return True

    def _finish(self) -> None:
        with self._lock:
            self._state = FINISHED
            tally = self._tally
        self._on_notice('info', f'duration reached at t = {self._tick_time:.6f} s: exiting '
                        f'({tally.published} ticks published, {tally.skipped} skipped)')


class _Tally:
    """The runner's running counts (mutable, under its lock); snapshot() freezes them."""

    # The slots are TickCounters' fields; the annotations tell the type checker about them.
    __slots__ = tuple(item.name for item in fields(TickCounters))
    published: int
    skipped: int
    slips: int
    slip_time: float
    integration_wall: float
    simulated: float
    impacts: int

    def __init__(self) -> None:
        for item in fields(TickCounters):
            setattr(self, item.name, item.default)

    def snapshot(self) -> TickCounters:
        return TickCounters(**{name: getattr(self, name) for name in self.__slots__})
