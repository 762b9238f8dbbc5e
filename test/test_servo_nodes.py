"""Nodes cartesian_stiffness_servo and torque_arm_sim: real processes over the dds backend.

The module picks one random ROS_DOMAIN_ID for all its processes. Expected physics comes from
the seed paper (gravity must be compensated: the K-1607's gravity torques exceed its stiction
breakaway levels) and from Pinocchio directly (gravity torque of the URDF), not from the nodes.
"""

import ast
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from graph_util import ParamClient
from proc_util import fresh_domain, make_env, spin_until
from ros2_util import ROS2_CLI_MISSING, RCLPY_MISSING

from vsa_cubebot_control.nodes._effort_commands import command_source_stamp_ns
from vsa_cubebot_control.nodes._stamps import time_msg
from vsa_cubebot_control.transport import QoS, create_transport
from vsa_cubebot_control.transport.messages import (DiagnosticArray, Float64MultiArray, Header, JointState,
                                                    MultiArrayLayout, PoseStamped, Time, WrenchStamped)

pytestmark = [pytest.mark.integration, pytest.mark.slow]

DOMAIN = fresh_domain()
REPO = Path(__file__).resolve().parent.parent
JOINTS = [f'joint{i}' for i in range(1, 8)]
FIGURE3 = [0.0, -0.97810, 0.0, -0.87510, 0.0, -1.28849, 0.0]   # config/nist_servo.yaml, static-test pose
LIMIT = np.array([800.0, 800.0, 400.0, 400.0, 150.0, 150.0, 60.0])
SERVO = 'vsa_cubebot_control.nodes.cartesian_stiffness_servo'
SIM = 'vsa_cubebot_control.nodes.torque_arm_sim'


# ---------------------------------------------------------------- helpers
def spawn(module, *params, name=None):
    args = [sys.executable, '-m', module, '--transport', 'dds', '--ros-args']
    if name:
        args += ['-r', f'__node:={name}']
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(args, env=make_env(DOMAIN), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(proc, timeout=10):
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


def gravity_torque(q):
    """Holding torque of the K-1607 URDF at q, straight from Pinocchio (armature does not matter)."""
    import pinocchio as pin
    model = pin.buildModelFromUrdf(str(REPO / 'config' / 'urdf' / 'k1607.urdf'))
    model.gravity = pin.Motion(np.array([0, 0, -9.80665, 0, 0, 0]))
    return np.array(pin.computeGeneralizedGravity(model, model.createData(), np.asarray(q, float)))


class Bus:
    """An in-process observer node: records commands, poses, wrenches, diagnostics."""

    def __init__(self, name, record_states=True):
        self.t = create_transport(name, backend='dds', domain_id=DOMAIN)
        self.commands = []          # (receive time s, source stamp ns, tau)
        self.poses = []             # (t, p)
        self.wrenches = []
        self.states = []
        self.diags = {}             # status name -> list of DiagnosticStatus
        t = self.t
        # deep reader queue: record every command (the writer's command QoS keeps only the newest)
        t.create_subscription(Float64MultiArray, '/effort_controller/commands', self._cmd, QoS('reliable', 'volatile',
                                                                                               'keep_last', 1000))
        t.create_subscription(PoseStamped, '/cartesian_stiffness_servo/current_pose', self._pose, QoS.STREAM)
        t.create_subscription(WrenchStamped, '/cartesian_stiffness_servo/commanded_wrench',
                              lambda m: self.wrenches.append(m), QoS.STREAM)
        if record_states:       # 1 kHz of deserialising in this process: off where a node runs in it
            t.create_subscription(JointState, '/joint_states', lambda m: self.states.append(m), QoS.STREAM)
        t.create_subscription(DiagnosticArray, '/diagnostics', self._diag, QoS.STREAM)
        self.state_pub = t.create_publisher(JointState, '/joint_states', QoS.STREAM)
        self.target_pub = t.create_publisher(PoseStamped, '/cartesian_stiffness_servo/target_pose', QoS.COMMAND)
        self.stiff_pub = t.create_publisher(Float64MultiArray, '/cartesian_stiffness_servo/target_stiffness',
                                            QoS.COMMAND)
        self.cmd_pub = t.create_publisher(Float64MultiArray, '/effort_controller/commands', QoS.COMMAND)

    def _cmd(self, m):
        self.commands.append((time.monotonic(), command_source_stamp_ns(m.layout.dim), np.array(m.data)))

    def _pose(self, m):
        p = m.pose.position
        self.poses.append((time.monotonic(), np.array([p.x, p.y, p.z]), m))

    def _diag(self, m):
        for s in m.status:
            self.diags.setdefault(s.name, []).append(s)

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.t.spin_once(0.01)

    def wait(self, predicate, timeout, what):
        assert self.t.spin_until(predicate, timeout), f'timed out waiting for {what}'

    def last_diag(self, name):
        return self.diags.get(name, [None])[-1]

    def publish_state(self, q, qdot=None, names=JOINTS, stamp_ns=None, extra=None):
        ns = time.time_ns() if stamp_ns is None else stamp_ns
        names = list(names)
        q = list(q)
        qdot = [0.0] * len(q) if qdot is None else list(qdot)
        if extra:
            for k, v in extra.items():
                names.append(k)
                q.append(v)
                qdot.append(0.0)
        self.state_pub.publish(JointState(header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9)),
                                          name=names, position=[float(v) for v in q],
                                          velocity=[float(v) for v in qdot], effort=[0.0] * len(q)))
        return ns

    def publish_target(self, p, quat_xyzw):
        msg = PoseStamped(header=Header(frame_id='base_link'))
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, p)
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = map(float, quat_xyzw)
        self.target_pub.publish(msg)

    def command_for(self, stamp_ns, timeout=5.0):
        """The command computed from the joint state stamped ``stamp_ns``."""
        found = []

        def have():
            found[:] = [c for c in self.commands if c[1] == stamp_ns]
            return bool(found)
        self.wait(have, timeout, f'a command for joint state {stamp_ns}')
        return found[0][2]

    def close(self):
        self.t.shutdown()


