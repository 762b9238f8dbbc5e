"""Smooth commands (issue 15, item 2): the target-pose and stiffness filter of the servo
(servo/command_filter.py), on its own and closing the loop on the simulated arms.

Both servo paths (``fast=True``, the default, and the plain reference ``fast=False``) run every
test; the filter sits in the cycle prologue both share.
"""

import math

import numpy as np
import pinocchio as pin
import pytest

from vsa_cubebot_control.arm_setup import load_arm
from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.metrics.step import step_response_metrics
from vsa_cubebot_control.servo.robot_model import transform
from vsa_cubebot_control.servo.servo import CartesianStiffnessServo
from vsa_cubebot_control.sim.torque_arm import ControlLoop, TorqueArmSim, physics_step_for

ARMS = {name: load_arm(name) for name in ('k1607', 'panda')}
PATHS = pytest.mark.parametrize('fast', [True, False], ids=['fast', 'reference'])


def _servo(setup, fast=True, **kw):
    return CartesianStiffnessServo(setup.robot, stiffness=[5000.0] * 3 + [500.0] * 3,
                                   joint_damping=setup.joint_damping, fast=fast, **kw)


@PATHS
def test_filters_are_off_by_default_and_commands_apply_at_once(fast):
    setup = ARMS['k1607']
    q = setup.configurations['figure3']
    servo = _servo(setup, fast)
    servo.step(q, np.zeros(7), 0.0)
    p, R = servo.current_pose()
    servo.set_target(p + [0.1, 0, 0], R)
    servo.set_stiffness([15000.0] * 3 + [500.0] * 3)
    assert np.array_equal(servo.p_d, p + [0.1, 0, 0])
    assert np.array_equal(servo.gains.Kp, np.diag([15000.0] * 3 + [500.0] * 3))


@PATHS
def test_target_follows_a_first_order_lag_on_the_so3_geodesic(fast):
    setup = ARMS['k1607']
    q = setup.configurations['figure3']
    servo = _servo(setup, fast, max_translation_error=math.inf, max_rotation_error=math.inf)
    servo.set_target_filter(time_constant=0.05)
    servo.step(q, np.zeros(7), 0.0)
    p0, R0 = servo.current_pose()
    step = np.array([0.03, -0.02, 0.05])
    w = np.array([0.3, -0.5, 0.8])                        # a 0.99 rad rotation
    servo.set_target(p0 + step, R0 @ pin.exp3(w))
    dt = 0.001
    for k in range(1, 201):
        servo.step(q, np.zeros(7), k * dt)
        a = 1.0 - math.exp(-k * dt / 0.05)                # first order, time constant 0.05 s
        assert np.allclose(servo.p_d, p0 + a * step, rtol=0, atol=1e-12)
        # on the geodesic from R0 to the target, the same fraction of the way (slerp)
        assert np.allclose(pin.log3(R0.T @ servo.R_d), a * w, rtol=0, atol=1e-9)


@PATHS
def test_target_rate_limits_hold_and_the_target_arrives_exactly(fast):
    setup = ARMS['panda']
    q = setup.configurations['figure3']
    servo = _servo(setup, fast)
    servo.set_target_filter(time_constant=0.02, velocity_limit=0.25, angular_velocity_limit=0.5)
    servo.step(q, np.zeros(7), 0.0)
    p0, R0 = servo.current_pose()
    p_c, R_c = p0 + [0.0, 0.0, 0.1], R0 @ transform(rpy=[0.0, 0.0, 0.6])[:3, :3]
    servo.set_target(p_c, R_c)
    dt, last = 0.001, (p0, R0)
    for k in range(1, 2001):
        servo.step(q, np.zeros(7), k * dt)
        assert np.linalg.norm(servo.p_d - last[0]) <= 0.25 * dt * (1 + 1e-9)
        assert np.linalg.norm(pin.log3(last[1].T @ servo.R_d)) <= 0.5 * dt * (1 + 1e-9)
        last = (servo.p_d, servo.R_d)
    assert np.array_equal(servo.p_d, p_c) and np.array_equal(servo.R_d, R_c)   # arrived: exactly the command
    assert servo.command_filter.p_c is None


