"""The recorder's stop requests and what it says of its selection, with real processes.

Under `ros2 launch` one Ctrl-C reaches the recorder twice, from the terminal (to the whole
process group) and from launch passing it on: that is one request, and the recorder must not
answer it as a second one ("again: still finalising the bag").
"""

import os
import signal
import subprocess
import sys
import time

import pytest
from rotor_impact_sim.nodes.recorder import RecorderStopRequest, SAME_REQUEST
from test_bag_support import node_environment, recorder_arguments, wait_for, wait_for_log

START_TIMEOUT = 60.0  # s
AGAIN = 'again: still finalising the bag'
LAUNCH_DELAY = 0.03  # s; within SAME_REQUEST, and before the recorder has ended


class FakeClock:
    """A monotonic clock that moves only when the test moves it [s]."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_signals_close_together_are_one_request_and_a_later_one_is_said(capsys):
    clock = FakeClock()
    stop = RecorderStopRequest(clock)
    stop(signal.SIGINT, None)
    clock.now += 0.01  # launch passing the terminal's Ctrl-C on
    stop(signal.SIGINT, None)
    clock.now += SAME_REQUEST - 0.01 - 1e-6  # still within SAME_REQUEST of the first
    stop(signal.SIGINT, None)
    assert capsys.readouterr().err == ''
    assert stop.signal == signal.SIGINT
    clock.now += 0.1  # a second Ctrl-C from the user, or launch's SIGTERM
    stop(signal.SIGTERM, None)
    assert capsys.readouterr().err == f'[recorder] SIGTERM {AGAIN}, please wait\n'
    assert stop.signal == signal.SIGTERM


def test_no_signal_is_no_request():
    assert RecorderStopRequest(FakeClock()).signal is None


def start_in_own_group(arguments, log_path):
    """Start the recorder as launch would: the leader of a process group, as in a terminal."""
    with open(log_path, 'w') as log:
        return subprocess.Popen([sys.executable, '-m', 'rotor_impact_sim.nodes.recorder',
                                 *arguments], stdout=log, stderr=subprocess.STDOUT,
                                env=node_environment(), start_new_session=True)


@pytest.mark.ros
def test_one_ctrl_c_from_the_terminal_and_from_launch_is_one_request(tmp_path):
    log_path = tmp_path / 'recorder.log'
    bag = tmp_path / 'bag'
    process = start_in_own_group(recorder_arguments(bag), log_path)
    try:
        assert wait_for_log(log_path, 'recording to', START_TIMEOUT), log_path.read_text()
        os.killpg(process.pid, signal.SIGINT)  # the terminal's, to the group
        # Launch's, to its child, once its event loop has handled its own. Sent at once, the
        # two would be one pending signal for Python's handler.
        time.sleep(LAUNCH_DELAY)
        os.kill(process.pid, signal.SIGINT)
        assert wait_for(lambda: process.poll() is not None, 30.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    text = log_path.read_text()
    assert process.returncode == 0, text
    assert (bag / 'metadata.yaml').is_file(), text
    assert 'SIGINT: finalising the bag' in text and AGAIN not in text, text


@pytest.mark.ros
def test_a_recorder_in_a_namespace_says_it_records_that_namespace(tmp_path):
    bag = tmp_path / 'bag'
    done = subprocess.run([sys.executable, '-m', 'rotor_impact_sim.nodes.recorder',
                           *recorder_arguments(bag, duration=0.2), '-r', '__ns:=/machine7'],
                          env=node_environment(), capture_output=True, text=True,
                          timeout=START_TIMEOUT)
    assert done.returncode == 0, done.stderr
    assert 'topics: those in /machine7, /diagnostics and /clock' in done.stderr, done.stderr
    assert 'topics: all' not in done.stderr