def diag_values(status):
    return {kv.key: kv.value for kv in status.values}


@pytest.fixture(scope='class')
def bus():
    b = Bus('servo_nodes_test_observer')
    yield b
    b.close()


# ---------------------------------------------------------------- servo + sim, closed loop
@pytest.fixture(scope='class')
def loop(bus):
    sim = spawn(SIM)
    servo = spawn(SERVO)
    try:
        bus.wait(lambda: len(bus.poses) > 20 and len(bus.commands) > 200, 40, 'servo + sim running')
        yield sim, servo
    finally:
        codes = [stop(p) for p in (servo, sim)]
        for code, _out, err in codes:
            assert code == 0, err


def latest_pose(bus):
    return bus.poses[-1][1], bus.poses[-1][2].pose.orientation


class TestClosedLoop:
    def test_closed_loop_holds_and_converges_to_a_target_pose(self, bus, loop):
        p0, o0 = latest_pose(bus)
        quat = [o0.x, o0.y, o0.z, o0.w]
        target = p0 + np.array([0.01, 0.0, 0.0])
        bus.publish_target(target, quat)
        bus.spin(3.0)
        p1, _ = latest_pose(bus)
        # converged: Coulomb/stiction left over < 22 Nm at ~1 m lever / 12000 N/m ~ 2 mm; allow 5 mm
        assert np.linalg.norm(p1 - target) < 0.005, (p1, target)
        # held still (gravity compensated): the pose does not drift over one more second
        bus.spin(1.0)
        p2, _ = latest_pose(bus)
        assert np.linalg.norm(p2 - p1) < 0.002
        # the commanded torque carries the arm's gravity load (Pinocchio, independent of the servo)
        state = bus.states[-1]
        q = np.array([state.position[state.name.index(j)] for j in JOINTS])
        tau = bus.commands[-1][2]
        g = gravity_torque(q)
        assert np.abs(g).max() > 100.0                           # a real load, far above stiction
        assert np.abs(tau - g).max() < 0.15 * np.abs(g).max() + 25.0
        d = bus.last_diag('cartesian_stiffness_servo')
        assert d.level == 0 and diag_values(d)['mode'] == 'servo'


    def test_closed_loop_target_step_moves_the_tool(self, bus, loop):
        p0, o0 = latest_pose(bus)
        step = np.array([0.0, 0.0, 0.025])                        # the paper's 0.025 m z step
        n0 = len(bus.commands)
        bus.publish_target(p0 + step, [o0.x, o0.y, o0.z, o0.w])
        bus.spin(3.0)
        p1, _ = latest_pose(bus)
        assert (p1 - p0) @ step / (step @ step) > 0.8, p1 - p0
        taus = np.array([c[2] for c in bus.commands[n0:]])
        assert taus.shape[0] > 500
        assert np.all(np.isfinite(taus)) and np.all(np.abs(taus) <= LIMIT + 1e-9)


    def test_sim_publishes_joint_states_at_about_1khz(self, bus, loop):
        n0, t0 = len(bus.states), time.monotonic()
        bus.spin(2.0)
        rate = (len(bus.states) - n0) / (time.monotonic() - t0)
        assert rate > 500.0, rate                                 # nominal 1000 Hz; this machine is shared
        st = bus.states[-1]
        assert list(st.name) == JOINTS and len(st.effort) == 7
        d = diag_values(bus.last_diag('torque_arm_sim'))
        assert int(d['steps']) > 0 and int(d['commands']) > 0


# ---------------------------------------------------------------- servo alone, the test plays the arm
@pytest.fixture(scope='class')
def servo_alone(bus):
    proc = spawn(SERVO, 'max_translation_error:=0.01', 'torque_limit:=[300.0, 300.0, 300.0, 300.0, 100.0, 100.0, 40.0]',
                 'torque_rate_limit:=.inf', 'stale_timeout:=0.2')
    try:
        bus.wait(lambda: bus.state_pub.get_subscription_count() > 0 and bus.target_pub.get_subscription_count() > 0
                 and len(bus.diags.get('cartesian_stiffness_servo', [])) > 0, 30, 'servo up')
        bus.spin(1.0)
        yield proc
    finally:
        code, _out, err = stop(proc)
        assert code == 0, err


