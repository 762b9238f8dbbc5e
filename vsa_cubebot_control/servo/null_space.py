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
n x n product), for the servo's fast path (the compiled cycle, servo/_servo_kernel.c, does the same
solves). Near a singularity of J (J M^-1 J^T not positive definite, or its squared Cholesky pivots
spanning more than 1 / :data:`MIN_PIVOT_RATIO`, so that its condition number exceeds 1e10) both
return None: the servo drops the null-space term for that cycle and keeps the main law.
"""

from typing import Optional

import numpy as np
from scipy.linalg import lapack

from ..errors import InputError
from .parameters import PARAMETERS
from .set_up_writes import counts_calls

#: the null-space term is dropped when the smallest squared Cholesky pivot of J M^-1 J^T is below this
#: times the largest (a lower bound of its condition number above 1 / this)
MIN_PIVOT_RATIO = 1e-10


def _well_conditioned(L: np.ndarray) -> bool:
    """A Cholesky factor's squared pivots span at most 1 / MIN_PIVOT_RATIO."""
    d = np.diag(L) ** 2
    return bool(d.min() >= MIN_PIVOT_RATIO * d.max())


class NullSpaceStiffness:
    """Joint stiffness K_ns (Nm/rad) and damping D_ns (Nm s/rad) toward q_rest, projected into the
    dynamically consistent null space of the 6 x n tool Jacobian. Off while both are zero."""

    def __init__(self, n: int):
        self.n = n
        self.stiffness = np.zeros(n)
        self.damping = np.zeros(n)
        self.rest: Optional[np.ndarray] = None     # None: the posture of the first cycle
        self.rest_is_start = True
        self._rest_value = np.zeros(n)
        self._k, self._d = [0.0] * n, [0.0] * n
        self._rest_list: Optional[list] = None
        self.active = False
        self.tau = np.zeros(n)
        self._t0 = np.zeros(n)

    @counts_calls
    def configure(self, stiffness=None, damping=None, rest=None, rest_is_start=None) -> None:
        """Set K_ns (Nm/rad), D_ns (Nm s/rad) (one or n values, the table's ranges), the rest posture
        (rad, one or n values; it applies unless ``rest_is_start``) and/or ``rest_is_start`` (True: the
        posture of the next cycle); None keeps a value. ``rest`` alone also sets rest_is_start False."""
        n = self.n
        k = self.stiffness if stiffness is None else PARAMETERS['null_space_stiffness'].check_vector(stiffness, n)
        d = self.damping if damping is None else PARAMETERS['null_space_damping'].check_vector(damping, n)
        if n < 7 and (np.any(k > 0) or np.any(d > 0)):
            raise InputError('null_space_stiffness', stiffness if stiffness is not None else damping,
                             '0 (a 6-DOF arm has no null space)')
        r = self._rest_value if rest is None else PARAMETERS['null_space_rest'].check_vector(rest, n)
        start = self.rest_is_start if rest_is_start is None else rest_is_start
        if rest is not None and rest_is_start is None:
            start = False
        if not isinstance(start, (bool, np.bool_)):
            raise InputError('null_space_rest_is_start', rest_is_start, 'true or false')
        self.stiffness, self.damping = k, d
        self._k, self._d = k.tolist(), d.tolist()
        self._rest_value, self.rest_is_start = r, bool(start)
        self.rest = None if self.rest_is_start else r.copy()
        self._rest_list = None
        self.active = bool(np.any(k > 0) or np.any(d > 0))

    def start_rest(self, q: np.ndarray) -> None:
        """Take q (rad) as the rest posture if none is set yet (``rest_is_start``: the first cycle's)."""
        if self.rest is None:
            self.rest = q.copy()
            self._rest_list = None

    def _tau0(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        self.start_rest(q)
        t0 = self._t0
        np.subtract(self.rest, q, out=t0)
        t0 *= self.stiffness
        t0 -= self.damping * qdot
        return t0

    def torque(self, q: np.ndarray, qdot: np.ndarray, J: np.ndarray, M: np.ndarray) -> Optional[np.ndarray]:
        """Reference: N tau_0 with N = I - J^T Lambda J M^-1 formed explicitly (Nm); None near a
        singularity (see the module doc)."""
        t0 = self._tau0(q, qdot)
        try:
            np.linalg.cholesky(M)
            Minv = np.linalg.inv(M)
            A = J @ Minv @ J.T
            if not _well_conditioned(np.linalg.cholesky(0.5 * (A + A.T))):
                return None
        except np.linalg.LinAlgError:
            return None
        Lam = np.linalg.inv(A)
        N = np.eye(self.n) - J.T @ Lam @ J @ Minv
        np.dot(N, t0, out=self.tau)
        return self.tau

    def torque_fast(self, q: np.ndarray, qdot: np.ndarray, J: np.ndarray, M: np.ndarray) -> Optional[np.ndarray]:
        """:meth:`torque` as tau_0 - J^T (J M^-1 J^T)^-1 J M^-1 tau_0 from one Cholesky factor of M
        (tau_0 in plain floats; 6 LAPACK / BLAS calls); None near a singularity."""
        self.start_rest(q)
        if self._rest_list is None:
            self._rest_list = self.rest.tolist()
        t0 = [k * (r - x) - d * v for k, r, x, d, v in
              zip(self._k, self._rest_list, q.tolist(), self._d, qdot.tolist())]
        L, info = lapack.dpotrf(M, lower=1)
        if info != 0:
            return None                                                 # M not positive definite
        X, _ = lapack.dpotrs(L, np.column_stack((J.T, t0)), lower=1)   # [M^-1 J^T, M^-1 tau_0]
        Y = J @ X                                                       # [J M^-1 J^T, J M^-1 tau_0]
        L6, z, info = lapack.dposv(Y[:, :6], Y[:, 6], lower=1)
        if info != 0 or not _well_conditioned(L6):
            return None                                                 # J (nearly) singular
        tau = np.array(t0)
        tau -= J.T @ z
        return tau
