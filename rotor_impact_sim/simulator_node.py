"""The `simulator` node: the model core run against the wall clock and published over ROS 2.

The node is deliberately thin: ROS parameters, topics, services and message conversion. All
physics goes through `rotor_impact_sim.core.Simulation`. SI units throughout (s, m, m/s, rad,
rad/s, N, N m); the meaning of each published field is in `rotor_impact_sim.ros_conversions`.

Threads
-------
A dedicated simulation thread integrates and publishes; the main thread runs a
single-threaded rclpy executor for subscriptions, services, parameter changes and the 1 Hz
diagnostics. A lock guards the Simulation object, so a command or parameter change always
applies between two integration chunks, from the current simulated time on.

Real-time pacing (real_time_factor > 0)
---------------------------------------
Tick k is due at the wall-clock deadline ``t0 + k / publish_rate`` and shows the simulated time
``s0 + real_time_factor * k / publish_rate``: deadlines are absolute, so simulated time does not
drift from the wall clock. For each tick the thread first integrates up to the tick's simulated
time, then sleeps until the deadline (the last SPIN_MARGIN of it busy-waiting, for low jitter)
and publishes. The anchor (t0, s0) is moved only on start, resume, reset and a change of
real_time_factor or publish_rate, so each of those continues seamlessly from where it is.

Falling behind: ticks whose deadlines have passed are skipped, never sent late in a burst. The
loop moves on to the next tick still in the future, integrates the whole missed span in one go
(so simulated time keeps up with the wall clock) and counts each skipped tick as an overrun. A
state that is ready only after its deadline is published at once, alone; how late it was is
the `lag` in diagnostics. If integration cannot keep up, so that a state is ready more than
LAG_LIMIT after its deadline, the time base is re-anchored at the present (a "slip": simulated
time falls behind the wall clock by that much, for good); slips are counted and summed in
diagnostics, and the achieved real-time factor shows what the machine sustains.

As fast as possible (real_time_factor = 0)
------------------------------------------
No sleeping; a state (and /clock) is published every 1 / publish_rate of simulated time.

publish_rate = 0 publishes no states and no /clock (only clearance/state and diagnostics) and
integrates in chunks of UNPUBLISHED_CHUNK of simulated time (paced when real_time_factor > 0).
Together with real_time_factor = 0 this measures the node's pure integration capacity, which
diagnostics reports at all times as `integration_capacity` (simulated seconds per wall-clock
second spent integrating).

Failure
-------
A diverging state (SimulationDiverged, or the integrator giving up) stops integration with an
error log and an ERROR diagnostic and is never published; ~/reset recovers. Ctrl-C and
SIGTERM end the node cleanly with exit code 0; `duration` > 0 ends it with exit code 0 once
that much simulated time has run. An invalid start-up configuration exits with code 2.

Services
--------
~/reset (std_srvs/Trigger) starts again at t = 0 from rest with the parameters in force
(including a pending gravity_reference) and clears a divergence; a paused node stays paused.
~/pause (std_srvs/SetBool) pauses (data = true: no states, no /clock, diagnostics go on) or
resumes (false) where it stopped, without a jump in simulated time.

Excitation profile
------------------
omega(t) follows `excitation_profile`, phase-continuous (theta = integral of omega dt) through
every change; the times in excitation_profile_times [s] count from the moment the profile takes
effect (start-up, the accepted change, or ~/reset, which restarts it with simulated time at 0):

- constant: omega = excitation_frequency (the arrays are not used);
- ramp: times [t_a, t_b] (t_b > t_a), frequencies [omega_a, omega_b]: omega_a until t_a,
  linear to omega_b at t_b, then held;
- step: times [t_1 < ... < t_n], frequencies [omega_0, omega_1, ..., omega_n]: omega jumps from
  omega_{k-1} to omega_k at t_k (a staircase);
- points: equally long lists of (time, omega); linear in between, held before the first and
  after the last point; two equal consecutive times make a step.

Frequencies in excitation_profile_frequencies are in rad/s. A bad profile is refused with the
reason. While the profile is not 'constant', a change of excitation_frequency alone is refused
(it would be ignored); set excitation_profile to 'constant' with it. The arrays are checked
against each other only when used, so with `ros2 param set` (one parameter at a time) switch to
'constant', set the arrays, then the kind; or set all three atomically. Diagnostics show the
kind and the omega in force.

Parameter changes at run time
-----------------------------
Every change is validated by building a complete new ModelParameters (and checking the run
parameters); a refused change returns the reason and changes nothing. Model parameters take
effect at the current simulated time (the excitation phase stays continuous). A change of
gravity_reference moves the origin of the coordinates, so it is accepted but takes effect at the
next ~/reset (diagnostics shows it as pending until then). Clearances may not exceed
max_clearance, whether they come from a parameter or from clearance/command. real_time_factor
and publish_rate continue from the current tick; a duration at or below the current simulated
time ends the run.

Command latency
---------------
A clearance command may name the state it answers (ros_conversions.clearance_message,
`answers_state_stamp`). For each such command diagnostics measure, from that state's tick
deadline (real_time_factor > 0; else its publish time) to the moment the new clearances are in
the Simulation, the wall-clock latency (command_latency_*: count, p50, p99 and max of the last
period; *_total: count, p99 to the next 50 us above, and max over the whole run), and in
simulated time how much later than the state's stamp the new clearances start acting
(command_effect_delay_*): the loop integrates one tick ahead, so that is at least one tick.
"""

