"""What the benches that time node processes share: a process's CPU time and wake-ups so far."""

import os


def _task_sum(pid: int, name: str, value) -> int:
    """The sum of ``value(text)`` over /proc/<pid>/task/*/<name> (every thread of a process; a thread that
    ended meanwhile counts 0), 0 if the process is gone."""
    total = 0
    try:
        tasks = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return 0
    for task in tasks:
        try:
            with open(f'/proc/{pid}/task/{task}/{name}') as fh:
                total += value(fh.read())
        except (OSError, ValueError, IndexError):
            pass
    return total


def cpu_ns(pid: int) -> int:
    """CPU time (ns) of every thread of a process so far (/proc/<pid>/task/*/schedstat), 0 if gone."""
    return _task_sum(pid, 'schedstat', lambda text: int(text.split()[0]))


def main_thread_cpu_ns(pid: int) -> int:
    """CPU time (ns) of a process's main thread so far (the one whose id is the pid: a node's executor), 0 if gone."""
    try:
        with open(f'/proc/{pid}/task/{pid}/schedstat') as fh:
            return int(fh.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 0


def _voluntary_switches(status: str) -> int:
    for line in status.splitlines():
        if line.startswith('voluntary_ctxt_switches:'):
            return int(line.split()[1])
    return 0


def context_switches(pid: int) -> int:
    """Voluntary context switches (a thread blocked: one per wake-up) of every thread of a process so
    far (/proc/<pid>/task/*/status), 0 if gone."""
    return _task_sum(pid, 'status', _voluntary_switches)
