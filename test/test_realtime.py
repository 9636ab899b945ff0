"""The real-time runner on a fake clock: pacing, skips, slips, pause, reset, counters, exactly.

The runner (core.realtime) takes its clock as an argument. Here the clock is a number that
only moves when the runner waits or when a test says that work took time, so every deadline,
skip and stamp is known to the microsecond and no test depends on how busy the machine is.
"""

from dataclasses import fields
import math
from typing import get_type_hints

from fuzz_examples import examples
from hypothesis import example, given, settings, strategies as st
import pytest
from rotor_impact_sim.core import ModelParameters, Simulation, SimulationDiverged
from rotor_impact_sim.core.excitation import ExcitationProfile
from rotor_impact_sim.core.realtime import (_Tally, DIVERGED, FINISHED, LAG_LIMIT,
                                            MAX_LOCKED_SPAN, PAUSED, RealTimeRunner, RUNNING)
from rotor_impact_sim.core.run_records import RunSettings, TickCounters
from rotor_impact_sim.core.simulation import TICK

CONSTANT = ExcitationProfile('constant', 100.0)
START = 1000.0  # s on the fake clock when a runner is made


class FakeClock:
    """Seconds that pass only in waits and in the work a test charges."""

    def __init__(self, during_wait=None):
        self.t = START
        self.during_wait = during_wait  # called once at the start of each wait, if given

    def now(self):
        return self.t

    def wait_until(self, deadline):
        if self.during_wait is not None:
            self.during_wait()
        self.t = max(self.t, deadline)

    def wake(self):
        pass


class CostlySimulation(Simulation):
    """A Simulation whose integration to given simulated times costs clock time (or fails)."""

    def __init__(self, clock, costs=None, diverge_at=None):
        super().__init__(ModelParameters())
        self.clock = clock
        self.costs = dict(costs or {})  # tick stamp [ms] -> clock seconds its integration takes
        self.diverge_at = diverge_at  # simulated time [s] from which integration diverges

    def advance_to(self, t_end, out=None, max_steps=10_000_000):
        if self.diverge_at is not None and t_end >= self.diverge_at:
            raise SimulationDiverged(f'diverged near t = {self.t:.6f} s')
        self.clock.t += self.costs.pop(round(t_end * 1e3), 0.0)
        return super().advance_to(t_end, out, max_steps)


class Harness:
    """A runner on a fake clock that records each hand-over: (clock time, stamp [s], sample)."""

    def __init__(self, settings=RunSettings(), costs=None, publish_costs=None,
                 during_wait=None, diverge_at=None, paused=False):
        self.clock = FakeClock(during_wait)
        self.simulation = CostlySimulation(self.clock, costs, diverge_at)
        self.ticks = []
        self.notices = []
        self.publish_costs = dict(publish_costs or {})  # stamp [ms] -> clock s publishing takes
        self.runner = RealTimeRunner(self.simulation, settings, CONSTANT, self._on_tick,
                                     lambda level, text: self.notices.append((level, text)),
                                     clock=self.clock, paused=paused)

    def _on_tick(self, sample):
        stamp = sample[TICK['t']]
        self.ticks.append((self.clock.t, stamp, sample.copy()))
        self.clock.t += self.publish_costs.pop(round(stamp * 1e3), 0.0)

    def run(self, steps=None):
        """Step until the runner ends (or `steps` passes)."""
        count = 0
        while self.runner.state not in (FINISHED,) and (steps is None or count < steps):
            self.runner.step()
            count += 1

    def stamps_ms(self):
        return [round(stamp * 1e3) for _, stamp, _ in self.ticks]


def test_the_counts_of_a_fresh_run_are_tick_counters_defaults_of_their_declared_types():
    declared = get_type_hints(TickCounters)
    assert get_type_hints(_Tally) == declared  # the tally declares each count as it is
    counters = Harness(paused=True).runner.counters
    assert counters == TickCounters()
    for item in fields(TickCounters):
        assert type(getattr(counters, item.name)) is declared[item.name], item.name


def test_on_time_each_tick_goes_out_at_its_deadline_with_its_stamp():
    harness = Harness(RunSettings(1.0, 1000.0, 0.5))
    harness.run()
    assert harness.stamps_ms() == list(range(1, 501))
    assert all(wall - START == pytest.approx(stamp, abs=1e-9)
               for wall, stamp, _ in harness.ticks)
    counters = harness.runner.counters
    assert (counters.published, counters.skipped, counters.slips) == (500, 0, 0)
    assert harness.notices[-1] == (
        'info', 'duration reached at t = 0.500000 s: exiting (500 ticks published, 0 skipped)')


