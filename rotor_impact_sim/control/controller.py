"""The clearance controller: modes, actuator realism and the watchdog, without ROS.

The controller node and the offline scenario runner drive the same ClearanceController:

    controller = ClearanceController(ControllerSettings(...), schedule)
    controller.start(position)          # where the stops are: (c_1, c_2) or one value [m]
    controller.observe(t, baseplate=y_z, casing=y)   # every sample, t = its stamp [s]
    command = controller.control(t)     # the clearances (c_1, c_2) [m] to command, or None
    command = controller.fail_safe(dt)  # while the watchdog says 'safe', dt [s] wall clock

Times: the samples' stamps (simulated time) drive estimation, control instants and the rate
limit. The stamps are input, though, and one from far ahead (another publisher, a corrupt
sensor) must not let the stops jump: given a wall clock (`clock`, as the node does), each move
of the stops is bounded by max_rate times the simulated time AND the wall time since the
previous control update, whichever is shorter. States that arrive late and in a burst
therefore leave the stops behind by what they would have moved in the delay: the actuator
never catches up faster than max_rate. Without a clock (the offline scenarios, whose stamps
are the simulation's own time) the stamps alone bound the moves. The watchdog runs on the wall
clock (class Watchdog): when states stop arriving, simulated time stops with them.

Modes (settings.mode, changeable at any time):

- schedule: the clearances (c_1, c_2) of ClearanceSchedule at the estimated omega (the
  shipped schedule sets the two stops independently); the omega used moves only when the
  estimate has moved more than omega_hysteresis [rad/s] from it, so that an estimate sitting
  at a step of the schedule cannot make the command chatter; without an estimate the target
  is held. With schedule_adaptation 'omega_shift' (the default) the schedule is read at
  omega - shift, shift the estimate of how far the plant's resonance lies from the model's
  (ResonanceShiftEstimator: the measured casing p2p against the schedule's free response);
  with refinement.mode 'search' ('off' by default), once omega has been steady for
  refinement.settle_time, SteadyRefiner searches around the scheduled pair for a lower casing
  p2p, holds the best until omega moves, and keeps it per omega (self.learned) for the next
  visit;
- extremum_seeking: ExtremumSeeker on the casing p2p over extremum_seeking.window [s], with
  c_1 = c_2, after an opening scan of the clearances from extremum_seeking.scan_from down to
  min_clearance (every extremum_seeking.scan_step; 0: none);
- fixed: fixed_clearance; inertia: inertia_clearance (large enough that the impact body never
  reaches a stop, i.e. the damper works as a plain tuned mass); both stops alike.

Each stop has its own actuator, and every target passes its model (CommandShaper): limits
[min_clearance, max_clearance], a deadband (a new target is taken up only if it differs from
the one being approached by more than `deadband` [m], so a wandering target cannot make the
stops chatter) and a maximum rate of change max_rate [m/s].
"""

import math
from typing import Callable, Dict, Optional, Tuple

from .adaptation import ResonanceShiftEstimator
from .command_shaper import as_pair, Clearance, CommandShaper, Pair
from .extremum import ExtremumSeeker, scan_levels
from .learned import LearnedPairs
from .refine import SteadyRefiner
from .refiner_settings import RefinerSettings
from .schedule import ClearanceSchedule
from .settings import ControllerSettings, REFINER_PARAMETERS
from .signals import FrequencyEstimator, SlidingPeakToPeak
from .watchdog import RUNNING, SAFE, WAITING


