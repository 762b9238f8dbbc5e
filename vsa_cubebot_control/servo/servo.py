"""The Cartesian stiffness servo object: model + law + limits, no middleware.

:class:`CartesianStiffnessServo` holds everything a ``cartesian_stiffness_servo`` node needs
besides message parsing: parameter validation (every setter raises
:class:`~vsa_cubebot_control.errors.InputError` with the reason), bumpless switching between laws,
Cartesian error clamping, torque and torque-rate limits, NaN guards and the fallback to gravity
compensation plus joint damping when the joint state is stale or not finite. ``step`` never
returns a NaN or an over-limit torque. A managed node holds it (:meth:`~CartesianStiffnessServo.hold`:
gravity compensation + joint damping) while inactive and :meth:`~CartesianStiffnessServo.activate` restarts it
from the current pose with a stiffness ramp (:mod:`.activation`).
"""

import functools
import math
from dataclasses import dataclass, field
from typing import Dict, Optional, Sequence

import numpy as np

from ..errors import InputError, UnreachableError, VsaCubebotError
from .command_filter import CommandFilter
from .activation import StiffnessRamp
from .friction import FrictionModel, SigmoidFriction
from .ik import solve_ik
from .joint_limits import JointLimitAvoidance
from .kernel import compiled_cycle
from .laws import LAWS, Cycle, Gains, Limits, StiffnessLaw, law_name
from .parameters import MAX_GAIN, PARAMETERS
from ..rotations import matrix_from_wxyz as matrix_from_quaternion
from ..rotations import quaternion_wxyz as quaternion_from_matrix
from .null_space import NullSpaceStiffness
from .pose_error import FRAMES, pose_error
from .robot_model import Kinematics, RobotModel, transform
from .self_motion import ElbowAngle, SelfMotionStatus, wrap_angle




_DEFAULT = PARAMETERS.default


def _friction_terms(friction):
    """Per-joint float lists of a friction compensation model for the fast path (None: no friction)."""
    if friction is None:
        return None
    if isinstance(friction, FrictionModel):
        return ('viscous_coulomb', friction.viscous.tolist(), friction.coulomb.tolist(),
                float(friction.smoothing_velocity))
    if isinstance(friction, SigmoidFriction):
        rest = (friction.phi1 / (1.0 + np.exp(-friction.phi2 * friction.phi3))).tolist()
        return ('sigmoid', friction.phi1.tolist(), friction.phi2.tolist(), friction.phi3.tolist(), rest)
    return ('other', friction)


def stiffness_matrix(values, name: str = 'stiffness', size: int = 6) -> np.ndarray:
    """6 diagonal values or 36 row-major values (or a 6x6) -> validated symmetric positive-definite 6x6
    with entries of magnitude <= :data:`MAX_GAIN`."""
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, values, f'{size} or {size * size} numbers') from None
    if arr.size == size and arr.ndim <= 1:
        arr = np.diag(arr.reshape(size))
    elif arr.size == size * size:
        arr = arr.reshape(size, size)
    else:
        raise InputError(name, values, f'{size} diagonal values or {size * size} row-major values')
    if not np.all(np.isfinite(arr)):
        raise InputError(name, values, 'finite values')
    if np.abs(arr).max() > MAX_GAIN:
        raise InputError(name, values, f'values of magnitude <= {MAX_GAIN:g}', f'largest {np.abs(arr).max():.6g}')
    scale = max(np.abs(arr).max(), 1e-300)
    if np.abs(arr - arr.T).max() > 1e-9 * scale:
        raise InputError(name, values, 'a symmetric matrix', 'K[i][j] must equal K[j][i]')
    eig = np.linalg.eigvalsh(0.5 * (arr + arr.T))
    if eig.min() <= 0:
        raise InputError(name, values, 'a positive-definite matrix', f'smallest eigenvalue {eig.min():.6g}')
    return 0.5 * (arr + arr.T)


def parse_transform(values, name: str) -> np.ndarray:
    """Transform from 6 values (x y z roll pitch yaw), 7 (x y z qw qx qy qz), 16 (row-major) or 4x4."""
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, values, '6, 7 or 16 numbers') from None
    if not np.all(np.isfinite(arr)):
        raise InputError(name, values, 'finite values')
    if arr.size == 6:
        return transform(arr[:3], arr[3:])
    if arr.size == 7:
        if abs(np.linalg.norm(arr[3:]) - 1.0) > 1e-3:
            raise InputError(name, values, 'a unit quaternion (qw qx qy qz) after x y z')
        out = np.eye(4)
        out[:3, :3] = matrix_from_quaternion(arr[3:])
        out[:3, 3] = arr[:3]
        return out
    if arr.size == 16:
        T = arr.reshape(4, 4)
        R = T[:3, :3]
        if (np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-9 or np.abs(R @ R.T - np.eye(3)).max() > 1e-6
                or np.linalg.det(R) < 0):
            raise InputError(name, values, 'a rigid transform (rotation block orthonormal with det +1, '
                             'last row 0 0 0 1)')
        return T.copy()
    raise InputError(name, values, '6 (x y z roll pitch yaw), 7 (x y z qw qx qy qz) or 16 (row-major 4x4) values')


@dataclass
class ServoStatus:
    """Diagnostics of the last :meth:`CartesianStiffnessServo.step`."""

    mode: str = 'idle'               # 'servo', 'fallback', 'inactive' (held, see hold()) or 'idle' (no step yet)
    reason: str = ''
    algorithm: str = ''
    blending: bool = False
    error_clamped: bool = False
    saturated: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))   # per joint, torque limit hit
    rate_limited: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    self_motion: Optional[SelfMotionStatus] = None
    time: float = float('nan')
    joint_limits: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # per joint, inside the margin
    null_space_dropped: bool = False  # the null-space term was dropped this cycle (J near a singularity)


_F8 = np.dtype(float)


