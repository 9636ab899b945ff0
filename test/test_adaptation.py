"""The resonance shift estimate on synthetic free-response maps, alone and in the controller.

The model's free casing p2p is a rising function of omega below a resonance; a plant whose
resonance lies delta higher answers p(omega) = P(omega - delta). The estimate must converge
to delta, stay at 0 on the model's own plant, stay within max_shift whatever it is fed, and
take nothing from windows in which the clearances or omega moved.
"""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rotor_impact_sim.control import ClearanceController, ClearanceSchedule, ControllerSettings
from rotor_impact_sim.control.adaptation import ResonanceShiftEstimator
from rotor_impact_sim.core import ModelParameters
from rotor_impact_sim.studies.control.plants import best_fixed, PLANTS, verdict

OMEGAS = np.arange(60.0, 122.0, 2.0)  # rad/s
RESONANCE = 103.5  # rad/s


def model_p2p(omega):
    """Return a free response [m] like the schedule's: rising toward the resonance."""
    return 2e-4 / np.abs(1.0 - (np.asarray(omega) / RESONANCE) ** 2)


FREE = OMEGAS <= 92.0  # the entries above have impacts in the model
FREE_P2P = model_p2p(OMEGAS)


def estimator(**changes):
    values = {'window': 1.0, 'time_constant': 2.0, 'max_shift': 10.0, 'deadzone': 1.0,
              'omega_band': 2.0}
    values.update(changes)
    return ResonanceShiftEstimator(OMEGAS, FREE_P2P, FREE, **values)


def hold(shift_estimator, omega, delta, seconds, start=0.0, position=(0.007, 0.015),
         period=0.01):
    """Feed the plant's p2p at constant omega for seconds; return the last shift."""
    shift = None
    for t in start + period * np.arange(1, int(round(seconds / period)) + 1):
        shift = shift_estimator.update(t, omega, float(model_p2p(omega - delta)), position)
    return shift


# At 90 rad/s with the resonance 5 rad/s lower the plant answers what the model would at
# 95 rad/s, where the schedule sets impacts: the model's free p2p is read there too.
@pytest.mark.parametrize('omega, delta', [(86.0, -5.0), (86.0, -2.5), (86.0, 3.0),
                                          (86.0, 5.1), (90.0, -5.0), (70.0, 8.0)])
def test_the_estimate_converges_to_the_shift_of_the_resonance(omega, delta):
    shift_estimator = estimator()
    shift = hold(shift_estimator, omega, delta, 20.0)
    # Applied once settled within half the deadzone (1 rad/s); where the schedule is then
    # read, the model's body impacts (omega - delta > 92), and the estimate stays there.
    assert shift == pytest.approx(delta, abs=0.5) and shift == shift_estimator.estimate
    if omega - delta <= 92.0:
        # Within what reading the model linearly between entries 2 rad/s apart allows.
        assert shift == pytest.approx(delta, abs=0.1)


def test_the_models_own_plant_is_not_adapted():
    shift_estimator = estimator()
    for omega in (70.0, 80.0, 90.0):
        assert hold(shift_estimator, omega, 0.0, 5.0) == 0.0
    assert shift_estimator.estimate == pytest.approx(0.0, abs=1e-9)
    assert shift_estimator.updates > 0


def test_a_shift_within_the_deadzone_is_estimated_but_not_applied():
    shift_estimator = estimator(deadzone=1.0)
    assert hold(shift_estimator, 86.0, 0.8, 20.0) == 0.0
    assert shift_estimator.estimate == pytest.approx(0.8, abs=0.1)


def test_the_shift_is_bounded_by_max_shift():
    shift_estimator = estimator(max_shift=3.0)
    assert hold(shift_estimator, 90.0, 20.0, 30.0) == pytest.approx(3.0)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(50.0, 200.0), st.floats(0.0, 0.1)), min_size=1,
                max_size=200),
       st.floats(0.0, 20.0))
def test_whatever_it_is_fed_the_shift_stays_within_max_shift(samples, max_shift):
    shift_estimator = estimator(max_shift=max_shift, time_constant=0.05)
    for index, (omega, p2p) in enumerate(samples):
        shift = shift_estimator.update(0.5 * index, omega, p2p, (0.007, 0.015))
        assert abs(shift) <= max_shift and math.isfinite(shift)


def test_nothing_is_taken_while_the_clearances_move_or_omega_wanders():
    moving = estimator()
    for k in range(1, 2001):
        t = 0.01 * k
        moving.update(t, 86.0, float(model_p2p(86.0 - 4.0)), (0.007 + 1e-6 * k, 0.015))
    assert moving.updates == 0 and moving.estimate == 0.0
    wandering = estimator(omega_band=2.0)
    for k in range(1, 2001):
        t = 0.01 * k
        omega = 80.0 + 5.0 * math.sin(2.0 * math.pi * t / 0.8)  # 10 rad/s swings within 1 s
        wandering.update(t, omega, float(model_p2p(omega - 4.0)), (0.007, 0.015))
    assert wandering.updates == 0