def test_a_duration_already_past_is_refused_and_a_later_one_ends_the_run_there():
    harness = Harness(RunSettings(1.0, 1000.0, 0.0))
    harness.run(steps=300)
    now = harness.simulation.t
    assert now > 0.25
    with pytest.raises(ValueError, match=f'duration 0.25 s is already past: the simulated '
                                         f'time is {now:.3f} s'):
        harness.runner.check_settings(RunSettings(1.0, 1000.0, 0.25))
    harness.runner.check_settings(RunSettings(1.0, 1000.0, 0.0))  # no limit
    later = RunSettings(1.0, 1000.0, round(now + 0.1, 3))
    harness.runner.check_settings(later)
    harness.runner.configure(later)
    harness.run()
    assert harness.runner.state == FINISHED
    assert harness.simulation.t == pytest.approx(later.duration)


def test_a_stall_skips_the_missed_ticks_and_sends_no_burst():
    # Publishing tick 100 takes 10.5 ms: ticks 101-110 are past due, 111 is the next ahead.
    harness = Harness(RunSettings(1.0, 1000.0, 0.2), publish_costs={100: 0.0105})
    harness.run()
    stamps = harness.stamps_ms()
    assert stamps[:100] == list(range(1, 101))
    assert stamps[100:] == list(range(111, 201))
    walls = [wall for wall, _, _ in harness.ticks]
    assert all(later - earlier >= 1e-3 - 1e-9 for earlier, later in zip(walls, walls[1:]))
    counters = harness.runner.counters
    assert (counters.published, counters.skipped, counters.slips) == (190, 10, 0)


def test_the_tick_that_reaches_the_duration_is_never_skipped():
    # A stall near the end: ticks 997-999 are skipped, the last one (1000) goes out late.
    harness = Harness(RunSettings(1.0, 1000.0, 1.0), publish_costs={996: 0.0105})
    harness.run()
    assert harness.stamps_ms()[-2:] == [996, 1000]
    counters = harness.runner.counters
    assert counters.published + counters.skipped == 1000
    assert (counters.published, counters.skipped) == (997, 3)
    assert harness.runner.state == FINISHED


def test_a_late_sample_goes_out_alone_and_a_very_late_one_re_anchors_the_time_base():
    # Integrating tick 50 takes 4.5 ms (late, no slip): it goes out at once, 51-53 are
    # skipped. Integrating tick 100 takes 0.2 s (> LAG_LIMIT): it goes out at once and the
    # time base moves by its lateness, so the following ticks are on time again.
    harness = Harness(RunSettings(1.0, 1000.0, 0.2), costs={50: 0.0045, 100: 0.2})
    harness.run()
    stamps = harness.stamps_ms()
    assert stamps[49:51] == [50, 54]
    wall_of = {round(stamp * 1e3): wall for wall, stamp, _ in harness.ticks}
    assert wall_of[50] - START == pytest.approx(0.0535)
    assert wall_of[100] - wall_of[99] == pytest.approx(0.2)
    assert wall_of[101] - wall_of[100] == pytest.approx(0.001)
    counters = harness.runner.counters
    assert (counters.skipped, counters.slips) == (3, 1)
    assert counters.slip_time == pytest.approx(0.199)
    assert counters.slip_time > LAG_LIMIT
    assert counters.published + counters.skipped == 200
    assert any(level == 'warning' and 're-anchored' in text for level, text in harness.notices)


def test_report_gives_the_period_and_the_totals():
    harness = Harness(RunSettings(1.0, 1000.0, 0.0), publish_costs={10: 0.0035})
    harness.run(steps=20)
    first = harness.runner.report()
    assert (first.period.published, first.period.skipped) == (20, 3)
    assert first.lag_max == pytest.approx(0.0035)  # tick 10 went out 3.5 ms late
    assert first.casing_min <= first.casing_max
    harness.run(steps=5)
    second = harness.runner.report()
    assert (second.period.published, second.total.published, second.total.skipped) == (
        5, 25, 3)
    assert second.period_wall == pytest.approx(0.005)
    assert second.sim_time == pytest.approx(0.028)


