"""The ROS-free control core on exact signals, steps and ramps.

Estimator, sliding p2p, schedule, actuator model, extremum seeking, watchdog, the controller
that ties them, and a short closed-loop run of the scenario runner.
"""

import math
from pathlib import Path

from hypothesis import example, given, strategies as st
import numpy as np
import pytest
from rotor_impact_sim.control import (ClearanceController, ClearanceSchedule, CommandShaper,
                                      ControllerSettings, ExtremumSeeker, FrequencyEstimator,
                                      ScheduleError, SETTINGS, SlidingPeakToPeak, Watchdog)
from rotor_impact_sim.control.extremum import scan_levels
from rotor_impact_sim.control.watchdog import HOLDING, RUNNING, SAFE, WAITING
from rotor_impact_sim.core import ModelParameters
from rotor_impact_sim.core.model import excitation_phase, piecewise_linear_profile
from rotor_impact_sim.studies.control.scenario import (run_controlled, run_fixed, Scenario,
                                                       sliding_p2p)
import yaml

REPOSITORY = Path(__file__).resolve().parent.parent
SCHEDULE = REPOSITORY / 'config' / 'clearance_schedule.yaml'
TICK = 1e-3  # s, the node's publish period
A = 1e-3  # m


def baseplate(times, omegas, t_end, tick=TICK, amplitude=A, rise=1.0, offset=0.0,
              rates=False):
    """(t, y_z, omega) of equation (6) for a piecewise-linear omega, sampled every tick.

    rates=True returns (t, (y_z, dy_z/dt), omega).
    """
    profile = piecewise_linear_profile(times, omegas)
    t = tick * np.arange(1, int(round(t_end / tick)) + 1)
    theta = np.array([excitation_phase(v, *profile)[0] for v in t])
    omega = np.array([excitation_phase(v, *profile)[1] for v in t])
    envelope = amplitude * (1 - np.exp(-rise * t))
    y = envelope * np.sin(theta) + offset
    if not rates:
        return t, y, omega
    rate = (amplitude * rise * np.exp(-rise * t) * np.sin(theta)
            + envelope * omega * np.cos(theta))
    return t, (y, rate), omega


def estimates(t, y, estimator=None):
    """Estimates at every sample of y, or of (y, dy/dt) if y is a pair."""
    estimator = estimator or FrequencyEstimator()
    out = np.full(t.shape, np.nan)
    y, rate = y if isinstance(y, tuple) else (y, [None] * len(t))
    for i, (a, b, c) in enumerate(zip(t, y, rate)):
        estimator.update(a, b, c)
        value = estimator.estimate(a)
        if value is not None:
            out[i] = value
    return out


# --- frequency estimator --------------------------------------------------------------------
@pytest.mark.parametrize('omega', [60.0, 100.0, 160.0, 190.0])
def test_estimator_on_a_constant_omega(omega):
    t, y, _ = baseplate([0.0], [omega], 2.0)
    found = estimates(t, y)
    period = 2 * math.pi / omega
    assert np.all(np.isnan(found[t < 1.9 * period]))  # needs two agreeing periods
    steady = found[t > 3.5 * period]
    assert np.all(np.abs(steady / omega - 1) < 2e-4)


def test_estimator_follows_a_step_within_1_percent_well_inside_2_s():
    t, y, omega = baseplate([1.0, 1.0], [100.0, 130.0], 4.0)
    found = estimates(t, y)
    error = np.abs(found / omega - 1)
    after = t > 1.0
    bad = after & ~(error < 0.01)
    settle = t[np.nonzero(bad)[0][-1]] - 1.0
    assert settle < 0.2  # 3 periods of 130 rad/s = 0.15 s; the target is 2 s
    assert np.all(error[t > 3.0] < 2e-4)
    down_t, down_y, down_omega = baseplate([1.0, 1.0], [160.0, 90.0], 4.0)
    error = np.abs(estimates(down_t, down_y) / down_omega - 1)
    assert np.all(error[down_t > 1.3] < 0.01)


@pytest.mark.parametrize('omegas', [(100.0, 130.0), (135.0, 105.0), (105.0, 135.0)])
def test_estimator_sees_a_step_from_its_last_period_within_a_period_and_a_half(omegas):
    # At 13 phases of the step: within 1 % after 0.05-0.09 s; the history alone
    # (step_threshold 0) takes twice as long. In between the estimate stays between the two.
    def settling(estimator, t_step):
        t, y, omega = baseplate([t_step, t_step], omegas, t_step + 1.0)
        found = estimates(t, y, estimator)
        after = t > t_step
        bad = after & ~(np.abs(found / omega - 1) < 0.01)
        inside = found[after & ~np.isnan(found)]
        assert np.all((inside > 0.99 * min(omegas)) & (inside < 1.01 * max(omegas)))
        return t[np.nonzero(bad)[0][-1]] - t_step
    steps = np.linspace(1.0, 1.0 + 2 * math.pi / min(omegas), 13)
    fast = [settling(FrequencyEstimator(), t_step) for t_step in steps]
    slow = [settling(FrequencyEstimator(step_threshold=0.0), t_step) for t_step in steps]
    assert max(fast) < 1.5 * 2 * math.pi / min(omegas) + 0.005
    assert min(slow) > 1.4 * max(fast)