class TestServoAlone:
    def test_joint_states_mapped_by_name_any_order_extra_joints(self, bus, servo_alone):
        q = np.array(FIGURE3)
        c_ordered = bus.command_for(bus.publish_state(q))
        order = [3, 6, 0, 5, 1, 4, 2]
        names = [JOINTS[i] for i in order]
        c_shuffled = bus.command_for(bus.publish_state(q[order], names=names,
                                                       extra={'gripper_finger_joint': 0.3, 'camera_tilt': -1.0}))
        assert np.allclose(c_shuffled, c_ordered, atol=1e-9)
        # at rest on target the command is the gravity torque (limited): independent Pinocchio check
        lim = np.array([300.0, 300.0, 300.0, 300.0, 100.0, 100.0, 40.0])
        assert np.allclose(c_ordered, np.clip(gravity_torque(q), -lim, lim), atol=1e-6)


    def test_current_pose_is_the_tool_plate_pose(self, bus, servo_alone):
        import pinocchio as pin
        n0 = len(bus.poses)
        for _ in range(12):                                       # current_pose every 10th cycle
            bus.command_for(bus.publish_state(FIGURE3))
        bus.wait(lambda: len(bus.poses) > n0, 5, 'a current pose')
        msg = bus.poses[-1][2]
        model = pin.buildModelFromUrdf(str(REPO / 'config' / 'urdf' / 'k1607.urdf'))
        data = model.createData()
        pin.framesForwardKinematics(model, data, np.array(FIGURE3))
        M = data.oMf[model.getFrameId('tool_plate')]
        p = msg.pose.position
        assert msg.header.frame_id == 'base_link'
        assert np.allclose([p.x, p.y, p.z], M.translation, atol=1e-9)
        assert np.allclose([p.x, p.y, p.z], [1.0, 0.0, 0.2], atol=2e-3)   # the static-test tool point
        o = msg.pose.orientation
        quat = pin.Quaternion(M.rotation).coeffs()                  # x y z w
        assert min(np.abs(np.array([o.x, o.y, o.z, o.w]) - quat).max(),
                   np.abs(np.array([o.x, o.y, o.z, o.w]) + quat).max()) < 1e-9

    def test_nan_joint_state_falls_back_and_never_publishes_nan(self, bus, servo_alone):
        q = np.array(FIGURE3)
        bus.command_for(bus.publish_state(q))
        bad = q.copy()
        bad[2] = math.nan
        n0 = len(bus.commands)
        stamp = bus.publish_state(bad, qdot=[0.1, 0.0, math.nan, 0.0, 0.0, 0.0, 0.0])
        tau = bus.command_for(stamp)
        assert np.all(np.isfinite(tau))
        bus.wait(lambda: any(s.level == 1 and 'NaN' in s.message for s in bus.diags.get('cartesian_stiffness_servo', [])), 5,
                 'a fallback diagnostic naming the NaN')
        # gravity at the last good q plus damping of the finite velocities only (joint 1: -600 * 0.1)
        lim = np.array([300.0, 300.0, 300.0, 300.0, 100.0, 100.0, 40.0])
        expected = gravity_torque(q)
        expected[0] -= 600.0 * 0.1
        assert np.allclose(tau, np.clip(expected, -lim, lim), atol=1e-6)
        assert all(np.all(np.isfinite(c[2])) for c in bus.commands[n0:])
        # a good state brings the servo back
        bus.command_for(bus.publish_state(q))
        bus.wait(lambda: diag_values(bus.last_diag('cartesian_stiffness_servo'))['mode'] == 'servo', 5, 'servo mode again')


    def test_stale_joint_states_fall_back(self, bus, servo_alone):
        q = np.array(FIGURE3)
        old = time.time_ns() - 1_000_000_000                      # 1 s old, timeout 0.2 s
        bus.publish_state(q, stamp_ns=old)                        # rejected and counted (issue 14), no command
        bus.wait(lambda: float(diag_values(bus.last_diag('cartesian_stiffness_servo')).get('old_stamps', 0)) >= 1, 5,
                 'the old joint state counted')
        bus.wait(lambda: diag_values(bus.last_diag('cartesian_stiffness_servo'))['mode'] == 'fallback', 5,
                 'the watchdog falls back: no fresh joint state')
        # a stream that stops: the watchdog keeps commanding the fallback from the last state
        stamp = bus.publish_state(q)
        bus.command_for(stamp)
        n0 = len(bus.commands)
        bus.spin(1.0)
        later = [c for c in bus.commands[n0:] if c[1] == stamp]
        assert len(later) > 20                                    # watchdog every stale_timeout / 10 = 20 ms
        assert diag_values(bus.last_diag('cartesian_stiffness_servo'))['mode'] == 'fallback'
        lim = np.array([300.0, 300.0, 300.0, 300.0, 100.0, 100.0, 40.0])
        assert np.allclose(later[-1][2], np.clip(gravity_torque(q), -lim, lim), atol=1e-6)


    def test_remote_parameter_set_rejects_with_reason_and_switches_algorithm(self, bus, servo_alone):
        """Through the rcl_interfaces parameter services (what ``ros2 param set`` calls)."""
        client = ParamClient(DOMAIN, '/cartesian_stiffness_servo')
        try:
            ok, reason = client.set('stiffness', [1000.0, 1000.0, 1000.0, 100.0, -100.0, 100.0], 'double_array')
            assert not ok and 'positive-definite' in reason
            assert client.get('stiffness') == [12000.0, 12000.0, 12000.0, 1200.0, 1200.0, 1200.0]
            ok, reason = client.set('algorithm', 'impedance_magic', 'string')
            assert not ok and 'dynamic_damping' in reason
            assert client.get('algorithm') == 'jacobian_transpose'
            ok, reason = client.set('controller_name', 'other_controller', 'string')
            assert not ok and 'read-only' in reason
            ok, reason = client.set('algorithm', '11', 'string')              # by equation number
            assert ok, reason
            bus.command_for(bus.publish_state(FIGURE3))
            bus.wait(lambda: diag_values(bus.last_diag('cartesian_stiffness_servo'))['algorithm'] == 'dynamic_damping',
                     5, 'the switched algorithm in the diagnostics')
            assert client.set('algorithm', 'jacobian_transpose', 'string')[0]
        finally:
            client.close()

    def test_target_jump_is_clamped_and_torque_limits_hold(self, bus, servo_alone):
        q = np.array(FIGURE3)
        bus.command_for(bus.publish_state(q))
        bus.spin(0.2)
        p, o = latest_pose(bus)
        bus.publish_target(p + np.array([0.5, -0.3, 0.4]), [o.x, o.y, o.z, o.w])   # a 0.7 m jump
        bus.spin(0.3)
        n0 = len(bus.wrenches)
        cmds = []
        for _ in range(30):
            cmds.append(bus.command_for(bus.publish_state(q)))
        bus.wait(lambda: len(bus.wrenches) > n0 + 1, 5, 'commanded wrenches')
        f = bus.wrenches[-1].wrench.force
        force = math.sqrt(f.x ** 2 + f.y ** 2 + f.z ** 2)
        # max_translation_error 0.01 m x 12000 N/m = 120 N (instead of ~8400 N for the full jump)
        assert abs(force - 120.0) < 1.0, force
        lim = np.array([300.0, 300.0, 300.0, 300.0, 100.0, 100.0, 40.0])
        cmds = np.array(cmds)
        assert np.all(np.abs(cmds) <= lim + 1e-9)
        assert np.any(np.isclose(np.abs(cmds), lim))             # the limit was active


