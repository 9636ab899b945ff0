"""`analyze calibrate`: the fit recovers known parameters inside its intervals; bad records fail.

The records are short fast ramps (12 s, 30 -> 160 rad/s) through both resonances with the stops
wide open, written as the simulator node would publish them; a fit then costs about 2 s.
"""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rotor_impact_sim.analysis import calibration, calibration_study
from rotor_impact_sim.analysis.cli import main, ROS_NODE_PARAMETERS
from rotor_impact_sim.core.config import load_model_parameters
from rotor_impact_sim.core.excitation import ExcitationProfile
from rotor_impact_sim.core.model import excitation_phase, piecewise_linear_profile
from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.core.simulation import TICK

SECONDS = 12.0
RAMP = ExcitationProfile('ramp', 100.0, (0.0, SECONDS), (30.0, 160.0))
BASE = ModelParameters()
TRUTH = BASE.replace(coupling_stiffness=9.2e4)  # k_t +15 %
NOISE = 1e-6  # m rms
RUN, _ = calibration_study.calibration_run()  # config/calibration_run.yaml: A, the stops


@pytest.fixture(scope='module')
def ticks():
    """Return the simulator's ticks of the changed plant's calibration run."""
    return calibration_study.simulated_ticks(
        RUN.replace(coupling_stiffness=TRUTH.coupling_stiffness), RAMP, SECONDS)


def recording(rows, noise=0.0, seed=0):
    record = calibration.Recording(rows[1:, TICK['t']], rows[1:, TICK['casing_position']],
                                   rows[1:, TICK['baseplate_position']], 0.05, 0.05)
    return calibration.with_sensor_noise(record, noise, seed) if noise else record


def truth_of(name):
    return getattr(TRUTH, name)


# The excitation and the spectrum


def test_the_excitation_is_read_off_the_baseplate(ticks):
    record = recording(ticks)
    excitation = calibration.excitation_from_baseplate(record.t, record.baseplate)
    assert excitation.amplitude == pytest.approx(0.5e-3, rel=1e-6)
    assert excitation.rise_rate == pytest.approx(1.0, rel=1e-4)
    expected = np.interp(excitation.knot_times, [0.0, SECONDS], [30.0, 160.0])
    assert np.max(np.abs(excitation.knot_omegas - expected)) < 1e-3
    assert np.max(np.abs(excitation.displacement(record.t) - record.baseplate)) < 1e-8
    # The same through skipped ticks (gaps of up to 80 ms) and sensor noise.
    keep = np.random.default_rng(3).random(record.t.size) > 0.1
    keep[2000:2080] = False
    noisy = calibration.with_sensor_noise(record, NOISE, 1)
    gapped = calibration.excitation_from_baseplate(record.t[keep], noisy.baseplate[keep])
    assert np.max(np.abs(gapped.displacement(record.t) - record.baseplate)) < 2e-6


@settings(max_examples=30, deadline=None)
@given(steps=st.lists(st.floats(0.1, 5.0), min_size=1, max_size=6),
       omegas=st.lists(st.floats(0.0, 300.0), min_size=7, max_size=7),
       start=st.floats(-3.0, 3.0), fractions=st.lists(st.floats(0.0, 1.0), min_size=1))
def test_the_phase_of_a_piecewise_linear_omega_is_the_models(steps, omegas, start, fractions):
    knots = np.concatenate(([0.0], np.cumsum(steps)))
    omegas = np.array(omegas[:knots.size])
    times = np.array(fractions) * knots[-1]
    excitation = calibration.Excitation(1.0, 1.0, knots, omegas, start, 0.0)
    profile = piecewise_linear_profile(knots, omegas, 0.0, start)
    expected = [excitation_phase(t, *profile)[0] for t in times]
    assert np.allclose(excitation.phase(times), expected, rtol=1e-12, atol=1e-9)


# The fit


