"""CPU time and resident memory of running processes and their threads, read from Linux /proc.

What the benchmarks measure a process by: the twin's nodes, the Foxglove relay, a simulator run
alone. A process that has gone reads as 0.
"""

import os
from pathlib import Path

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')  # /proc's unit of CPU time: ticks per second


def cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] of a process so far (0 once it has gone)."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return 0.0
    fields = text[text.rindex(')') + 2:].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime, stime


def thread_cpu_seconds(pid: int) -> dict:
    """{thread id: (its name, user + system CPU time [s])} of a process's threads so far."""
    threads = {}
    for task in Path(f'/proc/{pid}/task').glob('*'):
        try:
            text = (task / 'stat').read_text()
        except OSError:
            continue
        fields = text[text.rindex(')') + 2:].split()
        threads[task.name] = (text[text.index('(') + 1:text.rindex(')')],
                              (int(fields[11]) + int(fields[12])) / CLOCK_TICKS)
    return threads


def descendants(pid: int) -> list:
    """Return the pids of a process and of all that descend from it (Linux /proc)."""
    found, queue = [], [pid]
    while queue:
        current = queue.pop()
        found.append(current)
        for task in Path(f'/proc/{current}/task').glob('*/children'):
            try:
                queue += [int(child) for child in task.read_text().split()]
            except OSError:
                pass
    return found


def resident_memory(pid: int) -> float:
    """Return the resident memory (VmRSS) [bytes] of a process, 0 once it has gone."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    return 0.0