@PATHS
def test_stiffness_stays_spd_within_its_rate_limits_and_arrives(fast):
    setup = ARMS['k1607']
    q = setup.configurations['figure3']
    servo = _servo(setup, fast)
    servo.set_stiffness_filter(time_constant=0.05, rate_limit=40000.0, rotational_rate_limit=2000.0)
    servo.step(q, np.zeros(7), 0.0)
    K0 = servo.gains.Kp.copy()
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    K_c = np.diag([15000.0] * 3 + [1500.0] * 3) + 50.0 * (A + A.T)      # full, SPD (checked by the setter)
    servo.set_stiffness(K_c)
    assert np.array_equal(servo.gains.Kp, K0)             # not applied at once
    dt, last = 0.001, K0
    rate = np.full((6, 6), math.sqrt(40000.0 * 2000.0))
    rate[:3, :3], rate[3:, 3:] = 40000.0, 2000.0
    for k in range(1, 2501):
        servo.step(q, np.zeros(7), k * dt)
        K = servo.gains.Kp
        assert np.all(np.abs(K - last) <= rate * dt * (1 + 1e-9))
        assert np.array_equal(K, K.T) and np.linalg.eigvalsh(K).min() > 0
        last = K
    assert np.array_equal(servo.gains.Kp, K_c)


def test_filter_parameters_are_checked_and_switching_off_applies_the_pending_command():
    setup = ARMS['k1607']
    servo = _servo(setup)
    for name, value in (('target_time_constant', -1.0), ('target_velocity_limit', 0.0),
                        ('target_angular_velocity_limit', math.nan), ('stiffness_time_constant', math.inf),
                        ('stiffness_rate_limit', -5.0), ('rotational_stiffness_rate_limit', 'fast')):
        with pytest.raises(InputError, match=name):
            servo.set_parameter(name, value)
    q = setup.configurations['figure3']
    servo.set_parameter('stiffness_time_constant', 1.0)
    servo.set_parameter('target_velocity_limit', 0.01)
    servo.step(q, np.zeros(7), 0.0)
    p, R = servo.current_pose()
    servo.set_target(p + [0.05, 0, 0], R)
    servo.set_stiffness([9000.0] * 3 + [900.0] * 3)
    servo.step(q, np.zeros(7), 0.001)
    assert not np.allclose(servo.p_d, p + [0.05, 0, 0]) and servo.gains.Kp[0, 0] < 9000
    servo.set_parameter('target_velocity_limit', math.inf)
    servo.set_parameter('stiffness_time_constant', 0.0)
    assert np.array_equal(servo.p_d, p + [0.05, 0, 0])
    assert np.array_equal(servo.gains.Kp, np.diag([9000.0] * 3 + [900.0] * 3))


# ---------------------------------------------------------------- closed loop on the simulated arms
#: the filter settings of the closed-loop tests (documented in doc/servo_nodes.md as a starting point)
STIFFNESS_FILTER = dict(time_constant=0.2, rate_limit=30000.0)      # s, N/m/s
TARGET_FILTER = dict(time_constant=0.2, velocity_limit=0.2)         # s, m/s
#: an unmodelled payload on the tool (N, world z), which the 500 N/m spring lets sag
PAYLOAD = {'k1607': 40.0, 'panda': 10.0}
ROTATIONAL = {'k1607': 150.0, 'panda': 30.0}          # Nm/rad, held constant
JUMP_STIFFNESS = {'k1607': 5000.0, 'panda': 1000.0}   # N/m for the 10 cm jump


