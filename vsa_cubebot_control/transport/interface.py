"""The Transport interface every node is written against, QoS profiles and small records.

A node of this package is a small class that takes a :class:`Transport` in its constructor and
does all its wiring there; ``main(argv)`` hands it to :func:`~vsa_cubebot_control.transport.run_node`
which parses ``--transport ros|dds|auto``, ``--params-file`` and ``--ros-args`` (``-r __node:=``,
``-r __ns:=``, ``-r from:=to``, ``-p name:=value``, ``--params-file``), creates the transport,
builds the node, spins, and exits cleanly on Ctrl-C / SIGTERM::

    from vsa_cubebot_control.transport import QoS, run_node
    from vsa_cubebot_control.transport.messages import JointState, Float64MultiArray

    class Doubler:
        '''Publishes 2 * position of every JointState it receives.'''

        def __init__(self, transport):
            self.t = transport
            self.gain = transport.declare_parameter('gain', 2.0, description='output / input (1)')
            transport.add_on_set_parameters_callback(self._on_set)
            self.pub = transport.create_publisher(Float64MultiArray, '~/out', QoS.COMMAND)
            transport.create_subscription(JointState, '/joint_states', self._on_state, QoS.STREAM)
            transport.create_timer(1.0, lambda: transport.logger.info('alive'))

        def _on_set(self, changes):
            if changes.get('gain', 1.0) <= 0.0:
                return False, 'gain must be > 0'
            self.gain = changes.get('gain', self.gain)
            return True, ''

        def _on_state(self, msg):
            self.pub.publish(Float64MultiArray(data=[self.gain * p for p in msg.position]))

        def close(self):          # optional: called once before the transport shuts down
            pass

    def main(argv=None):
        return run_node(Doubler, argv, 'doubler')

Guarantees on both backends: callbacks of one transport (subscriptions, timers, parameter
callbacks from remote) run on its spin thread, one at a time (single-threaded executor);
a callback that raises is logged with its traceback and the node keeps running; ``publish``
may be called from any thread.

For recorders (the bags area): :meth:`Transport.create_serialized_subscription` delivers the
CDR bytes exactly as received (4-byte encapsulation header included) plus a
:class:`ReceivedInfo` (receive time, source time, ns); :meth:`Publisher.publish_serialized`
sends such bytes unchanged; :meth:`Transport.get_topic_names_and_types` lists what is on the bus.
"""

import abc
import logging
import sys
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple, Type, TypeVar, Union

from ..errors import InputError
from . import messages as msgs
from .parameters import OnSetCallback, SetParametersResult

M = TypeVar('M')

RELIABLE, BEST_EFFORT = 'reliable', 'best_effort'
VOLATILE, TRANSIENT_LOCAL = 'volatile', 'transient_local'
KEEP_LAST, KEEP_ALL = 'keep_last', 'keep_all'


