"""Test-session helpers: ROS 2 isolation for every test that starts DDS participants.

Each pytest session takes a ROS domain id of its own (0-101) and restricts discovery to this
machine, so parallel test runs or leftover processes cannot cross-talk. The id is reserved with
an advisory lock on a file in the temp directory, held for the whole session; child processes
inherit the environment variables.
"""

import fcntl
import os
from pathlib import Path
import random
import signal
import tempfile

from hypothesis import is_hypothesis_test, settings
import pytest

# A long property run by hand: HYPOTHESIS_PROFILE=fuzz ./scripts/run_tests.sh [test files]
# runs only the property tests, without the per-test time limit (FUZZ_EXAMPLES: examples per
# property, 20 000 unless set).
settings.register_profile('fuzz', max_examples=int(os.environ.get('FUZZ_EXAMPLES', 20_000)),
                          deadline=None)
if os.environ.get('HYPOTHESIS_PROFILE'):
    settings.load_profile(os.environ['HYPOTHESIS_PROFILE'])
FUZZING = os.environ.get('HYPOTHESIS_PROFILE') == 'fuzz'

# A suite started in the background of a non-interactive shell inherits SIGINT ignored, and so
# would every program a test starts (Python keeps an ignored SIGINT ignored): the tests of
# Ctrl-C would see it ignored. A handler of our own is reset to the default in every child.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

ROS_DOMAIN_IDS = range(0, 102)  # the ids DDS maps to ports safely on every platform
_LOCK_DIRECTORY = Path(tempfile.gettempdir()) / 'rotor_impact_sim_ros_domains'


def _reserve_domain_id():
    """Lock a free domain id; return (id, open lock file kept for the session)."""
    _LOCK_DIRECTORY.mkdir(exist_ok=True)
    candidates = list(ROS_DOMAIN_IDS)
    random.shuffle(candidates)
    for domain_id in candidates:
        lock_file = open(_LOCK_DIRECTORY / f'{domain_id}.lock', 'w')
        try:
            fcntl.flock(lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock_file.close()
            continue
        return domain_id, lock_file
    raise RuntimeError(f'all ROS domain ids are locked in {_LOCK_DIRECTORY}')


def pytest_collection_modifyitems(config, items):
    """Under the fuzz profile, keep only the property tests, and give them all the time needed."""
    if not FUZZING:
        return
    properties = [item for item in items if is_hypothesis_test(getattr(item, 'obj', None))]
    config.hook.pytest_deselected(items=[item for item in items if item not in properties])
    items[:] = properties
    for item in properties:
        item.add_marker(pytest.mark.timeout(0))


@pytest.fixture(scope='session', autouse=True)
def ros_isolation():
    """Give this session its own ROS_DOMAIN_ID and localhost-only discovery.

    Set in os.environ before any test calls rclpy.init, and inherited by subprocesses.
    Yields the domain id.
    """
    domain_id, lock_file = _reserve_domain_id()
    saved = {name: os.environ.get(name)
             for name in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS')}
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_STATIC_PEERS', None)
    try:
        yield domain_id
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        lock_file.close()
