"""What the benches that time node processes share: a process's CPU time so far."""

import os


def cpu_ns(pid: int) -> int:
    """CPU time (ns) of every thread of a process so far (/proc/<pid>/task/*/schedstat), 0 if gone."""
    total = 0
    try:
        tasks = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return 0
    for task in tasks:
        try:
            with open(f'/proc/{pid}/task/{task}/schedstat') as fh:
                total += int(fh.read().split()[0])
        except (OSError, ValueError, IndexError):
            pass
    return total