@dataclass(frozen=True)
class QoS:
    """The QoS policies ROS 2 users set: reliability, durability, history and depth.

    Presets (the topic contract: topics.py, msg_docs/README.md): ``QoS.PLAN`` (reliable, transient-local,
    keep-last 1: late joiners get the last plan), ``QoS.STREAM`` (reliable, volatile, keep-last
    10 = ROS default), ``QoS.COMMAND`` (reliable, volatile, keep-last 1), ``QoS.SENSOR_DATA``
    (best effort, volatile, keep-last 5 = rclpy qos_profile_sensor_data), ``QoS.CLOCK``
    (reliable, volatile, keep-last 1, what /clock is published with by replay) and
    ``QoS.CLOCK_SUB`` (best effort, keep-last 1, how rclcpp/rclpy subscribe to /clock),
    ``QoS.TF`` (reliable, volatile, keep-last 100: tf2_ros' /tf broadcaster) and ``QoS.LATEST``
    (best effort, volatile, keep-last 1: a control loop's reader of a periodic stream).
    """
    reliability: str = RELIABLE
    durability: str = VOLATILE
    history: str = KEEP_LAST
    depth: int = 10

    def __post_init__(self) -> None:
        if self.reliability not in (RELIABLE, BEST_EFFORT):
            raise InputError('QoS reliability', self.reliability, f'{RELIABLE!r} or {BEST_EFFORT!r}')
        if self.durability not in (VOLATILE, TRANSIENT_LOCAL):
            raise InputError('QoS durability', self.durability, f'{VOLATILE!r} or {TRANSIENT_LOCAL!r}')
        if self.history not in (KEEP_LAST, KEEP_ALL):
            raise InputError('QoS history', self.history, f'{KEEP_LAST!r} or {KEEP_ALL!r}')
        if self.history == KEEP_LAST and (not isinstance(self.depth, int) or self.depth < 1):
            raise InputError('QoS depth', self.depth, 'an integer >= 1 for keep_last')

    def for_writer(self) -> 'QoS':
        """The profile a publisher uses: a reliable, volatile, keep-last writer keeps at least
        :data:`WRITER_RETRANSMIT_DEPTH` samples, so that what a lossy link dropped is repaired
        before the writer's history overwrites it (with depth 1, a 200 Hz command lost 11 % of its
        samples on a 10 % lossy link; issue 14). Volatile: no late joiner ever gets that history, and
        every reader keeps its own depth, so latest-wins subscribers (depth 1) behave as before.
        Transient-local writers keep their depth: it is what late joiners get."""
        if (self.reliability == RELIABLE and self.durability == VOLATILE and self.history == KEEP_LAST
                and self.depth < WRITER_RETRANSMIT_DEPTH):
            return QoS(self.reliability, self.durability, self.history, WRITER_RETRANSMIT_DEPTH)
        return self


#: Samples a reliable volatile writer keeps for retransmission (see :meth:`QoS.for_writer`): at
#: 200 Hz 5 s, at 1 kHz 1 s, so that a reader stalled by a loaded machine (or a lossy link with
#: Cyclone DDS's 100 ms heartbeat-driven repair) is still repaired; a few hundred kB per writer.
WRITER_RETRANSMIT_DEPTH = 1000

QoS.PLAN = QoS(RELIABLE, TRANSIENT_LOCAL, KEEP_LAST, 1)
QoS.STREAM = QoS(RELIABLE, VOLATILE, KEEP_LAST, 10)
QoS.COMMAND = QoS(RELIABLE, VOLATILE, KEEP_LAST, 1)
QoS.SENSOR_DATA = QoS(BEST_EFFORT, VOLATILE, KEEP_LAST, 5)
QoS.CLOCK = QoS(RELIABLE, VOLATILE, KEEP_LAST, 1)
#: A control loop's reader of a periodic stream (joint states, effort commands): the newest sample
#: only, best effort, so a lost datagram costs one cycle. A reliable reader waits for the repair
#: instead and holds every later sample back meanwhile: ~100 ms (Cyclone DDS's heartbeat) of
#: missed cycles after one datagram lost (measured: bench_servo_loop in a lossy namespace,
#: doc/servo_nodes.md). Matches reliable and best-effort writers alike.
QoS.LATEST = QoS(BEST_EFFORT, VOLATILE, KEEP_LAST, 1)
QoS.CLOCK_SUB = QoS.LATEST
#: /tf as tf2_ros' TransformBroadcaster offers it (DynamicBroadcasterQoS: reliable, volatile, keep-last 100)
QoS.TF = QoS(RELIABLE, VOLATILE, KEEP_LAST, 100)


@dataclass(frozen=True)
class ReceivedInfo:
    """Timing of one received sample: ``receive_time_ns`` (wall clock, ns since epoch, taken
    when the sample was taken from the reader) and ``source_time_ns`` (the writer's stamp; 0
    if unknown)."""
    receive_time_ns: int
    source_time_ns: int = 0


