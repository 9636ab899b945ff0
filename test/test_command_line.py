"""The error path every command-line tool shares: Ctrl-C, unexpected errors, debug output."""

import pytest
from rotor_impact_sim.core.command_line import (DEBUG_VARIABLE, entry_point, EXIT_INTERNAL,
                                                EXIT_INTERRUPTED, EXIT_STOPPED)


@entry_point('tool')
def failing(argv=None):
    raise RuntimeError('the cache index is inconsistent')


@entry_point('tool')
def interrupted(argv=None):
    raise KeyboardInterrupt


@entry_point('tool')
def succeeding(argv=None):
    return 0


def test_an_unexpected_error_is_one_line_and_exit_1(capsys, monkeypatch):
    monkeypatch.delenv(DEBUG_VARIABLE, raising=False)
    assert failing([]) == EXIT_INTERNAL
    err = capsys.readouterr().err
    assert err == ('tool: internal error: RuntimeError: the cache index is inconsistent '
                   f'(set {DEBUG_VARIABLE}=1 for the traceback)\n')


def test_ctrl_c_that_escapes_a_tool_is_exit_130_with_one_line(capsys):
    assert interrupted([]) == EXIT_INTERRUPTED
    assert capsys.readouterr().err.strip() == 'tool: interrupted'
    assert succeeding([]) == 0


def test_ctrl_c_that_escapes_a_node_or_the_twin_is_the_normal_stop(monkeypatch):
    stopped = entry_point('node', EXIT_STOPPED)(interrupted.__wrapped__)
    assert stopped([]) == EXIT_STOPPED == 0
    from rotor_impact_sim.tools import twin

    def interrupt(argv=None):
        raise KeyboardInterrupt  # as if during the twin's checks, before any child starts
    monkeypatch.setattr(twin, 'parse_arguments', interrupt)
    assert twin.main([]) == 0


@pytest.mark.parametrize('argv, variable', [(['--debug'], ''), ([], '1')])
def test_the_traceback_is_there_when_asked_for(monkeypatch, argv, variable):
    monkeypatch.setenv(DEBUG_VARIABLE, variable)
    with pytest.raises(RuntimeError, match='inconsistent'):
        failing(argv)


@pytest.mark.parametrize('tool, argv, code', [
    ('analyze', ['map', '--omega', '100', '--out', '{tmp}'], 130),
    ('twin', ['--no-record', '--duration', '5', '--namespace', '/loading'], 0),
    ('simulator', ['--ros-args', '-r', '__ns:=/loading'], 0)])
def test_ctrl_c_while_a_tool_loads_its_modules_ends_it_without_a_traceback(tmp_path, tool, argv,
                                                                           code):
    import os
    from pathlib import Path
    import signal
    import subprocess
    import sys
    import time
    root = Path(__file__).resolve().parent.parent
    argv = [tool] + [a.replace('{tmp}', str(tmp_path / 'out')) for a in argv]
    process = subprocess.Popen(
        [sys.executable, '-c', f'import sys; sys.argv = {argv!r}; '
         f'from rotor_impact_sim.tools import entry_points; sys.exit(entry_points.{tool}())'],
        cwd=tmp_path, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONPATH=str(root)))
    time.sleep(0.5)  # the interpreter is up; the tool's imports (numpy, rclpy ...) under way
    process.send_signal(signal.SIGINT)
    try:
        _, err = process.communicate(timeout=60)
    finally:  # a tool that missed the signal must not outlive the test
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == code, err
    assert 'Traceback' not in err, err
