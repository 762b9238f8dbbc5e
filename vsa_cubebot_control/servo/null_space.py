"""Null-space stiffness toward a rest posture (any 7-DOF arm), dynamically consistent.

    tau_ns = N tau_0,   tau_0 = K_ns (q_rest - q) - D_ns qdot,
    N = I - J^T Lambda J M^-1,   Lambda = (J M^-1 J^T)^-1

N is the transpose of Khatib's dynamically consistent null-space projector: tau_ns produces no
acceleration of the tool (J M^-1 tau_ns = 0), so the Cartesian stiffness the law gives is unchanged;
only the self-motion is pulled toward q_rest. On a 6-DOF arm N = 0. It works with every law and
does not need the elbow-angle parameterisation of law (7); with (7) or (11) both act on the same
one-dimensional self-motion.

:meth:`NullSpaceStiffness.torque` is the plain reference (N formed explicitly);
:meth:`NullSpaceStiffness.torque_fast` the same torque through Cholesky solves (no inverse, no
n x n product), for the servo's fast path.
"""

import math
from typing import Optional

import numpy as np
from scipy.linalg import lapack

from ..errors import InputError


def _per_joint(values, name: str, n: int, unit: str) -> np.ndarray:
    try:
        arr = np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()
    except (TypeError, ValueError):
        raise InputError(name, values, f'one number or {n} numbers ({unit})') from None
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(name, values, f'one or {n} finite numbers >= 0 ({unit})')
    return arr


class NullSpaceStiffness:
    """Joint stiffness K_ns (Nm/rad) and damping D_ns (Nm s/rad) toward q_rest, projected into the
    dynamically consistent null space of the 6 x n tool Jacobian. Off while both are zero."""

    def __init__(self, n: int):
        self.n = n
        self.stiffness = np.zeros(n)
        self.damping = np.zeros(n)
        self.rest: Optional[np.ndarray] = None     # None: the posture of the first cycle
        self._k, self._d = [0.0] * n, [0.0] * n
        self._rest_list: Optional[list] = None
        self.active = False
        self.tau = np.zeros(n)
        self._t0 = np.zeros(n)

    def configure(self, stiffness=None, damping=None, rest=None) -> None:
        """Set K_ns (Nm/rad), D_ns (Nm s/rad) (one or n values >= 0) and/or q_rest (n rad; NaN or an
        empty list: the posture of the next cycle); None keeps a value."""
        k = self.stiffness if stiffness is None else _per_joint(stiffness, 'null_space_stiffness', self.n, 'Nm/rad')
        d = self.damping if damping is None else _per_joint(damping, 'null_space_damping', self.n, 'Nm s/rad')
        if self.n < 7 and (np.any(k > 0) or np.any(d > 0)):
            raise InputError('null_space_stiffness', stiffness if stiffness is not None else damping,
                             '0 (a 6-DOF arm has no null space)')
        if rest is not None:
            r = np.asarray(rest, dtype=float).reshape(-1)
            if r.size == 0 or (r.size == 1 and math.isnan(float(r[0]))) or (r.size == self.n and np.isnan(r).all()):
                self.rest = None
            elif r.shape != (self.n,) or not np.all(np.isfinite(r)):
                raise InputError('null_space_rest', rest, f'{self.n} finite joint positions (rad), or NaN / [] '
                                 'for the posture of the first cycle')
            else:
                self.rest = r
        self.stiffness, self.damping = k, d
        self._k, self._d = k.tolist(), d.tolist()
        self._rest_list = None
        self.active = bool(np.any(k > 0) or np.any(d > 0))

    def _tau0(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        if self.rest is None:
            self.rest = q.copy()
        t0 = self._t0
        np.subtract(self.rest, q, out=t0)
        t0 *= self.stiffness
        t0 -= self.damping * qdot
        return t0

    def torque(self, q: np.ndarray, qdot: np.ndarray, J: np.ndarray, M: np.ndarray) -> np.ndarray:
        """Reference: N tau_0 with N = I - J^T Lambda J M^-1 formed explicitly (Nm)."""
        t0 = self._tau0(q, qdot)
        Minv = np.linalg.inv(M)
        Lam = np.linalg.inv(J @ Minv @ J.T)
        N = np.eye(self.n) - J.T @ Lam @ J @ Minv
        np.dot(N, t0, out=self.tau)
        return self.tau

    def torque_fast(self, q: np.ndarray, qdot: np.ndarray, J: np.ndarray, M: np.ndarray) -> np.ndarray:
        """:meth:`torque` as tau_0 - J^T (J M^-1 J^T)^-1 J M^-1 tau_0 from one Cholesky factor of M
        (tau_0 in plain floats; 6 LAPACK / BLAS calls)."""
        if self.rest is None:
            self.rest = q.copy()
            self._rest_list = self.rest.tolist()
        elif self._rest_list is None:
            self._rest_list = self.rest.tolist()
        t0 = [k * (r - x) - d * v for k, r, x, d, v in
              zip(self._k, self._rest_list, q.tolist(), self._d, qdot.tolist())]
        L, info = lapack.dpotrf(M, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f'joint inertia matrix not positive definite (dpotrf info {info})')
        X, _ = lapack.dpotrs(L, np.column_stack((J.T, t0)), lower=1)   # [M^-1 J^T, M^-1 tau_0]
        Y = J @ X                                                       # [J M^-1 J^T, J M^-1 tau_0]
        _, z, info = lapack.dposv(Y[:, :6], Y[:, 6], lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f'J M^-1 J^T not positive definite (dposv info {info})')
        tau = np.array(t0)
        tau -= J.T @ z
        return tau
