"""The count of set-up changes made around the servo's setters, for the compiled steady lane (servo/kernel.py).

The lane reuses the C-call arguments of the last plain cycle, so a change made without a servo
setter must re-arm it as a setter does: an assignment inside :class:`~.laws.Gains` or
:class:`~.laws.Limits` (``servo.gains.Kp = K`` instead of ``servo.set_stiffness``; they derive from
:class:`CountsWrites`), or a direct ``configure`` of the null space or joint-limit avoidance
(:func:`counts_calls`). Each moves :data:`COUNT` on, and the lane runs only while the count is the
one it was armed at. (Writes into an array in place need nothing: the C call reads the same
memory.) One count for all servos of a process: a change to one re-arms the others once.
"""

import functools

#: [changes so far]: a list, so that readers hold the container and see the current value
COUNT = [0]


class CountsWrites:
    """Every attribute assignment of an instance moves :data:`COUNT` on (for objects written only when
    their settings change, never per cycle)."""

    __slots__ = ()

    def __setattr__(self, name: str, value) -> None:
        COUNT[0] += 1
        object.__setattr__(self, name, value)


def counts_calls(method):
    """``method`` (one that changes settings), moving :data:`COUNT` on at each call."""
    @functools.wraps(method)
    def counted(*args, **kwargs):
        COUNT[0] += 1
        return method(*args, **kwargs)
    return counted
