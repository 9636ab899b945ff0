"""The simulator's time-varying excitation: profile validation, and the node running one.

The pure tests check excitation_breakpoints (what each kind means, what is refused and why);
the node tests run the simulator as a child process (real DDS, as fast as possible where
timing does not matter) and read omega back from the published baseplate signal.
"""

import math

import numpy as np
import pytest
from rotor_impact_sim.core.excitation import excitation_breakpoints, ExcitationProfile
from rotor_impact_sim.core.model import excitation_phase, piecewise_linear_profile
from test_bag_support import wait_for
from test_simulator_node import (A, ALPHA, Probe, start_simulator, START_TIMEOUT, stop_process,
                                 wait_for_stamp)

pytestmark = pytest.mark.ros


# --- validation (no ROS) --------------------------------------------------------------------
def test_each_kind_gives_the_documented_breakpoints():
    assert excitation_breakpoints('constant', [], []) is None
    assert excitation_breakpoints('ramp', [2.0, 5.0], [90.0, 160.0]) == ([2.0, 5.0],
                                                                         [90.0, 160.0])
    assert excitation_breakpoints('step', [1.0], [100.0, 130.0]) == ([1.0, 1.0], [100.0, 130.0])
    assert excitation_breakpoints('step', [1.0, 3.0], [100.0, 130.0, 90.0]) == (
        [1.0, 1.0, 3.0, 3.0], [100.0, 130.0, 130.0, 90.0])
    assert excitation_breakpoints('points', [0.0, 1.0, 1.0, 4.0], [100.0, 110.0, 90.0, 95.0]) \
        == ([0.0, 1.0, 1.0, 4.0], [100.0, 110.0, 90.0, 95.0])


@pytest.mark.parametrize('kind, times, frequencies, problem', [
    ('sine', [0.0], [1.0], 'must be one of constant, ramp, step, points'),
    ('ramp', [0.0], [90.0, 160.0], "'ramp' needs times [t_a, t_b]"),
    ('ramp', [5.0, 5.0], [90.0, 160.0], 't_b > t_a'),
    ('ramp', [0.0, 1.0], [90.0, -1.0], 'must lie in [0, 100000] rad/s'),
    ('ramp', [-1.0, 1.0], [90.0, 100.0], 'must lie in [0, 1e+09] s'),
    ('ramp', [0.0, math.nan], [90.0, 100.0], 'must lie in [0, 1e+09] s'),
    ('ramp', [0.0, math.inf], [90.0, 100.0], 'must lie in [0, 1e+09] s'),
    ('points', [0.0, 1e308], [90.0, 100.0], 'must lie in [0, 1e+09] s'),
    ('step', [1.0], [100.0], 'n >= 1 step times and n + 1'),
    ('step', [], [100.0], 'n >= 1 step times and n + 1'),
    ('step', [2.0, 1.0], [1.0, 2.0, 3.0], 'increasing times'),
    ('points', [0.0, 1.0], [100.0], 'equally long'),
    ('points', [1.0, 0.5], [100.0, 110.0], 'non-decreasing'),
    ('points', [1.0, 1.0, 1.0], [100.0, 110.0, 120.0], 'at most two equal'),
    ('points', [0.0, 1.0], [100.0, math.inf], 'must lie in'),
])
def test_bad_profiles_are_refused_with_the_reason(kind, times, frequencies, problem):
    with pytest.raises(ValueError) as error:
        excitation_breakpoints(kind, times, frequencies)
    assert problem in str(error.value)


@pytest.mark.parametrize('kind, times, frequencies', [
    ('points', [float(k) for k in range(9000)][::-1], [100.0] * 9000),  # decreasing times
    ('points', [0.0, math.nan] * 4000, [100.0] * 8000),
    ('ramp', [0.0] * 5000, [100.0, 101.0])])
def test_a_refused_long_profile_is_named_in_a_short_line(kind, times, frequencies):
    with pytest.raises(ValueError) as refused:
        excitation_breakpoints(kind, times, frequencies)
    message = str(refused.value)
    assert len(message) < 300, message
    assert 'values)' in message or 'got 5000 times' in message, message


