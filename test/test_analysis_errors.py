"""`analyze` under bad input and faults: refused before work with a reason, never a traceback."""

from contextlib import contextmanager
import os
import signal
import subprocess
import sys
import time
import warnings

from fuzz_examples import examples
from hypothesis import event, example, given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from rotor_impact_sim.core import ModelParameters
from rotor_impact_sim.core.sweep import run_rows
from rotor_impact_sim.studies import motion, runner as runner_module, studies
from rotor_impact_sim.studies.cli import build_parser, main
from rotor_impact_sim.studies.options import base_parameters
from rotor_impact_sim.studies.runner import Runner, RunSettings

SHORT = ['--t-end', '0.3', '--window-start', '0.2', '--no-progress']  # runs of a few ms


def outcome(capsys, argv):
    """(exit code, stderr) of analyze in-process; argparse's refusals included."""
    try:
        code = main(argv)
    except SystemExit as stop:
        code = stop.code
    return code, capsys.readouterr().err


def assert_refused(code, err, *words):
    assert code == 2, err
    assert 'Traceback' not in err
    for word in words:
        assert word in err, err


# Sample memory of the runs


@pytest.mark.parametrize('t_end', ['1e9', '100000'])
def test_runs_whose_samples_do_not_fit_are_refused_before_work(tmp_path, capsys, t_end):
    code, err = outcome(capsys, ['map', '--omega', '100', '--clearances', '0.002,0.003',
                                 '--masses', '10,11', '--no-check', '--t-end', t_end,
                                 '--window-start', '0', '--out', str(tmp_path / 'o')])
    assert_refused(code, err, 'samples', 'GiB', t_end if t_end == '100000' else '1e+09')
    assert not (tmp_path / 'o').exists()


def test_a_sweep_never_returns_metrics_it_did_not_fill():
    """Samples that cannot be allocated inside the compiled loop: an error, not garbage."""
    rows = np.array([ModelParameters().to_array()] * 2)
    with pytest.raises(MemoryError, match='never ran'):
        run_rows(rows, t_end=1e9, window=(0.0, 1e9))


def test_runner_counts_the_samples_in_flight():
    with pytest.raises(MemoryError, match='samples'):
        Runner(progress=False).run(np.zeros((2, 20)), RunSettings(t_end=1e6, window_start=0))


# Enormous grids


@pytest.mark.parametrize('args, option, count', [
    (['map', '--omega', '100', '--clearances', '0.001:0.02:1e-9', '--masses', '1:40:1'],
     '--clearances', '19000001'),
    (['response', '--omegas', '60:190:1e-9'], '--omegas', '130000000000'),
    (['map', '--clearances', '0.001:0.02:0.00002', '--masses', '1:40:0.001'],
     'runs asked for', 'at most 1000000'),
])
def test_an_enormous_grid_is_refused_by_option_and_count(tmp_path, capsys, args, option, count):
    start = time.perf_counter()
    code, err = outcome(capsys, [*args, '--out', str(tmp_path / 'o')])
    assert_refused(code, err, option, count)
    assert time.perf_counter() - start < 10
    assert not (tmp_path / 'o').exists()


# Ctrl-C


def test_ctrl_c_says_what_was_kept_and_exits_130(tmp_path):
    out = tmp_path / 'o'
    # Runs enough that the work cannot end between the first cache file and the signal, however
    # long a busy machine keeps this test from sending it.
    command = [sys.executable, '-m', 'rotor_impact_sim.studies.cli', 'map', '--omega', '100',
               '--clearances', '0.001:0.02:0.0005', '--masses', '1:10:0.25', '--no-check',
               '--no-progress', '--out', str(out)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob('.cache/*.npz')) and time.monotonic() < deadline:
            assert process.poll() is None, process.stderr.read()
            time.sleep(0.05)
        process.send_signal(signal.SIGINT)
        err = process.communicate(timeout=60)[1]
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 130, err
    assert 'Traceback' not in err
    assert len(err.strip().splitlines()) == 1, err
    assert 'kept in' in err and str(out / '.cache') in err
    assert list(out.glob('.cache/*.npz'))


