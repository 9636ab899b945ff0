"""How a node process is scheduled: real-time (SCHED_FIFO) when permitted, else a short slice.

What ROS 2's real-time stack does (ros2_control's controller_manager, realtime_tools), for a
whole process: every thread, the middleware's included, because a Python thread that waits for
the interpreter lock held by an ordinary thread is only as prompt as that thread.

- realtime_priority 1-99: SCHED_FIFO at that priority. Where the process may not (EPERM: no
  rtprio in limits.conf, no CAP_SYS_NICE), one warning line says how to permit it, and the
  process runs on with ordinary scheduling; it never fails for lack of privileges.
- realtime_priority 0, or the fallback: ordinary scheduling (SCHED_OTHER) with a request for a
  short time slice (REAL_TIME_SLICE), which Linux's EEVDF scheduler (6.12 and later) honours
  without privileges by waking the thread earlier beside CPU-bound work.
- A real-time policy set from outside (`chrt`, a systemd unit's CPUSchedulingPolicy=) is kept
  as it is, and said so: nothing here ever demotes it.
- lock_memory: mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) once a real-time policy is in
  force, so that no page the process has touched is paged out under it. MCL_ONFAULT locks pages
  as they are first touched instead of faulting in every mapping at once, which would make
  each thread's whole stack and every mapped library resident.
- cpu_affinity: the cores every thread may run on (empty: any), for machines with isolated
  cores.

Safety: a SCHED_FIFO thread that never sleeps takes a whole core from everything else (this
kernel has no real-time throttling), so only paced work may run real-time. `ThreadPolicy` lets
a thread that stops being paced (the simulator at real_time_factor 0) drop to ordinary
scheduling and come back.

Every system call goes through a `SystemCalls` object, so that the decisions are tested with a
fake one; `LinuxSystemCalls` is the real one.
"""

import ctypes
from dataclasses import dataclass, field
import errno
import os
import platform
import sys
from typing import Iterable, List, Optional, Protocol, Sequence, Tuple

# sched_setattr's syscall number, where this module knows it
SCHED_SETATTR = {'x86_64': 314, 'aarch64': 274}
SCHED_OTHER = 0
SCHED_FIFO = 1
SCHED_RR = 2
SCHED_BATCH = 3
SCHED_IDLE = 5
SCHED_DEADLINE = 6
POLICY_NAMES = {SCHED_OTHER: 'SCHED_OTHER', SCHED_FIFO: 'SCHED_FIFO', SCHED_RR: 'SCHED_RR',
                SCHED_BATCH: 'SCHED_BATCH', SCHED_IDLE: 'SCHED_IDLE',
                SCHED_DEADLINE: 'SCHED_DEADLINE'}
REAL_TIME_POLICIES = (SCHED_FIFO, SCHED_RR, SCHED_DEADLINE)
LOWEST_PRIORITY, HIGHEST_PRIORITY = 1, 99  # SCHED_FIFO's range on Linux
REAL_TIME_SLICE = 1e-4  # s, what ordinary scheduling asks for: a tenth of a 1-kHz tick
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
# What to do where real-time scheduling is refused: the limits.conf recipe of ros2_control's
# documentation, or the capability, or the systemd unit's settings.
PERMIT_HINT = ('to permit it, give the user rtprio and memlock in /etc/security/limits.conf '
               "('@realtime - rtprio 99' and '@realtime - memlock unlimited', the user in "
               'group realtime, then log in again), or the interpreter cap_sys_nice '
               "('setcap cap_sys_nice,cap_ipc_lock+ep'), or a systemd unit "
               'LimitRTPRIO=99 and LimitMEMLOCK=infinity')


class SchedulingError(ValueError):
    """A scheduling request that cannot be right on any machine (a priority out of range)."""


class _SchedAttr(ctypes.Structure):
    """struct sched_attr (include/uapi/linux/sched/types.h), version 1 (48 bytes)."""

    _fields_ = [('size', ctypes.c_uint32), ('sched_policy', ctypes.c_uint32),
                ('sched_flags', ctypes.c_uint64), ('sched_nice', ctypes.c_int32),
                ('sched_priority', ctypes.c_uint32), ('sched_runtime', ctypes.c_uint64),
                ('sched_deadline', ctypes.c_uint64), ('sched_period', ctypes.c_uint64),
                ('sched_util_min', ctypes.c_uint32), ('sched_util_max', ctypes.c_uint32)]


