"""`analyze calibrate`: the fit recovers known parameters inside its intervals; bad records fail.

The records are short fast ramps (12 s, 30 -> 160 rad/s) through both resonances with the stops
wide open, written as the simulator node would publish them; a fit then costs about 2 s.
"""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rotor_impact_sim.core.config import load_model_parameters
from rotor_impact_sim.core.excitation import ExcitationProfile
from rotor_impact_sim.core.model import excitation_phase, piecewise_linear_profile
from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.core.simulation import TICK
from rotor_impact_sim.studies import calibration, calibration_study
from rotor_impact_sim.studies.cli import main
from rotor_impact_sim.studies.options import ROS_NODE_PARAMETERS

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
        assert result.verdict.explains and result.verdict.intervals_valid, result.verdict
        assert 0.8 < result.verdict.residual_ratio < 1.25  # the noise's own level, estimated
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
        assert parameter.status == calibration.NOT_VALID  # they would measure the integrator
    assert result.rms_residual < 1e-4 < result.initial_rms_residual
    assert result.verdict.explains and not result.verdict.intervals_valid
    assert 'noise-free' in result.verdict.text()


def test_a_parameter_the_record_does_not_see_is_reported_not_identifiable(ticks):
    # No impact happens: the contact stiffness plays no part, its interval is unbounded.
    result = calibration.calibrate(recording(ticks, NOISE, 1), BASE,
                                   ('coupling_stiffness', 'contact_stiffness'))
    seen, blind = result.parameters
    assert seen.identifiable and seen.contains(truth_of(seen.name))
    assert blind.status == calibration.NOT_IDENTIFIABLE and not blind.has_interval
    assert not blind.contains(blind.value)
    table = calibration.result_table(result)
    assert 'k_c (contact_stiffness)' in table and 'not identifiable' in table
    assert any('contact_stiffness is not identifiable' in note for note in result.notes)


# A record of a busy machine: many skipped ticks


def busy_machine(rows, seed=5):
    """Return which rows a recorder on a busy machine keeps: about 40 % lost, in gaps.

    Stretches of about three ticks between gaps of about two, and one gap in a hundred of
    20-45 ms (longer than the shortest half period of the ramp): a twin on a shared 2-core
    machine left such records.
    """
    generator = np.random.default_rng(seed)
    keep = np.ones(rows.shape[0], bool)
    k = 1 + int(generator.geometric(1 / 3))
    while k < rows.shape[0]:
        lost = (int(generator.geometric(1 / 2)) if generator.random() > 0.01
                else int(generator.integers(20, 46)))
        keep[k:k + lost] = False
        k += lost + int(generator.geometric(1 / 3))
    return keep


def test_a_record_that_lost_many_ticks_is_fitted_from_the_states_it_holds(ticks):
    keep = busy_machine(ticks)
    lost = 1 - np.count_nonzero(keep[1:]) / (keep.size - 1)
    assert 0.35 < lost < 0.5
    result = calibration.calibrate(recording(ticks[keep], NOISE, 4), BASE)
    assert result.verdict.explains and result.verdict.intervals_valid, result.verdict
    assert 0.8 < result.verdict.residual_ratio < 1.25  # the noise of the states held
    for parameter in result.parameters:
        assert parameter.contains(truth_of(parameter.name)), parameter
    assert any(note.startswith(f'{100 * lost:.1f} % of the states are missing')
               and 'never across one' in note for note in result.notes), result.notes


def test_the_excitation_is_read_between_the_gaps_and_holds_its_phase_across_them(ticks):
    record = recording(ticks)
    keep = busy_machine(ticks)[1:]
    noisy = calibration.with_sensor_noise(record, NOISE, 2)
    excitation = calibration.excitation_from_baseplate(record.t[keep], noisy.baseplate[keep])
    assert np.max(np.abs(excitation.displacement(record.t) - record.baseplate)) < 1e-5
    late = record.t > 2.0
    assert np.sqrt(np.mean((excitation.displacement(record.t) - record.baseplate)[late]
                           ** 2)) < NOISE


@settings(max_examples=20, deadline=None)
@given(rms=st.floats(1e-7, 1e-4), seed=st.integers(0, 2 ** 31))
def test_the_noise_of_a_record_with_gaps_is_read_between_them(rms, seed):
    t = np.arange(20000) / 1000.0
    keep = busy_machine(np.zeros((t.size, 1)), seed % 1000)
    signal = 1e-3 * np.sin(100.0 * t + 0.1 * t ** 2)
    noisy = signal + rms * np.random.default_rng(seed).standard_normal(t.size)
    assert calibration.noise_level(noisy[keep], t[keep]) == pytest.approx(rms, rel=0.15)