def test_omega_alone_cannot_change_under_a_profile():
    ramp = ExcitationProfile('ramp', 120.0, [0.0, 1.0], [90.0, 100.0])
    with pytest.raises(ValueError, match="set excitation_profile to 'constant' with it"):
        ramp.check_change_from(ExcitationProfile('ramp', 100.0, [0.0, 1.0], [90.0, 100.0]))
    ExcitationProfile('constant', 120.0).check_change_from(
        ExcitationProfile('ramp', 100.0, [0.0, 1.0], [90.0, 100.0]))
    ramp.check_change_from(ExcitationProfile('ramp', 120.0, [0.0, 2.0], [90.0, 110.0]))


def test_a_profile_takes_effect_where_it_is_put_in_force():
    times, omegas, thetas = ExcitationProfile('ramp', 0.0, [1.0, 3.0], [90.0, 110.0]).arrays(
        10.0, 2.5)
    assert list(times) == [11.0, 13.0] and list(omegas) == [90.0, 110.0]
    assert thetas[0] == pytest.approx(2.5 + 90.0)
    assert ExcitationProfile('constant', 80.0).arrays(4.0, 1.0)[1].tolist() == [80.0]


def test_a_step_profile_keeps_the_phase_continuous():
    times, omegas = excitation_breakpoints('step', [1.0], [100.0, 130.0])
    profile = piecewise_linear_profile(times, omegas, 0.0, 0.0)
    before = excitation_phase(1.0 - 1e-9, *profile)
    after = excitation_phase(1.0 + 1e-9, *profile)
    assert after[0] - before[0] == pytest.approx(0.0, abs=1e-6)
    assert (before[1], after[1]) == (100.0, 130.0)


# --- the node -------------------------------------------------------------------------------
def measured_omega(rows):
    """Return (t, omega [rad/s]) from y_z and dy_z/dt (equation (6), alpha = 1 1/s).

    With r = 1 - exp(-alpha t): y = A r sin(theta), dy = A (alpha (1 - r) sin(theta) + r omega
    cos(theta)), so omega = (dy - alpha (1 - r) y / r) / (A r cos(theta)), with cos(theta) from
    sin^2 + cos^2 = 1 (its sign from the data where cos is not small).
    """
    t, y, dy = rows[:, 1], rows[:, 2], rows[:, 3]
    rise = 1.0 - np.exp(-ALPHA * t)
    sine = y / (A * rise)
    numerator = dy - A * ALPHA * (1.0 - rise) * sine
    cosine = np.sqrt(np.clip(1.0 - sine ** 2, 0.0, 1.0))
    usable = cosine > 0.5
    return t[usable], np.abs(numerator[usable]) / (A * rise[usable] * cosine[usable])


def set_atomically(probe, assignments):
    """Set several simulator parameters in one request; return the SetParametersResult."""
    from rcl_interfaces.srv import SetParametersAtomically
    from rclpy.parameter import Parameter
    client = probe.node.create_client(SetParametersAtomically,
                                      'simulator/set_parameters_atomically')
    try:
        request = SetParametersAtomically.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg() for name, value in assignments])
        return probe.call(client, request).result
    finally:
        probe.node.destroy_client(client)


