"""Smooth commands: a first-order filter and a rate limit on the target pose and the stiffness.

The servo feeds every commanded target pose and Cartesian stiffness through a
:class:`CommandFilter`; each cycle :meth:`CommandFilter.advance` moves the *applied* values
(what the law sees) toward the *commanded* ones:

- first order with time constant T (s): x += (1 - exp(-dt / T)) (x_c - x); T = 0: no filter;
- orientation on SO(3): R <- R exp(a log(R^T R_c)) (geodesic, a slerp by a = 1 - exp(-dt/T));
- stiffness: K <- K + a (K_c - K), a convex combination of two symmetric positive-definite
  matrices, so every applied K stays symmetric positive definite;
- then a rate limit on each cycle's step: position |dp| <= v_max dt (m/s), orientation angle
  <= w_max dt (rad/s), stiffness: the step is scaled (the whole matrix by one factor, so it stays
  SPD) until every translational entry changes by <= k_t dt (N/m/s), every rotational one by
  <= k_r dt (Nm/rad/s) and every coupling entry by <= sqrt(k_t k_r) dt.

Everything is off by default (T = 0, rates inf): the commanded values then apply at once, as
without this filter. The filter holds no time source: the servo passes its cycle time.
"""

import math
from typing import Optional

import numpy as np
import pinocchio as pin

from ..errors import InputError

#: Commanded and applied values closer than this are made equal (the transition has ended):
#: positions (m) and angles (rad) ...
SNAP = 1e-12
#: ... and stiffness entries, relative to the largest commanded entry
SNAP_STIFFNESS = 1e-9