class TestTimerTrigger:
    def test_timer_trigger_runs_at_rate_hz_from_the_latest_state(self, bus):
        """The paper's 133 Hz Cartesian loop: commands at rate_hz, computed from the newest joint state."""
        proc = spawn(SERVO, 'trigger:=timer', 'rate_hz:=133.0', 'stale_timeout:=5.0')
        try:
            bus.wait(lambda: bus.state_pub.get_subscription_count() > 0
                     and len(bus.diags.get('cartesian_stiffness_servo', [])) > 0, 30, 'servo up')
            stamp = bus.publish_state(FIGURE3)
            bus.command_for(stamp)
            n0, t0 = len(bus.commands), time.monotonic()
            bus.spin(1.5)
            got = [c for c in bus.commands[n0:] if c[1] == stamp]
            rate = len(got) / (time.monotonic() - t0)
            assert 60.0 < rate < 150.0, rate                       # 133 Hz nominal, shared machine
            assert all(np.allclose(c[2], got[0][2]) for c in got)  # same state, same command
            d = diag_values(bus.last_diag('cartesian_stiffness_servo'))
            assert d['trigger'] == 'timer' and d['mode'] == 'servo'
        finally:
            code, _out, err = stop(proc)
        assert code == 0, err


def test_bad_start_parameter_exits_with_the_reason():
    proc = spawn(SERVO, 'stiffness:=[1000.0, 1000.0, -5.0, 10.0, 10.0, 10.0]', name='servo_bad')
    _out, err = proc.communicate(timeout=60)
    code = proc.returncode
    assert code == 2
    assert 'positive-definite' in err


# ---------------------------------------------------------------- servo node in this process + sim process
@pytest.fixture(scope='class')
def quiet_bus():
    b = Bus('servo_nodes_test_quiet_observer', record_states=False)
    yield b
    b.close()


@pytest.fixture(scope='class')
def inproc(quiet_bus):
    bus = quiet_bus
    from vsa_cubebot_control.nodes.cartesian_stiffness_servo import CartesianStiffnessServoNode
    sim = spawn(SIM, 'initial_configuration:=third', name='sim_inproc')
    tr = create_transport('cartesian_stiffness_servo', backend='dds', domain_id=DOMAIN,
                          params_files=[str(REPO / 'config' / 'cartesian_stiffness_servo.yaml')],
                          parameter_overrides=['torque_rate_limit:=.inf', 'stale_timeout:=1.0'])   # no fallback under load
    node = CartesianStiffnessServoNode(tr)
    thread = threading.Thread(target=tr.spin, daemon=True)
    thread.start()
    try:
        bus.wait(lambda: node.cycles > 300, 40, 'in-process servo cycling')
        yield node, tr
    finally:
        tr.shutdown()
        thread.join(5)
        code, _out, err = stop(sim)
        assert code == 0, err


