"""Smooth commands: a first-order filter and a rate limit on the target pose and the stiffness.

The servo feeds every commanded target pose and Cartesian stiffness through a
:class:`CommandFilter`; each cycle moves the *applied* values (what the law sees) toward the
*commanded* ones:

- first order with time constant T (s): x += (1 - exp(-dt / T)) (x_c - x); T = 0: no filter;
- orientation on SO(3): R <- R exp(a log(R^T R_c)) (geodesic, a slerp by a = 1 - exp(-dt/T));
- stiffness: K <- K + a (K_c - K), a convex combination of two symmetric positive-definite
  matrices, so every applied K stays symmetric positive definite;
- then a rate limit on each cycle's step: position |dp| <= v_max dt (m/s), orientation angle
  <= w_max dt (rad/s), stiffness: the step is scaled (the whole matrix by one factor, so it stays
  SPD) until every translational entry changes by <= k_t dt (N/m/s), every rotational one by
  <= k_r dt (Nm/rad/s) and every coupling entry by <= sqrt(k_t k_r) dt.

With a fixed command every step stays on the straight line (position, stiffness) or the geodesic
(orientation) from where the transition began to the command, so the filter state is one path
parameter s in [0, 1] per quantity: x = x_0 + s (x_c - x_0), R = R_0 exp(s log(R_0^T R_c)), and
each cycle s += min(a (1 - s), rate x dt / path length): a few float operations per cycle, the same
numbers as the recursion above. A new command (or new filter settings) starts a new path from the
applied value. The path and its parameters also sit in two flat float64 buffers (``pose_state``,
``stiffness_state``, layouts :data:`POSE_STATE` and :data:`STIFFNESS_STATE`) that the compiled cycle
(servo/kernel.py) advances in place: either path continues a transition the other began.

Everything is off by default (T = 0, rates inf): the commanded values then apply at once, as
without this filter. The filter holds no time source: the servo passes its cycle time.
"""

import math
from typing import Optional

import numpy as np
import pinocchio as pin

from .parameters import PARAMETERS

#: Commanded and applied values closer than this are made equal (the transition has ended):
#: positions (m) and angles (rad) ...
SNAP = 1e-12
#: ... and stiffness entries, relative to the largest commanded entry
SNAP_STIFFNESS = 1e-9
#: the target path's buffer: p_0 (m), p_c - p_0 (m), its length (m), R_0 (row-major), w = log3(R_0^T R_c)
#: (rad), |w| (rad), the path parameters s_p and s_R (the offsets in the compiled kernel's FP_*)
POSE_STATE = {'p0': slice(0, 3), 'dp': slice(3, 6), 'length': 6, 'R0': slice(7, 16), 'w': slice(16, 19),
              'angle': 19, 's_p': 20, 's_R': 21}
