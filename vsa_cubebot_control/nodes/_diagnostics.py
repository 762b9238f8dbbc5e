"""The /diagnostics side of every node: levels, status builders, and a status republished at 1 Hz.

- Levels :data:`OK`, :data:`WARN`, :data:`ERROR`, :data:`STALE` (diagnostic_msgs/DiagnosticStatus);
  :func:`diagnostic_status`, :func:`diagnostic_array` build the messages, :func:`single_status_array`
  the one-status array the servo nodes publish themselves.

``Diagnostics(transport, name)`` creates the publisher; ``set(level, message, **values)`` changes
the node's status and publishes at once when level or message changed; a wall/sim-clock timer
republishes every ``period_s`` so late subscribers and ``ros2 topic echo`` see it. Bad-input
reports are logged rate-limited (``throttle_s``) by the caller through :meth:`reject`.
"""

from typing import Dict, Iterable, List, Mapping, Optional, Tuple

import numpy as np

from ..transport import QoS, Transport
from ..transport.messages import DiagnosticArray, DiagnosticStatus, Header, KeyValue, Time
from ..topics import DIAGNOSTICS

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


def diagnostic_status(level: int, name: str, message: str, hardware_id: str = '',
                      values: Optional[Mapping[str, object]] = None) -> DiagnosticStatus:
    """One DiagnosticStatus; ``values`` become KeyValue pairs (str of each value)."""
    kv = [KeyValue(key=str(k), value=_text(v)) for k, v in (values or {}).items()]
    return DiagnosticStatus(level=int(level), name=name, message=message, hardware_id=hardware_id, values=kv)


def _text(value: object) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    if isinstance(value, (list, tuple, np.ndarray)):
        return '[' + ', '.join(_text(v) for v in np.asarray(value).tolist()) + ']'
    return str(value)


def diagnostic_array(stamp: Time, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    return DiagnosticArray(header=Header(stamp=stamp, frame_id=''), status=list(statuses))


def single_status_array(now: Time, name: str, level: int, message: str, values: Iterable[Tuple[str, object]],
                        hardware_id: str = '') -> DiagnosticArray:
    """A DiagnosticArray of one status (``values``: (key, value) pairs)."""
    return diagnostic_array(now, [diagnostic_status(level, name, message, hardware_id, dict(values))])


class Diagnostics:
    """Status of one node for /diagnostics (``name`` = ``<node>: <what>``, as diagnostic_updater)."""

    def __init__(self, transport: Transport, name: Optional[str] = None, period_s: Optional[float] = 1.0,
                 hardware_id: str = '') -> None:
        self.t = transport
        self.name = name or f'{transport.node_name}: status'
        self.hardware_id = hardware_id
        self.pub = transport.create_publisher(DiagnosticArray, DIAGNOSTICS, QoS.STREAM)
        self.status: DiagnosticStatus = diagnostic_status(OK, self.name, 'starting', hardware_id)
        self.extra: List[DiagnosticStatus] = []
        self.rejected = 0
        if period_s is not None:  # None: the owner publishes (e.g. the bridge, with its module statuses)
            transport.create_timer(period_s, self.publish)

    def set(self, level: int, message: str, values: Optional[Dict[str, object]] = None) -> None:
        changed = (level != self.status.level or message != self.status.message)
        merged = {'rejected_inputs': self.rejected}
        merged.update(values or {})
        self.status = diagnostic_status(level, self.name, message, self.hardware_id, merged)
        if changed:
            self.publish()

    def reject(self, what: str, reason: str, level: int = ERROR) -> None:
        """A bad input was rejected: count, log (rate-limited) and publish it."""
        self.rejected += 1
        self.t.logger.error(f'rejected {what}: {reason}', throttle_duration_sec=1.0, throttle_key=what)
        self.set(level, f'rejected {what}: {reason}')

    def publish(self) -> None:
        """Publish the status (+ ``extra``); its ``malformed_samples`` value is refreshed from the transport."""
        values = [kv for kv in self.status.values if kv.key != 'malformed_samples']
        self.status.values = values + [KeyValue(key='malformed_samples', value=str(self.t.malformed_samples))]
        self.pub.publish(diagnostic_array(self.t.now_msg(), [self.status, *self.extra]))


__all__ = ['Diagnostics', 'OK', 'WARN', 'ERROR', 'STALE', 'LEVEL_NAMES', 'diagnostic_status', 'diagnostic_array',
           'single_status_array']