# Ctrl-C at any moment of the start: the interpreter is left half made by an import that a
# KeyboardInterrupt cut; finalising it aborted it, rarely (rc 134, "Fatal Python error").
START_RACE_TRIES = 8  # moments spread evenly over the start, each run once


def test_ctrl_c_at_any_moment_of_the_start_is_130_and_one_line(tmp_path):
    command = [sys.executable, '-c', 'import sys; from rotor_impact_sim.tools.entry_points import '
               'analyze; sys.exit(analyze())', 'map', '--omega', '100', '--clearances', '0.004',
               '--masses', '25', *SHORT, '--out', str(tmp_path / 'o')]
    started = time.monotonic()
    quiet = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert quiet.returncode == 0, quiet.stderr
    start = time.monotonic() - started  # s, the whole run: import, compile or cache, work
    for k in range(START_RACE_TRIES):
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                   text=True)
        time.sleep(start * (k + 0.5) / START_RACE_TRIES)
        process.send_signal(signal.SIGINT)
        try:
            err = process.communicate(timeout=120)[1]
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
        assert process.returncode in (0, 130), (k, process.returncode, err)
        assert 'Fatal Python error' not in err and 'Traceback' not in err, (k, err)


# One clearance or one mass


@pytest.mark.parametrize('clearances, masses', [('0.006', '6,8,25'), ('0.004,0.006', '8')])
def test_a_map_along_one_axis_is_drawn_and_written(tmp_path, capsys, clearances, masses):
    out = tmp_path / 'o'
    code, err = outcome(capsys, ['map', '--clearances', clearances, '--masses', masses,
                                 '--no-check', *SHORT, '--out', str(out)])
    assert code == 0, err
    for name in ('summary.json', 'map.npz', 'map.csv', 'map.png'):
        assert (out / name).stat().st_size > 0


# Physical inputs that no run can integrate


@contextmanager
def warnings_as_errors():
    """Turn a stray RuntimeWarning (numpy's on NaN) into a failure of the test."""
    with warnings.catch_warnings():
        warnings.simplefilter('error', RuntimeWarning)
        yield


@pytest.mark.parametrize('argv, words', [
    (['map', '--omega', '100', '--clearances', '0.004', '--masses', '1e-300'],
     ['impact_mass (m_t) = 1e-300 kg is too small', 'use a larger mass']),
    (['response', '--omegas', '100', '--masses', '25', '--casing-mass', '1e-300',
      '--rotor-mass', '1e-300'], ['casing_mass + rotor_mass (m + m_R) = 2e-300 kg']),
    (['response', '--omegas', '100', '--excitation-amplitude', '1.0'],
     ['1 of 1 runs of the response gave no result: 1 diverged',
      'excitation_amplitude (A) 1 m'])])
def test_inputs_no_run_can_integrate_are_named_with_the_reason(tmp_path, capsys, argv, words):
    with warnings_as_errors():
        code, err = outcome(capsys, [*argv, '--out', str(tmp_path / 'o'), '--no-progress'])
    assert_refused(code, err, *words)
    assert 'NaN' not in err and 'RuntimeWarning' not in err, err


def test_runs_that_fail_among_others_are_named_and_the_rest_kept(tmp_path, capsys):
    # At the resonance the amplified motion leaves the model's range; off it, it does not.
    with warnings_as_errors():
        code, err = outcome(capsys, ['response', '--omegas', '60,100,150',
                                     '--excitation-amplitude', '0.15', '--out',
                                     str(tmp_path / 'o'), '--no-progress'])
    assert code == 0, err
    assert 'warning: 1 of 3 runs of the response gave no result: 1 diverged' in err, err


# Other faults


def test_an_impossible_out_is_refused_by_name(capsys):
    code, err = outcome(capsys, ['map', '--out', '/etc/passwd/x', *SHORT])
    assert_refused(code, err, '/etc/passwd/x', 'Not a directory')