class SystemCalls(Protocol):
    """What the scheduling decisions need from the system; thread ids are kernel tids."""

    def threads(self) -> List[int]:
        """Return the ids of the calling process's threads."""

    def current_thread(self) -> int:
        """Return the id of the calling thread."""

    def policy(self, thread: int) -> Tuple[int, int]:
        """(policy, priority) of a thread."""

    def set_policy(self, thread: int, policy: int, priority: int) -> None:
        """sched_setscheduler; OSError (EPERM, ...) if refused."""

    def request_time_slice(self, thread: int, seconds: float) -> None:
        """sched_setattr with SCHED_OTHER, the thread's nice value and a slice; OSError."""

    def lock_memory(self, flags: int) -> None:
        """mlockall(flags); OSError if refused."""

    def set_affinity(self, thread: int, cores: Iterable[int]) -> None:
        """sched_setaffinity; OSError if refused (EINVAL: no such core online)."""

    def affinity(self, thread: int) -> Tuple[int, ...]:
        """Return the cores a thread may run on."""


class LinuxSystemCalls:
    """The real SystemCalls, on Linux; elsewhere every call is refused with ENOSYS."""

    def __init__(self) -> None:
        self._libc = ctypes.CDLL(None, use_errno=True)

    def threads(self) -> List[int]:
        """Thread ids from /proc/self/task."""
        try:
            return sorted(int(name) for name in os.listdir('/proc/self/task'))
        except OSError:
            return [self.current_thread()]

    def current_thread(self) -> int:
        """Return the calling thread's kernel id."""
        import threading
        return threading.get_native_id()

    def policy(self, thread: int) -> Tuple[int, int]:
        """(policy, priority) of a thread; the flag SCHED_RESET_ON_FORK is left out."""
        policy = os.sched_getscheduler(thread) & ~0x40000000
        return policy, os.sched_getparam(thread).sched_priority

    def set_policy(self, thread: int, policy: int, priority: int) -> None:
        """sched_setscheduler(thread, policy, priority)."""
        os.sched_setscheduler(thread, policy, os.sched_param(priority))

    def request_time_slice(self, thread: int, seconds: float) -> None:
        """sched_setattr(thread, SCHED_OTHER, nice kept, sched_runtime = seconds)."""
        number = SCHED_SETATTR.get(platform.machine())
        if not sys.platform.startswith('linux') or number is None:
            raise OSError(errno.ENOSYS, f'no sched_setattr on {sys.platform} '
                          f'{platform.machine()}')
        attributes = _SchedAttr(size=ctypes.sizeof(_SchedAttr), sched_policy=SCHED_OTHER,
                                sched_nice=os.getpriority(os.PRIO_PROCESS, thread),
                                sched_runtime=int(seconds * 1e9))
        if self._libc.syscall(number, thread, ctypes.byref(attributes), 0) != 0:
            code = ctypes.get_errno()
            raise OSError(code, f'sched_setattr refused: {os.strerror(code)}')

    def lock_memory(self, flags: int) -> None:
        """mlockall(flags)."""
        if self._libc.mlockall(flags) != 0:
            code = ctypes.get_errno()
            raise OSError(code, os.strerror(code))

    def set_affinity(self, thread: int, cores: Iterable[int]) -> None:
        """sched_setaffinity(thread, cores)."""
        os.sched_setaffinity(thread, set(cores))

    def affinity(self, thread: int) -> Tuple[int, ...]:
        """Return the cores the thread may run on (sched_getaffinity), sorted."""
        return tuple(sorted(os.sched_getaffinity(thread)))


@dataclass(frozen=True)
class SchedulingRequest:
    """What a node asks for; validated on creation (SchedulingError names the problem).

    realtime_priority: SCHED_FIFO priority 1-99, 0 = ordinary scheduling;
    lock_memory: mlockall once real-time is in force;
    cpu_affinity: the cores to run on, empty = any.
    """

    realtime_priority: int = 0
    lock_memory: bool = True
    cpu_affinity: Tuple[int, ...] = ()

    def __post_init__(self) -> None:
        priority = self.realtime_priority
        if isinstance(priority, bool) or not isinstance(priority, int) or not (
                priority == 0 or LOWEST_PRIORITY <= priority <= HIGHEST_PRIORITY):
            raise SchedulingError(
                f'realtime_priority must be 0 (ordinary scheduling) or a SCHED_FIFO priority '
                f'{LOWEST_PRIORITY}-{HIGHEST_PRIORITY}, got {priority!r}')
        cores = tuple(self.cpu_affinity)
        if any(isinstance(core, bool) or not isinstance(core, int) or core < 0
               for core in cores):
            raise SchedulingError(f'cpu_affinity must list core numbers >= 0, got '
                                  f'{list(cores)!r}')
        if len(set(cores)) != len(cores):
            raise SchedulingError(f'cpu_affinity names a core twice: {list(cores)!r}')
        object.__setattr__(self, 'cpu_affinity', cores)


