"""Starting and stopping the package's nodes as child processes (benchmarks, tools).

No child outlives the process that started it: every child the package starts goes through
spawn(), which has the kernel signal the child when its parent ends, however it ends (SIGTERM,
SIGHUP, SIGKILL, a crash), so that nothing is left re-parented to PID 1. The kernel ties that
to the thread that started the child: start children from the main thread.

Unless the environment says otherwise, DDS is kept on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in a domain of this run's own, for the children and
for this process alike, so that a benchmark cannot cross-talk with anything else running.
"""

import ctypes
import os
import random
import signal
import subprocess
import sys
from typing import Any, Callable, Mapping, Optional, Sequence

PR_SET_PDEATHSIG = 1  # Linux prctl option: signal this process when its parent ends


def _load_prctl() -> Optional[Callable[..., int]]:
    """Return libc's prctl, resolved now: a child after fork must not load libraries."""
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None  # not Linux: the children are still stopped on a normal end


_PRCTL = _load_prctl()


def die_with_parent(parent: int, signum: int = signal.SIGTERM) -> None:
    """Have the kernel send signum to this process when its parent (pid) ends (Linux).

    Meant for a child between fork and exec (a Popen preexec_fn). If the parent has already
    ended, the request would never fire, so the child ends at once instead. Only getppid,
    prctl and kill run here: nothing that takes a lock another thread of the parent held at
    the fork.
    """
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, int(signum))
    if os.getppid() != parent:
        os.kill(os.getpid(), signum)


def spawn(argv: Sequence[str], death_signal: int = signal.SIGTERM,
          before_exec: Optional[Callable[[], None]] = None,
          **options: Any) -> subprocess.Popen[Any]:
    """Start argv as subprocess.Popen(argv, **options) does; death_signal ends it with us.

    SIGTERM gives a node its clean end; SIGKILL suits a child with nothing to save.
    before_exec, if given, also runs in the child between fork and exec, after the
    parent-death request: like any preexec_fn it must not take locks.
    """
    parent = os.getpid()

    def prepare() -> None:
        die_with_parent(parent, death_signal)
        if before_exec is not None:
            before_exec()
    return subprocess.Popen(argv, preexec_fn=prepare, **options)


def isolated_environment() -> dict[str, str]:
    """Return the environment for node processes; also applies the DDS isolation here."""
    environment = dict(os.environ)
    environment.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    environment.setdefault('ROS_DOMAIN_ID', str(random.randint(1, 100)))
    for name in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID'):
        os.environ[name] = environment[name]
    return environment


def start_node(module: str, parameters: Mapping[str, object], namespace: Optional[str] = None,
               environment: Optional[Mapping[str, str]] = None) -> subprocess.Popen[str]:
    """Start `python -m module --ros-args ...` with parameters {name: value}; stderr piped."""
    argv = [sys.executable, '-m', module, '--ros-args']
    if namespace:
        argv += ['-r', f'__ns:={namespace}']
    for name, value in parameters.items():
        argv += ['-p', f'{name}:={value}']
    return spawn(argv, env=environment or isolated_environment(), stdout=subprocess.DEVNULL,
                 stderr=subprocess.PIPE, text=True)


def stop_node(process: subprocess.Popen[Any], signum: int = signal.SIGINT,
              timeout: float = 15.0) -> int:
    """Signal a node process (SIGINT: a clean end), kill it after timeout [s]; exit code."""
    if process.poll() is None:
        process.send_signal(signum)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode
