"""The compiled servo cycle: :class:`CompiledCycle` drives the C extension ``_servo_kernel``.

``CartesianStiffnessServo(kernel='auto')`` (the default) runs each ordinary cycle as one C call,
after one Pinocchio call for the laws with M (``computeAllTerms``; its results read through live
numpy views of the servo's ``pin.Data``). For the laws without M on a chain of revolute-z joints
(both arms) the C call computes data.oMi and data.J itself (``own_fk``: what
``computeJointJacobians`` gives, to rounding), otherwise ``computeJointJacobians`` comes first. The C
call does the rest of the cycle: the generalized gravity from data.J and data.oMi (what
``computeGeneralizedGravity`` gives, to rounding), tool pose and Jacobian, pose
error (Pinocchio's log3), error clamp, elbow row, the law, gravity and friction compensation, rate
and torque limits. The issue-15 features run in the same call: the command filter's cycle (target
path with Pinocchio's exp3, stiffness path, law (8)'s damping of a changed stiffness), the
null-space stiffness (its solves from data.M: ``crba`` is the one extra Pinocchio call, for laws
that do not already call ``computeAllTerms``) and joint-limit avoidance; the URDF effort cap is in
the torque limits. The same numbers as the pure-Python fast path and the reference path
(``test/test_servo_fast_path.py``, ``test/test_servo_null_space.py``, 1e-12).

Law (2) in a filtered target transition (a new IK target every cycle) runs here too: the target's
step (``pose_step``, the C of ``CommandFilter.peek_pose``), then its IK from the last q_d
(``servo.target_ik``, the C loop ``ik_solve``), then the cycle with that q_d; the step is
committed only if the cycle ran.

The steady lane (:meth:`CompiledCycle.lane_step`): a plain cycle (no filter transition, null space,
joint-limit avoidance, law (11) or elbow law, no blend) keeps the C call's arguments, and while the
servo's ``lane_generation`` is unchanged the next cycles pass only (q, qdot, t) through a short
check. Every servo setter (``set_*``, hold, activate, deactivate) and every cycle that is not a lane
cycle moves the generation on. A change made around the setters stops the lane too: an assignment
inside the gains or limits (``servo.gains.Kp = K``) or a direct ``configure`` of the null space or
joint-limit avoidance moves :data:`.set_up_writes.COUNT` on, and a lane cycle first checks that the
servo's target, elbow target, error frame, law, gains, limits, activity and ``check_conditioning``
are the objects it was armed with (``servo.p_d = p``). So the next lane cycle is armed by a full
cycle with what is current. The same C call, the same numbers; what it saves is the Python glue
that reads ~40 attributes each cycle, the largest part of a cycle's cost with cold caches (between
two 1 kHz joint states the other processes evict them).

Every unusual cycle goes to the Python path, which words the reason: the first cycle (no target,
no elbow target yet), a new unfiltered IK target (law 2), an IK that does not converge, a
non-finite, non-physical or stale state, a rotation error near pi, an unhealthy elbow
parameterisation, a failing law, a non-finite torque.
The kernel only returns a code for those before it changes any state. In compiled mode every
command, whichever path computed it, goes through the kernel's rate and torque limits, which hold
the last command.

Selection: ``kernel='compiled'`` (error if the extension is missing), ``'python'`` (the pure-Python
fast path), ``'auto'``: compiled if the extension imports, unless the environment variable
``VSA_CUBEBOT_KERNEL=python`` says otherwise. Without a C compiler at install time the
extension is simply absent (setup.py builds it as optional) and 'auto' means the Python path.
"""

import os
from typing import Optional

import numpy as np
import pinocchio as pin

from ..errors import InputError, UnreachableError
from .set_up_writes import COUNT as SET_UP_WRITES

try:
    from . import _servo_kernel
    IMPORT_ERROR = ''
except ImportError as exc:          # not built (no compiler at install time): the pure-Python path
    _servo_kernel = None
    IMPORT_ERROR = str(exc)

