"""Starting and stopping the package's nodes as child processes (benchmarks, tools).

Unless the environment says otherwise, DDS is kept on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in a domain of this run's own, for the children and
for this process alike, so that a benchmark cannot cross-talk with anything else running.
"""

import os
import random
import signal
import subprocess
import sys


def isolated_environment():
    """Return the environment for node processes; also applies the DDS isolation here."""
    environment = dict(os.environ)
    environment.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    environment.setdefault('ROS_DOMAIN_ID', str(random.randint(1, 100)))
    for name in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID'):
        os.environ[name] = environment[name]
    return environment


def start_node(module, parameters, namespace=None, environment=None):
    """Start `python -m module --ros-args ...` with parameters {name: value}; stderr piped."""
    argv = [sys.executable, '-m', module, '--ros-args']
    if namespace:
        argv += ['-r', f'__ns:={namespace}']
    for name, value in parameters.items():
        argv += ['-p', f'{name}:={value}']
    return subprocess.Popen(argv, env=environment or isolated_environment(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def stop_node(process, signum=signal.SIGINT, timeout=15.0):
    """Signal a node process (SIGINT: a clean end), kill it after timeout [s]; exit code."""
    if process.poll() is None:
        process.send_signal(signum)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode
