"""Gravity on the VSA-CubeBot chain: link masses, centres of mass, generalized gravity torque.

Link i (1-based) is the body that moves with joint i; its centre of mass is given in DH frame i
coordinates (m). ``gravity`` is the acceleration of gravity in base coordinates (m/s^2); the
default ``(0, -9.81, 0)`` puts "up" along +y0, the normal of the drawing plane y0 = 0 of seed 000
(the pen points along -y0 into the paper).

Sign convention: :func:`gravity_torque` returns ``g(q) = dV/dq`` (Nm), the torque the joints must
*supply* to hold the arm still (Pinocchio's ``computeGeneralizedGravity``). The torque gravity
exerts on shaft i is ``-g_i``.

API: :class:`LinkInertia` (+ ``from_parameters``), :func:`gravity_torque`, :func:`gravity_potential`,
:func:`build_dynamic_model` (a Pinocchio model with these inertias and an extra point frame,
used by the simulator's real-time path).
"""

from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence, Tuple

import numpy as np

from ..errors import ConfigError, InputError
from .dh import DHChain, as_chain

DEFAULT_GRAVITY = (0.0, -9.81, 0.0)


@dataclass(frozen=True)
class LinkInertia:
    """Masses (kg, (n,)) and centres of mass (m, (n, 3), DH frame i coordinates) of the n links."""

    masses: np.ndarray
    coms: np.ndarray

    def __post_init__(self) -> None:
        m = np.asarray(self.masses, dtype=float)
        c = np.asarray(self.coms, dtype=float)
        if m.ndim != 1 or m.size == 0 or not np.all(np.isfinite(m)) or np.any(m < 0):
            raise InputError('links.mass', self.masses, 'one finite mass >= 0 kg per link')
        if c.shape != (m.size, 3) or not np.all(np.isfinite(c)):
            raise InputError('links.com', self.coms, f'({m.size}, 3) finite coordinates (m)')
        m.setflags(write=False)
        c.setflags(write=False)
        object.__setattr__(self, 'masses', m)
        object.__setattr__(self, 'coms', c)

    @property
    def n(self) -> int:
        return int(self.masses.size)

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], source: str = '<parameters>',
                        prefix: str = 'links.') -> 'LinkInertia':
        """From flattened parameters ``<prefix>mass_kg`` (n numbers) and ``<prefix>com_mm``
        (3n numbers: x, y, z of link 1, then link 2, ...; mm, DH frame i); mm -> m here."""
        def numbers(key: str) -> list:
            full = prefix + key
            if full not in params:
                raise ConfigError(source, f'missing key "{full}"')
            value = params[full]
            if not isinstance(value, (list, tuple)) or not value or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                raise ConfigError(source, f'"{full}" must be a non-empty list of numbers, got {value!r}')
            return list(value)

        masses = numbers('mass_kg')
        coms = numbers('com_mm')
        if len(coms) != 3 * len(masses):
            raise ConfigError(source, f'"{prefix}com_mm" has {len(coms)} numbers, expected 3 per link '
                                      f'({3 * len(masses)} for {len(masses)} masses)')
        try:
            return cls(np.array(masses, dtype=float), np.array(coms, dtype=float).reshape(-1, 3) * 1e-3)
        except InputError as exc:
            raise ConfigError(source, str(exc)) from None