from collections import deque
import math
import sys
import threading
import time
import traceback

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import (FloatingPointRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMessage
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from . import ros_conversions as conv
from .core import (IntegrationFailed, ModelParameters, PARAMETER_SPECS, ParameterError,
                   Simulation, SimulationDiverged)
from .core.model import constant_profile, piecewise_linear_profile
from .node_main import destroyed_on_failure, run_node

NODE_NAME = 'simulator'

SPIN_MARGIN = 2e-4  # s of busy-waiting before a deadline; a plain sleep wakes ~0.1 ms late
LAG_LIMIT = 0.1  # s; a state later than this behind its deadline re-anchors the time base
UNPUBLISHED_CHUNK = 0.01  # s of simulated time per integration chunk when publish_rate = 0
MAX_LOCKED_SPAN = 0.05  # s of simulated time integrated per hold of the lock, so that services
# and parameter changes never wait long, even when a big span is caught up after a hiccup
DIAGNOSTICS_PERIOD = 1.0  # s (wall clock), also the period of clearance/state repeats
GIL_SWITCH_INTERVAL = 2e-4  # s; Python's 5 ms default would let the executor delay a tick
WARNING_THROTTLE = 2.0  # s between repeated warnings about refused commands
STAMP_MEMORY = 4096  # published ticks remembered for matching a command to the state it answers
LATENCY_BIN = 5e-5  # s: the run's command latencies are counted in bins this wide ...
LATENCY_BINS = 2000  # ... up to 0.1 s, for an exact-to-a-bin p99 over the whole run

STATE_TOPICS = {conv.CASING: 'casing/state', conv.IMPACT_BODY: 'impact_body/state',
                conv.ROTOR: 'rotor/state', conv.BASEPLATE: 'baseplate/state'}
CLEARANCE_STATE_TOPIC = 'clearance/state'
CLEARANCE_COMMAND_TOPIC = 'clearance/command'
DIAGNOSTICS_TOPIC = 'diagnostics'
DIAGNOSTICS_TASK = 'simulation'  # status name '<node name>: simulation'
CLOCK_TOPIC = '/clock'

MODEL_PARAMETER_NAMES = tuple(PARAMETER_SPECS) + ('gravity_reference',)
CLEARANCE_NAMES = ('upper_clearance', 'lower_clearance')

# Run parameters: name -> (default, minimum, maximum or None for bool, description).
RUN_PARAMETERS = {
    'real_time_factor': (
        1.0, 0.0, 1000.0,
        'simulated seconds per wall-clock second; 0 = as fast as possible'),
    'publish_rate': (
        1000.0, 0.0, 10000.0,
        '[Hz] state publishing rate: per wall-clock second when real_time_factor > 0, per '
        'simulated second when it is 0; 0 = publish no states (measures integration capacity)'),
    'publish_clock': (False, None, None, 'publish the simulated time on /clock at every tick'),
    'start_paused': (
        False, None, None,
        'start paused (read at start-up): no states until ~/pause is called with false, so '
        'that a recorder can subscribe first'),
    'duration': (
        0.0, 0.0, 1e9, '[s] of simulated time after which the node exits; 0 = until stopped'),
    'max_clearance': (
        0.05, 0.0, 1.0, '[m] largest clearance c_1 or c_2 a parameter or command may set'),
}
PROFILE_KINDS = ('constant', 'ramp', 'step', 'points')
MAX_PROFILE_POINTS = 10000
MATCH_WAIT = 2.0  # s the first tick after a paused start waits for subscribers to match
MATCH_POLL = 0.01  # s between two looks at the matches
# Excitation-profile parameters: name -> (default, type, description). The default arrays are
# the controller's ramp scenario, used only once excitation_profile is 'ramp'.
PROFILE_PARAMETERS = {
    'excitation_profile': (
        'constant', ParameterType.PARAMETER_STRING,
        "omega(t): 'constant' (excitation_frequency), 'ramp', 'step' or 'points' (see the "
        'node documentation); phase-continuous'),
    'excitation_profile_times': (
        [0.0, 60.0], ParameterType.PARAMETER_DOUBLE_ARRAY,
        '[s] breakpoint times, counted from the moment the profile takes effect'),
    'excitation_profile_frequencies': (
        [90.0, 160.0], ParameterType.PARAMETER_DOUBLE_ARRAY,
        '[rad/s] omega at the breakpoints (step: one more than times, the first before t_1)'),
}
ALL_PARAMETER_NAMES = MODEL_PARAMETER_NAMES + tuple(RUN_PARAMETERS) + tuple(PROFILE_PARAMETERS)

# Simulation-thread modes, also reported in diagnostics.
RUNNING = 'running'
PAUSED = 'paused'
DIVERGED = 'diverged'
FINISHED = 'finished'
FAILED = 'failed'


def model_parameter_descriptor(name):
    """Return the ParameterDescriptor of a model parameter, from the core's PARAMETER_SPECS."""
    if name == 'gravity_reference':
        return ParameterDescriptor(
            name=name, type=ParameterType.PARAMETER_STRING,
            description=('where displacements and clearances are measured from: '
                         "'equilibrium' (static equilibrium, the consistent reading of the "
                         "paper) or 'absolute' (unstretched springs, equations as printed)"),
            additional_constraints=("'equilibrium' or 'absolute'; a change takes effect at "
                                    'the next ~/reset'))
    spec = PARAMETER_SPECS[name]
    bound = '>=' if spec.minimum_inclusive else '>'
    constraints = f'{bound} {spec.minimum:g} {spec.unit}, <= {spec.maximum:g} {spec.unit}'
    if name in CLEARANCE_NAMES:
        constraints += ', <= max_clearance'
    return ParameterDescriptor(
        name=name, type=ParameterType.PARAMETER_DOUBLE,
        description=f'{spec.symbol} [{spec.unit}]: {spec.description}',
        additional_constraints=constraints,
        floating_point_range=[FloatingPointRange(
            from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0)])


def run_parameter_descriptor(name):
    """Return the ParameterDescriptor of a run parameter (RUN_PARAMETERS)."""
    default, low, high, description = RUN_PARAMETERS[name]
    if isinstance(default, bool):
        return ParameterDescriptor(name=name, type=ParameterType.PARAMETER_BOOL,
                                   description=description)
    return ParameterDescriptor(
        name=name, type=ParameterType.PARAMETER_DOUBLE, description=description,
        additional_constraints=(f'> 0, <= {high:g}' if name == 'max_clearance'
                                else f'>= {low:g}, <= {high:g}'),
        floating_point_range=[FloatingPointRange(
            from_value=float(low), to_value=float(high), step=0.0)])


def default_parameter_values():
    """Built-in defaults of every node parameter: the paper's case (= config/params.yaml)."""
    values = ModelParameters().as_dict()
    values.update({name: spec[0] for name, spec in RUN_PARAMETERS.items()})
    values.update({name: spec[0] for name, spec in PROFILE_PARAMETERS.items()})
    return values


def excitation_breakpoints(kind, times, frequencies):
    """Return (times [s], omegas [rad/s]) of a profile's breakpoints, or None for 'constant'.

    Times count from the moment the profile takes effect. Raises ValueError naming the problem.
    """
    if kind not in PROFILE_KINDS:
        raise ValueError(f'excitation_profile must be one of {", ".join(PROFILE_KINDS)}, '
                         f'got {kind!r}')
    if kind == 'constant':
        return None
    times = [float(t) for t in times]
    frequencies = [float(w) for w in frequencies]
    spec = PARAMETER_SPECS['excitation_frequency']
    if not all(math.isfinite(t) and t >= 0.0 for t in times):
        raise ValueError(f'excitation_profile_times must be finite and >= 0 s, got {times}')
    if not all(math.isfinite(w) and spec.minimum <= w <= spec.maximum for w in frequencies):
        raise ValueError(f'excitation_profile_frequencies must lie in [{spec.minimum:g}, '
                         f'{spec.maximum:g}] rad/s, got {frequencies}')
    if len(times) > MAX_PROFILE_POINTS or len(frequencies) > MAX_PROFILE_POINTS + 1:
        raise ValueError(f'excitation profile: at most {MAX_PROFILE_POINTS} points')
    counts = f'got {len(times)} times and {len(frequencies)} frequencies'
    if kind == 'ramp':
        if len(times) != 2 or len(frequencies) != 2:
            raise ValueError(f"excitation_profile 'ramp' needs times [t_a, t_b] and "
                             f'frequencies [omega_a, omega_b], {counts}')
        if not times[1] > times[0]:
            raise ValueError(f"excitation_profile 'ramp' needs t_b > t_a, got {times}")
        return times, frequencies
    if kind == 'step':
        if not times or len(frequencies) != len(times) + 1:
            raise ValueError(f"excitation_profile 'step' needs n >= 1 step times and n + 1 "
                             f'frequencies (the first before t_1), {counts}')
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f"excitation_profile 'step' needs increasing times, got {times}")
        return ([t for t in times for _ in (0, 1)],
                [frequencies[0]] + [w for w in frequencies[1:-1] for _ in (0, 1)]
                + [frequencies[-1]])
    if not times or len(frequencies) != len(times):
        raise ValueError(f"excitation_profile 'points' needs equally long, non-empty lists of "
                         f'times and frequencies, {counts}')
    if any(b < a for a, b in zip(times, times[1:])):
        raise ValueError(f"excitation_profile 'points' needs non-decreasing times, got {times}")
    if any(a == b == c for a, b, c in zip(times, times[1:], times[2:])):
        raise ValueError("excitation_profile 'points': at most two equal consecutive times "
                         f'(a step), got {times}')
    return times, frequencies


