"""Numerical inverse kinematics of the tool pose (damped least squares, optional elbow angle).

Used by law (2) for q_d (each cycle of a filtered target transition: on the 1 kHz path then, from
the last q_d, see ``CartesianStiffnessServo.target_ik``) and by the experiments to place the arm.
Without the elbow row, each iteration's pose error and damped-least-squares step run in the C
extension (``_servo_kernel.ik_step``, the same arithmetic) where it is built.
"""

import math
from typing import Optional

import numpy as np

from ..errors import UnreachableError
from .pose_error import pose_error
from .robot_model import Kinematics
from .self_motion import ElbowAngle, wrap_angle

try:
    from ._servo_kernel import ik_step as _ik_step
except ImportError:                 # not built: numpy does each iteration
    _ik_step = None

MAX_STEP = 0.3                      # rad: the largest joint step of one iteration


def solve_ik(kin: Kinematics, p_d: np.ndarray, R_d: np.ndarray, q0: np.ndarray, elbow: Optional[float] = None,
             elbow_angle: Optional[ElbowAngle] = None, tol: float = 1e-10, max_iter: int = 200,
             damping: float = 1e-6, kin_at_q0: bool = False) -> np.ndarray:
    """Joint positions (rad) putting the tool at (p_d, R_d) in the reference frame, from q0.

    For a 7-DOF arm with ``elbow`` given (rad), the elbow angle is solved for too (augmented
    Jacobian); otherwise the minimum-norm step keeps the self-motion near q0.
    ``kin_at_q0``: ``kin`` holds q0's kinematics already (q0 is what the last call with ``kin``
    returned, unedited): the first update is skipped. Raises :class:`UnreachableError` if the
    residual does not converge.
    """
    q = np.array(q0, dtype=float)
    e = np.zeros(6)
    use_elbow = elbow is not None and kin.robot.nv == 7
    if use_elbow and elbow_angle is None:
        elbow_angle = ElbowAngle(kin)
    step_c = None if use_elbow else _ik_step
    tol2 = tol * tol
    r2 = math.inf
    for i in range(max_iter):
        if i or not kin_at_q0:
            kin.update(q, gravity=False)
        if step_c is not None:
            r2 = step_c(kin.J, kin.p, kin.R, p_d, R_d, q, tol, damping, MAX_STEP)
            if r2 is not None:      # (None: a rotation error near pi, numpy below)
                if r2 < tol2:
                    return q
                continue
        pose_error(kin.p, kin.R, p_d, R_d, 'world', out=e)
        J, err = kin.J, e
        if use_elbow:
            psi = elbow_angle.evaluate()
            J = np.vstack([kin.J, elbow_angle.row])
            err = np.append(e, wrap_angle(elbow - psi))
        r2 = float(err @ err)
        if r2 < tol2:
            return q
        step = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(J.shape[0]), err)
        norm = np.linalg.norm(step)
        if norm > MAX_STEP:
            step *= MAX_STEP / norm
        q += step
    raise UnreachableError(f'inverse kinematics did not converge (residual {math.sqrt(r2):.3g})')