@pytest.mark.parametrize('seed', range(12))
def test_a_step_seen_from_the_last_period_survives_dropped_states(seed):
    # 250 Hz states, gaps of 1-6 missing ticks now and then, around steps 105 -> 135 -> 105:
    # a crossing lost in a gap must neither fail the estimator nor give a wrong value.
    t, samples, omega = baseplate([1.0, 1.0, 2.0, 2.0], [105.0, 135.0, 135.0, 105.0], 3.0,
                                  tick=4e-3, rates=True)
    generator = np.random.default_rng(seed)
    keep = np.ones(t.size, dtype=bool)
    for start in generator.choice(t.size, 30, replace=False):
        keep[start:start + generator.integers(1, 7)] = False
    found = estimates(t[keep], (samples[0][keep], samples[1][keep]))
    t, omega = t[keep], omega[keep]
    valid = ~np.isnan(found) & (t > 0.5)
    near_a_step = (np.abs(t - 1.0) < 0.2) | (np.abs(t - 2.0) < 0.2)
    assert np.all(np.abs(found[valid & ~near_a_step] / omega[valid & ~near_a_step] - 1) < 0.01)
    assert np.all((found[valid] > 0.99 * 105.0) & (found[valid] < 1.01 * 135.0))


@pytest.mark.parametrize('half_periods', [4, 8, 20])
def test_a_step_stands_until_the_mean_holds_only_crossings_after_it(half_periods):
    # A step of 15 % leaves the history whole; the longer the history, the longer its mean
    # mixes both omegas. The last period stands for it until then: within 1 % after
    # 1.5 periods of 115 rad/s, and never off again.
    t, y, omega = baseplate([1.0, 1.0], [100.0, 115.0], 2.0)
    found = estimates(t, y, FrequencyEstimator(half_periods=half_periods))
    after = t > 1.0
    bad = after & ~(np.abs(found / omega - 1) < 0.01)
    assert t[np.nonzero(bad)[0][-1]] - 1.0 < 1.5 * 2 * math.pi / 100.0 + 0.005
    alone = FrequencyEstimator(half_periods=half_periods, step_threshold=0.0)
    bad = after & ~(np.abs(estimates(t, y, alone) / omega - 1) < 0.01)
    assert t[np.nonzero(bad)[0][-1]] - 1.0 > 0.1


@pytest.mark.parametrize('silence, seen_early', [(0.3, True), (1.5, False)])
def test_a_step_seen_from_the_last_period_needs_a_trusted_estimate_shortly_before(
        silence, seen_early):
    # 100 rad/s, then no signal for `silence` s, then 130 rad/s: within step_memory (1 s) of
    # the last trusted estimate the new omega counts as a step and is seen after one period;
    # later the estimator waits for two agreeing periods, as at start-up.
    estimator = FrequencyEstimator()
    t, y, _ = baseplate([0.0], [100.0], 1.0)
    estimates(t, y, estimator)
    quiet = 1.0 + TICK * np.arange(1, int(round(silence / TICK)) + 1)
    estimates(quiet, np.zeros(quiet.size), estimator)
    restart = quiet[-1]
    t, y, omega = baseplate([0.0], [130.0], 0.3, rise=1e3)
    found = estimates(restart + t, y, estimator)
    period = 2 * math.pi / 130.0
    early = t < 1.9 * period
    assert np.any(np.abs(found[early] / 130.0 - 1) < 0.01) == seen_early
    assert np.all(np.abs(found[t > 0.25] / 130.0 - 1) < 1e-3)
    with pytest.raises(ValueError, match='step_threshold'):
        FrequencyEstimator(step_threshold=1.0)


def test_estimator_follows_the_scenario_ramp():
    t, y, omega = baseplate([1.0, 61.0], [90.0, 160.0], 61.0)
    error = np.abs(estimates(t, y) / omega - 1)
    assert np.nanmax(error[t > 0.2]) < 2e-3  # lags about one period of a slow ramp
    assert not np.any(np.isnan(error[t > 0.2]))


def test_estimator_ignores_an_offset_and_noise_around_zero():
    t, y, omega = baseplate([0.0], [120.0], 3.0, rise=50.0, offset=0.3 * A)
    error = np.abs(estimates(t, y) / omega - 1)
    assert np.all(error[t > 1.0] < 1e-3)  # alternate half-periods unequal, the pair is not
    generator = np.random.default_rng(4)
    t, y, omega = baseplate([0.0], [120.0], 3.0)
    noisy = y + generator.normal(0.0, 0.02 * A, y.shape)
    error = np.abs(estimates(t, noisy) / omega - 1)
    assert np.all(error[t > 1.0] < 0.01)
    # Noise of 5 % of the amplitude: with the default hysteresis the estimate is there all
    # the time and within 2 %; without it the noise adds crossings, which the checks catch:
    # the estimate is then missing half of the time, but still not wrong.
    noisy = y + generator.normal(0.0, 0.05 * A, y.shape)
    late = t > 1.0
    found = estimates(t, noisy)
    assert np.all(np.abs(found[late] / omega[late] - 1) < 0.02)
    found = estimates(t, noisy, FrequencyEstimator(hysteresis=0.0))
    assert np.mean(np.isnan(found[late])) > 0.3
    assert np.nanmax(np.abs(found[late] / omega[late] - 1)) < 0.02


@pytest.mark.parametrize('with_rates, drops, valid_fraction', [
    (False, 30, 0.95), (True, 30, 0.95), (False, 150, 0.4), (True, 150, 0.6)])
