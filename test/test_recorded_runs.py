"""Recordings of several runs and recordings with gaps: read one run, never across a gap.

The bags are written offline from the simulator's ticks (recorded_bags), so each test knows
the truth: what one run alone gives.
"""

import json
import math

import numpy as np
import pytest
from recorded_bags import ticks, write_bag
from rotor_impact_sim.bag import read_joint_states
from rotor_impact_sim.bag.joint_states import JointSeries
from rotor_impact_sim.core import ModelParameters
from rotor_impact_sim.studies import calibration, motion, recorded_runs
from rotor_impact_sim.studies.cli import main


def _series(t, received):
    t = np.asarray(t, float)
    return JointSeries('/x', 'x', t, np.asarray(np.asarray(received) * 1e9, np.int64), t, t, t)


def test_a_reset_splits_the_stamps_into_two_runs_that_never_mix():
    first = np.arange(1, 11_001) * 1e-3  # 0.001 ... 11 s, then a reset: 0.001 ... 3 s
    second = np.arange(1, 3_001) * 1e-3
    t = np.concatenate([first, second])
    received = np.concatenate([first, 11.0 + second])
    runs = recorded_runs.split_runs({'a': _series(t, received), 'b': _series(t, received)})
    assert [run.t.size for run in runs] == [11_000, 3_000]
    np.testing.assert_array_equal(runs[1].t, second)
    run, note = recorded_runs.choose_run(runs)
    assert run.number == 1 and 'holds 2 runs' in note and 'the longest' in note
    assert recorded_runs.choose_run(runs, 2)[0].number == 2
    with pytest.raises(recorded_runs.RecordingError, match='--run 3: the recording holds 2'):
        recorded_runs.choose_run(runs, 3)


def test_two_interleaved_publishers_are_two_runs():
    a = np.arange(5_000, 7_000) * 1e-3  # a publisher 5 s into its run
    b = np.arange(1, 2_001) * 1e-3  # one just started
    t = np.ravel(np.column_stack([a, b]))
    received = np.ravel(np.column_stack([b, b + 2e-4]))
    runs = recorded_runs.split_runs({'a': _series(t, received)})
    assert sorted(run.t[0] for run in runs) == [0.001, 5.0]
    assert all(run.t.size == 2_000 for run in runs)


def test_stamps_that_are_not_a_clock_are_refused():
    t = np.zeros(50)
    with pytest.raises(recorded_runs.RecordingError, match='stamps go back more than'):
        recorded_runs.split_runs({'a': _series(t, np.arange(50) * 1e-3)})


@pytest.fixture(scope='module')
def steady():
    return ticks(100.0, 0.006, 6.0)


def test_analyze_bag_reads_one_run_of_a_reset_recording_as_that_run_alone(steady, tmp_path,
                                                                          capsys):
    alone = motion.recorded_motion(read_joint_states(write_bag(tmp_path / 'alone',
                                                               [(steady[1:], 0.0)])))
    # Run 1 to 6 s, then a reset at 6 s and 2.5 s of the same run again.
    bag = write_bag(tmp_path / 'reset', [(steady[1:], 0.0), (steady[1:2501], 6.0)])
    mixed = motion.recorded_motion(read_joint_states(bag))
    assert mixed['run'] == 1 and mixed['runs'] == 2 and 'holds 2 runs' in mixed['run_note']
    assert mixed['states'] == alone['states'] == 6000
    assert mixed['omega'] == alone['omega'] == pytest.approx(100.0, rel=1e-4)
    np.testing.assert_array_equal(mixed['casing_p2p'], alone['casing_p2p'])
    assert main(['bag', str(bag), '--run', '2', '--out', str(tmp_path / 'o'),
                 '--no-progress']) == 0
    summary = json.loads((tmp_path / 'o' / 'summary.json').read_text())
    assert summary['run'] == 2 and summary['states'] == 2500
    printed = capsys.readouterr().out
    assert 'read run 2 only (as --run asks)' in printed and '{' not in printed
    assert main(['bag', str(bag), '--run', '3', '--out', str(tmp_path / 'o')]) == 2
    assert '--run 3: the recording holds 2 runs' in capsys.readouterr().err


def test_calibration_reads_one_run_of_a_reset_recording(steady, tmp_path):
    bag = write_bag(tmp_path / 'reset', [(steady[1:], 0.0), (steady[1:2501], 6.0)])
    recording, notes = calibration.read_recording(bag, clearances=(0.006, 0.006))
    assert recording.t.size == 6000 and np.all(np.diff(recording.t) > 0)
    np.testing.assert_allclose(recording.t, steady[1:, 0], rtol=0, atol=1e-9)
    assert any('holds 2 runs' in note for note in notes)
    with pytest.raises(calibration.CalibrationError, match='only 2.50 s'):  # run 2 alone
        calibration.read_recording(bag, clearances=(0.006, 0.006), run=2)


