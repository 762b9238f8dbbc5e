"""Joint-limit avoidance: a repulsive torque inside a margin of the URDF position limits.

Inside the band of ``margin`` rad next to a limit, joint i gets a spring pushing it back out,
plus damping of its velocity toward the limit:

    below lower + margin:  tau_i = k_i (lower_i + margin - q_i) - d_i min(qdot_i, 0)
    above upper - margin:  tau_i = -k_i (q_i - upper_i + margin) - d_i max(qdot_i, 0)

It is not projected: it acts against the Cartesian task too, so that a target the arm can only
reach beyond a limit does not drive the joint there. It holds the joint out of the limit against
up to k_i x margin Nm of other torque (the spring's force at the limit). Joints without position
limits in the URDF (continuous, lower >= upper) are left alone. Off while every k_i and d_i is 0.
"""

import math
from typing import Optional

import numpy as np

from ..errors import InputError
from .parameters import PARAMETERS
from .robot_model import RobotModel
from .set_up_writes import counts_calls


class JointLimitAvoidance:
    """Repulsive torque (Nm) inside ``margin`` (rad) of the URDF position limits."""

    def __init__(self, robot: RobotModel):
        n = robot.nv
        self.n = n
        self.names = robot.joint_names
        self.lower, self.upper = robot.lower.copy(), robot.upper.copy()
        self.bounded = np.isfinite(self.lower) & np.isfinite(self.upper) & (self.upper > self.lower)
        self.margin = 0.1
        self.stiffness = np.zeros(n)
        self.damping = np.zeros(n)
        self.active = False
        self.inside = np.zeros(n, bool)         # joints inside the margin at the last cycle
        self._was_inside = False
        self._k, self._d = self.stiffness.tolist(), self.damping.tolist()
        self._set_band()

    def _set_band(self) -> None:
        self._lo = np.where(self.bounded, self.lower + self.margin, -np.inf)
        self._hi = np.where(self.bounded, self.upper - self.margin, np.inf)
        self._bands = list(zip(self._lo.tolist(), self._hi.tolist()))

    @counts_calls
    def configure(self, margin=None, stiffness=None, damping=None) -> None:
        """Margin (rad, >= 0, below half of every bounded joint's range), stiffness (Nm/rad) and damping
        (Nm s/rad) (one or n values >= 0); None keeps a value."""
        if margin is not None:
            m = PARAMETERS.check('joint_limit_margin', margin)
            half = float(np.min((self.upper - self.lower)[self.bounded]) / 2) if self.bounded.any() else math.inf
            if not m < half:
                raise InputError('joint_limit_margin', margin, f'a number in [0, {half:.4g}) rad (below half of '
                                 'the smallest joint range)')
            self.margin = m
            self._set_band()
        if stiffness is not None:
            self.stiffness = PARAMETERS['joint_limit_stiffness'].check_vector(stiffness, self.n)
        if damping is not None:
            self.damping = PARAMETERS['joint_limit_damping'].check_vector(damping, self.n)
        self.active = bool(self.bounded.any() and (np.any(self.stiffness > 0) or np.any(self.damping > 0)))
        self._k, self._d = self.stiffness.tolist(), self.damping.tolist()

    def torque(self, q: np.ndarray, qdot: np.ndarray) -> Optional[np.ndarray]:
        """Repulsive torque (Nm, a new array), or None while no joint is inside its margin."""
        ql = q.tolist()
        for x, (lo, hi) in zip(ql, self._bands):       # plain floats: the usual case is a quick "none"
            if x < lo or x > hi:
                break
        else:
            self.record_inside(None)
            return None
        out, inside = [], []
        for x, v, (lo, hi), k, d in zip(ql, qdot.tolist(), self._bands, self._k, self._d):
            if x < lo:
                out.append(k * (lo - x) - d * (v if v < 0.0 else 0.0))
                inside.append(True)
            elif x > hi:
                out.append(-k * (x - hi) - d * (v if v > 0.0 else 0.0))
                inside.append(True)
            else:
                out.append(0.0)
                inside.append(False)
        self.record_inside(np.array(inside))
        return np.array(out)

    def record_inside(self, inside: Optional[np.ndarray]) -> np.ndarray:
        """Remember which joints are inside their margin this cycle (a bool array, or None: none; the
        compiled cycle computes it too); returns :attr:`inside`."""
        if inside is not None:
            self.inside, self._was_inside = inside, True
        elif self._was_inside:
            self.inside, self._was_inside = np.zeros(self.n, bool), False
        return self.inside
