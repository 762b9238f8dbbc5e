"""Numerical inverse kinematics of the tool pose (damped least squares, optional elbow angle).

Used by law (2) for q_d (each cycle of a filtered target transition: on the 1 kHz path then, from
the last q_d, see ``CartesianStiffnessServo.target_ik``) and by the experiments to place the arm.
Without the elbow row the iterations run in the C extension where it is built
(``_servo_kernel.ik_solve`` via ``kernel.ik_loop``: Pinocchio's computeJointJacobians per
iteration, then the tool pose, pose error and damped-least-squares step below, in C).
"""

import math
from typing import Optional

import numpy as np
import pinocchio as pin

from ..errors import UnreachableError
from .kernel import ik_loop
from .pose_error import pose_error
from .robot_model import Kinematics
from .self_motion import ElbowAngle, wrap_angle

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
    use_elbow = elbow is not None and kin.robot.nv == 7
    if use_elbow and elbow_angle is None:
        elbow_angle = ElbowAngle(kin)
    tol2 = tol * tol
    r2 = math.inf
    loop = None if use_elbow else ik_loop(kin)
    if loop is not None:            # the same iterations in C (_servo_kernel.ik_solve)
        solve, (DJ, R_par, t_par, tip_R, tip_t, par) = loop
        status, done, r2 = solve(pin.computeJointJacobians, (kin.robot.model, kin.data, q), DJ, R_par, t_par,
                                 tip_R, tip_t, par, kin._plain, kin._pre, kin.robot.tool, p_d, R_d, q, tol, damping,
                                 MAX_STEP, max_iter, kin_at_q0)
        if status == 0:
            return q
        max_iter -= done            # status 1: numpy goes on from this q (a rotation error near pi)
        kin_at_q0 = False
    e = np.zeros(6)
    for i in range(max_iter):
        if i or not kin_at_q0:
            kin.update(q, gravity=False)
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
