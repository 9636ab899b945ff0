"""A node process refused at start-up says why and exits 2: ROS arguments and params files."""

import os
import signal
import subprocess
import sys
import time

import pytest
from rotor_impact_sim.core.processes import isolated_environment

NODE_MODULES = ('rotor_impact_sim.nodes.simulator', 'rotor_impact_sim.nodes.controller',
                'rotor_impact_sim.nodes.recorder')
START_TIMEOUT = 60.0  # s; a refusal comes before anything is loaded
NAME_CHECK_TIME = 10.0  # s a started node is given to fail its check of the overrides' names


def malformed_file(directory):
    path = directory / 'malformed.yaml'
    path.write_text('simulator:\n  ros__parameters:\n    casing_mass: [1,\n')
    return ['--params-file', str(path)], ['malformed.yaml', 'line']


def missing_file(directory):
    path = directory / 'missing.yaml'
    return ['--params-file', str(path)], ['missing.yaml', 'Error opening YAML file']


def fifo_file(directory):
    path = directory / 'fifo.yaml'
    os.mkfifo(path)  # without a writer: rcl's open of it would wait for ever
    return ['--params-file', str(path)], ['fifo.yaml', 'a FIFO, not a regular file']


def empty_override(directory):
    return ['-p', 'output:='], ["'-p output:='"]


def bad_remap(directory):
    return ['-r', 'no_separator'], ["'-r no_separator'"]


@pytest.mark.parametrize('module', NODE_MODULES)
@pytest.mark.parametrize('case', [malformed_file, missing_file, fifo_file, empty_override,
                                  bad_remap])
def test_refused_ros_arguments_exit_2_with_the_reason_and_no_traceback(tmp_path, module, case):
    arguments, named = case(tmp_path)
    done = subprocess.run([sys.executable, '-m', module, '--ros-args', *arguments],
                          env=isolated_environment(), capture_output=True, text=True,
                          timeout=START_TIMEOUT)
    text = done.stdout + done.stderr
    assert done.returncode == 2, text
    assert 'invalid ROS arguments' in text, text
    assert all(part in text for part in named), text
    assert 'Traceback' not in text, text
    assert ' at /' not in text.split('invalid ROS arguments')[1], text  # no rcl source paths


def test_the_twin_refuses_a_malformed_params_file_before_it_starts_anything(tmp_path):
    arguments, _ = malformed_file(tmp_path)
    bag = tmp_path / 'bag'
    done = subprocess.run([sys.executable, '-m', 'rotor_impact_sim.tools.twin', '--params',
                           arguments[1], '--bag', str(bag)], env=isolated_environment(),
                          capture_output=True, text=True, timeout=START_TIMEOUT)
    assert done.returncode == 2, done.stderr
    assert '--params' in done.stderr and 'malformed.yaml' in done.stderr, done.stderr
    assert 'line 4' in done.stderr, done.stderr
    assert not bag.exists()
    assert 'Traceback' not in done.stderr


def test_a_params_file_nested_too_deeply_for_the_name_check_does_not_end_the_node(tmp_path):
    # rcl reads it; the node's own look at the names in it must not fail (a RecursionError).
    path = tmp_path / 'deep.yaml'
    path.write_text('/**:\n  ros__parameters:\n    nested: ' + '[' * 20000 + ']' * 20000 + '\n')
    log = tmp_path / 'controller.log'
    with open(log, 'w') as output:
        process = subprocess.Popen([sys.executable, '-m', 'rotor_impact_sim.nodes.controller',
                                    '--ros-args', '--params-file', str(path)],
                                   stdout=output, stderr=subprocess.STDOUT,
                                   env=isolated_environment())
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while ("mode 'schedule'" not in log.read_text() and process.poll() is None
               and time.monotonic() < deadline):
            time.sleep(0.1)
        try:  # the look at the names comes after that line: a failure ends the node
            process.wait(timeout=NAME_CHECK_TIME)
        except subprocess.TimeoutExpired:
            process.send_signal(signal.SIGINT)
        code = process.wait(timeout=START_TIMEOUT)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    text = log.read_text()
    assert "mode 'schedule'" in text and code == 0, text
    assert 'internal error' not in text and 'Traceback' not in text, text


@pytest.mark.parametrize('schedule', ['/nonexistent.yaml', 'FIFO'])
def test_the_twin_reads_the_controllers_schedule_file_before_it_starts_anything(tmp_path,
                                                                                schedule):
    if schedule == 'FIFO':
        schedule = str(tmp_path / 'schedule.yaml')
        os.mkfifo(schedule)
    bag = tmp_path / 'bag'
    done = subprocess.run([sys.executable, '-m', 'rotor_impact_sim.tools.twin', '--controller-set',
                           f'schedule_file={schedule}', '--bag', str(bag)],
                          env=isolated_environment(), capture_output=True, text=True,
                          timeout=START_TIMEOUT)
    assert done.returncode == 2, done.stderr
    assert f'schedule_file: {schedule}' in done.stderr, done.stderr
    assert not bag.exists() and '[twin] parameters' not in done.stdout  # nothing started
    assert 'Traceback' not in done.stderr
