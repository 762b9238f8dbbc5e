"""Null-space stiffness, joint-limit avoidance and the effort cap (issue 15, item 3):
servo/null_space.py, servo/joint_limits.py and ``CartesianStiffnessServo(effort_cap=True)``.

Every servo-level test runs on both paths (``fast=True`` and the plain reference ``fast=False``);
the fast path's null-space torque (Cholesky solves) is also checked against the reference (the
projector formed explicitly) to 1e-12 on random states, with every new feature on.
"""

import math
import zlib
from fractions import Fraction

import numpy as np
import pytest

from vsa_cubebot_control.arm_setup import load_arm
from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.experiments.nist_static import StaticCase, run_static
from vsa_cubebot_control.servo.laws import LAWS
from vsa_cubebot_control.servo.null_space import NullSpaceStiffness
from vsa_cubebot_control.servo.robot_model import Kinematics, RobotModel, transform
from vsa_cubebot_control.servo.servo import CartesianStiffnessServo
from vsa_cubebot_control.sim.torque_arm import ControlLoop, TorqueArmSim, physics_step_for

ARMS = {name: load_arm(name) for name in ('k1607', 'panda')}
SEEDS = 3
PATHS = pytest.mark.parametrize('fast', [True, False], ids=['fast', 'reference'])


def _exact_null_space_torque(J, M, t0) -> np.ndarray:
    """tau_0 - J^T (J M^-1 J^T)^-1 J M^-1 tau_0 in exact rational arithmetic (the oracle)."""
    def mat(a):
        return [[Fraction(float(x)) for x in row] for row in np.atleast_2d(a)]

    def mul(A, B):
        return [[sum(A[i][k] * B[k][j] for k in range(len(B))) for j in range(len(B[0]))] for i in range(len(A))]

    def solve(A, B):                                   # Gauss-Jordan, exact
        n = len(A)
        W = [A[i][:] + B[i][:] for i in range(n)]
        for c in range(n):
            r = next(r for r in range(c, n) if W[r][c] != 0)
            W[c], W[r] = W[r], W[c]
            W[c] = [x / W[c][c] for x in W[c]]
            for r in range(n):
                if r != c and W[r][c] != 0:
                    f = W[r][c]
                    W[r] = [x - f * y for x, y in zip(W[r], W[c])]
        return [row[n:] for row in W]
    Jf, Mf, tf = mat(J), mat(M), mat(np.reshape(t0, (-1, 1)))
    JT = [list(r) for r in zip(*Jf)]
    z = solve(mul(Jf, solve(Mf, JT)), mul(Jf, solve(Mf, tf)))
    return np.array([float(a[0] - b[0]) for a, b in zip(tf, mul(JT, z))])


@pytest.mark.parametrize('arm', sorted(ARMS))
def test_null_space_torque_does_not_accelerate_the_tool(arm):
    """J M^-1 tau_ns = 0 (dynamically consistent), tau_ns != 0, and both implementations (explicit
    projector, Cholesky solves) equal the exact rational-arithmetic torque."""
    robot = ARMS[arm].robot
    kin = Kinematics(robot, fast=False)
    rng = np.random.default_rng(11)
    for _ in range(6):
        q = rng.uniform(robot.lower, robot.upper) * 0.8
        kin.update(q, inertia=True)
        ns = NullSpaceStiffness(7)
        ns.configure(stiffness=rng.uniform(1, 100, 7), damping=rng.uniform(0, 10, 7), rest=q + rng.normal(0, 0.3, 7))
        qdot = rng.normal(0, 0.5, 7)
        ref = ns.torque(q, qdot, kin.J, kin.M).copy()
        fast = ns.torque_fast(q, qdot, kin.J, kin.M)
        t0 = ns.stiffness * (ns.rest - q) - ns.damping * qdot
        exact = _exact_null_space_torque(kin.J, kin.M, t0)
        # tau_ns = tau_0 - (a term of the size of tau_0): rounding is relative to tau_0, times the
        # conditioning of M and J M^-1 J^T
        for got in (ref, fast):
            assert np.abs(got - exact).max() <= 1e-11 * np.abs(t0).max()
        assert np.linalg.norm(ref) > 1e-3 * np.linalg.norm(t0)
        accel = kin.J @ np.linalg.solve(kin.M, ref)
        assert np.abs(accel).max() <= 1e-9 * np.abs(np.linalg.solve(kin.M, t0)).max()


