"""state_publisher, drawing_markers and servo_markers as real processes on the dds transport."""


import numpy as np
import pytest

from graph_util import Probe, spawn_node
from proc_util import fresh_domain, make_env, stop
from vsa_cubebot_control.arm.dh import DHChain
from vsa_cubebot_control.transport import QoS
from vsa_cubebot_control.transport import messages as m
from vsa_cubebot_control.rotations import matrix_from_wxyz
from vsa_cubebot_control.viz.robot_tree import RobotTree, compose

pytestmark = pytest.mark.integration
URDF = 'config/urdf/vsa_cubebot.urdf'


@pytest.fixture
def domain():
    return fresh_domain()


def _tf_map(messages):
    out = {}
    for msg in messages:
        for tr in msg.transforms:
            T = np.eye(4)
            r = tr.transform.rotation
            T[:3, :3] = matrix_from_wxyz((r.w, r.x, r.y, r.z))
            T[:3, 3] = (tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z)
            out[tr.child_frame_id] = (tr.header.frame_id, T, tr.header.stamp)
    return out


def test_state_publisher_latches_description_and_static_tf_and_follows_joint_states(domain):
    proc = spawn_node(make_env(domain), 'state_publisher', f'urdf_file:={URDF}', 'publish_frequency:=1000.0')
    probe = Probe(domain)
    try:
        pub = probe.t.create_publisher(m.JointState, '/joint_states', QoS.STREAM)
        probe.listen(m.TFMessage, '/tf', QoS.TF)
        assert probe.wait(lambda: pub.get_subscription_count() > 0, 30), proc.stderr.read()[-2000:]
        # late joiners (subscribed after the node published) get the latched description and static TF
        probe.listen(m.String, '/robot_description', QoS.PLAN)
        probe.listen(m.TFMessage, '/tf_static', QoS.PLAN)
        assert probe.wait(lambda: probe.count('/robot_description') and probe.count('/tf_static'), 20)
        text = probe.msgs['/robot_description'][-1].data
        assert text == (__import__('pathlib').Path(__file__).resolve().parent.parent / URDF).read_text()
        chain = DHChain.vsa_cubebot()
        rng = np.random.default_rng(5)
        qs = rng.uniform(-2.5, 2.5, (5, 4))
        names = [f'cube{i}_{k}' for i in range(1, 5) for k in ('motor_1_joint', 'motor_2_joint', 'shaft_joint')]
        for k, q in enumerate(qs):
            pos = np.zeros(12)
            pos[2::3] = q
            pos[0::3] = q + 0.3   # the motors' angles must not leak into the links
            pub.publish(m.JointState(header=m.Header(stamp=m.Time(sec=10 + k, nanosec=5)), name=names,
                                     position=pos.tolist(), velocity=[0.0] * 12, effort=[0.0] * 12))
            assert probe.wait(lambda: probe.count('/tf') >= k + 1, 10)
        # a non-finite position is rejected, the node keeps running and publishes nothing for it
        bad = list(pos)
        bad[2] = float('nan')
        pub.publish(m.JointState(header=m.Header(stamp=m.Time(sec=99)), name=names, position=bad,
                                 velocity=[0.0] * 12, effort=[0.0] * 12))
        probe.wait(lambda: False, 0.5)
        assert probe.count('/tf') == len(qs)
        static = _tf_map(probe.msgs['/tf_static'])
        assert set(static) == {'base_link', 'pen_tip'}
        for k, (msg, q) in enumerate(zip(probe.msgs['/tf'], qs)):
            assert {t.header.stamp.sec for t in msg.transforms} == {10 + k}   # the joint state's stamp
            tf = {c: (p, T) for c, (p, T, _) in {**static, **_tf_map([msg])}.items()}
            T = compose(tf, 'pen_tip', 'base_link')
            assert np.allclose(T, chain.fk(q), atol=1e-9, rtol=0)
        assert proc.poll() is None
    finally:
        probe.close()
        rc, _, err = stop(proc)
    assert 'rejected joint state' in err


def test_state_publisher_without_a_urdf_exits_with_one_line(domain):
    import subprocess
    import sys
    proc = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.nodes.state_publisher', '--transport', 'dds'],
                            env=make_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)   # no parameter file: neither robot_description nor urdf_file
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and len(err.strip().splitlines()) == 1 and 'robot_description' in err and 'urdf_file' in err


