"""Joint friction: the servo's compensation model (viscous + Coulomb, seed 001 sec. 4) and the
parameters of the simulated plant's friction (adds stiction breakaway levels).

Sign convention: a friction *compensation* torque points along the joint velocity; the plant's
friction torque opposes it.
"""

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ..errors import InputError


def _vec(name: str, value, n: int) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(name, value, f'{n} finite values >= 0')
    return arr


@dataclass(frozen=True)
class FrictionModel:
    """Viscous b (Nm s/rad), Coulomb c (Nm) and, for a plant, stiction breakaway s (Nm, >= c).

    ``smoothing_velocity`` (rad/s) is the width of the tanh that replaces sign(qdot) in the
    compensation; ``stribeck_velocity`` (rad/s) the decay of stiction to Coulomb in the plant.
    """

    viscous: np.ndarray
    coulomb: np.ndarray
    stiction: Optional[np.ndarray] = None
    smoothing_velocity: float = 0.01
    stribeck_velocity: float = 0.02

    @classmethod
    def create(cls, n: int, viscous=0.0, coulomb=0.0, stiction: Optional[Sequence[float]] = None,
               smoothing_velocity: float = 0.01, stribeck_velocity: float = 0.02) -> 'FrictionModel':
        """Validated model for n joints (scalars broadcast)."""
        b, c = _vec('viscous', viscous, n), _vec('coulomb', coulomb, n)
        s = None if stiction is None else _vec('stiction', stiction, n)
        if s is not None and np.any(s < c):
            raise InputError('stiction', stiction, 'breakaway levels >= the Coulomb levels')
        if not (smoothing_velocity > 0 and stribeck_velocity > 0):
            raise InputError('smoothing_velocity/stribeck_velocity', (smoothing_velocity, stribeck_velocity), '> 0')
        return cls(b, c, s, float(smoothing_velocity), float(stribeck_velocity))

    @classmethod
    def none(cls, n: int) -> 'FrictionModel':
        """No friction at all."""
        return cls.create(n)

    def compensation(self, qdot: np.ndarray, out: Optional[np.ndarray] = None) -> np.ndarray:
        """tau_f = b qdot + c tanh(qdot / v_s) (Nm): what the servo adds to cancel friction."""
        if out is None:
            out = np.empty_like(qdot)
        np.divide(qdot, self.smoothing_velocity, out=out)
        np.tanh(out, out=out)
        out *= self.coulomb
        out += self.viscous * qdot
        return out

    def without_stiction(self) -> 'FrictionModel':
        """The same viscous and Coulomb terms, no stiction (what a compensation model can know)."""
        return FrictionModel(self.viscous, self.coulomb, None, self.smoothing_velocity, self.stribeck_velocity)


@dataclass(frozen=True)
class SigmoidFriction:
    """Gaz et al. (2019) Panda friction: tau_f = phi1/(1+exp(-phi2 (qd+phi3))) - phi1/(1+exp(-phi2 phi3))."""

    phi1: np.ndarray
    phi2: np.ndarray
    phi3: np.ndarray

    def compensation(self, qdot: np.ndarray, out: Optional[np.ndarray] = None) -> np.ndarray:
        """Friction torque along the velocity (Nm) = the compensation torque."""
        val = self.phi1 / (1.0 + np.exp(-self.phi2 * (qdot + self.phi3))) \
            - self.phi1 / (1.0 + np.exp(-self.phi2 * self.phi3))
        if out is None:
            return val
        out[:] = val
        return out

    def slope(self, qdot: np.ndarray) -> np.ndarray:
        """d tau_f / d qdot (Nm s/rad)."""
        e = np.exp(-self.phi2 * (qdot + self.phi3))
        return self.phi1 * self.phi2 * e / (1.0 + e) ** 2
