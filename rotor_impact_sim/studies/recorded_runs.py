"""The runs a recording holds, and the stretches it lost (no ROS, no files).

A bag of the twin normally holds one run of the simulator: stamps (simulated time) that rise
tick by tick. It may hold more: the simulator was reset (its stamps start again at 0), it was
restarted, or two simulators published on one topic (their stamps interleave). Stamps alone
then repeat, and an analysis that aligns topics by stamp would join states of different runs
into one motion. Every offline reader of recordings takes its runs from split_runs here, and
its dropped stretches from find_gaps, so that none of them mixes runs or reads a gap as motion.

A run of one topic is followed in the order the messages were received: each message
continues the run whose last state is nearest to it, measured as the stamp's advance plus the
receive time's advance [s], among the runs whose last stamp is earlier; if there is none, it
begins a new run. A reset or restart is then a new run (its stamps are earlier than every
open run's), and each of two interleaved publishers keeps its own run (the other one's last
stamp is far away). The runs of the topics are matched by their shared stamps received close
together, since the simulator publishes every state of a tick at once.
"""

from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np

MAX_RUNS = 20  # runs per topic; more are stamps that are not a clock, not a recording of runs
MATCH_RECEIVE_WINDOW = 1.0  # s between the receipts of one tick's states on two topics
GAP_FACTOR = 1.5  # a step between stamps longer than this times the usual step is a gap


class RecordingError(ValueError):
    """A recording whose runs cannot be told apart or chosen; the message says why."""


@dataclass(frozen=True)
class RunSeries:
    """One joint's states in one run: arrays of equal length at the run's stamps."""

    log_time: np.ndarray  # receive time [ns since the epoch], int64
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class RecordedRun:
    """One run of a recording: the stamps every topic has, in increasing order.

    number counts the runs from 1 in the order they began to be received; t [s] are the stamps
    shared by all the topics; joints {key: RunSeries} at those stamps.
    """

    number: int
    t: np.ndarray
    joints: dict

    def describe(self) -> str:
        """Return e.g. 'run 2: t = 0.001-11.000 s, 11000 states'."""
        return (f'run {self.number}: t = {self.t[0]:.3f}-{self.t[-1]:.3f} s, '
                f'{self.t.size} states')


@dataclass(frozen=True)
class Gaps:
    """Stretches of a run without states: each from the state before it to the one after.

    start, end [s]: stamps of the states either side of each gap; step [s] the usual step
    between stamps; missing: the states the gaps lost (their length in steps, less one each).
    """

    start: np.ndarray
    end: np.ndarray
    step: float
    missing: int

    @property
    def count(self) -> int:
        """Return how many gaps there are."""
        return int(self.start.size)

    def share(self, states: int) -> float:
        """Return the fraction of the run's states that are missing (0 ... 1)."""
        total = states + self.missing
        return self.missing / total if total else 0.0

    def overlaps(self, low: np.ndarray, high: np.ndarray) -> np.ndarray:
        """Return, for each interval (low, high) [s], whether a gap lies (partly) inside it."""
        low = np.asarray(low, float)[..., np.newaxis]
        high = np.asarray(high, float)[..., np.newaxis]
        return np.any((self.start < high) & (self.end > low), axis=-1)

    def longer_than(self, duration: float) -> 'Gaps':
        """Return the gaps longer than duration [s] (their missing states only)."""
        keep = self.end - self.start > duration
        missing = int(np.sum(np.rint((self.end[keep] - self.start[keep]) / self.step)
                             .astype(np.int64) - 1))
        return Gaps(self.start[keep], self.end[keep], self.step, missing)

    def describe(self) -> str:
        """Return one line saying how many states were lost, and where the longest gap is."""
        if not self.count:
            return 'no gaps'
        longest = int(np.argmax(self.end - self.start))
        return (f'{self.count} gaps, {self.missing} states missing; the longest '
                f'{self.end[longest] - self.start[longest]:.3f} s from t = '
                f'{self.start[longest]:.3f} s')


def namespace_hint(topics, wanted: str, topic: str) -> str:
    """Return '; the bag has it in /ns: --namespace ns' if a topic of another namespace fits.

    topics: the names in a bag; wanted: the name looked for (e.g. '/casing/state'); topic:
    the same without any namespace ('casing/state').
    """
    suffix = '/' + topic.strip('/')
    namespaces = sorted({name[:-len(suffix)] for name in topics
                         if name.endswith(suffix) and name != wanted and name != suffix})
    if not namespaces:
        return ''
    return (f'; the bag has it in namespace {" and ".join(namespaces)}: --namespace '
            f'{namespaces[0].strip("/")}')


def _topic_runs(topic: str, t: np.ndarray, log_time: np.ndarray) -> list:
    """Return the index arrays of one topic's runs, each in increasing stamp order."""
    order = np.argsort(log_time, kind='stable')
    if t.size == 0:
        return []
    if np.all(np.diff(t[order]) > 0):
        return [order]
    received = log_time * 1e-9
    last_stamps = []
    last_receipts = []
    members = []
    for i in order:
        best = -1
        best_distance = np.inf
        for k, last in enumerate(last_stamps):
            if last < t[i]:
                distance = (t[i] - last) + (received[i] - last_receipts[k])
                if distance < best_distance:
                    best, best_distance = k, distance
        if best < 0:
            if len(members) == MAX_RUNS:
                raise RecordingError(
                    f'{topic}: the stamps go back more than {MAX_RUNS - 1} times, so they are '
                    f'not {MAX_RUNS} or fewer runs of a simulator (a stamp that is not a '
                    'clock?)')
            last_stamps.append(t[i])
            last_receipts.append(received[i])
            members.append([i])
        else:
            last_stamps[best] = t[i]
            last_receipts[best] = received[i]
            members[best].append(i)
    return [np.array(indices) for indices in members]