def test_real_time_factor_scales_simulated_time_per_tick():
    harness = Harness(RunSettings(2.0, 1000.0, 0.1))
    harness.run()
    assert harness.stamps_ms() == list(range(2, 101, 2))
    assert harness.ticks[-1][0] - START == pytest.approx(0.05)


def test_as_fast_as_possible_never_waits():
    harness = Harness(RunSettings(0.0, 1000.0, 0.3))
    harness.run()
    assert harness.stamps_ms() == list(range(1, 301))
    assert harness.clock.t == START
    assert harness.runner.counters.skipped == 0


def test_publish_rate_zero_integrates_without_handing_anything_over():
    harness = Harness(RunSettings(1.0, 0.0, 0.1))
    harness.run()
    assert harness.ticks == []
    assert harness.runner.counters.simulated == pytest.approx(0.1)
    assert harness.clock.t - START == pytest.approx(0.1)


@pytest.mark.parametrize('factor', [0.0, 1.0])
def test_stop_ends_the_run_within_a_locked_piece_even_in_a_long_tick(factor):
    """A slow publish_rate makes one tick long (100 s here); Ctrl-C must not wait for it."""
    harness = Harness(RunSettings(factor, 0.01))
    advance_to = harness.simulation.advance_to

    def advance_then_stop(t_end, out=None, max_steps=10_000_000):
        impacts = advance_to(t_end, out, max_steps)
        harness.runner.stop()  # as the node's Ctrl-C does, from another thread
        return impacts
    harness.simulation.advance_to = advance_then_stop
    harness.runner.run()
    assert harness.simulation.t <= MAX_LOCKED_SPAN
    assert harness.ticks == []


def test_pause_stops_ticks_and_resume_continues_without_a_jump():
    harness = Harness(RunSettings(1.0, 1000.0, 0.0))
    harness.run(steps=30)
    assert harness.runner.pause() == (True, 'paused at t = 0.030000 s')
    harness.run(steps=10)  # idle: the clock moves, nothing goes out
    assert harness.stamps_ms() == list(range(1, 31))
    assert harness.runner.state == PAUSED
    assert harness.runner.resume()[0]
    resumed = harness.clock.t
    harness.run(steps=5)
    # The tick integrated before the pause goes out first, one tick after the resume.
    assert harness.stamps_ms()[30:] == [31, 32, 33, 34, 35]
    assert harness.ticks[30][0] == pytest.approx(resumed + 1e-3)
    counters = harness.runner.counters
    assert counters.published + counters.skipped == 35


def test_a_pause_during_the_wait_keeps_the_integrated_tick_for_the_resume():
    harness = None
    paused = []

    def pause_at_tick_10():
        if len(harness.ticks) == 9 and not paused:
            paused.append(harness.runner.pause())
    harness = Harness(RunSettings(1.0, 1000.0, 0.0), during_wait=pause_at_tick_10)
    harness.run(steps=12)
    assert harness.stamps_ms() == list(range(1, 10))
    harness.runner.resume()
    harness.run(steps=3)
    assert harness.stamps_ms() == list(range(1, 13))


def test_resume_runs_its_gate_before_the_first_tick_and_starts_the_clock_after_it():
    harness = Harness(RunSettings(1.0, 1000.0, 0.0), paused=True)
    harness.run(steps=3)
    assert harness.ticks == []

    def slow_gate():
        harness.clock.t += 0.5  # e.g. waiting for subscribers to match
    harness.runner.resume(slow_gate)
    harness.run(steps=3)
    assert harness.stamps_ms() == [1, 2, 3]
    assert harness.runner.counters.skipped == 0


def test_reset_starts_again_at_zero_and_keeps_counting():
    harness = Harness(RunSettings(1.0, 1000.0, 0.0))
    harness.run(steps=40)
    message = harness.runner.reset(ModelParameters(), CONSTANT)
    assert message == "reset to t = 0 s (running, gravity_reference 'equilibrium')"
    harness.run(steps=3)
    assert harness.stamps_ms() == list(range(1, 41)) + [1, 2, 3]
    assert harness.runner.counters.published == 43
    first, again = harness.ticks[0][2], harness.ticks[40][2]
    assert again.tolist() == first.tolist()  # the same run again, from rest