def test_null_space_parameters_are_checked():
    servo = CartesianStiffnessServo(ARMS['k1607'].robot)
    for name, value in (('null_space_stiffness', -1.0), ('null_space_stiffness', [1.0] * 6),
                        ('null_space_damping', math.nan), ('null_space_rest', [0.0] * 6),
                        ('joint_limit_margin', -0.1), ('joint_limit_margin', 4.0),
                        ('joint_limit_stiffness', math.inf), ('joint_limit_damping', [-1.0] * 7)):
        with pytest.raises(InputError, match=name):
            servo.set_parameter(name, value)
    assert not servo.null_space.active and not servo.joint_limits.active     # off by default


def test_a_six_dof_arm_has_no_null_space():
    urdf = ARMS['k1607'].robot
    six = RobotModel.from_urdf(_six_dof_urdf(), tip='link6')
    assert six.nv == 6 and urdf.nv == 7
    servo = CartesianStiffnessServo(six)
    servo.set_null_space(stiffness=0.0)                 # 0 (off) is accepted
    with pytest.raises(InputError, match='no null space'):
        servo.set_null_space(stiffness=10.0)


def _six_dof_urdf() -> str:
    links = ''.join(f'<link name="link{i}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" '
                    'ixy="0" ixz="0" iyz="0"/></inertial></link>' for i in range(7))
    axes = ['0 0 1', '0 1 0', '0 1 0', '1 0 0', '0 1 0', '1 0 0']
    joints = ''.join(f'<joint name="j{i + 1}" type="revolute"><parent link="link{i}"/><child link="link{i + 1}"/>'
                     f'<origin xyz="0 0 0.2"/><axis xyz="{axes[i]}"/>'
                     '<limit lower="-3" upper="3" effort="50" velocity="2"/></joint>' for i in range(6))
    return f'<robot name="six">{links}{joints}</robot>'


@pytest.mark.parametrize('arm', sorted(ARMS))
@pytest.mark.parametrize('law', sorted(LAWS))
@pytest.mark.parametrize('seed', range(SEEDS))
def test_fast_path_equals_reference_with_every_new_feature_on(arm, law, seed):
    """As test_servo_fast_path.py, with null-space stiffness, joint limits, filters and the cap on: the
    torques agree to 1e-12 of the torque, plus 1e-11 of the null-space spring's joint torque tau_0 (the
    projection subtracts a term of tau_0's size; near the joint limits Panda's J M^-1 J^T is badly
    conditioned, and the two factorisations then differ by up to ~3e-11 Nm; both are within that of
    the exact torque, see the test above)."""
    setup = ARMS[arm]
    rng = np.random.default_rng(zlib.crc32(f"{arm} {law} {seed}".encode()))
    q0 = setup.configurations['figure3']
    servos = []
    for fast in (True, False):
        s = CartesianStiffnessServo(setup.robot, algorithm=law, friction=setup.compensation, fast=fast,
                                    joint_damping=setup.joint_damping, torque_rate_limit=setup.torque_rate_limit * 20,
                                    effort_cap=True, torque_limit=[1e4] * 7)
        s.set_null_space(stiffness=np.linspace(5, 60, 7), damping=2.0, rest=q0 + 0.2)
        lo, hi = setup.robot.lower, setup.robot.upper
        s.set_joint_limit_avoidance(margin=0.3, stiffness=50.0, damping=3.0)
        s.set_target_filter(time_constant=0.01, velocity_limit=1.0, angular_velocity_limit=2.0)
        s.set_stiffness_filter(time_constant=0.01, rate_limit=2e5, rotational_rate_limit=2e4)
        servos.append(s)
    t = 0.0
    inside_seen, servoing = False, 0
    for k in range(15):
        # configurations near the limits now and then (inside the margin), random velocities
        q = q0 + rng.uniform(-0.3, 0.3, 7)
        if k % 3 == 0:
            j = rng.integers(7)
            q[j] = (hi[j] - rng.uniform(0.0, 0.25)) if rng.random() < 0.5 else (lo[j] + rng.uniform(0.0, 0.25))
        qdot = rng.uniform(-0.5, 0.5, 7)
        if k == 4:
            dp, rpy = rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.3, 0.3, 3)
            K = np.r_[rng.uniform(1000, 15000, 3), rng.uniform(100, 1500, 3)]
            for s in servos:
                p, R = s.current_pose()
                s.set_target(p + dp, R @ transform(rpy=rpy)[:3, :3])
                s.set_stiffness(K)
        t += 0.001
        taus = [s.step(q, qdot, t) for s in servos]
        fast, ref = servos
        assert fast.status.mode == ref.status.mode and fast.status.reason == ref.status.reason
        servoing += ref.status.mode == 'servo'
        ns = ref.null_space
        t0 = np.abs(ns.stiffness * (ns.rest - q) - ns.damping * qdot).max()
        assert np.abs(taus[0] - taus[1]).max() <= 1e-12 * np.abs(taus[1]).max() + 1e-11 * t0, k
        assert np.array_equal(servos[0].status.joint_limits, servos[1].status.joint_limits)
        inside_seen |= bool(servos[0].status.joint_limits.any())
    assert inside_seen and servoing >= 10            # (2) falls back where IK cannot reach the target


