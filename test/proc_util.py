"""Process and spin helpers shared by the integration tests (child env on a test domain, stop)."""

import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

_DOMAINS_GIVEN: set = set()
_DOMAINS_LOCK = threading.Lock()


def fresh_domain(low: int = 1, high: int = 200) -> int:
    """A random ROS_DOMAIN_ID in ``[low, high]`` that no earlier call in this test process returned
    (once all are used, any one of them again). Graphs that live side by side (the module fixtures of
    one file) must not share one: two node processes that drew the same domain fed each other."""
    with _DOMAINS_LOCK:
        free = [d for d in range(low, high + 1) if d not in _DOMAINS_GIVEN] or list(range(low, high + 1))
        domain = random.SystemRandom().choice(free)
        _DOMAINS_GIVEN.add(domain)
        return domain


def make_env(domain: int) -> dict:
    """Environment for a child node: the test's ROS_DOMAIN_ID, the shipped loopback Cyclone config."""
    e = dict(os.environ)
    e['ROS_DOMAIN_ID'] = str(domain)
    e.pop('CYCLONEDDS_URI', None)
    e['PYTHONPATH'] = str(REPO) + os.pathsep + e.get('PYTHONPATH', '')
    e['PYTHONUNBUFFERED'] = '1'
    return e


def stop(proc, sig=signal.SIGINT, timeout=15):
    """Send ``sig`` and wait; a process that does not exit within ``timeout`` s fails the test."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f'process did not exit on {sig!r}: {err[-2000:]}')
    return proc.returncode, out, err


def stop_together(procs, sig=signal.SIGINT, timeout=20):
    """:func:`stop` for a ``{name: process}`` dict, signalled all at once (their shutdowns overlap);
    ``{name: (returncode, stdout, stderr)}``, a process that did not exit has returncode None."""
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(sig)
    out = {}
    for name, proc in procs.items():   # one signal each: a second one would hit a node mid-shutdown
        try:
            stdout, stderr = proc.communicate(timeout=timeout)
            out[name] = (proc.returncode, stdout, stderr)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
            out[name] = (None, stdout, f'process did not exit on {sig!r}: {stderr[-2000:]}')
    return out


def check_decoder_subscription(a, b, topic: str, bad_sample: int) -> None:
    """Transport ``a`` publishes three JointStates on ``topic`` to ``b``'s subscription with
    ``decode=fixed_cdr.decode_joint_state_arrays`` (made to raise for the ``bad_sample``-th sample,
    1-based): the other two arrive as JointStateArrays with their values, the bad one is dropped
    and counted in ``b.malformed_samples``."""
    from vsa_cubebot_control.transport import QoS
    from vsa_cubebot_control.transport.fixed_cdr import JointStateArrays, decode_joint_state_arrays
    from vsa_cubebot_control.transport.messages import JointState
    got, calls = [], []

    def decode(data):
        calls.append(data)
        if len(calls) == bad_sample:
            raise ValueError('not the layout we expect')
        return decode_joint_state_arrays(data)
    b.create_subscription(JointState, topic, got.append, QoS.STREAM, decode=decode)
    pub = a.create_publisher(JointState, topic, QoS.STREAM)
    assert spin_until([a, b], lambda: pub.get_subscription_count() == 1, 10)
    for i in range(3):
        pub.publish(JointState(name=['j1', 'j2'], position=[float(i), -1.0], velocity=[0.5, 0.25]))
        time.sleep(0.01)
    assert spin_until([b], lambda: len(got) == 2, 10), got
    assert all(type(g) is JointStateArrays for g in got)
    kept = [float(i) for i in range(3) if i != bad_sample - 1]
    assert [g.position.tolist() for g in got] == [[x, -1.0] for x in kept]
    assert got[0].name == ('j1', 'j2') and got[1].velocity.tolist() == [0.5, 0.25]
    assert b.malformed_samples == 1 and b.ok()


def check_timer_reset(tr, period_s: float = 0.2):
    """A ``period_s`` timer of ``tr`` reset every ~10 ms for 2.5 periods never fires; after the last
    reset it fires one period later. Returns (timer, tick times)."""
    ticks = []
    timer = tr.create_timer(period_s, lambda: ticks.append(time.monotonic()))
    end = time.monotonic() + 2.5 * period_s
    while time.monotonic() < end:
        timer.reset()
        last_reset = time.monotonic()
        spin_until([tr], lambda: False, 0.01)
    assert ticks == []
    assert spin_until([tr], lambda: ticks, 10 * period_s)
    assert ticks[0] - last_reset >= period_s * 0.95
    return timer, ticks


def spin_until(transports, predicate, timeout):
    """Spin every transport until ``predicate()`` holds or ``timeout`` s pass; returns predicate()."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for tr in transports:
            tr.spin_once(0.01)
        if predicate():
            return True
    return predicate()


def read_until(stream, text, timeout, what='text'):
    """Read ``stream`` (a text pipe) line by line until one holds ``text``; returns the lines read.
    Fails, with the tail of what was read, at end of stream or after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    lines = []
    while time.monotonic() < deadline:
        line = stream.readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError(f'{what} {text!r} not seen: {"".join(lines)[-3000:]}')


def setup_py_nodes():
    """The node executables setup.py declares (bench_node_startup.setup_py_nodes reads its ``NODES``)."""
    bench = str(REPO / 'bench')
    if bench not in sys.path:
        sys.path.insert(0, bench)
    from bench_node_startup import setup_py_nodes as declared
    return set(declared(REPO))