def test_servo_markers_draw_target_stiffness_and_wrench(domain):
    proc = spawn_node(make_env(domain), 'servo_markers')
    probe = Probe(domain)
    try:
        base = '/cartesian_stiffness_servo'
        target = probe.t.create_publisher(m.PoseStamped, f'{base}/target_pose', QoS.COMMAND)
        stiff = probe.t.create_publisher(m.Float64MultiArray, f'{base}/target_stiffness', QoS.COMMAND)
        current = probe.t.create_publisher(m.PoseStamped, f'{base}/current_pose', QoS.STREAM)
        wrench = probe.t.create_publisher(m.WrenchStamped, f'{base}/commanded_wrench', QoS.STREAM)
        probe.listen(m.MarkerArray, '/servo_markers/markers', QoS.STREAM)
        assert probe.wait(lambda: wrench.get_subscription_count() > 0 and target.get_subscription_count() > 0
                          and stiff.get_subscription_count() > 0, 30)
        pose = m.Pose(position=m.Point(x=0.5, y=0.1, z=0.8))
        target.publish(m.PoseStamped(header=m.Header(frame_id='base_link'), pose=pose))
        stiff.publish(m.Float64MultiArray(data=[3000.0, 12000.0, 12000.0, 1200.0, 1200.0, 1200.0]))
        current.publish(m.PoseStamped(header=m.Header(frame_id='base_link'),
                                      pose=m.Pose(position=m.Point(x=0.5, y=0.1, z=0.75))))
        probe.wait(lambda: False, 0.5)
        wrench.publish(m.WrenchStamped(header=m.Header(stamp=m.Time(sec=3), frame_id='base_link'),
                                       wrench=m.Wrench(force=m.Vector3(z=150.0))))
        assert probe.wait(lambda: probe.count('/servo_markers/markers') >= 1, 20)
        mk = {(x.ns, x.id): x for x in probe.msgs['/servo_markers/markers'][-1].markers}
        assert set(mk) == {('target_pose', 0), ('target_pose', 1), ('target_pose', 2), ('commanded_stiffness', 0),
                           ('commanded_wrench', 0)}
        e = mk[('commanded_stiffness', 0)]
        # semi-axes = 1 mm x sqrt(k): 3000 N/m along x, 12000 along y and z (identity orientation)
        R = matrix_from_wxyz((e.pose.orientation.w, e.pose.orientation.x, e.pose.orientation.y, e.pose.orientation.z))
        axes = sorted(zip(np.abs(R.T @ [1, 0, 0]), [e.scale.x, e.scale.y, e.scale.z]))[-1][1]
        assert axes == pytest.approx(2e-3 * np.sqrt(3000.0), rel=1e-9)
        assert sorted([e.scale.x, e.scale.y, e.scale.z]) == pytest.approx(
            [2e-3 * np.sqrt(3000.0)] + [2e-3 * np.sqrt(12000.0)] * 2, rel=1e-9)
        w = mk[('commanded_wrench', 0)]
        assert [w.points[0].z, w.points[1].z] == pytest.approx([0.75, 0.75 + 150.0 * 2e-3])   # 2 mm per N
        x_axis = mk[('target_pose', 0)]
        assert (x_axis.points[1].x - x_axis.points[0].x) == pytest.approx(0.1)
    finally:
        probe.close()
        stop(proc)


def test_robot_tree_matches_the_dh_chain_for_the_k1607_too():
    """The generic tree is not tuned to the VSA arm: K-1607 tool plate = its RobotModel FK."""
    from pathlib import Path
    from vsa_cubebot_control.servo.robot_model import RobotModel
    path = Path(__file__).resolve().parent.parent / 'config/urdf/k1607.urdf'
    tree = RobotTree.from_urdf(path.read_text())
    robot = RobotModel.from_urdf(str(path), tip='tool_plate')
    rng = np.random.default_rng(2)
    for q in rng.uniform(-2, 2, (20, 7)):
        positions = dict(zip(robot.joint_names, q))
        tf = {j.child: (j.parent, T) for j, T in tree.fixed_transforms() + tree.joint_transforms(positions)}
        T = compose(tf, 'tool_plate', tree.root_link)
        k = robot.kinematics()
        k.update(q, gravity=False)
        assert np.allclose(T[:3, 3], k.p, atol=1e-9, rtol=0) and np.allclose(T[:3, :3], k.R, atol=1e-9, rtol=0)


def test_state_publisher_follows_the_simulated_k1607(domain):
    """The servo graph: torque_arm_sim's /joint_states (braked, no command) -> state_publisher with the
    K-1607 URDF -> /tf; its tool plate equals the RobotModel FK of the joint state it was stamped with."""
    import subprocess
    import sys
    from pathlib import Path
    from vsa_cubebot_control.servo.robot_model import RobotModel
    env = make_env(domain)
    sim = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.nodes.torque_arm_sim', '--transport', 'dds',
                            '--ros-args', '-p', 'publish_rate_hz:=100.0'],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    pub = spawn_node(env, 'state_publisher', 'urdf_file:=config/urdf/k1607.urdf', 'publish_frequency:=1000.0')
    probe = Probe(domain)
    try:
        probe.listen(m.JointState, '/joint_states', QoS.STREAM)
        probe.listen(m.TFMessage, '/tf', QoS.TF)
        probe.listen(m.TFMessage, '/tf_static', QoS.PLAN)
        assert probe.wait(lambda: probe.count('/tf') >= 20 and probe.count('/tf_static'), 60), \
            (sim.poll(), pub.poll())
        path = Path(__file__).resolve().parent.parent / 'config/urdf/k1607.urdf'
        robot = RobotModel.from_urdf(str(path), tip='tool_plate')
        states = {(s.header.stamp.sec, s.header.stamp.nanosec): s for s in probe.msgs['/joint_states']}
        static = _tf_map(probe.msgs['/tf_static'])
        checked = 0
        for msg in probe.msgs['/tf'][:50]:
            stamp = (msg.transforms[0].header.stamp.sec, msg.transforms[0].header.stamp.nanosec)
            if stamp not in states:
                continue
            q = np.array(states[stamp].position)
            tf = {c: (p, T) for c, (p, T, _) in {**static, **_tf_map([msg])}.items()}
            T = compose(tf, 'tool_plate', 'frame0_base')
            k = robot.kinematics()
            k.update(q, gravity=False)
            assert np.allclose(T[:3, 3], k.p, atol=1e-9, rtol=0) and np.allclose(T[:3, :3], k.R, atol=1e-9, rtol=0)
            checked += 1
        assert checked >= 10
    finally:
        probe.close()
        stop(pub)
        stop(sim)


