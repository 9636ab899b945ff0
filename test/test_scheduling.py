"""core.scheduling: the decisions with a fake system-call layer, and the real calls here."""

import errno
import os
import subprocess
import sys
import threading

from hypothesis import given, strategies as st
import pytest
from rotor_impact_sim.core import scheduling
from rotor_impact_sim.core.scheduling import (apply, format_cores, LinuxSystemCalls,
                                              SCHED_FIFO, SCHED_OTHER, SCHED_RR,
                                              SchedulingError, SchedulingRequest,
                                              ThreadPolicy)
from rotor_impact_sim.interface.scheduling_parameters import DEFAULT_PRIORITIES, twin_priorities


class FakeSystem:
    """A process of `threads` threads; refuses what it is told to, as the kernel would."""

    def __init__(self, threads=(11, 12, 13), policy=(SCHED_OTHER, 0), refuse_policy=None,
                 refuse_lock=None, refuse_slice=None, refuse_affinity=None, cores=(0, 1)):
        self.policies = {thread: policy for thread in threads}
        self.slices = {}
        self.affinities = {thread: tuple(cores) for thread in threads}
        self.locked = None
        self.refuse_policy = refuse_policy
        self.refuse_lock = refuse_lock
        self.refuse_slice = refuse_slice
        self.refuse_affinity = refuse_affinity
        self.me = threads[0]
        self.cores = tuple(cores)
        self.calls = []

    def threads(self):
        return list(self.policies)

    def current_thread(self):
        return self.me

    def policy(self, thread):
        return self.policies[thread or self.me]

    def set_policy(self, thread, policy, priority):
        self.calls.append(('set_policy', thread, policy, priority))
        if self.refuse_policy is not None and policy != SCHED_OTHER:
            raise OSError(self.refuse_policy, os.strerror(self.refuse_policy))
        self.policies[thread or self.me] = (policy, priority)

    def request_time_slice(self, thread, seconds):
        self.calls.append(('slice', thread, seconds))
        if self.refuse_slice is not None:
            raise OSError(self.refuse_slice, os.strerror(self.refuse_slice))
        self.policies[thread] = (SCHED_OTHER, 0)
        self.slices[thread] = seconds

    def lock_memory(self, flags):
        if self.refuse_lock is not None:
            raise OSError(self.refuse_lock, os.strerror(self.refuse_lock))
        self.locked = flags

    def set_affinity(self, thread, cores):
        if self.refuse_affinity is not None or not set(cores) <= set(self.cores):
            raise OSError(errno.EINVAL, os.strerror(errno.EINVAL))
        self.affinities[thread] = tuple(sorted(cores))

    def affinity(self, thread):
        return self.affinities[thread]


def test_a_permitted_request_puts_every_thread_on_sched_fifo_and_locks_memory():
    system = FakeSystem()
    in_force = apply(SchedulingRequest(50), system)
    assert set(system.policies.values()) == {(SCHED_FIFO, 50)}
    assert system.locked == scheduling.MCL_CURRENT | scheduling.MCL_FUTURE | \
        scheduling.MCL_ONFAULT
    assert (in_force.policy, in_force.priority, in_force.memory_locked, in_force.origin) == \
        (SCHED_FIFO, 50, True, 'requested')
    assert not system.slices  # the slice request would demote the policy just set
    assert in_force.describe() == 'SCHED_FIFO priority 50, memory locked'
    assert [level for level, _ in in_force.notes] == ['info', 'info']


def test_without_permission_the_process_runs_on_ordinary_scheduling_with_one_warning():
    system = FakeSystem(refuse_policy=errno.EPERM)
    in_force = apply(SchedulingRequest(50), system)
    assert (in_force.policy, in_force.origin, in_force.memory_locked) == \
        (SCHED_OTHER, 'refused', False)
    assert set(system.policies.values()) == {(SCHED_OTHER, 0)}
    assert set(system.slices.values()) == {scheduling.REAL_TIME_SLICE}
    assert system.locked is None  # no point locking memory for ordinary scheduling
    warnings = [text for level, text in in_force.notes if level == 'warning']
    assert len(warnings) == 1
    assert 'Operation not permitted' in warnings[0]
    assert 'rtprio' in warnings[0] and 'limits.conf' in warnings[0]
    assert 'cap_sys_nice' in warnings[0]


