"""Lifecycle of the servo core on the simulated arms: hold (inactive), activate, deactivate.

Issue 15 item 1: inactive = gravity compensation + joint damping only; on activate the target is
the current pose and the stiffness ramps up over ``activation_ramp_s`` (nothing jumps); on
deactivate the servo holds with gravity + damping. Torques are checked cycle by cycle against
the model (Pinocchio's generalized gravity on its own data) and against a naive switch-on.
"""

import math

import numpy as np
import pinocchio as pin
import pytest

from vsa_cubebot_control.arm_setup import load_arm
from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.servo.activation import StiffnessRamp
from vsa_cubebot_control.servo.servo import CartesianStiffnessServo
from vsa_cubebot_control.sim.torque_arm import ControlLoop, TorqueArmSim, physics_step_for

ARMS = ('k1607', 'panda')
LAWS = ('jacobian_transpose', 'augmented_jacobian_transpose', 'operational_space', 'cartesian_damping',
        'dynamic_damping', 'joint_stiffness')
# cartesian_damping (9) with its default 400 N s/m is unstable on the Panda's light wrist whatever the
# lifecycle does (it is before activation is involved): left out there
CASES = [(a, law) for a in ARMS for law in LAWS if not (a == 'panda' and law == 'cartesian_damping')]


@pytest.fixture(scope='module')
def arms():
    return {name: load_arm(name) for name in ARMS}


def _setup(arm, law='jacobian_transpose', ramp=0.5, push=0.3):
    """The arm (plant friction as the set-up has it) pushed at ``push`` rad/s on every joint, and a
    servo compensating the model friction, held (inactive)."""
    period = arm.control_period
    sim = TorqueArmSim(arm.robot, dt=physics_step_for(period), q0=arm.configurations['figure3'],
                       friction=arm.friction)
    sim.qdot[:] = push
    servo = CartesianStiffnessServo(arm.robot, algorithm=law, stiffness=[5000.0] * 3 + [500.0] * 3,
                                    joint_damping=arm.joint_damping, friction=arm.compensation,
                                    fallback_damping=arm.joint_damping)
    servo.set_activation_ramp(ramp)
    servo.hold()
    return sim, servo, period


class Recorder:
    def __init__(self, servo):
        self.servo, self.t, self.q, self.v, self.tau, self.p, self.mode = servo, [], [], [], [], [], []

    def __call__(self, t, q, v, tau):
        self.t.append(t)
        self.q.append(q.copy())
        self.v.append(v.copy())
        self.tau.append(np.array(tau))
        self.p.append(self.servo.kin.p.copy())
        self.mode.append(self.servo.status.mode)

    def steps(self):
        """Largest joint-torque change from one cycle to the next (Nm), per cycle."""
        return np.abs(np.diff(np.array(self.tau), axis=0)).max(axis=1)


def _hold_torque(arm, q, v):
    data = arm.robot.model.createData()
    return pin.computeGeneralizedGravity(arm.robot.model, data, q) - arm.joint_damping * v


# ---------------------------------------------------------------- the ramp
def test_ramp_is_smoothstep_from_zero_to_one_with_flat_ends():
    ramp = StiffnessRamp(0.4)
    assert ramp.scale(10.0) == 0.0            # starts at the first call
    u = np.linspace(0.0, 1.0, 41)
    s = np.array([ramp.scale(10.0 + 0.4 * x) for x in u])
    np.testing.assert_allclose(s, 3 * u ** 2 - 2 * u ** 3, atol=1e-12)
    assert np.all(np.diff(s) >= 0) and s[-1] == 1.0 and ramp.scale(99.0) == 1.0
    h = 1e-6                                   # ds/dt vanishes at both ends: no torque-rate step either
    assert (ramp.scale(10.0 + h) - ramp.scale(10.0)) / h < 1e-4
    assert (ramp.scale(10.4) - ramp.scale(10.4 - h)) / h < 1e-4
    assert ramp.scale(9.0) == 0.0              # a clock that runs back holds zero
    assert StiffnessRamp(0.0).scale(3.0) == 1.0
    for bad in (-0.1, math.nan, math.inf, 'soon'):
        with pytest.raises(InputError, match='activation_ramp_s'):
            StiffnessRamp(bad)


