"""Packaging for real: `colcon build` in a temporary overlay on the sourced ROS 2, then the installed
package through the ROS 2 tools: `ros2 pkg executables`, `ros2 run` of every node with its installed
parameter file (each answers `ros2 node list`), and `ros2 launch` of both launch files running the
real graph. The overlay is built once per session (conftest.ros2_overlay). Skipped, with the
reason, where ROS 2 or colcon is absent.
"""

import os
import signal
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from proc_util import REPO, setup_py_nodes
from vsa_cubebot_control.launcher import READY_MARK
from ros2_util import DDS_SETUP_LOCK, RclpyObserver, fresh_domain, on_each, overlay_env, requires_ros2

pytestmark = [pytest.mark.integration, pytest.mark.rclpy, requires_ros2]

PKG = 'vsa_cubebot_control'
#: node -> its parameter file under share/<pkg>/config (what the launch files and README use)
PARAMS = {'trajectory_planner': 'circle_drawing.yaml', 'stiffness_optimizer': 'circle_drawing.yaml',
          'preset_lookup': 'circle_drawing.yaml', 'module_bridge': 'circle_drawing.yaml',
          'vsa_cube_sim': 'circle_drawing.yaml', 'cartesian_stiffness_servo': 'cartesian_stiffness_servo.yaml',
          'torque_arm_sim': 'torque_arm_sim.yaml', 'state_publisher': 'circle_drawing.yaml',
          'drawing_markers': 'circle_drawing.yaml', 'servo_markers': 'cartesian_stiffness_servo.yaml'}


def ros2_cli(env, *args, timeout=60):
    return subprocess.run(['ros2', *args], env=env, capture_output=True, text=True, timeout=timeout)


def share(overlay):
    return Path(overlay['VSA_OVERLAY_WORKSPACE']) / 'install' / PKG / 'share' / PKG


def wait_for_nodes(env, names, timeout=120):
    """``ros2 node list`` until every name is listed; returns the last listing."""
    deadline = time.monotonic() + timeout
    listed = set()
    while time.monotonic() < deadline:
        res = ros2_cli(env, 'node', 'list', '--no-daemon', '--spin-time', '1')
        listed = {line.strip() for line in res.stdout.splitlines() if line.strip()}
        if {f'/{n}' for n in names} <= listed:
            return listed
        time.sleep(0.5)
    raise AssertionError(f'not in `ros2 node list` after {timeout} s: {sorted({f"/{n}" for n in names} - listed)}')


def start(env, *cmd):
    return subprocess.Popen(['ros2', *cmd], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL, start_new_session=True)


def stop_group(proc, timeout=30):
    """SIGINT to the process group (ros2 run / launch and the nodes under it); its exit status and output."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        raise AssertionError(f'{proc.args} did not stop on SIGINT: {out[-3000:]}')
    return proc.returncode, out


def test_colcon_installs_executables_config_launch_and_docs(ros2_overlay):
    root = share(ros2_overlay)
    for folder in ('config', 'launch', 'msg_docs'):
        mine = sorted(str(p.relative_to(REPO)) for p in (REPO / folder).rglob('*') if p.is_file()
                      and '__pycache__' not in p.parts)
        assert mine and all((root / rel).is_file() for rel in mine), [r for r in mine if not (root / r).is_file()]
    assert (root / 'package.xml').read_text() == (REPO / 'package.xml').read_text()
    assert (root.parent / 'ament_index' / 'resource_index' / 'packages' / PKG).is_file()
    lib = root.parent.parent / 'lib' / PKG
    assert setup_py_nodes() <= {p.name for p in lib.iterdir() if os.access(p, os.X_OK)}
    log = ros2_overlay['VSA_OVERLAY_BUILD_LOG']
    assert 'Unknown distribution option' not in log, log[-2000:]     # e.g. the removed tests_require
    # colcon compiled the servo's C kernel (setup.py's optional extension) into the installed package
    assert list(root.parent.parent.glob(f'lib/python3*/site-packages/{PKG}/servo/_servo_kernel*.so')), log[-2000:]
    # and byte-compiled it, as setup.py install does (ros2_util.build_overlay: not under PYTHONDONTWRITEBYTECODE)
    assert list(root.parent.parent.glob(f'lib/python3*/site-packages/{PKG}/nodes/__pycache__/*.pyc')), log[-2000:]


def test_ros2_pkg_executables_lists_every_node(ros2_overlay):
    res = ros2_cli(overlay_env(ros2_overlay, fresh_domain()), 'pkg', 'executables', PKG)
    assert res.returncode == 0, res.stderr
    listed = {line.split()[1] for line in res.stdout.splitlines() if line.startswith(PKG + ' ')}
    assert listed == setup_py_nodes() | {'vsa-cubebot'}, res.stdout
    prefix = ros2_cli(overlay_env(ros2_overlay, fresh_domain()), 'pkg', 'prefix', PKG).stdout.strip()
    assert Path(prefix) == share(ros2_overlay).parent.parent        # the overlay, not the checkout


def _node_names(observer):
    return {name for name, _ns in observer.node.get_node_names_and_namespaces()}


class _Started:
    """A process of :func:`start` whose output a thread reads as it comes (to see when it is up)."""

    def __init__(self, proc):
        self.proc, self.lines = proc, []
        self._reader = threading.Thread(target=lambda: self.lines.extend(proc.stdout), daemon=True)
        self._reader.start()

    def says(self, text):
        return any(text in line for line in list(self.lines))

    def output(self):
        self._reader.join(30)
        return ''.join(self.lines)


def _stop_started(started, timeout=30):
    """SIGINT to each one's process group at once (one each), then wait; {name: (exit code, output)}."""
    for s in started.values():
        if s.proc.poll() is None:
            os.killpg(s.proc.pid, signal.SIGINT)
    out = {}
    for name, s in started.items():
        try:
            s.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(s.proc.pid, signal.SIGKILL)
            s.proc.wait()
            out[name] = (None, f'did not stop on SIGINT: {s.output()[-3000:]}')
            continue
        out[name] = (s.proc.returncode, s.output())
    return out


def run_nodes(ros2_overlay, nodes):
    """``ros2 run`` of each of ``nodes`` with its installed parameter file, on a fresh domain; each one is
    stopped (SIGINT) as soon as ``ros2 node list`` lists it (so that the loops do not run on while the
    slower starters come up). ``ros2 node list`` runs when a node not listed yet has logged that it
    started and an in-process rclpy observer sees it in the graph (each call costs a ros2cli start-up and
    its 1 s spin: no calls while nothing new is up); {node: (exit code, output)}."""
    env = overlay_env(ros2_overlay, fresh_domain())
    root = share(ros2_overlay)
    procs = {node: _Started(start(env, 'run', PKG, node, '--ros-args', '--params-file',
                                  str(root / 'config' / PARAMS[node]))) for node in sorted(nodes)}
    results = {}
    with DDS_SETUP_LOCK:   # (the two groups' observers start side by side, beside the launch's probe)
        observer = RclpyObserver(int(env['ROS_DOMAIN_ID']), 'ros2_run_observer')
    try:
        deadline = time.monotonic() + 180
        while len(results) < len(procs) and time.monotonic() < deadline:
            pending = set(procs) - set(results)

            def up():
                started = {n for n in pending if procs[n].says(READY_MARK)}
                return bool(started & _node_names(observer)) or any(procs[n].proc.poll() is not None for n in pending)
            observer.spin_until(up, min(10.0, max(0.0, deadline - time.monotonic())))
            res = ros2_cli(env, 'node', 'list', '--no-daemon', '--spin-time', '1')
            listed = {line.strip() for line in res.stdout.splitlines() if line.strip()}
            now = [node for node in sorted(pending) if f'/{node}' in listed and procs[node].says(READY_MARK)]
            for node in pending:
                code = procs[node].proc.poll()
                assert code is None, f'{node} exited {code} before it was stopped: {procs[node].output()[-3000:]}'
            results.update(_stop_started({node: procs[node] for node in now}))
        assert len(results) == len(procs), f'not in `ros2 node list` after 180 s: {sorted(set(procs) - set(results))}'
    finally:
        observer.close()
        results.update(_stop_started({node: s for node, s in procs.items() if node not in results}))
    return results