def test_a_malformed_params_file_is_refused_by_name(tmp_path, capsys):
    bad = tmp_path / 'malformed.yaml'
    bad.write_text('simulator:\n  ros__parameters: [1, 2\n')
    code, err = outcome(capsys, ['map', '--params', str(bad), '--out', str(tmp_path / 'o')])
    assert_refused(code, err, str(bad), 'not valid YAML', 'line')
    code, err = outcome(capsys, ['map', '--params', str(tmp_path / 'none.yaml'),
                                 '--out', str(tmp_path / 'o')])
    assert_refused(code, err, 'none.yaml')
    assert not (tmp_path / 'o').exists()


def _one_batch(tmp_path):
    rows = studies.rows_for(ModelParameters(), [{'impact_mass': 8.0}, {'impact_mass': 9.0}])
    settings_ = RunSettings(t_end=0.3, window_start=0.2)
    runner = Runner(cache_dir=tmp_path / 'cache', progress=False)
    return rows, settings_, runner, runner._cache_path(rows, settings_)


@pytest.mark.parametrize('damage', ['truncated', 'wrong shape'])
def test_a_damaged_cache_entry_is_named_and_computed_again(tmp_path, capsys, damage):
    rows, settings_, runner, path = _one_batch(tmp_path)
    first, _ = runner.run(rows, settings_)
    if damage == 'truncated':
        path.write_bytes(path.read_bytes()[:40])
    else:
        np.savez(path, metrics=np.zeros((3, 1)), poincare=np.zeros((3, 0)))
    again, _ = runner.run(rows, settings_)
    assert np.array_equal(first, again)
    assert str(path) in capsys.readouterr().err
    with np.load(path) as saved:  # repaired
        assert np.array_equal(saved['metrics'], first)


def test_an_unreachable_scheduler_fails_fast_with_its_address(tmp_path, capsys):
    pytest.importorskip('distributed')
    start = time.perf_counter()
    code, err = outcome(capsys, ['response', '--omegas', '100', '--scheduler',
                                 'tcp://127.0.0.1:1', *SHORT, '--out', str(tmp_path / 'o')])
    assert_refused(code, err, 'tcp://127.0.0.1:1')
    assert time.perf_counter() - start < 8


# --params: the simulator's section, its names only


def test_an_unknown_parameter_name_is_refused_with_the_known_one(tmp_path, capsys):
    typo = tmp_path / 'typo.yaml'
    typo.write_text('/**:\n  ros__parameters:\n    casing_mas: 120.0\n')
    code, err = outcome(capsys, ['map', '--params', str(typo), '--out', str(tmp_path / 'o')])
    assert_refused(code, err, "'casing_mas'", 'did you mean casing_mass')
    assert not (tmp_path / 'o').exists()


def test_params_takes_the_simulators_section(tmp_path, capsys):
    two = tmp_path / 'two.yaml'
    two.write_text('controller:\n  ros__parameters:\n    mode: fixed\n'
                   '/**:\n  ros__parameters:\n    impact_mass: 9.0\n    casing_mass: 90.0\n'
                   '/rotor/simulator:\n  ros__parameters:\n    impact_mass: 12.0\n')
    args = build_parser().parse_args(['map', '--params', str(two)])
    base = base_parameters(args)
    assert (base.impact_mass, base.casing_mass) == (12.0, 90.0)
    other = tmp_path / 'controller_only.yaml'
    other.write_text('controller:\n  ros__parameters:\n    mode: fixed\n')
    code, err = outcome(capsys, ['map', '--params', str(other), '--out', str(tmp_path / 'o')])
    assert_refused(code, err, 'no section for the simulator node', 'controller')


# Links inside --out