def test_servo_rejects_a_bad_ramp_time_by_name(arms):
    servo = CartesianStiffnessServo(arms['panda'].robot)
    with pytest.raises(InputError, match='activation_ramp_s'):
        servo.set_parameter('activation_ramp_s', -1.0)
    servo.set_parameter('activation_ramp_s', 2.0)
    assert servo.activation_ramp_s == 2.0


# ---------------------------------------------------------------- inactive: gravity + damping only
@pytest.mark.parametrize('arm_name', ARMS)
def test_inactive_commands_exactly_gravity_plus_joint_damping(arms, arm_name):
    arm = arms[arm_name]
    sim, servo, period = _setup(arm)
    servo.kin.update(sim.q)
    servo.set_target(servo.kin.p + [0.1, 0.0, 0.0], servo.kin.R)   # a target while held changes nothing
    rec = Recorder(servo)
    ControlLoop(sim, servo.step, period).run(0.5, rec)
    assert set(rec.mode) == {'inactive'}
    for q, v, tau in zip(rec.q, rec.v, rec.tau):
        np.testing.assert_allclose(tau, _hold_torque(arm, q, v), atol=1e-9)
    assert np.abs(sim.qdot).max() < 0.05 * 0.3          # the push is damped out, the arm does not fall


# ---------------------------------------------------------------- activate
def _activation_run(arm, law, naive=False, ramp=0.5):
    """Held while pushed; activated 0.15 s later (the arm still moving); 1 s active."""
    sim, servo, period = _setup(arm, law, ramp)
    servo.kin.update(sim.q)
    start_p, start_R = servo.kin.p.copy(), servo.kin.R.copy()
    rec = Recorder(servo)
    loop = ControlLoop(sim, servo.step, period)
    loop.run(0.15, rec)
    k = len(rec.tau)
    if naive:    # what a servo without a lifecycle does: full stiffness at once, towards an old target
        servo.set_activation_ramp(0.0)
        servo.activate()
        servo._switch_pending = False
        servo.set_target(start_p, start_R)
    else:
        servo.set_target(start_p + [0.1, 0.0, 0.0], start_R)       # sent while inactive: discarded
        servo.activate()
    loop.run(1.0, rec)
    return rec, k, period


@pytest.mark.parametrize('arm_name, law', CASES)
def test_activation_starts_from_the_current_pose_without_a_torque_jump(arms, arm_name, law):
    arm = arms[arm_name]
    rec, k, period = _activation_run(arm, law)
    steps = rec.steps()
    before = steps[k - 10:k - 1].max()            # the held arm being damped, just before activation
    window = steps[k - 1:k + int(round(0.5 / period))].max()   # activation and the ramp's first 0.5 s
    assert rec.mode[k - 1] == 'inactive' and rec.mode[k] == 'servo'
    # the first active command equals the last held one (blend); no later cycle changes by more than
    # 10 % of what the arm's torque-rate limit allows per cycle (990 Nm/s Panda, 10000 Nm/s K-1607)
    np.testing.assert_allclose(rec.tau[k], rec.tau[k - 1], atol=1e-9)
    bound = 0.1 * arm.torque_rate_limit * period
    print(f'{arm_name} {law}: largest change per cycle {window:.4f} Nm after activation, {before:.4f} Nm '
          f'before (bound {bound:.3f} Nm)')
    assert window <= bound, (window, before, bound)
    naive, kn, _ = _activation_run(arm, law, naive=True)
    jump = naive.steps()[kn - 1:kn + 3].max()
    print(f'  naive switch-on: {jump:.2f} Nm in one cycle')
    assert jump > 20 * max(window, bound / 10), (jump, window)
    # the target is where the arm was at activation (the 10 cm target sent while held is gone):
    # the arm, still moving then, stops within a few mm of that pose
    p_act = rec.p[k]
    drift = max(np.linalg.norm(p - p_act) for p in rec.p[k:])
    assert drift < 0.01, f'moved {drift * 1e3:.1f} mm after activation'
    assert np.linalg.norm(rec.servo.p_d - p_act) < 1e-12