@pytest.mark.slow
@pytest.mark.parametrize('algorithm, friction', [('jacobian_transpose', False), ('dynamic_damping', False),
                                                 ('jacobian_transpose', True)])
def test_nist_static_stiffness_unchanged_with_null_space_stiffness(algorithm, friction):
    """The paper's static test (K-1607 on the pedestal; without friction, and with the paper's
    stiction): the fitted 6x6 stiffness with a null-space stiffness of 100 Nm/rad toward the start
    posture equals the one without within 1 %."""
    setup = ARMS['k1607']
    case = StaticCase(algorithm, 5000, 500, 'figure3', friction=friction)
    base = run_static(setup, case)

    def null_space_on(servo):
        servo.set_null_space(stiffness=100.0, damping=20.0)
    on = run_static(setup, case, configure=null_space_on)
    assert np.allclose(np.diag(on.fitted) / np.diag(base.fitted), 1.0, atol=0.01)
    assert np.abs(on.fitted - base.fitted).max() <= 0.01 * 500          # every entry, off-diagonal too
    if not friction:
        assert np.allclose(on.ratio(), 1.0, atol=0.01)                   # and still the desired one


@PATHS
def test_null_space_stiffness_moves_the_elbow_to_the_rest_posture_and_the_tool_stays(fast):
    """figure3 -> figure4 of config/nist_servo.yaml: the same tool pose, the elbow 90 deg apart. Law (9)
    (Cartesian damping: no joint damping of its own, which would push the tool as the elbow swings) with
    a projected null-space spring and damper, no plant friction (only the projection is judged): the arm
    swings to the rest posture while the Cartesian spring holds the tool (during the ~2 rad swing the
    uncompensated Coriolis forces of law (9) move it by ~17 mm)."""
    setup = ARMS['k1607']
    period = setup.control_period
    q3, q4 = setup.configurations['figure3'], setup.configurations['figure4']
    sim = TorqueArmSim(setup.robot, dt=physics_step_for(period), q0=q3)
    servo = CartesianStiffnessServo(setup.robot, algorithm='cartesian_damping', stiffness=[5000.0] * 3 + [500.0] * 3,
                                    joint_damping=setup.joint_damping, fast=fast)
    k = 50.0
    servo.set_null_space(stiffness=k, damping=2 * np.sqrt(k * (setup.robot.armature + 1.0)), rest=q4)
    servo.kin.update(q3)
    p0 = servo.kin.p.copy()
    errors = []

    def record(t, q, v, tau):
        servo.kin.update(q)
        errors.append(np.linalg.norm(servo.kin.p - p0))
    ControlLoop(sim, servo.step, period).run(5.0, record)
    assert np.linalg.norm(sim.q - q4) < 0.01 * np.linalg.norm(q3 - q4)
    assert errors[-1] < 1e-4 and max(errors) < 0.025, (errors[-1], max(errors))