def test_estimator_is_none_rather_than_wrong_when_samples_go_missing(with_rates, drops,
                                                                     valid_fraction):
    # 250 Hz states with gaps of 1-6 missing ticks now and then (30 gaps: about 7 % of the
    # states, what a loaded machine was seen to drop; 150: a third): a crossing inside a gap
    # must not be guessed, nor two half-periods taken for one. With the rates (the node has
    # the baseplate velocity) crossings are located across longer gaps.
    t, samples, omega = baseplate([0.0], [125.0], 6.0, tick=4e-3, rates=True)
    generator = np.random.default_rng(3)
    keep = np.ones(t.size, dtype=bool)
    for start in generator.choice(t.size, drops, replace=False):
        keep[start:start + generator.integers(1, 7)] = False
    kept = (samples[0][keep], samples[1][keep]) if with_rates else samples[0][keep]
    estimator = FrequencyEstimator()
    found = estimates(t[keep], kept, estimator)
    late = t[keep] > 0.5
    valid = ~np.isnan(found) & late
    assert np.all(np.abs(found[valid] / omega[keep][valid] - 1) < 0.01)
    assert np.mean(valid[late]) > valid_fraction and estimator.bridged > 0
    # The same without the checks shows what they prevent.
    careless = FrequencyEstimator(max_phase_step=1e9, phase_tolerance=0.49, max_skip=1000)
    found = estimates(t[keep], kept, careless)
    assert np.nanmax(np.abs(found[late] / omega[keep][late] - 1)) > 0.02


def test_crossings_from_rates_are_exact_to_a_fraction_of_the_tick():
    # 190 rad/s sampled every 8 ms (1.5 rad per sample): linear interpolation is off, the
    # cubic through values and rates is not.
    t, samples, omega = baseplate([0.0], [190.0], 3.0, tick=8e-3, rise=50.0, rates=True)
    cubic = estimates(t, samples)
    linear = estimates(t, samples[0], FrequencyEstimator(max_phase_step=2.0))
    assert np.nanmax(np.abs(cubic[t > 0.5] / 190.0 - 1)) < 5e-4
    assert np.nanmax(np.abs(linear[t > 0.5] / 190.0 - 1)) > 2e-3


def test_estimator_reports_none_when_the_signal_stops_and_restarts_cleanly():
    t, y, _ = baseplate([0.0], [100.0], 1.0)
    estimator = FrequencyEstimator()
    estimates(t, y, estimator)
    assert estimator.estimate() == pytest.approx(100.0, rel=2e-4)
    quiet = 1.0 + TICK * np.arange(1, 200)
    for a in quiet:
        estimator.update(a, 0.0)
    assert estimator.estimate() is None
    assert estimator.estimate(1.0 + 3.5 * math.pi / 100.0) is None
    estimator.reset()
    assert estimator.estimate() is None
    with pytest.raises(ValueError, match='even'):
        FrequencyEstimator(half_periods=3)
    with pytest.raises(ValueError, match='hysteresis'):
        FrequencyEstimator(hysteresis=1.5)


# --- sliding p2p ----------------------------------------------------------------------------
def test_sliding_p2p_equals_brute_force_and_waits_for_a_full_window():
    generator = np.random.default_rng(1)
    t = np.cumsum(generator.uniform(0.5e-3, 1.5e-3, 3000))
    y = np.cumsum(generator.normal(size=t.size))
    window = SlidingPeakToPeak(0.2)
    for a, b in zip(t, y):
        window.add(a, b)
        inside = y[(t >= a - 0.2) & (t <= a)]
        if a - t[0] < 0.2:
            assert window.value() is None
        else:
            assert window.value() == pytest.approx(inside.max() - inside.min(), abs=1e-12)
    ends, values = sliding_p2p(t, y, window=0.2, stride=0.05)
    for end, value in zip(ends, values):
        inside = y[(t >= end - 0.2 - 1e-12) & (t <= end + 1e-12)]
        assert value == pytest.approx(inside.max() - inside.min())


@given(st.lists(st.floats(1e-4, 2e-3), min_size=2, max_size=400), st.integers(0, 2**32 - 1),
       st.floats(0.01, 0.2), st.floats(0.005, 0.1))
def test_sliding_p2p_is_exactly_the_max_minus_min_of_each_window(steps, seed, window, stride):
    t = np.cumsum(steps)
    y = np.random.default_rng(seed).normal(size=t.size)
    if t[-1] - t[0] < window:
        return
    ends, values = sliding_p2p(t, y, window=window, stride=stride)
    for end, value in zip(ends, values):
        inside = y[(t >= end - window - 1e-12) & (t <= end + 1e-12)]
        assert value == inside.max() - inside.min()


def test_sliding_p2p_refuses_a_window_without_samples():
    with pytest.raises(ValueError, match='holds no sample'):
        sliding_p2p(np.array([0.0, 1.0, 5.0]), np.zeros(3), window=0.5, stride=1.0,
                    span=(0.0, 5.0))


# --- schedule -------------------------------------------------------------------------------
@pytest.mark.parametrize('name, policy, independent', [
    ('clearance_schedule.yaml', 'linear', True),
    ('clearance_schedule_symmetric.yaml', 'cliff_aware', False)])
