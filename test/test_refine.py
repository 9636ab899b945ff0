"""The steady-speed refinement: search, coexisting branches, learning and its file."""

import math

from hypothesis import given, settings as hypothesis_settings, strategies as st
import numpy as np
import pytest

from rotor_impact_sim.control.command_shaper import CommandShaper
from rotor_impact_sim.control.controller import ClearanceController
from rotor_impact_sim.control.learned import LearnedPairs
from rotor_impact_sim.control.refine import GAVE_UP, HOLDING, OFF, SteadyRefiner
from rotor_impact_sim.control.refiner_settings import RefinerSettings
from rotor_impact_sim.control.schedule import ClearanceSchedule, ScheduleError
from rotor_impact_sim.control.settings import ControllerSettings

TICK = 1e-3  # s
PERIOD = 0.05  # s, of the synthetic casing motion
MAX_RATE = 0.02  # m/s
SCHEDULED = (0.002, 0.003)  # m


class TwoBranchPlant:
    """A synthetic machine: the casing p2p of a pair on one of two branches, with hysteresis.

    Good branch: p2p = 0.5 + 0.2 ((c_1 - 6)^2 + (c_2 - 5)^2) mm (c in mm), least at 6/5 mm.
    But with c_1 above 4.5 mm the machine falls, `onset` s after getting there, onto the violent
    branch (8 mm) and leaves it only when c_1 goes back below 3 mm (hysteresis). So the
    better reachable setting is c_1 = 4.5 mm (or the step below it), c_2 = 5 mm.
    """

    VIOLENT = 8e-3  # m

    def __init__(self, onset=1.5):
        self.onset = onset
        self.violent = False
        self._above_since = None
        self.violent_time = 0.0
        self.longest_violent = 0.0
        self._violent_since = None

    def good(self, pair):
        c1, c2 = (1e3 * c for c in pair)
        return 1e-3 * (0.5 + 0.2 * ((c1 - 6.0) ** 2 + (c2 - 5.0) ** 2))

    def step(self, t, pair):
        """Advance to t with the stops at pair; return the casing Y [m]."""
        if pair[0] > 0.0045 + 1e-12:
            self._above_since = t if self._above_since is None else self._above_since
            if t - self._above_since >= self.onset and not self.violent:
                self.violent, self._violent_since = True, t
        else:
            self._above_since = None
        if self.violent and pair[0] < 0.003:
            self.violent = False
            self.longest_violent = max(self.longest_violent, t - self._violent_since)
        if self.violent:
            self.violent_time += TICK
            self.longest_violent = max(self.longest_violent, t - self._violent_since)
        amplitude = 0.5 * (self.VIOLENT if self.violent else self.good(pair))
        return amplitude * math.sin(2.0 * math.pi * t / PERIOD)


def drive(refiner, plant, t_end, omega=120.0, scheduled=SCHEDULED, start=0.0):
    """Run the refiner on the plant with rate-limited stops; return the stops at the end."""
    shapers = [CommandShaper(0.001, 0.05, MAX_RATE, 2e-4, c) for c in scheduled]
    t = start
    while t < t_end:
        t += TICK
        position = tuple(shaper.position for shaper in shapers)
        refiner.observe(t, plant.step(t, position))
        target = refiner.update(t, omega, position, scheduled) or scheduled
        for shaper, value, before in zip(shapers, target, position):
            shaper.update(value, TICK)
            assert abs(shaper.position - before) <= MAX_RATE * TICK + 1e-12
    return tuple(shaper.position for shaper in shapers)