@dataclass(frozen=True)
class TopicInfo:
    """One topic on the bus: ROS name and the ROS type names offered for it."""
    name: str
    types: Tuple[str, ...]


class Publisher(abc.ABC):
    topic: str
    msg_type: type
    qos: QoS

    @abc.abstractmethod
    def publish(self, msg: Any) -> None:
        """Send one message (an instance of ``msg_type``)."""

    @abc.abstractmethod
    def publish_serialized(self, data: bytes) -> None:
        """Send CDR bytes (with the encapsulation header) as they are, e.g. from a bag."""

    @abc.abstractmethod
    def get_subscription_count(self) -> int:
        """Number of matched subscriptions (QoS-compatible readers)."""


class Subscription(abc.ABC):
    topic: str
    msg_type: type
    qos: QoS

    @abc.abstractmethod
    def get_publisher_count(self) -> int:
        """Number of matched publishers."""


class Service(abc.ABC):
    """A service server: ``name`` (resolved) and ``srv_type`` (``'pkg/srv/Name'``)."""
    name: str
    srv_type: str


class Timer(abc.ABC):
    period_s: float

    @abc.abstractmethod
    def cancel(self) -> None:
        """Stop the timer; it never fires again."""

    @abc.abstractmethod
    def reset(self) -> None:
        """Restart the period from now, re-activating a cancelled timer (as rclpy's ``Timer.reset``):
        a watchdog re-armed by each arrival fires only once arrivals stop."""


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is at the time of the call (works under capture)."""

    @property  # type: ignore[override]
    def stream(self):  # noqa: D401
        return sys.stderr

    @stream.setter
    def stream(self, _value):
        pass


def _install_handler() -> None:
    root = logging.getLogger('vsa_cubebot_control.nodes_log')
    if not any(isinstance(h, _StderrHandler) for h in root.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter('[%(levelname)s] [%(created).3f] [%(node)s]: %(message)s'))
        root.addHandler(handler)
        root.setLevel(logging.DEBUG)
        root.propagate = False


class NodeLogger:
    """A small ROS-like logger: ``debug/info/warning/warn/error/fatal(msg, throttle_duration_sec=0)``.

    Lines go to stderr as ``[LEVEL] [time] [node]: message`` (the ros backend uses rclpy's logger).
    ``throttle_duration_sec`` drops repeats of the same call site within that many seconds;
    ``throttle_key`` (e.g. the topic) gives one call site a separate rate limit per key, so a
    second topic's first bad message is logged even while the first topic's are throttled.
    """

    def __init__(self, name: str, sink: Optional[Callable[[int, str], None]] = None) -> None:
        self.name = name
        self._logger = logging.getLogger('vsa_cubebot_control.nodes_log.' + name.strip('/').replace('/', '.'))
        self._logger.setLevel(logging.INFO)
        self._sink = sink
        self._last: Dict[Tuple[str, int, Optional[str]], float] = {}
        if sink is None:
            _install_handler()

    def _log(self, level: int, msg: str, throttle_duration_sec: float = 0.0, throttle_key: Optional[str] = None) -> bool:
        if throttle_duration_sec > 0:
            frame = sys._getframe(2)
            key = (frame.f_code.co_filename, frame.f_lineno, throttle_key)
            now = time.monotonic()
            if now - self._last.get(key, -1e18) < throttle_duration_sec:
                return False
            self._last[key] = now
        if self._sink is not None:
            self._sink(level, msg)
        else:
            self._logger.log(level, msg, extra={'node': self.name})
        return True

    def debug(self, msg: str, throttle_duration_sec: float = 0.0, throttle_key: Optional[str] = None) -> bool:
        return self._log(logging.DEBUG, msg, throttle_duration_sec, throttle_key)

    def info(self, msg: str, throttle_duration_sec: float = 0.0, throttle_key: Optional[str] = None) -> bool:
        return self._log(logging.INFO, msg, throttle_duration_sec, throttle_key)

    def warning(self, msg: str, throttle_duration_sec: float = 0.0, throttle_key: Optional[str] = None) -> bool:
        return self._log(logging.WARNING, msg, throttle_duration_sec, throttle_key)

    warn = warning

    def error(self, msg: str, throttle_duration_sec: float = 0.0, throttle_key: Optional[str] = None) -> bool:
        return self._log(logging.ERROR, msg, throttle_duration_sec, throttle_key)

    def fatal(self, msg: str, throttle_duration_sec: float = 0.0, throttle_key: Optional[str] = None) -> bool:
        return self._log(logging.CRITICAL, msg, throttle_duration_sec, throttle_key)

    def set_level(self, level: Union[int, str]) -> None:
        self._logger.setLevel(level if isinstance(level, int) else level.upper())


class Transport(abc.ABC):
    """One ROS node's handle on the middleware (the rclpy ``Node`` role).

    Names: ``topic`` arguments may be absolute, relative or ``~/private`` and are expanded with
    ROS 2 rules (:mod:`.names`) and remapped by ``-r from:=to``. Time: :meth:`now_ns` is the
    node clock: wall time, or the last ``/clock`` when parameter ``use_sim_time`` is true.
    """

    node_name: str
    namespace: str
    logger: NodeLogger
    backend: str  # 'dds' or 'ros'

    @property
    def fully_qualified_name(self) -> str:
        return ('' if self.namespace == '/' else self.namespace) + '/' + self.node_name

    # ---- names
    @abc.abstractmethod
    def resolve_topic_name(self, topic: str) -> str:
        """Expanded and remapped topic name, e.g. ``'~/cmd'`` -> ``'/ns/node/cmd'``."""

    # ---- pub / sub
    @abc.abstractmethod
    def create_publisher(self, msg_type: Type[M], topic: str, qos: QoS = QoS.STREAM) -> Publisher:
        """A publisher of ``msg_type`` (a class from :mod:`.messages`)."""

    @abc.abstractmethod
    def create_subscription(self, msg_type: Type[M], topic: str, callback: Callable[[M], None],
                            qos: QoS = QoS.STREAM, decode: Optional[Callable[[bytes], Any]] = None) -> Subscription:
        """``callback(msg)`` on the spin thread for every message received. ``decode``: a function of
        the sample's CDR bytes (with the encapsulation header) used in place of the generic
        deserialisation (e.g. ``fixed_cdr.decode_joint_state_arrays``); the callback gets what it
        returns, and a sample it raises for is dropped and counted as malformed."""

    @abc.abstractmethod
    def create_serialized_subscription(self, msg_type: Union[str, type], topic: str,
                                       callback: Callable[[bytes, ReceivedInfo], None],
                                       qos: QoS = QoS.STREAM) -> Subscription:
        """``callback(cdr_bytes, info)`` with the bytes as received (no deserialisation)."""

    @abc.abstractmethod
    def create_service(self, srv_type: str, name: str, handler: Callable[[Any], Any]) -> Service:
        """Serve ``name`` with ``handler(request) -> response`` (mirrors of
        :mod:`.services`, e.g. ``'rosbag2_interfaces/srv/Pause'``) on the spin thread; a handler
        that raises is logged and answered with a default response."""

    @abc.abstractmethod
    def destroy(self, entity: Union[Publisher, Subscription, Timer]) -> None:
        """Remove a publisher, subscription or timer."""

    @abc.abstractmethod
    def get_topic_names_and_types(self) -> List[TopicInfo]:
        """ROS topics currently announced on the bus (by any process), sorted by name."""

    def warn_malformed(self, count: int, topic: str, msg_type: type, exc: Exception) -> None:
        """Log a dropped sample that did not decode (``count`` so far on ``topic``), at most every 5 s per topic."""
        self.logger.warning(f'dropped {count} malformed sample(s) on {topic} (not a {msgs.ros_type_name(msg_type)}): '
                            f'{type(exc).__name__}: {exc}', throttle_duration_sec=5.0, throttle_key=topic)

    @property
    def malformed_samples(self) -> int:
        """Received samples that did not decode and were dropped, over all subscriptions (0 where the
        middleware drops them before us, as rclpy does)."""
        return 0

    @abc.abstractmethod
    def get_node_names_and_namespaces(self) -> List[Tuple[str, str]]:
        """``(name, namespace)`` of the ROS nodes on the bus, as ``ros2 node list`` sees them."""

    @abc.abstractmethod
    def get_publishers_qos(self, topic: str) -> List[QoS]:
        """The QoS offered by each publisher of ``topic`` currently on the bus (recorders pick a
        compatible subscription QoS from it, as ``ros2 bag record`` does)."""

    # ---- timers and time
    @abc.abstractmethod
    def create_timer(self, period_s: float, callback: Callable[[], None]) -> Timer:
        """``callback()`` every ``period_s`` seconds (node clock) on the spin thread."""

    @abc.abstractmethod
    def now_ns(self) -> int:
        """Node clock, ns since the epoch (or since sim start with use_sim_time)."""

    def now(self) -> float:
        """Node clock in seconds."""
        return self.now_ns() * 1e-9

    def now_msg(self) -> Any:
        """Node clock as a ``builtin_interfaces/Time``."""
        from .messages import Time  # deferred: messages imports cyclonedds, which the rclpy backend may not have
        ns = self.now_ns()
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    # ---- parameters
    @abc.abstractmethod
    def declare_parameter(self, name: str, default: Any, type_: Optional[str] = None,
                          description: str = '', read_only: bool = False,
                          range_: Optional[Tuple[float, float]] = None) -> Any:
        """Declare a typed parameter; returns its value (file / ``-p`` override or ``default``).
        ``range_`` (lo, hi): inclusive bounds of a 'double' / 'integer' parameter, shown by
        ``ros2 param describe`` and enforced on every change."""

    @abc.abstractmethod
    def get_parameter(self, name: str) -> Any:
        """Current value of a declared parameter."""

    @abc.abstractmethod
    def set_parameters(self, changes: Mapping[str, Any]) -> SetParametersResult:
        """Change parameters atomically; a rejected change keeps the old values and says why."""

    @abc.abstractmethod
    def add_on_set_parameters_callback(self, callback: OnSetCallback) -> None:
        """``callback({name: value})`` -> ``SetParametersResult`` | ``(ok, reason)`` | bool."""

    # ---- execution
    @abc.abstractmethod
    def spin(self) -> None:
        """Run callbacks until :meth:`shutdown` (or SIGINT / SIGTERM under run_node)."""

    @abc.abstractmethod
    def spin_once(self, timeout_s: float = 0.1) -> None:
        """Run the callbacks that are ready, waiting at most ``timeout_s`` for one."""

    @abc.abstractmethod
    def shutdown(self) -> None:
        """Stop spinning and release the middleware entities; idempotent, any thread."""

    @abc.abstractmethod
    def ok(self) -> bool:
        """False once shut down."""

    def wake(self) -> None:
        """Make a blocked :meth:`spin_once` return early (safe from signal handlers)."""

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Spin until ``predicate()`` is true or ``timeout_s`` passes; returns the predicate."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0 or not self.ok():
                return bool(predicate())
            self.spin_once(min(left, 0.05))
        return True

    # ---- helpers shared by the backends
    def _guarded(self, what: str, callback: Callable[..., Any]) -> Callable[..., Any]:
        """Wrap a user callback: exceptions are logged with their traceback, never propagated."""
        logger = self.logger

        def call(*args: Any) -> Any:
            try:
                return callback(*args)
            except Exception:  # noqa: BLE001 - the node must keep running
                logger.error(f'exception in {what}:\n{traceback.format_exc().rstrip()}')
                return None
        return call