def test_only_the_rising_branch_is_read_and_only_where_the_body_is_free():
    free = np.ones(OMEGAS.shape, dtype=bool)
    free[(OMEGAS > 92.0) & (OMEGAS < 110.0)] = False  # impacts through the resonance
    shift_estimator = ResonanceShiftEstimator(OMEGAS, FREE_P2P, free, 1.0, 2.0, 10.0, 1.0, 2.0)
    assert shift_estimator.branches == [(0, int(np.argmax(FREE_P2P)))]  # up to the resonance
    hold(shift_estimator, 100.0, 4.0, 5.0)  # inside the impact region
    hold(shift_estimator, 116.0, 4.0, 5.0)  # above the resonance: falling
    assert shift_estimator.updates == 0
    # A p2p beyond what the model's free branch reaches says nothing.
    hold(shift_estimator, 90.0, 0.0, 5.0, position=(0.007, 0.015))
    count = shift_estimator.updates
    for k in range(1, 500):
        shift_estimator.update(5.0 + 0.01 * k, 90.0, 1.0, (0.007, 0.015))
    assert shift_estimator.updates == count


def synthetic_schedule():
    upper = np.where(FREE, 0.007, 0.002)
    return ClearanceSchedule(OMEGAS, upper, np.full(OMEGAS.shape, 0.015),
                             impacts=np.where(FREE, 0, 30), free_p2p=FREE_P2P,
                             policy='linear')


def run_plant(controller, omega, delta, seconds, tick=1e-3):
    """Baseplate at omega, casing at the plant's free response P(omega - delta)."""
    amplitude = 0.5 * float(model_p2p(omega - delta))
    for t in tick * np.arange(1, int(round(seconds / tick)) + 1):
        phase = omega * t
        controller.observe(t, baseplate=1e-3 * math.sin(phase),
                           baseplate_rate=1e-3 * omega * math.cos(phase),
                           casing=amplitude * math.sin(phase - 0.3))
        controller.control(t)


def test_the_controller_reads_its_schedule_at_omega_minus_the_shift():
    schedule = synthetic_schedule()
    adaptive = ClearanceController(ControllerSettings(), schedule)
    adaptive.start((0.007, 0.015))
    run_plant(adaptive, 88.0, 4.0, 15.0)
    status = adaptive.status()
    # The sampled sine's p2p falls a little short of its amplitude: the estimate, not exact.
    assert status['resonance_shift_rad_s'] == pytest.approx(4.0, abs=0.3)
    assert status['omega_used_rad_s'] == pytest.approx(
        88.0 - status['resonance_shift_rad_s'], abs=0.5)
    off = ClearanceController(ControllerSettings(schedule_adaptation='off'), schedule)
    off.start((0.007, 0.015))
    run_plant(off, 88.0, 4.0, 3.0)
    assert off.adapter is None and math.isnan(off.status()['resonance_shift_rad_s'])
    assert off.status()['omega_used_rad_s'] == pytest.approx(88.0, abs=0.1)


def test_a_controller_that_does_not_know_where_the_stops_are_commands_from_its_first_estimate():
    # Without clearance/state the node starts from the first target: the adaptation then
    # sees no position until the first command, and must neither measure nor fail there.
    controller = ClearanceController(ControllerSettings(), synthetic_schedule())
    controller.start(None)
    run_plant(controller, 88.0, 4.0, 3.0)
    assert controller.position is not None and controller.activity == 'running'


def test_a_schedule_without_the_models_free_response_runs_unadapted():
    schedule = ClearanceSchedule(OMEGAS, np.full(OMEGAS.shape, 0.007), impacts=None)
    controller = ClearanceController(ControllerSettings(), schedule)
    assert controller.adapter is None


def test_the_shipped_schedule_carries_a_rising_free_response_up_to_the_resonance():
    from rotor_impact_sim.studies.control.scenario import default_schedule
    schedule = default_schedule(ControllerSettings())
    adapter = ClearanceController(ControllerSettings(), schedule).adapter
    (first, last), = adapter.branches
    assert schedule.omegas[first] == 60.0 and 103.0 < schedule.omegas[last] < 110.0
    assert [w for w in (60.0, 92.0, 94.0, 160.0) if adapter._free_at(w)] == [60.0, 92.0, 160.0]


def test_plants_change_one_parameter_each():
    nominal = ModelParameters()
    for plant in PLANTS.values():
        changed = {name for name in nominal.__dataclass_fields__
                   if getattr(plant.parameters(nominal), name) != getattr(nominal, name)}
        assert changed == {name for name, _ in plant.factors}


def test_the_verdict_needs_both_numbers_below_both_best_fixed_settings():
    rows = {'default controller': {'mean': 1.0, 'worst': 5.0},
            'fixed 2 mm': {'mean': 1.5, 'worst': 9.0}, 'fixed 8 mm': {'mean': 3.0, 'worst': 6.0},
            'fixed 2/8 mm': {'mean': 1.2, 'worst': 4.0}}
    assert best_fixed(rows, pairs=False) == ('fixed 2 mm', 'fixed 8 mm')
    assert verdict(rows) == (True, False)


def test_the_plants_section_is_replaced_in_place_and_kept_by_the_full_report(tmp_path):
    from rotor_impact_sim.studies.control.plants import (kept_section, SECTION_END, SECTION_START,
                                                         write_section)
    page = tmp_path / 'control.md'
    page.write_text('# page\n\nbody\n', encoding='utf-8')
    write_section(page, [SECTION_START, 'first', SECTION_END])
    write_section(page, [SECTION_START, 'second', SECTION_END])
    text = page.read_text(encoding='utf-8')
    assert text.startswith('# page\n\nbody\n') and text.count(SECTION_START) == 1
    assert kept_section(text) == [SECTION_START, 'second', SECTION_END]
    assert kept_section('# page without it') == []