def test_a_refusal_part_way_leaves_no_thread_real_time():
    system = FakeSystem(threads=(1, 2, 3))
    refused_at = {'count': 0}
    original = system.set_policy

    def refuse_the_third(thread, policy, priority):
        if policy == SCHED_FIFO:
            refused_at['count'] += 1
            if refused_at['count'] == 3:
                raise OSError(errno.EPERM, 'refused')
        original(thread, policy, priority)

    system.set_policy = refuse_the_third
    in_force = apply(SchedulingRequest(40), system)
    assert in_force.origin == 'refused'
    assert all(policy == SCHED_OTHER for policy, _ in system.policies.values())


def test_a_real_time_policy_set_from_outside_is_kept_and_said_so():
    system = FakeSystem(policy=(SCHED_RR, 30))
    in_force = apply(SchedulingRequest(50), system)
    assert set(system.policies.values()) == {(SCHED_RR, 30)}
    assert not system.slices and not [call for call in system.calls if call[0] == 'set_policy']
    assert (in_force.policy, in_force.priority, in_force.origin) == (SCHED_RR, 30, 'outside')
    assert in_force.memory_locked
    assert 'set from outside' in in_force.notes[0][1]
    assert 'realtime_priority 50 not applied' in in_force.notes[0][1]


def test_priority_zero_keeps_a_policy_from_outside_too():
    system = FakeSystem(policy=(SCHED_FIFO, 20))
    in_force = apply(SchedulingRequest(0), system)
    assert set(system.policies.values()) == {(SCHED_FIFO, 20)}
    assert in_force.origin == 'outside'


def test_priority_zero_is_ordinary_scheduling_with_the_short_slice():
    system = FakeSystem()
    in_force = apply(SchedulingRequest(0, lock_memory=True), system)
    assert (in_force.policy, in_force.origin, in_force.memory_locked) == \
        (SCHED_OTHER, 'ordinary', False)
    assert set(system.slices) == {11, 12, 13}


def test_where_the_slice_cannot_be_requested_the_note_says_why():
    in_force = apply(SchedulingRequest(0), FakeSystem(refuse_slice=errno.ENOSYS))
    assert in_force.notes[-1][0] == 'info'
    assert 'not requested' in in_force.notes[-1][1]


def test_memory_that_cannot_be_locked_is_a_warning_and_real_time_stays():
    system = FakeSystem(refuse_lock=errno.ENOMEM)
    in_force = apply(SchedulingRequest(50), system)
    assert (in_force.policy, in_force.memory_locked) == (SCHED_FIFO, False)
    warning = [text for level, text in in_force.notes if level == 'warning']
    assert len(warning) == 1 and 'memlock' in warning[0]


def test_lock_memory_false_locks_nothing():
    system = FakeSystem()
    assert not apply(SchedulingRequest(50, lock_memory=False), system).memory_locked
    assert system.locked is None


def test_affinity_pins_every_thread_and_an_offline_core_is_a_warning():
    system = FakeSystem(cores=(0, 1, 2, 3))
    in_force = apply(SchedulingRequest(0, cpu_affinity=(1, 3)), system)
    assert set(system.affinities.values()) == {(1, 3)}
    assert in_force.cpu_affinity == (1, 3)
    system = FakeSystem(cores=(0, 1))
    in_force = apply(SchedulingRequest(0, cpu_affinity=(7,)), system)
    assert in_force.cpu_affinity == (0, 1)
    assert any(level == 'warning' and 'cpu_affinity 7 not applied' in text
               for level, text in in_force.notes)


@pytest.mark.parametrize('request_arguments, message', [
    ((100,), 'realtime_priority must be 0'), ((-1,), 'realtime_priority must be 0'),
    ((True,), 'realtime_priority must be 0'), ((50.0,), 'realtime_priority must be 0'),
    ((0, True, (-1,)), 'cpu_affinity must list'), ((0, True, (1, 1)), 'names a core twice')])
