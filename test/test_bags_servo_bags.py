"""Bags of the servo (seed 001) analysed offline.

Where the servo nodes are part of the build: bags recorded from the real graph (torque_arm_sim +
cartesian_stiffness_servo processes + ``vsa-cubebot record``). Without them (main before the
servo-nodes merge): bags built from the NIST experiments' own core runs (nist_dynamic.run_step,
nist_static.run_static), whose figures the analysis must reproduce. Never skipped.
"""

import importlib.util
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vsa_cubebot_control.analysis.bag_analysis import analyze_bag
from proc_util import fresh_domain

pytestmark = [pytest.mark.integration, pytest.mark.slow]
REPO = Path(__file__).resolve().parent.parent
NODES = ('vsa_cubebot_control.nodes.torque_arm_sim', 'vsa_cubebot_control.nodes.cartesian_stiffness_servo')
NODES_PRESENT = all(importlib.util.find_spec(n) is not None for n in NODES)
T0 = 1_700_000_000.0  # s, log-time origin of the core-built bags


@pytest.fixture(scope='module')
def domain():
    return str(fresh_domain())


def _env(domain):
    e = dict(os.environ, ROS_DOMAIN_ID=domain, PYTHONUNBUFFERED='1')
    e['PYTHONPATH'] = str(REPO) + os.pathsep + e.get('PYTHONPATH', '')
    return e


def _run_graph(tmp_path, domain, monkeypatch, clamp, command):
    """Start sim + servo + recorder, run ``command(transport, publish, poses)``, return the bag."""
    from vsa_cubebot_control.transport import QoS, create_transport
    from vsa_cubebot_control.transport import messages as m
    env = _env(domain)
    sim_args = ['--ros-args', '-p', 'pedestal_clamp:=true'] if clamp else []
    procs = [subprocess.Popen([sys.executable, '-m', NODES[0], '--transport', 'dds', *sim_args], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True),
             subprocess.Popen([sys.executable, '-m', NODES[1], '--transport', 'dds'], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)]
    bag = tmp_path / ('pedestal.mcap' if clamp else 'step.mcap')
    rec = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'record', '-o', str(bag), '--quiet',
                            '--transport', 'dds', '/ft_sensor/wrench', '/cartesian_stiffness_servo/target_pose',
                            '/cartesian_stiffness_servo/current_pose', '/cartesian_stiffness_servo/target_stiffness'],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    monkeypatch.setenv('ROS_DOMAIN_ID', domain)
    t = create_transport('bags_servo_test', backend='dds')
    try:
        poses = []
        t.create_subscription(m.PoseStamped, '/cartesian_stiffness_servo/current_pose', poses.append, QoS.STREAM)
        pub = t.create_publisher(m.PoseStamped, '/cartesian_stiffness_servo/target_pose', QoS.COMMAND)
        assert t.spin_until(lambda: len(poses) > 50 and pub.get_subscription_count() >= 2, 60), 'graph not up'
        command(t, pub, poses, m)
    finally:
        t.shutdown()
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=30)
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            p.wait(timeout=30)
    assert rec.returncode == 0, rec.stderr.read()
    return bag


def _pose_msg(m, p0, frame, dp=(0, 0, 0), rv=(0, 0, 0)):
    rv = np.asarray(rv, float)
    angle = float(np.linalg.norm(rv))
    axis = rv / angle if angle > 0 else np.array([1.0, 0, 0])
    x1, y1, z1 = axis * math.sin(angle / 2)
    w1 = math.cos(angle / 2)
    o = p0.orientation
    x2, y2, z2, w2 = o.x, o.y, o.z, o.w  # q = dq * q0 (rotation about world axes)
    q = (w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
         w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2)
    return m.PoseStamped(header=m.Header(frame_id=frame), pose=m.Pose(
        position=m.Point(x=p0.position.x + dp[0], y=p0.position.y + dp[1], z=p0.position.z + dp[2]),
        orientation=m.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))


