"""Law (2) along a filtered target (issue 15): each cycle's IK starts from the last q_d
(``CartesianStiffnessServo.target_ik``), the compiled cycle runs those cycles, and the C IK loop
(``_servo_kernel.ik_solve``) gives numpy's numbers.

Shown here: the compiled, pure-Python and reference paths agree over a whole transition (1e-12 of
the torque, q_d to 1e-11 rad) with every cycle compiled; every q_d puts the tool on that cycle's
target to the IK tolerance (1e-10); q_d moves continuously along the target path (each cycle's step
is the minimum-norm step J^+ dx of the target's step, within 5 %), while IK from the joint state jumps with
the arm's self-motion; a fresh unfiltered far target is solved from the joint state and converges.
"""

import math

import numpy as np
import pytest

from test_servo_fast_path import ARMS
from vsa_cubebot_control.errors import UnreachableError
from vsa_cubebot_control.servo import ik as ik_module
from vsa_cubebot_control.servo import kernel as kernel_module
from vsa_cubebot_control.servo.ik import solve_ik
from vsa_cubebot_control.servo.pose_error import pose_error
from vsa_cubebot_control.servo.robot_model import Kinematics, transform
from vsa_cubebot_control.servo.servo import CartesianStiffnessServo

#: a compiled-kernel test skips only where VSA_CUBEBOT_KERNEL=python asks for the Python cycle; a kernel
#: that is not built fails it (make setup and colcon build it), as test_servo_fast_path does
#: VSA_CUBEBOT_KERNEL=python on a machine without the built kernel: the compiled cases cannot run
#: (with the kernel built they run all the same: they ask for it by name)
PYTHON_ONLY = kernel_module.requested() == 'python' and not kernel_module.available()
COMPILED = pytest.mark.skipif(PYTHON_ONLY, reason=f'{kernel_module.ENV_VAR}=python and the kernel not built: '
                              'the pure-Python cycle is asked for')
PATHS = ((True, 'compiled'), (True, 'python'), (False, 'auto'))


def _servo(setup, fast=True, kernel='python', filtered=True):
    s = CartesianStiffnessServo(setup.robot, algorithm='joint_stiffness', stiffness=[3000.0] * 3 + [300.0] * 3,
                                joint_damping=setup.joint_damping, friction=setup.compensation, fast=fast,
                                kernel=kernel, effort_cap=True)
    if filtered:
        s.set_target_filter(time_constant=0.05, velocity_limit=0.08, angular_velocity_limit=0.6)
    return s


def _residual(kin, q, p, R):
    kin.update(q, gravity=False)
    return float(np.linalg.norm(pose_error(kin.p, kin.R, p, R)))


@COMPILED
@pytest.mark.parametrize('arm', sorted(ARMS))
def test_law2_filtered_transition_is_compiled_and_agrees_with_the_reference(arm):
    setup = ARMS[arm]
    q = setup.configurations['figure3']
    servos = [_servo(setup, fast, kernel) for fast, kernel in PATHS]
    for s in servos:
        s.set_null_space(stiffness=20.0, damping=2.0)
        s.step(q, np.zeros(7), 0.0)
    p, R = servos[-1].current_pose()
    p_c, R_c = p + [0.06, -0.05, 0.06], R @ transform(rpy=[0.4, -0.3, 0.6])[:3, :3]
    for s in servos:
        s.set_target(p_c, R_c)
    kin = Kinematics(setup.robot)
    rng = np.random.default_rng(3)
    for k in range(1, 1201):
        qk = q + 0.02 * np.sin(0.003 * k + np.arange(7))
        v = rng.uniform(-0.2, 0.2, 7)
        taus = [s.step(qk, v, k * 0.001) for s in servos]
        ref = servos[-1]
        assert all(s.status.mode == 'servo' for s in servos), k
        for s, tau in zip(servos[:-1], taus[:-1]):
            assert np.abs(tau - taus[-1]).max() <= 1e-12 * np.abs(taus[-1]).max(), (k, s.kernel)
            assert np.abs(s._q_d - ref._q_d).max() <= 1e-11, (k, s.kernel)
            assert np.abs(s.p_d - ref.p_d).max() <= 1e-12 and np.abs(s.R_d - ref.R_d).max() <= 1e-12, k
        assert _residual(kin, ref._q_d, ref.p_d, ref.R_d) < 1e-10, k    # the IK's accuracy, every cycle
    assert ref.command_filter.p_c is not None                         # still in transition at the end
    assert servos[0]._compiled.cycles == 1200                          # every cycle of it compiled