def _closed_loop(arm, scenario, filtered, fast):
    """Settle, then the stiffness step 500 -> 15000 N/m (payload sagging the tool) or a 10 cm target jump
    in z; returns (times, tool z, commanded z, torques, rate-limited per cycle, servo)."""
    setup = ARMS[arm]
    period = setup.control_period
    q0 = setup.configurations['figure3']
    sim = TorqueArmSim(setup.robot, dt=physics_step_for(period), q0=q0, friction=setup.friction)
    kt = 500.0 if scenario == 'stiffness' else JUMP_STIFFNESS[arm]
    servo = CartesianStiffnessServo(setup.robot, stiffness=[kt] * 3 + [ROTATIONAL[arm]] * 3,
                                    joint_damping=setup.joint_damping, friction=setup.compensation,
                                    torque_rate_limit=setup.torque_rate_limit, fast=fast)
    if filtered:
        if scenario == 'stiffness':
            servo.set_stiffness_filter(**STIFFNESS_FILTER)
        else:
            servo.set_target_filter(**TARGET_FILTER)
    servo.kin.update(q0)
    p0, R0 = servo.kin.p.copy(), servo.kin.R.copy()
    if scenario == 'stiffness':
        sim.torque_offset = servo.kin.J.T @ np.array([0.0, 0.0, -PAYLOAD[arm], 0.0, 0.0, 0.0])
    loop = ControlLoop(sim, servo.step, period)
    loop.run(1.0)
    if scenario == 'stiffness':
        servo.set_stiffness([15000.0] * 3 + [ROTATIONAL[arm]] * 3)
        target = p0[2]
    else:
        servo.set_target(p0 + [0.0, 0.0, 0.1], R0)
        target = p0[2] + 0.1
    ts, zs, taus, limited, saturated = [], [], [], [], []

    def record(t, q, v, tau):
        servo.kin.update(q)
        ts.append(t)
        zs.append(servo.kin.p[2])
        taus.append(tau)
        limited.append(bool(servo.status.rate_limited.any()))
        saturated.append(bool(servo.status.saturated.any()))
    loop.run(2.0, record)
    return np.array(ts), np.array(zs), target, np.array(taus), np.array(limited), np.array(saturated), servo


@pytest.mark.parametrize('arm', sorted(ARMS))
@pytest.mark.parametrize('scenario', ['stiffness', 'target'])
@PATHS
def test_filtered_steps_stay_within_the_torque_rate_limit_without_more_overshoot(arm, scenario, fast):
    """Stiffness 500 -> 15000 N/m under a payload, and a 10 cm target jump: unfiltered, the law asks for
    a torque jump the servo's torque-rate limit has to cut (the limiter acts); filtered, the law's own
    torque stays within the limit in every cycle (the limiter never acts) and the tool overshoots the
    commanded position by no more than unfiltered (overshoot_of_command of metrics/step.py)."""
    setup = ARMS[arm]
    rate_limit = setup.torque_rate_limit
    period = setup.control_period
    t, z, target, tau, limited, saturated, _ = _closed_loop(arm, scenario, False, fast)
    raw = step_response_metrics(t, z, target, initial=z[0])
    assert limited.any()                                   # the spike is real: the limiter had to cut it
    t, z, target_f, tau, limited, saturated, servo = _closed_loop(arm, scenario, True, fast)
    smooth = step_response_metrics(t, z, target_f, initial=z[0])
    assert not limited.any() and not saturated.any()       # the law's torque itself within the limits
    assert np.abs(np.diff(tau, axis=0)).max() <= rate_limit * period * (1 + 1e-9)
    assert smooth.overshoot_of_command <= raw.overshoot_of_command + 1e-3, (smooth, raw)
    # and it still gets there: the applied command within 0.1 % of the commanded one after 2 s, the
    # tool within 1 mm of the unfiltered run's steady-state error (stiction leaves mm either way)
    if scenario == 'stiffness':
        assert abs(servo.gains.Kp[2, 2] - 15000.0) <= 15.0
    else:
        assert abs(servo.p_d[2] - target_f) <= 1e-4
    assert abs(smooth.steady_state_error) <= abs(raw.steady_state_error) + 1e-3, (smooth, raw)