def test_two_spans_of_one_steady_motion_get_one_verdict(tmp_path):
    # The motion passes near zero where the old section was taken (omega 185, c = 1 mm):
    # ends a fraction of a period apart moved its points, and its verdict with them.
    rows = ticks(185.0, 0.001, 8.0)
    period = 2 * math.pi / 185.0
    verdicts = set()
    for fraction in (0.0, 0.125, 0.375, 0.625):
        end = round((8.0 - fraction * period) * 1000)
        bag = write_bag(tmp_path / f'span{fraction}', [(rows[1:end + 1], 0.0)])
        verdicts.add(motion.recorded_motion(read_joint_states(bag))['verdict'])
    assert verdicts == {'1T periodic'}


def test_a_recording_with_gaps_reports_them_and_reads_nothing_across_them(
        steady, tmp_path, capsys):
    whole = motion.recorded_motion(read_joint_states(write_bag(tmp_path / 'whole',
                                                               [(steady[1:], 0.0)])))
    kept = np.ones(steady.shape[0] - 1, bool)
    kept[1500:1530] = False  # 30 ms lost at 1.5 s: a long gap
    kept[4400:4550] = False  # 150 ms at 4.4 s, in the last 2 s: the section's span
    kept[5000:6000:7] = False  # single ticks lost: short gaps
    bag = write_bag(tmp_path / 'gaps', [(steady[1:][kept], 0.0)])
    result = motion.recorded_motion(read_joint_states(bag))
    assert result['missing_states'] == np.count_nonzero(~kept)
    assert result['omega'] == pytest.approx(whole['omega'], rel=1e-4)
    assert result['verdict'] == whole['verdict'] == '1T periodic'
    # No p2p window over a long gap; the others are those of the whole record.
    ends = result['window_end']
    over = ((ends > 1.5) & (ends - 1.0 < 1.531)) | ((ends > 4.4) & (ends - 1.0 < 4.551))
    assert np.all(np.isnan(result['casing_p2p'][over]))
    read = np.isfinite(result['casing_p2p'])
    np.testing.assert_allclose(result['casing_p2p'][read & (ends < 4.4)],
                               whole['casing_p2p'][read & (ends < 4.4)])
    # The periods whose phase 0 fell in the 150-ms gap have no section point.
    assert np.count_nonzero(np.isnan(result['section'])) >= 2
    assert result['spectrum_span'] < 2.0
    assert main(['bag', str(bag), '--out', str(tmp_path / 'o'), '--no-progress']) == 0
    summary = json.loads((tmp_path / 'o' / 'summary.json').read_text())
    assert summary['missing_states'] == np.count_nonzero(~kept)
    assert summary['gaps'].startswith(f'{result["gap_start"].size} gaps')
    assert 'missing_share: 0.0' in capsys.readouterr().out


def test_a_namespaced_bag_read_without_namespace_names_it(steady, tmp_path, capsys):
    bag = write_bag(tmp_path / 'ns', [(steady[1:3000], 0.0)], namespace='machine1')
    assert main(['bag', str(bag), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert '--namespace machine1' in err and err.count('\n') == 1, err


def test_a_motion_whose_section_passes_near_zero_is_judged_against_the_motions_range():
    # The paper's Fig. 18 case: a clean ellipse whose section lies near Y - Y_t = 0, where a
    # tolerance of 1 % of the section's own values called it quasi-periodic.
    base = ModelParameters().replace(excitation_frequency=185.0,
                                     upper_clearance=0.001, lower_clearance=0.001)
    result = motion.motion_character(base, t_end=10.0, transient=5.0)
    assert result['verdict'] == '1T periodic'
    assert result['section_spread'] <= result['section_tolerance']
    assert result['section_tolerance'] == pytest.approx(0.01 * result['motion_range'])


def test_analyze_prints_a_short_summary_and_writes_the_whole_file(tmp_path, capsys):
    out = tmp_path / 'map'
    assert main(['map', '--omega', '100', '--clearances', '0.004', '--masses', '8,9',
                 '--out', str(out), '--no-progress']) == 0
    printed = capsys.readouterr().out
    whole = json.loads((out / 'summary.json').read_text())
    assert printed.count('\n') == len(whole) and '{' not in printed, printed
    assert 'convergence: limit 0.005' in printed