def test_search_finds_the_better_branch_and_leaves_the_violent_one_within_the_bound():
    settings = RefinerSettings(settle_time=2.0)
    refiner = SteadyRefiner(settings)
    plant = TwoBranchPlant()
    final = drive(refiner, plant, 120.0)
    assert refiner.phase == HOLDING
    assert plant.violent is False
    # The best stable pair of the good branch, to the search's resolution.
    assert final[0] <= 0.0045 + 1e-9 and final[0] >= 0.004 - 1e-9
    assert final[1] == pytest.approx(0.005, abs=settings.min_step)
    # The violent branch was met (the test exercises the escape) but each stay was bounded.
    assert 1 <= refiner.escapes_total <= settings.max_escapes
    bound = settings.bound(MAX_RATE)
    assert plant.longest_violent <= bound
    assert plant.violent_time <= (settings.max_escapes + 1) * bound
    assert refiner.best_p2p < 0.5 * refiner.reference_p2p


def test_a_violent_branch_at_once_costs_a_probe_its_transient_only():
    """Violent as soon as c_1 > 4.5 mm: such probes are dropped at once, on the good branch."""
    settings = RefinerSettings(settle_time=2.0)
    refiner = SteadyRefiner(settings)
    plant = TwoBranchPlant(onset=0.0)
    final = drive(refiner, plant, 120.0)
    assert refiner.phase == HOLDING and plant.violent is False
    # Each violent probe costs an escape here (the plant keeps its branch until c_1 < 3 mm):
    # the escapes may run out one min_step short of the best stable c_1.
    assert 0.004 - 1e-9 <= final[0] <= 0.0045 + 1e-9
    assert final[1] == pytest.approx(0.005, abs=1e-9)
    assert plant.longest_violent <= settings.bound(MAX_RATE)
    assert plant.violent_time <= (settings.max_escapes + 1) * settings.bound(MAX_RATE)


def test_a_violent_branch_slower_to_build_up_than_a_window_hands_back_to_the_schedule():
    """Onset 4 s, longer than a probe's transient and window: such pairs are taken first."""
    settings = RefinerSettings(settle_time=2.0)
    refiner = SteadyRefiner(settings)
    plant = TwoBranchPlant(onset=4.0)
    final = drive(refiner, plant, 120.0)
    # Each loss ends in an escape; when they are used up the schedule is commanded.
    assert refiner.phase == GAVE_UP and final == SCHEDULED and plant.violent is False
    assert refiner.escapes_total == settings.max_escapes
    assert plant.longest_violent <= settings.bound(MAX_RATE)
    assert plant.violent_time <= (settings.max_escapes + 1) * settings.bound(MAX_RATE)


class FarBasinPlant(TwoBranchPlant):
    """A synthetic machine whose best pair lies far from the scheduled one, walled off.

    1.1 mm wherever c_1 <= 1.5 mm (the scheduled pair's plateau: c_2 does not matter there),
    0.55 mm within 0.6 mm of 6/6 mm, and 3 mm everywhere between: no small step leads from
    the schedule to the best pair (as at 105 rad/s on the model).
    """

    def good(self, pair):
        c1, c2 = (1e3 * c for c in pair)
        if c1 <= 1.5:
            return 1.1e-3
        return 0.55e-3 if max(abs(c1 - 6.0), abs(c2 - 6.0)) <= 0.6 else 3e-3

    def step(self, t, pair):
        return 0.5 * self.good(pair) * math.sin(2.0 * math.pi * t / PERIOD)


def test_the_scan_finds_a_best_pair_that_small_steps_cannot_reach_and_stays_off_the_plateau():
    settings = RefinerSettings(settle_time=2.0)
    refiner = SteadyRefiner(settings)
    scheduled = (0.001, 0.017)
    final = drive(refiner, FarBasinPlant(), 120.0, scheduled=scheduled)
    assert refiner.phase == HOLDING
    assert max(abs(c - 0.006) for c in final) <= 0.6e-3 + 1e-9
    assert refiner.best_p2p == pytest.approx(0.55e-3, rel=0.01)


