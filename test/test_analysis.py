"""The analysis command on small grids: real runs, checked values, outputs and bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest
from rotor_impact_sim.core import ModelParameters
from rotor_impact_sim.studies import motion, studies
from rotor_impact_sim.studies.cli import main
from rotor_impact_sim.studies.options import parse_range
from rotor_impact_sim.studies.runner import Runner, RunSettings
from test_model_accuracy import linear_steady_amplitudes
import yaml


def run_cli(tmp_path, *args):
    out = tmp_path / 'out'
    code = main([*args, '--out', str(out), '--no-progress'])
    assert code == 0
    with open(out / 'summary.json', encoding='utf-8') as stream:
        return out, json.load(stream)


def test_map_finds_the_tuned_inertia_damper(tmp_path):
    """At 100 rad/s the body tuned to it (k_t / m_t = omega^2: 8 kg) with room to swing wins."""
    out, summary = run_cli(tmp_path, 'map', '--omega', '100', '--clearances', '0.006,0.02',
                           '--masses', '6,8,25')
    assert summary['runs'] == 6
    assert summary['best']['impact_mass'] == 8.0
    assert summary['best']['clearance'] == pytest.approx(0.02)
    assert summary['best']['impacts'] == 0
    assert summary['best']['casing_p2p'] < 0.05e-3
    assert summary['convergence']['converged_fraction'] > 0.5
    # Every cell that failed the check is listed, as many as the fraction says.
    convergence = summary['convergence']
    assert len(convergence['not_converged']) == round(
        (1 - convergence['converged_fraction']) * summary['runs'])
    for name in ('map.png', 'map.csv', 'map.npz'):
        assert (out / name).stat().st_size > 0
    table = np.genfromtxt(out / 'map.csv', delimiter=',', names=True)
    assert table.size == 6 and 'p2p_change_tightened' in table.dtype.names


def test_response_without_stops_is_the_linear_closed_form(tmp_path):
    omegas = [70.0, 130.0, 170.0]
    out, _ = run_cli(tmp_path, 'response', '--omegas', '70,130,170', '--clearances', '1.0',
                     '--eccentricity', '0', '--coupling-damping', '500',
                     '--excitation-rise-rate', '20')
    data = np.load(out / 'response.npz')
    p = ModelParameters(eccentricity=0.0, coupling_damping=500.0, excitation_rise_rate=20.0)
    for i, omega in enumerate(omegas):
        casing, body = np.abs(linear_steady_amplitudes(p.replace(excitation_frequency=omega),
                                                       omega))
        assert data['casing_p2p'][0, i] == pytest.approx(2 * casing, rel=5e-3)
        assert data['body_p2p'][0, i] == pytest.approx(2 * body, rel=5e-3)


def test_optimal_writes_a_schedule_the_bifurcation_reads(tmp_path):
    out, summary = run_cli(tmp_path, 'optimal', '--omegas', '100,160',
                           '--clearances', '0.004,0.006,0.02')
    with open(out / 'schedule.yaml', encoding='utf-8') as stream:
        schedule = yaml.safe_load(stream)
    entries = {e['omega']: e for e in schedule['schedule']}
    assert entries[100.0]['clearance'] == pytest.approx(0.006)  # the paper's impact optimum
    assert entries[100.0]['impacts_in_window'] > 0
    assert entries[160.0]['casing_p2p'] < 2e-3  # above ~150 rad/s the casing moves less
    assert schedule['parameters']['impact_mass'] == 25.0
    out2, summary2 = run_cli(tmp_path / 'b', 'bifurcation', '--omegas', '100,160',
                             '--clearance', 'optimal', '--schedule', str(out / 'schedule.yaml'),
                             '--periods', '12', '--coupling-damping', '500')
    data = np.load(out2 / 'bifurcation.npz')
    assert data['section'].shape == (2, 12)
    assert np.allclose(data['clearance'], [0.006, entries[160.0]['clearance']])


def test_optimal_independent_stops_writes_a_pair_schedule_the_controller_reads(tmp_path):
    from rotor_impact_sim.control import ClearanceSchedule
    out, summary = run_cli(tmp_path, 'optimal', '--independent-stops', '--omegas', '96,100',
                           '--clearances', '0.003,0.006,0.015', '--t-end', '4',
                           '--window-start', '3')
    assert summary['entries'] == 2
    data = np.load(out / 'optimal_pairs.npz')
    assert data['p2p'].shape == (2, 3, 3)
    schedule = ClearanceSchedule.from_file(out / 'schedule.yaml')
    assert schedule.policy == 'linear'
    for k, omega in enumerate((96.0, 100.0)):
        pair = (data['best_upper_clearance'][k], data['best_lower_clearance'][k])
        assert schedule.clearances(omega) == pytest.approx(pair)
    for name in ('optimal_pairs.png', 'optimal_pairs.csv'):
        assert (out / name).stat().st_size > 0
    # The pair options without --independent-stops would be ignored: refused instead.
    assert main(['optimal', '--omegas', '100', '--neighbourhood', '2', '--out',
                 str(tmp_path / 'c'), '--no-progress']) == 2
    # A bifurcation diagram at "the optimal clearance" needs c_1 = c_2: refused, named.
    pairs = tmp_path / 'pairs.yaml'
    pairs.write_text('schedule:\n- {omega: 100.0, upper_clearance: 0.003, '
                     'lower_clearance: 0.015}\n')
    result = subprocess.run(
        [sys.executable, '-m', 'rotor_impact_sim.studies.cli', 'bifurcation', '--omegas',
         '100', '--schedule', str(pairs), '--out', str(tmp_path / 'b')],
        capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert 'sets c_1 and c_2 apart' in result.stderr and str(pairs) in result.stderr


def _omega_where_the_relative_motion_crosses_zero_at_phase_zero(p, low, high):
    """Omega in (low, high) where the linear steady Y - Y_t = Im(R exp(i omega t)) is 0 at t = kT.

    R (casing less impact body) is real there; bisection on Im(R), which changes sign once.
    """
    def imaginary(omega):
        casing, body = linear_steady_amplitudes(p.replace(excitation_frequency=omega), omega)
        return (casing - body).imag
    assert np.sign(imaginary(low)) != np.sign(imaginary(high))
    for _ in range(60):
        middle = 0.5 * (low + high)
        if np.sign(imaginary(middle)) == np.sign(imaginary(low)):
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)


def test_bifurcation_calls_a_periodic_motion_periodic_where_its_section_passes_near_zero():
    """The section's scatter is judged against the motion's range, not the section's size.

    b_t = 500 and no stops: a steady 1T motion, with the unbalance's small modulation on it.
    At this omega Y - Y_t crosses zero at the excitation's phase 0, so every section point is
    within a micrometre of 0: held to 1 % of that, the modulation would read as no period.
    """
    p = ModelParameters(coupling_damping=500.0, upper_clearance=studies.NO_STOPS,
                        lower_clearance=studies.NO_STOPS)
    omega = _omega_where_the_relative_motion_crosses_zero_at_phase_zero(p, 80.0, 95.0)
    period = 2 * np.pi / omega
    t_end = np.floor(10.0 / period) * period  # a whole number of periods: strobes at t = kT
    settings = RunSettings(t_end=t_end, window_start=t_end - 2.0, n_poincare=20)
    result = studies.bifurcation(Runner(progress=False), p, [omega], [studies.NO_STOPS],
                                 settings)
    section, motion_range = result['section'][0], result['relative_p2p'][0]
    assert np.max(np.abs(section)) < 1e-3 * motion_range  # the case this test is about
    assert 0 < np.ptp(section) < motion.SECTION_TOLERANCE * motion_range
    assert result['periodicity'][0] == 1


def test_portrait_of_a_periodic_case_has_one_poincare_point(tmp_path):
    """At omega = 100 rad/s, c = 6 mm (the paper's Fig. 15): 1T periodic, impacting."""
    out, summary = run_cli(tmp_path, 'portrait', '--omega', '100', '--clearance', '0.006',
                           '--t-end', '10', '--transient', '5')
    assert summary['verdict'] == '1T periodic'
    assert summary['period_count'] == 1
    assert summary['lyapunov_per_s'] < 0
    assert summary['impacts_per_second'] > 10
    assert (out / 'portrait.png').stat().st_size > 0


def test_chaotic_case_has_a_positive_lyapunov_exponent():
    """A case sensitive to tolerances (see test_model_accuracy) is chaotic by the verdict."""
    p = ModelParameters(excitation_frequency=150.0, upper_clearance=1e-3, lower_clearance=2e-3,
                        gravity_reference='absolute', impact_mass=22.0)
    result = motion.motion_character(p, t_end=8.0, transient=3.0)
    assert result['verdict'] == 'chaotic'
    assert result['lyapunov'] > 0


def test_resume_uses_the_cache_and_gives_the_same_numbers(tmp_path):
    rows = studies.rows_for(ModelParameters(), [{'impact_mass': m} for m in (5.0, 10.0, 15.0)])
    runner = Runner(cache_dir=tmp_path / 'cache', batch_size=2, progress=False)
    first, _ = runner.run(rows, RunSettings())
    assert len(list((tmp_path / 'cache').glob('*.npz'))) == 2
    for path in (tmp_path / 'cache').glob('*.npz'):  # a second run must read, not recompute
        data = dict(np.load(path))
        data['metrics'] = data['metrics'] + 0.0
        np.savez(path, **data)
    again, _ = runner.run(rows, RunSettings())
    assert np.array_equal(first, again)


@pytest.mark.parametrize('args, message', [
    (['map', '--clearances', '0.02:0.01:0.001'], 'reversed range'),
    (['map', '--masses', ''], 'empty range'),
    (['map', '--masses=-1,2'], '--masses: -1 kg is outside'),
    (['map', '--impact-mass', '-3'], 'impact_mass (m_t) must be > 0'),
    (['response', '--omegas', '100', '--window-start', '12'], 'window start'),
    (['portrait', '--omega', '0'], 'excitation frequency > 0'),
])
def test_bad_input_is_refused_before_any_work(tmp_path, capsys, args, message):
    try:
        code = main([*args, '--out', str(tmp_path / 'o'), '--no-progress'])
    except SystemExit as stop:  # argparse's own errors
        code = stop.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / 'o' / 'summary.json').exists()