def _ns(t):
    return int(round((T0 + t) * 1e9))


def _pose(m, p, q=(0.0, 0.0, 0.0, 1.0)):
    return m.PoseStamped(header=m.Header(frame_id='base_link'), pose=m.Pose(
        position=m.Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=m.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))))


def _quat_of_rotvec(rv, q0):
    """dq(rv) * q0 (rotation about world axes), (x, y, z, w)."""
    rv = np.asarray(rv, float)
    angle = float(np.linalg.norm(rv))
    axis = rv / angle if angle > 0 else np.array([1.0, 0, 0])
    x1, y1, z1 = axis * math.sin(angle / 2)
    w1 = math.cos(angle / 2)
    x2, y2, z2, w2 = q0
    return (w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2)


def test_step_response_from_a_servo_bag(tmp_path, domain, monkeypatch):
    """One check on every build: the real graph's bag if the nodes exist, else the core run's."""
    if NODES_PRESENT:
        _graph_step_response(tmp_path, domain, monkeypatch)
    else:
        _core_step_response(tmp_path)


def test_static_stiffness_from_a_pedestal_bag(tmp_path, domain, monkeypatch):
    if NODES_PRESENT:
        _graph_static_stiffness(tmp_path, domain, monkeypatch)
    else:
        _core_static_stiffness(tmp_path)


def _core_step_response(tmp_path):
    """Without the nodes: the z step of nist_dynamic.run_step (dynamic damping, 12000 N/m) as the
    servo publishes it; the bag analysis must give the experiment's own overshoot and error."""
    from vsa_cubebot_control.bags.writer import write_bag
    from vsa_cubebot_control.arm_setup import load_arm
    from vsa_cubebot_control.experiments.nist_dynamic import STEP, run_step
    from vsa_cubebot_control.transport import messages as m
    pre, base = 0.2, np.array([0.55, 0.05, 0.45])
    run = run_step(load_arm('k1607'), 'dynamic_damping', 12000.0, 'figure3', duration=2.0, pre=pre)
    records = [('/cartesian_stiffness_servo/target_pose', _pose(m, base), _ns(0.0)),
               ('/cartesian_stiffness_servo/target_pose', _pose(m, base + [0, 0, STEP]), _ns(pre))]
    records += [('/cartesian_stiffness_servo/current_pose', _pose(m, base + [0, 0, z]), _ns(pre + t) + 1000)
                for t, z in zip(run.t, run.z)]
    records.sort(key=lambda r: r[2])
    (step,) = analyze_bag(write_bag(tmp_path / 'step.mcap', records)).results['steps']
    assert step['axis'] == 'z' and step['step_m'] == pytest.approx(STEP)
    assert step['overshoot_of_command'] == pytest.approx(run.overshoot, abs=1e-3)
    assert step['steady_state_error_fraction'] == pytest.approx(run.steady_state_error, abs=1e-3)
    assert 0 < step['overshoot_of_command'] <= 0.045  # designed for zeta 0.7071: the textbook 4.3 %
    assert 0 < step['rise_time_s'] < 0.5