def test_requests_that_cannot_be_right_are_refused_by_name(request_arguments, message):
    with pytest.raises(SchedulingError, match=message):
        SchedulingRequest(*request_arguments)


@given(st.lists(st.integers(0, 200), unique=True, max_size=30))
def test_core_lists_are_written_as_ranges_that_read_back(cores):
    text = format_cores(cores)
    read = set()
    for part in filter(None, text.split(',')):
        low, _, high = part.partition('-')
        read |= set(range(int(low), int(high or low) + 1))
    assert read == set(cores)


def test_the_default_priorities_put_the_simulator_first_and_the_twin_keeps_the_order():
    assert DEFAULT_PRIORITIES['simulator'] > DEFAULT_PRIORITIES['controller'] > \
        DEFAULT_PRIORITIES['recorder'] >= 1
    assert twin_priorities(80) == {'simulator': 80, 'controller': 75, 'recorder': 70}
    assert twin_priorities(3) == {'simulator': 3, 'controller': 1, 'recorder': 1}
    assert set(twin_priorities(0).values()) == {0}


def test_a_thread_leaves_real_time_while_unpaced_and_comes_back():
    system = FakeSystem()
    in_force = apply(SchedulingRequest(50), system)
    policy = ThreadPolicy('simulation', in_force, system)
    assert 'ordinary scheduling' in policy.ordinary()
    assert system.policies[system.me] == (SCHED_OTHER, 0)
    assert policy.ordinary() is None  # once
    assert 'back to SCHED_FIFO priority 50' in policy.restore()
    assert system.policies[system.me] == (SCHED_FIFO, 50)
    assert policy.restore() is None


def test_an_ordinary_process_has_nothing_to_leave():
    system = FakeSystem()
    policy = ThreadPolicy('simulation', apply(SchedulingRequest(0), system), system)
    assert policy.ordinary() is None and policy.restore() is None


# --- the real system calls on this machine -------------------------------------------------
def _can_use_sched_fifo():
    try:
        os.sched_setscheduler(0, SCHED_OTHER, os.sched_param(0))
    except OSError:
        return False
    return os.geteuid() == 0


def test_the_time_slice_reaches_the_thread_and_its_new_threads():
    if scheduling.SCHED_SETATTR.get(scheduling.platform.machine()) is None:
        pytest.skip('sched_setattr is not known on this machine')
    seen = {}

    def slice_ns(thread_id):
        try:
            with open(f'/proc/self/task/{thread_id}/sched') as lines:
                for line in lines:
                    if line.startswith('se.slice'):
                        return int(line.split(':')[1])
        except OSError:
            return None
        return None

    def asking():
        system = LinuxSystemCalls()
        system.request_time_slice(0, 2.5e-4)
        seen['own'] = slice_ns(threading.get_native_id())
        child = threading.Thread(target=lambda: seen.update(
            child=slice_ns(threading.get_native_id())))
        child.start()
        child.join()

    thread = threading.Thread(target=asking)
    thread.start()
    thread.join()
    if seen['own'] is None:
        pytest.skip('this kernel does not show se.slice')
    assert seen['own'] == seen['child'] == 250_000


SCHEDULE_IN_A_CHILD = """
import json, os
from rotor_impact_sim.core import scheduling
in_force = scheduling.apply(scheduling.SchedulingRequest(int(os.environ['PRIORITY'])))
policies = {int(t): os.sched_getscheduler(int(t)) for t in os.listdir('/proc/self/task')}
print(json.dumps({'origin': in_force.origin, 'policy': in_force.policy,
                  'locked': in_force.memory_locked, 'policies': sorted(set(policies.values())),
                  'notes': in_force.notes}))
"""