def test_shipped_schedules_load_with_their_own_policy(name, policy, independent):
    path = SCHEDULE.parent / name
    schedule = ClearanceSchedule.from_file(path)
    document = yaml.safe_load(path.read_text())
    assert schedule.policy == policy and schedule.independent_stops == independent
    assert schedule.omega_range == (60.0, 190.0)
    assert len(schedule.omegas) == len(document['schedule'])
    for entry in document['schedule']:
        expected = ((entry['upper_clearance'], entry['lower_clearance']) if independent
                    else (entry['clearance'], entry['clearance']))
        assert schedule.clearances(entry['omega'], current=(0.0, 0.0)) == expected
    last = document['schedule'][-1]
    assert schedule.clearances(1000.0)[0] == last.get('upper_clearance', last.get('clearance'))
    assert ClearanceSchedule.from_file(path, policy='cliff_aware').policy == 'cliff_aware'


def test_linear_policy_interpolates_each_stop_and_holds_the_ends():
    schedule = ClearanceSchedule([100.0, 110.0, 120.0], [0.006, 0.004, 0.002],
                                 [0.014, 0.014, 0.002], policy='linear')
    assert schedule.clearances(105.0) == pytest.approx((0.005, 0.014))
    assert schedule.clearances(115.0) == pytest.approx((0.003, 0.008))
    assert schedule.clearances(50.0) == (0.006, 0.014)
    assert schedule.clearances(500.0) == (0.002, 0.002)
    assert ClearanceSchedule([100.0], [0.003]).clearances(100.0) == (0.003, 0.003)


def test_cliff_aware_policy_reads_optima_and_lower_bounds():
    # Entries: 90 and 95 without impacts (lower bounds), 100-110 optima, 115 without impacts.
    schedule = ClearanceSchedule([90.0, 95.0, 100.0, 105.0, 110.0, 115.0],
                                 [0.005, 0.007, 0.006, 0.004, 0.001, 0.001],
                                 impacts=[0, 0, 60, 70, 80, 0])

    def clearance(omega, current=None):
        upper, lower = schedule.clearances(omega, None if current is None
                                           else (current, current))
        assert upper == lower  # a c_1 = c_2 schedule reads both stops alike
        return upper
    assert clearance(102.0) == 0.004  # between optima: the smaller
    assert clearance(105.0) == 0.004  # on an entry: its value
    assert clearance(92.0, current=0.006) == 0.007  # bounds: the larger
    assert clearance(92.0, current=0.05) == 0.05  # ... or the one in force
    assert clearance(97.0, current=0.05) == 0.006  # bound and optimum: the optimum
    assert clearance(112.0, current=0.001) == 0.001
    assert clearance(120.0, current=0.001) == 0.001  # not opened above the range
    assert clearance(80.0, current=0.002) == 0.005  # raised to the bound


def test_file_policy_key_and_pair_entries(tmp_path):
    path = tmp_path / 'pairs.yaml'
    path.write_text('policy: linear\nunits: {omega: rad/s, upper_clearance: m}\nschedule:\n'
                    '- {omega: 100.0, upper_clearance: 0.002, lower_clearance: 0.014}\n'
                    '- {omega: 110.0, upper_clearance: 0.004, lower_clearance: 0.004}\n')
    schedule = ClearanceSchedule.from_file(path)
    assert schedule.policy == 'linear' and schedule.independent_stops
    assert schedule.clearances(105.0) == pytest.approx((0.003, 0.009))
    # Without a policy key: pairs are read linearly, c_1 = c_2 optima cliff-aware.
    path.write_text(path.read_text().replace('policy: linear\n', ''))
    assert ClearanceSchedule.from_file(path).policy == 'linear'
    path.write_text('schedule:\n- {omega: 100.0, clearance: 0.004}\n')
    assert ClearanceSchedule.from_file(path).policy == 'cliff_aware'


@pytest.mark.parametrize('content, problem', [
    (None, 'cannot read the schedule file'),
    ('schedule: [omega: 1', 'not valid YAML'),
    ('- 1\n- 2\n', "expected a mapping with a 'schedule' list"),
    ('description: x\n', "expected a mapping with a 'schedule' list"),
    ('schedule: []\n', 'non-empty list'),
    ('schedule:\n- {omega: 100.0}\n', "entry 0 needs 'clearance' or both"),
    ('schedule:\n- {omega: 100.0, upper_clearance: 0.004}\n', "entry 0 needs 'clearance'"),
    ('schedule:\n- {clearance: 0.004}\n', "entry 0 has no 'omega'"),
    ('schedule:\n- {omega: 100.0, upper_clearance: 0.004, lower_clearance: 0.0}\n',
     'entry 0 has lower clearance 0'),
    ('policy: spline\nschedule:\n- {omega: 100.0, clearance: 0.004}\n',
     "policy must be one of cliff_aware, linear, the file says 'spline'"),
    ('units: {upper_clearance: mm}\nschedule:\n- {omega: 100.0, clearance: 0.004}\n',
     "upper_clearance must be in m, the file says 'mm'"),
    ('schedule:\n- {omega: 100.0, clearance: wide}\n', 'not a number'),
    ('schedule:\n- {omega: 100.0, clearance: .nan}\n', 'not a number'),
    ('schedule:\n- {omega: 100.0, clearance: 0.004}\n- {omega: 90.0, clearance: 0.004}\n',
     'entry 1 has 90 rad/s after 100 rad/s'),
    ('schedule:\n- {omega: 100.0, clearance: 4.0}\n', 'clearances are in m'),
    ('schedule:\n- {omega: 100.0, clearance: -0.001}\n', 'entry 0 has clearance -0.001'),
    ('units: {omega: rad/s, clearance: mm}\nschedule:\n- {omega: 100.0, clearance: 4.0}\n',
     "clearance must be in m, the file says 'mm'"),
])
def test_bad_schedule_files_are_refused_with_file_and_reason(tmp_path, content, problem):
    path = tmp_path / 'schedule.yaml'
    if content is not None:
        path.write_text(content)
    with pytest.raises(ScheduleError) as error:
        ClearanceSchedule.from_file(path)
    assert str(path) in str(error.value) and problem in str(error.value)