class TestServoInProcess:
    def test_config_file_declares_every_parameter(self, inproc):
        node, tr = inproc
        assert tr.parameters.undeclared_overrides() == []
        assert tr.get_parameter('stiffness') == [12000.0, 12000.0, 12000.0, 1200.0, 1200.0, 1200.0]


    def test_rejected_parameters_return_the_reason_and_keep_the_old_value(self, inproc):
        node, tr = inproc
        before = tr.get_parameter('stiffness')
        asym = [1000.0 if i == j else 0.0 for i in range(6) for j in range(6)]
        asym[1] = 50.0                                           # K[0][1] != K[1][0]
        r = tr.set_parameters({'stiffness': asym})
        assert not r.successful and 'symmetric' in r.reason
        indefinite = [1000.0, 1000.0, 1000.0, 100.0, -100.0, 100.0]
        r = tr.set_parameters({'stiffness': indefinite})
        assert not r.successful and 'positive-definite' in r.reason
        assert tr.get_parameter('stiffness') == before
        assert np.allclose(np.diag(node.servo.gains.Kp), before)
        r = tr.set_parameters({'algorithm': 'impedance_magic'})
        assert not r.successful and 'jacobian_transpose' in r.reason   # lists what is allowed
        assert tr.get_parameter('algorithm') == 'jacobian_transpose' and node.servo.algorithm == 'jacobian_transpose'
        # atomic: a good value together with a bad one changes nothing
        r = tr.set_parameters({'damping_ratio': 1.0, 'error_frame': 'moon'})
        assert not r.successful and 'error_frame' in r.reason
        assert tr.get_parameter('damping_ratio') == 0.7071 and node.servo.gains.zeta == 0.7071
        ok = tr.set_parameters({'stiffness': [3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0]})
        assert ok.successful and np.allclose(np.diag(node.servo.gains.Kp), [3000.0] * 3 + [300.0] * 3)
        assert tr.set_parameters({'stiffness': before}).successful


    def test_stiffness_topic_sets_the_stiffness_and_rejects_bad_values(self, quiet_bus, inproc):
        bus = quiet_bus
        node, tr = inproc
        full = np.diag([8000.0, 8000.0, 8000.0, 800.0, 800.0, 800.0])
        full[0, 1] = full[1, 0] = 500.0
        bus.wait(lambda: bus.stiff_pub.get_subscription_count() > 0, 10, 'the stiffness subscription')
        bus.stiff_pub.publish(Float64MultiArray(data=full.ravel().tolist()))
        bus.wait(lambda: np.allclose(node.servo.gains.Kp, full), 5, 'stiffness from the topic')
        bad0 = node.bad_messages
        bus.spin(0.1)
        bus.stiff_pub.publish(Float64MultiArray(data=[1.0, 2.0, 3.0]))
        bus.wait(lambda: node.bad_messages > bad0, 5, 'rejection of 3 values')
        assert 'target stiffness' in node._last_problem and '6 diagonal values or 36' in node._last_problem
        assert np.allclose(node.servo.gains.Kp, full)
        assert tr.set_parameters({'stiffness': [12000.0] * 3 + [1200.0] * 3}).successful


    def test_algorithm_switch_while_moving_has_no_torque_jump(self, quiet_bus, inproc):
        bus = quiet_bus
        node, tr = inproc
        p, R = node.servo.current_pose()
        q = node.servo.quaternion()
        target = p + np.array([0.0, 0.0, 0.03])                  # 360 N: below the torque limits
        bus.publish_target(target, [q[1], q[2], q[3], q[0]])
        bus.wait(lambda: np.allclose(node.servo.p_d, target), 5, 'the target step')   # a step: a torque jump
        sent = []                                                 # (monotonic s, tau) of every published command
        fallbacks = node.fallback_cycles
        publish = node.cmd_pub.publish
        node.cmd_pub.publish = lambda m: (sent.append((command_source_stamp_ns(m.layout.dim) * 1e-9,
                                                       np.array(m.data))), publish(m))
        try:
            bus.spin(0.08)                                        # moving fast now
            n_switch = len(sent)
            r = tr.set_parameters({'algorithm': 'dynamic_damping'})
            assert r.successful, r.reason
            bus.spin(0.3)
        finally:
            node.cmd_pub.publish = publish
        assert node.servo.algorithm == 'dynamic_damping'
        assert node.fallback_cycles == fallbacks          # entering the fallback is deliberately not blended
        assert len(sent) > 20
        t = np.array([c[0] for c in sent])
        taus = np.array([c[1] for c in sent])
        # torque change per command, normalised by the time between the joint states they answer
        # (>= 1 ms, the sim's step): on this shared machine the servo sometimes skips states
        rate = np.abs(np.diff(taus, axis=0)).max(axis=1) / np.maximum(np.diff(t), 1e-3)     # Nm/s
        before = rate[max(0, n_switch - 11):n_switch - 1].max()       # the last 10 commands before
        after = rate[n_switch - 1:n_switch + 3].max()                # the commands right after the switch
        assert np.all(np.abs(taus[max(0, n_switch - 11):n_switch + 4]) < LIMIT)   # unsaturated: a jump would show
        # an unblended switch steps by the laws' difference at once: ~150 Nm here (blend_time 0 -> fails)
        assert after < max(3.0 * before, 5000.0), (before, after)
        d = diag_values(bus.last_diag('cartesian_stiffness_servo'))
        assert d['algorithm'] == 'dynamic_damping'
        tr.set_parameters({'algorithm': 'jacobian_transpose'})