def test_outputs_replace_links_and_never_write_through_them(tmp_path, capsys):
    out = tmp_path / 'o'
    out.mkdir()
    victim = tmp_path / 'victim.txt'
    victim.write_text('precious')
    (out / 'summary.json').symlink_to(victim)
    (out / 'map.png').symlink_to(victim)
    code, err = outcome(capsys, ['map', '--clearances', '0.006', '--masses', '8',
                                 '--no-check', *SHORT, '--out', str(out)])
    assert code == 0, err
    assert victim.read_text() == 'precious'
    assert not (out / 'summary.json').is_symlink() and (out / 'summary.json').stat().st_size
    assert not [p for p in os.listdir(out) if p.endswith('.tmp')]


def test_the_cache_never_writes_through_a_planted_temporary_name(tmp_path):
    rows, settings_, runner, path = _one_batch(tmp_path)
    path.parent.mkdir(parents=True)
    victim = tmp_path / 'victim.txt'
    victim.write_text('precious')
    for guess in (path.with_suffix('.tmp.npz'), path.with_name(path.name + '.tmp')):
        guess.symlink_to(victim)
    runner.run(rows, settings_)
    assert victim.read_text() == 'precious'
    assert path.is_file() and not path.is_symlink()


def test_a_linked_cache_folder_is_refused(tmp_path, capsys):
    out = tmp_path / 'o'
    out.mkdir()
    (tmp_path / 'elsewhere').mkdir()
    (out / '.cache').symlink_to(tmp_path / 'elsewhere')
    code, err = outcome(capsys, ['map', '--clearances', '0.006', '--masses', '8', *SHORT,
                                 '--out', str(out)])
    assert_refused(code, err, 'symbolic link', '.cache')
    assert not list((tmp_path / 'elsewhere').iterdir())


# Property: whatever the option values, a refusal comes before any work, exit 2, no traceback


class WorkStarted(BaseException):
    """Raised where analyze would start its runs: the arguments were accepted.

    A BaseException, so that no error handling of analyze's (command_line.entry_point
    included) can take it for a failure.
    """


def _refuse_work(*args, **kwargs):
    raise WorkStarted


_numbers = st.one_of(
    st.sampled_from(['0', '-1', '1e-9', '1e9', '1e300', 'nan', 'inf', '-inf', '', 'x', '1,',
                     '2', '0.006', '100', '8', '10']),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10 ** 12, 10 ** 12).map(str))
_ranges = st.one_of(
    _numbers,
    st.tuples(_numbers, _numbers, _numbers).map(':'.join),
    st.lists(_numbers, min_size=1, max_size=4).map(','.join))
_COMMON = {'--t-end': _numbers, '--window-start': _numbers, '--rtol': _numbers,
           '--atol': _numbers, '--impact-mass': _numbers, '--coupling-damping': _numbers,
           '--upper-clearance': _numbers, '--gravity-reference': st.sampled_from(
               ['equilibrium', 'absolute', 'sideways']),
           '--params': st.sampled_from(['good', 'typo', 'malformed', 'missing', 'other-node'])}
_COMMANDS = {
    'map': {'--omega': _numbers, '--clearances': _ranges, '--masses': _ranges,
            '--no-check': None},
    'response': {'--omegas': _ranges, '--masses': _ranges, '--clearances': _ranges,
                 '--coupling-dampings': _ranges, '--no-stops': None},
    'optimal': {'--omegas': _ranges, '--clearances': _ranges, '--independent-stops': None,
                '--neighbourhood': _numbers, '--change-penalty': _numbers,
                '--robust-to': st.one_of(
                    st.sampled_from(['impact_mass=0.9,1.1', 'impact_mass=1e9', 'bogus=1',
                                     'upper_clearance=2', 'suspension_damping=']),
                    st.text(max_size=12))},
    'bifurcation': {'--omegas': _ranges, '--clearance': st.one_of(_numbers, st.just('optimal')),
                    '--periods': _numbers, '--schedule': st.sampled_from(['missing', 'pairs'])},
    'portrait': {'--omega': _numbers, '--clearance': _numbers, '--transient': _numbers},
}