def test_a_schedule_file_that_is_not_text_is_refused_with_file_and_reason(tmp_path):
    path = tmp_path / 'schedule.yaml'
    path.write_bytes(b'\xff\xfeschedule: []\n')
    with pytest.raises(ScheduleError) as error:
        ClearanceSchedule.from_file(path)
    assert str(path) in str(error.value) and 'not UTF-8 text' in str(error.value)


# --- actuator model, watchdog ---------------------------------------------------------------
def test_shaper_limits_rate_and_deadband():
    shaper = CommandShaper(0.001, 0.05, max_rate=0.02, deadband=2e-4, position=0.006)
    assert shaper.update(0.010, 0.1) == pytest.approx(0.008)  # 20 mm/s for 0.1 s
    assert shaper.update(0.010, 0.5) == pytest.approx(0.010)
    assert shaper.update(0.0101, 0.1) == pytest.approx(0.010)  # inside the deadband: held
    assert shaper.update(0.0099, 0.1) == pytest.approx(0.010)
    assert shaper.update(0.0103, 0.1) == pytest.approx(0.0103)  # beyond it: taken up
    assert shaper.update(1.0, 10.0) == 0.05 and shaper.update(0.0, 10.0) == 0.001
    fresh = CommandShaper(0.001, 0.05, 0.02, 2e-4)
    assert fresh.update(0.03, 0.0) == 0.03  # position unknown: the first target as is


def test_shaper_does_not_chatter_on_a_wandering_target():
    shaper = CommandShaper(0.001, 0.05, 0.02, 2e-4, position=0.005)
    generator = np.random.default_rng(2)
    positions = [shaper.update(0.005 + generator.uniform(-1.5e-4, 1.5e-4), 0.01)
                 for _ in range(1000)]
    assert np.ptp(positions) == 0.0


def test_watchdog_holds_goes_safe_and_resumes():
    watchdog = Watchdog(hold_after=0.1, timeout=1.0)
    assert watchdog.check(0.0) == WAITING
    assert not watchdog.feed(0.0)
    assert watchdog.check(0.05) == RUNNING
    assert watchdog.check(0.2) == HOLDING
    assert watchdog.check(1.0) == SAFE
    assert watchdog.feed(1.5) and watchdog.check(1.55) == RUNNING


# --- extremum seeking -----------------------------------------------------------------------
def seek(cost, seeker, duration, dt=0.01):
    """Run the seeker against cost(c, t) (read at each half's end); return the centers."""
    centers = []
    for k in range(int(round(duration / dt))):
        t = k * dt
        target = seeker.update(t, cost(seeker.target, t))
        centers.append(seeker.center)
        assert seeker.lower - seeker.amplitude <= target <= seeker.upper + seeker.amplitude
    return np.array(centers)


@pytest.mark.parametrize('scale', [1e-3, 1.0, 1e3])
def test_extremum_seeker_finds_a_minimum_whatever_the_cost_scale(scale):
    def cost(c, t):
        return scale * (1e-3 + ((c - 0.004) / 0.001) ** 2)
    seeker = ExtremumSeeker(0.012, 5e-4, 1.0, 1e-3, 0.001, 0.05)
    centers = seek(cost, seeker, 80.0)
    assert abs(centers[-1] - 0.004) < 1e-3
    assert seeker.estimates > 50


def test_extremum_seeker_stays_below_a_cliff_and_ignores_a_drift():
    def cost(c, t):  # gentle below 6 mm, a jump above, and a drift of the whole cost
        return (1.0 + 0.3 * (0.006 - c) / 0.001 if c <= 0.006 else 8.0) * (1.0 + 0.01 * t)
    seeker = ExtremumSeeker(0.003, 5e-4, 1.0, 1e-3, 0.001, 0.05)
    centers = seek(cost, seeker, 100.0)
    assert 0.0045 < np.median(centers[-3000:]) < 0.0062


def test_scan_levels_go_from_the_top_down_to_the_lower_limit():
    assert scan_levels(0.008, 0.001, 0.001) == pytest.approx(
        [0.008, 0.007, 0.006, 0.005, 0.004, 0.003, 0.002, 0.001])
    assert scan_levels(0.008, 0.003, 0.001) == pytest.approx([0.008, 0.005, 0.002])
    assert scan_levels(0.008, 0.0, 0.001) == ()


@given(st.floats(1e-4, 1.0), st.floats(1e-5, 0.5), st.floats(1e-4, 1.0))
@example(top=1e-4, spacing=0.5, lower=1.0000000000000002e-4)  # top a rounding under lower
def test_scan_levels_are_evenly_spaced_within_the_range(top, spacing, lower):
    levels = scan_levels(top, spacing, lower)
    if top < lower:
        assert levels == ()
        return
    assert levels[0] == top and levels[-1] >= lower - 1e-9 * spacing
    assert levels[-1] - spacing < lower
    assert np.allclose(np.diff(levels), -spacing)