def _nonnegative(value, name: str, unit: str, allow_inf: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not v >= 0 or (math.isinf(v) and not allow_inf):
        raise InputError(name, value, f'a number >= 0 ({unit})' + ('' if allow_inf else ', finite'))
    return v


def _rate(value, name: str, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not v > 0:
        raise InputError(name, value, f'a number > 0 ({unit}; .inf disables)')
    return v


def _gain(dt: float, tau: float) -> float:
    """Step fraction of a first-order lag with time constant tau (s) over dt (s); tau 0 -> 1."""
    return 1.0 if tau == 0.0 else -math.expm1(-dt / tau)


class CommandFilter:
    """First-order filter + rate limit between commanded and applied target pose and stiffness."""

    def __init__(self) -> None:
        self.target_time_constant = 0.0             # s
        self.target_velocity_limit = math.inf       # m/s
        self.target_angular_velocity_limit = math.inf   # rad/s
        self.stiffness_time_constant = 0.0          # s
        self.stiffness_rate_limit = math.inf        # N/m/s (translational entries)
        self.rotational_stiffness_rate_limit = math.inf   # Nm/rad/s (rotational entries)
        self.p_c: Optional[np.ndarray] = None       # commanded target (None: none pending)
        self.R_c: Optional[np.ndarray] = None
        self.K_c: Optional[np.ndarray] = None       # commanded stiffness (None: none pending)
        self._last_t: Optional[float] = None
        self._block = np.full((6, 6), math.inf)     # per-entry rate (N/m/s, Nm/rad/s, coupling)
        self._rate_limited = False

    # ------------------------------------------------------------ configuration
    @property
    def filters_target(self) -> bool:
        """Target changes pass through a filter or a rate limit."""
        return (self.target_time_constant > 0 or math.isfinite(self.target_velocity_limit)
                or math.isfinite(self.target_angular_velocity_limit))

    @property
    def filters_stiffness(self) -> bool:
        """Stiffness changes pass through a filter or a rate limit."""
        return (self.stiffness_time_constant > 0 or math.isfinite(self.stiffness_rate_limit)
                or math.isfinite(self.rotational_stiffness_rate_limit))

    def set_target_filter(self, time_constant=None, velocity_limit=None, angular_velocity_limit=None) -> None:
        """Target filter time constant (s, >= 0; 0 = none), linear (m/s) and angular (rad/s) rate limits
        (> 0, inf = none); None keeps a value."""
        if time_constant is not None:
            self.target_time_constant = _nonnegative(time_constant, 'target_time_constant', 's')
        if velocity_limit is not None:
            self.target_velocity_limit = _rate(velocity_limit, 'target_velocity_limit', 'm/s')
        if angular_velocity_limit is not None:
            self.target_angular_velocity_limit = _rate(angular_velocity_limit, 'target_angular_velocity_limit',
                                                       'rad/s')

    def set_stiffness_filter(self, time_constant=None, rate_limit=None, rotational_rate_limit=None) -> None:
        """Stiffness filter time constant (s, >= 0), translational (N/m/s) and rotational (Nm/rad/s) rate
        limits (> 0, inf = none); None keeps a value."""
        if time_constant is not None:
            self.stiffness_time_constant = _nonnegative(time_constant, 'stiffness_time_constant', 's')
        if rate_limit is not None:
            self.stiffness_rate_limit = _rate(rate_limit, 'stiffness_rate_limit', 'N/m/s')
        if rotational_rate_limit is not None:
            self.rotational_stiffness_rate_limit = _rate(rotational_rate_limit, 'rotational_stiffness_rate_limit',
                                                         'Nm/rad/s')
        kt, kr = self.stiffness_rate_limit, self.rotational_stiffness_rate_limit
        self._rate_limited = math.isfinite(kt) or math.isfinite(kr)
        self._block[:3, :3] = kt
        self._block[3:, 3:] = kr
        self._block[:3, 3:] = self._block[3:, :3] = math.sqrt(kt * kr)

    @property
    def started(self) -> bool:
        """The servo has run a cycle (a change from now on is filtered; before, it applies at once)."""
        return self._last_t is not None

    # ------------------------------------------------------------ per cycle
    def elapsed(self, t: float) -> float:
        """Seconds since the last cycle (0 at the first, never negative); remembers t."""
        dt = 0.0 if self._last_t is None else max(t - self._last_t, 0.0)
        self._last_t = t
        return dt

    def step_pose(self, p: np.ndarray, R: np.ndarray, dt: float):
        """Applied target (p, R) one cycle of dt s further toward the commanded one; returns the new
        (p, R) (new arrays) or None when nothing is pending."""
        if self.p_c is None:
            return None
        dp = self.p_c - p
        w = pin.log3(R.T @ self.R_c)                 # rotation still to go, in the applied frame
        a = _gain(dt, self.target_time_constant)
        dp *= a
        w *= a
        dist = math.sqrt(float(dp @ dp))
        limit = self.target_velocity_limit * dt
        if dist > limit:
            dp *= limit / dist
        ang = math.sqrt(float(w @ w))
        limit = self.target_angular_velocity_limit * dt
        if ang > limit:
            w *= limit / ang
        p_new = p + dp
        R_new = R @ pin.exp3(w)
        left = self.p_c - p_new
        if math.sqrt(float(left @ left)) <= SNAP and np.linalg.norm(pin.log3(R_new.T @ self.R_c)) <= SNAP:
            p_new, R_new = self.p_c, self.R_c        # arrived: exactly the command from now on
            self.p_c = self.R_c = None
        return p_new, R_new

    def step_stiffness(self, K: np.ndarray, dt: float) -> Optional[np.ndarray]:
        """Applied stiffness one cycle further toward the commanded one (a new SPD array), or None."""
        if self.K_c is None:
            return None
        D = self.K_c - K
        D *= _gain(dt, self.stiffness_time_constant)
        if self._rate_limited:
            if dt <= 0.0:
                return K
            ratio = float((np.abs(D) / (self._block * dt)).max())    # inf rate -> 0: unlimited entry
            if ratio > 1.0:
                D /= ratio
        K_new = K + D
        if np.abs(self.K_c - K_new).max() <= SNAP_STIFFNESS * max(np.abs(self.K_c).max(), 1.0):
            K_new = self.K_c
            self.K_c = None
        return K_new

    def reset(self) -> None:
        """Forget pending commands and the cycle time (the next cycle starts a new transition)."""
        self.p_c = self.R_c = self.K_c = None
        self._last_t = None
