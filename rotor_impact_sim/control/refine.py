"""At a steady omega, refine the scheduled clearances on the machine; remember what was found.

The schedule is robust: chosen to do well on the model and on variants of it, it leaves 2-5
times the casing p2p of the plant's own best pair at some steady speeds. A machine spends most
of its time at a steady speed, so there the controller tries pairs around the scheduled one and
keeps the best it measures (SteadyRefiner), and keeps it per omega for the next visit
(LearnedPairs, written to a file like `analyze optimal`'s schedules).

The search, a coarse scan and then a compass (pattern) search on (c_1, c_2):

- It starts once omega has stayed within omega_band of where it was for settle_time, the stops
  at the scheduled pair, where the caller lets it (the controller: where the schedule has the
  model's body reach a stop); it measures that pair first (the reference).
- The scan: the best pair of the plant can lie far from the scheduled one (at 105 rad/s on
  the model, 6/6 mm against the scheduled 1/17 mm, with every pair between them worse than
  both), out of reach of small steps. So it measures, one after the other, the scheduled
  pair's line (its larger stop kept, the other at lower + scan_step ... scan_to, nearest
  first; nothing beyond a violent one) and the diagonal c_1 = c_2 over the same levels. The
  first that wins ends the scan (pairs farther off would kick the machine off its branch)
  and the compass search goes on from it. The hindsight best pairs of the model at the steady
  speeds of `analyze control --steady` lie on or one to three steps of 1 mm from these lines.
- A probe moves the stops to the best pair so far +/- step on one stop (the move itself is the
  caller's, within max_rate), waits `transient` after they arrive, and measures the casing p2p
  over `window`. A probe is accepted if its p2p is below the best's by more than the relative
  margin; the search then goes on from it, in the same direction first. Since max - min over a
  window can only grow as the window fills, a probe is rejected as soon as its running p2p can
  no longer win: a worse pair costs little more than its transient.
- After the four probes around the best fail, the step halves; below min_step the search has
  converged, and the best pair is held (and monitored) until omega moves.
- When omega leaves the band, the search ends and the schedule takes over again.

Coexisting solutions and hysteresis: the impact regimes are multi-stable, so coming back to
the best pair after a probe need not bring back the branch that was measured there. So:

- after every violent probe, every failed round of probes (and whenever the best pair is
  held) the best pair is measured again (confirmed); a p2p above lost_ratio x its recorded
  p2p and above the scheduled pair's means the machine is on a violent branch there (a
  higher p2p below that is taken for the rest of a transient: the probes must still beat the
  recorded one, or a probe on a plateau would win by that margin);
- then it escapes: the stops go back to the scheduled pair, wait a transient and a window,
  then to the pair from which the best was reached when it was taken (its branch was entered
  from there; a direct move from the scheduled pair can land on another), and return to the
  best pair to confirm again. With the scheduled pair lost itself, the escape leads through
  stops the body cannot reach (upper, upper), whose motion has one branch only;
- after a violent probe the best keeps its place through the escapes until it is confirmed;
  otherwise a lost best is given up for the pair taken before it;
- after max_escapes escapes in one visit it gives up: the scheduled pair is commanded until
  omega moves.

So a violent branch entered by probing is left within the rest of the scan or of a round of
probes, a confirmation and an escape (its two stays and the return); RefinerSettings.bound()
returns that time, with every move as long as the actuator's range allows (a scan's moves are
that long), most of it windows that a violent branch cuts short (a probe is dropped as soon as
its running p2p passes the best's). It happens at most max_escapes + 1 times per visit. The
search stays within [lower, upper].

Learning: each accepted pair and each converged search is kept per omega (learned.py); at the
next visit, the learned pair is tried first (after the reference), the search going on from it
with min_step. Times in s, omega in rad/s, clearances and p2p in m.
"""

import math
from typing import Dict, List, Optional, Sequence, Set, Tuple, TypeVar

from .learned import LearnedPairs, Pair
from .refiner_settings import DIRECTIONS, RefinerSettings
from .signals import WindowPeakToPeak

# Phases of the search (SteadyRefiner.phase).
OFF = 'off'  # omega not steady yet: the schedule is commanded
REFERENCE = 'reference'  # measuring the scheduled pair
SCANNING = 'scanning'  # measuring the coarse pairs of the scan, one after the other
PROBING = 'probing'
CONFIRMING = 'confirming'  # measuring the best pair again
ESCAPING = 'escaping'  # back at the scheduled pair after the best pair's branch was lost
HOLDING = 'holding'  # converged: the best pair is commanded and monitored
GAVE_UP = 'gave_up'  # max_escapes reached: the scheduled pair until omega moves