def _gravity_vector(gravity: Sequence[float]) -> np.ndarray:
    g = np.asarray(gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise InputError('gravity', gravity, 'a finite 3-vector (m/s^2, base frame)')
    return g


def _com_positions(chain: DHChain, links: LinkInertia, q: Any) -> Tuple[np.ndarray, np.ndarray, bool]:
    chain = as_chain(chain)
    if links.n != chain.n:
        raise InputError('links', links.n, f'{chain.n} links (one per joint of the chain)')
    qa, single = chain.check_q(q)
    T = chain.frames(qa)                                                  # (N, n+1, 4, 4)
    p = np.einsum('nkab,kb->nka', T[:, 1:, :3, :3], links.coms) + T[:, 1:, :3, 3]   # (N, n, 3)
    return T, p, single


def gravity_torque(chain: DHChain, links: LinkInertia, q: Any,
                   gravity: Sequence[float] = DEFAULT_GRAVITY) -> np.ndarray:
    """``g(q) = dV/dq`` (Nm), shape (N, n) or (n,) for a single q; vectorised over points.

    ``g_j = -sum_{i >= j} m_i gravity . (z_{j-1} x (p_i - o_{j-1}))`` with ``p_i`` the centre of
    mass of link i and ``z_{j-1}, o_{j-1}`` the axis of joint j.
    """
    gvec = _gravity_vector(gravity)
    T, p, single = _com_positions(chain, links, q)
    z = T[:, :-1, :3, 2]                                                  # (N, n, 3) axis of joint j
    o = T[:, :-1, :3, 3]
    n = links.n
    out = np.zeros((T.shape[0], n))
    weight = links.masses[:, None] * gvec[None, :]                        # (n, 3) force on each link
    for j in range(n):
        lever = p[:, j:, :] - o[:, j, None, :]                            # (N, n-j, 3)
        moment = np.cross(lever, weight[None, j:, :])                     # (N, n-j, 3)
        out[:, j] = -np.einsum('nka,na->n', moment, z[:, j, :])
    return out[0] if single else out


def gravity_potential(chain: DHChain, links: LinkInertia, q: Any,
                      gravity: Sequence[float] = DEFAULT_GRAVITY) -> np.ndarray:
    """Potential energy ``V(q) = -sum m_i gravity . p_i`` (J), shape (N,) or scalar."""
    gvec = _gravity_vector(gravity)
    _, p, single = _com_positions(chain, links, q)
    v = -np.einsum('nka,a,k->n', p, gvec, links.masses)
    return v[0] if single else v


def build_dynamic_model(chain: DHChain, links: LinkInertia, gravity: Sequence[float] = DEFAULT_GRAVITY,
                        point_frames: Optional[Mapping[str, Sequence[float]]] = None):
    """Pinocchio model of ``chain`` (the arm branch's builder) carrying ``links``' masses.

    ``point_frames`` maps names to points (m) in the last DH frame's coordinates; each becomes an
    operational frame (e.g. the centre of the felt-tip sphere). Rotational inertias are those of a
    small sphere (gravity does not depend on them). Returns ``(model, frame_ids)``.
    """
    import pinocchio as pin  # deferred: only the dynamic model needs Pinocchio, not arm/'s kinematics users

    from .pinocchio_model import TOOL_FRAME, build_model  # deferred with pinocchio above: it imports Pinocchio at load

    chain = as_chain(chain)
    if links.n != chain.n:
        raise InputError('links', links.n, f'{chain.n} links (one per joint of the chain)')
    model = build_model(chain)
    for i in range(chain.n):
        # Pinocchio body i = DH frame i-1 turned by q_i; DH frame i = body i * Tz(d) Tx(a) Rx(alpha).
        ca, sa = np.cos(chain.alpha[i]), np.sin(chain.alpha[i])
        R = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
        link = pin.SE3(R, np.array([chain.a[i], 0.0, chain.d[i]]))
        lever = link.act(np.asarray(links.coms[i], dtype=float))
        mass = float(links.masses[i])
        inertia = pin.Inertia.FromSphere(mass, 0.02) if mass > 0 else pin.Inertia.Zero()
        inertia.lever = lever
        model.inertias[i + 1] = inertia
    model.gravity.linear = _gravity_vector(gravity)
    ids = {}
    tool = model.frames[model.getFrameId(TOOL_FRAME)]
    for name, point in (point_frames or {}).items():
        placement = tool.placement * pin.SE3(np.eye(3), np.asarray(point, dtype=float))
        ids[name] = model.addFrame(pin.Frame(name, tool.parentJoint, tool.parentFrame if hasattr(tool, 'parentFrame')
                                             else 0, placement, pin.FrameType.OP_FRAME))
    ids[TOOL_FRAME] = model.getFrameId(TOOL_FRAME)
    return model, ids


__all__ = ['DEFAULT_GRAVITY', 'LinkInertia', 'gravity_torque', 'gravity_potential', 'build_dynamic_model']