@st.composite
def analyze_argv(draw):
    command = draw(st.sampled_from(sorted(_COMMANDS)))
    options = {**_COMMON, **_COMMANDS[command]}
    chosen = draw(st.lists(st.sampled_from(sorted(options)), unique=True, max_size=6))
    argv = [command]
    for name in chosen:
        argv.append(name)
        if options[name] is not None:
            argv[-1] = f'{name}={draw(options[name])}'  # '=' lets values start with '-'
    return argv


@pytest.fixture(scope='module')
def param_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp('params')
    texts = {'good': '/**:\n  ros__parameters:\n    impact_mass: 9.0\n',
             'typo': '/**:\n  ros__parameters:\n    casing_mas: 9.0\n',
             'malformed': '/**: [\n',
             'other-node': 'controller:\n  ros__parameters:\n    mode: fixed\n',
             'pairs': 'schedule:\n- {omega: 100.0, upper_clearance: 0.003, '
                      'lower_clearance: 0.015}\n'}
    for name, text in texts.items():
        (folder / name).write_text(text)
    return folder


@settings(max_examples=examples(300), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=analyze_argv())
@example(argv=['bifurcation', '--periods=0', '--clearance=1e-9'])
def test_every_refusal_comes_before_work_with_exit_2(tmp_path, capsys, monkeypatch,
                                                     param_files, argv):
    for module, name in ((studies, 'rows_for'), (motion, 'motion_character'),
                         (runner_module.Runner, 'run')):
        monkeypatch.setattr(module, name, _refuse_work)
    out = tmp_path / f'o{time.monotonic_ns()}'
    argv = [a.replace('=good', f'={param_files / "good"}')
            .replace('=typo', f'={param_files / "typo"}')
            .replace('=malformed', f'={param_files / "malformed"}')
            .replace('=other-node', f'={param_files / "other-node"}')
            .replace('=pairs', f'={param_files / "pairs"}')
            .replace('=missing', f'={param_files / "missing"}') for a in argv]
    try:
        code, err = outcome(capsys, [*argv, '--out', str(out), '--no-progress'])
    except WorkStarted:
        capsys.readouterr()
        event('accepted: reached the runs')
        return
    event('refused')
    assert code == 2, (argv, err)
    assert err.strip() and 'Traceback' not in err, (argv, err)
    assert not out.exists(), argv


@pytest.mark.parametrize('periods', ['0', '-3'])
def test_a_bifurcation_without_stroboscopic_points_is_refused_before_work(
        tmp_path, capsys, monkeypatch, periods):
    monkeypatch.setattr(runner_module.Runner, 'run', _refuse_work)
    out = tmp_path / 'o'
    code, err = outcome(capsys, ['bifurcation', '--omegas', '100', '--clearance', '1e-3',
                                 f'--periods={periods}', '--out', str(out), '--no-progress'])
    assert_refused(code, err, f'--periods {periods}', 'at least one')
    assert len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_the_property_reaches_work(tmp_path, capsys, monkeypatch):
    """The work sentinel of the property is where a valid command starts its runs."""
    monkeypatch.setattr(studies, 'rows_for', _refuse_work)
    with pytest.raises(WorkStarted):
        main(['map', '--clearances', '0.006', '--masses', '8', '--out', str(tmp_path / 'o'),
              '--no-progress'])
    assert (tmp_path / 'o').is_dir()


# analyze control: the runs take minutes, so what they would write to is checked first