EXPANSION = 4  # a repeated winning move grows up to this times the first step
EARLY = 0.25  # fraction of the window after which a probe that cannot win is dropped

Direction = Tuple[int, int]  # (stop index, sign), one of DIRECTIONS
# A probe: its direction from the best (None: a learned pair), the pair, its move [m] or None
Probe = Tuple[Optional[Direction], Pair, Optional[float]]
T = TypeVar('T')


def _during_visit(value: Optional[T]) -> T:
    """Return value, one the search sets as a visit begins (None then is a bug of its own)."""
    if value is None:
        raise RuntimeError('the steady refiner used the state of a visit outside one')
    return value


class SteadyRefiner:
    """The search of the module docstring; update() says what to command, None: the schedule.

    Feed every casing sample to observe(); call update() at every control instant.
    """

    def __init__(self, settings: RefinerSettings,
                 learned: Optional[LearnedPairs] = None) -> None:
        self.settings = settings
        self.learned = learned if learned is not None else LearnedPairs(settings.omega_band)
        self.probes = 0  # probes measured, since the start
        self.escapes_total = 0
        # (t, omega) since which omega stayed within the band
        self._anchor: Optional[Tuple[float, float]] = None
        self._end_visit()

    def _end_visit(self) -> None:
        self.phase = OFF
        self.scheduled: Optional[Pair] = None  # the scheduled pair the visit started from
        self.best: Optional[Pair] = None
        self.best_p2p = math.nan
        self.reference_p2p = math.nan
        self.step = self.settings.step
        self.target: Optional[Pair] = None
        self.escapes = 0
        self.settled_at: Optional[float] = None  # t the search converged (phase holding)
        self._measure: Optional[WindowPeakToPeak] = None
        self._arrived_at: Optional[float] = None
        self._scan: List[Pair] = []  # the scan's pairs still to measure
        self._candidates: List[Probe] = []  # the probes of the round still to measure
        self._last_direction: Optional[Direction] = None
        self._learned_try: Optional[Pair] = None
        self._after_confirm: Optional[str] = None  # after a confirmation: halve, round, HOLDING
        # the reference, then each pair taken, in order, with its p2p
        self._accepted: List[Tuple[Pair, float]] = []
        self._banned: Set[Pair] = set()  # pairs whose branch was lost: not probed again
        self._round_probes: List[Pair] = []  # the pairs probed since the round began
        self._probe_move: Optional[float] = None  # m, the move of the probe under way
        self._winning_move: Optional[float] = None  # m, of the last taken, until one is refused
        # the violent probe the confirmation under way follows, if any
        self._culprit: Optional[Pair] = None
        self._violent: Set[Pair] = set()  # probes found violent: nor is anything beyond them
        self._from: Optional[Pair] = None  # the pair the stops left for the target
        self._approach: Dict[Pair, Optional[Pair]] = {}  # pair taken -> the one it came from

    @property
    def _best_pair(self) -> Pair:
        return _during_visit(self.best)

    @property
    def _scheduled_pair(self) -> Pair:
        return _during_visit(self.scheduled)

    @property
    def _target_pair(self) -> Pair:
        return _during_visit(self.target)

    @property
    def _omega(self) -> float:  # rad/s, where the visit settled
        return _during_visit(self._anchor)[1]

    def restart(self) -> None:
        """Forget the visit (a gap in the samples or a new time base); keep what was learned."""
        self._anchor = None
        self._end_visit()

    @property
    def active(self) -> bool:
        """Whether the command is the search's rather than the schedule's."""
        return self.phase not in (OFF, GAVE_UP)

    def observe(self, t: float, casing: float) -> None:
        """Take one casing sample Y [m] at t [s]."""
        if self._measure is not None:
            self._measure.add(t, casing)

    def update(self, t: float, omega: Optional[float], position: Optional[Pair],
               scheduled: Optional[Pair], ready: bool = True) -> Optional[Pair]:
        """Return the pair to command at t, or None for the scheduled one.

        omega: the estimate [rad/s] (None: none); position: the stops now; scheduled: the pair
        the schedule gives now; ready: whether a search may start now (False while the
        schedule's adaptation still measures the free response at this omega).
        """
        s = self.settings
        if omega is None or position is None or scheduled is None:
            self.restart()
            return None
        if self._anchor is None or abs(omega - self._anchor[1]) > s.omega_band:
            self._anchor = (t, omega)
            self._end_visit()
            return None
        if self.phase == GAVE_UP:
            return None
        if self.phase == OFF:
            if (not ready or t - self._anchor[0] < s.settle_time
                    or not self._at(position, scheduled)):
                return None
            self.scheduled = (float(scheduled[0]), float(scheduled[1]))
            self.phase = REFERENCE
            self._go(t, self.scheduled, position)
        if not self._at(position, self._target_pair):
            self._arrived_at = None
            return self.target
        if self._arrived_at is None:
            self._arrived_at = t
        if t - self._arrived_at < s.transient:
            return self.target
        if self._measure is None:
            self._measure = WindowPeakToPeak(t, s.window)
            return self.target
        return self._advance(t, position, self._measure)

    def _advance(self, t: float, position: Pair, measure: WindowPeakToPeak) -> Optional[Pair]:
        """Act on the (running) value of the measurement under way at the target."""
        s = self.settings
        measured = measure.running()
        done = measure.done(t)
        violent = measured > max(s.lost_ratio * self.best_p2p, self.reference_p2p)
        if self.phase == SCANNING:
            early = t - measure.start >= EARLY * s.window
            if violent:
                # Not the best's fault if the machine stays violent there afterwards.
                self._banned.add(self._target_pair)
                self._violent.add(self._target_pair)
                self._culprit = self.target
            elif measured >= self.best_p2p * (1.0 - s.margin) and (early or done):
                pass
            elif done:
                # The first pair of the scan that wins ends it: the local search goes on
                # from there, as moving on to pairs farther off would lose its branch.
                self._scan = []
                self._accept(t, position, measured)
                return self.target
            else:
                return self.target
            self.probes += 1
            self._next_scan(t, position)
            return self.target
        if self.phase == PROBING:
            # A losing probe is dropped early, but not before a quarter of the window: by
            # then (several periods) its p2p shows whether it is also violent.
            early = t - measure.start >= EARLY * s.window
            if violent:
                self._violent_probe(t, position)
            elif measured >= self.best_p2p * (1.0 - s.margin) and (early or done):
                self._reject(t, position)  # it cannot win any more
            elif done:
                self._accept(t, position, measured)
            return self.target
        if self.phase in (CONFIRMING, HOLDING) and violent:
            self._lost(t, position)
            return self.target
        if not done:
            return self.target
        if self.phase == REFERENCE:
            self.reference_p2p = self.best_p2p = measured
            self.best = self._target_pair
            self._accepted = [(self._best_pair, measured)]
            if self._learned_start():
                self._start_round(t, position)
            else:
                self._start_scan(t, position)
        elif self.phase == CONFIRMING:
            # The best measured again; a higher p2p than recorded (not violent) is taken for
            # what remains of a probe's transient, or a branch barely worse: the probes must
            # still beat the recorded one, or a probe on a plateau would win by that margin.
            self.best_p2p = min(self.best_p2p, measured)
            self._confirmed(t, position)
        elif self.phase == ESCAPING:
            # The best's branch was reached from the pair before it: approach it that way.
            via = self._approach.get(self._best_pair)
            if via is not None and self.target != via and not self._at(via, self._best_pair):
                self._go(t, via, position)
            else:
                self.phase = CONFIRMING
                self._go(t, self._best_pair, position)
        elif self.phase == HOLDING:
            self._measure = WindowPeakToPeak(t, s.window)  # keep watching
        return self.target

    def _learned_start(self) -> bool:
        """Queue the learned pair of this omega as the first probe; say whether there is one."""
        found = self.learned.nearest(self._omega)
        if found is None:
            return False
        pair = self._clamp(found[1]['pair'])
        if pair != self._best_pair:
            self._learned_try = pair
        self.step = self.settings.min_step
        return True

    def _start_scan(self, t: float, position: Pair) -> None:
        """Measure the scan's pairs, one after the other, before the local search."""
        levels = self.settings.scan_levels()
        self._scan = []
        if levels:
            # The scheduled pair's line (its larger stop kept), nearest first, and the
            # diagonal c_1 = c_2: a small move is less likely to kick the machine off its
            # branch than a large one.
            scheduled = self._scheduled_pair
            index = 0 if scheduled[0] < scheduled[1] else 1
            line: List[Pair] = []
            for level in sorted(levels, key=lambda c: abs(c - scheduled[index])):
                pair = list(scheduled)
                pair[index] = level
                line.append(self._clamp(pair))
            self._scan = line + [self._clamp((level, level)) for level in levels]
            self._scan = [pair for pair in dict.fromkeys(self._scan)
                          if not self._at(pair, scheduled)]
        self._round_probes = list(self._scan)
        self._next_scan(t, position)

    def _next_scan(self, t: float, position: Pair) -> None:
        scheduled = self._scheduled_pair
        index = 0 if scheduled[0] < scheduled[1] else 1
        self._scan = [
            pair for pair in self._scan
            if not any(v[1 - index] == pair[1 - index] == scheduled[1 - index]
                       and (pair[index] - v[index]) * (v[index] - scheduled[index]) >= 0.0
                       for v in self._violent)]
        if self._scan:
            self.phase = SCANNING
            self._go(t, self._scan.pop(0), position)
            return
        self._after_confirm = 'round'
        self.phase = CONFIRMING
        self._go(t, self._best_pair, position)

    def _accept(self, t: float, position: Pair, measured: float) -> None:
        self.probes += 1
        self.best, self.best_p2p = self._target_pair, measured
        self._approach[self._best_pair] = self._from
        self._winning_move = self._probe_move
        self._accepted.append((self._best_pair, measured))
        self.learned.learn(self._omega, self._best_pair, measured, self.reference_p2p)
        self._start_round(t, position)  # around the new best, its direction first

    def _reject(self, t: float, position: Pair) -> None:
        self.probes += 1
        self._winning_move = None
        self._next_probe(t, position)

    def _violent_probe(self, t: float, position: Pair) -> None:
        """Drop a probe on a violent branch (for this visit); back to the best, to confirm."""
        self.probes += 1
        self._winning_move = None
        self._banned.add(self._target_pair)
        self._violent.add(self._target_pair)
        self._culprit = self.target
        self._after_confirm = 'round'
        self.phase = CONFIRMING
        self._go(t, self._best_pair, position)

    def _lost(self, t: float, position: Pair) -> None:
        """Escape (or give up): the best pair no longer gives its p2p, another branch does.

        Just after a probe found violent (and dropped at once), that probe is the cause and the
        best is kept. Otherwise either the best pair itself (its violent regime took longer
        than a window to build up) or a probe of the round since led there, and the search
        cannot tell which: none of them is tried again this visit, and the pair taken before
        the best becomes the best again. The escape leads through the scheduled pair (the
        reference's branch) back to the best, which is confirmed; after the last escape the
        search holds it instead of probing again.
        """
        if self.escapes >= self.settings.max_escapes:
            self.phase = GAVE_UP
            self.target = None
            self._measure = None
            return
        self.escapes += 1
        self.escapes_total += 1
        # After a violent probe the machine kept its branch at the best: the best is not to
        # blame (unless it is lost again after the escape).
        if self._culprit is None and len(self._accepted) > 1:
            self._banned.update(self._round_probes)
            self._banned.add(self._accepted.pop()[0])
            self.best, self.best_p2p = self._accepted[-1]
            self.learned.learn(self._omega, self._best_pair, self.best_p2p, self.reference_p2p)
        last = self.escapes >= self.settings.max_escapes
        self._after_confirm = HOLDING if self.phase == HOLDING or last else 'round'
        self.phase = ESCAPING
        # With the scheduled pair lost itself, the way back is through stops the body cannot
        # reach: a linear motion, of one branch only.
        wide = (self.settings.upper, self.settings.upper)
        scheduled = self._scheduled_pair
        self._go(t, wide if self._at(self._best_pair, scheduled) else scheduled, position)

    def _confirmed(self, t: float, position: Pair) -> None:
        """Go on as planned before the confirmation: the best pair gave its p2p again."""
        then, self._after_confirm = self._after_confirm, None
        self._culprit = None
        if then == HOLDING:
            self._hold(t, position)
        elif then == 'halve':
            self.step *= 0.5
            if self.step < self.settings.min_step - 1e-12:
                self._hold(t, position)
            else:
                self._start_round(t, position)
        else:
            self._start_round(t, position)

    def _hold(self, t: float, position: Pair) -> None:
        self.phase = HOLDING
        if self.settled_at is None:
            self.settled_at = t
        self.learned.learn(self._omega, self._best_pair, self.best_p2p, self.reference_p2p)
        self._go(t, self._best_pair, position)

    def _start_round(self, t: float, position: Pair) -> None:
        if self._learned_try is not None:
            pair, self._learned_try = self._learned_try, None
            self._candidates = [(None, pair, None)]
        else:
            self._candidates = self._round()
        self._round_probes = []
        self._next_probe(t, position)

    def _next_probe(self, t: float, position: Pair) -> None:
        """Go to the next candidate; after a failed round, confirm the best (then halve)."""
        if self._candidates:
            direction, pair, self._probe_move = self._candidates.pop(0)
            self.phase = PROBING
            self._last_direction = direction
            self._round_probes.append(pair)
            self._go(t, pair, position)
            return
        # The round ended without a winner (a learned pair tried first only opens the search).
        self._after_confirm = 'round' if self._last_direction is None else 'halve'
        if not self._round_probes:  # nothing left to probe at this step: nothing to confirm
            self._after_confirm = 'halve'
            self._confirmed(t, position)
            return
        self.phase = CONFIRMING
        self._go(t, self._best_pair, position)

    def _round(self) -> List[Probe]:
        """Return the probes around the best, the last winning direction first.

        After a winning probe the same direction is tried first with twice its move (at most
        EXPANSION x step): a pair far from the schedule's is reached in a few probes.
        """
        order = list(DIRECTIONS)
        moves: List[Tuple[Direction, float]] = [(direction, self.step) for direction in order]
        last = self._last_direction
        if last is not None and last in order:
            moves.remove((last, self.step))
            moves.insert(0, (last, self.step))
            if self._winning_move is not None:
                longer = min(2.0 * self._winning_move, EXPANSION * self.settings.step)
                if longer > self.step + 1e-12:
                    moves.insert(0, (last, longer))
        probes: List[Probe] = []
        for direction, move in moves:
            index, sign = direction
            moved = list(self._best_pair)
            moved[index] += sign * move
            pair = self._clamp(moved)
            if (pair != self._best_pair and pair not in self._banned
                    and not self._beyond_violent(pair, direction)
                    and pair not in (p for _, p, _ in probes)):
                probes.append((direction, pair, move))
        return probes

    def _beyond_violent(self, pair: Pair, direction: Direction) -> bool:
        """Whether a violent probe lies on the way from the best to pair (same line, nearer)."""
        index, sign = direction
        other = 1 - index
        return any(v[other] == pair[other] and (pair[index] - v[index]) * sign >= 0.0
                   and (v[index] - self._best_pair[index]) * sign > 0.0 for v in self._violent)

    def _clamp(self, pair: Sequence[float]) -> Pair:
        s = self.settings
        upper, lower = (round(min(max(float(c), s.lower), s.upper), 9) for c in pair)
        return upper, lower

    def _go(self, t: float, pair: Pair, position: Pair) -> None:
        self._from = self.target
        self.target = (float(pair[0]), float(pair[1]))
        self._measure = None
        self._arrived_at = t if self._at(position, self.target) else None

    def _at(self, position: Pair, pair: Pair) -> bool:
        return all(abs(a - b) <= self.settings.tolerance + 1e-9 for a, b in zip(position, pair))

    @staticmethod
    def idle_status() -> Dict[str, object]:
        """Return status() of a search that is off."""
        return {'refinement_phase': OFF, 'refinement_best_upper_m': math.nan,
                'refinement_best_lower_m': math.nan, 'refinement_best_p2p_m': math.nan,
                'refinement_schedule_p2p_m': math.nan, 'refinement_probes': 0,
                'refinement_escapes': 0, 'refinement_learned': 0}

    def status(self) -> Dict[str, object]:
        """Return what the search does now (SI units), for diagnostics."""
        return {
            'refinement_phase': self.phase,
            'refinement_best_upper_m': math.nan if self.best is None else self.best[0],
            'refinement_best_lower_m': math.nan if self.best is None else self.best[1],
            'refinement_best_p2p_m': self.best_p2p,
            'refinement_schedule_p2p_m': self.reference_p2p,
            'refinement_probes': self.probes,
            'refinement_escapes': self.escapes_total,
            'refinement_learned': len(self.learned.entries),
        }
