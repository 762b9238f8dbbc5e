"""The issue-15 features in the compiled cycle (servo/kernel.py, servo/_servo_kernel.c): the command
filter, null-space stiffness, joint-limit avoidance and the URDF effort cap.

As test_servo_fast_path.py: the compiled cycle and the pure-Python fast path, each against the plain
reference (``fast=False``), on both arms, every law, random states, configurations, gains and feature
settings, over sequences of cycles in which the filters' state evolves (commands during a
transition, a fallback cycle in the middle, a law switch, a repeated time stamp, the filter switched
off with a command pending). Torques agree to 1e-12 of the torque plus 1e-11 of the null-space
spring's joint torque tau_0 (the projection subtracts a term of tau_0's size, see
test_servo_null_space.py), the applied target and stiffness to 1e-12, the status flags exactly.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from test_servo_fast_path import ARMS, KERNELS, _close, _configure
from vsa_cubebot_control.servo import kernel as kernel_module
from vsa_cubebot_control.servo.laws import LAWS
from vsa_cubebot_control.servo.robot_model import Kinematics, transform
from vsa_cubebot_control.servo.servo import CartesianStiffnessServo

#: the compiled-cycle tests run wherever the kernel is wanted (a kernel that is not built fails them); only
#: VSA_CUBEBOT_KERNEL=python, which asks for the pure-Python cycle, skips them (as test_servo_ik_warm_start)
COMPILED = pytest.mark.skipif(kernel_module.requested() == 'python',
                              reason='VSA_CUBEBOT_KERNEL=python: the pure-Python cycle is asked for')


def _features(rng, servo, setup):
    """Random null-space, joint-limit, filter and effort-cap settings (the same for every path)."""
    n = setup.robot.nv
    q0 = setup.configurations['figure3']
    if rng.random() < 0.85:
        if rng.random() < 0.3:
            servo.set_null_space(stiffness=rng.uniform(0, 80, n), damping=rng.uniform(0, 8, n), rest_is_start=True)
        else:
            servo.set_null_space(stiffness=rng.uniform(0, 80, n), damping=rng.uniform(0, 8, n),
                                 rest=q0 + rng.uniform(-0.3, 0.3, n))
    if rng.random() < 0.85:
        servo.set_joint_limit_avoidance(margin=rng.uniform(0.05, 0.4), stiffness=rng.uniform(0, 200, n),
                                        damping=rng.uniform(0, 10, n))

    def pick(p_off, lo, hi, off):
        return off if rng.random() < p_off else rng.uniform(lo, hi)
    servo.set_target_filter(time_constant=pick(0.3, 0.002, 0.03, 0.0), velocity_limit=pick(0.5, 0.1, 2.0, math.inf),
                            angular_velocity_limit=pick(0.5, 0.2, 4.0, math.inf))
    servo.set_stiffness_filter(time_constant=pick(0.3, 0.002, 0.03, 0.0), rate_limit=pick(0.5, 1e4, 5e5, math.inf),
                               rotational_rate_limit=pick(0.5, 1e3, 5e4, math.inf))
    servo.set_effort_cap(bool(rng.random() < 0.5))


def _tolerance(ref, q, qdot):
    """1e-12 of the torque, plus the null-space term's rounding: the projection subtracts
    J^T (J M^-1 J^T)^-1 J M^-1 tau_0, a term of tau_0's size, so two factorisations differ by ~1e-11 of
    tau_0 where J M^-1 J^T is well conditioned and by up to ~5 eps cond(J M^-1 J^T) of it near a
    singularity (the term is dropped only beyond a squared pivot ratio of 1e-10, cond ~1e10)."""
    ns = ref.null_space
    if not ns.active or ns.rest is None:
        return 1e-12 * np.abs(ref.tau).max()
    t0 = np.abs(ns.stiffness * (ns.rest - q) - ns.damping * np.nan_to_num(qdot)).max()
    J, M = ref.kin.J, ref.kin.M
    cond = np.linalg.cond(J @ np.linalg.solve(M, J.T)) if M is not None else 1.0
    return 1e-12 * np.abs(ref.tau).max() + max(1e-11, 5 * np.finfo(float).eps * cond) * t0


#: rad: a rotation error this close to pi may take the Python path (the kernel's own bound is about 3.5e-3)
NEAR_PI_MARGIN = 0.02


def _angle(R):
    """rad: the rotation angle of R."""
    return math.acos(min(1.0, max(-1.0, (np.trace(R) - 1.0) / 2.0)))


def _same_status(a, b):
    for name in ('mode', 'reason', 'blending', 'error_clamped', 'null_space_dropped'):
        assert getattr(a.status, name) == getattr(b.status, name), name
    for name in ('saturated', 'rate_limited', 'joint_limits'):
        assert np.array_equal(getattr(a.status, name), getattr(b.status, name)), name


@pytest.mark.parametrize('arm, law', [(a, name) for a in sorted(ARMS) for name in sorted(LAWS)])
@pytest.mark.parametrize('kernel', KERNELS)
@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_features_fast_paths_equal_reference(kernel, arm, law, seed):
    setup = ARMS[arm]
    n = setup.robot.nv
    q0 = setup.configurations['figure3']
    servos = []
    for fast in (True, False):
        s = _configure(np.random.default_rng(seed), setup, law, fast, kernel)
        _features(np.random.default_rng(seed + 2), s, setup)
        servos.append(s)
    fast, ref = servos
    assert fast.kernel == kernel
    rng = np.random.default_rng(seed + 1)
    lo, hi = setup.robot.lower, setup.robot.upper
    q = q0 + rng.uniform(-0.3, 0.3, n)
    kin = Kinematics(setup.robot)
    other = sorted(LAWS)[rng.integers(len(LAWS))]
    t, servo_cycles = 0.0, 0
    for k in range(40):
        qk = q + 0.005 * k * rng.uniform(-1, 1, n)
        if k % 4 == 1:                                   # a joint inside its limit margin now and then
            j = rng.integers(n)
            qk[j] = hi[j] - rng.uniform(0.0, 0.3) if rng.random() < 0.5 else lo[j] + rng.uniform(0.0, 0.3)
        qdot = rng.uniform(-0.8, 0.8, n)
        if k in (2, 15):                                 # commands; the second during the transition
            kin.update(qk)
            target = (kin.p + rng.uniform(-0.05, 0.05, 3), kin.R @ transform(rpy=rng.uniform(-0.3, 0.3, 3))[:3, :3])
            K = np.diag(np.r_[rng.uniform(500, 20000, 3), rng.uniform(50, 2000, 3)])
            for s in servos:
                s.set_target(*target)
                s.set_stiffness(K)
        if k == 10:
            qdot[rng.integers(n)] = math.nan            # fallback: the filters do not advance
        if k == 20:
            for s in servos:
                s.set_algorithm(other)
        if k == 28:                                      # the target filter off: the pending target at once
            for s in servos:
                s.set_target_filter(time_constant=0.0, velocity_limit=math.inf, angular_velocity_limit=math.inf)
        t += 0.001 if k != 25 else 0.0                   # one repeated time stamp
        taus = [s.step(qk, qdot, t) for s in servos]
        assert np.abs(taus[0] - taus[1]).max() <= _tolerance(ref, qk, qdot), (k, taus[0] - taus[1])
        _same_status(fast, ref)
        sm = ref.status.self_motion
        # Python-path cycles: an unhealthy elbow parameterisation (it words the reason), and a rotation error
        # near pi (the kernel's log3 leaves Pinocchio's singular branch, pi - angle < ~3.5 mrad, to Python;
        # counted with a margin, since the target filter moves R_d within the cycle). The joint jumps into
        # the limit margin every fourth cycle can turn the tool by that much.
        near_pi = ref.R_d is not None and math.pi - _angle(ref.kin.R.T @ ref.R_d) < NEAR_PI_MARGIN
        servo_cycles += (ref.status.mode == 'servo' and not near_pi
                         and not (ref.law.needs_elbow and sm is not None and not sm.ok))
        if ref.p_d is not None:
            assert _close(fast.p_d, ref.p_d) and _close(fast.R_d, ref.R_d), k
        assert _close(fast.gains.Kp, ref.gains.Kp), k
        assert _close(fast.gains.operational_damping, ref.gains.operational_damping), k
        assert _close(fast.wrench, ref.wrench), k
        assert fast.null_space_drops == ref.null_space_drops
    if kernel == 'compiled' and 'joint_stiffness' not in (law, other):
        # the ordinary cycles ran compiled with the features on; the Python path took the first cycle,
        # the first after the switch (elbow target) and the fallback's neighbours at most, besides the
        # near-pi and unhealthy-elbow cycles not counted above
        assert fast._compiled.cycles >= servo_cycles - 3, (fast._compiled.cycles, servo_cycles)


@COMPILED
@pytest.mark.parametrize('arm', sorted(ARMS))
@pytest.mark.parametrize('law', ['jacobian_transpose', 'operational_space', 'dynamic_damping'])
def test_filter_state_evolves_the_same_over_a_whole_transition(arm, law):
    """A 10 cm / 0.8 rad target jump and a stiffness step under first-order filters and rate limits,
    3000 cycles: the compiled cycle's applied target, stiffness and law (8) damping follow the
    reference's every cycle (1e-12), both arrive in the same cycle, exactly at the command."""
    setup = ARMS[arm]
    q = setup.configurations['figure3']
    servos = [CartesianStiffnessServo(setup.robot, algorithm=law, stiffness=[3000.0] * 3 + [300.0] * 3,
                                      joint_damping=setup.joint_damping, friction=setup.compensation, fast=fast,
                                      kernel=kernel)
              for fast, kernel in ((True, 'compiled'), (False, 'auto'))]
    for s in servos:
        s.set_target_filter(time_constant=0.05, velocity_limit=0.08, angular_velocity_limit=0.6)
        s.set_stiffness_filter(time_constant=0.05, rate_limit=20000.0, rotational_rate_limit=1500.0)
        s.set_null_space(stiffness=20.0, damping=2.0)
        s.step(q, np.zeros(7), 0.0)
    p, R = servos[1].current_pose()
    p_c, R_c = p + [0.06, -0.05, 0.06], R @ transform(rpy=[0.4, -0.3, 0.6])[:3, :3]
    K_c = np.diag([15000.0] * 3 + [1500.0] * 3)
    for s in servos:
        s.set_target(p_c, R_c)
        s.set_stiffness(K_c)
    rng = np.random.default_rng(5)
    arrived = [None, None]
    for k in range(1, 3001):
        qk = q + 0.02 * np.sin(0.003 * k + np.arange(7))
        v = rng.uniform(-0.2, 0.2, 7)
        for i, s in enumerate(servos):
            s.step(qk, v, k * 0.001)
            if arrived[i] is None and s.command_filter.p_c is None and s.command_filter.K_c is None:
                arrived[i] = k
        fast, ref = servos
        assert fast.status.mode == 'servo' == ref.status.mode
        assert _close(fast.p_d, ref.p_d) and _close(fast.R_d, ref.R_d), k
        assert _close(fast.gains.Kp, ref.gains.Kp), k
        assert _close(fast.gains.operational_damping, ref.gains.operational_damping), k
        assert np.abs(fast.tau - ref.tau).max() <= _tolerance(ref, qk, v), k
    assert arrived[0] == arrived[1] and arrived[0] is not None and arrived[0] > 500, arrived
    assert np.array_equal(fast.p_d, p_c) and np.array_equal(fast.R_d, R_c) and np.array_equal(fast.gains.Kp, K_c)
    assert fast._compiled.cycles == 3000                 # every cycle of the transition ran compiled


