"""The seed-001 Cartesian stiffness laws, one small class each over a shared base.

Every law computes its feedback torque into a pre-allocated buffer from a :class:`Cycle` (the
quantities the servo computed once for this cycle) and the current :class:`Gains`; the base adds
gravity and friction compensation. Equation numbers are the paper's:

(2)  joint stiffness (Salisbury)      tau = J^T Kp J (q_d - q) - kv M qdot
(6)  Jacobian transpose               tau = J^T Kp e - Kv qdot
(7)  augmented Jacobian transpose     tau = J_a^T Kp_a e_a - Kv qdot - j_e^T d_e j_e qdot
(8)  operational space                tau = J^T Lambda (Kp e - Kv J qdot) + C qdot + null-space damping
(9)  Cartesian damping                tau = J^T (Kp e - Kv_c J qdot)
(11) dynamic damping (Anderson)       tau = J_a^T Kp_a e_a - B(M, J_a^T Kp_a J_a, zeta) qdot
all plus g(q) + tau_f(qdot).
"""

from dataclasses import dataclass, field
from typing import Dict, Optional, Type

import numpy as np

from ..errors import InputError
from scipy.linalg import lapack

from .damping import dynamic_damping, dynamic_damping_generalized
from .friction import FrictionModel
from .parameters import PARAMETERS
from .pose_error import clamp_error
from .robot_model import Kinematics, RobotModel
from .self_motion import SelfMotionStatus
from .set_up_writes import CountsWrites

#: Smallest modal omega^2 ((rad/s)^2) dynamic damping uses for directions the stiffness does not
#: reach (the self-motion when the augmented row is unavailable): ~0.5 Hz.
NULL_MODE_OMEGA2 = (2 * np.pi * 0.5) ** 2


@dataclass
class Gains(CountsWrites):
    """Servo gains (SI). Kp is 6x6 in the error frame; kv is per joint (Nm s/rad)."""

    Kp: np.ndarray
    kv: np.ndarray
    zeta: float = PARAMETERS.default('damping_ratio')
    cartesian_damping: np.ndarray = field(default_factory=lambda: np.diag(PARAMETERS.default('cartesian_damping')))
    operational_damping: Optional[np.ndarray] = None   # 6x6, 1/s; default 2 zeta sqrt(Kp)
    self_motion_stiffness: float = PARAMETERS.default('self_motion_stiffness')   # Nm/rad
    self_motion_damping: float = PARAMETERS.default('self_motion_damping')       # Nm s/rad
    joint_space_damping: float = PARAMETERS.default('joint_space_damping')       # 1/s, kv of law (2) (times M)


@dataclass
class Limits(CountsWrites):
    """Limits shared by every law of one servo: torque (Nm), torque rate (Nm/s, inf = off), error norms."""

    torque: np.ndarray
    torque_rate: np.ndarray
    max_translation_error: float = PARAMETERS.default('max_translation_error')     # m
    max_rotation_error: float = PARAMETERS.default('max_rotation_error')           # rad

    def clamp_error(self, e: np.ndarray) -> bool:
        """Clamp the Cartesian error (in place); True if it was clamped."""
        return clamp_error(e, self.max_translation_error, self.max_rotation_error)

    def saturate(self, tau: np.ndarray, last: Optional[np.ndarray], dt: float):
        """Apply the rate limit (against ``last``, dt s ago) and the torque limit in place.

        Returns (saturated, rate_limited) per joint; non-finite entries become 0.
        """
        rate = np.zeros(len(tau), bool)
        if last is not None and np.any(np.isfinite(self.torque_rate)):
            # a joint without a rate limit (inf) stays unlimited even at dt = 0 (inf * 0 would be NaN)
            limited = np.isfinite(self.torque_rate)
            step = np.full(len(tau), np.inf)
            step[limited] = self.torque_rate[limited] * max(dt, 0.0)
            lo, hi = last - step, last + step
            rate = (tau < lo) | (tau > hi)
            np.clip(tau, lo, hi, out=tau)
        sat = (tau > self.torque) | (tau < -self.torque)
        np.clip(tau, -self.torque, self.torque, out=tau)
        tau[~np.isfinite(tau)] = 0.0
        return sat, rate


@dataclass
class Cycle:
    """What the servo computed once for the current cycle (views into its buffers)."""

    q: np.ndarray
    qdot: np.ndarray
    kin: Kinematics
    J: np.ndarray            # 6 x n Jacobian in the error frame
    e: np.ndarray            # 6, x_d - x in the error frame (clamped)
    e_psi: float = 0.0       # elbow-angle error (rad)
    j_e: Optional[np.ndarray] = None   # elbow Jacobian row, None if unavailable
    self_motion: Optional[SelfMotionStatus] = None
    q_d: Optional[np.ndarray] = None   # IK of the target, law (2) only