@dataclass(frozen=True)
class SchedulingInForce:
    """What a process runs with after `apply`, and the lines to log about it.

    origin: 'requested' (the real-time policy asked for), 'outside' (a real-time policy
    set before the process started, kept), 'ordinary' (realtime_priority 0) or 'refused'
    (real-time asked for and not permitted: ordinary scheduling).
    notes: (level, text) pairs, level 'info' or 'warning', in the order they happened.
    """

    policy: int
    priority: int
    memory_locked: bool
    cpu_affinity: Tuple[int, ...]  # () where none was asked for: any core
    origin: str
    notes: Tuple[Tuple[str, str], ...] = field(default=())

    @property
    def real_time(self) -> bool:
        """True if the process runs with a real-time policy."""
        return self.policy in REAL_TIME_POLICIES

    def describe(self) -> str:
        """One phrase: 'SCHED_FIFO priority 50, memory locked, cores 0-1'."""
        text = POLICY_NAMES.get(self.policy, f'policy {self.policy}')
        if self.real_time:
            text += f' priority {self.priority}'
        else:
            text += f' with a {REAL_TIME_SLICE * 1e6:.0f}-us time slice requested'
        text += ', memory locked' if self.memory_locked else ', memory not locked'
        if self.cpu_affinity:
            text += f', cores {format_cores(self.cpu_affinity)}'
        return text

    def diagnostics(self) -> dict[str, str | int | bool]:
        """Key values for a node's diagnostics."""
        return {'scheduling_policy': POLICY_NAMES.get(self.policy, str(self.policy)),
                'realtime_priority': self.priority,
                'scheduling_origin': self.origin,
                'memory_locked': self.memory_locked,
                'cpu_affinity': format_cores(self.cpu_affinity) or 'any'}


def format_cores(cores: Sequence[int]) -> str:
    """'0-2,5' for (0, 1, 2, 5); '' for none."""
    ranges: list[list[int]] = []
    ordered = sorted(cores)
    for core in ordered:
        if ranges and core == ranges[-1][1] + 1:
            ranges[-1][1] = core
        else:
            ranges.append([core, core])
    return ','.join(f'{low}' if low == high else f'{low}-{high}' for low, high in ranges)


def apply(request: SchedulingRequest, system: Optional[SystemCalls] = None
          ) -> SchedulingInForce:
    """Schedule every thread of the calling process as `request` says; what is in force.

    Never raises for lack of privileges: what could not be had is a warning in the notes and
    ordinary scheduling. Threads made later inherit the calling thread's policy.
    """
    system = system or LinuxSystemCalls()
    notes: List[Tuple[str, str]] = []
    threads = system.threads()
    me = system.current_thread()
    affinity = _apply_affinity(system, threads, me, request.cpu_affinity, notes)
    policy, priority = system.policy(me)
    if policy in REAL_TIME_POLICIES:
        origin = 'outside'
        asked = (f'realtime_priority {request.realtime_priority} not applied'
                 if request.realtime_priority else 'kept although realtime_priority is 0')
        notes.append(('info', f'{POLICY_NAMES.get(policy, policy)} priority {priority} was set '
                      f'from outside (chrt, systemd) and is kept: {asked}'))
    elif request.realtime_priority:
        refused = _set_real_time(system, threads, request.realtime_priority)
        if refused is None:
            origin, policy, priority = 'requested', SCHED_FIFO, request.realtime_priority
            notes.append(('info', f'SCHED_FIFO priority {priority} for all '
                          f'{len(threads)} threads'))
        else:
            origin = 'refused'
            notes.append(('warning', f'real-time scheduling (SCHED_FIFO priority '
                          f'{request.realtime_priority}) not permitted: {refused}; running '
                          f'with ordinary scheduling; {PERMIT_HINT}'))
    else:
        origin = 'ordinary'
    if origin in ('ordinary', 'refused'):
        policy, priority = SCHED_OTHER, 0
        notes.append(_request_slices(system, threads))
    locked = False
    if request.lock_memory and origin in ('requested', 'outside'):
        try:
            system.lock_memory(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)
            locked = True
            notes.append(('info', 'memory locked (mlockall, pages locked as they are '
                          'touched)'))
        except OSError as error:
            notes.append(('warning', f'memory not locked: mlockall refused '
                          f'({os.strerror(error.errno) if error.errno else error}); '
                          'running on unlocked; give the user memlock in limits.conf '
                          "('@realtime - memlock unlimited') or LimitMEMLOCK=infinity"))
    return SchedulingInForce(policy, priority, locked, affinity, origin, tuple(notes))