def _shared(reference, other, at_reference, at_other):
    """Return the positions in reference and other of the stamps both runs have."""
    _, in_reference, in_other = np.intersect1d(reference.t[at_reference], other.t[at_other],
                                               assume_unique=True, return_indices=True)
    close = (np.abs(reference.log_time[at_reference][in_reference]
                    - other.log_time[at_other][in_other]) <= MATCH_RECEIVE_WINDOW * 1e9)
    return in_reference[close], in_other[close]


def split_runs(joints: dict) -> list:
    """Return the RecordedRuns of a recording, numbered in the order they began.

    joints: {key: JointSeries} (rotor_impact_sim.bag.joint_states), one per topic to read
    together, e.g. {'casing': ..., 'baseplate': ...}; the first is the reference the others
    are matched to. A run holds the stamps every topic has in it; runs of the first topic that
    no other topic shares are left out. Raises RecordingError if a topic's stamps are not a
    few runs, or if no stamp is shared by all the topics.
    """
    keys = list(joints)
    reference = joints[keys[0]]
    topic_runs = {key: _topic_runs(series.topic, series.t, series.log_time)
                  for key, series in joints.items()}
    runs = []
    for at_reference in topic_runs[keys[0]]:
        chosen = {keys[0]: at_reference}
        kept = np.arange(at_reference.size)
        for key in keys[1:]:
            other = joints[key]
            best = None
            for at_other in topic_runs[key]:
                in_reference, in_other = _shared(reference, other, at_reference[kept],
                                                 at_other)
                if best is None or in_reference.size > best[0].size:
                    best = (in_reference, at_other[in_other])
            if best is None or best[0].size == 0:
                kept = kept[:0]
                break
            # Keep only the reference's states this topic shares, in step with the others.
            kept = kept[best[0]]
            chosen = {k: v[best[0]] for k, v in chosen.items()}
            chosen[keys[0]] = at_reference[kept]
            chosen[key] = best[1]
        if kept.size:
            runs.append((int(reference.log_time[at_reference[0]]), chosen))
    if not runs:
        raise RecordingError('no state of ' + ', '.join(joints[k].topic for k in keys)
                             + ' shares a stamp with the others')
    runs.sort(key=lambda run: run[0])
    result = []
    for number, (_, chosen) in enumerate(runs, start=1):
        series = {key: RunSeries(joints[key].log_time[at], joints[key].position[at],
                                 joints[key].velocity[at], joints[key].effort[at])
                  for key, at in chosen.items()}
        result.append(RecordedRun(number, reference.t[chosen[keys[0]]], series))
    return result


def choose_run(runs: Sequence[RecordedRun], number: Optional[int] = None) -> tuple:
    """Return (run, note): run `number` (from 1), or else the longest; note says which, or None.

    A recording of one run gives no note. Raises RecordingError naming the runs if `number`
    is not one of them.
    """
    listing = '; '.join(run.describe() for run in runs)
    if number is not None:
        if not 1 <= number <= len(runs):
            raise RecordingError(f'--run {number}: the recording holds {len(runs)} run'
                                 f'{"s" if len(runs) != 1 else ""} ({listing})')
        run = runs[number - 1]
        how = 'as --run asks'
    else:
        run = max(runs, key=lambda r: r.t.size)  # the first of the longest
        how = 'the longest; --run N picks another'
        if len(runs) == 1:
            return run, None
    return run, (f'the recording holds {len(runs)} runs (a reset or restart of the simulator, '
                 f'or two publishers on one topic): {listing}; read run {run.number} only '
                 f'({how})')


def find_gaps(t: np.ndarray, step: Optional[float] = None) -> Gaps:
    """Return the Gaps of a run's increasing stamps t [s].

    step [s]: the usual step between stamps (default their median step).
    """
    t = np.asarray(t, float)
    steps = np.diff(t)
    if step is None:
        step = float(np.median(steps)) if steps.size else math.nan
    at = np.nonzero(steps > GAP_FACTOR * step)[0]
    missing = int(np.sum(np.rint(steps[at] / step).astype(np.int64) - 1))
    return Gaps(t[at], t[at + 1], step, missing)


def gap_free_stretches(t: np.ndarray, gaps: Gaps) -> list:
    """Return (first, stop) index pairs of the stretches of t between the gaps."""
    t = np.asarray(t, float)
    starts = np.searchsorted(t, gaps.end)  # the state after each gap begins a stretch
    bounds = np.concatenate([[0], starts, [t.size]])
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


__all__ = ['choose_run', 'find_gaps', 'gap_free_stretches', 'Gaps', 'MAX_RUNS',
           'namespace_hint', 'RecordedRun', 'RecordingError', 'RunSeries', 'split_runs']
