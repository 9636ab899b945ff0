"""Tests of control.in_force: reports of the clearances in force against the commands sent."""

from hypothesis import given, strategies as st
import pytest
from rotor_impact_sim.control.in_force import InForceCheck, REPORT_LAG, STRIKES


def test_reports_of_recent_commands_agree_while_the_stops_follow_them():
    check = InForceCheck()
    for k in range(100):  # a command every 10 ms, each reported 3 ms later
        check.sent(0.01 * k, 0.006 + 1e-5 * k)
        assert check.agrees(0.01 * k + 0.003, 0.006 + 1e-5 * k)
    assert check.agrees(50.0, 0.006 + 1e-5 * 99)  # the stops held at the latest command
    assert check.mismatches == 0


def test_a_stale_report_just_after_a_command_agrees():
    check = InForceCheck()
    check.sent(0.0, (0.004, 0.003))
    check.sent(0.5, (0.0042, 0.003))
    assert check.agrees(0.6, (0.004, 0.003))  # sent within the lag before the report


def test_refused_commands_are_found_at_the_second_report_and_counted_once():
    check = InForceCheck()
    check.sent(0.0, 0.03)
    assert check.agrees(0.001, 0.03)
    for k in range(1, 300):  # the controller moves on; the simulator refuses every command
        check.sent(0.01 * k, 0.03 + 2e-6 * k)
    assert check.agrees(3.0, 0.03)  # the once-a-second repeat of what is in force: one strike
    assert check.mismatches == 0
    assert not check.agrees(4.0, 0.03)
    assert check.mismatches == 1
    assert check.agrees(5.0, 0.03)  # the count of strikes starts again


def test_one_disagreeing_report_between_agreeing_ones_is_not_a_mismatch():
    check = InForceCheck()
    check.sent(0.0, 0.005)
    assert check.agrees(5.0, 0.006)
    assert check.agrees(5.1, 0.005)
    assert check.agrees(6.0, 0.006)
    assert check.mismatches == 0


def test_nothing_commanded_nothing_to_disagree_with_and_reset_forgets():
    check = InForceCheck()
    assert all(check.agrees(t, 0.012) for t in range(5))
    check.sent(0.0, 0.004)
    check.reset()
    assert all(check.agrees(10.0 + t, 0.012) for t in range(5))
    assert check.mismatches == 0


@pytest.mark.parametrize('lag, tolerance', [(0.0, 1e-9), (-1.0, 1e-9), (float('nan'), 1e-9),
                                            (1.0, -1e-9), (1.0, float('nan'))])
def test_bad_settings_are_refused_with_the_values(lag, tolerance):
    with pytest.raises(ValueError, match='need lag > 0 s'):
        InForceCheck(lag, tolerance)


@given(st.lists(st.tuples(st.floats(0.0, 0.1), st.floats(0.001, 0.05), st.floats(0.001, 0.05)),
                min_size=1, max_size=50),
       st.floats(0.0, 10.0))
def test_the_latest_command_always_agrees_whenever_it_is_reported(steps, later):
    check = InForceCheck()
    now = 0.0
    for dt, upper, lower in steps:
        now += dt
        check.sent(now, (upper, lower))
    for k in range(STRIKES + 1):
        assert check.agrees(now + later + k * REPORT_LAG, (upper, lower))
    assert check.mismatches == 0


def test_only_the_latest_command_is_the_latest():
    check = InForceCheck()
    assert not check.is_latest(0.004)
    check.sent(0.0, 0.004)
    check.sent(0.01, (0.0042, 0.004))
    assert check.is_latest((0.0042, 0.004)) and not check.is_latest(0.004)