ENV_VAR = 'VSA_CUBEBOT_KERNEL'
_F8 = np.dtype(np.float64)
KERNELS = ('auto', 'compiled', 'python')
#: the kernel's feature flags (F_* in _servo_kernel.c)
POSE_ARRIVED, STIFFNESS_ARRIVED, NULL_SPACE_DROPPED = 1, 2, 4
#: the kernel's law codes (the paper's equation numbers)
LAW_CODES = {'joint_stiffness': 2, 'jacobian_transpose': 6, 'augmented_jacobian_transpose': 7,
             'operational_space': 8, 'cartesian_damping': 9, 'dynamic_damping': 11}


def available() -> bool:
    """True if the compiled extension imports."""
    return _servo_kernel is not None


def requested() -> str:
    """The kernel that ``VSA_CUBEBOT_KERNEL`` asks for ('auto' when unset); InputError for an unknown name."""
    env = os.environ.get(ENV_VAR, 'auto').strip().lower() or 'auto'
    if env not in KERNELS:
        raise InputError(ENV_VAR, env, 'one of ' + ', '.join(KERNELS))
    return env


def choose(kernel: str, extension, import_error: str, what: str) -> bool:
    """Whether ``kernel`` ('auto', 'compiled', 'python') selects a compiled ``extension`` (a module or
    None); 'auto' follows ``VSA_CUBEBOT_KERNEL``. Raises InputError for an unknown name or for
    'compiled' without the extension (``what`` names it)."""
    if kernel not in KERNELS:
        raise InputError('kernel', kernel, 'one of ' + ', '.join(KERNELS))
    if kernel == 'auto':
        kernel = requested()
    if kernel == 'compiled' and extension is None:
        raise InputError('kernel', kernel, f'an installed {what}',
                         f'it does not import ({import_error}); rebuild with a C compiler (make setup) or use '
                         'kernel python')
    return kernel != 'python' and extension is not None


def wanted(kernel: str) -> bool:
    """:func:`choose` for the servo's compiled cycle."""
    return choose(kernel, _servo_kernel, IMPORT_ERROR, 'compiled servo kernel (servo._servo_kernel)')


def _is_chain(model) -> bool:
    """Joint j (1-based) has velocity index j - 1 and is moved by joints 1 .. j (what the kernel assumes)."""
    return all(model.joints[j].idx_v == j - 1 and list(model.supports[j]) == list(range(j + 1))
               for j in range(1, model.njoints))


def _parent_joint(frame) -> int:
    return int(frame.parentJoint if hasattr(frame, 'parentJoint') else frame.parent)