def check_excitation_change(values, previous):
    """Raise ValueError if the profile in values is bad, or omega alone changes under one."""
    excitation_breakpoints(values['excitation_profile'], values['excitation_profile_times'],
                           values['excitation_profile_frequencies'])
    if (values['excitation_profile'] != 'constant'
            and values['excitation_frequency'] != previous['excitation_frequency']):
        raise ValueError(
            f"excitation_frequency applies only while excitation_profile is 'constant' (now "
            f"{values['excitation_profile']!r}); set excitation_profile to 'constant' with it")


def _histogram_quantile(histogram, fraction, largest):
    """Return the upper edge [s] of the LATENCY_BIN bin holding the fraction-quantile.

    0 if the histogram is empty; `largest` if the quantile lies beyond the last bin.
    """
    total = sum(histogram)
    if total == 0:
        return 0.0
    needed = fraction * total
    running = 0
    for index, count in enumerate(histogram[:-1]):
        running += count
        if running >= needed:
            return (index + 1) * LATENCY_BIN
    return largest


def _percentile(values, fraction):
    """Return the fraction-quantile of a sorted list (the sample at or above it), 0 if empty."""
    if not values:
        return 0.0
    return values[min(len(values) - 1, int(fraction * len(values)))]


def check_run_settings(values):
    """Raise ValueError naming the problem if the run parameters in values are inconsistent."""
    for name in ('real_time_factor', 'publish_rate', 'duration'):
        if not (math.isfinite(values[name]) and values[name] >= 0.0):
            raise ValueError(f'{name} must be finite and >= 0, got {values[name]!r}')
    if not (math.isfinite(values['max_clearance']) and values['max_clearance'] > 0.0):
        raise ValueError(f'max_clearance must be > 0 m, got {values["max_clearance"]!r}')
    for name in CLEARANCE_NAMES:
        if values[name] > values['max_clearance']:
            raise ValueError(f'{name} = {values[name]!r} m exceeds max_clearance = '
                             f'{values["max_clearance"]!r} m')