def test_a_change_of_rate_continues_from_the_last_deadline():
    harness = Harness(RunSettings(1.0, 1000.0, 0.0))
    harness.run(steps=100)
    harness.runner.configure(RunSettings(1.0, 500.0, 0.0))
    harness.run(steps=2)
    assert harness.stamps_ms()[-3:] == [100, 102, 104]
    assert harness.ticks[-1][0] - START == pytest.approx(0.104)


def test_divergence_stops_the_ticks_and_reset_recovers():
    harness = Harness(RunSettings(1.0, 1000.0, 0.0), diverge_at=0.0205)
    harness.run(steps=30)
    assert harness.stamps_ms() == list(range(1, 21))
    assert harness.runner.state == DIVERGED
    assert any(level == 'error' and 'call ~/reset' in text for level, text in harness.notices)
    assert not harness.runner.resume()[0]
    harness.simulation.diverge_at = None
    harness.runner.reset(ModelParameters(), CONSTANT)
    assert harness.runner.state == RUNNING
    harness.run(steps=2)
    assert harness.stamps_ms()[-2:] == [1, 2]


def test_a_clearance_command_is_in_force_at_once_and_its_latency_measured():
    harness = Harness(RunSettings(1.0, 1000.0, 0.0))
    harness.run(steps=10)
    stamp_ns = round(harness.ticks[-1][1] * 1e9)
    harness.clock.t += 0.0015  # the command arrives 1.5 ms after that state's deadline
    harness.runner.set_clearances(0.004, 0.005, answers_stamp_ns=stamp_ns)
    assert (harness.runner.params.upper_clearance, harness.runner.params.lower_clearance) == (
        0.004, 0.005)
    harness.runner.set_clearances(0.004, 0.005, answers_stamp_ns=123)  # no such state
    latency = harness.runner.report().latency
    assert latency['count'] == 1 and latency['p99'] == pytest.approx(0.0015)
    assert latency['unmatched_total'] == 1
    assert latency['p99_total'] == pytest.approx(0.0015, abs=5e-5)


def test_omega_alone_may_not_change_under_a_ramp():
    harness = Harness(RunSettings(1.0, 1000.0, 0.0))
    ramp = ExcitationProfile('ramp', 100.0, (0.0, 1.0), (100.0, 120.0))
    harness.runner.set_parameters(ModelParameters(), ramp)
    with pytest.raises(ValueError, match='applies only while excitation_profile'):
        harness.runner.set_parameters(ModelParameters(excitation_frequency=110.0))
    assert harness.runner.params.excitation_frequency == 100.0


def test_run_settings_refuse_bad_values_by_name():
    for name in ('real_time_factor', 'publish_rate', 'duration'):
        for value in (-1.0, math.nan, math.inf):
            with pytest.raises(ValueError, match=name):
                RunSettings(**{name: value})


@settings(max_examples=examples(60), deadline=None)
@given(factor=st.floats(0.0, 1000.0), rate=st.floats(0.0, 10000.0))
@example(factor=5e-324, rate=250.0)
@example(factor=1.0, rate=5e-324)
@example(factor=5e-324, rate=0.0)
def test_any_accepted_pace_ticks_at_finite_deadlines(factor, rate):
    # Tiny positive rates (subnormals) make 1 / rate overflow or factor / rate round to 0.
    try:
        settings_ = RunSettings(factor, rate, 1e-3)
    except ValueError as error:
        assert 'must be 0 or >=' in str(error)
        return
    harness = Harness(settings_)
    harness.run(steps=3)
    assert math.isfinite(harness.clock.t)
    assert all(level == 'info' for level, _ in harness.notices)


@settings(max_examples=examples(60), deadline=None)
@given(stalls=st.dictionaries(st.integers(1, 299), st.floats(0.0, 0.3), max_size=8),
       rate=st.sampled_from([250.0, 1000.0]), factor=st.sampled_from([0.5, 1.0, 3.0]))
def test_published_plus_skipped_is_the_number_of_ticks(stalls, rate, factor):
    duration = 300 * factor / rate
    harness = Harness(RunSettings(factor, rate, duration), publish_costs={
        round(k * factor / rate * 1e3): cost for k, cost in stalls.items()})
    harness.run()
    counters = harness.runner.counters
    assert counters.published == len(harness.ticks)
    assert counters.published + counters.skipped == 300
    stamps = [stamp for _, stamp, _ in harness.ticks]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert stamps[-1] == pytest.approx(duration)
    walls = [wall for wall, _, _ in harness.ticks]
    assert all(b >= a for a, b in zip(walls, walls[1:]))