#: the stiffness path's buffer: K_0 and K_c - K_0 (row-major, N/m, Nm/rad), the rate ratio (s), the
#: relative size of the step and the path parameter s (FK_* in the kernel)
STIFFNESS_STATE = {'K0': slice(0, 36), 'D': slice(36, 72), 'ratio': 72, 'size': 73, 's': 74}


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
        self._pose_path: Optional[tuple] = None     # (p_0, dp, length, R_0, w, angle) of the transition
        self.pose_state = np.zeros(22)              # the same path + s_p, s_R (POSE_STATE)
        self._stiffness_path: Optional[tuple] = None   # (K_0, D, rate ratio, relative size) of the transition
        self.stiffness_state = np.zeros(75)         # the same path + s (STIFFNESS_STATE)
        #: time (s) of the last servo cycle (None before the first; the compiled cycle sets it too)
        self.last_cycle_time: Optional[float] = None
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
            self.target_time_constant = PARAMETERS.check('target_time_constant', time_constant)
        if velocity_limit is not None:
            self.target_velocity_limit = PARAMETERS.check('target_velocity_limit', velocity_limit)
        if angular_velocity_limit is not None:
            self.target_angular_velocity_limit = PARAMETERS.check('target_angular_velocity_limit',
                                                                  angular_velocity_limit)
        self._pose_path = None                       # a new path from the applied target

    def set_stiffness_filter(self, time_constant=None, rate_limit=None, rotational_rate_limit=None) -> None:
        """Stiffness filter time constant (s, >= 0), translational (N/m/s) and rotational (Nm/rad/s) rate
        limits (> 0, inf = none); None keeps a value."""
        if time_constant is not None:
            self.stiffness_time_constant = PARAMETERS.check('stiffness_time_constant', time_constant)
        if rate_limit is not None:
            self.stiffness_rate_limit = PARAMETERS.check('stiffness_rate_limit', rate_limit)
        if rotational_rate_limit is not None:
            self.rotational_stiffness_rate_limit = PARAMETERS.check('rotational_stiffness_rate_limit',
                                                                    rotational_rate_limit)
        kt, kr = self.stiffness_rate_limit, self.rotational_stiffness_rate_limit
        self._rate_limited = math.isfinite(kt) or math.isfinite(kr)
        self._block[:3, :3] = kt
        self._block[3:, 3:] = kr
        self._block[:3, 3:] = self._block[3:, :3] = math.sqrt(kt * kr)
        self._stiffness_path = None                  # a new path from the applied stiffness

    @property
    def started(self) -> bool:
        """The servo has run a cycle (a change from now on is filtered; before, it applies at once)."""
        return self.last_cycle_time is not None

    # ------------------------------------------------------------ per cycle
    def time_step(self, t: float) -> float:
        """Seconds from the last cycle to t (0 at the first, never negative), without remembering t."""
        return 0.0 if self.last_cycle_time is None else max(t - self.last_cycle_time, 0.0)

    def elapsed(self, t: float) -> float:
        """:meth:`time_step` that remembers t (the cycle at t ran)."""
        dt = self.time_step(t)
        self.last_cycle_time = t
        return dt

    def command_pose(self, p_c: np.ndarray, R_c: np.ndarray) -> None:
        """A new commanded target; the path starts at the applied target of the next cycle."""
        self.p_c, self.R_c = p_c, R_c
        self._pose_path = None

    def command_stiffness(self, K_c: np.ndarray) -> None:
        """A new commanded stiffness; the path starts at the applied stiffness of the next cycle."""
        self.K_c = K_c
        self._stiffness_path = None

    @staticmethod
    def _advance(s: float, dt: float, tau: float, rate: float, length: float) -> float:
        """Path parameter one cycle further: first order toward 1, then at most rate x dt / length."""
        step = _gain(dt, tau) * (1.0 - s)
        if length > 0.0 and step * length > rate * dt:
            step = rate * dt / length
        s += step
        return 1.0 if (1.0 - s) * length <= SNAP or s >= 1.0 else s

    def pose_path(self, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        """The running target path (started at the applied target (p, R) if none runs; a command must be
        pending); returns :attr:`pose_state`."""
        if self._pose_path is None:
            dp = self.p_c - p
            w = pin.log3(R.T @ self.R_c)             # rotation to go, in the applied frame
            length, angle = math.sqrt(float(dp @ dp)), math.sqrt(float(w @ w))
            self._pose_path = (p, dp, length, R, w, angle)
            st = self.pose_state
            st[0:3], st[3:6], st[6], st[7:16], st[16:19], st[19] = p, dp, length, R.reshape(-1), w, angle
            st[20] = st[21] = 0.0
        return self.pose_state

    def arrive_pose(self):
        """End the target transition: returns the commanded (p, R), which apply exactly from now on."""
        out = self.p_c, self.R_c
        self.p_c = self.R_c = self._pose_path = None
        return out

    def step_pose(self, p: np.ndarray, R: np.ndarray, dt: float):
        """Applied target (p, R) one cycle of dt s further toward the commanded one; returns the new
        (p, R) (new arrays) or None when nothing is pending."""
        if self.p_c is None:
            return None
        p_next, R_next, s_p, s_R = self.peek_pose(p, R, dt)
        self.commit_pose(s_p, s_R)
        return p_next, R_next

    def peek_pose(self, p: np.ndarray, R: np.ndarray, dt: float):
        """:meth:`step_pose` without moving the path (a command must be pending): (p, R, s_p, s_R) of
        the next cycle, the commanded (p, R) on arrival; :meth:`commit_pose` (s_p, s_R) moves it."""
        st = self.pose_path(p, R)
        p0, dp, length, R0, w, angle = self._pose_path
        s_p = self._advance(float(st[20]), dt, self.target_time_constant, self.target_velocity_limit, length)
        s_R = self._advance(float(st[21]), dt, self.target_time_constant, self.target_angular_velocity_limit,
                            angle)
        if s_p == 1.0 and s_R == 1.0:                # arrived: exactly the command from now on
            return self.p_c, self.R_c, s_p, s_R
        return p0 + s_p * dp, R0 @ pin.exp3(s_R * w), s_p, s_R

    def commit_pose(self, s_p: float, s_R: float) -> None:
        """Move the target path to the parameters :meth:`peek_pose` returned (ends it on arrival)."""
        if s_p == 1.0 and s_R == 1.0:
            self.arrive_pose()
        else:
            self.pose_state[20], self.pose_state[21] = s_p, s_R

    def stiffness_path(self, K: np.ndarray) -> np.ndarray:
        """The running stiffness path (started at the applied K if none runs; a command must be pending);
        returns :attr:`stiffness_state`."""
        if self._stiffness_path is None:
            D = self.K_c - K
            # the path's length in seconds at the rate limits: the largest |D_ij| / rate_ij
            ratio = float((np.abs(D) / self._block).max()) if self._rate_limited else 0.0
            size = float(np.abs(D).max()) / max(float(np.abs(self.K_c).max()), 1.0)
            self._stiffness_path = (K, D, ratio, size)
            st = self.stiffness_state
            st[0:36], st[36:72], st[72], st[73], st[74] = K.reshape(-1), D.reshape(-1), ratio, size, 0.0
        return self.stiffness_state

    def arrive_stiffness(self) -> np.ndarray:
        """End the stiffness transition: returns the commanded K, which applies exactly from now on."""
        K = self.K_c
        self.K_c = self._stiffness_path = None
        return K

    def step_stiffness(self, K: np.ndarray, dt: float) -> Optional[np.ndarray]:
        """Applied stiffness one cycle further toward the commanded one (a new SPD array), or None."""
        if self.K_c is None:
            return None
        st = self.stiffness_path(K)
        K0, D, ratio, size = self._stiffness_path
        s = float(st[74])
        step = _gain(dt, self.stiffness_time_constant) * (1.0 - s)
        if ratio > 0.0 and step * ratio > dt:
            step = dt / ratio
        s += step
        if (1.0 - s) * size <= SNAP_STIFFNESS or s >= 1.0:
            return self.arrive_stiffness()
        st[74] = s
        return K0 + s * D

    def reset(self) -> None:
        """Forget pending commands and the cycle time (the next cycle starts a new transition)."""
        self.p_c = self.R_c = self.K_c = None
        self._pose_path = self._stiffness_path = None
        self.last_cycle_time = None
