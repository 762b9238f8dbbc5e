"""The ``--start`` / ``--end`` window of the bag commands (s from the bag's first message)."""

import math
from typing import Optional

from ..errors import InputError


def check_window(start_s: Optional[float], end_s: Optional[float],
                 origin: str = 'the first message of the bag') -> None:
    """Validate a ``--start``/``--end`` window (s from ``origin``): finite, >= 0, end after start.
    Raises :class:`InputError` naming the option."""
    for option, value in (('--start', start_s), ('--end', end_s)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise InputError(option, value, f'a finite time >= 0 s from {origin}')
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise InputError('--end', end_s, f'a time after --start {start_s} s')