def _set_real_time(system: SystemCalls, threads: Sequence[int], priority: int
                   ) -> Optional[str]:
    """SCHED_FIFO for every thread; None, or why not (and every thread left as it was)."""
    done: list[tuple[int, tuple[int, int]]] = []
    for thread in threads:
        try:
            before = system.policy(thread)
            system.set_policy(thread, SCHED_FIFO, priority)
        except ProcessLookupError:
            continue  # the thread ended meanwhile
        except OSError as error:
            for earlier, (policy, old_priority) in done:
                try:
                    system.set_policy(earlier, policy, old_priority)
                except OSError:
                    pass
            return (f'sched_setscheduler: {os.strerror(error.errno)}' if error.errno
                    else str(error))
        done.append((thread, before))
    return None


def _request_slices(system: SystemCalls, threads: Sequence[int]) -> Tuple[str, str]:
    """Ask for REAL_TIME_SLICE for every thread; the note that says what came of it."""
    for thread in threads:
        try:
            system.request_time_slice(thread, REAL_TIME_SLICE)
        except ProcessLookupError:
            continue
        except OSError as error:
            return ('info', f'ordinary scheduling; the short time slice was not requested: '
                    f'{error.strerror or error}')
    return ('info', f'ordinary scheduling with a {REAL_TIME_SLICE * 1e6:.0f}-us time slice '
            'requested')


def _apply_affinity(system: SystemCalls, threads: Sequence[int], me: int,
                    cores: Tuple[int, ...], notes: List[Tuple[str, str]]) -> Tuple[int, ...]:
    """Pin every thread to cores, if any are asked for; the cores then in force, or ()."""
    if not cores:
        return ()
    try:
        for thread in threads:
            try:
                system.set_affinity(thread, cores)
            except ProcessLookupError:
                continue
        notes.append(('info', f'every thread on cores {format_cores(cores)}'))
    except OSError as error:
        notes.append(('warning', f'cpu_affinity {format_cores(cores)} not applied: '
                      f'{error.strerror or error} (cores allowed: '
                      f'{format_cores(system.affinity(me))})'))
    return system.affinity(me)


class ThreadPolicy:
    """Let the calling thread leave the process's real-time policy while it is not paced.

    ordinary(): SCHED_OTHER for the calling thread, if the process runs real-time;
    restore(): back to the process's policy. Each returns a note for the log, or None when
    nothing changed.
    """

    def __init__(self, name: str, in_force: SchedulingInForce,
                 system: Optional[SystemCalls] = None) -> None:
        self._name = name
        self._in_force = in_force
        self._system = system or LinuxSystemCalls()
        self._demoted = False

    def ordinary(self) -> Optional[str]:
        """Leave the real-time policy (unpaced work must never run real-time)."""
        if not self._in_force.real_time or self._demoted:
            return None
        self._system.set_policy(0, SCHED_OTHER, 0)
        self._demoted = True
        return (f'thread {self._name!r} runs with ordinary scheduling while it is not paced '
                '(a real-time thread that never sleeps would take a whole core)')

    def restore(self) -> Optional[str]:
        """Go back to the real-time policy of the process."""
        if not self._demoted:
            return None
        self._demoted = False
        try:
            self._system.set_policy(0, self._in_force.policy, self._in_force.priority)
        except OSError as error:
            return (f'thread {self._name!r} could not return to '
                    f'{POLICY_NAMES.get(self._in_force.policy)}: {error.strerror or error}')
        return (f'thread {self._name!r} is paced again: back to '
                f'{POLICY_NAMES.get(self._in_force.policy)} priority {self._in_force.priority}')
