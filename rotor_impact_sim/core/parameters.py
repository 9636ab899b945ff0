"""Model parameters of the rotor / casing / impact-body system, validated, in SI units.

Symbols follow the paper (Table 1) and docs/MODEL.md. Every quantity is in SI units:
kg, m, s, rad, N, N m. The names double as the simulator node's ROS parameter names.
"""

from dataclasses import dataclass, fields
import math
import sys
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from .text import excerpt

GRAVITY = 9.81  # m/s^2, standard gravity rounded (the paper gives no value)
# The smallest normal double. Below it (other than 0) numbers are subnormal: rcl cannot read them
# back from a parameter (strtod's ERANGE), and no physical quantity of the model is that small.
SMALLEST_NORMAL = sys.float_info.min

GRAVITY_REFERENCES = ('equilibrium', 'absolute')
# 1/s: the fastest rate of the casing / impact-body motion (masses against their springs and
# dampers) that an integration can follow. A 1-s run needs at least this many steps, which is
# what one run may take at most (the sweep's step budget, 1e8): beyond it nothing can come out,
# the step underflows or the budget runs out, so such masses are refused before any run.
MAX_MOTION_RATE = 1e8


@dataclass(frozen=True)
class ParameterSpec:
    """What one parameter means, for documentation, ROS descriptors and validation."""

    name: str
    symbol: str
    unit: str
    description: str
    minimum: float
    maximum: float
    minimum_inclusive: bool


# (name, paper symbol, unit, default, lower bound, lower bound allowed?, upper bound, meaning)
_SPECS = (
    ('casing_mass', 'm', 'kg', 100.0, 0.0, False, 1e6,
     'mass of the rotor casing (Table 1 calls it "mass of the damping body": a mislabel)'),
    ('rotor_mass', 'm_R', 'kg', 40.0, 0.0, False, 1e6, 'mass of the rotor'),
    ('impact_mass', 'm_t', 'kg', 25.0, 0.0, False, 1e6, 'mass of the impact body'),
    ('suspension_stiffness', 'k_1', 'N/m', 1.5e6, 0.0, False, 1e12,
     "stiffness of the casing suspension; Table 1 prints 1.5e5, a typo: the paper's own "
     'results (resonance at 102 rad/s, 18-19 mm no-impact clearances, transmissibility < 1 '
     'above ~146 rad/s) need 1.5e6'),
    ('rotor_inertia', 'J_RT', 'kg m^2', 5.0, 0.0, False, 1e6,
     'moment of inertia of the rotor about its axis'),
    ('suspension_damping', 'b', 'N s/m', 1.5e3, 0.0, True, 1e9,
     'viscous damping of the casing suspension'),
    ('coupling_stiffness', 'k_t', 'N/m', 8e4, 0.0, False, 1e12,
     'stiffness of the spring between casing and impact body'),
    ('coupling_damping', 'b_t', 'N s/m', 0.0, 0.0, True, 1e9,
     'viscous damping between casing and impact body (the paper uses 0 and 500)'),
    ('eccentricity', 'e_T', 'm', 2e-3, 0.0, True, 1.0,
     'eccentricity of the rotor centre of gravity (the unbalance)'),
    ('motor_torque', 'M_Z', 'N m', 100.0, 0.0, True, 1e6,
     'starting torque of the DC motor; motor torque = M_Z - k_M dPhi/dt'),
    ('motor_slope', 'k_M', 'N m s/rad', 8.0, 0.0, True, 1e6,
     'negative slope of the motor torque-speed characteristic'),
    ('excitation_rise_rate', 'alpha', '1/s', 1.0, 0.0, True, 1e6,
     'rate at which the baseplate motion rises to its steady amplitude'),
    ('excitation_frequency', 'omega', 'rad/s', 100.0, 0.0, True, 1e5,
     'angular frequency of the baseplate motion'),
    ('excitation_amplitude', 'A', 'm', 1e-3, 0.0, True, 1.0,
     'steady amplitude of the baseplate motion'),
    ('contact_stiffness', 'k_c', 'N/m', 4e7, 0.0, False, 1e12,
     'linearised Hertz contact stiffness of the stops'),
    ('contact_damping', 'b_c', 'N s/m', 3e3, 0.0, True, 1e9, 'contact damping of the stops'),
    ('upper_clearance', 'c_1', 'm', 6e-3, 0.0, False, 1.0,
     'gap between the impact body and the upper stop, from static equilibrium'),
    ('lower_clearance', 'c_2', 'm', 6e-3, 0.0, False, 1.0,
     'gap between the impact body and the lower stop, from static equilibrium'),
)