def test_omega_moving_hands_back_to_the_schedule_and_the_next_visit_starts_from_what_was_learnt():
    settings = RefinerSettings(settle_time=2.0)
    refiner = SteadyRefiner(settings)
    drive(refiner, TwoBranchPlant(), 120.0)
    learned = refiner.learned.nearest(120.0)[1]['pair']
    assert refiner.update(120.1, 125.0, learned, SCHEDULED) is None  # omega moved: schedule
    assert refiner.phase == OFF
    first_probes = refiner.probes
    plant = TwoBranchPlant()
    drive(refiner, plant, 200.0, omega=120.4, start=120.1)
    assert refiner.phase == HOLDING
    assert refiner.best_p2p <= plant.good(learned) * 1.01
    # Starting from the learned pair costs far fewer probes than the first search.
    assert refiner.probes - first_probes <= first_probes / 2


def test_learned_pairs_round_trip_through_their_file(tmp_path):
    learned = LearnedPairs(1.0)
    learned.learn(117.0, (0.004, 0.006), 5.1e-4, 2.35e-3)
    learned.learn(129.25, (0.004, 0.003), 6.1e-4, 1.6e-3)
    learned.learn(117.4, (0.0045, 0.006), 5.0e-4, 2.35e-3)  # replaces the one at 117
    learned.resonance_shift = -2.5
    path = tmp_path / 'learned.yaml'
    learned.write(path)
    again = LearnedPairs.read(path, 1.0)
    assert again.entries == learned.entries
    assert again.resonance_shift == -2.5
    schedule = ClearanceSchedule.from_file(path)  # a schedule the controller can read as well
    assert schedule.clearances(117.4) == (0.0045, 0.006)
    assert list(schedule.omegas) == [117.4, 129.25]


@hypothesis_settings(max_examples=40, deadline=None)
@given(st.dictionaries(st.floats(60.0, 190.0), st.tuples(
    st.floats(1e-3, 0.05), st.floats(1e-3, 0.05), st.floats(1e-6, 0.1), st.floats(1e-6, 0.1)),
    max_size=8), st.floats(-10.0, 10.0))
def test_any_learned_file_reads_back_as_written(tmp_path_factory, entries, shift):
    learned = LearnedPairs(0.0)
    for omega, (c1, c2, p2p, reference) in entries.items():
        learned.learn(omega, (c1, c2), p2p, reference)
    learned.resonance_shift = shift
    path = tmp_path_factory.mktemp('learned') / 'learned.yaml'
    if not learned.entries:
        return  # a schedule needs an entry; write() of none is not read back
    learned.write(path)
    again = LearnedPairs.read(path, 0.0)
    assert again.entries == learned.entries and again.resonance_shift == shift


def test_a_file_that_is_not_a_learned_schedule_is_refused_by_name(tmp_path):
    path = tmp_path / 'plain.yaml'
    path.write_text('schedule:\n- {omega: 100, clearance: 0.005}\n', encoding='utf-8')
    with pytest.raises(ScheduleError, match='plain.yaml: not a learned schedule'):
        LearnedPairs.read(path)


def test_a_scheduled_pair_within_the_deadband_of_the_stops_counts_as_reached():
    """The schedule wanders with the omega estimate; the stops take it up past the deadband."""
    refiner = SteadyRefiner(RefinerSettings(settle_time=1.0))
    stops = (0.002, 0.003)
    wandering = (0.00215, 0.00288)  # 0.15 and 0.12 mm off: within the 0.2-mm deadband
    for k in range(1, 1200):
        refiner.update(1e-3 * k, 120.0, stops, wandering)
    assert refiner.phase != OFF


def test_controller_settings_refuse_a_min_step_the_deadband_would_swallow():
    with pytest.raises(ValueError, match='refinement.min_step .* must exceed deadband'):
        ControllerSettings(refinement_min_step=1e-4)
    with pytest.raises(ValueError, match='must not exceed refinement.step'):
        ControllerSettings(refinement_step=5e-4, refinement_min_step=8e-4)