# ---------------------------------------------------------------- sim alone
def test_sim_stale_command_gives_zero_torque_and_clamp_publishes_ft(bus):
    sim = spawn(SIM, 'pedestal_clamp:=true', 'command_timeout:=0.2', name='sim_alone')
    try:
        bus.wait(lambda: any(s.name == 'sim_alone' for s in [bus.last_diag('sim_alone')] if s), 30, 'sim up')
        d = bus.last_diag('sim_alone')
        assert 'braked' in d.message
        ft = []
        sub = bus.t.create_subscription(WrenchStamped, '/ft_sensor/wrench', ft.append, QoS.STREAM)
        g = gravity_torque(FIGURE3)
        bus.cmd_pub.publish(Float64MultiArray(data=[1.0, 2.0]))    # wrong length: rejected
        bus.spin(0.2)
        for _ in range(20):
            bus.cmd_pub.publish(Float64MultiArray(data=(g + np.array([0, 0, 0, 0, 0, 30.0, 0])).tolist()))
            bus.spin(0.01)
        bus.wait(lambda: len(ft) > 20, 10, 'F/T wrenches')
        w = ft[-1].wrench
        assert ft[-1].header.frame_id == 'base_link'
        # the clamp reacts to the extra 30 Nm on joint 6: a non-zero moment, finite force
        assert math.sqrt(w.torque.x ** 2 + w.torque.y ** 2 + w.torque.z ** 2) > 5.0
        bus.wait(lambda: 'stale' in bus.last_diag('sim_alone').message, 5, 'stale command diagnostic')
        vals = diag_values(bus.last_diag('sim_alone'))
        assert int(vals['rejected_commands']) == 1
        n0 = len(bus.states)
        bus.spin(0.3)
        efforts = [s.effort for s in bus.states[n0:] if list(s.name) == JOINTS]
        assert efforts and all(np.allclose(e, 0.0) for e in efforts)
        client = ParamClient(DOMAIN, '/sim_alone')
        try:
            ok, reason = client.set('torque_offset', [1.0, 2.0], 'double_array')
            assert not ok and '7 finite values' in reason
            assert client.get('torque_offset') == [0.0] * 7
            assert client.set('pedestal_clamp', False, 'bool')[0]      # release: no more F/T
            bus.spin(0.3)
            n_ft = len(ft)
            bus.spin(0.5)
            assert len(ft) == n_ft
        finally:
            client.close()
        bus.t.destroy(sub)
    finally:
        code, _out, err = stop(sim)
    assert code == 0, err