class TwoBranchCost:
    """A cost with memory, like the impact regimes: two branches, and hysteresis between.

    Opening past 6 mm loses the good branch (a violent regime); only closing below 3 mm gets
    it back. On the good branch the least cost is at 4.5 mm.
    """

    def __init__(self, good):
        self.good = good

    def __call__(self, clearance, t):
        if clearance > 0.006:
            self.good = False
        elif clearance < 0.003:
            self.good = True
        return 1.0 + abs(clearance - 0.0045) / 0.001 if self.good else 9.0


def test_the_opening_scan_tries_each_level_for_a_half_period_then_seeks_from_the_best():
    levels = scan_levels(0.008, 0.001, 0.001)
    cost = TwoBranchCost(good=False)
    seeker = ExtremumSeeker(0.006, 5e-4, 1.0, 1e-3, 0.001, 0.05, levels)
    dt = 0.01
    targets = []
    for k in range(int(round(12.0 / dt))):
        targets.append(seeker.update(k * dt, cost(seeker.target, k * dt)))
        if k * dt < 8.0 - 1e-9:
            assert seeker.scanning
    held = [targets[int(round((i + 0.5) / dt))] for i in range(len(levels))]
    assert held == pytest.approx(levels)
    assert not seeker.scanning
    # 8..1 mm in turn: the good branch comes back only at 2 mm, so the best level seen is 2 mm
    # (4 and 5 mm were on the bad branch then): seeking starts there and descends from it.
    assert targets[int(round(8.5 / dt))] == pytest.approx(0.002 + 5e-4)
    seeker.restart()
    assert seeker.scanning and seeker.target == pytest.approx(0.008)


@given(st.floats(0.001, 0.012), st.booleans())
def test_after_the_scan_extremum_seeking_does_not_depend_on_where_it_started(initial, good):
    def targets(start, branch):
        cost = TwoBranchCost(branch)
        seeker = ExtremumSeeker(start, 5e-4, 1.0, 1e-3, 0.001, 0.05,
                                scan_levels(0.008, 0.001, 0.001))
        return [seeker.update(k * 0.05, cost(seeker.target, k * 0.05)) for k in range(600)]

    assert targets(initial, good) == targets(0.006, False)


# --- the controller -------------------------------------------------------------------------
def drive(controller, t, y, casing=None):
    commands = []
    for i, (a, b) in enumerate(zip(t, y)):
        controller.observe(a, baseplate=b, casing=None if casing is None else casing[i])
        command = controller.control(a)
        commands.append((math.nan, math.nan) if command is None else command)
    return np.array(commands)  # (samples, 2): c_1, c_2; NaN where no update was due


def test_settings_table_matches_the_dataclass_and_refuses_bad_values():
    assert ControllerSettings().as_parameters() == {s.name: s.default for s in SETTINGS}
    assert ControllerSettings.from_parameters({'mode': 'fixed'}).mode == 'fixed'
    for values, problem in (({'mode': 'auto'}, 'mode must be one of'),
                            ({'max_rate': -1.0}, 'max_rate must lie in'),
                            ({'max_rate': math.nan}, 'max_rate must lie in'),
                            ({'estimator.half_periods': 3}, 'must be even'),
                            ({'estimator.half_periods': 4.0}, 'must be an integer'),
                            ({'fixed_clearance': 0.08}, 'outside [min_clearance'),
                            ({'min_clearance': 0.02, 'max_clearance': 0.01}, 'must be below'),
                            ({'extremum_seeking.window': 2.0}, 'must be shorter'),
                            ({'extremum_seeking.scan_from': 0.08}, 'outside [min_clearance'),
                            ({'watchdog.hold_after': 5.0}, 'must not exceed'),
                            ({'extremum_seeking.scan_step': 5e-324}, 'scan levels'),
                            ({'extremum_seeking.scan_step': 1e-12}, 'scan levels'),
                            ({'gain': 1.0}, 'unknown controller settings: gain')):
        with pytest.raises(ValueError, match=problem.replace('[', r'\[')):
            ControllerSettings.from_parameters(values)


def test_fixed_and_inertia_modes_move_at_the_rate_limit_then_hold():
    controller = ClearanceController(ControllerSettings(mode='fixed', fixed_clearance=0.010))
    controller.start(0.006)
    t = TICK * np.arange(1, 2001)
    commands = drive(controller, t, np.zeros(t.size))
    updates = commands[~np.isnan(commands[:, 0])]
    assert updates.shape == (201, 2)  # at the first sample, then every control_period = 10 ms
    assert np.all(updates[:, 0] == updates[:, 1])
    assert np.max(np.diff(updates[:, 0])) <= 0.02 * 0.01 + 1e-12
    assert updates[-1, 0] == pytest.approx(0.010)
    controller.configure(controller.settings.replace(mode='inertia'))
    commands = drive(controller, t + 2.0, np.zeros(t.size))
    assert commands[-1] == pytest.approx([0.010 + 0.02 * 2.0] * 2)  # bumpless, rate-limited