class StiffnessLaw:
    """Shared base: robot model, friction compensation, limits, buffers; subclasses hold only their law.

    The cycle state (kinematics, error, elbow row) comes in a :class:`Cycle`; :meth:`torque` gives
    the unlimited torque and :meth:`limited` applies the shared :class:`Limits`.
    """

    name = ''
    equation = ''
    needs_inertia = False
    needs_nle = False
    needs_elbow = False
    needs_ik = False

    def __init__(self, robot: RobotModel, friction: Optional[FrictionModel] = None, limits: Optional[Limits] = None):
        n = robot.nv
        self.robot = robot
        self.friction = friction
        self.limits = limits if limits is not None else Limits(robot.effort_limit.copy(), np.full(n, np.inf))
        self.tau = np.zeros(n)
        self._fric = np.zeros(n)
        self._Ja = np.zeros((7, n)) if n == 7 else None
        self._Kpa = np.zeros((7, 7))
        self._ea = np.zeros(7)
        self.B: Optional[np.ndarray] = None

    def torque(self, c: Cycle, gains: Gains) -> np.ndarray:
        """Law torque + gravity + friction compensation (Nm); returns the law's own buffer."""
        self.feedback(c, gains, self.tau)
        self.tau += c.kin.g
        if self.friction is not None:
            self.tau += self.friction.compensation(c.qdot, self._fric)
        return self.tau

    def limited(self, tau: np.ndarray, last: Optional[np.ndarray] = None, dt: float = 0.0):
        """tau within the shared limits (in place); returns (saturated, rate_limited)."""
        return self.limits.saturate(tau, last, dt)

    def feedback(self, c: Cycle, gains: Gains, out: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def fast_feedback(self, c: Cycle, gains: Gains, wrench: np.ndarray) -> np.ndarray:
        """The servo's fast path: :meth:`feedback` given ``wrench`` = Kp e, *without* the
        ``fast_damping(gains) * qdot`` term the caller subtracts per joint. Default: the reference."""
        return self.feedback(c, gains, self.tau)

    def fast_damping(self, gains: Gains) -> Optional[np.ndarray]:
        """Per-joint velocity gain left to the caller by :meth:`fast_feedback` (None: none)."""
        return None

    def _augmented(self, c: Cycle, gains: Gains):
        """(J_a, Kp_a, e_a) with the elbow row when available, else (J, Kp, e)."""
        if c.j_e is None or self._Ja is None:
            return c.J, gains.Kp, c.e
        self._Ja[:6] = c.J
        self._Ja[6] = c.j_e
        self._Kpa[:6, :6] = gains.Kp
        self._Kpa[6, 6] = gains.self_motion_stiffness
        self._ea[:6] = c.e
        self._ea[6] = c.e_psi
        return self._Ja, self._Kpa, self._ea


class JointStiffness(StiffnessLaw):
    """(2) Salisbury, open loop: tau = J^T Kp J (q_d - q) - kv M qdot, q_d = IK(x_d)."""

    name, equation = 'joint_stiffness', '2'
    needs_inertia = True
    needs_ik = True

    def feedback(self, c, gains, out):
        J = c.J
        np.dot(J.T, gains.Kp @ (J @ (c.q_d - c.q)), out=out)
        out -= gains.joint_space_damping * (c.kin.M @ c.qdot)
        return out


class JacobianTranspose(StiffnessLaw):
    """(6) tau = J^T Kp (x_d - x) - Kv qdot."""

    name, equation = 'jacobian_transpose', '6'

    def feedback(self, c, gains, out):
        np.dot(c.J.T, gains.Kp @ c.e, out=out)
        out -= gains.kv * c.qdot
        return out

    def fast_feedback(self, c, gains, wrench):
        return np.dot(c.J.T, wrench, out=self.tau)

    def fast_damping(self, gains):
        return gains.kv


class AugmentedJacobianTranspose(StiffnessLaw):
    """(7) as (6) with the 7x7 augmented Jacobian [J; j_e] and the elbow angle in x."""

    name, equation = 'augmented_jacobian_transpose', '7'
    needs_elbow = True

    def feedback(self, c, gains, out):
        np.dot(c.J.T, gains.Kp @ c.e, out=out)
        out -= gains.kv * c.qdot
        if c.j_e is not None:
            out += c.j_e * (gains.self_motion_stiffness * c.e_psi
                            - gains.self_motion_damping * (c.j_e @ c.qdot))
        return out

    def fast_feedback(self, c, gains, wrench):
        out = np.dot(c.J.T, wrench, out=self.tau)
        if c.j_e is not None:
            out += c.j_e * (gains.self_motion_stiffness * c.e_psi
                            - gains.self_motion_damping * float(np.dot(c.j_e, c.qdot)))
        return out

    def fast_damping(self, gains):
        return gains.kv


class OperationalSpace(StiffnessLaw):
    """(8) tau = J^T Lambda (Kp e - Kv J qdot) + C(q, qdot) qdot, Lambda = (J M^-1 J^T)^-1.

    Kp here is an acceleration gain (1/s^2): the effective stiffness is Lambda Kp. A 7-DOF arm's
    self-motion gets joint damping kv projected into the dynamically consistent null space
    (an addition: the paper's (8) leaves it undamped).
    """

    name, equation = 'operational_space', '8'
    needs_inertia = True
    needs_nle = True

    def feedback(self, c, gains, out):
        J, M = c.J, c.kin.M
        MinvJT = np.linalg.solve(M, J.T)                 # n x 6
        Lam = np.linalg.inv(J @ MinvJT)
        Kv = gains.operational_damping
        f = gains.Kp @ c.e - Kv @ (J @ c.qdot)
        np.dot(J.T, Lam @ f, out=out)
        out += c.kin.nle
        out -= c.kin.g
        if J.shape[1] > 6:
            tn = -gains.kv * c.qdot
            Jbar = MinvJT @ Lam                          # dynamically consistent inverse, n x 6
            out += tn - J.T @ (Jbar.T @ tn)
        self.Lambda = Lam
        return out

    def fast_feedback(self, c, gains, wrench):
        # Cholesky solves instead of solve + inverse: Lam f and Lam (M^-1 J^T)^T tn from one
        # factorisation of J M^-1 J^T (Jbar^T tn = Lam (M^-1 J^T)^T tn, Lam symmetric)
        J = c.J
        L, info = lapack.dpotrf(c.kin.M, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f'joint inertia matrix not positive definite (dpotrf info {info})')
        MinvJT, info = lapack.dpotrs(L, J.T, lower=1)
        f = wrench - gains.operational_damping @ (J @ c.qdot)
        if J.shape[1] > 6:
            tn = -gains.kv * c.qdot
            rhs = np.column_stack((f, MinvJT.T @ tn))
        else:
            tn, rhs = None, f
        _, x, info = lapack.dposv(J @ MinvJT, rhs, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f'J M^-1 J^T not positive definite (dposv info {info})')
        if tn is None:
            out = J.T @ x
        else:
            out = J.T @ (x[:, 0] - x[:, 1])
            out += tn
        out += c.kin.nle
        out -= c.kin.g
        return out


class CartesianDamping(StiffnessLaw):
    """(9) tau = J^T (Kp e - Kv_c J qdot); the self-motion is undamped, as in the paper."""

    name, equation = 'cartesian_damping', '9'

    def feedback(self, c, gains, out):
        np.dot(c.J.T, gains.Kp @ c.e - gains.cartesian_damping @ (c.J @ c.qdot), out=out)
        return out

    def fast_feedback(self, c, gains, wrench):
        return np.dot(c.J.T, wrench - gains.cartesian_damping @ (c.J @ c.qdot), out=self.tau)


class DynamicDamping(StiffnessLaw):
    """(11) tau = J_a^T Kp_a e_a - B qdot with B from K = J_a^T Kp_a J_a and M for ratio zeta."""

    name, equation = 'dynamic_damping', '11'
    needs_inertia = True
    needs_elbow = True

    #: recompute B every this many cycles (the paper's testbed updated it every 50-60 ms)
    update_every = PARAMETERS.default('damping_update_cycles')

    def feedback(self, c, gains, out):
        Ja, Kpa, ea = self._augmented(c, gains)
        self._count = getattr(self, '_count', 0) + 1
        if self.B is None or self._count >= self.update_every:
            self._count = 0
            K = Ja.T @ (Kpa @ Ja)            # symmetric; the eigen-solver reads one triangle
            self.B = dynamic_damping(c.kin.M, K, gains.zeta, NULL_MODE_OMEGA2)
        np.dot(Ja.T, Kpa @ ea, out=out)
        out -= self.B @ c.qdot
        return out

    def fast_feedback(self, c, gains, wrench):
        J, M = c.J, c.kin.M
        je = c.j_e if self._Ja is not None else None
        self._count = getattr(self, '_count', 0) + 1
        if self.B is None or self._count >= self.update_every:
            self._count = 0
            K = J.T @ (gains.Kp @ J)
            if je is not None:
                K += gains.self_motion_stiffness * np.outer(je, je)
            self.B = dynamic_damping_generalized(M, K, gains.zeta, NULL_MODE_OMEGA2)
        out = np.dot(J.T, wrench, out=self.tau)
        if je is not None:
            out += je * (gains.self_motion_stiffness * c.e_psi)
        out -= self.B @ c.qdot
        return out


LAWS: Dict[str, Type[StiffnessLaw]] = {cls.name: cls for cls in (
    JointStiffness, JacobianTranspose, AugmentedJacobianTranspose, OperationalSpace, CartesianDamping,
    DynamicDamping)}
ALIASES = {cls.equation: cls.name for cls in LAWS.values()}
ALIASES.update({'jt': 'jacobian_transpose', 'ajt': 'augmented_jacobian_transpose', 'os': 'operational_space',
                'cd': 'cartesian_damping', 'dd': 'dynamic_damping', 'salisbury': 'joint_stiffness'})


def law_name(name: str) -> str:
    """Canonical law name for a name, equation number ('6') or short alias ('dd')."""
    key = str(name).strip().lower()
    key = ALIASES.get(key, key)
    if key not in LAWS:
        raise InputError('algorithm', name, 'one of ' + ', '.join(
            f'{n} ({c.equation})' for n, c in LAWS.items()) + ' or an equation number')
    return key