class JointStateMapper:
    """Maps a joint-state message (names in any order) onto the servo's joint order."""

    def __init__(self, joint_names: Sequence[str]):
        self.joint_names = tuple(joint_names)
        self._index: Optional[np.ndarray] = None
        self._names: Optional[tuple] = None
        self._own_order: Optional[tuple] = None       # the last names tuple found equal to joint_names
        self._no_velocity = np.zeros(0)

    def map(self, names: Sequence[str], positions: Sequence[float], velocities: Sequence[float]):
        """(q, qdot) in servo order; missing velocities -> an empty qdot (the servo falls back and says
        so); missing joints raise InputError."""
        if names is not self._own_order:              # (the decoder hands over one tuple while names repeat)
            names = tuple(names)
            if names == self.joint_names:
                self._own_order = names
        if names is self._own_order:                   # the usual case: the servo's own order, no extras
            n = len(names)
            # float64 arrays over a ``bytes`` object (fixed_cdr's views of a sample) cannot change: used as
            # they are; anything else is copied (a caller's list or array may be edited after the call)
            pos, vel = positions, velocities
            if pos.__class__ is not np.ndarray or pos.base.__class__ is not bytes or pos.dtype != _F8:
                pos = np.array(positions, dtype=float)
            if pos.shape != (n,):
                raise InputError('joint_states.position', list(positions), f'{n} values (one per name)')
            if vel.__class__ is not np.ndarray or vel.base.__class__ is not bytes or vel.dtype != _F8:
                vel = np.array(velocities, dtype=float)
            return pos, (vel if vel.shape == (n,) else self._no_velocity)
        if names != self._names:
            lookup = {n: i for i, n in enumerate(names)}
            missing = [n for n in self.joint_names if n not in lookup]
            if missing:
                raise InputError('joint_states.name', list(names), 'all of ' + ', '.join(self.joint_names),
                                 'missing ' + ', '.join(missing))
            self._index = np.array([lookup[n] for n in self.joint_names])
            self._names = names
        pos = np.asarray(positions, dtype=float)
        if pos.shape != (len(names),):
            raise InputError('joint_states.position', list(positions), f'{len(names)} values (one per name)')
        q = pos[self._index]
        vel = np.asarray(velocities, dtype=float)
        qdot = vel[self._index] if vel.shape == (len(names),) else self._no_velocity
        return q, qdot