def test_schedule_mode_commands_the_schedule_at_the_estimated_omega():
    schedule = ClearanceSchedule([100.0, 120.0, 140.0], [0.006, 0.004, 0.001],
                                 impacts=[10, 10, 10])
    controller = ClearanceController(ControllerSettings(), schedule)
    controller.start(0.006)
    t, y, omega = baseplate([2.0, 2.0], [110.0, 130.0], 4.0)
    commands = drive(controller, t, y)
    assert controller.omega_estimate() == pytest.approx(130.0, rel=2e-4)
    assert commands[np.searchsorted(t, 1.99)] == pytest.approx([0.004, 0.004])
    assert commands[-1] == pytest.approx([0.001, 0.001])
    assert controller.status()['activity'] == RUNNING
    # Until the estimate exists there is no target: the position is held.
    fresh = ClearanceController(ControllerSettings(), schedule)
    fresh.start((0.008, 0.012))
    assert fresh.control(0.001) == (0.008, 0.012)


def test_schedule_mode_sets_each_stop_at_its_own_rate_limit():
    schedule = ClearanceSchedule([100.0, 140.0], [0.002, 0.002], [0.014, 0.014],
                                 policy='linear')
    controller = ClearanceController(ControllerSettings(), schedule)
    controller.start(0.006)
    t, y, _ = baseplate([0.0], [120.0], 1.5)
    commands = drive(controller, t, y)
    updates = commands[~np.isnan(commands[:, 0])]
    steps = np.abs(np.diff(updates, axis=0))
    assert np.max(steps) <= 0.02 * 0.01 + 1e-12  # each stop: 20 mm/s, 10 ms apart
    assert commands[-1] == pytest.approx([0.002, 0.014])
    status = controller.status()
    assert (status['command_upper_m'], status['command_lower_m']) == pytest.approx(
        (0.002, 0.014))


def test_schedule_mode_does_not_chatter_at_a_step_of_the_schedule():
    schedule = ClearanceSchedule([100.0, 110.0, 120.0], [0.006, 0.004, 0.001],
                                 impacts=[10, 10, 10])
    controller = ClearanceController(ControllerSettings(), schedule)
    controller.start(0.004)
    # omega wobbling +-0.2 rad/s around the entry at 110 rad/s (below omega_hysteresis).
    wobble = [109.8, 110.2, 109.8, 110.2, 109.8, 110.2]
    t, y, _ = baseplate([0.0, 1.0, 2.0, 3.0, 4.0, 5.0], wobble, 5.0)
    commands = drive(controller, t, y)
    changes = np.count_nonzero(np.diff(commands[~np.isnan(commands[:, 0]), 0]) != 0)
    assert changes <= 1


def test_time_base_restart_and_fail_safe():
    schedule = ClearanceSchedule([100.0, 120.0], [0.006, 0.004], impacts=[10, 10])
    controller = ClearanceController(ControllerSettings(), schedule)
    controller.start(0.006)
    t, y, _ = baseplate([0.0], [120.0], 1.0)
    drive(controller, t, y)
    assert controller.omega_estimate() is not None
    controller.observe(0.001, baseplate=0.0)  # a simulator reset: time goes back
    assert controller.restarts == 1 and controller.omega_estimate() is None
    before = controller.position
    command = controller.fail_safe(0.1)
    assert command == pytest.approx([c + 0.02 * 0.1 for c in before])  # at 20 mm/s
    for _ in range(20):
        command = controller.fail_safe(0.1)
    assert command == pytest.approx([0.02, 0.02])
    assert controller.status()['activity'] == SAFE
    controller.resume()
    assert controller.status()['activity'] == RUNNING


def test_a_casing_state_from_the_future_does_not_freeze_the_casing_p2p():
    """One stray casing stamp far ahead (another publisher) must not stop the feedback."""
    controller = ClearanceController(ControllerSettings(mode='fixed'))
    t = TICK * np.arange(1, 3001)
    for k in range(t.size):
        controller.observe(t[k], casing=1e-3 * math.sin(100.0 * t[k]))
    assert controller.casing_p2p() == pytest.approx(2e-3, rel=1e-3)
    controller.observe(1e6, casing=0.0)
    for k in range(t.size):  # the same time base goes on, at half the amplitude
        later = t[-1] + t[k]
        controller.observe(later, casing=0.5e-3 * math.sin(100.0 * later))
    assert controller.casing_p2p() == pytest.approx(1e-3, rel=1e-3)


def test_extremum_seeking_mode_perturbs_by_the_amplitude():
    controller = ClearanceController(ControllerSettings(mode='extremum_seeking',
                                                        extremum_seeking_scan_step=0.0))
    controller.start(0.006)
    t = TICK * np.arange(1, 5001)
    casing = 1e-3 * np.sin(100.0 * t)
    commands = drive(controller, t, np.zeros(t.size), casing)
    values = commands[~np.isnan(commands[:, 0])]
    assert np.all(values[:, 0] == values[:, 1])
    assert np.ptp(values[:, 0]) == pytest.approx(2 * 5e-4, rel=0.05)


def test_extremum_seeking_mode_scans_first_at_the_rate_limit():
    controller = ClearanceController(ControllerSettings(mode='extremum_seeking'))
    controller.start(0.006)
    t = TICK * np.arange(1, 9001)
    casing = 1e-3 * np.sin(100.0 * t)
    commands = drive(controller, t, np.zeros(t.size), casing)
    updates = ~np.isnan(commands[:, 0])
    # 8 mm first (2 mm from the start at 20 mm/s: 0.1 s), then 7, 6, ... 1 mm, 1 s each.
    for level in range(8, 0, -1):
        last = np.flatnonzero(updates & (t <= 8.95 - level))[-1]
        assert commands[last] == pytest.approx((level * 1e-3, level * 1e-3))


