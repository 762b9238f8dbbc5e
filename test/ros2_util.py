"""Where ROS 2 (rclpy, ros2cli) is available to the tests, and how to call its CLI.

`make test` runs pytest through tools/with_ros2.sh, which sources a ROS 2 Jazzy where one is
present (a sourced shell, /opt/ros/jazzy, or the ../shared/ros2 test fixture). Tests that need it
use ``requires_ros2`` / ``requires_rclpy`` and are skipped, with the reason, where it is absent.
"""

import importlib.util
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from proc_util import REPO, make_env

LOOPBACK_URI = 'file://' + str(REPO / 'config' / 'cyclonedds_loopback.xml')


def _missing_ros2_cli() -> str:
    if not os.environ.get('ROS_DISTRO'):
        return 'ROS 2 not sourced (no ROS_DISTRO; make test sources /opt/ros/jazzy or ../shared/ros2 when present)'
    if shutil.which('ros2') is None:
        return 'ROS 2 sourced but the ros2 CLI is not on PATH'
    return ''


def _missing_rclpy() -> str:
    return '' if importlib.util.find_spec('rclpy') else 'rclpy (ROS 2 Jazzy) not importable: ros backend untested here'


ROS2_CLI_MISSING = _missing_ros2_cli()
RCLPY_MISSING = _missing_rclpy()
requires_ros2 = pytest.mark.skipif(bool(ROS2_CLI_MISSING or RCLPY_MISSING),
                                   reason=ROS2_CLI_MISSING or RCLPY_MISSING)
requires_rclpy = pytest.mark.skipif(bool(RCLPY_MISSING), reason=RCLPY_MISSING)


def ros2_env(domain: int) -> dict:
    """Child environment for a ros2 CLI call or an rclpy node on the test's domain (loopback only)."""
    env = make_env(domain)
    env['CYCLONEDDS_URI'] = LOOPBACK_URI   # rmw_cyclonedds reads the same loopback-only config
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')
    return env


def ros2(*args, domain: int, timeout: float = 30.0, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``ros2 ARGS`` (no daemon where the verb takes it) on ``domain``; text CompletedProcess."""
    res = subprocess.run(['ros2', *map(str, args)], capture_output=True, text=True,
                         timeout=timeout, env=ros2_env(domain))
    if check and res.returncode != 0:
        raise AssertionError(f'ros2 {" ".join(map(str, args))} exited {res.returncode}:\n'
                             f'{res.stdout[-2000:]}\n{res.stderr[-2000:]}')
    return res


class RclpyObserver:
    """A real rclpy node of its own context on ``domain``: spins until a condition, calls services."""

    def __init__(self, domain: int, name: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def call(self, srv_type, name: str, request, timeout: float = 60.0, check=None):
        """One service call, retried while the server is not matched yet; ``check()`` (e.g. that the
        node processes still run) is called between attempts."""
        client = self.node.create_client(srv_type, name)
        try:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                if check is not None:
                    check()
                if client.wait_for_service(timeout_sec=1.0):
                    future = client.call_async(request)
                    if self.spin_until(future.done, 10.0):
                        return future.result()
            raise AssertionError(f'no reply from {name} within {timeout} s')
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.node.destroy_node()
        self.context.try_shutdown()


def colcon_executable() -> str:
    """colcon from this interpreter's environment (requirements-test.txt), else from PATH; '' if none."""
    beside = Path(sys.executable).parent / 'colcon'
    return str(beside) if beside.exists() else (shutil.which('colcon') or '')


def package_files() -> list:
    """The package's files as a clone would have them (git: tracked + untracked-not-ignored)."""
    res = subprocess.run(['git', 'ls-files', '--cached', '--others', '--exclude-standard', '-z'], cwd=REPO,
                         capture_output=True, text=True)
    if res.returncode == 0:
        return [p for p in res.stdout.split('\0') if p and (REPO / p).is_file()]
    skip = {'.git', '.venv', 'build', 'install', 'log', 'out', '.pytest_cache', '__pycache__'}
    return [str(p.relative_to(REPO)) for p in REPO.rglob('*')
            if p.is_file() and not skip & set(p.relative_to(REPO).parts)]


def build_overlay(workspace: Path) -> dict:
    """``colcon build`` this package in ``workspace`` (src/ gets a copy of the package) on the
    sourced ROS 2; returns the environment of ``source install/setup.bash`` in this shell's ROS 2."""
    src = workspace / 'src' / 'vsa_cubebot_control'
    for rel in package_files():
        target = src / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, target)
    res = subprocess.run([colcon_executable(), 'build', '--packages-select', 'vsa_cubebot_control'],
                         cwd=workspace, capture_output=True, text=True, timeout=600)
    if res.returncode != 0:
        raise AssertionError(f'colcon build failed ({res.returncode}):\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}')
    setup = workspace / 'install' / 'setup.bash'
    dump = subprocess.run(['bash', '-c', f'source "{setup}" >/dev/null && "{sys.executable}" -c '
                           '"import json, os; print(json.dumps(dict(os.environ)))"'],
                          capture_output=True, text=True, timeout=60)
    if dump.returncode != 0:
        raise AssertionError(f'sourcing {setup} failed: {dump.stderr[-2000:]}')
    import json
    env = json.loads(dump.stdout.strip().splitlines()[-1])
    env['VSA_OVERLAY_BUILD_LOG'] = res.stdout + res.stderr
    return env


def overlay_env(overlay: dict, domain: int) -> dict:
    """The overlay's environment on ``domain`` (loopback Cyclone), for ros2 run / launch / CLI calls."""
    env = dict(overlay)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['CYCLONEDDS_URI'] = LOOPBACK_URI
    env['PYTHONUNBUFFERED'] = '1'
    env.pop('VSA_OVERLAY_BUILD_LOG', None)
    env.pop('VSA_CUBEBOT_TRANSPORT', None)   # as a user's shell: auto = rclpy under ros2 run
    # the installed package, not this checkout, must be what runs
    env['PYTHONPATH'] = os.pathsep.join(p for p in env.get('PYTHONPATH', '').split(os.pathsep)
                                        if p and Path(p).resolve() != REPO.resolve())
    return env