def run_every_node(ros2_overlay):
    """:func:`run_nodes` of every node: torque_arm_sim on a domain of its own (on one domain with the
    servo its 1 kHz joint states would close the servo loop and feed state_publisher's /tf for as long
    as the slowest node takes to start), the others together on another, side by side."""
    alone = {'torque_arm_sim'}
    groups = {'loop': alone, 'rest': setup_py_nodes() - alone}
    results = {}
    for got in on_each(groups, lambda nodes: run_nodes(ros2_overlay, nodes)).values():
        results.update(got)
    return results


class _Probe:
    """An rclpy observer on the launch's domain."""

    def __init__(self, domain):
        from vsa_cubebot_control.transport import create_transport
        with DDS_SETUP_LOCK:   # (two launches' probes start side by side)
            self.t = create_transport('launch_probe', backend='ros', domain_id=domain)
        self.msgs = {}

    def listen(self, kind, topic, qos):
        self.msgs[topic] = []
        self.t.create_subscription(kind, topic, self.msgs[topic].append, qos)

    def wait(self, predicate, timeout):
        return self.t.spin_until(predicate, timeout)


def _launch_and_observe(ros2_overlay, launch_file, topics, enough, nodes, check, launch_args=()):
    """``ros2 launch`` ``launch_file`` of the overlay (with ``launch_args``, ``name:=value``); an rclpy
    probe records ``topics`` (topic -> (type, QoS)) until ``enough(msgs)`` (180 s at most), the launch
    must still run and list every one of ``nodes``, then ``check(msgs)``. The launch stops cleanly,
    with no traceback; returns its output."""
    domain = fresh_domain()
    env = overlay_env(ros2_overlay, domain)
    launch = start(env, 'launch', PKG, launch_file, *launch_args)
    probe = _Probe(domain)
    try:
        for topic, (kind, qos) in topics.items():
            probe.listen(kind, topic, qos)
        assert probe.wait(lambda: enough(probe.msgs) or launch.poll() is not None, 180), \
            ({t: len(m) for t, m in probe.msgs.items()}, launch.poll())
        assert launch.poll() is None
        wait_for_nodes(env, nodes)
        check(probe.msgs)
    finally:
        with DDS_SETUP_LOCK:
            probe.t.shutdown()
        code, out = stop_group(launch)
    assert code == 0, out[-3000:]
    assert 'Traceback' not in out, out[-3000:]
    return out


CIRCLE_NODES = ('trajectory_planner', 'stiffness_optimizer', 'preset_lookup', 'module_bridge', 'vsa_cube_sim')


def launch_circle_drawing(ros2_overlay):
    from vsa_cubebot_control.transport import QoS
    from vsa_cubebot_control.transport.messages import Bool, JointState, JointTrajectory, PointStamped

    def check(msgs):
        # the pen moves along the circle and stays on the paper (the launch's default reference height)
        tips = np.array([[m.point.x, m.point.y, m.point.z] for m in msgs['/vsa_cube_sim/pen_tip']])
        assert np.ptp(tips[:, 0]) > 0.005 or np.ptp(tips[:, 1]) > 0.005, np.ptp(tips, axis=0)
        assert np.mean([m.data for m in msgs['/vsa_cube_sim/in_contact']]) > 0.9
        plan = msgs['/circle/preset_trajectory'][-1]
        assert len(plan.points) == 100 and any('stiffness_preset' in n for n in plan.joint_names)

    return _launch_and_observe(
        ros2_overlay, 'circle_drawing.launch.py',
        {'/circle/preset_trajectory': (JointTrajectory, QoS.PLAN), '/vsa_cube_sim/pen_tip': (PointStamped, QoS.STREAM),
         '/vsa_cube_sim/in_contact': (Bool, QoS.STREAM), '/joint_states': (JointState, QoS.STREAM)},
        lambda msgs: msgs['/circle/preset_trajectory'] and len(msgs['/vsa_cube_sim/pen_tip']) > 200
        and msgs['/joint_states'], CIRCLE_NODES, check)