PARAMETER_SPECS = {
    name: ParameterSpec(name, symbol, unit, meaning, low, high, low_ok)
    for name, symbol, unit, _, low, low_ok, high, meaning in _SPECS
}
NUMERIC_DEFAULTS = {name: default for name, _, _, default, *_ in _SPECS}

# Layout of the parameter array handed to the compiled model (see model.py).
NUMERIC_NAMES = tuple(name for name, *_ in _SPECS)
INDEX = {name: i for i, name in enumerate(NUMERIC_NAMES)}
I_ABSOLUTE_GRAVITY = len(NUMERIC_NAMES)
N_PARAMETERS = I_ABSOLUTE_GRAVITY + 1


class ParameterError(ValueError):
    """A model parameter has an invalid value; the message names it and the value."""


def is_subnormal(value: float) -> bool:
    """Whether a number is subnormal: not 0, and smaller in size than SMALLEST_NORMAL."""
    return value != 0.0 and abs(value) < SMALLEST_NORMAL


def _check_number(name: str, value: object) -> float:
    spec = PARAMETER_SPECS[name]
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(
            f'{name} ({spec.symbol}) must be a number in {spec.unit}, got {excerpt(value)}')
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f'{name} ({spec.symbol}) must be finite, got {value!r}')
    if is_subnormal(value):
        raise ParameterError(f'{name} ({spec.symbol}) is the subnormal number {value!r}: '
                             f'other than 0, nothing below {SMALLEST_NORMAL:g} {spec.unit} in '
                             'size is taken')
    too_low = value < spec.minimum or (value == spec.minimum and not spec.minimum_inclusive)
    if too_low:
        bound = '>=' if spec.minimum_inclusive else '>'
        raise ParameterError(
            f'{name} ({spec.symbol}) must be {bound} {spec.minimum:g} {spec.unit}, got {value!r}')
    if value > spec.maximum:
        raise ParameterError(
            f'{name} ({spec.symbol}) must be <= {spec.maximum:g} {spec.unit}, got {value!r}')
    return value


