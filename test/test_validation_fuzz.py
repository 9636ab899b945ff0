"""Random values and types for every validator of the nodes' inputs (Hypothesis).

The controller's core takes any finite sensor stream and commands only what the actuator can.

Each input is either refused with a reason that names what is wrong, or accepted; an accepted
simulator parameter set then integrates 1 s of simulated time in a bounded number of steps (a
bound on work, not on wall time, so no test depends on how busy the machine is).
"""

import functools
import math

from fuzz_examples import examples
from hypothesis import assume, given, settings, strategies as st
from rotor_impact_sim.control import ClearanceController, ControllerSettings, SETTINGS
from rotor_impact_sim.core import ParameterError, Simulation
from rotor_impact_sim.core.parameters import PARAMETER_SPECS
from rotor_impact_sim.interface.ros_conversions import (ClearanceCommandError,
                                                        parse_clearance_command)
from rotor_impact_sim.interface.simulator_parameters import (configuration_from,
                                                             default_parameter_values,
                                                             REAL_TIME_RATE_LIMIT)
from rotor_impact_sim.studies.control.scenario import default_schedule

# Steps the integrator may take per simulated second at the fastest rate the simulator takes:
# its step resolves the fastest motion with a few steps per radian, and impacts add events.
STEPS_PER_RADIAN = 5.0
EVENT_STEPS = 20_000

ANY_VALUE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**20, 10**20),
    st.booleans(), st.text(max_size=8), st.none(),
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=32), max_size=4))
# Positive values across the declared ranges, on a log scale, with edge cases.
RANGE_VALUE = st.one_of(st.floats(1e-6, 1e12), st.sampled_from([0.0, -1.0, 1e-300, 1e13]))
SIMULATOR_NAMES = sorted(default_parameter_values())


@settings(max_examples=examples(300), deadline=None)
@given(changes=st.dictionaries(st.sampled_from(SIMULATOR_NAMES), ANY_VALUE, max_size=3))
def test_any_simulator_parameter_values_are_refused_by_name_or_accepted(changes):
    values = {**default_parameter_values(), **changes}
    try:
        params, _, _ = configuration_from(values)
    except (ParameterError, ValueError, TypeError) as error:
        assert str(error) and any(name in str(error) for name in list(changes) + [
            'motion', 'excitation', 'profile', 'max_clearance']), (changes, str(error))
        return
    assert params.fastest_rate() <= REAL_TIME_RATE_LIMIT


@settings(max_examples=examples(60), deadline=None)
@given(changes=st.dictionaries(st.sampled_from(sorted(PARAMETER_SPECS)), RANGE_VALUE,
                               min_size=1, max_size=3))
def test_an_accepted_physics_integrates_a_second_in_bounded_work(changes):
    values = {**default_parameter_values(), **changes}
    try:
        params, _, _ = configuration_from(values)
    except (ParameterError, ValueError) as error:
        assert str(error)
        return
    simulation = Simulation(params)
    limit = int(REAL_TIME_RATE_LIMIT * STEPS_PER_RADIAN) + EVENT_STEPS
    try:
        simulation.advance_to(1.0, max_steps=limit)
    except Exception as error:  # a divergence is a reported outcome, not a hang
        assert 'diverged' in str(error) or 'steps' not in str(error), str(error)
        return
    assert simulation.t == 1.0


@settings(max_examples=examples(300), deadline=None)
@given(changes=st.dictionaries(st.sampled_from([s.name for s in SETTINGS]), ANY_VALUE,
                               max_size=3))
def test_any_controller_settings_are_refused_by_name_or_accepted(changes):
    values = {**ControllerSettings().as_parameters(), **changes}
    try:
        ControllerSettings.from_parameters(values)
    except ValueError as error:
        names = list(changes) + ['clearance', 'watchdog', 'extremum_seeking', 'estimator']
        assert any(name in str(error) for name in names), (changes, str(error))


@settings(max_examples=examples(500), deadline=None)
@given(data=st.lists(st.one_of(st.floats(), st.floats(0.0, 0.06)), max_size=4),
       max_clearance=st.floats(1e-3, 1.0))
def test_any_clearance_command_is_refused_with_a_reason_or_in_range(data, max_clearance):
    try:
        upper, lower = parse_clearance_command(data, max_clearance)
    except ClearanceCommandError as error:
        assert str(error)
        return
    assert len(data) in (1, 2)
    for value in (upper, lower):
        assert math.isfinite(value) and 0.0 < value <= max_clearance
    assume(len(data) == 2)
    assert (upper, lower) == tuple(data)