def test_stiffness_ramps_up_over_activation_ramp_s(arms):
    """Arm standing still (q fixed), 1 cm target offset during the ramp: the commanded wrench is
    s(t) Kp e with s the smoothstep, reaching Kp e at activation_ramp_s, not before."""
    arm = arms['panda']
    servo = CartesianStiffnessServo(arm.robot, stiffness=[4000.0] * 3 + [400.0] * 3, joint_damping=arm.joint_damping)
    servo.set_activation_ramp(0.8)
    servo.hold()
    q, v = np.array(arm.configurations['figure3'], dtype=float), np.zeros(7)
    servo.step(q, v, 0.0)
    servo.activate()
    servo.step(q, v, 1.0)                          # activation: target = this pose, s = 0
    p, R = servo.current_pose()
    servo.set_target(p + [0.0, 0.0, 0.01], R)
    for t in np.linspace(1.0, 2.0, 26):
        servo.step(q, v, t)
        u = min(max((t - 1.0) / 0.8, 0.0), 1.0)
        expected = 4000.0 * 0.01 * (3 * u ** 2 - 2 * u ** 3)
        assert servo.wrench[2] == pytest.approx(expected, abs=1e-9), t
        assert servo.stiffness_scale == pytest.approx(3 * u ** 2 - 2 * u ** 3, abs=1e-12)


@pytest.mark.parametrize('arm_name', ARMS)
def test_a_target_step_during_the_ramp_meets_a_growing_stiffness(arms, arm_name):
    """A 5 cm target step 50 ms after activation: with the ramp the largest torque change per cycle is
    smaller than at full stiffness at once (activation_ramp_s = 0)."""
    arm = arms[arm_name]
    peaks = {}
    for ramp in (1.0, 0.0):
        sim, servo, period = _setup(arm, ramp=ramp, push=0.0)
        loop = ControlLoop(sim, servo.step, period)
        loop.run(0.1)
        servo.activate()
        loop.run(0.05)
        p, R = servo.current_pose()
        servo.set_target(p + [0.0, 0.0, 0.05], R)
        rec = Recorder(servo)
        loop.run(0.3, rec)
        peaks[ramp] = rec.steps().max()
    assert peaks[1.0] < 0.25 * peaks[0.0], peaks


# ---------------------------------------------------------------- deactivate
@pytest.mark.parametrize('arm_name', ARMS)
def test_deactivate_holds_with_gravity_and_damping(arms, arm_name):
    arm = arms[arm_name]
    sim, servo, period = _setup(arm, ramp=0.2, push=0.0)
    loop = ControlLoop(sim, servo.step, period)
    servo.activate()
    loop.run(0.5)
    p, R = servo.current_pose()
    servo.set_target(p + [0.0, 0.02, 0.0], R)
    loop.run(1.5)                                  # settled at the new target
    servo.hold()
    rec = Recorder(servo)
    loop.run(1.0, rec)
    assert set(rec.mode) == {'inactive'}
    for q, v, tau in zip(rec.q, rec.v, rec.tau):
        np.testing.assert_allclose(tau, _hold_torque(arm, q, v), atol=1e-9)
    held = max(np.linalg.norm(x - rec.p[0]) for x in rec.p)
    assert held < 1e-3, f'drifted {held * 1e3:.2f} mm while held'