@pytest.mark.parametrize('impacts, searches', [(0, False), (30, True)])
def test_the_controller_searches_only_where_the_schedule_has_the_body_reach_a_stop(
        impacts, searches):
    schedule = ClearanceSchedule([100.0, 140.0], [0.002, 0.002], [0.003, 0.003],
                                 impacts=[impacts, impacts], policy='linear')
    settings = ControllerSettings(refinement_mode='search', refinement_settle_time=1.0,
                                  schedule_adaptation='off')
    controller = ClearanceController(settings, schedule)
    controller.start((0.002, 0.003))
    omega = 120.0
    for t in TICK * np.arange(1, int(3.0 / TICK) + 1):
        controller.observe(t, baseplate=1e-3 * math.sin(omega * t),
                           baseplate_rate=1e-3 * omega * math.cos(omega * t),
                           casing=1e-4 * math.sin(omega * t))
        controller.control(t)
    assert schedule.leaves_free(omega) is not searches
    assert controller.refiner.active is searches


def test_schedule_leaves_free_only_between_entries_without_impacts():
    schedule = ClearanceSchedule([100.0, 110.0, 120.0], [0.002] * 3, impacts=[0, 0, 5])
    assert [schedule.leaves_free(w) for w in (100.0, 105.0, 110.0, 115.0, 99.0, 121.0)] == [
        True, True, True, False, False, False]
    assert not ClearanceSchedule([100.0, 110.0], [0.002] * 2).leaves_free(105.0)


def test_controller_keeps_what_it_learnt_across_a_change_of_refinement_settings():
    schedule = ClearanceSchedule([100.0, 140.0], [0.002, 0.002], [0.003, 0.003],
                                 policy='linear')
    controller = ClearanceController(ControllerSettings(refinement_mode='search'), schedule)
    controller.learned.learn(120.0, (0.004, 0.005), 5e-4, 1e-3)
    controller.configure(ControllerSettings(refinement_mode='search',
                                            refinement_settle_time=5.0))
    assert controller.refiner.learned is controller.learned
    assert controller.learned.nearest(120.3)[1]['pair'] == (0.004, 0.005)
    controller.configure(ControllerSettings(refinement_mode='off'))
    assert controller.refiner is None
    assert controller.status()['refinement_phase'] == OFF


@pytest.mark.parametrize('argv, problem', [
    (['--steady', 'nominal', '--plants', 'all'], '--plants and --steady: one at a time'),
    (['--steady', 'k_1 +11 %'], "--steady: unknown 'k_1 +11 %'"),
    (['--steady', 'nominal', '--steady-omegas', '117,50'], '50 rad/s lies outside 60-190'),
    (['--steady', 'nominal', '--steady-omegas', '117,fast'], "'fast' is not a number"),
    (['--steady-omegas', '117'], '--steady-omegas: only with --steady'),
    (['--steady', 'nominal', '--scenarios', 'ramp'], 'runs its own held omegas')])
def test_analyze_control_refuses_a_steady_study_it_cannot_run(capsys, tmp_path, argv, problem):
    from rotor_impact_sim.studies.cli import main
    code = main(['control', '--docs', str(tmp_path), '--out', str(tmp_path / 'out')] + argv)
    assert code == 2 and problem in capsys.readouterr().err
    assert not (tmp_path / 'control.md').exists()


def test_the_steady_section_reports_each_case_against_its_best_fixed_pair():
    from rotor_impact_sim.studies.control.steady import section_markdown, SteadyRow
    rows = {'refinement search': SteadyRow(
                'refinement search', 5.9e-4, settled_s=31.5, probing_mean=9e-4,
                probing_span=(3.0, 31.5), schedule_p2p=2.3e-3, probes=20, escapes=1),
            'refinement off': SteadyRow('refinement off', 2.3e-3),
            'fixed 4/6 mm': SteadyRow('fixed 4/6 mm', 5e-4),
            'fixed 1/3 mm': SteadyRow('fixed 1/3 mm', 2.0e-3)}
    text = '\n'.join(section_markdown({('nominal', 117.0): rows}, 10.0, 1))
    assert ('| nominal | 117 | 0.590 | 2.300 | 0.500 (4/6) | 1.18 | 31.5 | 0.90 (2.30) |'
            ' 20 / 1 | yes |') in text
    assert 'The goal is met in 1 of 1 cases' in text
