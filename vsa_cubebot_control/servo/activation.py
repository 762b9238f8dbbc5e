"""The stiffness ramp of a servo that is being activated (lifecycle ``activate``).

On activation the target is the pose the arm is in, and the stiffness grows from zero to the
commanded one over ``duration_s`` with the smoothstep profile s(u) = 3u^2 - 2u^3, u = (t - t0) /
duration: s and ds/dt are continuous at both ends (ds/dt = 0 there), so neither the torque nor
the torque rate jumps when the ramp starts or ends. A disturbance or a new target during the
ramp therefore meets a stiffness that grows gradually, never the full one at once.
"""

import math
from typing import Optional

from ..errors import InputError


def check_ramp_time(seconds, name: str = 'activation_ramp_s') -> float:
    """A ramp time (s): finite and >= 0 (0: full stiffness at once)."""
    try:
        value = float(seconds)
    except (TypeError, ValueError):
        raise InputError(name, seconds, 'a number of seconds >= 0') from None
    if not (math.isfinite(value) and value >= 0.0):
        raise InputError(name, seconds, 'a finite number of seconds >= 0')
    return value


class StiffnessRamp:
    """Stiffness scale 0 -> 1 over ``duration_s`` (s) from the first :meth:`scale` call (or ``start``)."""

    def __init__(self, duration_s: float) -> None:
        self.duration_s = check_ramp_time(duration_s)
        self.t0: Optional[float] = None

    def start(self, t: float) -> None:
        self.t0 = float(t)

    def scale(self, t: float) -> float:
        """s(t) in [0, 1] (1 once the ramp is over; a clock that runs back holds s at 0)."""
        if self.t0 is None:
            self.t0 = float(t)
        if self.duration_s == 0.0:
            return 1.0
        u = (t - self.t0) / self.duration_s
        if u >= 1.0:
            return 1.0
        if not u > 0.0:
            return 0.0
        return u * u * (3.0 - 2.0 * u)

    def done(self, t: float) -> bool:
        return self.t0 is not None and (self.duration_s == 0.0 or t - self.t0 >= self.duration_s)