@pytest.mark.parametrize('option, value, words', [
    ('--schedule', 'missing.yaml', ['missing.yaml', 'cannot read the schedule file']),
    ('--schedule', 'malformed.yaml', ['malformed.yaml', 'not valid YAML']),
    ('--schedule', 'infinite.yaml', ['infinite.yaml', 'entry 0']),
    ('--docs', 'a_file', ['--docs', 'a_file', 'Not a directory']),
    ('--out', 'a_file', ['--out', 'a_file', 'File exists']),
])
def test_control_refuses_its_files_before_the_runs(tmp_path, capsys, monkeypatch, option,
                                                   value, words):
    from rotor_impact_sim.studies.control import cli as control_cli
    monkeypatch.setattr(control_cli, 'run_scenarios', _refuse_work)
    (tmp_path / 'malformed.yaml').write_text('schedule: [\n')
    (tmp_path / 'infinite.yaml').write_text(
        'schedule:\n- {omega: 60, clearance: 0.004, impacts_in_window: .inf}\n')
    (tmp_path / 'a_file').write_text('kept\n')
    paths = {'--docs': tmp_path / 'docs', '--out': tmp_path / 'out'}
    paths[option] = tmp_path / value
    argv = ['control', '--scenarios', 'step', '--processes', '1',
            *(f'{name}={path}' for name, path in paths.items())]
    if option == '--schedule':
        argv.append(f'--schedule={tmp_path / value}')
    code, err = outcome(capsys, argv)
    assert_refused(code, err, *words)
    assert len(err.strip().splitlines()) == 1, err
    assert (tmp_path / 'a_file').read_text() == 'kept\n'


def test_control_plants_refuses_an_unwritable_docs_before_the_runs(tmp_path, capsys,
                                                                   monkeypatch):
    from rotor_impact_sim.studies.control import plants
    monkeypatch.setattr(plants, 'run_plants', _refuse_work)
    (tmp_path / 'a_file').write_text('kept\n')
    code, err = outcome(capsys, ['control', '--plants', 'nominal', '--docs',
                                 str(tmp_path / 'a_file'), '--out', str(tmp_path / 'out')])
    assert_refused(code, err, '--docs', 'a_file')


# Files written after the work: a path that cannot take them is refused before it


@pytest.mark.parametrize('argv, sentinel, words', [
    (['optimal', '--omegas', '100', '--clearances', '0.002', '--schedule', '{dir}'],
     (runner_module.Runner, 'run'), ['--schedule', 'is a directory']),
    (['optimal', '--omegas', '100', '--clearances', '0.002', '--schedule', '{file}/s.yaml'],
     (runner_module.Runner, 'run'), ['--schedule', 'cannot write there']),
    (['calibrate', '{file}', '--out', '{dir}'], ('calibration', 'read_recording'),
     ['--out', 'is a directory']),
    (['reproduce', '--docs', '{file}'], ('reproduce', 'reproduce'),
     ['--docs', 'Not a directory']),
])
def test_an_output_file_that_cannot_be_written_is_refused_before_work(
        tmp_path, capsys, monkeypatch, argv, sentinel, words):
    from rotor_impact_sim.studies import calibration, reproduce
    module, name = sentinel
    module = {'calibration': calibration, 'reproduce': reproduce}.get(module, module)
    monkeypatch.setattr(module, name, _refuse_work)
    (tmp_path / 'a_dir').mkdir()
    (tmp_path / 'a_file').write_text('kept\n')
    argv = [a.format(dir=tmp_path / 'a_dir', file=tmp_path / 'a_file') for a in argv]
    if argv[0] == 'optimal':
        argv += ['--out', str(tmp_path / 'o'), *SHORT]
    code, err = outcome(capsys, argv)
    assert_refused(code, err, *words)
    assert (tmp_path / 'a_file').read_text() == 'kept\n'
    assert list((tmp_path / 'a_dir').iterdir()) == []


@pytest.mark.parametrize('tolerance', ['--atol=inf', '--atol=1e999', '--rtol=inf'])
def test_an_infinite_tolerance_is_refused_not_run(tmp_path, capsys, monkeypatch, tolerance):
    """With atol = inf every step is accepted: numbers would come out, but meaningless."""
    monkeypatch.setattr(runner_module.Runner, 'run', _refuse_work)
    code, err = outcome(capsys, ['map', '--omega', '100', '--clearances', '0.002',
                                 '--masses', '8', '--no-check', tolerance, *SHORT,
                                 '--out', str(tmp_path / 'o')])
    assert_refused(code, err, 'finite atol')
    assert not (tmp_path / 'o').exists()