class CartesianStiffnessServo:
    """A seed-001 Cartesian stiffness servo for one arm: ``step(q, qdot, t) -> tau``."""

    def __init__(self, robot: RobotModel, algorithm: str = _DEFAULT('algorithm'), stiffness=None,
                 joint_damping=None, friction: Optional[FrictionModel] = None,
                 error_frame: str = _DEFAULT('error_frame'), torque_limit=None,
                 torque_rate_limit=_DEFAULT('torque_rate_limit'),
                 max_translation_error: float = _DEFAULT('max_translation_error'),
                 max_rotation_error: float = _DEFAULT('max_rotation_error'),
                 stale_timeout: float = _DEFAULT('stale_timeout'), blend_time: float = _DEFAULT('blend_time'),
                 fallback_damping=None, check_conditioning: bool = False, fast: bool = True,
                 max_future_stamp: float = _DEFAULT('max_future_stamp'),
                 position_margin: float = _DEFAULT('position_margin'),
                 velocity_factor: float = _DEFAULT('velocity_factor'), effort_cap: bool = False,
                 kernel: str = 'auto'):
        """Defaults: :data:`~vsa_cubebot_control.servo.parameters.PARAMETERS` (the node's table);
        ``torque_limit`` None: the URDF effort limits; ``fallback_damping`` None: the joint damping;
        ``effort_cap``: cap torque limits at the URDF effort limits (the node's
        ``cap_torque_at_effort_limit``; off here, so that experiments may use wider limits);
        ``kernel``: the compiled cycle ('auto', 'compiled', 'python'; servo/kernel.py), command filter,
        null-space stiffness and joint-limit avoidance included."""
        n = robot.nv
        self.lane_generation = 0        # moved on by every setter and non-lane cycle (kernel.py's steady lane)
        self.robot = robot
        self.n = n
        #: the lean per-cycle path (same answers as ``fast=False``, the plain reference code)
        self.fast = bool(fast)
        self.kin = Kinematics(robot, fast=self.fast)
        self.elbow = ElbowAngle(self.kin) if n == 7 else None
        self.friction = friction
        #: smooth commands: target and stiffness changes through a filter + rate limit (off by default)
        self.command_filter = CommandFilter()
        #: null-space stiffness toward a rest posture and joint-limit avoidance (off by default)
        self.null_space = NullSpaceStiffness(n)
        self.joint_limits = JointLimitAvoidance(robot)
        #: cycles whose null-space term was dropped (J near a singularity, see null_space.py)
        self.null_space_drops = 0
        #: torque limits capped at these (the URDF effort limits with ``effort_cap``, else inf)
        self.effort_cap = np.full(n, np.inf)
        self.torque_limit_capped = np.zeros(n, bool)
        self.set_effort_cap(effort_cap)
        kp = _DEFAULT('stiffness') if stiffness is None else stiffness
        self.gains = Gains(Kp=stiffness_matrix(kp), kv=np.full(n, _DEFAULT('joint_damping')))
        self.set_stiffness(kp)
        self.set_joint_damping(_DEFAULT('joint_damping') if joint_damping is None else joint_damping)
        self.error_frame = 'world'
        self.set_error_frame(error_frame)
        self.limits = Limits(robot.effort_limit.copy(), np.full(n, math.inf))
        if torque_limit is not None:
            self.set_torque_limit(torque_limit)
        self.set_torque_rate_limit(torque_rate_limit)
        self.set_max_cartesian_error(max_translation_error, max_rotation_error)
        self.set_stale_timeout(stale_timeout)
        self.set_max_future_stamp(max_future_stamp)
        self.set_state_limits(position_margin, velocity_factor)
        self.blend_time = PARAMETERS.check('blend_time', blend_time)
        self.check_conditioning = bool(check_conditioning)   # SVD of [J; j_e] each cycle (costs ~15 us)
        self.fallback_damping = self.gains.kv.copy() if fallback_damping is None else \
            PARAMETERS['joint_damping'].check_vector(fallback_damping, n, 'fallback_damping')
        self._laws: Dict[str, StiffnessLaw] = {}
        self.law: StiffnessLaw = self._get_law(law_name(algorithm))
        # targets
        self.p_d: Optional[np.ndarray] = None
        self.R_d: Optional[np.ndarray] = None
        self.elbow_target: Optional[float] = None
        self._elbow_explicit = False
        self._target_version = 0
        self._ik_version = -1
        self._q_d: Optional[np.ndarray] = None
        self._ik_seed: Optional[tuple] = None          # (target version, q_d of the target it moved on from)
        self._ik_kin: Optional[Kinematics] = None       # law (2)'s IK scratch (made once per robot model)
        self._ik_at: Optional[np.ndarray] = None         # the q_d whose kinematics _ik_kin holds (never edited)
        # activation (lifecycle): held = gravity + joint damping; the ramp scales the stiffness terms
        self.active = True
        self.activation_ramp_s = PARAMETERS.check('activation_ramp_s', _DEFAULT('activation_ramp_s'))
        self._ramp: Optional[StiffnessRamp] = None
        self._stiffness_scale = 1.0
        self.deactivation_ramp_s = PARAMETERS.check('deactivation_ramp_s', _DEFAULT('deactivation_ramp_s'))
        self._release: Optional[StiffnessRamp] = None   # deactivating: the torque ramps into the hold
        # cycle buffers
        self._e = np.zeros(6)
        self._cycle = Cycle(q=np.zeros(n), qdot=np.zeros(n), kin=self.kin, J=self.kin.J, e=self._e)
        self._J = np.zeros((6, n))
        self.wrench = np.zeros(6)
        self.tau = np.zeros(n)
        self._raw = np.zeros(n)
        self._last_tau: Optional[np.ndarray] = None
        self._last_raw: Optional[np.ndarray] = None
        self._last_t: Optional[float] = None
        self._last_q: Optional[np.ndarray] = None
        self._blend_offset: Optional[np.ndarray] = None
        self._blend_start = 0.0
        self._switch_pending = False
        self.status = ServoStatus(algorithm=self.law.name, saturated=np.zeros(n, bool),
                                  rate_limited=np.zeros(n, bool), joint_limits=np.zeros(n, bool))
        #: read-only all-False per-joint flags: what status.saturated / rate_limited / joint_limits hold in
        #: a fast-path cycle where no joint has the flag (one shared array: test ``flags is no_flags``)
        self.no_flags = np.zeros(n, bool)
        self.no_flags.flags.writeable = False
        if self.fast:
            self._servo = self._servo_fast
            self._limit = self._limit_fast
            self._friction_terms = _friction_terms(friction)
            self._last_tau_list: Optional[list] = None
            self._lists: Dict[int, tuple] = {}
        #: the compiled cycle (servo/kernel.py; ``kernel`` 'auto', 'compiled' or 'python'), None: Python
        self._compiled = compiled_cycle(self, kernel, self._friction_terms) if self.fast else None
        if self._compiled is not None:
            self._limit = self._compiled.limit           # one limit state, whichever path computed raw

    # ---------------------------------------------------------------- parameters
    def _get_law(self, name: str) -> StiffnessLaw:
        cls = LAWS[name]
        if cls.needs_elbow and name == 'augmented_jacobian_transpose' and self.n != 7:
            raise InputError('algorithm', name, 'a law available for this arm',
                             'the augmented Jacobian needs a 7-DOF arm')
        if name not in self._laws:
            self._laws[name] = cls(self.robot, self.friction, self.limits)
        return self._laws[name]

    @property
    def algorithm(self) -> str:
        """Canonical name of the active law."""
        return self.law.name

    def set_algorithm(self, name: str) -> None:
        """Switch law; the torque difference at the switch decays over ``blend_time`` (bumpless)."""
        new = self._get_law(law_name(name))
        if new is not self.law:
            if new.needs_elbow and not self._elbow_explicit:
                self.elbow_target = None      # hold the elbow where it is now, not where it started
            self.law = new
            self._switch_pending = self._last_raw is not None
            self.status.algorithm = new.name

    def set_stiffness(self, values) -> None:
        """Cartesian stiffness: 6 diagonal or 36 row-major values, symmetric positive definite (N/m, Nm/rad).
        Once the servo runs, a change passes through the stiffness filter if one is set."""
        K = stiffness_matrix(values)
        f = self.command_filter
        if f.filters_stiffness and getattr(self, '_last_t', None) is not None:   # the servo runs: filtered
            f.command_stiffness(K)
            return
        f.K_c = None
        self._apply_stiffness(K)

    def _apply_stiffness(self, K: np.ndarray, lazy: bool = False) -> None:
        """Kp = K; the damping of law (8) now, or (``lazy``, the filter's cycles) when law (8) runs."""
        self.gains.Kp = K
        self._damping_stale = lazy
        if lazy:
            return
        w, V = np.linalg.eigh(self.gains.Kp)     # (8): Kv = 2 zeta sqrt(Kp) (unit-mass decoupled dynamics)
        self.gains.operational_damping = (V * (2 * self.gains.zeta * np.sqrt(np.clip(w, 0, None)))) @ V.T

    def set_joint_damping(self, values) -> None:
        """Constant joint velocity gains Kv (Nm s/rad) of laws (6), (7) and the null space of (8)."""
        self.gains.kv = PARAMETERS['joint_damping'].check_vector(values, self.n)

    def set_damping_ratio(self, zeta) -> None:
        """Damping ratio of laws (11) and (8) (dimensionless, in the table's range (0, 5])."""
        self.gains.zeta = PARAMETERS.check('damping_ratio', zeta)
        self._apply_stiffness(self.gains.Kp)

    def set_cartesian_damping(self, values) -> None:
        """Cartesian damping Kv of law (9): 6 diagonal or 36 values, SPD (N s/m, Nm s/rad)."""
        self.gains.cartesian_damping = stiffness_matrix(values, 'cartesian_damping')

    def set_damping_update_cycles(self, value) -> None:
        """Recompute the dynamic-damping matrix B of law (11) every n cycles (n >= 1; paper: ~50 ms)."""
        self._get_law('dynamic_damping').update_every = PARAMETERS.check('damping_update_cycles', value)

    def set_joint_space_damping(self, value) -> None:
        """kv (1/s) of law (2): damping torque -kv M qdot."""
        self.gains.joint_space_damping = PARAMETERS.check('joint_space_damping', value)

    def set_self_motion(self, stiffness=None, damping=None, target: Optional[float] = None) -> None:
        """Elbow-angle stiffness (Nm/rad), damping (Nm s/rad) and target (rad; None keeps the current)."""
        if stiffness is not None:
            self.gains.self_motion_stiffness = PARAMETERS.check('self_motion_stiffness', stiffness)
        if damping is not None:
            self.gains.self_motion_damping = PARAMETERS.check('self_motion_damping', damping)
        if target is not None:
            if self.n != 7:
                raise InputError('self_motion_target', target, 'nothing (a 6-DOF arm has no self-motion)')
            try:
                t = float(target)
            except (TypeError, ValueError):
                t = math.nan
            if not math.isfinite(t):
                raise InputError('self_motion_target', target, 'a finite angle (rad)')
            self.elbow_target = wrap_angle(t)
            self._elbow_explicit = True

    def set_activation_ramp(self, seconds) -> None:
        """Time (s, >= 0) over which :meth:`activate` ramps the stiffness from 0 to the commanded one."""
        self.activation_ramp_s = PARAMETERS.check('activation_ramp_s', seconds)

    def set_deactivation_ramp(self, seconds) -> None:
        """Time (s, >= 0; 0 = at once) over which :meth:`deactivate` ramps the torque into the hold."""
        self.deactivation_ramp_s = PARAMETERS.check('deactivation_ramp_s', seconds)

    # ---------------------------------------------------------------- activation (managed node)
    def hold(self) -> None:
        """Stop servoing: every step commands gravity compensation + joint damping (the fallback
        torque, ``status.mode == 'inactive'``) until :meth:`activate`."""
        self.active = False
        self._ramp = self._release = None
        self._stiffness_scale = 1.0

    def deactivate(self, ramp_s=None) -> None:
        """Lifecycle deactivate: :meth:`hold`, reached through a torque ramp. Over ``ramp_s`` (s; None:
        ``deactivation_ramp_s``; 0: at once) each command is (1 - s) x the law's torque + s x the hold
        torque (gravity compensation + joint damping), s the smoothstep of :mod:`.activation` from 0 at
        the next step to 1, where the servo holds: neither the torque nor its rate jumps. While it
        ramps, ``status.mode`` is 'servo' and ``status.reason`` says 'deactivating'."""
        seconds = self.deactivation_ramp_s if ramp_s is None else PARAMETERS.check('deactivation_ramp_s', ramp_s)
        if seconds == 0.0 or not self.active or self._last_raw is None:
            self.hold()
            return
        self._ramp = None                      # (an activation ramp stops where it is)
        self._release = StiffnessRamp(seconds)

    def activate(self) -> None:
        """Servo again: the target becomes the pose (and elbow angle, unless set explicitly) of the
        next step, the stiffness ramps up over ``activation_ramp_s`` from that step on
        (:class:`.activation.StiffnessRamp`), and the switch from the hold torque blends over
        ``blend_time``: nothing jumps."""
        self.p_d = self.R_d = None
        self._target_version += 1
        if not self._elbow_explicit:
            self.elbow_target = None
        self._ramp = StiffnessRamp(self.activation_ramp_s) if self.activation_ramp_s > 0 else None
        self._stiffness_scale = 0.0 if self._ramp is not None else 1.0
        self._release = None
        self.active = True

    @property
    def stiffness_scale(self) -> float:
        """The activation ramp's factor on the stiffness terms at the last step (1: full stiffness)."""
        return self._stiffness_scale

    def set_error_frame(self, frame: str) -> None:
        """'world' (reference-frame) or 'tool' (end-effector) error and Jacobian coordinates."""
        if frame not in FRAMES:
            raise InputError('error_frame', frame, 'one of ' + ', '.join(FRAMES))
        self.error_frame = frame

    def _set_offsets(self, tool=None, reference=None) -> None:
        self.robot = self.robot.with_offsets(tool=tool, reference=reference)
        self.kin.set_offsets(self.robot)

    def set_tool(self, values) -> None:
        """Tool offset T_t (flange -> tool point): 6, 7 or 16 values or a 4x4."""
        self._set_offsets(tool=parse_transform(values, 'tool'))

    def set_reference(self, values) -> None:
        """Reference offset T_r (reference frame -> base frame): 6, 7 or 16 values or a 4x4."""
        self._set_offsets(reference=parse_transform(values, 'reference'))

    def set_torque_limit(self, values) -> None:
        """Per-joint torque limits (Nm, > 0), capped at the URDF effort limits (``torque_limit_capped``
        says which joints asked for more)."""
        wanted = PARAMETERS['torque_limit'].check_vector(values, self.n)
        self._torque_limit_wanted = wanted
        self.torque_limit_capped = wanted > self.effort_cap
        self.limits.torque = np.minimum(wanted, self.effort_cap)

    def set_effort_cap(self, on: bool) -> None:
        """Cap the torque limits at the URDF effort limits (on) or not; re-applies the current limits."""
        if not isinstance(on, (bool, np.bool_)):
            raise InputError('cap_torque_at_effort_limit', on, 'true or false')
        effort = self.robot.effort_limit
        wanted = getattr(self, '_torque_limit_wanted', None)
        self.effort_cap = (np.where(np.isfinite(effort) & (effort > 0), effort, np.inf) if on
                           else np.full(self.n, np.inf))
        if wanted is not None:
            self.set_torque_limit(wanted)

    def set_target_filter(self, time_constant=None, velocity_limit=None, angular_velocity_limit=None) -> None:
        """Target-pose filter: time constant (s, >= 0, 0 = none), linear (m/s) and angular (rad/s) rate
        limits (> 0, inf = none); None keeps a value. Switched off, a pending target applies at once."""
        f = self.command_filter
        f.set_target_filter(time_constant, velocity_limit, angular_velocity_limit)
        if not f.filters_target and f.p_c is not None:
            p, R = f.p_c, f.R_c
            f.p_c = f.R_c = None
            if self.p_d is not None:
                self.p_d, self.R_d = p, R
                self._target_version += 1

    def set_stiffness_filter(self, time_constant=None, rate_limit=None, rotational_rate_limit=None) -> None:
        """Stiffness filter: time constant (s, >= 0, 0 = none), translational (N/m/s) and rotational
        (Nm/rad/s) rate limits (> 0, inf = none); None keeps a value. Switched off, a pending
        stiffness applies at once."""
        f = self.command_filter
        f.set_stiffness_filter(time_constant, rate_limit, rotational_rate_limit)
        if not f.filters_stiffness and f.K_c is not None:
            K, f.K_c = f.K_c, None
            self._apply_stiffness(K)

    def set_null_space(self, stiffness=None, damping=None, rest=None, rest_is_start=None) -> None:
        """Null-space stiffness (Nm/rad) and damping (Nm s/rad) toward the rest posture, dynamically
        consistent (:mod:`.null_space`); 7-DOF arms only. ``rest`` (rad, one or n values) is used
        from now on; ``rest_is_start`` True: the posture of the next cycle instead."""
        self.null_space.configure(stiffness, damping, rest, rest_is_start)

    def set_joint_limit_avoidance(self, margin=None, stiffness=None, damping=None) -> None:
        """Repulsive torque inside ``margin`` (rad) of the URDF position limits: stiffness (Nm/rad) and
        damping (Nm s/rad), one or n values (:mod:`.joint_limits`)."""
        self.joint_limits.configure(margin, stiffness, damping)

    def set_torque_rate_limit(self, values) -> None:
        """Per-joint torque-rate limits (Nm/s, > 0; inf disables)."""
        self.limits.torque_rate = PARAMETERS['torque_rate_limit'].check_vector(values, self.n)

    def set_max_cartesian_error(self, translation, rotation) -> None:
        """Largest translational (m) and rotational (rad) error fed to the law; target jumps are clamped."""
        t = PARAMETERS.check('max_translation_error', translation)
        r = PARAMETERS.check('max_rotation_error', rotation)
        self.limits.max_translation_error, self.limits.max_rotation_error = t, r

    @property
    def torque_limit(self) -> np.ndarray:
        """Per-joint torque limits (Nm)."""
        return self.limits.torque

    @property
    def torque_rate_limit(self) -> np.ndarray:
        """Per-joint torque-rate limits (Nm/s)."""
        return self.limits.torque_rate

    @property
    def max_translation_error(self) -> float:
        """Largest translational error fed to the law (m)."""
        return self.limits.max_translation_error

    @property
    def max_rotation_error(self) -> float:
        """Largest rotational error fed to the law (rad)."""
        return self.limits.max_rotation_error

    def set_stale_timeout(self, seconds) -> None:
        """Joint states older than this (s) make the servo fall back to gravity + damping."""
        self.stale_timeout = PARAMETERS.check('stale_timeout', seconds)

    def set_max_future_stamp(self, seconds) -> None:
        """A joint state stamped more than this (s) after the servo's clock is rejected (fallback)."""
        self.max_future_stamp = PARAMETERS.check('max_future_stamp', seconds)

    def set_state_limits(self, position_margin, velocity_factor) -> None:
        """Physical joint states: within the URDF position limits widened by ``position_margin`` (rad)
        and below ``velocity_factor`` times the URDF velocity limits. Outside -> fallback. Joints
        without limits in the URDF (lower >= upper, velocity <= 0) are only checked for finiteness."""
        margin = PARAMETERS.check('position_margin', position_margin)
        factor = PARAMETERS.check('velocity_factor', velocity_factor)
        lo, hi, vel = self.robot.lower, self.robot.upper, self.robot.velocity_limit
        bounded = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
        self._q_lo = np.where(bounded, lo - margin, -np.inf)
        self._q_hi = np.where(bounded, hi + margin, np.inf)
        self._v_max = np.where(np.isfinite(vel) & (vel > 0), vel * factor, np.inf)
        self.position_margin, self.velocity_factor = margin, factor

    def non_physical(self, q: np.ndarray, qdot: np.ndarray) -> str:
        """'' if (q, qdot) is inside the physical limits (see :meth:`set_state_limits`), else the reason."""
        if (q >= self._q_lo).all() and (q <= self._q_hi).all() and (np.abs(qdot) <= self._v_max).all():
            return ''
        out = np.flatnonzero((q < self._q_lo) | (q > self._q_hi))
        if out.size:
            j = int(out[0])
            return (f'joint {self.robot.joint_names[j]} at {q[j]:.6g} rad, outside the URDF limits '
                    f'{self.robot.lower[j]:.4g}..{self.robot.upper[j]:.4g} rad by more than {self.position_margin:g} rad')
        j = int(np.flatnonzero(~(np.abs(qdot) <= self._v_max))[0])
        return (f'joint {self.robot.joint_names[j]} moving at {qdot[j]:.6g} rad/s, beyond {self.velocity_factor:g} x '
                f'its URDF velocity limit {self.robot.velocity_limit[j]:.4g} rad/s')

    def set_target(self, position, orientation) -> None:
        """Desired tool pose in the reference frame: position (m) and a quaternion (w x y z) or 3x3."""
        p = np.array(position, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError('target.position', position, '3 finite numbers (m)')
        o = np.array(orientation, dtype=float)
        if not np.all(np.isfinite(o)):
            raise InputError('target.orientation', orientation, 'finite numbers')
        if o.shape == (4,):
            norm = np.linalg.norm(o)
            if abs(norm - 1.0) > 1e-3:
                raise InputError('target.orientation', orientation, 'a unit quaternion (w x y z)', f'norm {norm:.6g}')
            R = matrix_from_quaternion(o)
        elif o.shape == (3, 3):
            if np.abs(o @ o.T - np.eye(3)).max() > 1e-6 or np.linalg.det(o) < 0:
                raise InputError('target.orientation', orientation, 'a rotation matrix')
            R = o
        else:
            raise InputError('target.orientation', orientation, 'a quaternion (w x y z) or a 3x3 rotation matrix')
        distance = math.dist(p, self.robot.reference[:3, 3])     # no overflow for 1e300
        if not distance <= 2.0 * self.reach:
            raise InputError('target.position', position, f'a point within {2.0 * self.reach:.3g} m of the arm base '
                             f'(twice its reach of {self.reach:.3g} m)', f'{distance:.6g} m away')
        f = self.command_filter
        if f.filters_target:
            f.command_pose(p, R)           # p_d, R_d move toward it cycle by cycle (from the pose held)
            return
        f.p_c = f.R_c = None
        self.p_d, self.R_d = p, R
        self._target_version += 1

    @property
    def reach(self) -> float:
        """Upper bound of the tool point's distance from the base (m): the sum of the link offsets."""
        model = self.robot.model
        links = sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for j in range(1, model.njoints))
        tip = float(np.linalg.norm(model.frames[self.robot.tip_frame_id].placement.translation))
        return links + tip + float(np.linalg.norm(self.robot.tool[:3, 3]))

    def set_target_ros(self, position, quaternion_xyzw) -> None:
        """:meth:`set_target` with a geometry_msgs quaternion order (x, y, z, w), as in PoseStamped."""
        x, y, z, w = (float(v) for v in quaternion_xyzw)
        self.set_target(position, [w, x, y, z])

    def set_parameter(self, name: str, value) -> None:
        """Set one parameter by its node name; raises InputError (the reason for the caller) if rejected."""
        setters = {
            'algorithm': self.set_algorithm, 'stiffness': self.set_stiffness,
            'joint_damping': self.set_joint_damping, 'damping_ratio': self.set_damping_ratio,
            'cartesian_damping': self.set_cartesian_damping, 'joint_space_damping': self.set_joint_space_damping,
            'error_frame': self.set_error_frame, 'tool': self.set_tool, 'reference': self.set_reference,
            'self_motion_stiffness': lambda v: self.set_self_motion(stiffness=v),
            'self_motion_damping': lambda v: self.set_self_motion(damping=v),
            'self_motion_target': lambda v: self.set_self_motion(target=v),
            'torque_limit': self.set_torque_limit, 'torque_rate_limit': self.set_torque_rate_limit,
            'max_translation_error': lambda v: self.set_max_cartesian_error(v, self.max_rotation_error),
            'max_rotation_error': lambda v: self.set_max_cartesian_error(self.max_translation_error, v),
            'stale_timeout': self.set_stale_timeout, 'damping_update_cycles': self.set_damping_update_cycles,
            'max_future_stamp': self.set_max_future_stamp, 'activation_ramp_s': self.set_activation_ramp,
            'deactivation_ramp_s': self.set_deactivation_ramp,
            'position_margin': lambda v: self.set_state_limits(v, self.velocity_factor),
            'velocity_factor': lambda v: self.set_state_limits(self.position_margin, v),
            'target_time_constant': lambda v: self.set_target_filter(time_constant=v),
            'target_velocity_limit': lambda v: self.set_target_filter(velocity_limit=v),
            'target_angular_velocity_limit': lambda v: self.set_target_filter(angular_velocity_limit=v),
            'stiffness_time_constant': lambda v: self.set_stiffness_filter(time_constant=v),
            'stiffness_rate_limit': lambda v: self.set_stiffness_filter(rate_limit=v),
            'rotational_stiffness_rate_limit': lambda v: self.set_stiffness_filter(rotational_rate_limit=v),
            'null_space_stiffness': lambda v: self.set_null_space(stiffness=v),
            'null_space_damping': lambda v: self.set_null_space(damping=v),
            'null_space_rest': lambda v: self.set_null_space(rest=v, rest_is_start=self.null_space.rest_is_start),
            'null_space_rest_is_start': lambda v: self.set_null_space(rest_is_start=v),
            'joint_limit_margin': lambda v: self.set_joint_limit_avoidance(margin=v),
            'joint_limit_stiffness': lambda v: self.set_joint_limit_avoidance(stiffness=v),
            'joint_limit_damping': lambda v: self.set_joint_limit_avoidance(damping=v),
            'cap_torque_at_effort_limit': self.set_effort_cap,
        }
        if name not in setters:
            raise InputError('parameter', name, 'one of ' + ', '.join(sorted(setters)))
        setters[name](value)

    @property
    def kernel(self) -> str:
        """Which cycle runs: 'compiled' (servo/kernel.py), 'python' (the fast path) or 'reference'."""
        return 'compiled' if self._compiled is not None else 'python' if self.fast else 'reference'

    # ---------------------------------------------------------------- cycle
    def current_pose(self):
        """(p, R) of the tool in the reference frame at the last step's q."""
        return self.kin.p.copy(), self.kin.R.copy()

    def step(self, q, qdot, t: float, state_time: Optional[float] = None,
             received_time: Optional[float] = None) -> np.ndarray:
        """Joint torque command (Nm, servo joint order) for joint state (q rad, qdot rad/s) at time t (s).

        ``state_time`` is the state's stamp (default t), ``received_time`` when it arrived (the
        watchdog's clock, as ros2_control's; default t). Fallback (gravity compensation + joint
        damping only, ``status.mode == 'fallback'``) when either is older than ``stale_timeout``,
        the stamp lies more than ``max_future_stamp`` after t (a sender's clock is never trusted
        alone), the input is non-finite or non-physical (:meth:`non_physical`). The result is a
        new array, finite and within the torque limits.
        """
        compiled = self._compiled
        if compiled is not None:
            if compiled.lane_generation == self.lane_generation:
                tau = compiled.lane_step(q, qdot, t, state_time, received_time)   # (the steady lane)
                if tau is not None:
                    return tau
            self.lane_generation += 1         # any other cycle may change what the lane holds
            if self.active and self._ramp is None and self._release is None and self.p_d is not None:
                # (held, ramping the stiffness at activation or the torque at deactivation: the Python path below)
                tau = compiled.step(q, qdot, t, state_time, received_time)
                if tau is not None:
                    return tau
        q = np.asarray(q, dtype=float)
        qdot = np.asarray(qdot, dtype=float)
        status = self.status
        status.time = t
        status.error_clamped = False
        reason = ''
        if q.shape != (self.n,):
            reason = f'joint state has {q.size} positions, expected {self.n}'
        elif qdot.shape != (self.n,):
            reason = (f'joint state has {qdot.size} velocities, expected {self.n}' if qdot.size else
                      'joint state has no velocities (the velocity array is empty or shorter than the names)')
        elif not math.isfinite(sum(q.tolist()) + sum(qdot.tolist())):   # NaN/inf anywhere (cheap test)
            reason = 'joint state contains NaN or inf'
        elif received_time is not None and not (t - received_time <= self.stale_timeout):
            reason = f'no joint state received for {t - received_time:.3f} s (timeout {self.stale_timeout} s)'
        elif state_time is not None and not (-self.max_future_stamp <= t - state_time <= self.stale_timeout):
            reason = (f'joint state stamped {state_time - t:.3f} s in the future (tolerance {self.max_future_stamp} s)'
                      if state_time > t else f'joint state is {t - state_time:.3f} s old (timeout {self.stale_timeout} s)')
        elif not math.isfinite(t):
            reason = 'time is not finite'
        else:
            reason = self.non_physical(q, qdot)
        raw = None
        held = not reason and not self.active
        if held:
            reason = 'inactive: holding with gravity compensation + joint damping'
        elif not reason:
            if self._ramp is not None:
                self._stiffness_scale = self._ramp.scale(t)
                if self._ramp.done(t):
                    self._ramp = None
            try:
                raw = self._servo(q, qdot, t)
            except VsaCubebotError as exc:
                reason = f'law failed: {exc}'
            except (np.linalg.LinAlgError, FloatingPointError) as exc:
                reason = f'law failed: {exc}'
            if raw is not None and not math.isfinite(sum(raw.tolist())):
                reason, raw = 'law produced a non-finite torque', None
        if raw is None:
            raw = self._fallback(q, qdot)
            status.mode, status.reason = ('inactive' if held else 'fallback'), reason
            self._switch_pending = self._last_raw is not None   # re-enter the law without a jump
        else:
            status.mode, status.reason = 'servo', ''
            if self._release is not None:
                raw = self._release_step(raw, q, qdot, t)
        return self._limit(raw, t)

    def _release_step(self, raw: np.ndarray, q: np.ndarray, qdot: np.ndarray, t: float) -> np.ndarray:
        """One cycle of :meth:`deactivate`'s ramp: (1 - s) law + s hold (a new array); holds at the end."""
        s = self._release.scale(t)
        law = raw.copy()                        # (_fallback reuses the buffer the reference path returns)
        out = (1.0 - s) * law + s * self._fallback(q, qdot)
        self.status.reason = f'deactivating: the torque ramps into the gravity + damping hold (s = {s:.3f})'
        if self._release.done(t):
            self.hold()
        return out

    def _prepare_cycle(self, q: np.ndarray, qdot: np.ndarray, t: float):
        """The part of a cycle both paths share: kinematics, the clamped pose error, the Jacobian
        in the error frame, the elbow row and the IK target; returns (law, kin, gains, e, cycle)."""
        law, kin, gains = self.law, self.kin, self.gains
        kin.update(q, qdot, inertia=law.needs_inertia or self.null_space.active, nle=law.needs_nle)
        self._last_q = q.copy()
        if self.p_d is None:                           # no target yet: hold where we are
            self.p_d, self.R_d = kin.p.copy(), kin.R.copy()
            self._target_version += 1
        f = self.command_filter
        dt = f.elapsed(t)
        if f.p_c is not None:                          # smooth commands (command_filter.py)
            seed = self.ik_seed()
            self.p_d, self.R_d = f.step_pose(self.p_d, self.R_d, dt)
            self._target_version += 1
            self._ik_seed = None if seed is None else (self._target_version, seed)
        if f.K_c is not None:
            self._apply_stiffness(f.step_stiffness(self.gains.Kp, dt), lazy=True)
        if self._damping_stale and law.name == 'operational_space':   # (8) uses 2 zeta sqrt(Kp)
            self._apply_stiffness(self.gains.Kp)
        e = pose_error(kin.p, kin.R, self.p_d, self.R_d, self.error_frame, out=self._e)
        self.status.error_clamped = self.limits.clamp_error(e)
        scale = self._stiffness_scale                  # < 1 while an activation ramps the stiffness up
        if scale != 1.0:
            e *= scale
        if self.error_frame == 'tool':
            RT = kin.R.T
            np.dot(RT, kin.J[:3], out=self._J[:3])
            np.dot(RT, kin.J[3:], out=self._J[3:])
            J = self._J
        else:
            J = kin.J
        cycle = self._cycle
        cycle.q, cycle.qdot, cycle.J, cycle.e = q, qdot, J, e
        cycle.e_psi, cycle.j_e, cycle.self_motion, cycle.q_d = 0.0, None, None, None
        if self.elbow is not None and (law.needs_elbow or self.elbow_target is None):
            psi = self.elbow.evaluate()
            if self.elbow_target is None:
                self.elbow_target = psi
            st = self.elbow.status
            if self.check_conditioning and law.needs_elbow:
                self.elbow.check_conditioning(J)
            cycle.self_motion = st
            self.status.self_motion = st
            if law.needs_elbow and st.ok:
                cycle.j_e = self.elbow.row
                cycle.e_psi = scale * wrap_angle(self.elbow_target - psi)
        if law.needs_ik:
            if self._ik_version != self._target_version:
                self._ik_version = self._target_version      # one attempt per target, not per cycle
                self._q_d = None
                seed = self._ik_seed
                self._q_d = self.target_ik(self.p_d, self.R_d, q,
                                           seed[1] if seed is not None and seed[0] == self._target_version else None)
            if self._q_d is None:
                raise UnreachableError('no inverse-kinematics solution for the target (law 2)')
            cycle.q_d = self._q_d if scale == 1.0 else q + scale * (self._q_d - q)
        return law, kin, gains, e, cycle

    def ik_seed(self) -> Optional[np.ndarray]:
        """Law (2)'s q_d of the applied target if it is solved (None otherwise): the IK start of the
        target the command filter moves on to."""
        return self._q_d if self._ik_version == self._target_version else None

    def target_ik(self, p_d: np.ndarray, R_d: np.ndarray, q: np.ndarray,
                  seed: Optional[np.ndarray] = None) -> np.ndarray:
        """Law (2)'s q_d (rad) for the target (p_d, R_d): the IK from ``seed`` (the previous target's
        q_d while the command filter moves the target, :meth:`ik_seed`), else (or if that does not
        converge) from the joint state q.

        Along a filtered transition each cycle's target is a small step from the last one, so the IK
        from the last q_d converges in one or two iterations, and q_d moves continuously along the
        target path: on a 7-DOF arm the minimum-norm steps keep the self-motion where the last q_d
        had it, instead of pulling it toward the current q each cycle (from q, q_d's self-motion
        follows the arm's, which lags and oscillates about q_d). A new unfiltered target starts from
        q, as before. Raises UnreachableError if neither start converges."""
        if self._ik_kin is None or self._ik_kin.robot is not self.robot:
            self._ik_kin = self.robot.kinematics()     # (~130 us to make: not once per target)
            self._ik_at = None
        at, self._ik_at = self._ik_at, None
        if seed is not None:
            try:                                       # (the scratch holds seed's kinematics if it is the last result)
                self._ik_at = solve_ik(self._ik_kin, p_d, R_d, seed, kin_at_q0=seed is at)
                return self._ik_at
            except UnreachableError:
                pass
        self._ik_at = solve_ik(self._ik_kin, p_d, R_d, q)
        return self._ik_at

    def _servo(self, q: np.ndarray, qdot: np.ndarray, t: float) -> np.ndarray:
        law, kin, gains, e, cycle = self._prepare_cycle(q, qdot, t)
        np.dot(gains.Kp, e, out=self.wrench)
        raw = law.torque(cycle, gains)
        out = self._raw
        out[:] = raw
        self._add_posture(out, cycle, False)
        return self._blend(out, t)

    def _add_posture(self, out: np.ndarray, cycle: Cycle, fast: bool) -> None:
        """Add the null-space stiffness and the joint-limit torques (when on) to ``out`` in place."""
        ns, jl = self.null_space, self.joint_limits
        dropped = False
        if ns.active:
            torque = ns.torque_fast if fast else ns.torque
            tau = torque(cycle.q, cycle.qdot, self.kin.J, self.kin.M)
            if tau is None:                            # J near a singularity: this cycle without the term
                dropped = True
                self.null_space_drops += 1
            else:
                out += tau
        self.status.null_space_dropped = dropped
        if jl.active:
            tau = jl.torque(cycle.q, cycle.qdot)
            if tau is not None:
                out += tau
            self.status.joint_limits = jl.inside
        elif self.status.joint_limits.any():          # switched off: no joint is held any more
            self.status.joint_limits = np.zeros(self.n, bool)

    def _fallback(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        out = self._raw
        out[:] = 0.0
        physical = q.shape == (self.n,) and bool(((q >= self._q_lo) & (q <= self._q_hi)).all())   # False for NaN
        q_use = q if physical else self._last_q
        if q_use is not None:
            self.kin.update(q_use, inertia=False)
            out[:] = self.kin.g
            self._last_q = np.array(q_use, dtype=float)
        if qdot.shape == (self.n,):
            v = np.where(np.abs(qdot) <= self._v_max, qdot, 0.0)       # NaN, inf, non-physical -> no damping
            out -= self.fallback_damping * v
        self._blend_offset = None
        return out

    def _limit(self, raw: np.ndarray, t: float) -> np.ndarray:
        tau = self.tau
        tau[:] = raw
        if self._last_raw is None:
            self._last_raw = raw.copy()
        else:
            self._last_raw[:] = raw
        dt = t - self._last_t if self._last_t is not None else 0.0
        sat, rate = self.limits.saturate(tau, self._last_tau, dt)
        self.status.saturated = sat
        self.status.rate_limited = rate
        if self._last_tau is None:
            self._last_tau = tau.copy()
        else:
            self._last_tau[:] = tau
        self._last_t = t
        return tau.copy()

    # ---------------------------------------------------------------- fast path
    def _list(self, arr: np.ndarray) -> list:
        """``arr.tolist()``, cached per array object (gains and limits are replaced, never edited, by
        the setters; the cache keeps the array alive so its id is not reused)."""
        hit = self._lists.get(id(arr))
        if hit is None or hit[0] is not arr:
            if len(self._lists) > 32:
                self._lists.clear()
            hit = self._lists[id(arr)] = (arr, arr.tolist())
        return hit[1]

    def _servo_fast(self, q: np.ndarray, qdot: np.ndarray, t: float) -> np.ndarray:
        """:meth:`_servo` with fewer numpy calls: the per-joint tail (damping, gravity, friction) in
        plain floats, Kp e computed once for the law and the wrench."""
        law, kin, gains, e, cycle = self._prepare_cycle(q, qdot, t)
        wrench = np.dot(gains.Kp, e, out=self.wrench)
        fb = law.fast_feedback(cycle, gains, wrench).tolist()
        kv = law.fast_damping(gains)
        v = qdot.tolist()
        g = kin.g.tolist()
        fric = self._friction_terms
        if kv is not None and fric is not None and fric[0] == 'viscous_coulomb':   # (6), (7) with the usual model
            _, b, c, vs = fric
            tanh = math.tanh
            out = [f - k * w + gi + (ci * tanh(w / vs) + bi * w)
                   for f, k, w, gi, bi, ci in zip(fb, self._list(kv), v, g, b, c)]
            return self._blend_fast(out, t)
        if kv is not None:
            fb = [f - k * w for f, k, w in zip(fb, self._list(kv), v)]
        if fric is None:
            out = [f + gi for f, gi in zip(fb, g)]
        elif fric[0] == 'viscous_coulomb':
            _, b, c, vs = fric
            tanh = math.tanh
            out = [f + gi + (ci * tanh(w / vs) + bi * w) for f, gi, w, bi, ci in zip(fb, g, v, b, c)]
        elif fric[0] == 'sigmoid':
            _, p1, p2, p3, rest = fric
            exp = math.exp
            out = [f + gi + (a / (1.0 + exp(-k * (w + o))) - r)
                   for f, gi, w, a, k, o, r in zip(fb, g, v, p1, p2, p3, rest)]
        else:                                          # another model: its own (numpy) compensation
            comp = fric[1].compensation(qdot).tolist()
            out = [f + gi + ci for f, gi, ci in zip(fb, g, comp)]
        return self._blend_fast(out, t)

    def _blend_fast(self, out: list, t: float) -> np.ndarray:
        raw = np.array(out)
        self._add_posture(raw, self._cycle, True)
        return self._blend(raw, t)

    def _blend(self, out: np.ndarray, t: float) -> np.ndarray:
        """Fade in a law switch or re-entry (in place): ``out`` + (1 - s) x the jump, s over ``blend_time``."""
        if self._switch_pending:
            self._blend_offset = self._last_raw - out
            self._blend_start = t
            self._switch_pending = False
        if self._blend_offset is not None:
            s = (t - self._blend_start) / self.blend_time
            if s >= 1.0 or s < 0:
                self._blend_offset = None
            else:
                out += (1.0 - s) * self._blend_offset
        self.status.blending = self._blend_offset is not None
        return out

    def _limit_fast(self, raw: np.ndarray, t: float) -> np.ndarray:
        """:meth:`_limit` (rate limit, torque limit, non-finite -> 0) in plain floats per joint."""
        vals = raw.tolist()
        # _servo_fast returns a new array each cycle; the fallback its reused buffer
        self._last_raw = raw if raw is not self._raw else raw.copy()
        dt = t - self._last_t if self._last_t is not None else 0.0
        limits = self.limits
        last = self._last_tau_list
        lims = self._list(limits.torque)
        out = []
        sat_flags = rate_flags = None
        if last is not None and self._rate_limited_any(limits.torque_rate):
            d = max(dt, 0.0)
            for i, (x, r, l0, lim) in enumerate(zip(vals, self._list(limits.torque_rate), last, lims)):
                step = r * d if r != math.inf else math.inf   # unlimited joint: no clamp, even at dt = 0
                lo, hi = l0 - step, l0 + step
                if x < lo:
                    x = lo
                    rate_flags = rate_flags or [False] * len(vals)
                    rate_flags[i] = True
                elif x > hi:
                    x = hi
                    rate_flags = rate_flags or [False] * len(vals)
                    rate_flags[i] = True
                if x > lim or x < -lim:
                    x = lim if x > 0 else -lim
                    sat_flags = sat_flags or [False] * len(vals)
                    sat_flags[i] = True
                out.append(x if x - x == 0.0 else 0.0)   # NaN / inf -> 0
        else:
            for i, (x, lim) in enumerate(zip(vals, lims)):
                if x > lim or x < -lim:
                    x = lim if x > 0 else -lim
                    sat_flags = sat_flags or [False] * len(vals)
                    sat_flags[i] = True
                out.append(x if x - x == 0.0 else 0.0)
        status = self.status
        status.saturated = self.no_flags if sat_flags is None else np.array(sat_flags)
        status.rate_limited = self.no_flags if rate_flags is None else np.array(rate_flags)
        self._last_tau_list = out
        self.tau = np.array(out)
        self._last_t = t
        return np.array(out)

    def _rate_limited_any(self, rate: np.ndarray) -> bool:
        hit = self._lists.get(('finite', id(rate)))
        if hit is None or hit[0] is not rate:
            hit = self._lists[('finite', id(rate))] = (rate, bool(np.any(np.isfinite(rate))))
        return hit[1]

    def target_pose(self):
        """(p_d, R_d) or (None, None)."""
        return self.p_d, self.R_d

    def quaternion(self, order: str = 'wxyz') -> np.ndarray:
        """Tool orientation quaternion at the last step, (w x y z) or ``order='xyzw'`` (geometry_msgs)."""
        q = quaternion_from_matrix(self.kin.R)
        return q if order == 'wxyz' else np.array([q[1], q[2], q[3], q[0]])


def _moves_lane_generation(method):
    """``method`` of the servo that changes its set-up: it first moves ``lane_generation`` on, so that the
    compiled steady lane re-arms from a full cycle (servo/kernel.py)."""
    @functools.wraps(method)
    def changed(self, *args, **kwargs):
        self.lane_generation += 1
        return method(self, *args, **kwargs)
    return changed


for _name, _method in list(vars(CartesianStiffnessServo).items()):
    if callable(_method) and (_name.startswith('set_') or _name in ('hold', 'activate', 'deactivate')):
        setattr(CartesianStiffnessServo, _name, _moves_lane_generation(_method))
del _name, _method
