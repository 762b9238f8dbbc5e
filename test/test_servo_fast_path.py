"""The servo's fast path (``CartesianStiffnessServo(fast=True)``, the default) against the plain
reference code (``fast=False``: laws.py's ``feedback`` + ``torque``, ``Limits.saturate``, the
general ``Kinematics.update``), which stays the oracle.

Random configurations, velocities, gains, targets, offsets and limits, both arms, every law, a
short sequence of cycles per case (rate limits, a law switch with blending, a NaN state -> fallback
and back): every torque agrees to 1e-12 relative (max-norm), and so do the status flags.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vsa_cubebot_control.arm_setup import load_arm
from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.servo.laws import LAWS
from vsa_cubebot_control.servo.robot_model import Kinematics, transform
from vsa_cubebot_control.servo import kernel as kernel_module
from vsa_cubebot_control.servo.servo import CartesianStiffnessServo

RTOL = 1e-12
#: the compiled kernel is tested wherever it is built; make setup builds it (test_compiled_kernel_is_built)
KERNELS = [pytest.param('compiled', marks=pytest.mark.skipif(not kernel_module.available(),
                                                             reason='compiled servo kernel not built')), 'python']
ARMS = {name: load_arm(name) for name in ('k1607', 'panda')}


def _spd(rng, scale, n=6):
    A = rng.normal(size=(n, n))
    return (A @ A.T + n * np.eye(n)) * scale / n


def _configure(rng, setup, law, fast, kernel='python'):
    n = setup.robot.nv
    servo = CartesianStiffnessServo(setup.robot, algorithm=law, friction=setup.compensation, fast=fast,
                                    joint_damping=rng.uniform(0, 600, n), blend_time=0.005, kernel=kernel)
    kp = np.diag(np.r_[rng.uniform(500, 20000, 3), rng.uniform(50, 2000, 3)])
    servo.set_stiffness(kp if rng.random() < 0.5 else kp + 0.3 * _spd(rng, 300.0))
    servo.set_damping_ratio(rng.uniform(0.2, 2.0))
    servo.set_cartesian_damping(_spd(rng, 300.0))
    servo.set_joint_space_damping(rng.uniform(1, 40))
    servo.set_self_motion(stiffness=rng.uniform(0, 4000), damping=rng.uniform(0, 100))
    servo.set_error_frame('tool' if rng.random() < 0.5 else 'world')
    if rng.random() < 0.4:
        servo.set_tool(np.r_[rng.uniform(-0.1, 0.1, 3), rng.uniform(-1, 1, 3)])
    if rng.random() < 0.3:
        servo.set_reference(np.r_[rng.uniform(-0.2, 0.2, 3), rng.uniform(-1, 1, 3)])
    servo.set_torque_limit(rng.uniform(20, 400, n))        # low enough to saturate sometimes
    rate = rng.uniform(2000, 50000, n)
    if rng.random() < 0.3:
        rate[rng.integers(n)] = math.inf
    servo.set_torque_rate_limit(rate)
    servo.set_max_cartesian_error(rng.uniform(0.02, 0.3), rng.uniform(0.1, 1.0))
    servo.set_stale_timeout(1.0)
    return servo


def _close(a, b):
    return np.abs(a - b).max() <= RTOL * max(np.abs(b).max(), 1e-300)


@pytest.mark.parametrize('kernel', KERNELS)
@pytest.mark.parametrize('arm', sorted(ARMS))
@pytest.mark.parametrize('law', sorted(LAWS))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_fast_path_equals_reference(kernel, arm, law, seed):
    """Both fast cycles, the compiled one (servo/kernel.py) and the pure-Python one, against the reference."""
    setup = ARMS[arm]
    n = setup.robot.nv
    q0 = setup.configurations['figure3']
    servos = [_configure(np.random.default_rng(seed), setup, law, fast, kernel) for fast in (True, False)]
    assert servos[0].kernel == kernel
    rng = np.random.default_rng(seed + 1)
    q = q0 + rng.uniform(-0.4, 0.4, n)
    kin = Kinematics(setup.robot)
    kin.update(q)
    target = (kin.p + rng.uniform(-0.05, 0.05, 3), kin.R @ transform(rpy=rng.uniform(-0.3, 0.3, 3))[:3, :3])
    if rng.random() < 0.8:
        for s in servos:
            s.set_target(*target)
    other = sorted(LAWS)[rng.integers(len(LAWS))]
    t = 0.0
    servo_cycles = 0
    for k in range(12):
        qdot = rng.uniform(-1.0, 1.0, n)
        qk = q + 0.01 * k * rng.uniform(-1, 1, n)
        if k == 6:
            qdot[rng.integers(n)] = math.nan                # fallback cycle, then back (blended)
        if k == 8:
            for s in servos:
                s.set_algorithm(other)                      # bumpless switch (blending)
        t += 0.001 if k != 3 else 0.0                       # one repeated time stamp (rate step 0)
        taus = [s.step(qk, qdot, t) for s in servos]
        fast, ref = servos
        assert _close(taus[0], taus[1]), (k, taus[0] - taus[1])
        assert fast.status.mode == ref.status.mode and fast.status.reason == ref.status.reason
        servo_cycles += ref.status.mode == 'servo'
        assert fast.status.blending == ref.status.blending
        assert fast.status.error_clamped == ref.status.error_clamped
        assert np.array_equal(fast.status.saturated, ref.status.saturated)
        assert np.array_equal(fast.status.rate_limited, ref.status.rate_limited)
        assert _close(fast.wrench, ref.wrench)
    for a, b in zip(fast.current_pose(), ref.current_pose()):
        assert _close(a, b)
    assert _close(fast.quaternion('xyzw'), ref.quaternion('xyzw'))
    if kernel == 'compiled':       # the compiled cycle did the ordinary cycles, not the Python path
        # (the Python path only for the first cycle, the first after a switch, a new IK target)
        assert fast._compiled.cycles >= servo_cycles - 3, (fast._compiled.cycles, servo_cycles)


@pytest.mark.parametrize('arm', sorted(ARMS))
def test_fast_kinematics_equals_reference(arm):
    robot = ARMS[arm].robot
    fast, ref = Kinematics(robot), Kinematics(robot, fast=False)
    assert fast._plain                                      # the fast branch is the one under test
    rng = np.random.default_rng(7)
    for _ in range(100):
        q, v = rng.uniform(robot.lower, robot.upper), rng.uniform(-2, 2, robot.nv)
        heavy = bool(rng.random() < 0.5)
        fast.update(q, v, inertia=heavy)
        ref.update(q, v, inertia=heavy)
        for name in ('p', 'R', 'J', 'g') + (('M', 'nle') if heavy else ()):
            assert _close(getattr(fast, name), getattr(ref, name)), name


def test_fast_path_is_the_default_and_reference_is_plain():
    setup = ARMS['k1607']
    assert CartesianStiffnessServo(setup.robot).fast
    ref = CartesianStiffnessServo(setup.robot, fast=False)
    assert ref._servo.__func__ is CartesianStiffnessServo._servo and not ref.kin.fast


def test_compiled_kernel_is_built(monkeypatch):
    """make setup / colcon build the C kernel; only an explicit VSA_CUBEBOT_KERNEL=python opts out of
    building it (a kernel that is built is checked all the same)."""
    if kernel_module.requested() == 'python' and not kernel_module.available():
        pytest.skip(f'{kernel_module.ENV_VAR}=python and the kernel not built: the pure-Python cycle is asked for')
    assert kernel_module.available(), kernel_module.IMPORT_ERROR
    monkeypatch.delenv(kernel_module.ENV_VAR, raising=False)   # the default
    assert CartesianStiffnessServo(ARMS['k1607'].robot).kernel == 'compiled'


def test_kernel_selection_and_clean_fallback(monkeypatch):
    robot = ARMS['panda'].robot
    assert CartesianStiffnessServo(robot, kernel='python').kernel == 'python'
    assert CartesianStiffnessServo(robot, fast=False, kernel='compiled').kernel == 'reference'
    with pytest.raises(InputError, match='kernel'):
        CartesianStiffnessServo(robot, kernel='numba')
    monkeypatch.setenv(kernel_module.ENV_VAR, 'python')
    assert CartesianStiffnessServo(robot).kernel == 'python'          # 'auto' follows the environment
    monkeypatch.setenv(kernel_module.ENV_VAR, 'fortran')
    with pytest.raises(InputError, match=kernel_module.ENV_VAR):
        CartesianStiffnessServo(robot)
    monkeypatch.delenv(kernel_module.ENV_VAR)
    # the extension missing (no compiler at install time): 'auto' runs the Python path, 'compiled' says why
    monkeypatch.setattr(kernel_module, '_servo_kernel', None)
    monkeypatch.setattr(kernel_module, 'IMPORT_ERROR', 'No module named _servo_kernel')
    servo = CartesianStiffnessServo(robot)
    assert servo.kernel == 'python'
    q = ARMS['panda'].configurations['figure3']
    assert np.all(np.isfinite(servo.step(q, np.zeros(robot.nv), 0.0)))
    with pytest.raises(InputError, match='No module named _servo_kernel'):
        CartesianStiffnessServo(robot, kernel='compiled')