@dataclass(frozen=True)
class ModelParameters:
    """All parameters of the 3-DOF model, SI units; defaults are MODEL.md's (Table 1, k_1 = 1.5e6).

    Construction validates every value and raises ParameterError naming the offending one.
    `gravity_reference` is 'equilibrium' (displacements and clearances from static equilibrium,
    the default) or 'absolute' (the equations as printed, from the unstretched springs).
    """

    casing_mass: float = NUMERIC_DEFAULTS['casing_mass']
    rotor_mass: float = NUMERIC_DEFAULTS['rotor_mass']
    impact_mass: float = NUMERIC_DEFAULTS['impact_mass']
    suspension_stiffness: float = NUMERIC_DEFAULTS['suspension_stiffness']
    rotor_inertia: float = NUMERIC_DEFAULTS['rotor_inertia']
    suspension_damping: float = NUMERIC_DEFAULTS['suspension_damping']
    coupling_stiffness: float = NUMERIC_DEFAULTS['coupling_stiffness']
    coupling_damping: float = NUMERIC_DEFAULTS['coupling_damping']
    eccentricity: float = NUMERIC_DEFAULTS['eccentricity']
    motor_torque: float = NUMERIC_DEFAULTS['motor_torque']
    motor_slope: float = NUMERIC_DEFAULTS['motor_slope']
    excitation_rise_rate: float = NUMERIC_DEFAULTS['excitation_rise_rate']
    excitation_frequency: float = NUMERIC_DEFAULTS['excitation_frequency']
    excitation_amplitude: float = NUMERIC_DEFAULTS['excitation_amplitude']
    contact_stiffness: float = NUMERIC_DEFAULTS['contact_stiffness']
    contact_damping: float = NUMERIC_DEFAULTS['contact_damping']
    upper_clearance: float = NUMERIC_DEFAULTS['upper_clearance']
    lower_clearance: float = NUMERIC_DEFAULTS['lower_clearance']
    gravity_reference: str = 'equilibrium'

    def __post_init__(self) -> None:
        for name in NUMERIC_NAMES:
            object.__setattr__(self, name, _check_number(name, getattr(self, name)))
        if self.gravity_reference not in GRAVITY_REFERENCES:
            raise ParameterError(
                f'gravity_reference must be one of {", ".join(GRAVITY_REFERENCES)}, '
                f'got {excerpt(self.gravity_reference)}')
        self._check_motion_rate()

    def _check_motion_rate(self) -> None:
        """Refuse a mass too small for the springs and dampers on it (see MAX_MOTION_RATE)."""
        link_stiffness = self.coupling_stiffness + self.contact_stiffness
        link_damping = self.coupling_damping + self.contact_damping
        for what, mass, stiffness, damping in (
                ('impact_mass (m_t)', self.impact_mass, link_stiffness, link_damping),
                ('casing_mass + rotor_mass (m + m_R)', self.suspended_mass,
                 self.suspension_stiffness + link_stiffness,
                 self.suspension_damping + link_damping)):
            rate = max(math.sqrt(stiffness / mass), damping / mass)
            if rate > MAX_MOTION_RATE:
                raise ParameterError(
                    f'{what} = {mass!r} kg is too small for the springs and dampers on it: its '
                    f'motion would have a rate of {rate:.3g} 1/s, above the '
                    f'{MAX_MOTION_RATE:.0e} 1/s '
                    'an integration can follow; use a larger mass')

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'ModelParameters':
        """Build from a dict (e.g. a YAML file); unknown keys are an error that names them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ParameterError(
                f'unknown model parameter(s): {", ".join(unknown)}; '
                f'known: {", ".join(sorted(known))}')
        return cls(**values)

    def replace(self, **changes: Any) -> 'ModelParameters':
        """Return a validated copy with some values changed."""
        return self.from_mapping({**self.as_dict(), **changes})

    def scaled(self, **factors: float) -> 'ModelParameters':
        """Return a validated copy with some values multiplied by the factors given."""
        return self.replace(**{name: getattr(self, name) * factor
                               for name, factor in factors.items()})

    def as_dict(self) -> dict[str, Any]:
        """Return all parameters as a plain dict."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def to_array(self) -> NDArray[np.float64]:
        """Pack into the float64 array layout the compiled model reads (see INDEX)."""
        packed = np.empty(N_PARAMETERS)
        for i, name in enumerate(NUMERIC_NAMES):
            packed[i] = getattr(self, name)
        packed[I_ABSOLUTE_GRAVITY] = 1.0 if self.gravity_reference == 'absolute' else 0.0
        return packed

    @property
    def suspended_mass(self) -> float:
        """Mass carried by the suspension without the impact body, m + m_R [kg]."""
        return self.casing_mass + self.rotor_mass

    def fastest_rate(self) -> float:
        """Return the fastest rate of the motion [1/s]: what the integrator's steps must resolve.

        The largest of: the |eigenvalues| of the linearised casing / impact-body motion with a
        stop in contact (suspension, coupling and contact springs and dampers, the rotor's
        mass carried by the casing); the motor's speed response k_M / J_RT; the frequencies
        that force the motion, the baseplate's omega and the rotor's speed, which rises
        towards its no-load value M_Z / k_M (without bound if k_M = 0 and M_Z > 0). The
        integrator's cost per simulated second grows in proportion to it.
        """
        casing, body = self.suspended_mass, self.impact_mass
        link_stiffness = self.coupling_stiffness + self.contact_stiffness
        link_damping = self.coupling_damping + self.contact_damping
        stiffness = np.array([[self.suspension_stiffness + link_stiffness, -link_stiffness],
                              [-link_stiffness, link_stiffness]])
        damping = np.array([[self.suspension_damping + link_damping, -link_damping],
                            [-link_damping, link_damping]])
        with np.errstate(all='ignore'):  # a vanishing mass overflows: infinitely fast
            inverse_mass = np.diag([1.0 / casing, 1.0 / body])
            first_order = np.block([[np.zeros((2, 2)), np.eye(2)],
                                    [-inverse_mass @ stiffness, -inverse_mass @ damping]])
        if not np.all(np.isfinite(first_order)):
            return math.inf
        motion = float(np.max(np.abs(np.linalg.eigvals(first_order))))
        if self.motor_slope > 0.0:
            rotor_speed = self.motor_torque / self.motor_slope
        else:
            rotor_speed = math.inf if self.motor_torque > 0.0 else 0.0
        return max(motion, self.motor_slope / self.rotor_inertia, rotor_speed,
                   self.excitation_frequency)