class ClearanceController:
    """Turns baseplate and casing samples into clearance commands; see the module docstring."""

    def __init__(self, settings: Optional[ControllerSettings] = None,
                 schedule: Optional[ClearanceSchedule] = None,
                 clock: Optional[Callable[[], float]] = None,
                 learned: Optional[LearnedPairs] = None) -> None:
        """Set up; clock() [s], a monotonic wall clock, also bounds every move (see above).

        learned: pairs found at steady speeds before (learned.LearnedPairs), tried first.
        """
        self.settings = settings or ControllerSettings()
        self.clock = clock
        self.schedule = schedule
        if self.settings.mode == 'schedule' and schedule is None:
            raise ValueError("mode 'schedule' needs a schedule")
        s = self.settings
        self.shapers = self._shapers(s)
        self.seeker = self._seeker(s, s.extremum_seeking_initial_clearance)
        self._new_measurements()
        self.adapter = self._adapter(self.settings, schedule)
        # What the refinement finds per omega outlives a refiner (settings changed, restarts).
        self.learned = learned if learned is not None else LearnedPairs(s.refinement_omega_band)
        self.refiner = self._refiner(s, self.learned)
        self.omega_used: Optional[float] = None
        self.target: Optional[Pair] = None
        self.last_time: Optional[float] = None
        self._casing_time: Optional[float] = None  # s, of the latest casing sample
        self._last_control: Optional[float] = None
        self._last_control_wall: Optional[float] = None  # clock() [s] at the last update
        self._next_control: Optional[float] = None
        self.activity = WAITING
        self.restarts = 0  # times the time base went backwards (simulator reset / restart)

    @staticmethod
    def _seeker(settings: ControllerSettings, center: float) -> ExtremumSeeker:
        return ExtremumSeeker(center, settings.extremum_seeking_amplitude,
                              settings.extremum_seeking_half_period,
                              settings.extremum_seeking_step, settings.min_clearance,
                              settings.max_clearance,
                              scan_levels(settings.extremum_seeking_scan_from,
                                          settings.extremum_seeking_scan_step,
                                          settings.min_clearance))

    def use_learned(self, learned: LearnedPairs) -> None:
        """Take learned (LearnedPairs, e.g. read from a file) as what is known per omega."""
        self.learned = learned
        if self.refiner is not None:
            self.refiner = self._refiner(self.settings, learned)

    def _new_measurements(self) -> None:
        s = self.settings
        self.estimator = FrequencyEstimator(s.estimator_half_periods, s.estimator_hysteresis,
                                            s.estimator_min_amplitude,
                                            step_threshold=s.estimator_step_threshold)
        self.feedback = SlidingPeakToPeak(s.feedback_window)
        self.seeker_window = SlidingPeakToPeak(s.extremum_seeking_window)

    # --- configuration -----------------------------------------------------------------
    def configure(self, settings: ControllerSettings,
                  schedule: Optional[ClearanceSchedule] = None) -> None:
        """Change settings (and schedule) at run time; the command continues from where it is.

        Measurements restart if their settings changed; the extremum seeker restarts from the
        current clearance when the mode is switched to it or its settings changed (its
        initial_clearance applies at start-up only).
        """
        schedule = schedule if schedule is not None else self.schedule
        if settings.mode == 'schedule' and schedule is None:
            raise ValueError("mode 'schedule' needs a schedule")
        old, old_schedule = self.settings, self.schedule
        self.settings, self.schedule = settings, schedule
        position = self.position
        self.shapers = self._shapers(settings, position)
        seeker_fields = [f for f in settings.__dataclass_fields__
                         if f.startswith('extremum_seeking_')
                         or f in ('min_clearance', 'max_clearance')]
        if ((settings.mode == 'extremum_seeking' and old.mode != 'extremum_seeking')
                or any(getattr(old, f) != getattr(settings, f) for f in seeker_fields)):
            self.seeker = self._seeker(
                settings, settings.extremum_seeking_initial_clearance if position is None
                else 0.5 * (position[0] + position[1]))
        measurement_fields = [f for f in settings.__dataclass_fields__
                              if f.startswith('estimator_')
                              or f in ('feedback_window', 'extremum_seeking_window')]
        if any(getattr(old, f) != getattr(settings, f) for f in measurement_fields):
            self._new_measurements()
        if settings.mode != 'schedule' or settings.schedule_policy != old.schedule_policy:
            self.omega_used = None
        adaptation_fields = [f for f in settings.__dataclass_fields__
                             if f.startswith(('adaptation', 'schedule_adaptation'))
                             or f == 'feedback_window']
        if (schedule is not old_schedule
                or any(getattr(old, f) != getattr(settings, f) for f in adaptation_fields)):
            self.adapter = self._adapter(settings, schedule)
        refiner_fields = [f for f in settings.__dataclass_fields__
                          if f.startswith('refinement')
                          or f in ('min_clearance', 'max_clearance')]
        if (schedule is not old_schedule or settings.mode != old.mode
                or any(getattr(old, f) != getattr(settings, f) for f in refiner_fields)):
            self.refiner = self._refiner(settings, self.learned)

    @staticmethod
    def _refiner(settings: ControllerSettings,
                 learned: LearnedPairs) -> Optional[SteadyRefiner]:
        """Return a SteadyRefiner, or None if refinement is off."""
        if settings.refinement_mode == 'off':
            return None
        learned.omega_band = settings.refinement_omega_band
        return SteadyRefiner(RefinerSettings(
            **{name: getattr(settings, 'refinement_' + name) for name in REFINER_PARAMETERS},
            lower=settings.min_clearance, upper=settings.max_clearance,
            tolerance=settings.deadband), learned)

    @staticmethod
    def _adapter(settings: ControllerSettings,
                 schedule: Optional[ClearanceSchedule]) -> Optional[ResonanceShiftEstimator]:
        """Return a ResonanceShiftEstimator, or None if off or the schedule lacks the model."""
        if (settings.schedule_adaptation == 'off' or schedule is None
                or schedule.free_p2p is None or not schedule.impacts_known):
            return None
        return ResonanceShiftEstimator(
            schedule.omegas, schedule.free_p2p, ~schedule.with_impacts, settings.feedback_window,
            settings.adaptation_time_constant, settings.adaptation_max_shift,
            settings.adaptation_deadzone, settings.adaptation_omega_band)

    @staticmethod
    def _shapers(settings: ControllerSettings,
                 position: Optional[Pair] = None) -> Tuple[CommandShaper, CommandShaper]:
        upper, lower = (None, None) if position is None else position
        return (CommandShaper(settings.min_clearance, settings.max_clearance, settings.max_rate,
                              settings.deadband, upper),
                CommandShaper(settings.min_clearance, settings.max_clearance, settings.max_rate,
                              settings.deadband, lower))

    @property
    def position(self) -> Optional[Pair]:
        """Return the clearances (c_1, c_2) [m] last commanded, or None before the first."""
        upper, lower = (shaper.position for shaper in self.shapers)
        return None if upper is None or lower is None else (upper, lower)

    @property
    def goal(self) -> Optional[Pair]:
        """Return the clearances (c_1, c_2) [m] being approached, or None before the first."""
        upper, lower = (shaper.goal for shaper in self.shapers)
        return None if upper is None or lower is None else (upper, lower)

    def start(self, position: Optional[Clearance]) -> None:
        """Start from the stops at position: (c_1, c_2) or one value for both [m].

        E.g. from clearance/state.
        """
        pair = (None, None) if position is None else as_pair(position)
        for shaper, value in zip(self.shapers, pair):
            shaper.reset(value)

    # --- samples -----------------------------------------------------------------------
    def observe(self, t: float, baseplate: Optional[float] = None, casing: Optional[float] = None,
                baseplate_rate: Optional[float] = None) -> None:
        """Take the samples of one instant t [s]: baseplate y_z [m], casing Y [m] (or None).

        baseplate_rate, dy_z/dt [m/s] if known, locates zero crossings more exactly.

        The two may come separately and slightly out of step (two topics); a baseplate sample
        older than the last one means the time base restarted. A casing sample older than the
        last one starts the casing windows afresh: they take samples in time order only, so
        after one stray sample from ahead (another publisher) they would keep its value for good.
        """
        if baseplate is not None:
            if self.last_time is not None and t < self.last_time - 1e-9:
                self._restart_time_base()
            self.last_time = t
            self.estimator.update(t, baseplate, baseplate_rate)
        if casing is not None:
            if self._casing_time is not None and t < self._casing_time - 1e-9:
                self.feedback.reset()
                self.seeker_window.reset()
            self._casing_time = t
            self.feedback.add(t, casing)
            self.seeker_window.add(t, casing)
            if self.refiner is not None:
                self.refiner.observe(t, casing)

    def _restart_time_base(self) -> None:
        """Measure afresh: simulated time went backwards (~/reset, or a new simulator)."""
        self.restarts += 1
        self._measure_afresh()

    def resume(self) -> None:
        """Continue after a silence of the states: the old measurements are stale."""
        self._measure_afresh()
        self.activity = RUNNING

    def _measure_afresh(self) -> None:
        """Forget every measurement and the control timing; the search and adaptation restart."""
        self._new_measurements()
        self._last_control = None
        self._next_control = None
        self.seeker.restart()
        if self.adapter is not None:
            self.adapter.restart()
        if self.refiner is not None:
            self.refiner.restart()

    def omega_estimate(self) -> Optional[float]:
        """Return the excitation frequency estimate [rad/s] at the last sample, or None."""
        return self.estimator.estimate()

    def casing_p2p(self) -> Optional[float]:
        """Return the casing p2p [m] over the feedback window, or None while it fills."""
        return self.feedback.value()

    # --- control -----------------------------------------------------------------------
    def control(self, t: float) -> Optional[Pair]:
        """Run the control update due at t [s], if any; return (c_1, c_2) [m] or None."""
        period = self.settings.control_period
        if self._next_control is not None and t < self._next_control - 1e-9:
            return None
        self._next_control = (math.floor(t / period + 1e-9) + 1) * period
        dt = 0.0 if self._last_control is None else t - self._last_control
        self._last_control = t
        if self.clock is not None:
            wall = self.clock()
            dt = 0.0 if self._last_control_wall is None else min(
                dt, wall - self._last_control_wall)
            self._last_control_wall = wall
        target = self._target(t)
        if target is None:
            goal = self.goal  # None exactly while the position is
            if goal is None:
                self.activity = 'no_estimate'
                return None
            target = goal
        self.target = as_pair(target)
        return self._move(self.target, dt)

    def _move(self, target: Pair, dt: float) -> Pair:
        upper, lower = self.shapers
        return upper.update(target[0], dt), lower.update(target[1], dt)

    def _target(self, t: float) -> Optional[Clearance]:
        s = self.settings
        self.activity = RUNNING
        if s.mode == 'fixed':
            return s.fixed_clearance
        if s.mode == 'inertia':
            return s.inertia_clearance
        if s.mode == 'extremum_seeking':
            return self.seeker.update(t, self.seeker_window.value())
        omega = self.estimator.estimate(t)
        if omega is None:
            self.activity = 'no_estimate'
            self.omega_used = None
            if self.refiner is not None:
                self.refiner.restart()
            return None
        measured = omega
        if self.adapter is not None:
            # The clearances in force (position) are what the measured p2p answers to; while
            # the refinement probes, they are not the schedule's, so the p2p says nothing of
            # the model's free response.
            probing = self.refiner is not None and self.refiner.active
            omega = omega - self.adapter.update(t, omega,
                                                None if probing else self.feedback.value(),
                                                self.position)
            self.learned.resonance_shift = self.adapter.shift
        omega_used = self.omega_used
        if omega_used is None or abs(omega - omega_used) > s.omega_hysteresis:
            omega_used = self.omega_used = omega
        if self.schedule is None:  # refused by __init__ and configure
            raise ValueError("mode 'schedule' needs a schedule")
        scheduled = self.schedule.clearances(omega_used, self.goal)
        if self.refiner is None:
            return scheduled
        # No search where the model's body stays free at the scheduled pair: the machine runs
        # on its linear branch there, a probe can only bring a stop into contact, and the
        # impact branch that starts can stay for good, the way back included (on the model at
        # 65 rad/s the search left 2.2 x the schedule's p2p). Elsewhere the search waits for
        # the adaptation where that measures the free response: probing would end it.
        ready = not self.schedule.leaves_free(omega_used) and (
            self.adapter is None or self.adapter.converged
            or not self.adapter.measures_at(measured))
        refined = self.refiner.update(t, measured, self.position, scheduled, ready)
        return scheduled if refined is None else refined

    def fail_safe(self, dt: float) -> Pair:
        """States have stopped for the watchdog timeout: move toward safe_clearance for dt [s].

        Returns the command (c_1, c_2) [m].
        """
        self.activity = SAFE
        self.target = as_pair(self.settings.safe_clearance)
        return self._move(self.target, dt)

    def status(self) -> Dict[str, object]:
        """Return a dict of what the controller does now (SI units), for diagnostics."""
        estimate = self.estimator.estimate()
        p2p = self.feedback.value()
        return {
            'mode': self.settings.mode,
            'activity': self.activity,
            'omega_estimate_rad_s': math.nan if estimate is None else estimate,
            'omega_used_rad_s': math.nan if self.omega_used is None else self.omega_used,
            'resonance_shift_rad_s': math.nan if self.adapter is None else self.adapter.shift,
            'resonance_shift_estimate_rad_s': (math.nan if self.adapter is None
                                               else self.adapter.estimate),
            'target_upper_m': math.nan if self.target is None else self.target[0],
            'target_lower_m': math.nan if self.target is None else self.target[1],
            'command_upper_m': math.nan if self.position is None else self.position[0],
            'command_lower_m': math.nan if self.position is None else self.position[1],
            'casing_p2p_m': math.nan if p2p is None else p2p,
            'es_center_m': self.seeker.center,
            'es_scanning': self.seeker.scanning,
            'es_estimates': self.seeker.estimates,
            'estimator_breaks': self.estimator.breaks,
            'time_base_restarts': self.restarts,
            **(SteadyRefiner.idle_status() if self.refiner is None else self.refiner.status()),
        }
