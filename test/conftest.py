"""Shared pytest fixtures and helpers."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

# the suite's integration tests are dds tests unless they name another transport (with ROS 2 sourced,
# `auto` would pick rclpy); the ROS 2 tests ask for --transport ros explicitly
os.environ.setdefault('VSA_CUBEBOT_TRANSPORT', 'dds')
# rclpy (rmw_cyclonedds) in this process reads CYCLONEDDS_URI at start-up: keep it on loopback, as the
# dds backend does by default (children get it through proc_util.make_env / ros2_util.ros2_env)
os.environ.setdefault('CYCLONEDDS_URI', 'file://' + str(REPO / 'config' / 'cyclonedds_loopback.xml'))


def pytest_collection_modifyitems(config, items):
    """Mark every test that ros2_util.requires_ros2 / requires_rclpy gate as ``ros2``: the ROS 2 part
    of the suite, selected by ``pytest -m ros2`` (and timed by bench/bench_ros2_tests.py)."""
    from ros2_util import requires_rclpy, requires_ros2
    gates = (requires_ros2.mark, requires_rclpy.mark)
    for item in items:
        if any(any(m is g for g in gates) for m in item.iter_markers('skipif')):
            item.add_marker(pytest.mark.ros2)


@pytest.fixture
def run_cli():
    """Run ``vsa-cubebot ARGS`` in a fresh interpreter; returns CompletedProcess (text)."""
    def _run(*args, timeout=120, env=None, **kwargs):
        full_env = dict(os.environ)
        full_env.update(env or {})
        return subprocess.run([sys.executable, '-m', 'vsa_cubebot_control.cli', *map(str, args)],
                              capture_output=True, text=True, timeout=timeout, env=full_env,
                              cwd=kwargs.pop('cwd', REPO), **kwargs)
    return _run


@pytest.fixture(scope='session')
def ros2_overlay(tmp_path_factory):
    """This package built once per session with ``colcon build`` in a temporary workspace overlay on
    the sourced ROS 2; the environment of its ``install/setup.bash``. Skips where ROS 2 is absent; fails where colcon is."""
    from ros2_util import RCLPY_MISSING, ROS2_CLI_MISSING, build_overlay, colcon_executable
    if ROS2_CLI_MISSING or RCLPY_MISSING:
        pytest.skip(ROS2_CLI_MISSING or RCLPY_MISSING)
    if not colcon_executable():   # requirements-test.txt installs it: its absence is a broken set-up
        pytest.fail('ROS 2 is present but colcon is not installed (pip install -r requirements-test.txt)')
    workspace = tmp_path_factory.mktemp('colcon_ws')
    env = build_overlay(workspace)
    env['VSA_OVERLAY_WORKSPACE'] = str(workspace)
    return env