def test_a_bag_of_a_busy_machine_is_calibrated_and_the_file_says_what_was_missing(
        ticks, tmp_path, capsys):
    from recorded_bags import write_bag
    keep = busy_machine(ticks)
    keep[0] = False  # the node's first state is one tick after the start
    held = np.nonzero(keep)[0]
    starts = np.concatenate(([0], np.nonzero(np.diff(held) > 1)[0] + 1))
    stretches = [(ticks[run], ticks[run[0], TICK['t']])
                 for run in np.split(held, starts[1:])]
    bag = write_bag(tmp_path / 'busy', stretches)
    out = tmp_path / 'fitted.yaml'
    assert main(['calibrate', str(bag), '--out', str(out), '--add-sensor-noise', '1e-6',
                 '--upper-clearance', '0.05', '--lower-clearance', '0.05',
                 '--no-progress']) == 0, capsys.readouterr()
    comments = _comments(out.read_text())
    assert '% of the states are missing' in comments
    assert 'VERDICT: the model explains this recording' in comments


# The verdict


def _parts(values):
    return np.concatenate((values.real, values.imag))


@pytest.fixture(scope='module')
def synthetic():
    """Return (white residuals, their variance): complex normal, unequal variance per bin."""
    generator = np.random.default_rng(7)
    variance = np.linspace(0.5, 2.0, 1200) ** 2
    white = (generator.standard_normal(1200) + 1j * generator.standard_normal(1200))
    return white * np.sqrt(variance / 2), variance / 2


def test_white_residuals_at_the_noise_level_are_what_the_noise_leaves(synthetic):
    white, variance = synthetic
    ratio, expected = calibration.noise_ratio(_parts(white), np.tile(variance, 2), 0)
    assert ratio == pytest.approx(1.0, abs=0.05)
    assert expected == pytest.approx(math.sqrt(np.mean(variance) + 1e-10), rel=1e-12)
    assert calibration.whiteness_p_value(_parts(white), variance) > calibration.SIGNIFICANCE


def test_residuals_above_the_noise_fail_the_comparison_but_stay_white(synthetic):
    white, variance = synthetic
    ratio, _ = calibration.noise_ratio(_parts(3 * white), np.tile(variance, 2), 0)
    assert ratio == pytest.approx(3.0, abs=0.15) and ratio > calibration.LACK_OF_FIT_RATIO
    assert calibration.whiteness_p_value(_parts(3 * white), variance) > calibration.SIGNIFICANCE


def test_residuals_correlated_over_frequency_are_not_white(synthetic):
    white, variance = synthetic
    # A running mean over five bins: the same level, but neighbours move together.
    correlated = np.convolve(white / np.sqrt(variance), np.ones(5) / math.sqrt(5), 'same')
    correlated *= np.sqrt(variance)
    ratio, _ = calibration.noise_ratio(_parts(correlated), np.tile(variance, 2), 0)
    assert ratio < calibration.LACK_OF_FIT_RATIO
    assert calibration.whiteness_p_value(_parts(correlated), variance) < 1e-6


@settings(max_examples=20, deadline=None)
@given(rms=st.floats(1e-7, 1e-4), seed=st.integers(0, 2 ** 31))
def test_the_noise_of_a_record_is_read_off_its_samples(rms, seed):
    t = np.arange(20000) / 1000.0
    signal = 1e-3 * np.sin(100.0 * t + 0.1 * t ** 2)
    noisy = signal + rms * np.random.default_rng(seed).standard_normal(t.size)
    assert calibration.noise_level(noisy) == pytest.approx(rms, rel=0.1)


@pytest.fixture(scope='module')
def damped_ticks():
    """Return the calibration run of a machine with b_t = 10 N s/m (BASE: 0)."""
    return calibration_study.simulated_ticks(RUN.replace(coupling_damping=10.0), RAMP, SECONDS)


def test_a_record_with_coupling_damping_is_not_explained_and_the_fit_to_use_is_named(
        damped_ticks):
    result = calibration.calibrate(recording(damped_ticks, NOISE, 1), BASE)
    verdict = result.verdict
    assert not verdict.explains and not verdict.intervals_valid
    assert verdict.residual_ratio > 10 and verdict.whiteness_p < calibration.SIGNIFICANCE
    assert verdict.held_out_ratio > calibration.LACK_OF_FIT_RATIO
    assert all(p.status == calibration.NOT_VALID for p in result.parameters)
    damping = {test.name: test for test in verdict.structure}['coupling_damping']
    assert damping.significant and damping.value == pytest.approx(10.0, rel=0.02)
    wider = ','.join(calibration.DEFAULT_FITTED + ('coupling_damping',))
    assert f'--fit {wider} --coupling-damping' in verdict.text()
    assert 'does NOT explain' in verdict.text()
    # What it names explains the record, with every truth inside its interval.
    refit = calibration.calibrate(recording(damped_ticks, NOISE, 1),
                                  BASE.replace(coupling_damping=damping.value), wider.split(','))
    assert refit.verdict.explains and refit.verdict.intervals_valid, refit.verdict
    truth = RUN.replace(coupling_damping=10.0)
    assert all(p.contains(getattr(truth, p.name)) for p in refit.parameters)