def test_unknown_option_is_named(capsys):
    with pytest.raises(SystemExit):
        main(['map', '--impact-mas', '3'])
    assert 'impact-mas' in capsys.readouterr().err


def test_too_large_grid_is_refused():
    runner = Runner(progress=False)
    rows = np.zeros((10, 20))
    with pytest.raises(MemoryError, match='GiB'):
        runner.run(rows, RunSettings(n_poincare=10 ** 8))


def test_parse_range_inclusive():
    assert np.allclose(parse_range('1:3:0.5', 'x'), [1, 1.5, 2, 2.5, 3])
    assert np.allclose(parse_range('0.001:0.020:0.001', 'x')[-1], 0.02)


def test_dask_cluster_gives_the_same_numbers(tmp_path):
    """--scheduler: the same batches sent to a local dask.distributed cluster."""
    distributed = pytest.importorskip('distributed')
    rows = studies.rows_for(ModelParameters(), [{'impact_mass': m} for m in (5.0, 25.0)])
    local, _ = Runner(progress=False).run(rows, RunSettings())
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with Runner(scheduler=cluster.scheduler_address, batch_size=1,
                    progress=False) as runner:
            remote, _ = runner.run(rows, RunSettings())
    assert np.array_equal(local, remote)


def test_console_entry_point_runs():
    result = subprocess.run([sys.executable, '-m', 'rotor_impact_sim.studies.cli', '--help'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0
    assert 'bifurcation' in result.stdout