def test_a_changed_plant_is_recovered_within_intervals_that_hold_the_truth(ticks):
    for seed in (1, 2):
        result = calibration.calibrate(recording(ticks, NOISE, seed), BASE)
        for parameter in result.parameters:
            true = truth_of(parameter.name)
            assert parameter.identifiable
            assert parameter.contains(true), (seed, parameter, true)
            assert parameter.value == pytest.approx(true, rel=1e-3)
            assert parameter.high / parameter.low < 1.01  # 1 um of noise: intervals < 1 %
        assert result.impacts == 0


def test_an_exact_record_gives_the_parameters_to_the_integrators_accuracy(ticks):
    result = calibration.calibrate(recording(ticks), BASE)
    for parameter in result.parameters:
        assert parameter.value == pytest.approx(truth_of(parameter.name), rel=1e-5)
    assert result.rms_residual < 1e-4 < result.initial_rms_residual


def test_a_parameter_the_record_does_not_see_is_reported_not_identifiable(ticks):
    # No impact happens: the contact stiffness plays no part, its interval is unbounded.
    result = calibration.calibrate(recording(ticks, NOISE, 1), BASE,
                                   ('coupling_stiffness', 'contact_stiffness'))
    seen, blind = result.parameters
    assert seen.identifiable and seen.contains(truth_of(seen.name))
    assert not blind.identifiable and (blind.low, blind.high) == (0.0, math.inf)
    assert 'k_c (contact_stiffness)' in calibration.result_table(result)
    assert 'not identifiable' in calibration.result_table(result)


@pytest.mark.parametrize('names, words', [
    (['stiffness'], 'not a model parameter'),
    (['excitation_amplitude'], 'measured'),
    (['impact_mass', 'impact_mass'], 'twice'),
    ([], 'no parameters'),
])
def test_parameters_to_fit_are_checked(names, words):
    with pytest.raises(calibration.CalibrationError, match=words):
        calibration.check_fitted_names(names)


# Records that cannot be calibrated against


def _broken(rows, kind):
    record = recording(rows)
    t, casing, base = record.t.copy(), record.casing.copy(), record.baseplate.copy()
    if kind == 'non-finite':
        casing[5000] = math.nan
    elif kind == 'short':
        t, casing, base = t[:3000], casing[:3000], base[:3000]
    elif kind == 'late':
        t, casing, base = t[2000:], casing[2000:], base[2000:]
    elif kind == 'still':
        base[:] = 0.0
    return calibration.Recording(t, casing, base, 0.05, 0.05)


@pytest.mark.parametrize('kind, words', [
    ('non-finite', '1 non-finite values of the casing position, the first at t = 5.001 s'),
    ('short', 'only 3.00 s'),
    ('late', 'begins at t = 2.00 s'),
    ('still', 'does not move'),
])
def test_a_record_that_cannot_be_calibrated_is_refused_naming_why(ticks, kind, words):
    with pytest.raises(calibration.CalibrationError, match=words):
        calibration.calibrate(_broken(ticks, kind), BASE)


def test_a_constant_omega_is_refused_as_a_band_too_narrow():
    rows = calibration_study.simulated_ticks(RUN, ExcitationProfile('constant', 100.0), 6.0)
    with pytest.raises(calibration.CalibrationError, match='a band too narrow'):
        calibration.calibrate(recording(rows), BASE)


# The command line (bags written with rclpy's serialisation for clearance/state)


def _bag(tmp_path, rows, name='bag', joints=None, clearances=None):
    seconds = rows[-1, TICK['t']]
    if clearances is None:
        clearances = [(float(t), 0.05, 0.05) for t in np.arange(0.0, seconds + 1e-9, 1.0)]
    return calibration_study.write_states_bag(tmp_path / name, rows, clearances, joints)


@pytest.mark.ros
def test_an_offline_bag_reads_as_a_recorded_one_with_independent_readers(ticks, tmp_path):
    from test_bag_support import read_with_rosbags
    rows = ticks[:2001]  # 2 s
    messages = read_with_rosbags(_bag(tmp_path, rows))
    assert sorted(messages) == ['/baseplate/state', '/casing/state', '/clearance/state',
                                '/impact_body/state', '/rotor/state']
    casing = messages['/casing/state']
    assert len(casing) == 2000 and casing[0][2].name == ['casing']
    assert casing[0][2].header.stamp.nanosec == 1_000_000  # the first tick after the start
    assert casing[-1][2].position[0] == rows[-1, TICK['casing_position']]
    assert list(messages['/clearance/state'][0][2].data) == [0.05, 0.05]