# ---------------------------------------------------------------- launch file
def test_launch_file_is_valid_and_builds_if_launch_ros_imports(monkeypatch):
    path = REPO / 'launch' / 'cartesian_stiffness_servo.launch.py'
    tree = ast.parse(path.read_text())
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description' for n in tree.body)
    text = path.read_text()
    assert "package_node('cartesian_stiffness_servo'" in text and "package_node('torque_arm_sim'" in text
    if ROS2_CLI_MISSING or RCLPY_MISSING:
        pytest.skip(ROS2_CLI_MISSING or RCLPY_MISSING)
    import importlib.util
    import ament_index_python.packages as aip
    monkeypatch.setattr(aip, 'get_package_share_directory', lambda _pkg: str(REPO))  # installed: test_ros2_packaging
    spec = importlib.util.spec_from_file_location('servo_launch', path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    from launch import LaunchDescription
    assert isinstance(mod.generate_launch_description(), LaunchDescription)


def test_sim_timer_jitter_does_not_skip_ticks(monkeypatch):
    """Timer ticks that wake earlier in their 1 ms period than the first one did must still step and
    publish (one step each); the sim used to anchor on the first wake-up, skip such ticks and bunch
    the next two states (bench: up to ~15 % 'late ticks'). A real gap still catches up."""
    from vsa_cubebot_control.nodes import torque_arm_sim as mod
    tr = create_transport('sim_timer_test', backend='dds', domain_id=DOMAIN)
    try:
        node = mod.TorqueArmSimNode(tr)
        published = []
        monkeypatch.setattr(node, '_publish_state', lambda tau: published.append(node.steps))
        clock = [100.0]
        monkeypatch.setattr(mod.time, 'monotonic', lambda: clock[0])
        # wake-up latencies: 0.4 ms at the first tick, then 0.05..0.3 ms on the same 1 ms grid (ticks closer
        # than half a period to the previous one are still skipped: publishing then would bunch states)
        for k, late in enumerate([0.4e-3, 0.05e-3, 0.3e-3, 0.1e-3, 0.05e-3, 0.2e-3]):
            clock[0] = 100.0 + k * 1e-3 + late
            node._on_timer()
        assert published == [1, 2, 3, 4, 5, 6]
        clock[0] += 3e-3                      # the process stalled for 3 periods: 3 steps, one state
        node._on_timer()
        assert node.steps == 9 and published[-1] == 9
    finally:
        tr.shutdown()


def test_sim_slower_timer_steps_the_same_physics_in_bunches(monkeypatch):
    """tick_rate_hz 250 (publish_rate_hz 250): each 4 ms tick takes 4 steps of 1 ms with the held command,
    so the states it publishes are those the default 1 kHz timer publishes at the same steps, bit for bit;
    a command that arrives mid-period acts from the next tick on. A tick rate the catch-up limit cannot
    keep up with is refused with the reason."""
    from vsa_cubebot_control.errors import InputError
    from vsa_cubebot_control.nodes import torque_arm_sim as mod
    clock = [100.0]
    monkeypatch.setattr(mod.time, 'monotonic', lambda: clock[0])
    runs = {}
    for tick_hz in (1000.0, 250.0):
        tr = create_transport(f'sim_tick_{tick_hz:.0f}', backend='dds', domain_id=DOMAIN,
                              parameter_overrides=[f'tick_rate_hz:={tick_hz}', 'publish_rate_hz:=250.0'])
        try:
            node = mod.TorqueArmSimNode(tr)
            published = []
            monkeypatch.setattr(node, '_publish_state', lambda tau, node=node, published=published: published.append(
                (node.steps, node.sim.q.copy(), node.sim.qdot.copy())))
            period = 1.0 / tick_hz
            clock[0] = 100.0
            for k in range(int(round(0.04 * tick_hz))):            # 40 ms of ticks
                if k * period >= 0.012 and not node._have_command:  # a command from 12 ms on
                    node._on_command(Float64MultiArray(data=[30.0, -20.0, 10.0, 5.0, -2.0, 1.0, 0.5]))
                clock[0] = 100.0 + k * period + 1e-5
                node._on_timer()
            runs[tick_hz] = published
            assert node.overruns == 0 and node.steps == 40, (tick_hz, node.overruns, node.steps)
        finally:
            tr.shutdown()
    fast, slow = runs[1000.0], runs[250.0]
    assert [s for s, _q, _v in fast] == [s for s, _q, _v in slow] == list(range(4, 41, 4))
    for (step, q1, v1), (_, q2, v2) in zip(fast, slow):
        assert np.array_equal(q1, q2) and np.array_equal(v1, v2), step
    assert not np.array_equal(fast[0][1], fast[-1][1])             # the command moved the arm
    tr = create_transport('sim_tick_bad', backend='dds', domain_id=DOMAIN,
                          parameter_overrides=['tick_rate_hz:=40.0'])   # 25 steps a tick > max_catch_up_steps 20
    try:
        with pytest.raises(InputError, match='tick_rate_hz.*max_catch_up_steps'):
            mod.TorqueArmSimNode(tr)
    finally:
        tr.shutdown()


def test_sim_diagnostics_latency_covers_the_recent_window_at_a_bounded_cost():
    """The 2 Hz diagnostics' percentiles come from the last DIAGNOSTICS_WINDOW commands, so their
    cost does not grow with the run (over all samples: 0.4 ms after 20 s, 5 ms after 200 s at
    1 kHz, inside the sim's 1 ms loop); the .npz at shutdown still gets every sample."""
    from vsa_cubebot_control.nodes import torque_arm_sim as mod
    tr = create_transport('sim_diag_test', backend='dds', domain_id=DOMAIN)
    try:
        node = mod.TorqueArmSimNode(tr)
        w = mod.DIAGNOSTICS_WINDOW

        def diag_seconds():
            best = math.inf
            for _ in range(5):
                t0 = time.perf_counter()
                node.publish_diagnostics()
                best = min(best, time.perf_counter() - t0)
            return best
        node._latency[:w] = 300_000                        # 0.3 ms
        node._n_latency = w
        short = diag_seconds()
        n = mod.LATENCY_CAPACITY
        node._latency[:n - w] = 5_000_000                  # an old 5 ms stretch ...
        node._latency[n - w:n] = 300_000                   # ... then the last window at 0.3 ms
        node._n_latency = n
        recent = node.latency_summary(last=w)
        assert recent['p99_ms'] == pytest.approx(0.3) and recent['max_ms'] == pytest.approx(0.3)
        assert node.latency_summary()['p50_ms'] == pytest.approx(5.0)      # the whole run, on demand
        assert diag_seconds() < 3.0 * short + 2e-4, 'diagnostics cost grew with the number of samples'
    finally:
        tr.shutdown()


def test_sim_first_diagnostics_with_latency_samples_is_not_a_cold_start():
    """In a fresh process numpy's first percentile call costs ~6 ms (lazy set-up); the sim's first
    diagnostics with latency samples used to pay it inside the 1 kHz loop (one missed cycle and a
    ~7 ms max latency in every benchmark run). The node now warms it up at start-up."""
    code = '\n'.join([
        'import time, numpy as np',
        'from vsa_cubebot_control.transport import create_transport',
        'from vsa_cubebot_control.nodes.torque_arm_sim import TorqueArmSimNode',
        f"tr = create_transport('sim_cold_test', backend='dds', domain_id={DOMAIN})",
        'node = TorqueArmSimNode(tr)',
        'node._latency[:100] = 300_000; node._n_latency = 100',
        'times = []',
        'for _ in range(3):',
        '    t0 = time.perf_counter(); node.publish_diagnostics(); times.append(time.perf_counter() - t0)',
        'tr.shutdown()',
        'print(" ".join(repr(t) for t in times))'])
    out = subprocess.run([sys.executable, '-c', code], env=make_env(DOMAIN), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    first, *rest = (float(v) for v in out.stdout.split())
    assert first < 3.0 * min(rest) + 1e-3, f'first diagnostics {first * 1e3:.2f} ms vs {min(rest) * 1e3:.2f} ms later'


def test_sim_diagnostics_wait_for_the_next_command_while_commands_flow():
    """The sim's 2 Hz diagnostics go out right after a command arrives (the slack before the next
    tick) while commands flow, and straight from the timer before the first command or when
    commands have stopped."""
    from vsa_cubebot_control.nodes import torque_arm_sim as mod
    from vsa_cubebot_control.nodes._effort_commands import command_dimension
    tr = create_transport('sim_diag_defer_test', backend='dds', domain_id=DOMAIN)
    try:
        node = mod.TorqueArmSimNode(tr)
        sent = []
        node.diag_pub.publish = lambda m: sent.append(m)
        node._on_diagnostics_timer()                       # no command yet: published at once
        assert len(sent) == 1
        cmd = Float64MultiArray(layout=MultiArrayLayout(dim=[command_dimension(7, time.time_ns())]),
                                data=[0.0] * 7)
        node._on_command(cmd)
        node._on_diagnostics_timer()                       # commands flow: deferred ...
        assert len(sent) == 1 and node._diagnostics_due
        node._on_command(cmd)                              # ... to just after the next command
        assert len(sent) == 2 and not node._diagnostics_due
        node._on_command(cmd)
        assert len(sent) == 2                              # once per timer tick, not per command
        node._stale = True                                 # commands stopped: straight from the timer
        node._on_diagnostics_timer()
        assert len(sent) == 3
    finally:
        tr.shutdown()


def test_servo_diagnostics_wait_for_the_next_command_while_joint_states_flow():
    """While joint states drive the loop the servo's 10 Hz diagnostics go out right after the next
    command, in the same callback (the slack before the next joint state), not from the timer at
    any phase, where a joint state arriving meanwhile waits for them; with no joint states (or
    stale ones) the timer publishes them itself."""
    from vsa_cubebot_control.nodes.cartesian_stiffness_servo import CartesianStiffnessServoNode
    tr = create_transport('servo_diag_defer_test', backend='dds', domain_id=DOMAIN)
    try:
        node = CartesianStiffnessServoNode(tr)
        events = []
        node.cmd_pub.publish = lambda m: events.append('cmd')
        node.diag_pub.publish = lambda m: events.append('diag')
        node._on_diagnostics_timer()                      # no joint state yet: at once
        assert events == ['diag']
        state = JointState(header=Header(stamp=Time(sec=0, nanosec=0)), name=JOINTS, position=FIGURE3,
                           velocity=[0.0] * 7)
        node._on_joint_state(state)                       # one cycle: one command (+ the mode change to
        assert events == ['diag', 'cmd', 'diag', 'diag']  # inactive, + autostart's lifecycle activate)
        del events[:]
        node._on_diagnostics_timer()                      # states flow: deferred ...
        assert events == [] and node._diagnostics_due
        node._on_joint_state(state)                       # ... to right after the next command
        assert events == ['cmd', 'diag'] and not node._diagnostics_due
        node._on_joint_state(state)
        assert events[-1] == 'cmd'                        # once per timer tick
        node._last_state_mono -= 10.0                     # joint states stopped: from the timer again
        node._on_diagnostics_timer()
        assert events[-1] == 'diag'
    finally:
        tr.shutdown()


def test_servo_watchdog_sleeps_while_joint_states_flow_and_wakes_when_they_stop():
    """Every joint state re-arms the watchdog timer (Timer.reset), so while states arrive the spin
    loop is not woken between them for nothing: it fires only after a gap of a full period without
    one (a loaded machine makes such gaps); once they stop it fires within its period and, after
    stale_timeout, commands the fallback from the last state."""
    from vsa_cubebot_control.nodes.cartesian_stiffness_servo import CartesianStiffnessServoNode
    tr = create_transport('servo_watchdog_test', backend='dds', domain_id=DOMAIN)
    try:
        node = CartesianStiffnessServoNode(tr)
        watchdog = node._watchdog
        fired, resets, commands = [], [], []
        callback, reset = watchdog.callback, watchdog.reset
        watchdog.callback = lambda: (fired.append(time.monotonic()), callback())
        watchdog.reset = lambda: (resets.append(time.monotonic()), reset())
        node.cmd_pub.publish = lambda m: commands.append(list(m.data))
        end = time.monotonic() + 0.4
        sent = 0
        while time.monotonic() < end:             # ~1 kHz of fresh joint states, spun between them
            node._on_joint_state(JointState(header=Header(stamp=time_msg(tr.now_ns())), name=JOINTS,
                                            position=FIGURE3, velocity=[0.0] * 7))
            sent += 1
            tr.spin_once(0.001)
        assert sent > 50 and len(resets) == sent and len(commands) == sent
        gaps = [b - a for a, b in zip(resets, resets[1:])]
        assert len(fired) <= sum(g >= watchdog.period_s * 0.99 for g in gaps)
        for f in fired:                           # each firing came a full period after the last reset
            assert f - max(r for r in resets if r <= f) >= watchdog.period_s * 0.99
        n_fired = len(fired)
        assert spin_until([tr], lambda: len(fired) > n_fired, 2)
        assert fired[-1] - resets[-1] >= watchdog.period_s * 0.99
        assert spin_until([tr], lambda: node.servo.status.mode == 'fallback', 2)
        assert len(commands) > sent
    finally:
        tr.shutdown()