# ---------------------------------------------------------------- deactivate through a torque ramp
def test_deactivate_ramps_the_torque_into_the_hold_on_the_smoothstep(arms):
    """Arm standing still, 1 cm target offset (the law's torque is not the hold torque): over
    deactivation_ramp_s each command is (1 - s) x the law's (a twin servo that stays active) + s x
    gravity - damping, s the smoothstep; then the servo holds ('inactive'), exactly the hold torque."""
    arm = arms['panda']
    servos = [CartesianStiffnessServo(arm.robot, stiffness=[4000.0] * 3 + [400.0] * 3, joint_damping=arm.joint_damping,
                                      torque_rate_limit=math.inf) for _ in range(2)]
    q, v = np.array(arm.configurations['figure3'], dtype=float), np.full(7, 0.02)
    for s in servos:
        s.step(q, v, 0.0)
        p, R = s.current_pose()
        s.set_target(p + [0.0, 0.0, 0.01], R)
        s.step(q, v, 0.001)
    ramped, twin = servos
    ramped.set_parameter('deactivation_ramp_s', 0.4)
    ramped.deactivate()
    for t in np.linspace(0.002, 0.6, 300):
        tau, law = ramped.step(q, v, t), twin.step(q, v, t)
        u = min(max((t - 0.002) / 0.4, 0.0), 1.0)
        s = 3 * u ** 2 - 2 * u ** 3
        np.testing.assert_allclose(tau, (1 - s) * law + s * _hold_torque(arm, q, v), rtol=0, atol=1e-9)
        if u < 1.0:
            assert ramped.status.mode == 'servo' and 'deactivating' in ramped.status.reason and ramped.active
        elif ramped.status.mode == 'inactive':
            assert not ramped.active
    assert ramped.status.mode == 'inactive' and not ramped.active
    assert np.abs(law - _hold_torque(arm, q, v)).max() > 1.0     # there was something to ramp


@pytest.mark.parametrize('arm_name', ARMS)
def test_deactivate_with_a_ramp_has_no_torque_step(arms, arm_name):
    """Settled under an unmodelled payload (the law's spring carries it, the hold does not): deactivate
    at once lets the torque step by the payload's share in one cycle; with deactivation_ramp_s = 0.3 s
    the largest change per cycle is < 1/4 of that, and the servo ends in the hold, exactly gravity +
    damping."""
    arm = arms[arm_name]
    payload = {'k1607': 40.0, 'panda': 10.0}[arm_name]
    peaks = {}
    for ramp in (0.0, 0.3):
        sim, servo, period = _setup(arm, ramp=0.2, push=0.0)
        servo.kin.update(sim.q)
        sim.torque_offset = servo.kin.J.T @ np.array([0.0, 0.0, -payload, 0.0, 0.0, 0.0])
        loop = ControlLoop(sim, servo.step, period)
        servo.activate()
        loop.run(1.0)                              # settled, the spring carrying the payload
        rec = Recorder(servo)
        loop.run(0.01, rec)                        # a few cycles before
        servo.set_parameter('deactivation_ramp_s', ramp)
        servo.deactivate()
        loop.run(0.33, rec)                        # (then the payload, no longer carried, pulls the arm down)
        peaks[ramp] = rec.steps().max()
        assert rec.mode[-1] == 'inactive'
        assert ('servo' in rec.mode[11:]) == (ramp > 0)     # ramping: still the law's share, mode servo
        held = [(q, v, tau) for q, v, tau, mode in zip(rec.q, rec.v, rec.tau, rec.mode) if mode == 'inactive']
        assert len(held) >= 3
        for q, v, tau in held:
            np.testing.assert_allclose(tau, _hold_torque(arm, q, v), atol=1e-9)
    print(f'  {arm_name}: largest torque change per cycle at deactivate {peaks[0.0]:.3f} Nm at once, '
          f'{peaks[0.3]:.3f} Nm with a 0.3 s ramp')
    assert peaks[0.3] < 0.25 * peaks[0.0], peaks


def test_deactivation_ramp_is_checked_and_activate_cancels_it(arms):
    arm = arms['k1607']
    servo = CartesianStiffnessServo(arm.robot)
    with pytest.raises(InputError, match='deactivation_ramp_s'):
        servo.set_parameter('deactivation_ramp_s', -0.5)
    with pytest.raises(InputError, match='deactivation_ramp_s'):
        servo.deactivate(math.nan)
    q, v = arm.configurations['figure3'], np.zeros(7)
    servo.step(q, v, 0.0)
    servo.deactivate(1.0)
    servo.step(q, v, 0.001)
    assert servo.status.mode == 'servo' and servo.active
    servo.activate()                               # back before the ramp ended: servoing, no ramp-down
    servo.step(q, v, 0.002)
    servo.step(q, v, 2.0)
    assert servo.status.mode == 'servo' and servo.status.reason == ''
    servo.deactivate(0.0)                          # 0: hold at once
    servo.step(q, v, 2.001)
    assert servo.status.mode == 'inactive'