def test_a_record_without_coupling_damping_finds_no_better_structure(ticks):
    result = calibration.calibrate(recording(ticks, NOISE, 2), BASE)
    tests = {test.name: test for test in result.verdict.structure}
    assert sorted(tests) == sorted(calibration.STRUCTURE_CANDIDATES)
    assert not any(test.significant for test in tests.values())
    # No impacts: the contact's parameters do not act on the record at all.
    assert not tests['contact_stiffness'].seen and not tests['contact_damping'].seen
    assert tests['coupling_damping'].seen


@pytest.fixture(scope='module')
def overdamped():
    """Return the fit of a machine with b 5.2 times BASE's, beyond the search bound."""
    rows = calibration_study.simulated_ticks(RUN.replace(suspension_damping=7800.0), RAMP,
                                             SECONDS)
    return calibration.calibrate(recording(rows, NOISE, 3), BASE)


def test_a_parameter_at_the_bound_gets_no_interval_and_the_model_is_not_trusted(overdamped):
    damping = overdamped.by_name()['suspension_damping']
    assert damping.status == calibration.AT_BOUND and not damping.has_interval
    assert damping.value == pytest.approx(4 * BASE.suspension_damping)
    assert not overdamped.verdict.explains
    assert 'suspension_damping stopped at the search bound' in overdamped.verdict.text()
    assert '--suspension-damping VALUE' in overdamped.verdict.text()
    assert overdamped.verdict.structure == ()  # tested only from a fit that reached its optimum
    assert not any(p.has_interval for p in overdamped.parameters)
    assert 'at the bound' in calibration.result_table(overdamped)


def _comments(text):
    lines = text.split('\n')
    head = [line[2:] for line in lines[:lines.index('/**:')]]
    return ' '.join(head)


def test_the_verdict_and_each_note_reach_the_written_file(overdamped):
    extra = ['added white noise of 1e-06 m rms to the positions (seed 3)']
    text = calibration.parameters_file_text(BASE.as_dict(), overdamped, 'the-bag',
                                            'base.yaml', extra)
    comments = _comments(text)
    assert overdamped.notes
    for note in extra + overdamped.notes:
        assert f'note: {note}' in comments, note
    assert overdamped.verdict.text() in comments
    assert 'suspension_damping: 6000.0  # b [N s/m], fitted: at the bound' in text
    assert 'fitted: no valid interval' in text
    assert all(len(line) <= 100 for line in text.split('\n') if line.startswith('#'))
    assert load_yaml(text)['/**']['ros__parameters']['suspension_damping'] == 6000.0


def load_yaml(text):
    import yaml
    return yaml.safe_load(text)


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
    from rotor_impact_sim.interface.simulator_parameters import ALL_PARAMETER_NAMES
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
    assert 'VERDICT: the model explains this recording' in printed
    assert '# VERDICT: the model explains this recording' in out.read_text()
    # Without noise the residuals are the integrator's error, and the output says so.
    assert main(['calibrate', str(tmp_path / 'bag'), '--out', str(out), '--no-progress']) == 0
    assert 'the record looks noise-free' in capsys.readouterr().out
    assert 'fitted: no valid interval' in out.read_text()


