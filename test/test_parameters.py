"""The parameter object: MODEL.md's defaults, and errors that name the bad value."""

import math
import re

import numpy as np
import pytest

from rotor_impact_sim.core import ModelParameters, PARAMETER_SPECS, ParameterError
from rotor_impact_sim.core.parameters import I_ABSOLUTE_GRAVITY, INDEX, MAX_MOTION_RATE


def test_defaults_are_model_md_table_1_with_corrected_k1():
    p = ModelParameters()
    assert p.casing_mass == 100.0 and p.rotor_mass == 40.0 and p.impact_mass == 25.0
    assert p.suspension_stiffness == 1.5e6  # Table 1's 1.5e5 is the typo MODEL.md corrects
    assert p.rotor_inertia == 5.0 and p.suspension_damping == 1.5e3
    assert p.coupling_stiffness == 8e4 and p.coupling_damping == 0.0
    assert p.eccentricity == 2e-3 and p.motor_torque == 100.0 and p.motor_slope == 8.0
    assert p.excitation_rise_rate == 1.0 and p.excitation_frequency == 100.0
    assert p.excitation_amplitude == 1e-3
    assert p.contact_stiffness == 4e7 and p.contact_damping == 3e3
    assert p.upper_clearance == p.lower_clearance == 6e-3
    assert p.gravity_reference == 'equilibrium'
    # The corrected k_1 puts the primary resonance of the 140 kg suspended mass at 103.5 rad/s.
    assert math.sqrt(p.suspension_stiffness / p.suspended_mass) == pytest.approx(103.5, abs=0.1)


@pytest.mark.parametrize('name, value, fragment', [
    ('impact_mass', -1.0, 'impact_mass (m_t) must be > 0'),
    ('casing_mass', 0.0, 'casing_mass (m) must be > 0'),
    ('suspension_stiffness', float('nan'), 'suspension_stiffness (k_1) must be finite'),
    ('contact_stiffness', float('inf'), 'contact_stiffness (k_c) must be finite'),
    ('upper_clearance', -1e-3, 'upper_clearance (c_1) must be > 0'),
    ('lower_clearance', 0.0, 'lower_clearance (c_2) must be > 0'),
    ('coupling_damping', -5.0, 'coupling_damping (b_t) must be >= 0'),
    ('excitation_amplitude', 2.0, 'excitation_amplitude (A) must be <= 1'),
    ('rotor_inertia', 'heavy', 'rotor_inertia (J_RT) must be a number'),
    ('eccentricity', True, 'eccentricity (e_T) must be a number'),
])
def test_invalid_value_names_parameter_and_value(name, value, fragment):
    with pytest.raises(ParameterError) as info:
        ModelParameters().replace(**{name: value})
    assert fragment in str(info.value)
    assert repr(value) in str(info.value)


def test_unknown_parameter_and_bad_gravity_reference_are_named():
    with pytest.raises(ParameterError, match='unknown model parameter.*impact_mas'):
        ModelParameters.from_mapping({'impact_mas': 3.0})
    with pytest.raises(ParameterError, match="gravity_reference.*'sideways'"):
        ModelParameters(gravity_reference='sideways')


def test_array_layout_matches_names_and_gravity_flag():
    p = ModelParameters(impact_mass=8.0, upper_clearance=0.018, gravity_reference='absolute')
    packed = p.to_array()
    assert packed[INDEX['impact_mass']] == 8.0
    assert packed[INDEX['upper_clearance']] == 0.018
    assert packed[I_ABSOLUTE_GRAVITY] == 1.0
    assert ModelParameters().to_array()[I_ABSOLUTE_GRAVITY] == 0.0
    assert packed.dtype == np.float64


def test_every_parameter_has_symbol_unit_and_description():
    for name, spec in PARAMETER_SPECS.items():
        assert spec.symbol and spec.unit and len(spec.description) > 10, name
    assert '1.5e5' in PARAMETER_SPECS['suspension_stiffness'].description


def test_fastest_rate_of_one_dominant_spring_is_its_natural_frequency():
    # Contact and coupling springs 1e6 times stiffer than the rest and a light impact body:
    # the fastest motion is the body on both springs against the heavy casing,
    # sqrt((k_t + k_c) (1/m_t + 1/(m + m_R))), and no damping shifts it visibly.
    params = ModelParameters(impact_mass=0.01, coupling_stiffness=1e9, contact_stiffness=3e9,
                             contact_damping=0.0, suspension_damping=0.0)
    expected = math.sqrt(4e9 * (1 / 0.01 + 1 / params.suspended_mass))
    assert params.fastest_rate() == pytest.approx(expected, rel=1e-3)


def test_fastest_rate_grows_with_stiffness_and_damping():
    base = ModelParameters()
    assert 1e3 < base.fastest_rate() < 2e3  # the paper's machine: contact at about 1.4e3 1/s
    stiffer = base.replace(contact_stiffness=4e9)  # 100 times: 10 times as fast
    assert stiffer.fastest_rate() == pytest.approx(10 * base.fastest_rate(), rel=0.01)
    overdamped = base.replace(contact_damping=1e9)
    assert overdamped.fastest_rate() == pytest.approx(1e9 * (1 / 25 + 1 / 140), rel=1e-3)


@pytest.mark.parametrize('changes, named', [
    ({'impact_mass': 1e-300}, 'impact_mass (m_t) = 1e-300 kg is too small'),
    ({'impact_mass': 1e-9}, 'impact_mass (m_t) = 1e-09 kg is too small'),
    ({'casing_mass': 1e-300, 'rotor_mass': 1e-300}, 'casing_mass + rotor_mass (m + m_R)'),
    ({'contact_damping': 1e9, 'impact_mass': 1.0}, 'impact_mass (m_t) = 1.0 kg is too small')])
def test_a_mass_too_small_for_its_springs_and_dampers_is_refused_by_name(changes, named):
    with pytest.raises(ParameterError, match=re.escape(named)) as refused:
        ModelParameters(**changes)
    assert f'above the {MAX_MOTION_RATE:.0e} 1/s an integration can follow' in str(refused.value)


def test_fastest_rate_counts_the_forcing_frequencies():
    base = ModelParameters()
    assert base.replace(excitation_frequency=5e4).fastest_rate() == 5e4
    light_rotor = base.replace(motor_slope=1e-6, rotor_inertia=1e-6)  # no-load 1e8 rad/s
    assert light_rotor.fastest_rate() == pytest.approx(100.0 / 1e-6)
    assert base.replace(motor_slope=0.0).fastest_rate() == math.inf
    assert base.replace(motor_slope=0.0, motor_torque=0.0).fastest_rate() < 2e3


def test_scaled_multiplies_the_values_named_and_validates_the_result():
    base = ModelParameters()
    scaled = base.scaled(impact_mass=0.85, suspension_stiffness=1.1)
    assert scaled.impact_mass == base.impact_mass * 0.85
    assert scaled.suspension_stiffness == base.suspension_stiffness * 1.1
    assert scaled.replace(impact_mass=base.impact_mass,
                          suspension_stiffness=base.suspension_stiffness) == base
    with pytest.raises(ParameterError, match='impact_mass'):
        base.scaled(impact_mass=1e9)