@pytest.mark.ros
def test_the_command_prints_the_table_and_writes_a_file_the_simulator_takes(ticks, tmp_path,
                                                                            capsys):
    from rotor_impact_sim.simulator_parameters import ALL_PARAMETER_NAMES
    out = tmp_path / 'fitted.yaml'
    assert main(['calibrate', str(_bag(tmp_path, ticks)), '--out', str(out),
                 '--add-sensor-noise', '1e-6', '--seed', '1', '--no-progress']) == 0
    printed = capsys.readouterr().out
    for words in ('k_1 (suspension_stiffness)', 'm_t (impact_mass)', '95 % interval', 'N s/m',
                  'clearances 50, 50 mm'):
        assert words in printed, printed
    fitted = load_model_parameters(out, node='simulator',
                                   accepted_names=ALL_PARAMETER_NAMES + ROS_NODE_PARAMETERS)
    for name in calibration.DEFAULT_FITTED:
        assert getattr(fitted, name) == pytest.approx(truth_of(name), rel=1e-3)
    assert fitted.replace(**{n: getattr(BASE, n) for n in calibration.DEFAULT_FITTED}) == BASE
    assert 'fitted: [' in out.read_text()
    # Without noise the residuals are the integrator's error, and the output says so.
    assert main(['calibrate', str(tmp_path / 'bag'), '--out', str(out), '--no-progress']) == 0
    assert 'the record looks noise-free' in capsys.readouterr().out


@pytest.mark.ros
@pytest.mark.parametrize('kind, words', [
    ('no baseplate', 'has no /baseplate/state'),
    ('short', 'only 3.00 s of casing and baseplate states'),
    ('non-finite', 'non-finite values of the casing position'),
    ('clearances changed', 'the clearances changed during the run'),
])
def test_a_bad_bag_is_one_line_naming_the_problem_and_exit_code_2(ticks, tmp_path, capsys,
                                                                  kind, words):
    rows = ticks[:3001] if kind == 'short' else ticks.copy()
    joints = clearances = None
    if kind == 'no baseplate':
        joints = ('casing', 'impact_body', 'rotor')
    elif kind == 'non-finite':
        rows[4000, TICK['casing_position']] = math.nan
    elif kind == 'clearances changed':
        clearances = [(0.0, 0.05, 0.05), (4.0, 0.004, 0.004)]
    bag = _bag(tmp_path, rows, joints=joints, clearances=clearances)
    out = tmp_path / 'fitted.yaml'
    assert main(['calibrate', str(bag), '--out', str(out), '--no-progress']) == 2
    err = capsys.readouterr().err
    assert err.startswith('analyze calibrate: error: ') and words in err, err
    assert 'Traceback' not in err and err.count('\n') == 1
    assert not out.exists()


def test_a_missing_bag_or_a_bad_option_is_exit_code_2(tmp_path, capsys):
    assert main(['calibrate', str(tmp_path / 'nothing')]) == 2
    assert 'no bag at' in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main(['calibrate', str(tmp_path), '--fit', 'k1'])
    assert stop.value.code == 2
    assert "--fit: 'k1' is not a model parameter" in capsys.readouterr().err
    for option, value, words in (('--add-sensor-noise', '-1e-6', 'a length >= 0 m'),
                                 ('--add-sensor-noise', 'nan', 'a length >= 0 m'),
                                 ('--seed', '-1', 'seed of the sensor noise must be >= 0')):
        assert main(['calibrate', str(tmp_path), f'{option}={value}']) == 2
        assert words in capsys.readouterr().err


@pytest.mark.parametrize('argv', [['--help'], ['calibrate', '--help']])
def test_the_help_names_the_command_and_its_options(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 0
    assert 'calibrate' in capsys.readouterr().out