def model_parameters_from(values):
    """Build (and so validate) ModelParameters from a dict holding every model parameter."""
    return ModelParameters(**{name: values[name] for name in MODEL_PARAMETER_NAMES})


class _Counters:
    """What the simulation thread measures, read by the diagnostics timer (under _lock)."""

    def __init__(self):
        self.published_ticks = 0
        self.overruns = 0  # ticks skipped because their deadline had passed
        self.slips = 0  # re-anchorings of the time base because integration fell behind
        self.slip_time = 0.0  # s of wall clock lost in slips
        self.integration_wall = 0.0  # s of wall clock spent integrating
        self.simulated = 0.0  # s of simulated time integrated
        self.impacts = 0  # contact onsets
        self.lag = 0.0  # s the last state came out after its deadline (0 if on time)
        self.lag_max = 0.0  # s, largest lag since the last diagnostics
        self.lateness = []  # s, publish time - deadline of each tick since the last diagnostics
        self.command_latency = []  # s (wall), state deadline -> command in force, this period
        self.command_effect_delay = []  # s (simulated), state stamp -> command acts, this period
        self.unmatched_commands = 0  # tagged commands whose state is not remembered (total)
        self.latency_histogram = [0] * (LATENCY_BINS + 1)  # whole run; the last bin: beyond
        self.latency_max = 0.0  # s, whole run