def _schedule_in_child(priority, prefix=()):
    import json
    result = subprocess.run([*prefix, sys.executable, '-c', SCHEDULE_IN_A_CHILD],
                            capture_output=True, text=True, timeout=60,
                            env={**os.environ, 'PRIORITY': str(priority)})
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_a_real_process_gets_sched_fifo_where_it_may():
    if not _can_use_sched_fifo():
        pytest.skip('SCHED_FIFO is not permitted to this user (the tests run as root in CI)')
    outcome = _schedule_in_child(10)
    assert outcome['origin'] == 'requested'
    assert outcome['policies'] == [SCHED_FIFO]
    assert outcome['locked']


def test_a_real_process_without_cap_sys_nice_falls_back_with_the_warning():
    if os.geteuid() != 0 or not _which('setpriv'):
        pytest.skip('needs root and setpriv to drop the capability in a child')
    outcome = _schedule_in_child(10, ('setpriv', '--bounding-set', '-sys_nice,-ipc_lock',
                                      '--inh-caps', '-sys_nice,-ipc_lock'))
    assert outcome['origin'] == 'refused'
    assert outcome['policies'] == [SCHED_OTHER]
    assert any('not permitted' in text for level, text in outcome['notes'])


def test_a_real_process_under_chrt_keeps_its_policy():
    if not _can_use_sched_fifo() or not _which('chrt'):
        pytest.skip('needs SCHED_FIFO permission and chrt')
    outcome = _schedule_in_child(50, ('chrt', '-f', '7'))
    assert outcome['origin'] == 'outside'
    assert outcome['policies'] == [SCHED_FIFO]


def _which(command):
    from shutil import which
    return which(command) is not None


# --- a node process ---------------------------------------------------------------------------
def _node_threads_policies(prefix=(), parameters=()):
    """Start the simulator under prefix; its threads' (policy, priority) while it runs, log."""
    import time
    from rotor_impact_sim.core.processes import isolated_environment
    argv = [*prefix, sys.executable, '-m', 'rotor_impact_sim.nodes.simulator', '--ros-args',
            '-r', '__ns:=/scheduling_test', '-p', 'duration:=30.0', '-p', 'scene_rate:=0.0',
            *[item for name, value in parameters for item in ('-p', f'{name}:={value}')]]
    process = subprocess.Popen(argv, env=isolated_environment(), stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    try:
        log = []
        deadline = time.monotonic() + 120.0
        while not any('running:' in line for line in log):  # scheduled before it says so
            assert process.poll() is None, ''.join(log) + process.stderr.read()
            assert time.monotonic() < deadline, ''.join(log)
            log.append(process.stderr.readline())
        policies = set()
        for task in os.listdir(f'/proc/{process.pid}/task'):
            try:
                policies.add((os.sched_getscheduler(int(task)),
                              os.sched_getparam(int(task)).sched_priority))
            except OSError:
                pass  # a thread that ended meanwhile
        return policies, ''.join(log)
    finally:
        process.terminate()
        process.wait(timeout=30)


def test_a_node_started_under_chrt_keeps_sched_fifo_while_it_runs():
    if not _can_use_sched_fifo() or not _which('chrt'):
        pytest.skip('needs SCHED_FIFO permission and chrt (the tests run as root in CI)')
    policies, log = _node_threads_policies(('chrt', '-f', '12'))
    assert policies == {(SCHED_FIFO, 12)}, log
    assert 'SCHED_FIFO priority 12 was set from outside' in log


def test_a_node_runs_every_thread_at_its_real_time_priority_by_default():
    if not _can_use_sched_fifo():
        pytest.skip('SCHED_FIFO is not permitted to this user (the tests run as root in CI)')
    policies, log = _node_threads_policies()
    assert policies == {(SCHED_FIFO, DEFAULT_PRIORITIES['simulator'])}, log


def test_a_node_without_the_privilege_runs_on_ordinary_scheduling_and_says_how_to_permit_it():
    if os.geteuid() != 0 or not _which('setpriv'):
        pytest.skip('needs root and setpriv to drop the capability for a child')
    policies, log = _node_threads_policies(('setpriv', '--bounding-set', '-sys_nice,-ipc_lock',
                                            '--inh-caps', '-sys_nice,-ipc_lock'))
    assert {policy for policy, _ in policies} == {SCHED_OTHER}, log
    assert 'not permitted' in log and 'limits.conf' in log
