"""Geometry of what the markers and the renderer draw (numpy only, SI units).

- :func:`cartesian_stiffness`: the pen's achieved Cartesian stiffness K_x = (J K_q^-1 J^T)^-1
  (N/m) for a position Jacobian J (3 x n, m/rad) and a diagonal joint stiffness K_q (Nm/rad),
  vectorised over points: the compliance of the joints seen at the pen, inverted;
- :func:`ellipsoid`: principal axes of a 3x3 stiffness K: rotation (columns = unit eigenvectors,
  right-handed) and semi-axes = ``scale`` x sqrt(eigenvalue / (1 N/m)). This is the ellipsoid of
  the forces f that store equal elastic energy, f^T K^-1 f = const (semi-axes ~ sqrt(k_i)); the
  square root keeps a 2000 N/m and a 30 N/m direction both visible (linear lengths would differ
  70-fold). ``scale`` (m) is the semi-axis of a 1 N/m direction;
- :func:`surface_triangles`: a height map over the drawing plane as a triangle list (base frame);
- :func:`circle_of_path`, :func:`circle_error`: centre / radius of a planned circle and the pen's
  offset from it in the plane's coordinates (in-plane e1, e2 components and the height along n).
"""

import math
from typing import Any, Sequence, Tuple

import numpy as np

from ..errors import InputError


def cartesian_stiffness(J: Any, k_q: Any) -> np.ndarray:
    """K_x = (J K_q^-1 J^T)^-1, (N, 3, 3) N/m, for J (N, 3, n) m/rad and joint stiffness k_q (N, n) Nm/rad > 0."""
    J = np.asarray(J, dtype=float)
    k = np.asarray(k_q, dtype=float)
    single = J.ndim == 2
    if single:
        J, k = J[None], k[None]
    if J.ndim != 3 or J.shape[1] != 3 or k.shape != (J.shape[0], J.shape[2]):
        raise InputError('J, k_q', (J.shape, k.shape), '(N, 3, n) and (N, n)')
    if not (np.all(np.isfinite(k)) and np.all(k > 0)):
        raise InputError('k_q', k.tolist(), 'finite joint stiffness > 0 Nm/rad')
    C = np.einsum('nij,nj,nkj->nik', J, 1.0 / k, J)       # J K_q^-1 J^T, m/N
    K = np.linalg.inv(C)
    K = 0.5 * (K + np.swapaxes(K, 1, 2))
    return K[0] if single else K


def ellipsoid(K: Any, scale: float) -> Tuple[np.ndarray, np.ndarray]:
    """(R (3, 3) right-handed eigenvectors as columns, semi-axes (3,) m = ``scale`` x sqrt(eigenvalue in N/m))."""
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise InputError('stiffness', K.tolist(), 'a finite 3x3 matrix (N/m)')
    w, V = np.linalg.eigh(0.5 * (K + K.T))
    if np.linalg.det(V) < 0:
        V[:, 2] = -V[:, 2]
    return V, np.sqrt(np.maximum(w, 0.0)) * float(scale)


def surface_triangles(height, origin: Any, rotation: Any, half_size: float, cells: int) -> np.ndarray:
    """Triangle list (3 T, 3) m, base frame, of ``height(x, y)`` (m, plane coordinates, vectorised)
    over a square of ``half_size`` (m) around the plane ``origin``; ``rotation`` columns e1, e2, n."""
    if not (isinstance(cells, int) and cells >= 1):
        raise InputError('cells', cells, 'an integer >= 1')
    u = np.linspace(-half_size, half_size, cells + 1)
    X, Y = np.meshgrid(u, u, indexing='ij')
    Z = np.asarray(height(X.ravel(), Y.ravel()), dtype=float).reshape(X.shape)
    P = np.stack([X, Y, Z], axis=-1) @ np.asarray(rotation, dtype=float).T + np.asarray(origin, dtype=float)
    a, b, c, d = P[:-1, :-1], P[1:, :-1], P[1:, 1:], P[:-1, 1:]
    tri = np.stack([a, b, c, a, c, d], axis=2)             # two triangles per cell
    return tri.reshape(-1, 3)


def circle_of_path(points: Any) -> Tuple[np.ndarray, float, np.ndarray]:
    """(centre (3,), radius m, rotation (3, 3) with columns e1, e2, n) of a planned circle's points (N, 3).

    e1 points from the centre to the first point, n = the plane normal (right-handed with the
    path's direction of travel), e2 = n x e1."""
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 3 or not np.all(np.isfinite(P)):
        raise InputError('path points', getattr(P, 'shape', P), 'at least 3 finite 3-D points (m)')
    c = P.mean(axis=0)
    r = float(np.mean(np.linalg.norm(P - c, axis=1)))
    n = np.cross(P[0] - c, P[1] - c)
    if np.linalg.norm(n) < 1e-15:
        raise InputError('path points', 'collinear', 'points on a circle')
    n /= np.linalg.norm(n)
    e1 = P[0] - c
    e1 = e1 - n * (e1 @ n)
    e1 /= np.linalg.norm(e1)
    return c, r, np.column_stack([e1, np.cross(n, e1), n])


def circle_error(tip: Any, centre: Any, radius: float, rotation: Any) -> np.ndarray:
    """Offset (m) of pen tips (N, 3) (or one (3,)) from the circle, in plane coordinates: the in-plane
    vector from the nearest circle point to the tip's projection (e1, e2) and its height along n."""
    p = (np.asarray(tip, dtype=float) - np.asarray(centre, dtype=float)) @ np.asarray(rotation, dtype=float)
    single = p.ndim == 1
    p = np.atleast_2d(p)
    rho = np.hypot(p[:, 0], p[:, 1])
    safe = np.where(rho > 0, rho, 1.0)
    out = p.copy()
    out[:, 0] -= radius * np.where(rho > 0, p[:, 0] / safe, 1.0)
    out[:, 1] -= radius * np.where(rho > 0, p[:, 1] / safe, 0.0)
    return out[0] if single else out


class PointCircleError:
    """:func:`circle_error` of one pen tip in plain Python floats (a node calls it at 200 Hz; the
    numpy version spends ~50 us per point on array set-up, this ~3 us): ``PointCircleError(centre,
    radius, rotation)(tip)`` -> (x, y, z) m."""

    def __init__(self, centre: Any, radius: float, rotation: Any) -> None:
        self.c = tuple(float(v) for v in np.asarray(centre, dtype=float))
        R = np.asarray(rotation, dtype=float)
        self.cols = tuple(tuple(float(v) for v in R[:, k]) for k in range(3))
        self.r = float(radius)

    def __call__(self, tip: Sequence[float]) -> Tuple[float, float, float]:
        cx, cy, cz = self.c
        dx, dy, dz = tip[0] - cx, tip[1] - cy, tip[2] - cz
        (a0, a1, a2), (b0, b1, b2), (n0, n1, n2) = self.cols
        x, y, z = dx * a0 + dy * a1 + dz * a2, dx * b0 + dy * b1 + dz * b2, dx * n0 + dy * n1 + dz * n2
        rho = math.hypot(x, y)
        if rho > 0:
            return x - self.r * x / rho, y - self.r * y / rho, z
        return x - self.r, y, z


__all__ = ['cartesian_stiffness', 'ellipsoid', 'surface_triangles', 'circle_of_path', 'circle_error', 'PointCircleError']