class SimulatorNode(Node):
    """ROS 2 front end of the model core; see the module docstring for the policies."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        with destroyed_on_failure(self):
            self._declare_parameters()
            values = self._parameter_values()
            params = model_parameters_from(values)  # ParameterError on a bad configuration
            check_run_settings(values)
            check_excitation_change(values, values)
            self._run_values = {name: values[name] for name in RUN_PARAMETERS}

            self._lock = threading.Lock()
            self._sim = Simulation(params)
            self._profile_kind = 'constant'
            self._apply_excitation_profile(values)
            self._published_stamps = deque(maxlen=STAMP_MEMORY)  # (stamp [ns], deadline [s])
            self._last_applied = None  # (wall clock [s], simulated time [s]) of the last change
            self._mode = PAUSED if values['start_paused'] else RUNNING
            # After a paused start, the first tick waits for the subscribers already in the graph
            # (a recorder) to be matched: a state sent before its match is lost to them.
            self._await_matching = bool(values['start_paused'])
            self._mode_reason = ''
            self._generation = 0  # incremented by every reset, to drop a state from before it
            self._reanchor = 'now'  # None, 'now' or 'continue': how to re-anchor the time base
            self._counters = _Counters()
            self._refused_commands = 0
            self._last_refusal = ''
            self._exit_code = 0
            self._stop = threading.Event()
            self._wake = threading.Event()
            self._thread = None

            state_qos = conv.reliable_qos(10)
            self._state_publishers = {joint: self.create_publisher(JointState, topic, state_qos)
                                      for joint, topic in STATE_TOPICS.items()}
            self._clearance_publisher = self.create_publisher(
                Float64MultiArray, CLEARANCE_STATE_TOPIC, conv.latched_qos())
            self._diagnostics_publisher = self.create_publisher(
                DiagnosticArray, DIAGNOSTICS_TOPIC, state_qos)
            self._clock_publisher = None
            self._clock_qos = state_qos
            if self._run_values['publish_clock']:
                self._clock_publisher = self.create_publisher(ClockMessage, CLOCK_TOPIC, state_qos)

            self.create_subscription(Float64MultiArray, CLEARANCE_COMMAND_TOPIC,
                                     self._on_clearance_command, state_qos)
            self.create_service(Trigger, '~/reset', self._on_reset)
            self.create_service(SetBool, '~/pause', self._on_pause)
            self.add_on_set_parameters_callback(self._validate_parameter_change)
            self.add_post_set_parameters_callback(self._apply_parameter_change)

            # Diagnostics run on the steady clock: the node is the source of simulated time and
            # must keep reporting while paused or when someone sets use_sim_time.
            self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
            self._diagnostics_timer = self.create_timer(
                DIAGNOSTICS_PERIOD, self._on_diagnostics_timer, clock=self._steady_clock)
            self._last_report = None
            self._finished_guard = self.create_guard_condition(lambda: None)
            self._publish_clearance_state()

    # --- parameters -------------------------------------------------------------------
    def _declare_parameters(self):
        defaults = default_parameter_values()
        for name in MODEL_PARAMETER_NAMES:
            self.declare_parameter(name, defaults[name], model_parameter_descriptor(name))
        for name in RUN_PARAMETERS:
            self.declare_parameter(name, defaults[name], run_parameter_descriptor(name))
        for name, (default, kind, description) in PROFILE_PARAMETERS.items():
            constraints = ("one of 'constant', 'ramp', 'step', 'points'"
                           if kind == ParameterType.PARAMETER_STRING else
                           'checked with the other excitation_profile parameters when used')
            self.declare_parameter(name, defaults[name], ParameterDescriptor(
                name=name, type=kind, description=description,
                additional_constraints=constraints))

    def _apply_excitation_profile(self, values):
        """Put the profile in values into force from the current simulated time (lock held)."""
        breakpoints = excitation_breakpoints(values['excitation_profile'],
                                             values['excitation_profile_times'],
                                             values['excitation_profile_frequencies'])
        t_now, theta_now = self._sim.t, self._sim.excitation_phase()
        if breakpoints is None:
            profile = constant_profile(values['excitation_frequency'], t_now, theta_now)
        else:
            times, omegas = breakpoints
            profile = piecewise_linear_profile([t_now + t for t in times], omegas, t_now,
                                               theta_now)
        self._sim.set_excitation_profile(*profile)
        self._profile_kind = values['excitation_profile']

    def _parameter_values(self, changes=()):
        values = {name: self.get_parameter(name).value for name in ALL_PARAMETER_NAMES}
        for parameter in changes:
            values[parameter.name] = parameter.value
        return values

    def _validate_parameter_change(self, changes):
        """Refuse (with the reason) any change that would give an invalid configuration."""
        try:
            current = self._parameter_values()
            values = dict(current, **{parameter.name: parameter.value for parameter in changes})
            model_parameters_from(values)
            check_run_settings(values)
            check_excitation_change(values, current)
        except (ParameterError, ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameter_change(self, changes):
        """Put an accepted change into force (called after the node stored the new values)."""
        try:
            self._put_in_force({parameter.name for parameter in changes})
        except Exception:  # validated already; if this still fails, say so but keep running
            self.get_logger().error('could not apply a parameter change:\n'
                                    + traceback.format_exc())

    def _put_in_force(self, names):
        """Hand the node's parameter values to the simulation and the loop."""
        values = self._parameter_values()
        params = model_parameters_from(values)
        with self._lock:
            running_reference = self._sim.params.gravity_reference
            if params.gravity_reference != running_reference:
                params = params.replace(gravity_reference=running_reference)
            if params != self._sim.params:
                self._sim.set_parameters(params)
            if names & (set(PROFILE_PARAMETERS) | {'excitation_frequency'}):
                self._apply_excitation_profile(values)
            self._last_applied = (time.perf_counter(), self._sim.t)
            previous = self._run_values
            self._run_values = {name: values[name] for name in RUN_PARAMETERS}
            if (previous['real_time_factor'] != self._run_values['real_time_factor']
                    or previous['publish_rate'] != self._run_values['publish_rate']):
                self._reanchor = self._reanchor or 'continue'
        if 'gravity_reference' in names and values['gravity_reference'] != running_reference:
            self.get_logger().info(
                f"gravity_reference '{values['gravity_reference']}' will take effect at the "
                f"next ~/reset (running with '{running_reference}')")
        if self._run_values['publish_clock'] and self._clock_publisher is None:
            self._clock_publisher = self.create_publisher(
                ClockMessage, CLOCK_TOPIC, self._clock_qos)
        if names & set(CLEARANCE_NAMES):
            self._publish_clearance_state()
        self._wake.set()

    # --- subscriptions and services ---------------------------------------------------
    def _on_clearance_command(self, message):
        """Set c_1, c_2 from clearance/command; refuse bad commands with a throttled warning."""
        try:
            upper, lower = conv.parse_clearance_command(
                message.data, self._run_values['max_clearance'])
            results = self.set_parameters_atomically([
                Parameter('upper_clearance', Parameter.Type.DOUBLE, upper),
                Parameter('lower_clearance', Parameter.Type.DOUBLE, lower)])
            if not results.successful:
                raise conv.ClearanceCommandError(results.reason)
            answered = conv.answered_stamp_nanoseconds(message)
            if answered is not None:
                self._measure_command_latency(answered)
        except Exception as error:  # no input may take the node down
            self._refused_commands += 1
            self._last_refusal = str(error)
            self.get_logger().warning(
                f'refused clearance command {list(message.data)!r}: {error}; keeping '
                f'c_1 = {self._sim.params.upper_clearance!r} m, '
                f'c_2 = {self._sim.params.lower_clearance!r} m',
                throttle_duration_sec=WARNING_THROTTLE)

    def _measure_command_latency(self, answered):
        """Record how long after the state stamped `answered` [ns] the command took effect.

        Called right after the command's parameter change went into force (_put_in_force set
        _last_applied); a command equal to the clearances in force counts as in force then.
        """
        with self._lock:
            applied, self._last_applied = self._last_applied, None
            if applied is None:
                return
            deadline = next((wall for stamp, wall in reversed(self._published_stamps)
                             if stamp == answered), None)
            if deadline is None:
                self._counters.unmatched_commands += 1
                return
            applied_wall, applied_sim = applied
            latency = applied_wall - deadline
            counters = self._counters
            counters.command_latency.append(latency)
            counters.command_effect_delay.append(applied_sim - answered * 1e-9)
            counters.latency_histogram[min(max(int(latency / LATENCY_BIN), 0),
                                           LATENCY_BINS)] += 1
            counters.latency_max = max(counters.latency_max, latency)

    def _on_reset(self, request, response):
        """Start again at t = 0 from rest with the parameters in force (~/reset)."""
        try:
            params = model_parameters_from(self._parameter_values())
            with self._lock:
                self._sim.reset(params)
                self._apply_excitation_profile(self._parameter_values())
                self._published_stamps.clear()
                self._generation += 1
                self._reanchor = 'now'
                if self._mode in (DIVERGED, FAILED):
                    self._mode = RUNNING
                    self._mode_reason = ''
                mode = self._mode
            self._wake.set()
            response.success = True
            response.message = (f'reset to t = 0 s ({mode}, gravity_reference '
                                f"'{params.gravity_reference}')")
            self.get_logger().info(response.message)
        except Exception as error:  # a service call must never kill the node
            response.success = False
            response.message = f'reset failed: {error}'
        return response

    def _on_pause(self, request, response):
        """Pause (data = true) or resume (data = false) the simulation (~/pause)."""
        with self._lock:
            t = self._sim.t
            if request.data:
                if self._mode == RUNNING:
                    self._mode = PAUSED
                    response.success, response.message = True, f'paused at t = {t:.6f} s'
                elif self._mode == PAUSED:
                    response.success, response.message = True, f'already paused at t = {t:.6f} s'
                else:
                    response.success, response.message = False, f'cannot pause: {self._mode}'
            else:
                if self._mode == PAUSED:
                    self._mode = RUNNING
                    self._reanchor = 'now'
                    response.success, response.message = True, f'resumed at t = {t:.6f} s'
                elif self._mode == RUNNING:
                    response.success, response.message = True, f'already running, t = {t:.6f} s'
                else:
                    response.success = False
                    response.message = f'cannot resume: {self._mode} {self._mode_reason}'.strip()
        self._wake.set()
        return response

    # --- diagnostics ------------------------------------------------------------------
    def _publish_clearance_state(self):
        params = self._sim.params
        self._clearance_publisher.publish(
            conv.clearance_message(params.upper_clearance, params.lower_clearance))

    def _on_diagnostics_timer(self):
        try:
            self._publish_clearance_state()
            self._diagnostics_publisher.publish(self._diagnostics())
        except Exception:  # reporting must not stop the simulation
            self.get_logger().error('diagnostics failed:\n' + traceback.format_exc(),
                                    throttle_duration_sec=10.0)

    def _diagnostics(self):
        now = time.perf_counter()
        with self._lock:
            c = self._counters
            snapshot = {'ticks': c.published_ticks, 'overruns': c.overruns, 'slips': c.slips,
                        'integration_wall': c.integration_wall, 'simulated': c.simulated,
                        'impacts': c.impacts}
            lateness = sorted(c.lateness)
            command_latency = sorted(c.command_latency)
            effect_delay = sorted(c.command_effect_delay)
            unmatched = c.unmatched_commands
            histogram = list(c.latency_histogram)
            latency_max = c.latency_max
            c.command_latency = []
            c.command_effect_delay = []
            profile_kind = self._profile_kind
            lag_max = c.lag_max
            lag = c.lag
            c.lateness = []
            c.lag_max = 0.0
            slip_time = c.slip_time
            mode, reason = self._mode, self._mode_reason
            params = self._sim.params
            sim_time = self._sim.t
            excitation_frequency = self._sim.excitation_frequency_now()
            run = dict(self._run_values)
        previous, self._last_report = self._last_report, (now, snapshot)
        if previous is None:  # not started yet
            previous = (now, snapshot)
        wall = max(now - previous[0], 1e-9)
        delta = {key: snapshot[key] - previous[1][key] for key in snapshot}
        simulated = delta['simulated']
        values = {
            'state': mode,
            'sim_time_s': sim_time,
            'real_time_factor_requested': run['real_time_factor'],
            'real_time_factor_achieved': simulated / wall,
            'integration_capacity': (simulated / delta['integration_wall']
                                     if delta['integration_wall'] > 0 else 0.0),
            'lag_s': lag,
            'lag_max_s': lag_max,
            'publish_lateness_p99_s': (lateness[min(len(lateness) - 1,
                                                    int(0.99 * len(lateness)))]
                                       if lateness else 0.0),
            'overruns': delta['overruns'],
            'overruns_total': snapshot['overruns'],
            'slips_total': snapshot['slips'],
            'slip_time_total_s': slip_time,
            'published_ticks': delta['ticks'],
            'publish_rate_hz': run['publish_rate'],
            'impacts_per_second': delta['impacts'] / simulated if simulated > 0 else 0.0,
            'impacts_total': snapshot['impacts'],
            'upper_clearance_m': params.upper_clearance,
            'lower_clearance_m': params.lower_clearance,
            'excitation_frequency_rad_s': excitation_frequency,
            'excitation_profile': profile_kind,
            'gravity_reference': params.gravity_reference,
            'gravity_reference_pending': self.get_parameter('gravity_reference').value,
            'refused_clearance_commands': self._refused_commands,
            'last_refusal': self._last_refusal,
            'command_latency_count': len(command_latency),
            'command_latency_p50_s': _percentile(command_latency, 0.5),
            'command_latency_p99_s': _percentile(command_latency, 0.99),
            'command_latency_max_s': command_latency[-1] if command_latency else 0.0,
            'command_effect_delay_p99_s': _percentile(effect_delay, 0.99),
            'command_latency_unmatched_total': unmatched,
            'command_latency_count_total': sum(histogram),
            'command_latency_p99_total_s': _histogram_quantile(histogram, 0.99, latency_max),
            'command_latency_max_total_s': latency_max,
        }
        status = DiagnosticStatus(name=f'{self.get_name()}: {DIAGNOSTICS_TASK}',
                                  hardware_id='rotor_impact_sim')
        if mode in (DIVERGED, FAILED):
            status.level = DiagnosticStatus.ERROR
            status.message = f'{mode}: {reason}'
        elif mode == RUNNING and (delta['overruns'] or delta['slips']):
            status.level = DiagnosticStatus.WARN
            status.message = (f'running behind: {delta["overruns"]} overruns, '
                              f'{delta["slips"]} slips in the last {wall:.1f} s')
        else:
            status.level = DiagnosticStatus.OK
            status.message = mode
        status.values = conv.key_values(values)
        report = DiagnosticArray(status=[status])
        report.header.stamp = self.get_clock().now().to_msg()
        return report

    # --- simulation thread ------------------------------------------------------------
    @property
    def exit_code(self):
        """0 after a normal end (signal, duration), 1 after an internal failure."""
        return self._exit_code

    @property
    def finished(self):
        """True once the node should end (duration reached or internal failure)."""
        return self._mode == FINISHED or self._exit_code != 0

    def describe_run(self):
        """Return a one-line description of the run settings, for the start-up log."""
        run = self._run_values
        state = ('paused until ~/pause is called with false' if self._mode == PAUSED
                 else 'running')
        return (f'{state}: real_time_factor {run["real_time_factor"]:g}, publish_rate '
                f'{run["publish_rate"]:g} Hz, duration {run["duration"]:g} s (0 = until stopped)')

    def warm_up(self):
        """Compile (or load from numba's cache) everything the loop calls, before pacing."""
        scratch = Simulation(self._sim.params)
        scratch.advance(1e-3, [5e-4, 1e-3])
        scratch.set_parameters(scratch.params.replace(
            excitation_frequency=scratch.params.excitation_frequency + 1.0))
        scratch.advance(2e-3)
        scratch.sample()

    def start(self):
        """Start the simulation thread."""
        self._last_report = (time.perf_counter(), {
            'ticks': 0, 'overruns': 0, 'slips': 0, 'integration_wall': 0.0, 'simulated': 0.0,
            'impacts': 0})
        self._thread = threading.Thread(target=self._run, name='simulation', daemon=True)
        self._thread.start()

    def stop(self):
        """Stop the simulation thread and wait for it."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            try:
                self._thread.join(timeout=5.0)
            except RuntimeError:
                pass  # a signal interrupted start(): the thread never ran, or sees _stop

    def _wait_for_matching(self, timeout=None):
        """Wait until each state publisher has matched every subscriber the graph lists."""
        end = time.monotonic() + (MATCH_WAIT if timeout is None else timeout)
        while not self._stop.is_set():
            if all(publisher.get_subscription_count()
                   >= self.count_subscribers(publisher.topic_name)
                   for publisher in self._state_publishers.values()):
                return True
            if time.monotonic() > end:
                return False
            time.sleep(MATCH_POLL)
        return False

    def _duration_reached(self, t):
        duration = self._run_values['duration']
        return duration > 0.0 and t >= duration - 1e-12

    def _run(self):
        try:
            self._loop()
        except Exception:  # report, then let main() exit non-zero
            if not self._stop.is_set() and rclpy.ok(context=self.context):
                with self._lock:
                    self._mode = FAILED
                    self._mode_reason = 'internal error'
                    self._exit_code = 1
                self.get_logger().fatal('simulation thread failed:\n' + traceback.format_exc())
                self._finished_guard.trigger()

    def _loop(self):
        anchor_wall = anchor_sim = 0.0
        tick = 0  # index of the last tick handled since the anchor
        last_deadline = None
        while not self._stop.is_set():
            with self._lock:
                mode = self._mode
                reanchor, self._reanchor = self._reanchor, None
                run = self._run_values
                generation = self._generation
                sim_now = self._sim.t
            if mode != RUNNING:
                self._wake.wait(0.05)
                self._wake.clear()
                last_deadline = None
                with self._lock:
                    self._reanchor = self._reanchor or 'now'
                continue
            if self._await_matching:
                self._await_matching = False
                if not self._wait_for_matching():
                    self.get_logger().warning(
                        f'not every subscriber of the states matched within {MATCH_WAIT:g} s: '
                        'starting anyway (they may miss the first states)')
                with self._lock:
                    self._reanchor = 'now'
                continue
            if self._duration_reached(sim_now):
                self._finish(sim_now)
                continue
            rtf = run['real_time_factor']
            rate = run['publish_rate']
            publishing = rate > 0.0
            if rtf == 0.0:
                span = 1.0 / rate if publishing else UNPUBLISHED_CHUNK
                self._step(min(sim_now + span, self._duration_limit(run)), generation,
                           publishing, deadline=None)
                last_deadline = None
                continue
            period = 1.0 / rate if publishing else UNPUBLISHED_CHUNK / rtf
            now = time.perf_counter()
            if reanchor is not None:
                # After a change of rate or factor, go on from the last tick's deadline so the
                # simulated time stays continuous with the wall clock; else start from now.
                recent = last_deadline is not None and now - last_deadline < period
                anchor_wall = last_deadline if reanchor == 'continue' and recent else now
                anchor_sim, tick = sim_now, 0
            due = tick + 1
            if anchor_wall + due * period < now:
                # Missed deadlines: go straight to the next tick still ahead (no burst).
                ahead = int(math.floor((now - anchor_wall) / period)) + 1
                with self._lock:
                    self._counters.overruns += ahead - due
                due = ahead
            target = anchor_sim + rtf * due * period
            limit = self._duration_limit(run)
            if target > limit:
                target = limit
            deadline = anchor_wall + (target - anchor_sim) / rtf
            late = self._step(target, generation, publishing, deadline)
            tick, last_deadline = due, deadline
            if late is not None and late > LAG_LIMIT:
                with self._lock:
                    self._counters.slips += 1
                    self._counters.slip_time += late
                    self._reanchor = 'now'
                self.get_logger().warning(
                    f'integration fell {late:.3f} s behind the wall clock: time base '
                    f're-anchored (real_time_factor {rtf:g} is more than this machine '
                    'sustains here)', throttle_duration_sec=WARNING_THROTTLE)

    def _duration_limit(self, run):
        return run['duration'] if run['duration'] > 0.0 else math.inf

    def _step(self, target, generation, publishing, deadline):
        """Integrate to target [s]; publish at deadline (wall clock, None = at once).

        Returns how late [s] the state was ready after its deadline, or None if nothing came
        out (diverged, paused or reset in the meantime).
        """
        while True:
            with self._lock:
                if generation != self._generation or self._mode != RUNNING:
                    return None
                piece_end = min(target, self._sim.t + MAX_LOCKED_SPAN)
                result = self._integrate_locked(piece_end)
                if result is None:
                    return None
                if piece_end >= target:
                    sample, params = result
                    break
        finished = time.perf_counter()
        late = 0.0
        if deadline is not None:
            late = finished - deadline
            if late < 0.0:
                self._sleep_until(deadline)
            with self._lock:
                self._counters.lag = max(late, 0.0)
                self._counters.lag_max = max(self._counters.lag_max, self._counters.lag)
        if publishing:
            with self._lock:
                if generation != self._generation:
                    return None
                self._publish_sample(sample, params)
                published = time.perf_counter()
                self._published_stamps.append(
                    (round(sample[0] * 1e9), deadline if deadline is not None else published))
                counters = self._counters
                counters.published_ticks += 1
                if deadline is not None:
                    lateness = published - deadline
                    counters.lateness.append(lateness)
                    counters.lag = max(lateness, 0.0)
                    counters.lag_max = max(counters.lag_max, counters.lag)
        return late

    def _integrate_locked(self, target):
        """Advance the simulation to target [s] (lock held); return (sample, params) or None.

        None means the state diverged (or turned non-finite): the node stops integrating and
        nothing of it is published.
        """
        started = time.perf_counter()
        t_before = self._sim.t
        try:
            trajectory = (self._sim.advance(target) if target > t_before
                          else self._sim.sample())
        except (SimulationDiverged, IntegrationFailed) as error:
            self._stop_diverged(str(error))
            return None
        counters = self._counters
        counters.integration_wall += time.perf_counter() - started
        counters.simulated += self._sim.t - t_before
        counters.impacts += int(trajectory.onset_times.shape[0])
        sample = (float(trajectory.t[-1]), trajectory.state[-1], trajectory.contact_force[-1],
                  trajectory.baseplate[-1], float(trajectory.motor_torque[-1]))
        if not all(math.isfinite(v) for v in sample[1]):
            self._stop_diverged(f'non-finite state at t = {sample[0]:.6f} s')
            return None
        return sample, self._sim.params

    def _stop_diverged(self, reason):
        self._mode = DIVERGED
        self._mode_reason = reason
        self.get_logger().error(f'simulation stopped: {reason}; call ~/reset')

    def _sleep_until(self, deadline):
        # Long waits in interruptible slices (so stop() is prompt), then a plain sleep to just
        # before the deadline, then a busy-wait: a sleep alone wakes up 0.1-0.3 ms late.
        remaining = deadline - time.perf_counter()
        while remaining > 0.02 and not self._stop.is_set():
            self._stop.wait(remaining - 0.01)
            remaining = deadline - time.perf_counter()
        if remaining > SPIN_MARGIN:
            time.sleep(remaining - SPIN_MARGIN)
        while time.perf_counter() < deadline:
            pass

    def _publish_sample(self, sample, params):
        t, state, force, baseplate, torque = sample
        messages = conv.body_states(t, state, force, baseplate, torque, params)
        for joint, publisher in self._state_publishers.items():
            publisher.publish(messages[joint])
        clock_publisher = self._clock_publisher
        if clock_publisher is not None and self._run_values['publish_clock']:
            clock_publisher.publish(ClockMessage(clock=conv.stamp_from_seconds(t)))

    def _finish(self, t):
        with self._lock:
            if self._mode == FINISHED:
                return
            self._mode = FINISHED
            published, skipped = self._counters.published_ticks, self._counters.overruns
        self.get_logger().info(f'duration reached at t = {t:.6f} s: exiting ({published} ticks '
                               f'published, {skipped} skipped)')
        self._finished_guard.trigger()


def main(args=None):
    """Run the simulator node until Ctrl-C, SIGTERM or `duration`; return the exit code.

    Exit codes: 0 after Ctrl-C, SIGTERM or `duration`; 1 after an internal failure; 2 for an
    invalid configuration. (A signal that arrives while Python is still importing the modules,
    before main() runs, gets Python's default handling.)
    """
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)

    def run(node, executor):
        node.get_logger().info('loading the compiled model (the first start after an install '
                               'compiles it, which can take a while; later starts are quick)')
        started = time.perf_counter()
        node.warm_up()
        if not rclpy.ok():
            return 0  # Ctrl-C or SIGTERM during the warm-up
        node.get_logger().info(f'model ready in {time.perf_counter() - started:.1f} s')
        node.get_logger().info(node.describe_run())
        node.start()
        while rclpy.ok() and not node.finished:
            executor.spin_once(timeout_sec=0.1)
        return node.exit_code

    def close(node):
        node.stop()
        return node.exit_code

    return run_node(NODE_NAME, SimulatorNode, run, close, args, number_example='25.0')


if __name__ == '__main__':
    sys.exit(main())
