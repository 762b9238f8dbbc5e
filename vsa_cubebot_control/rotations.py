"""Rotations: quaternions (both component orders) and rotation vectors, through Pinocchio.

Two orders meet in this package: geometry_msgs/Quaternion is ``(x, y, z, w)`` (``xyzw``), seed
001 and the servo's parameters write ``(w, x, y, z)`` (``wxyz``). The function names say which.
Quaternions returned have ``w >= 0``; quaternions taken are normalised first. Rotation vectors are
axis * angle (rad), the shortest rotation (``|angle| <= pi``).
"""

from typing import Tuple

import numpy as np
import pinocchio as pin

from .errors import InputError


def _quaternion(w: float, x: float, y: float, z: float, order: str) -> pin.Quaternion:
    q = pin.Quaternion(float(w), float(x), float(y), float(z))
    norm = q.norm()
    if not (np.isfinite(norm) and norm > 0):
        raise InputError('quaternion', [w, x, y, z] if order == 'wxyz' else [x, y, z, w],
                         f'a finite non-zero quaternion ({", ".join(order)})')
    q.normalize()
    return q


def quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)``, ``w >= 0``, of a 3x3 rotation matrix."""
    x, y, z, w = quaternion_xyzw(R)
    return np.array([w, x, y, z])


def quaternion_xyzw(R: np.ndarray) -> Tuple[float, float, float, float]:
    """Unit quaternion ``(x, y, z, w)``, ``w >= 0``, of a 3x3 rotation matrix (geometry_msgs order), as
    floats (no arrays: the servo's 100 Hz feedback)."""
    x, y, z, w = pin.Quaternion(np.asarray(R, dtype=float)).normalized().coeffs().tolist()
    return (x, y, z, w) if w >= 0 else (-x, -y, -z, -w)


def matrix_from_wxyz(q) -> np.ndarray:
    """Rotation matrix of a quaternion ``(w, x, y, z)``."""
    w, x, y, z = q
    return _quaternion(w, x, y, z, 'wxyz').toRotationMatrix()


def matrices_from_xyzw(q) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of quaternions (N, 4) ``(x, y, z, w)`` (normalised first), the
    matrices :func:`matrix_from_wxyz` gives one by one, in one numpy pass."""
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1)
    bad = ~(np.isfinite(norm) & (norm > 0))
    if bad.any():
        raise InputError('quaternion', q[np.argmax(bad)].tolist(), 'a finite non-zero quaternion (x, y, z, w)')
    x, y, z, w = (q / norm[:, None]).T
    R = np.empty((q.shape[0], 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def multiply_wxyz(a, b) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions ``(w, x, y, z)`` (not normalised)."""
    p = pin.Quaternion(*(float(v) for v in a)) * pin.Quaternion(*(float(v) for v in b))
    return np.array([p.w, p.x, p.y, p.z])


def rotation_vector_wxyz(q) -> np.ndarray:
    """Axis * angle (rad) of a quaternion ``(w, x, y, z)``."""
    w, x, y, z = q
    return np.asarray(pin.log3(_quaternion(w, x, y, z, 'wxyz')), dtype=float)


def rotation_between_xyzw(q_from, q_to) -> np.ndarray:
    """World-frame rotation vector (rad) taking orientation ``q_from`` to ``q_to`` (both ``(x, y, z,
    w)``): the axis * angle of ``R_to R_from^T``."""
    a = _quaternion(q_from[3], q_from[0], q_from[1], q_from[2], 'xyzw')
    b = _quaternion(q_to[3], q_to[0], q_to[1], q_to[2], 'xyzw')
    return np.asarray(pin.log3(b * a.conjugate()), dtype=float)