@pytest.mark.parametrize('arm', sorted(ARMS))
def test_q_d_moves_continuously_along_a_filtered_target(arm):
    """The arm's joint state wanders (self-motion included): q_d's step per cycle stays the
    minimum-norm step of the target's step (within 5 %), from the last q_d; the IK from the
    joint state (the old rule) jumps by the wander, more than 5x that."""
    setup = ARMS[arm]
    q = setup.configurations['figure3']
    s = _servo(setup)
    s.step(q, np.zeros(7), 0.0)
    p, R = s.current_pose()
    s.set_target(p + [0.05, 0.04, -0.03], R @ transform(rpy=[0.2, 0.3, -0.2])[:3, :3])
    kin = Kinematics(setup.robot)
    last_qd = last_x = None
    warm_ratio, cold_ratio = [], []
    for k in range(1, 301):
        qk = q + 0.1 * np.sin(0.02 * k + np.arange(7))        # ~2e-3 rad per cycle
        s.step(qk, np.zeros(7), k * 0.001)
        q_d = s._q_d.copy()
        if last_qd is not None:
            kin.update(last_qd, gravity=False)
            dx = pose_error(kin.p, kin.R, s.p_d, s.R_d)           # the target's step (from last q_d's pose)
            min_norm = float(np.linalg.norm(np.linalg.pinv(kin.J) @ dx))
            warm_ratio.append(float(np.linalg.norm(q_d - last_qd)) / min_norm)
            cold = solve_ik(kin, s.p_d, s.R_d, qk)
            cold_ratio.append(float(np.linalg.norm(cold - last_qd)) / min_norm)
        last_qd = q_d
    assert max(warm_ratio) < 1.05, max(warm_ratio)
    assert np.median(cold_ratio) > 5.0, np.median(cold_ratio)


@pytest.mark.parametrize('kernel', ['compiled', 'python'])
@pytest.mark.parametrize('arm', sorted(ARMS))
def test_a_fresh_far_target_is_solved_from_the_joint_state(arm, kernel):
    if kernel == 'compiled':
        if PYTHON_ONLY:
            pytest.skip(f'{kernel_module.ENV_VAR}=python and the kernel not built: the pure-Python cycle is asked for')
        assert kernel_module.available(), kernel_module.IMPORT_ERROR
    setup = ARMS[arm]
    q = setup.configurations['figure3']
    s = _servo(setup, kernel=kernel)
    s.step(q, np.zeros(7), 0.0)
    p, R = s.current_pose()
    s.set_target(p + [0.01, 0.0, 0.0], R)
    for k in range(1, 21):                                       # a transition: q_d seeds exist
        s.step(q, np.zeros(7), k * 0.001)
    s.set_target_filter(time_constant=0.0, velocity_limit=math.inf, angular_velocity_limit=math.inf)
    far = (p + [-0.15, 0.2, -0.1], R @ transform(rpy=[0.5, -0.4, 0.3])[:3, :3])
    s.set_target(*far)                                           # unfiltered: applies at once
    q1 = q + 0.01
    s.step(q1, np.zeros(7), 0.021)
    assert s.status.mode == 'servo'
    kin = Kinematics(setup.robot)
    assert _residual(kin, s._q_d, *far) < 1e-10
    assert np.array_equal(s._q_d, solve_ik(setup.robot.kinematics(), *far, q1))   # from q, not from a seed


@pytest.mark.parametrize('arm', sorted(ARMS))
@pytest.mark.parametrize('offsets', [False, True])
def test_c_ik_loop_gives_numpys_numbers(arm, offsets, monkeypatch):
    setup = ARMS[arm]
    robot = setup.robot
    if offsets:
        robot = robot.with_offsets(tool=transform([0.01, -0.02, 0.1], rpy=[0.1, 0.2, 0.3]),
                                   reference=transform([0.3, 0.1, -0.2], rpy=[0.0, 0.0, 0.7]))
    rng = np.random.default_rng(11)
    q0 = setup.configurations['figure3']
    kin = robot.kinematics()
    cases = []
    for _ in range(10):
        kin.update(q0 + rng.uniform(-0.6, 0.6, 7), gravity=False)
        cases.append((kin.p.copy(), kin.R.copy(), q0 + rng.uniform(-0.3, 0.3, 7)))
    if kernel_module.wanted('auto'):                            # (built, and VSA_CUBEBOT_KERNEL allows it)
        assert kernel_module.ik_loop(robot.kinematics()) is not None
    far = robot.reference[:3, 3] + [5.0, 0.0, 0.0]              # out of reach
    results = []
    for loop in (kernel_module.ik_loop, lambda kin: None):      # C, then numpy
        monkeypatch.setattr(ik_module, 'ik_loop', loop)
        results.append([solve_ik(robot.kinematics(), p, R, q) for p, R, q in cases])
        with pytest.raises(UnreachableError):
            solve_ik(robot.kinematics(), far, np.eye(3), q0, max_iter=30)
    for a, b, (p, R, _) in zip(*results, cases):
        assert np.abs(a - b).max() <= 1e-9                      # (one iteration more or less at the tolerance)
        assert _residual(robot.kinematics(), a, p, R) < 1e-10