def test_vsa_cube_sim_publishes_description_and_tf_from_its_own_state(domain):
    """publish_tf: the simulator sends /robot_description and /tf_static (latched, sim time 0) and,
    with every pen tip, a /tf of its shaft angles at the pen tip's stamp; the pen tip composed
    from TF is the published one (1e-9 m), also while module 2 does not answer (the TF keeps the
    true pose); realtime stepping here, so the stamps are whatever the steps are."""
    from vsa_cubebot_control.nodes._trajectory_msgs import trajectory_msg
    from vsa_cubebot_control.nodes._joint_names import preset_names, shaft_names
    sim = spawn_node(make_env(domain), 'vsa_cube_sim', 'publish_tf:=true', 'unresponsive_modules:=[2]',
                     'unresponsive_after_s:=0.1')
    probe = Probe(domain)
    try:
        cmd = probe.t.create_publisher(m.JointTrajectory, '/vsa_cubes/command', QoS.COMMAND)
        probe.listen(m.TFMessage, '/tf', QoS.TF)
        probe.listen(m.PointStamped, '/vsa_cube_sim/pen_tip', QoS.STREAM)
        assert probe.wait(lambda: cmd.get_subscription_count() > 0, 30), sim.stderr.read()[-2000:]
        probe.listen(m.String, '/robot_description', QoS.PLAN)
        probe.listen(m.TFMessage, '/tf_static', QoS.PLAN)
        assert probe.wait(lambda: probe.count('/robot_description') and probe.count('/tf_static'), 20)
        assert probe.msgs['/robot_description'][-1].data == (
            __import__('pathlib').Path(__file__).resolve().parent.parent / URDF).read_text()
        static = _tf_map(probe.msgs['/tf_static'])
        assert set(static) == {'base_link', 'pen_tip'} and {(s.sec, s.nanosec) for _, _, s in static.values()} == {(0, 0)}
        cmd.publish(trajectory_msg(shaft_names(4) + preset_names(4), np.array([0.0]),
                                   np.array([[0.0, 1.2, -1.64, -1.77, 0.5, 0.5, 0.5, 0.5]])))
        assert probe.wait(lambda: probe.count('/vsa_cube_sim/pen_tip') > 60 and probe.count('/tf') > 60, 30)
        tips = {(p.header.stamp.sec, p.header.stamp.nanosec): p.point for p in probe.msgs['/vsa_cube_sim/pen_tip']}
        tfs = {}
        for msg in probe.msgs['/tf']:
            assert len({(t.header.stamp.sec, t.header.stamp.nanosec) for t in msg.transforms}) == 1
            s = msg.transforms[0].header.stamp
            assert [t.child_frame_id for t in msg.transforms] == [f'cube{i}_link' for i in range(1, 5)]
            tfs[(s.sec, s.nanosec)] = msg
        common = sorted(set(tips) & set(tfs))
        assert len(common) > 50 and max(common) > (0, 200_000_000)      # past the fault at 0.1 s
        for stamp in common:
            tf = {c: (p, T) for c, (p, T, _) in {**static, **_tf_map([tfs[stamp]])}.items()}
            T = compose(tf, 'pen_tip', 'base_link')
            tip = tips[stamp]
            assert np.abs(T[:3, 3] - [tip.x, tip.y, tip.z]).max() < 1e-9
        assert sim.poll() is None
    finally:
        probe.close()
        stop(sim)


def test_vsa_cube_sim_with_a_urdf_without_its_joints_exits_with_one_line(domain):
    """publish_tf with the K-1607's URDF (no cube<i>_shaft_joint): one line naming the file and the
    missing joints, exit 2."""
    proc = spawn_node(make_env(domain), 'vsa_cube_sim', 'publish_tf:=true', 'urdf_file:=config/urdf/k1607.urdf')
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and len(err.strip().splitlines()) == 1, err
    assert 'k1607.urdf' in err and 'cube1_shaft_joint' in err
