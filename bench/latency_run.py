"""What bench_transport.py and bench_multihost.py share: one demo_nodes talker -> listener run of a
7-joint JointState and the one-way latency it reports (``LATENCY_NS`` line), summarised in ms."""

import signal
import subprocess
import sys
import time
from typing import Callable, List, Sequence

import numpy as np

DEMO_NODES = [sys.executable, '-m', 'vsa_cubebot_control.transport.demo_nodes']


def latency_run(start: Callable[[Sequence[str]], subprocess.Popen], transport: str, reliability: str, depth: int,
                rate: float, count: int, timeout: float, settle: float = 1.0, stop_timeout: float = 10.0,
                on_started: Callable[[], None] = lambda: None) -> tuple:
    """Start the listener, then (``settle`` s later) the talker, through ``start(argv)``; wait up to
    ``timeout`` s for the listener to get ``count`` samples (past it: SIGINT, it reports what it
    got). Returns (latencies in ns, the listener's stderr)."""
    common = ['--transport', transport, '--ros-args', '-p', 'kind:=joint_state', '-p', 'topic:=/bench_joint_states',
              '-p', f'reliability:={reliability}', '-p', f'depth:={depth}']
    listener = start(DEMO_NODES + ['listener', *common, '-p', 'latency:=true', '-p', f'count:={count}'])
    time.sleep(settle)
    talker = start(DEMO_NODES + ['talker', *common, '-p', f'rate_hz:={rate}', '-p', f'count:={count}',
                                 '-p', 'wait_for_subscribers:=1'])
    on_started()
    try:
        out, err = listener.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:      # samples were lost: stop the listener, it reports what it got
        listener.send_signal(signal.SIGINT)
        out, err = listener.communicate(timeout=stop_timeout)
    talker.send_signal(signal.SIGINT)
    talker.communicate(timeout=stop_timeout)
    lat: List[int] = []
    for line in out.splitlines():
        if line.startswith('LATENCY_NS'):
            lat = [int(v) for v in line.split()[1:]]
    return lat, err


def latency_summary(lat_ns: Sequence[int]) -> dict:
    """``n`` samples and their p50 / p99 / max latency in ms (NaN without samples)."""
    if not lat_ns:
        nan = float('nan')
        return {'n': 0, 'p50': nan, 'p99': nan, 'max': nan}
    arr = np.array(lat_ns, dtype=float) * 1e-6
    return {'n': len(lat_ns), 'p50': float(np.percentile(arr, 50)), 'p99': float(np.percentile(arr, 99)),
            'max': float(arr.max())}
