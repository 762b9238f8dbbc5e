"""Process and spin helpers shared by the integration tests (child env on a test domain, stop)."""

import ast
import os
import signal
import subprocess
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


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
    """The node executables setup.py declares (its ``NODES`` tuple, read without running setup())."""
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', None) == 'NODES' for t in node.targets):
            return set(ast.literal_eval(node.value))
    raise AssertionError('setup.py has no NODES tuple')