# --- the scenario runner (short) ------------------------------------------------------------
def test_runner_closes_the_loop_with_one_tick_of_delay():
    scenario = Scenario('short', (0.0,), (120.0,), (1.0, 2.0), 'short')
    params = ModelParameters(excitation_frequency=120.0)
    fixed = run_fixed(params, scenario, 0.004)
    controlled = run_controlled(params, scenario, ControllerSettings(mode='fixed',
                                                                     fixed_clearance=0.004),
                                initial_clearance=0.004)
    # Equal up to the integrator's tolerance (the tick-by-tick run takes other steps).
    np.testing.assert_allclose(controlled.casing, fixed.casing, rtol=0, atol=1e-8)
    moving = run_controlled(params, scenario, ControllerSettings(mode='fixed',
                                                                 fixed_clearance=0.005),
                            initial_clearance=0.004)
    first = np.nonzero(moving.clearance[:, 0] != 0.004)[0][0]
    # The first move is commanded at the control instant t = 10 ms (rate-limited: the update
    # at 1 ms has dt = 0) and is in force one tick later.
    assert moving.t[first] == pytest.approx(0.010 + TICK)
    assert moving.clearance[-1] == pytest.approx([0.005, 0.005])
    # A later command: the same moves, each the given number of ticks after its state.
    later = run_controlled(params, scenario, ControllerSettings(mode='fixed',
                                                                fixed_clearance=0.005),
                           initial_clearance=0.004, command_delay=3)
    np.testing.assert_array_equal(later.clearance[3:], moving.clearance[1:-2])
    with pytest.raises(ValueError, match='command_delay must be a whole number'):
        run_controlled(params, scenario, ControllerSettings(mode='fixed'), command_delay=0)
    # Started from a pair (as a list), the runner and the controller both know it.
    apart = run_controlled(params, scenario, ControllerSettings(mode='fixed',
                                                                fixed_clearance=0.004),
                           initial_clearance=[0.003, 0.015])
    assert apart.clearance[0] == pytest.approx([0.003, 0.015])
    assert apart.clearance[-1] == pytest.approx([0.004, 0.004])


def test_the_worst_window_after_each_step_is_that_steps_and_the_report_says_so():
    from rotor_impact_sim.studies.control.report import _shortcomings
    from rotor_impact_sim.studies.control.scenario import (FASTER_STOPS_LABEL, Run,
                                                           worst_after_steps)
    scenario = Scenario('two steps', (4.0, 4.0, 8.0, 8.0), (100.0, 130.0, 130.0, 100.0),
                        (1.0, 12.0), 'two steps')
    t = 1e-3 * np.arange(1, 12001)
    amplitude = np.full(t.shape, 1e-3)
    amplitude[(t > 4.0) & (t < 4.5)] = 3e-3  # a kick of 6 mm p2p after the first step
    amplitude[(t > 8.0) & (t < 8.5)] = 2e-3  # and of 4 mm after the second
    amplitude[(t > 10.5) & (t < 11.0)] = 5e-3  # later, and not the steps' doing
    casing = amplitude * np.sin(2 * np.pi * 20.0 * t)
    run = Run('schedule', t, casing, np.zeros_like(t), np.zeros((t.size, 2)),
              np.full(t.shape, np.nan), 0)
    kicks = worst_after_steps(run, scenario)
    assert [step for step, _ in kicks] == [4.0, 8.0]
    assert [worst for _, worst in kicks] == pytest.approx([6e-3, 4e-3], rel=5e-3)  # sampled

    row = {'mean': 2e-3, 'worst': 8e-3, 'worst_end_s': 40.3, 'worst_end_omega_rad_s': 105.0,
           'impacts': 1}
    table = {'step': {'schedule': row, FASTER_STOPS_LABEL: dict(row, worst=7.9e-3),
                      'fixed 4 mm': dict(row, mean=3e-3, worst=6e-3),
                      'fixed 4/3 mm': dict(row, mean=4e-3, worst=5.4e-3)}}
    kicks = [(4.0, 6e-3), (8.0, 4e-3)]
    text = '\n'.join(_shortcomings(table, {'schedule': kicks, FASTER_STOPS_LABEL: kicks}))
    assert 'best fixed pair (fixed 4/3 mm, 5.40 mm)' in text
    assert '6.00 mm after the step at t = 4 s, 4.00 mm after the step at t = 8 s' in text
    assert 'the rate limit does not make the kicks' in text
    faster = [(4.0, 4e-3), (8.0, 3e-3)]
    tracking = {'step': [{'step_time_s': 20.0, 'settling_time_s': 0.071},
                         {'step_time_s': 40.0, 'settling_time_s': 0.083}]}
    text = '\n'.join(_shortcomings(table, {'schedule': kicks, FASTER_STOPS_LABEL: faster},
                                   tracking))
    assert 'the rate limit makes part of the kicks (the faster stops lower the worst' in text
    assert 'by 33 %), not all of them' in text
    assert 'The estimate follows a step to 1 % within 0.071-0.083 s (below).' in text