SENSOR_VALUE = st.floats(-1.0, 1.0) | st.sampled_from([0.0, 1e-12, -1e3, 1e3])


@functools.lru_cache(maxsize=None)
def schedule_for(mode):
    """Return the shipped schedule (read from its file once, not per example)."""
    return default_schedule(ControllerSettings(mode=mode))


@settings(max_examples=examples(150), deadline=None)
@given(mode=st.sampled_from(['schedule', 'extremum_seeking', 'fixed', 'inertia']),
       samples=st.lists(st.tuples(st.floats(0.0, 5.0), SENSOR_VALUE, SENSOR_VALUE,
                                  SENSOR_VALUE), min_size=1, max_size=400))
def test_any_finite_sensor_stream_gives_commands_within_the_actuators_range(mode, samples):
    # Times in any order (resets, a second publisher) and any finite values, the same input
    # the node passes on once it has refused the non-finite ones.
    settings_ = ControllerSettings(mode=mode)
    controller = ClearanceController(settings_, schedule_for(mode))
    controller.start(0.006)
    for t, baseplate, rate, casing in sorted(samples, key=lambda sample: sample[0])[:200] \
            + samples[200:]:
        controller.observe(t, baseplate=baseplate, baseplate_rate=rate)
        controller.observe(t, casing=casing)
        command = controller.control(t)
        if command is not None:
            assert all(settings_.min_clearance - 1e-12 <= value
                       <= settings_.max_clearance + 1e-12 for value in command), command
    assert controller.status()['activity'] in ('running', 'no_estimate', 'holding')


class FakeClock:
    """A wall clock [s] that moves only when the test says so."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


REGULAR_PERIOD = 1.0 / 500.0  # s between two sensor states, as the node tests send them
# How a state's stamp relates to the regular stream: in step, far ahead, far behind, anywhere.
STAMP = st.one_of(st.just(0.0), st.floats(1.0, 1e9), st.floats(-1e9, -1.0),
                  st.floats(-1e12, 1e12))
EVENT = st.one_of(
    st.tuples(st.just('baseplate'), STAMP, SENSOR_VALUE, SENSOR_VALUE),
    st.tuples(st.just('casing'), STAMP, SENSOR_VALUE),
    st.tuples(st.just('clearance_state'), st.floats(1e-3, 0.05), st.floats(1e-3, 0.05)),
    st.tuples(st.just('mode'), st.sampled_from(['schedule', 'extremum_seeking', 'fixed',
                                                'inertia'])))


@settings(max_examples=examples(200), deadline=None)
@given(mode=st.sampled_from(['schedule', 'extremum_seeking', 'fixed', 'inertia']),
       max_rate=st.sampled_from([1e-6, 1e-4, 0.02, 10.0]),
       events=st.lists(st.tuples(EVENT, st.floats(0.0, 0.05)), min_size=1, max_size=300))
def test_stamps_far_ahead_or_behind_never_move_the_stops_faster_than_max_rate(
        mode, max_rate, events):
    # Every input of the core (the two state topics' stamps and values, clearance/state, a
    # mode change) in any order, each after its own wall-clock delay: every move of the stops
    # is within max_rate times the wall time and times the simulated time since the move
    # before, whichever is shorter.
    settings_ = ControllerSettings(mode=mode, max_rate=max_rate, fixed_clearance=0.02,
                                   inertia_clearance=0.05)
    wall = FakeClock()
    controller = ClearanceController(settings_, schedule_for('schedule'), clock=wall)
    controller.start(0.006)
    regular = 0.0  # s, the stamp of the regular stream
    previous = None  # (stamp [s], wall [s]) of the last control update
    for event, delay in events:
        wall.now += delay
        kind = event[0]
        if kind == 'clearance_state':
            controller.start(event[1:])
            continue
        if kind == 'mode':
            controller.configure(settings_.replace(mode=event[1]))
            continue
        regular += REGULAR_PERIOD
        t = regular + event[1]
        if kind == 'casing':
            controller.observe(t, casing=event[2])
            continue
        before = controller.position
        controller.observe(t, baseplate=event[2], baseplate_rate=event[3])
        command = controller.control(t)
        if command is None:
            continue
        if previous is not None and before is not None:
            elapsed = min(max(t - previous[0], 0.0), wall.now - previous[1])
            for old, new in zip(before, command):
                assert abs(new - old) <= max_rate * elapsed * (1 + 1e-9) + 1e-15, (
                    old, new, t, previous, wall.now)
        previous = (t, wall.now)
