"""The simulator node's ROS parameters: their schema, descriptors and validation, no node.

Three groups: the model's (core.PARAMETER_SPECS and gravity_reference), the run's
(RUN_PARAMETERS) and the excitation profile's (PROFILE_PARAMETERS). `configuration_from`
turns a full set of values into what the runner takes, or says what is wrong with it.
"""

import math
from typing import Any, Mapping

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType

from rotor_impact_sim.core import ModelParameters, PARAMETER_SPECS, ParameterError
from rotor_impact_sim.core.excitation import ExcitationProfile, PROFILE_KINDS
from rotor_impact_sim.core.run_records import RunSettings, SMALLEST_RATE
from rotor_impact_sim.core.text import excerpt

MODEL_PARAMETER_NAMES = tuple(PARAMETER_SPECS) + ('gravity_reference',)
CLEARANCE_NAMES = ('upper_clearance', 'lower_clearance')

# Run parameters: name -> (default, minimum, maximum or None for bool, description).
RUN_PARAMETERS: dict[str, tuple[float | bool, float | None, float | None, str]] = {
    'real_time_factor': (
        1.0, 0.0, 1000.0,
        'simulated seconds per wall-clock second; 0 = as fast as possible'),
    'publish_rate': (
        1000.0, 0.0, 10000.0,
        '[Hz] state publishing rate: per wall-clock second when real_time_factor > 0, per '
        'simulated second when it is 0; 0 = publish no states (measures integration capacity)'),
    'publish_clock': (False, None, None, 'publish the simulated time on /clock at every tick'),
    'publish_joint_states': (
        False, None, None,
        'also publish the four joints on one joint_states topic at every tick, as '
        'robot_state_publisher and joint-state plots read them (one more 1-kHz topic)'),
    'start_paused': (
        False, None, None,
        'start paused (read at start-up): no states until ~/pause is called with false, so '
        'that a recorder can subscribe first'),
    'duration': (
        0.0, 0.0, 1e9, '[s] of simulated time after which the node exits; 0 = until stopped'),
    'max_clearance': (
        0.05, 0.0, 1.0, '[m] largest clearance c_1 or c_2 a parameter or command may set'),
    'scene_rate': (
        30.0, 0.0, 100.0,
        '[Hz] per wall-clock second: how often scene/markers shows the latest state; '
        '0 = no scene'),
}
PACING_NAMES = ('real_time_factor', 'publish_rate', 'duration')
# 1/s: the fastest motion the simulator takes. The integrator runs about six times real time
# at this rate on a 2-core virtual machine, so a locked piece of integration (MAX_LOCKED_SPAN)
# takes about 10 ms; the paper's machine is at 1.4e3 1/s.
REAL_TIME_RATE_LIMIT = 2e5
# Excitation-profile parameters: name -> (default, type, description). The default arrays are
# the controller's ramp scenario, used only once excitation_profile is 'ramp'.
PROFILE_PARAMETERS: dict[str, tuple[str | list[float], int, str]] = {
    'excitation_profile': (
        'constant', ParameterType.PARAMETER_STRING,
        "omega(t): 'constant' (excitation_frequency), 'ramp', 'step' or 'points' (see "
        'core.excitation); phase-continuous'),
    'excitation_profile_times': (
        [0.0, 60.0], ParameterType.PARAMETER_DOUBLE_ARRAY,
        '[s] breakpoint times, counted from the moment the profile takes effect'),
    'excitation_profile_frequencies': (
        [90.0, 160.0], ParameterType.PARAMETER_DOUBLE_ARRAY,
        '[rad/s] omega at the breakpoints (step: one more than times, the first before t_1)'),
}
ALL_PARAMETER_NAMES = MODEL_PARAMETER_NAMES + tuple(RUN_PARAMETERS) + tuple(PROFILE_PARAMETERS)


def model_parameter_descriptor(name: str) -> ParameterDescriptor:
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


def run_parameter_descriptor(name: str) -> ParameterDescriptor:
    """Return the ParameterDescriptor of a run parameter (RUN_PARAMETERS)."""
    _, low, high, description = RUN_PARAMETERS[name]
    if low is None or high is None:  # a boolean
        # start_paused is read at start-up only: set later it would say what is not so.
        return ParameterDescriptor(name=name, type=ParameterType.PARAMETER_BOOL,
                                   description=description, read_only=name == 'start_paused')
    return ParameterDescriptor(
        name=name, type=ParameterType.PARAMETER_DOUBLE, description=description,
        additional_constraints=(f'> 0, <= {high:g}' if name == 'max_clearance'
                                else f'0 or >= {SMALLEST_RATE:g}, <= {high:g}'
                                if name in ('real_time_factor', 'publish_rate', 'scene_rate')
                                else f'>= {low:g}, <= {high:g}'),
        floating_point_range=[FloatingPointRange(
            from_value=float(low), to_value=float(high), step=0.0)])


def profile_parameter_descriptor(name: str) -> ParameterDescriptor:
    """Return the ParameterDescriptor of an excitation-profile parameter (PROFILE_PARAMETERS)."""
    _, kind, description = PROFILE_PARAMETERS[name]
    constraints = ('one of ' + ', '.join(f"'{k}'" for k in PROFILE_KINDS)
                   if kind == ParameterType.PARAMETER_STRING else
                   'checked with the other excitation_profile parameters when used')
    return ParameterDescriptor(name=name, type=kind, description=description,
                               additional_constraints=constraints)