def _core_static_stiffness(tmp_path):
    """Without the nodes: the 12 offsets of nist_static.run_static (Jacobian transpose,
    5000 N/m / 500 Nm/rad, no friction) as commanded poses and F/T readings (pedestal on the tool
    = minus the arm's restoring wrench, plus a tool-weight bias); the bag fit must equal the
    experiment's fit, and both the desired stiffness within 1 % (the paper's frictionless case)."""
    from vsa_cubebot_control.bags.writer import write_bag
    from vsa_cubebot_control.arm_setup import load_arm
    from vsa_cubebot_control.experiments.nist_static import StaticCase, run_static
    from vsa_cubebot_control.transport import messages as m
    res = run_static(load_arm('k1607'), StaticCase('jacobian_transpose', 5000, 500, 'figure3', friction=False))
    p0, q0 = np.array([0.6, -0.1, 0.4]), (0.0, 0.7071067811865476, 0.0, 0.7071067811865476)  # tool pointing down
    bias = np.array([0.4, -0.3, -25.0, 0.2, 0.1, 0.0])
    records, t = [('/cartesian_stiffness_servo/target_stiffness',
                   m.Float64MultiArray(data=[float(v) for v in res.desired]), _ns(0.0))], 0.01
    for offset, wrench in zip(res.offsets, res.wrenches):
        for command, reading in ((np.zeros(6), bias), (offset, bias - wrench)):
            records.append(('/cartesian_stiffness_servo/target_pose',
                            _pose(m, p0 + command[:3], _quat_of_rotvec(command[3:], q0)), _ns(t)))
            for k in range(20):
                w = reading
                records.append(('/ft_sensor/wrench', m.WrenchStamped(wrench=m.Wrench(
                    force=m.Vector3(x=w[0], y=w[1], z=w[2]), torque=m.Vector3(x=w[3], y=w[4], z=w[5]))),
                    _ns(t + 0.01 * (k + 1))))
            t += 0.5
    st = analyze_bag(write_bag(tmp_path / 'pedestal.mcap', records)).results['static_stiffness']
    fitted = np.array(st['stiffness_matrix'])
    np.testing.assert_allclose(fitted, res.fitted, rtol=1e-6, atol=1e-3 * 500)
    assert st['samples'] == 12 and st['rank'] == 6 and st['nominal_subtracted']
    np.testing.assert_allclose(st['ratio_to_desired'], 1.0, atol=0.01)


def _graph_step_response(tmp_path, domain, monkeypatch):
    def command(t, pub, poses, m):
        p0, frame = poses[-1].pose, poses[-1].header.frame_id
        pub.publish(_pose_msg(m, p0, frame))
        t.spin_until(lambda: False, 1.0)
        pub.publish(_pose_msg(m, p0, frame, dp=(0, 0, 0.025)))  # the paper's 0.025 m z step
        t.spin_until(lambda: False, 4.0)
    bag = _run_graph(tmp_path, domain, monkeypatch, False, command)
    (step,) = analyze_bag(bag).results['steps']
    assert step['axis'] == 'z' and step['step_m'] == pytest.approx(0.025, abs=1e-4)
    assert 0 < step['rise_time_s'] < 2.0 and step['overshoot'] < 0.5
    assert abs(step['steady_state_error']) < 0.01


def _graph_static_stiffness(tmp_path, domain, monkeypatch):
    def command(t, pub, poses, m):
        p0, frame = poses[-1].pose, poses[-1].header.frame_id
        for axis in range(6):
            for sign in (1.0, -1.0):
                pub.publish(_pose_msg(m, p0, frame))
                t.spin_until(lambda: False, 1.2)
                d = np.zeros(6)
                d[axis] = sign * (0.005 if axis < 3 else 0.02)
                pub.publish(_pose_msg(m, p0, frame, d[:3], d[3:]))
                t.spin_until(lambda: False, 1.2)
        pub.publish(_pose_msg(m, p0, frame))
        t.spin_until(lambda: False, 0.5)
    bag = _run_graph(tmp_path, domain, monkeypatch, True, command)
    st = analyze_bag(bag).results['static_stiffness']
    diag = np.array(st['stiffness_diagonal'])
    assert st['samples'] == 12 and st['rank'] == 6 and st['nominal_subtracted']
    # sign convention (pedestal's wrench on the tool, wrench_sign=-1): a spring, positive diagonal,
    # of the order of the servo's default 12000 N/m / 1200 Nm/rad (config/cartesian_stiffness_servo.yaml)
    assert np.all(diag[:3] > 12000 * 0.4) and np.all(diag[:3] < 12000 * 1.3), diag
    assert np.all(diag[3:] > 1200 * 0.4) and np.all(diag[3:] < 1200 * 1.3), diag
