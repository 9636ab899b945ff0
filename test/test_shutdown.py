"""Ctrl-C as launch gives it: signals keep coming while a node takes itself down.

Under `ros2 launch` a node gets SIGINT from the terminal's process group and again from launch.
Here the second and later ones are sent every 2 ms until the process is gone, so some surely
land inside its teardown: the exit code is still 0, and no traceback is printed.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
from test_bag_support import wait_for, wait_for_log
from test_simulator_node import start_node_logged, START_TIMEOUT

RUNNING = {'rotor_impact_sim.nodes.simulator': r'running:',
           'rotor_impact_sim.nodes.controller': r"mode 'schedule'",
           'rotor_impact_sim.nodes.recorder': r'recording to'}


@pytest.mark.parametrize('module', sorted(RUNNING))
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_stop_signals_in_the_teardown_end_with_exit_0_and_no_traceback(tmp_path, module, signum):
    log_path = tmp_path / 'node.log'
    parameters = [('output', str(tmp_path / 'bag'))] if 'recorder' in module else []
    process = start_node_logged(module, log_path, parameters, f'/shutdown_{int(signum)}')
    try:
        assert wait_for_log(log_path, RUNNING[module], START_TIMEOUT), log_path.read_text()
        time.sleep(0.5)
        deadline = time.monotonic() + 20.0
        while process.poll() is None and time.monotonic() < deadline:
            try:
                os.kill(process.pid, signum)
            except ProcessLookupError:
                break
            time.sleep(0.002)
        assert wait_for(lambda: process.poll() is not None, 10.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    text = log_path.read_text()
    assert process.returncode == 0, text
    assert 'Traceback' not in text and 'KeyboardInterrupt' not in text, text
    assert '[ERROR]' not in text, text
    if 'recorder' in module:
        assert (tmp_path / 'bag' / 'metadata.yaml').is_file(), text  # finalised


def _children(pid):
    """Return the pids of a process's children (all its threads'), [] once it has gone."""
    children = []
    for task in Path(f'/proc/{pid}/task').glob('*'):
        try:
            children += [int(c) for c in (task / 'children').read_text().split()]
        except OSError:
            pass
    return children


def _alive(pid):
    """Whether pid runs (a zombie awaiting its parent does not)."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL])
def test_the_benchmarks_busy_processes_end_with_it_however_it_ends(signum):
    # The busy processes start before the part does; the part (core) runs for seconds more.
    bench = subprocess.Popen([sys.executable, '-m', 'rotor_impact_sim.bench.core', 'core',
                              '--busy', '2'], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    busy = []
    try:
        assert wait_for(lambda: len(_children(bench.pid)) >= 2 or bench.poll() is not None,
                        START_TIMEOUT)
        busy = _children(bench.pid)
        assert len(busy) == 2 and bench.poll() is None
        bench.send_signal(signum)
        bench.wait(timeout=30.0)
        assert wait_for(lambda: not any(_alive(pid) for pid in busy), 10.0), busy
    finally:
        if bench.poll() is None:
            bench.kill()
            bench.wait()
        for pid in busy:  # do not leave them to the next test, whatever failed
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
