"""Tasks at their own rates on one thread (core.periodic), on a fake clock, exactly.

The clock is a number that moves only when the loop waits or a task says it took time, so
every run time is known exactly and nothing depends on how busy the machine is.
"""

import pytest
from rotor_impact_sim.core.periodic import IDLE_WAIT, PeriodicTasks
from test_realtime import FakeClock, START


def recorder(clock, runs, name, cost=0.0):
    """Return a task that records (name, clock time) and takes `cost` s of clock."""
    def task():
        runs.append((name, clock.t))
        clock.t += cost
    return task


def run_until(tasks, clock, end):
    """Run the loop through every task due up to `end` [s on the clock]."""
    while clock.t <= end + 1e-9:
        tasks.run_due()


def test_each_task_runs_at_its_rate_from_when_it_was_set():
    clock, runs = FakeClock(), []
    tasks = PeriodicTasks(clock)
    tasks.set_rate('p2p', 10.0, recorder(clock, runs, 'p2p'))
    tasks.set_rate('scene', 4.0, recorder(clock, runs, 'scene'))
    run_until(tasks, clock, START + 1.0)
    assert [t - START for name, t in runs if name == 'p2p'] == pytest.approx(
        [0.1 * k for k in range(1, 11)])
    assert [t - START for name, t in runs if name == 'scene'] == pytest.approx(
        [0.25, 0.5, 0.75, 1.0])


def test_a_stall_gives_one_late_run_not_a_burst():
    # Rates whose periods are exact in binary, so that no two due times differ by rounding.
    clock, runs = FakeClock(), []
    tasks = PeriodicTasks(clock)
    tasks.set_rate('scene', 8.0, recorder(clock, runs, 'scene'))
    tasks.set_rate('slow', 2.0, recorder(clock, runs, 'slow', cost=0.375))
    run_until(tasks, clock, START + 1.2)
    # At 0.5 s both are due: the scene runs, then the slow task holds the thread to 0.875 s;
    # the scene's runs due at 0.625 and 0.75 s become one, at 0.875 s.
    assert [t - START for name, t in runs if name == 'scene'] == [
        0.125, 0.25, 0.375, 0.5, 0.875, 1.0]
    assert [t - START for name, t in runs if name == 'slow'] == [0.5, 1.0]


def test_rate_zero_stops_a_task_and_a_new_rate_counts_from_now():
    clock, runs = FakeClock(), []
    tasks = PeriodicTasks(clock)
    tasks.set_rate('scene', 10.0, recorder(clock, runs, 'scene'))
    run_until(tasks, clock, START + 0.3)
    tasks.set_rate('scene', 0.0, recorder(clock, runs, 'scene'))
    run_until(tasks, clock, START + 2.0)
    assert len(runs) == 3
    tasks.set_rate('scene', 5.0, recorder(clock, runs, 'scene'))
    changed = clock.t
    run_until(tasks, clock, changed + 0.4)
    assert [t - changed for _, t in runs[3:]] == pytest.approx([0.2, 0.4])


def test_with_no_task_the_loop_waits_idle_and_stop_ends_run():
    clock = FakeClock()
    tasks = PeriodicTasks(clock)
    tasks.run_due()
    assert clock.t == pytest.approx(START + IDLE_WAIT)
    tasks.set_rate('stop', 1.0, tasks.stop)
    tasks.run()  # returns after the task has stopped it
    assert clock.t == pytest.approx(START + IDLE_WAIT + 1.0)


@pytest.mark.parametrize('rate', [-1.0, float('nan'), float('inf')])
def test_a_bad_rate_is_refused_by_name(rate):
    with pytest.raises(ValueError, match='rate of scene'):
        PeriodicTasks(FakeClock()).set_rate('scene', rate, lambda: None)