def default_parameter_values() -> dict[str, Any]:
    """Built-in defaults of every node parameter: the paper's case (= config/params.yaml)."""
    values = ModelParameters().as_dict()
    values.update({name: spec[0] for name, spec in RUN_PARAMETERS.items()})
    values.update({name: spec[0] for name, spec in PROFILE_PARAMETERS.items()})
    return values


def configuration_from(values: Mapping[str, Any]
                       ) -> tuple[ModelParameters, RunSettings, ExcitationProfile]:
    """(ModelParameters, RunSettings, ExcitationProfile) of parameter values, validated.

    Raises ParameterError or ValueError naming the problem.
    """
    for name, (default, *_) in RUN_PARAMETERS.items():
        value = values[name]
        if isinstance(default, bool) and not isinstance(value, bool):
            raise ValueError(f'{name} must be true or false, got {excerpt(value)}')
        if not isinstance(default, bool) and (isinstance(value, bool)
                                              or not isinstance(value, (int, float))):
            raise ValueError(f'{name} must be a number, got {excerpt(value)}')
    if not isinstance(values['excitation_profile'], str):
        raise ValueError(f'excitation_profile must be one of {", ".join(PROFILE_KINDS)}, got '
                         f'{excerpt(values["excitation_profile"])}')
    params = ModelParameters(**{name: values[name] for name in MODEL_PARAMETER_NAMES})
    settings = RunSettings(**{name: values[name] for name in PACING_NAMES})
    max_clearance = values['max_clearance']
    if not (math.isfinite(max_clearance) and max_clearance > 0.0):
        raise ValueError(f'max_clearance must be > 0 m, got {max_clearance!r}')
    scene_rate, highest_scene_rate = values['scene_rate'], RUN_PARAMETERS['scene_rate'][2]
    # A positive rate below SMALLEST_RATE would be a scene drawn once in more than 11 days.
    if not (math.isfinite(scene_rate) and (scene_rate == 0.0 or SMALLEST_RATE <= scene_rate
                                           <= highest_scene_rate)):
        raise ValueError(f'scene_rate must be 0 (no scene) or >= {SMALLEST_RATE:g} Hz and <= '
                         f'{highest_scene_rate:g} Hz, got {scene_rate!r}')
    for name in CLEARANCE_NAMES:
        if values[name] > max_clearance:
            raise ValueError(f'{name} = {values[name]!r} m exceeds max_clearance = '
                             f'{max_clearance!r} m')
    check_real_time_rate(params)
    excitation = ExcitationProfile(values['excitation_profile'], values['excitation_frequency'],
                                   values['excitation_profile_times'],
                                   values['excitation_profile_frequencies'])
    return params, settings, excitation


def check_real_time_rate(params: ModelParameters) -> None:
    """Refuse a parameter set whose motion is too fast for the simulator to stay responsive.

    The integrator's cost grows with the fastest rate of the motion. Above
    REAL_TIME_RATE_LIMIT one locked piece of integration (core.realtime.MAX_LOCKED_SPAN of
    simulated time) could hold the runner for seconds, during which the node would answer
    nothing; falling behind the pace is counted, not refused. Raises ParameterError naming
    the fastest single term.
    """
    fastest = params.fastest_rate()
    if fastest <= REAL_TIME_RATE_LIMIT:
        return
    values = params.as_dict()
    pairs = {f'sqrt({stiffness} / {mass})': math.sqrt(values[stiffness] / values[mass])
             for stiffness, mass in (('coupling_stiffness', 'impact_mass'),
                                     ('contact_stiffness', 'impact_mass'),
                                     ('suspension_stiffness', 'casing_mass'))}
    pairs.update({f'{damping} / {mass}': values[damping] / values[mass]
                  for damping, mass in (('coupling_damping', 'impact_mass'),
                                        ('contact_damping', 'impact_mass'),
                                        ('suspension_damping', 'casing_mass'),
                                        ('motor_slope', 'rotor_inertia'))})
    pairs['motor_torque / motor_slope (the rotor speed)'] = (
        values['motor_torque'] / values['motor_slope'] if values['motor_slope'] > 0.0
        else math.inf)
    pairs['excitation_frequency'] = values['excitation_frequency']
    largest = max(pairs, key=pairs.__getitem__)
    raise ParameterError(
        f'the motion is too fast to simulate in real time: its fastest rate is {fastest:.3g} '
        f'1/s ({largest} = {pairs[largest]:.3g} 1/s), and the simulator takes up to '
        f'{REAL_TIME_RATE_LIMIT:.3g} 1/s; use a softer spring, a heavier mass or less damping')


def descriptor(name: str) -> ParameterDescriptor:
    """Return the ParameterDescriptor of any of the node's parameters."""
    if name in MODEL_PARAMETER_NAMES:
        return model_parameter_descriptor(name)
    if name in RUN_PARAMETERS:
        return run_parameter_descriptor(name)
    return profile_parameter_descriptor(name)


def parameter_declarations() -> list[tuple[str, Any, ParameterDescriptor]]:
    """(name, default, ParameterDescriptor) of every parameter, as the node declares them."""
    return [(name, default, descriptor(name))
            for name, default in default_parameter_values().items()]