#: joint 7 started near its upper limit, the target turned 1 rad further about the tool axis
LIMIT_START = {'k1607': 2.6, 'panda': 2.3}
LIMIT_ROTATIONAL = {'k1607': 150.0, 'panda': 10.0}     # Nm/rad


def _drive_joint_7(arm, avoid, fast):
    setup = ARMS[arm]
    period = setup.control_period
    q0 = setup.configurations['figure3'].copy()
    q0[6] = LIMIT_START[arm]
    sim = TorqueArmSim(setup.robot, dt=physics_step_for(period), q0=q0, friction=setup.friction)
    kr = LIMIT_ROTATIONAL[arm]
    servo = CartesianStiffnessServo(setup.robot, stiffness=[2000.0] * 3 + [kr] * 3, joint_damping=setup.joint_damping,
                                    friction=setup.compensation, torque_rate_limit=setup.torque_rate_limit, fast=fast)
    if avoid:
        # k x margin = 2x the largest pull of the clamped rotation error (kr x max_rotation_error)
        margin = 0.2
        servo.set_joint_limit_avoidance(margin=margin, stiffness=2 * kr * servo.max_rotation_error / margin,
                                        damping=setup.joint_damping[6])
    servo.kin.update(q0)
    p0, R0 = servo.kin.p.copy(), servo.kin.R.copy()
    servo.set_target(p0, R0 @ transform(rpy=[0.0, 0.0, 1.0])[:3, :3])
    qs, inside = [], []

    def record(t, q, v, tau):
        qs.append(q[6])
        inside.append(bool(servo.status.joint_limits.any()))
    ControlLoop(sim, servo.step, period).run(2.0, record)
    return np.array(qs), any(inside), setup.robot.upper[6]


@pytest.mark.parametrize('arm', sorted(ARMS))
@PATHS
def test_joint_limit_avoidance_keeps_a_driven_joint_out_of_its_limit(arm, fast):
    q7, _, upper = _drive_joint_7(arm, False, fast)
    assert q7.max() > upper + 0.05                       # the target drives joint 7 through its URDF limit
    q7, inside, upper = _drive_joint_7(arm, True, fast)
    assert inside and q7.max() < upper                   # the repulsion acted and the joint stayed out


@PATHS
def test_torque_limits_are_capped_at_the_urdf_effort_limits(fast):
    setup = ARMS['panda']
    effort = setup.robot.effort_limit                    # 87 x4, 12 x3 Nm (config/urdf/panda.urdf)
    asked = [100.0, 50.0, 100.0, 50.0, 5.0, 20.0, 20.0]
    servo = CartesianStiffnessServo(setup.robot, effort_cap=True, torque_limit=asked,
                                    fast=fast)
    assert np.array_equal(servo.torque_limit, np.minimum(asked, effort))
    assert servo.torque_limit_capped.tolist() == [True, False, True, False, False, True, True]
    q = setup.configurations['figure3']
    servo.kin.update(q)
    p, R = servo.kin.p.copy(), servo.kin.R.copy()
    servo.set_stiffness([1e5] * 3 + [1e4] * 3)
    servo.set_target(p + [0.2, 0.2, 0.2], R @ transform(rpy=[0.5, 0.5, 0.5])[:3, :3])
    tau = servo.step(q, np.zeros(7), 0.0)
    assert servo.status.saturated.any()
    assert np.all(np.abs(tau) <= np.minimum(servo.torque_limit, effort) + 1e-12)
    assert np.isclose(np.abs(tau[0]), 87.0)              # asked for 100, got the URDF's 87
    servo.set_effort_cap(False)                          # off: the asked-for limit, as before
    assert servo.torque_limit[0] == 100.0
    assert np.abs(servo.step(q, np.zeros(7), 0.001)[0]) == 100.0