class CompiledCycle:
    """One servo's compiled cycle (its Pinocchio data, buffers and the C kernel's limit state)."""

    def __init__(self, servo, friction_terms):
        # here, not at module level: servo.laws imports scipy.linalg (~0.15 s), which this module's other
        # users (torque_arm_sim's choose(), the IK's ik_loop) do not need; a Servo has it loaded already
        from .laws import NULL_MODE_OMEGA2
        robot, kin = servo.robot, servo.kin
        model, data = robot.model, kin.data
        n = servo.n
        if friction_terms is None:
            kind, fa, fb, fc, fd, vs = 0, [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n, 1.0
        elif friction_terms[0] == 'viscous_coulomb':
            _, b, c, vs = friction_terms
            kind, fa, fb, fc, fd = 1, [0.0] * n, b, c, [0.0] * n
        else:                                   # 'sigmoid'
            _, p1, p2, p3, rest = friction_terms
            kind, fa, fb, fc, fd, vs = 2, p1, p2, p3, rest, 1.0
        frame = model.frames[robot.tip_frame_id]
        par = _parent_joint(frame)
        elbow = tuple(int(j) for j in robot.elbow_joints) if servo.elbow is not None else (0, 0, 0)
        oMi = data.oMi
        self.servo = servo
        self._data = data                       # the views below point into it
        self._tau, self._raw = np.zeros(n), np.zeros(n)
        self._last_q, self._last_raw = np.zeros(n), np.zeros(n)
        self._p, self._R = np.zeros(3), np.eye(3)
        self._pd, self._Rd = np.empty(3), np.empty((3, 3))   # law (2)'s next filtered target (kernel.pose_step)
        self._elbow_out = np.zeros(3)
        self._B = np.zeros((n, n))
        zero3 = np.zeros(3)
        points = [oMi[j].translation if j else zero3 for j in elbow]
        views = (data.J, oMi[par].rotation, oMi[par].translation, data.g, data.M, data.nle, *points, self._tau,
                 servo.wrench, self._p, self._R, self._last_q, self._last_raw, self._raw, self._elbow_out)
        placement = frame.placement
        el = servo.elbow
        self._k = _servo_kernel.Kernel(
            n, par, elbow, np.array(placement.rotation), np.array(placement.translation),
            np.array(el.v_ref if el is not None else (0.0, 0.0, 1.0)),
            float(el.min_elbow_offset) if el is not None else 0.0,
            float(el.min_reference_offset) if el is not None else 0.0,
            float(NULL_MODE_OMEGA2), kind, np.array(fa, float), np.array(fb, float), np.array(fc, float),
            np.array(fd, float), float(vs), views)
        # g(q) in the C cycle from data.J and data.oMi (the same as computeGeneralizedGravity to rounding):
        # one boost.python call per cycle less
        self._k.set_gravity(np.array([model.inertias[j].mass for j in range(1, n + 1)]),
                            np.array([model.inertias[j].lever for j in range(1, n + 1)]),
                            np.array(model.gravity.linear), tuple(oMi[j].rotation for j in range(1, n + 1)),
                            tuple(oMi[j].translation for j in range(1, n + 1)))
        # a chain of revolute-z joints (both arms): the cycles without M compute data.oMi and data.J in C
        # (own_fk), no computeJointJacobians call
        self._own_fk = all(model.joints[j].shortname() == 'JointModelRZ' for j in range(1, n + 1))
        if self._own_fk:
            self._k.set_kinematics(tuple(np.array(model.jointPlacements[j].rotation) for j in range(1, n + 1)),
                                   tuple(np.array(model.jointPlacements[j].translation) for j in range(1, n + 1)))
        self._model = model
        self._n = n
        self._shape = (n,)
        self._bits = [1 << i for i in range(n)]
        self.cycles = 0                         # cycles the kernel computed (the others: the Python path)
        self.lane_cycles = 0                    # of those, through lane_step
        self.lane_generation = -1               # the servo's lane_generation the lane was armed at (-1: none)
        self.lane_writes = -1                   # set_up_writes.COUNT then
        self._lane_code, self._lane_pin, self._lane_args = 0, 0, ()
        self._lane_set_up = (None,) * 9         # the servo's attributes the arguments came from (lane_step)

    @staticmethod
    def applicable(servo, friction_terms) -> bool:
        """The kernel covers this servo: a chain of 1-DOF joints, a friction model it knows."""
        return (friction_terms is None or friction_terms[0] in ('viscous_coulomb', 'sigmoid')) \
            and _is_chain(servo.robot.model) and servo.n <= 7

    def _flags(self, mask: int, shared: bool = True) -> np.ndarray:
        """Per-joint flags of a bit mask (no bit set: the servo's shared read-only zeros if ``shared``)."""
        if not mask and shared:
            return self.servo.no_flags
        return np.array([bool(mask & b) for b in self._bits])

    def _usable(self, q, qdot, t: float, state_time: Optional[float], received_time: Optional[float]) -> bool:
        """The state is n float64 positions and velocities in arrays, received and stamped recently enough
        (else the Python path runs the cycle and words the reason)."""
        f8 = _F8                                # (identity first: comparing a dtype with np.float64 converts it)
        if (q.__class__ is not np.ndarray or qdot.__class__ is not np.ndarray or q.shape != self._shape
                or qdot.shape != self._shape or (q.dtype is not f8 and q.dtype != f8)
                or (qdot.dtype is not f8 and qdot.dtype != f8)):
            return False
        s = self.servo
        if received_time is not None and not (t - received_time <= s.stale_timeout):
            return False
        return state_time is None or -s.max_future_stamp <= t - state_time <= s.stale_timeout

    def step(self, q, qdot, t: float, state_time: Optional[float], received_time: Optional[float]):
        """The command of an ordinary cycle, or None: the caller runs the Python path (see the module doc)."""
        if not self._usable(q, qdot, t, state_time, received_time):
            return None
        s = self.servo
        law = s.law
        applied_p, elbow = s.p_d, s.elbow      # (each read once)
        if applied_p is None or (elbow is not None and s.elbow_target is None) or s.check_conditioning:
            return None
        code = LAW_CODES[law.name]
        f, ns, jl = s.command_filter, s.null_space, s.joint_limits
        pose_pending, stiffness_pending = f.p_c is not None, f.K_c is not None
        q_d = p_d = R_d = None
        if code == 2:
            if pose_pending:                    # law (2) in a target transition: this cycle's target and its IK
                seed = s.ik_seed()              # (as servo._prepare_cycle; the kernel then has no target path)
                p_d, R_d = self._pd, self._Rd   # CommandFilter.peek_pose in C
                s_p, s_R = _servo_kernel.pose_step(f.pose_path(applied_p, s.R_d), f.time_step(t), f.target_time_constant,
                                                   f.target_velocity_limit, f.target_angular_velocity_limit,
                                                   f.p_c, f.R_c, p_d, R_d)
                if s_p == 1.0 and s_R == 1.0:   # arrived: the command itself
                    p_d, R_d = f.p_c, f.R_c
                else:                           # (new arrays: the applied target is never edited in place)
                    self._pd, self._Rd = np.empty(3), np.empty((3, 3))
                try:
                    q_d = s.target_ik(p_d, R_d, q, seed)
                except UnreachableError:
                    return None
                pose_pending = False
            elif s._ik_version != s._target_version or s._q_d is None:
                return None
            else:
                q_d = s._q_d
        if p_d is None:
            p_d, R_d = applied_p, s.R_d
        model, data = self._model, self._data
        fk = False                              # (True: the kernel's own kinematics, data.oMi and data.J untouched)
        if law.needs_inertia or law.needs_nle:
            pin.computeAllTerms(model, data, q, qdot)
        else:
            if self._own_fk:
                fk = True
            else:
                pin.computeJointJacobians(model, data, q)
            if ns.active:
                pin.crba(model, data, q)        # M for the null-space solves (upper triangle)
        features = ns.active or jl.active or pose_pending or stiffness_pending or (code == 8 and s._damping_stale)
        if features:                            # (None: the plain cycle, no feature arguments to pass)
            # the command filter's cycle (CommandFilter.elapsed / step_pose / step_stiffness), committed below
            if pose_pending:
                pose_state, p_out, R_out = f.pose_path(applied_p, s.R_d), np.empty(3), np.empty((3, 3))
            else:
                pose_state = p_out = R_out = None
            if stiffness_pending:
                stiffness_state, K_out = f.stiffness_path(s.gains.Kp), np.empty((6, 6))
            else:
                stiffness_state = K_out = None
            Kop_out = np.empty((6, 6)) if code == 8 and (stiffness_pending or s._damping_stale) else None
            if ns.active:
                ns.start_rest(q)                # (the posture of the first cycle, if rest_is_start)
            features = (ns.active, ns.stiffness, ns.damping, ns.rest, jl.active, jl._lo, jl._hi, jl.stiffness,
                        jl.damping, pose_state, f.time_step(t), f.target_time_constant, f.target_velocity_limit,
                        f.target_angular_velocity_limit, f.p_c, f.R_c, p_out, R_out, stiffness_state,
                        f.stiffness_time_constant, f.K_c, K_out, Kop_out)
        else:
            features = None
        count, recompute, B_in = 0, False, None
        if code == 11:
            count = getattr(law, '_count', 0) + 1
            recompute = law.B is None or count >= law.update_every
            B_in = None if recompute else law.B
        blend = s._switch_pending or s._blend_offset is not None
        g, lim, kin = s.gains, s.limits, s.kin
        target = s.elbow_target
        rest = (g.Kp, g.kv, g.operational_damping, g.cartesian_damping, lim.torque, lim.torque_rate,
                lim.max_translation_error, lim.max_rotation_error, p_d, R_d, s.error_frame == 'tool', kin._plain,
                kin._pre, kin.robot.tool, s._q_lo, s._q_hi, s._v_max, g.self_motion_stiffness,
                g.self_motion_damping, g.joint_space_damping, g.zeta, 0.0 if target is None else target, q_d, B_in,
                self._B, recompute, not blend, features, fk)
        r = self._k.cycle(code, q, qdot, t, *rest)
        if r.__class__ is int:
            return None
        # a plain cycle: the next ones may go through lane_step with these arguments (see the module doc;
        # features None already means no null space, joint-limit avoidance or filter transition)
        if (features is None and code != 11 and not blend and not (law.needs_elbow and elbow is not None)
                and p_d is applied_p):
            self._lane_code, self._lane_args = code, rest
            self._lane_pin = 2 if (law.needs_inertia or law.needs_nle) else 0 if fk else 1
            self.lane_generation = s.lane_generation
            self.lane_writes = SET_UP_WRITES[0]
            self._lane_set_up = (applied_p, s.R_d, target, s.error_frame, law, g, lim, s.active, s.check_conditioning)
        else:
            self.lane_generation = -1
        clamped, sat, rate, jl_mask, flags = r
        f.last_cycle_time = t                   # (CommandFilter.elapsed: the cycle ran)
        if p_d is not applied_p:                # law (2)'s target step (above): commit it with its q_d
            f.commit_pose(s_p, s_R)
            s.p_d, s.R_d = p_d, R_d
            s._target_version += 1
            s._ik_version, s._q_d = s._target_version, q_d
            s._ik_seed = None if seed is None else (s._target_version, seed)
        st = s.status
        if features is not None:
            if pose_pending:                    # the applied target moved (or arrived)
                s.p_d, s.R_d = f.arrive_pose() if flags & POSE_ARRIVED else (p_out, R_out)
                s._target_version += 1
            if stiffness_pending:               # servo._apply_stiffness(lazy=True)
                g.Kp = f.arrive_stiffness() if flags & STIFFNESS_ARRIVED else K_out
                s._damping_stale = True
            if Kop_out is not None:
                g.operational_damping = Kop_out
                s._damping_stale = False
            if ns.active:
                dropped = bool(flags & NULL_SPACE_DROPPED)
                s.null_space_drops += dropped
                st.null_space_dropped = dropped
            if jl.active:
                st.joint_limits = jl.record_inside(self._flags(jl_mask, False) if jl_mask else None)
        if not ns.active and st.null_space_dropped:
            st.null_space_dropped = False
        if not jl.active and st.joint_limits is not s.no_flags:
            st.joint_limits = s.no_flags       # (switched off: no joint is held any more)
        if code == 11:
            law._count = 0 if recompute else count
            if recompute:
                law.B = self._B
        self.cycles += 1
        st.time = t
        st.mode, st.reason = 'servo', ''
        st.error_clamped = bool(clamped)
        if law.needs_elbow and elbow is not None:
            es = elbow.status
            _, es.elbow_offset, es.reference_offset = self._elbow_out.tolist()
            es.ok, es.reason = True, ''
            st.self_motion = es
        s._last_q = self._last_q
        kin.p, kin.R = self._p, self._R
        if blend:
            return self._limit(s._blend(self._raw.copy(), t), t)     # (raw has the posture terms)
        st.blending = False
        st.saturated = self._flags(sat) if sat else s.no_flags
        st.rate_limited = self._flags(rate) if rate else s.no_flags
        s._last_raw = self._last_raw
        s._last_t = t
        s.tau = self._tau
        return self._tau.copy()

    def lane_step(self, q, qdot, t: float, state_time: Optional[float], received_time: Optional[float]):
        """The armed plain cycle again with this (q rad, qdot rad/s, t s): the command, or None (the caller
        runs :meth:`step`'s path). Only while ``lane_generation`` equals the servo's (servo.step checks);
        None as well once the set-up changed around the setters (see the module doc)."""
        s = self.servo
        # (what the arguments were built from, unless a caller changed it since: servo.gains.Kp = K,
        # servo.p_d = p ...)
        p_d, R_d, target, frame, law, g, lim, active, check = self._lane_set_up
        if (self.lane_writes != SET_UP_WRITES[0] or s.p_d is not p_d or s.R_d is not R_d
                or s.elbow_target is not target or s.error_frame is not frame or s.law is not law
                or s.gains is not g or s.limits is not lim or s.active is not active
                or s.check_conditioning is not check):
            return None
        if not self._usable(q, qdot, t, state_time, received_time):
            return None
        mode = self._lane_pin
        if mode == 2:
            pin.computeAllTerms(self._model, self._data, q, qdot)
        elif mode == 1:
            pin.computeJointJacobians(self._model, self._data, q)
        r = self._k.cycle(self._lane_code, q, qdot, t, *self._lane_args)
        if r.__class__ is int:
            return None
        clamped, sat, rate, _, _ = r
        s.command_filter.last_cycle_time = t
        st = s.status
        st.time = t
        st.error_clamped = bool(clamped)
        if sat or rate or st.saturated is not s.no_flags or st.rate_limited is not s.no_flags:
            st.saturated = self._flags(sat) if sat else s.no_flags
            st.rate_limited = self._flags(rate) if rate else s.no_flags
        s._last_t = t
        kin = s.kin                             # (the pose of this q, as step sets it: a caller's kin.update
        kin.p, kin.R = self._p, self._R         # between two cycles rebinds them)
        self.cycles += 1
        self.lane_cycles += 1
        return self._tau.copy()

    def _limit(self, raw: np.ndarray, t: float) -> np.ndarray:
        """Rate and torque limits of a raw torque through the kernel (its state holds the last command)."""
        s = self.servo
        lim = s.limits
        sat, rate = self._k.limit(raw, t, lim.torque, lim.torque_rate)
        st = s.status
        st.saturated = self._flags(sat)
        st.rate_limited = self._flags(rate)
        s._last_raw = self._last_raw
        s._last_t = t
        s.tau = self._tau
        return self._tau.copy()

    limit = _limit


def ik_loop(kin):
    """The C loop of ``ik.solve_ik`` for the scratch ``kin`` (``_servo_kernel.ik_solve`` and the live
    views of kin's data it reads, made once per scratch), or None: extension not built (or
    ``VSA_CUBEBOT_KERNEL=python``), or a model the kernel does not cover (see :meth:`CompiledCycle.applicable`)."""
    views = getattr(kin, '_ik_views', None)
    if views is None:
        robot, data = kin.robot, kin.data
        model = robot.model
        if not wanted('auto') or not _is_chain(model) or robot.nv > 7:
            views = False
        else:
            frame = model.frames[robot.tip_frame_id]
            par = _parent_joint(frame)
            placement = frame.placement
            views = (data.J, data.oMi[par].rotation, data.oMi[par].translation, np.array(placement.rotation),
                     np.array(placement.translation), par)
        kin._ik_views = views
    return (_servo_kernel.ik_solve, views) if views else None


def compiled_cycle(servo, kernel: str, friction_terms) -> Optional[CompiledCycle]:
    """The servo's :class:`CompiledCycle` if ``kernel`` selects it and it covers the servo, else None."""
    if not wanted(kernel) or not CompiledCycle.applicable(servo, friction_terms):
        if kernel == 'compiled' and _servo_kernel is not None:
            raise InputError('kernel', kernel, 'a servo the compiled kernel covers',
                             'a chain of 1-DOF joints and a viscous/Coulomb or sigmoid friction model')
        return None
    return CompiledCycle(servo, friction_terms)