#: the sim of the servo launch: the installed parameter file with the joint states and the timer at 250 Hz
#: (physics still at 1 kHz, doc/servo_nodes.md): the test checks the launch's wiring, and a 1 kHz loop
#: beside the other starts of this module cost ~1 core for as long as it runs
SIM_RATES = {'publish_rate_hz': 250.0, 'tick_rate_hz': 250.0}


def sim_params_250hz(ros2_overlay) -> Path:
    """The overlay's installed config/torque_arm_sim.yaml with SIM_RATES, as a file beside the overlay."""
    import yaml
    params = yaml.safe_load((share(ros2_overlay) / 'config' / 'torque_arm_sim.yaml').read_text())
    params['torque_arm_sim']['ros__parameters'].update(SIM_RATES)
    path = Path(ros2_overlay['VSA_OVERLAY_WORKSPACE']) / 'torque_arm_sim_250hz.yaml'
    path.write_text(yaml.safe_dump(params))
    return path


def launch_servo(ros2_overlay):
    from vsa_cubebot_control.transport import QoS
    from vsa_cubebot_control.transport.messages import Float64MultiArray, PoseStamped

    def check(msgs):
        taus = np.array([m.data for m in msgs['/effort_controller/commands'][-100:]])
        assert taus.shape[1] == 7 and np.all(np.isfinite(taus)) and np.abs(taus).max() > 10.0   # holds gravity

    return _launch_and_observe(
        ros2_overlay, 'cartesian_stiffness_servo.launch.py',
        {'/effort_controller/commands': (Float64MultiArray, QoS.STREAM),
         '/cartesian_stiffness_servo/current_pose': (PoseStamped, QoS.STREAM)},
        lambda msgs: len(msgs['/effort_controller/commands']) > 200
        and len(msgs['/cartesian_stiffness_servo/current_pose']) > 20,
        ('cartesian_stiffness_servo', 'torque_arm_sim'), check,
        launch_args=(f'sim_params:={sim_params_250hz(ros2_overlay)}',))


@pytest.fixture(scope='module')
def ran(ros2_overlay):
    """``ros2 run`` of every node and ``ros2 launch`` of both launch files, side by side (each on its own
    domain: most of each is waiting for start-up and discovery); {name: future of its result}. (The servo
    launch on its own first, so that its 1 kHz loop would not run while the others start, measured no
    less CPU in all and ~7 s more wall.)"""
    jobs = {'run': run_every_node, 'circle_drawing': launch_circle_drawing, 'servo': launch_servo}
    with ThreadPoolExecutor(len(jobs)) as pool:
        return {name: pool.submit(job, ros2_overlay) for name, job in jobs.items()}


@pytest.mark.slow
def test_ros2_run_starts_every_node_with_its_installed_parameter_file(ran):
    results = ran['run'].result()
    for node, (code, out) in results.items():
        assert code == 0, f'{node}: exit {code}\n{out[-3000:]}'
        assert 'started on the ros transport' in out, f'{node}: {out[-2000:]}'   # auto = rclpy under ros2 run
        assert 'Traceback' not in out, f'{node}: {out[-3000:]}'
    servo_out = results['cartesian_stiffness_servo'][1]
    assert 'servo cycle: compiled' in servo_out, servo_out[-2000:]     # the installed kernel is the one used


@pytest.mark.slow
def test_ros2_launch_circle_drawing_runs_the_graph(ran):
    out = ran['circle_drawing'].result()
    assert 'deprecated' not in out.lower(), out[-3000:]
    for node in CIRCLE_NODES:
        assert f'[{node}]: started on the ros transport' in out, node


@pytest.mark.slow
def test_ros2_launch_cartesian_stiffness_servo_closes_the_loop(ran):
    ran['servo'].result()     # _launch_and_observe's checks: commands hold gravity, finite; a clean stop