@pytest.mark.ros
def test_a_record_the_model_does_not_explain_is_exit_code_3_with_the_file_saying_so(
        damped_ticks, tmp_path, capsys):
    out = tmp_path / 'fitted.yaml'
    bag = _bag(tmp_path, damped_ticks)
    figure = tmp_path / 'residuals.png'
    assert main(['calibrate', str(bag), '--out', str(out), '--sensor-noise', '1e-6',
                 '--add-sensor-noise', '1e-6', '--no-progress', '--figure', str(figure)]) == 3
    assert figure.read_bytes().startswith(b'\x89PNG')
    printed = capsys.readouterr().out
    assert 'VERDICT: the model does NOT explain this recording' in printed
    assert 'stated, with the added' in printed
    written = _comments(out.read_text())
    assert 'VERDICT: the model does NOT explain this recording' in written
    assert '--coupling-damping' in written and 'note: added white noise' in written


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
    assert main(['calibrate', str(tmp_path), '--fit', 'impact_mass,coupling_damping']) == 2
    assert ('--fit coupling_damping: it is 0 in the base parameters; the fit works on a log '
            'scale and needs a positive start (--coupling-damping VALUE)'
            in capsys.readouterr().err)
    for option, value, words in (('--add-sensor-noise', '-1e-6', 'a length >= 0 m'),
                                 ('--add-sensor-noise', 'nan', 'a length >= 0 m'),
                                 ('--sensor-noise', '-1e-6', 'a length >= 0 m'),
                                 ('--sensor-noise', 'inf', 'a length >= 0 m'),
                                 ('--seed', '-1', 'seed of the sensor noise must be >= 0')):
        assert main(['calibrate', str(tmp_path), f'{option}={value}']) == 2
        assert words in capsys.readouterr().err


@pytest.mark.parametrize('argv', [['--help'], ['calibrate', '--help']])
def test_the_help_names_the_command_and_its_options(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 0
    assert 'calibrate' in capsys.readouterr().out


def test_a_measured_stiffness_can_fix_the_scale_in_place_of_the_masses():
    # The casing is 4 % heavier than BASE says: fitted with m + m_R as the anchor, every
    # value comes out 2.8 % low inside intervals that exclude the truth, and only the scale
    # note says why; with k_1 measured, m is fitted in its place and recovered.
    truth = RUN.replace(casing_mass=104.0)
    record = recording(calibration_study.simulated_ticks(truth, RAMP, SECONDS), NOISE, 4)
    anchored = calibration.calibrate(record, BASE, ('suspension_stiffness',
                                                    'suspension_damping',
                                                    'coupling_stiffness', 'impact_mass'))
    assert anchored.verdict.explains
    ratio = BASE.suspended_mass / truth.suspended_mass
    for p in anchored.parameters:
        assert p.value / getattr(truth, p.name) == pytest.approx(ratio, rel=1e-3)
    # Those intervals exclude the truth: the verdict says on what they rest, and by how much
    # the values move with it (m / (m + m_R) per relative error of m), in the file too.
    conditional = {known.name: known for known in anchored.verdict.conditional}
    assert set(conditional) == {'casing_mass', 'rotor_mass'}
    assert 'CONDITIONAL on m = 100 kg, m_R = 40 kg' in anchored.verdict.text()
    for name, share in (('casing_mass', 100 / 140), ('rotor_mass', 40 / 140)):
        assert conditional[name].moves == pytest.approx([share] * 4, rel=1e-3)
        assert conditional[name].shown > 0.04  # a 4 % error in m leaves residuals at the noise
    text = calibration.parameters_file_text(BASE.as_dict(), anchored, 'bag', 'base.yaml')
    assert anchored.verdict.text() in _comments(text)
    assert conditional['casing_mass'].note() in _comments(text)
    names = ('casing_mass', 'suspension_damping', 'coupling_stiffness', 'impact_mass')
    measured = calibration.calibrate(record, BASE, names)
    assert measured.verdict.explains and measured.verdict.intervals_valid
    assert all(p.contains(getattr(truth, p.name)) for p in measured.parameters)
    # Now the values rest on k_1, and on m_R, which the fitted m takes up (M = m + m_R).
    assert {known.name for known in measured.verdict.conditional} >= {'suspension_stiffness',
                                                                      'rotor_mass'}


@pytest.mark.parametrize('status', [calibration.AT_BOUND, calibration.NOT_IDENTIFIABLE,
                                    calibration.NOT_VALID])
def test_a_study_row_without_an_interval_says_why_instead(status):
    parameter = calibration.FittedParameter('suspension_damping', 6000.0, math.nan, math.nan,
                                            0.4, status)
    row = calibration_study.recovery_row('b x2', 'offline', parameter, 3000.0)
    cells = [cell.strip() for cell in row.strip('|').split('|')]
    assert cells == ['b x2', 'offline', 'b [N s/m]', '3000', '6000', status, '', '']


def test_a_study_row_with_an_interval_says_whether_it_holds_the_truth():
    parameter = calibration.FittedParameter('coupling_stiffness', 80010.0, 79990.0, 80030.0,
                                            1e-4)
    inside = calibration_study.recovery_row('nominal', 'twin', parameter, 80000.0)
    assert inside.endswith(f'| [79990, 80030] | yes | {math.log(80010 / 80000) / 1e-4:+.2f} |')
    outside = calibration_study.recovery_row('nominal', 'twin', parameter, 80040.0)
    assert '| [79990, 80030] | **no** |' in outside