@pytest.mark.parametrize('kernel', KERNELS + ['reference'])
@pytest.mark.parametrize('law', ['jacobian_transpose', 'cartesian_damping'])
def test_null_space_term_is_dropped_at_a_singularity_and_the_law_goes_on(kernel, law):
    """K-1607 stretched (q = 0: J loses rank) and 1e-7 rad from it: the servo keeps servoing with
    the main law (the same torque as without null-space stiffness), drops only the null-space term and
    counts it; 1e-3 rad away (J M^-1 J^T's pivots span 7e4) the term is back."""
    setup = ARMS['k1607']
    fast = kernel != 'reference'

    def make(ns):
        s = CartesianStiffnessServo(setup.robot, algorithm=law, joint_damping=setup.joint_damping, fast=fast,
                                    kernel=kernel if fast else 'auto', torque_rate_limit=math.inf)
        if ns:
            # (q = 0 also aligns joints 5 and 7: their counter-rotation is the null space 1e-3 rad away, so the
            # rest posture turns joint 5 against joint 7)
            s.set_null_space(stiffness=50.0, damping=5.0, rest=[0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
        return s
    with_ns, without = make(True), make(False)
    q0 = np.zeros(7)
    v = np.full(7, 0.05)
    for s in (with_ns, without):
        s.step(q0 + [0, 0, 0, 0.01, 0, 0, 0], v, 0.0)          # the first cycle (holds that pose)
    for k, dq4 in enumerate((0.0, 1e-7, 0.0, 1e-3), start=1):
        q = q0 + [0, 0, 0, dq4, 0, 0, 0]
        a, b = with_ns.step(q, v, 0.001 * k), without.step(q, v, 0.001 * k)
        assert with_ns.status.mode == 'servo', with_ns.status.reason
        if dq4 < 1e-6:
            assert with_ns.status.null_space_dropped
            assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
        else:
            assert not with_ns.status.null_space_dropped
            assert np.abs(a - b).max() > 1e-3                   # the null-space spring acts again
    assert with_ns.null_space_drops == 3 and without.null_space_drops == 0
    if kernel == 'compiled':
        assert with_ns._compiled.cycles == 4


@COMPILED
@pytest.mark.parametrize('arm', sorted(ARMS))
def test_no_per_cycle_feature_gate_every_feature_runs_compiled(arm):
    """With filters set (and in transition), null space, joint limits and the cap on, every ordinary
    cycle is compiled; the servo has no per-cycle 'Python-only feature' check any more."""
    setup = ARMS[arm]
    q = setup.configurations['figure3']
    s = CartesianStiffnessServo(setup.robot, effort_cap=True, joint_damping=setup.joint_damping)
    assert not hasattr(s, '_python_features')
    s.set_target_filter(time_constant=0.05, velocity_limit=0.5)
    s.set_stiffness_filter(time_constant=0.05, rate_limit=1e5)
    s.set_null_space(stiffness=30.0, damping=3.0)
    gap = np.minimum(q - setup.robot.lower, setup.robot.upper - q)
    s.set_joint_limit_avoidance(margin=float(gap.min()) + 0.05, stiffness=100.0, damping=5.0)
    s.step(q, np.zeros(7), 0.0)
    p, R = s.current_pose()
    s.set_target(p + [0.0, 0.0, 0.05], R)
    s.set_stiffness([9000.0] * 3 + [900.0] * 3)
    for k in range(1, 201):
        s.step(q, np.zeros(7), k * 0.001)
        assert s.status.mode == 'servo' and s.status.joint_limits.any()
    assert s._compiled.cycles == 200
    assert s.command_filter.p_c is not None               # still in transition: filtered in C


def _lane_servos(setup, law: str, seed: int, filters_off: bool):
    """(compiled servo, reference servo, q0, kinematics at q0) of the steady-lane tests, both with a target
    2 cm off the tool at figure3; ``filters_off``: every later target and stiffness applies at once."""
    fast, ref = (_configure(np.random.default_rng(seed), setup, law, f, 'compiled' if f else 'python')
                 for f in (True, False))
    if filters_off:
        for s in (fast, ref):
            s.set_target_filter(time_constant=0.0, velocity_limit=math.inf, angular_velocity_limit=math.inf)
            s.set_stiffness_filter(time_constant=0.0, rate_limit=math.inf, rotational_rate_limit=math.inf)
    q0 = setup.configurations['figure3']
    kin = Kinematics(setup.robot)
    kin.update(q0)
    for s in (fast, ref):
        s.set_target(kin.p + 0.02, kin.R)
    return fast, ref, q0, kin


#: setters called between steady cycles, each with random valid values (rng, n) -> (method, args)
_LANE_SETTERS = {
    'set_stiffness': lambda rng, n: (np.diag(np.r_[rng.uniform(500, 20000, 3), rng.uniform(50, 2000, 3)]),),
    'set_joint_damping': lambda rng, n: (rng.uniform(0, 600, n),),
    'set_damping_ratio': lambda rng, n: (rng.uniform(0.2, 2.0),),
    'set_cartesian_damping': lambda rng, n: (np.diag(rng.uniform(10, 300, 6)),),
    'set_joint_space_damping': lambda rng, n: (rng.uniform(1, 40),),
    'set_torque_limit': lambda rng, n: (rng.uniform(20, 400, n),),
    'set_torque_rate_limit': lambda rng, n: (rng.uniform(2000, 50000, n),),
    'set_max_cartesian_error': lambda rng, n: (rng.uniform(0.001, 0.3), rng.uniform(0.005, 1.0)),
    'set_error_frame': lambda rng, n: ('tool' if rng.random() < 0.5 else 'world',),
    'set_tool': lambda rng, n: (np.r_[rng.uniform(-0.1, 0.1, 3), rng.uniform(-1, 1, 3)],),
    'set_reference': lambda rng, n: (np.r_[rng.uniform(-0.2, 0.2, 3), rng.uniform(-1, 1, 3)],),
    'set_effort_cap': lambda rng, n: (bool(rng.random() < 0.5),),
    'set_stale_timeout': lambda rng, n: (rng.uniform(0.5, 2.0),),
}


@COMPILED
@pytest.mark.parametrize('arm', sorted(ARMS))
@pytest.mark.parametrize('law', ['jacobian_transpose', 'operational_space', 'cartesian_damping', 'joint_stiffness'])
def test_steady_lane_follows_every_setter(arm, law):
    """The compiled steady lane (kernel.CompiledCycle.lane_step: the last plain cycle's C-call arguments
    reused) against the reference over 300 cycles, with a random setter call every 7th cycle, a new
    target, a NaN state and a caller's kin.update now and then: the torques and the current pose agree
    to 1e-12 in every cycle, the lane runs most cycles, and never the cycle right after a setter (which
    re-arms it from what is current)."""
    setup = ARMS[arm]
    n = setup.robot.nv
    rng = np.random.default_rng(17)
    fast, ref, q0, kin = _lane_servos(setup, law, 5, filters_off=True)
    names = sorted(_LANE_SETTERS)
    t, after_setter, lane_before = 0.0, False, 0
    for k in range(300):
        q = q0 + 0.05 * np.sin(0.01 * k + np.arange(n))
        qdot = 0.2 * np.cos(0.01 * k + np.arange(n))
        if k % 53 == 40:
            qdot[k % n] = math.nan                           # a fallback cycle (the Python path)
        if k % 7 == 3:
            name = names[rng.integers(len(names))]
            args = _LANE_SETTERS[name](rng, n)
            for s in (fast, ref):
                getattr(s, name)(*args)
            after_setter = True
        if k % 61 == 30:
            kin.update(q)
            target = (kin.p + rng.uniform(-0.03, 0.03, 3), kin.R @ transform(rpy=rng.uniform(-0.2, 0.2, 3))[:3, :3])
            for s in (fast, ref):
                s.set_target(*target)
            after_setter = True
        if k % 37 == 20:                                 # a caller's own kinematics between two cycles
            for s in (fast, ref):
                s.kin.update(q0)
        t += 0.001
        taus = [s.step(q, qdot, t) for s in (fast, ref)]
        assert np.abs(taus[0] - taus[1]).max() <= 1e-12 * max(np.abs(taus[1]).max(), 1e-300), (k, taus[0] - taus[1])
        _same_status(fast, ref)
        for a, b in zip(fast.current_pose(), ref.current_pose()):   # the pose of this cycle's q
            assert np.abs(a - b).max() <= 1e-12, k
        lane_now = fast._compiled.lane_cycles
        if after_setter:
            assert lane_now == lane_before, f'cycle {k}: the lane ran right after a setter'
            after_setter = False
        lane_before = lane_now
    assert fast._compiled.lane_cycles > 150, fast._compiled.lane_cycles    # (most cycles)


#: a caller's own assignments that bypass the setters: (what, value maker); each must re-arm the lane as a
#: setter does (set_up_writes and the identity checks of kernel.CompiledCycle.lane_step)
_LANE_ASSIGNMENTS = {
    'gains.Kp': lambda rng, n, s: np.diag(np.r_[rng.uniform(500, 20000, 3), rng.uniform(50, 2000, 3)]),
    'gains.kv': lambda rng, n, s: rng.uniform(0, 600, n),
    'gains.cartesian_damping': lambda rng, n, s: np.diag(rng.uniform(10, 300, 6)),
    'gains.operational_damping': lambda rng, n, s: np.diag(rng.uniform(5, 150, 6)),
    'gains.joint_space_damping': lambda rng, n, s: float(rng.uniform(1, 40)),
    'limits.torque': lambda rng, n, s: rng.uniform(20, 400, n),
    'limits.torque_rate': lambda rng, n, s: rng.uniform(2000, 50000, n),
    'limits.max_translation_error': lambda rng, n, s: float(rng.uniform(0.001, 0.05)),
    'servo.error_frame': lambda rng, n, s: 'world' if s.error_frame == 'tool' else 'tool',
    'servo.p_d': lambda rng, n, s: s.p_d + rng.uniform(-0.02, 0.02, 3),
    'servo.check_conditioning': lambda rng, n, s: not s.check_conditioning,
    'null_space.configure': lambda rng, n, s: ({'stiffness': rng.uniform(0, 80, n), 'damping': rng.uniform(0, 8, n)}
                                               if not s.null_space.active else {'stiffness': 0.0, 'damping': 0.0}),
    'joint_limits.configure': lambda rng, n, s: ({'margin': 0.3, 'stiffness': rng.uniform(0, 200, n)}
                                                 if not s.joint_limits.active else {'stiffness': 0.0, 'damping': 0.0}),
}


@COMPILED
@pytest.mark.parametrize('arm', sorted(ARMS))
@pytest.mark.parametrize('law', ['jacobian_transpose', 'operational_space', 'cartesian_damping'])
def test_steady_lane_follows_a_callers_own_assignments(arm, law):
    """As test_steady_lane_follows_every_setter, with the set-up changed by assignment instead of a setter
    (``servo.gains.Kp = K``, ``servo.limits.torque = t``, ``servo.p_d = p``, ``servo.null_space.configure``
    ...) every 7th cycle: the torques agree with the reference to 1e-12 in every cycle and the lane never
    runs the cycle right after an assignment."""
    setup = ARMS[arm]
    n = setup.robot.nv
    rng = np.random.default_rng(23)
    fast, ref, q0, _ = _lane_servos(setup, law, 8, filters_off=False)
    names = sorted(_LANE_ASSIGNMENTS)
    t, after, lane_before, lane_after_assignment = 0.0, None, 0, []
    for k in range(300):
        q = q0 + 0.05 * np.sin(0.01 * k + np.arange(n))
        qdot = 0.2 * np.cos(0.01 * k + np.arange(n))
        if k % 7 == 3:
            after = names[k // 7 % len(names)]
            value = _LANE_ASSIGNMENTS[after](rng, n, ref)
            where, attribute = after.split('.')
            for s in (fast, ref):
                if attribute == 'configure':
                    getattr(s, where).configure(**value)
                else:
                    target = s if where == 'servo' else getattr(s, where)
                    setattr(target, attribute, value.copy() if isinstance(value, np.ndarray) else value)
        t += 0.001
        taus = [s.step(q, qdot, t) for s in (fast, ref)]
        assert np.abs(taus[0] - taus[1]).max() <= _tolerance(ref, q, qdot), (k, after, taus[0] - taus[1])
        _same_status(fast, ref)
        lane_now = fast._compiled.lane_cycles
        if after is not None:
            if lane_now != lane_before:
                lane_after_assignment.append((k, after))
            after = None
        lane_before = lane_now
    assert not lane_after_assignment, f'the lane ran right after these assignments: {lane_after_assignment}'
    assert fast._compiled.lane_cycles > 60, fast._compiled.lane_cycles


@COMPILED
@pytest.mark.parametrize('arm', sorted(ARMS))
def test_steady_lane_reports_the_pose_of_its_own_cycle_after_a_callers_kin_update(arm):
    """Plain kinematics (no tool or reference offset: Kinematics.update rebinds p and R there): a caller's
    kin.update(q0) between two lane cycles must not leave current_pose at q0."""
    setup = ARMS[arm]
    n = setup.robot.nv
    q0 = setup.configurations['figure3']
    fast, ref = (CartesianStiffnessServo(setup.robot, friction=setup.compensation, fast=f,
                                         kernel='compiled' if f else 'python') for f in (True, False))
    kin = Kinematics(setup.robot)
    kin.update(q0)
    for s in (fast, ref):
        s.set_stale_timeout(1.0)
        s.set_target(kin.p + 0.02, kin.R)
    t = 0.0
    for k in range(60):
        q = q0 + 0.1 * np.sin(0.05 * k + np.arange(n))
        if k % 5 == 3:
            for s in (fast, ref):
                s.kin.update(q0)
        t += 0.001
        taus = [s.step(q, np.zeros(n), t) for s in (fast, ref)]
        assert np.abs(taus[0] - taus[1]).max() <= 1e-12 * max(np.abs(taus[1]).max(), 1e-300), k
        for a, b in zip(fast.current_pose(), ref.current_pose()):
            assert np.abs(a - b).max() <= 1e-12, k
    assert fast._compiled.lane_cycles > 40, fast._compiled.lane_cycles