def test_node_runs_profiles_changes_them_live_and_restarts_them_on_reset(tmp_path):
    # Real time at 250 Hz: light for the probe, which then sees every state.
    probe = Probe(namespace='/profile_case')
    process = start_simulator(
        tmp_path / 'simulator.log',
        [('publish_rate', 250.0), ('excitation_profile', 'ramp'),
         ('excitation_profile_times', '[0.0, 100.0]'),
         ('excitation_profile_frequencies', '[100.0, 130.0]')],
        namespace='/profile_case')
    try:
        assert wait_for(lambda: probe.latest_stamp('baseplate') is not None
                        or process.poll() is not None, START_TIMEOUT)
        assert process.poll() is None, (tmp_path / 'simulator.log').read_text()
        first = probe.latest_stamp('baseplate')
        assert wait_for_stamp(probe, first + 0.5, 5.0, 'baseplate')
        rows = probe.snapshot('baseplate')
        t, omega = measured_omega(rows[rows[:, 1] > 0.05])
        assert t.size > 50
        np.testing.assert_allclose(omega, 100.0 + 0.3 * t, rtol=1e-6)

        # Live change: a step from now, 120 rad/s, then 140 rad/s 0.3 s later. It takes effect
        # between the stamps seen before the request and after the answers (service calls can
        # take a while on a loaded machine).
        requested = probe.latest_stamp('baseplate')
        result = set_atomically(probe, [('excitation_profile_times', [0.3]),
                                        ('excitation_profile_frequencies', [120.0, 140.0]),
                                        ('excitation_profile', 'step')])
        assert result.successful, result.reason
        refused = probe.set_parameter('excitation_profile_times', [0.3, 0.6])
        assert not refused.successful and 'n + 1 frequencies' in refused.reason
        refused = probe.set_parameter('excitation_frequency', 120.0)
        assert not refused.successful and 'applies only while' in refused.reason
        changed = probe.latest_stamp('baseplate')
        assert wait_for_stamp(probe, changed + 0.8, 5.0, 'baseplate')
        rows = probe.snapshot('baseplate')
        rows = rows[rows[:, 1] > requested - 0.2]
        t, omega = measured_omega(rows)
        at_120 = t[np.abs(omega - 120.0) < 1e-4]
        at_140 = t[np.abs(omega - 140.0) < 1e-4]
        assert at_120.size > 10 and at_140.size > 50
        assert np.all(np.isclose(omega, 100.0 + 0.3 * t, rtol=1e-6)
                      | np.isin(t, at_120) | np.isin(t, at_140))
        # The step to 140 rad/s comes 0.3 s after the one to 120. Each step lies between the
        # last state before it and the first after it; a loaded machine may skip ticks there
        # (the simulator's policy), so the check brackets 0.3 s with the states received.
        tick = 1.0 / 250.0
        before_120 = t[t < at_120.min()].max()
        shortest = at_120.max() - at_120.min()
        longest = at_140.min() - before_120
        assert shortest - 0.5 * tick <= 0.3 <= longest + 0.5 * tick, (shortest, longest)
        assert longest - shortest < 0.1  # the bracket is tight enough to mean something
        # The displacement never jumps: |dy_z| <= A omega between consecutive samples.
        speeds = np.abs(np.diff(rows[:, 2])) / np.diff(rows[:, 1])
        assert np.all(speeds <= A * 140.0 * 1.05)

        # ~/reset restarts the profile with simulated time: 120 rad/s until 0.3 s, then 140.
        from std_srvs.srv import Trigger
        received = len(probe.snapshot('baseplate'))
        assert probe.call(probe.reset_client, Trigger.Request()).success
        assert wait_for(lambda: (probe.latest_stamp('baseplate') or 1.0) < 0.3, 5.0)
        assert wait_for_stamp(probe, 0.6, 5.0, 'baseplate')
        rows = probe.snapshot('baseplate')[received:]
        restart = np.nonzero(np.diff(rows[:, 1]) < 0)[0]
        rows = rows[restart[-1] + 1:] if restart.size else rows
        t, omega = measured_omega(rows[rows[:, 1] > 0.05])
        np.testing.assert_allclose(omega, np.where(t < 0.3, 120.0, 140.0), rtol=1e-6)
    finally:
        code = stop_process(process)
        probe.close()
    assert code == 0


def test_bad_profile_at_start_up_exits_with_code_2(tmp_path):
    log_path = tmp_path / 'bad.log'
    process = start_simulator(log_path, [('excitation_profile', 'ramp'),
                                         ('excitation_profile_times', '[3.0, 1.0]')],
                              namespace='/bad_profile')
    try:
        code = process.wait(timeout=START_TIMEOUT)
    finally:
        stop_process(process)
    text = log_path.read_text()
    assert code == 2, text
    assert 'invalid configuration' in text and 't_b > t_a' in text, text
