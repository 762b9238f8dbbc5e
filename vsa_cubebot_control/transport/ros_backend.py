"""The ``ros`` backend: rclpy (ROS 2 Jazzy), converting our message mirrors by field reflection.

Uses only the documented rclpy API: ``rclpy.init``, ``rclpy.node.Node`` (with ``cli_args`` for
``--ros-args`` remaps, ``-p`` and ``--params-file``), ``create_publisher`` /
``create_subscription`` with ``rclpy.qos.QoSProfile`` (``raw=True`` for serialized delivery),
``create_timer``, ``declare_parameter`` / ``set_parameters_atomically`` /
``add_on_set_parameters_callback`` returning ``rcl_interfaces.msg.SetParametersResult``,
``get_logger``, ``get_clock``, ``get_topic_names_and_types`` and a ``SingleThreadedExecutor``.

Message conversion: the rclpy class of ``pkg/msg/Name`` is ``importlib.import_module('pkg.msg').Name``;
the field names are checked once against ``get_fields_and_field_types()``, then values are copied
field by field (nested messages recursively, ``byte`` as ``bytes`` of length 1 on the rclpy side,
numeric sequences as lists on ours). rclpy handles parameter services, so on this backend
``ros2 param set`` reaches our on-set callbacks and their reasons.
"""

import importlib
import threading
import time
from typing import Any, Callable, List, Mapping, Optional, Sequence, Tuple, Union

import rclpy
from rclpy.executors import (ConditionReachedException, ExternalShutdownException, ShutdownException,
                             SingleThreadedExecutor, TimeoutException)
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription as RclpySubscription

from ..errors import InputError
from . import messages as msgs
from .fixed_cdr import DECODERS, ENCODERS
from .interface import (BEST_EFFORT, KEEP_ALL, TRANSIENT_LOCAL, NodeLogger, Publisher, QoS, ReceivedInfo,
                        Service, Subscription, Timer, TopicInfo, Transport)
from .parameters import OnSetCallback, SetParametersResult, _as_result, check_range, type_of
from .ros_convert import from_ros, ros_class, to_ros  # noqa: F401 - re-exported
from .services import service_type

_init_lock = threading.Lock()
_users = 0
#: callbacks run by one spin_once at most (then it returns, so a flood cannot starve the caller)
MAX_CALLBACKS_PER_SPIN = 1000


def ros_qos(qos: QoS) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if qos.history == KEEP_ALL else HistoryPolicy.KEEP_LAST,
        depth=qos.depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if qos.reliability == BEST_EFFORT else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if qos.durability == TRANSIENT_LOCAL else DurabilityPolicy.VOLATILE)


def _rcl_sink(rcl_logger: Any) -> Callable[[int, str], None]:
    """A NodeLogger sink writing to the rclpy logger: one call site per severity, because rclpy
    raises "Logger severity cannot be changed between calls" when one source line logs at two."""
    def sink(level: int, text: str) -> None:
        if level >= 50:
            rcl_logger.fatal(text)
        elif level >= 40:
            rcl_logger.error(text)
        elif level >= 30:
            rcl_logger.warning(text)
        elif level >= 20:
            rcl_logger.info(text)
        else:
            rcl_logger.debug(text)
    return sink


class _RosPublisher(Publisher):
    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoS) -> None:
        self.msg_type, self.topic, self.qos = msg_type, topic, qos
        self.pub = node.create_publisher(ros_class(msgs.ros_type_name(msg_type)), topic, ros_qos(qos.for_writer()))
        # the servo loop's messages: fixed_cdr's bytes (what rclpy would serialise), no rclpy message
        self._encode = ENCODERS.get(msg_type)

    def publish(self, msg: Any) -> None:
        if type(msg) is not self.msg_type:
            raise InputError(f'message for {self.topic}', type(msg).__name__, self.msg_type.__name__)
        self.pub.publish(self._encode(msg) if self._encode is not None else to_ros(msg))

    def publish_serialized(self, data: bytes) -> None:
        self.pub.publish(bytes(data))

    def get_subscription_count(self) -> int:
        return self.pub.get_subscription_count()


class _RosSubscription(Subscription):
    def __init__(self, sub: Any, msg_type: type, topic: str, qos: QoS) -> None:
        self.sub, self.msg_type, self.topic, self.qos = sub, msg_type, topic, qos

    def get_publisher_count(self) -> int:
        return self.sub.get_publisher_count() if hasattr(self.sub, 'get_publisher_count') else -1


class _RosService(Service):
    def __init__(self, service: Any, name: str, srv_type: str) -> None:
        self.service, self.name, self.srv_type = service, name, srv_type


class _RosTimer(Timer):
    def __init__(self, timer: Any, period_s: float) -> None:
        self.timer, self.period_s = timer, period_s

    def cancel(self) -> None:
        self.timer.cancel()

    def reset(self) -> None:
        self.timer.reset()


class RosTransport(Transport):
    """A ROS node on rclpy (see module docstring)."""

    backend = 'ros'

    def __init__(self, node_name: str, namespace: str = '/', ros_args: Sequence[str] = (),
                 install_signal_handlers: bool = False, domain_id: Optional[int] = None) -> None:
        """``domain_id``: this node alone on that ROS domain (its own rclpy context); default: the
        process's shared context on ``$ROS_DOMAIN_ID``."""
        global _users
        from rclpy.signals import SignalHandlerOptions
        signals = SignalHandlerOptions.ALL if install_signal_handlers else SignalHandlerOptions.NO
        self._context = None
        if domain_id is not None:
            from rclpy.context import Context
            self._context = Context()
            rclpy.init(context=self._context, domain_id=int(domain_id), signal_handler_options=signals)
        else:
            with _init_lock:
                if not rclpy.ok():
                    rclpy.init(args=None, signal_handler_options=signals)
                _users += 1
        cli_args = ['--ros-args', *ros_args] if ros_args else None
        self.node = Node(node_name, namespace=namespace, cli_args=cli_args, context=self._context)
        self.node_name = self.node.get_name()
        self.namespace = self.node.get_namespace()
        self.logger = NodeLogger(self.node_name, sink=_rcl_sink(self.node.get_logger()))
        self.executor = SingleThreadedExecutor(context=self._context)
        self.executor.add_node(self.node)
        self._shutdown = threading.Event()
        self._woken = False
        self._malformed = 0       # samples a subscription's own ``decode`` raised for (dropped)

    # ---- names
    def resolve_topic_name(self, topic: str) -> str:
        return self.node.resolve_topic_name(topic)

    # ---- pub / sub
    def create_publisher(self, msg_type: type, topic: str, qos: QoS = QoS.STREAM) -> Publisher:
        return _RosPublisher(self.node, msg_type, topic, qos)

    def create_subscription(self, msg_type: type, topic: str, callback: Callable[[Any], None],
                            qos: QoS = QoS.STREAM, decode: Optional[Callable[[bytes], Any]] = None) -> Subscription:
        decode = decode or DECODERS.get(msg_type)   # the servo loop's messages: fixed_cdr, as on dds
        if decode is None:
            guarded = self._guarded(f'subscription callback of {topic}', lambda m: callback(from_ros(m, msg_type)))
        else:                       # serialized delivery, our decoder: no rclpy message, no conversion
            def decoded(data: bytes) -> None:
                try:
                    value = decode(bytes(data))
                except Exception as exc:  # noqa: BLE001 - a foreign writer's bad sample must not stop the node
                    self._malformed += 1
                    self.warn_malformed(self._malformed, topic, msg_type, exc)
                    return
                callback(value)
            guarded = self._guarded(f'subscription callback of {topic}', decoded)
        sub = self.node.create_subscription(ros_class(msgs.ros_type_name(msg_type)), topic, guarded, ros_qos(qos),
                                            raw=decode is not None)
        return _RosSubscription(sub, msg_type, topic, qos)

    @property
    def malformed_samples(self) -> int:
        return self._malformed

    def create_serialized_subscription(self, msg_type: Union[str, type], topic: str,
                                       callback: Callable[[bytes, ReceivedInfo], None],
                                       qos: QoS = QoS.STREAM) -> Subscription:
        cls = msgs.info(msg_type).cls
        guarded = self._guarded(f'serialized subscription callback of {topic}',
                                lambda data: callback(bytes(data), ReceivedInfo(time.time_ns(), 0)))
        sub = self.node.create_subscription(ros_class(msgs.ros_type_name(cls)), topic, guarded, ros_qos(qos),
                                            raw=True)
        return _RosSubscription(sub, cls, topic, qos)

    def create_service(self, srv_type: str, name: str, handler: Callable[[Any], Any]) -> Service:
        st = service_type(srv_type)
        pkg, _, srv_name = srv_type.split('/')
        ros_srv = getattr(importlib.import_module(f'{pkg}.srv'), srv_name)

        def callback(request: Any, response: Any) -> Any:
            try:
                ours = handler(from_ros(request, st.request))
            except Exception as exc:  # noqa: BLE001 - the client still gets an answer
                self.logger.error(f'exception in service {name}: {exc!r}')
                return response
            for f in msgs.info(st.response).fields:
                value = getattr(ours, f.name)
                if '/' in f.base:   # nested messages, alone or in a sequence (State[] available_states)
                    value = [to_ros(v) for v in value] if f.array else to_ros(value)
                setattr(response, f.name, value)
            return response
        service = self.node.create_service(ros_srv, name, callback)
        return _RosService(service, service.srv_name if hasattr(service, 'srv_name') else name, srv_type)

    def destroy(self, entity: Any) -> None:
        if isinstance(entity, _RosService):
            self.node.destroy_service(entity.service)
        elif isinstance(entity, _RosTimer):
            self.node.destroy_timer(entity.timer)
        elif isinstance(entity, _RosSubscription):
            self.node.destroy_subscription(entity.sub)
        elif isinstance(entity, _RosPublisher):
            self.node.destroy_publisher(entity.pub)
        else:
            raise InputError('entity', type(entity).__name__, 'a publisher, subscription or timer of this transport')

    def get_topic_names_and_types(self) -> List[TopicInfo]:
        return [TopicInfo(name, tuple(types)) for name, types in sorted(self.node.get_topic_names_and_types())]

    def get_node_names_and_namespaces(self) -> List[Tuple[str, str]]:
        return sorted(self.node.get_node_names_and_namespaces())

    def get_publishers_qos(self, topic: str) -> List[QoS]:
        out = []
        for info in self.node.get_publishers_info_by_topic(self.resolve_topic_name(topic)):
            prof = info.qos_profile
            out.append(QoS(BEST_EFFORT if prof.reliability == ReliabilityPolicy.BEST_EFFORT else 'reliable',
                           TRANSIENT_LOCAL if prof.durability == DurabilityPolicy.TRANSIENT_LOCAL else 'volatile',
                           KEEP_ALL if prof.history == HistoryPolicy.KEEP_ALL else 'keep_last',
                           max(1, int(prof.depth or 1))))
        return out

    # ---- timers and time
    def create_timer(self, period_s: float, callback: Callable[[], None]) -> Timer:
        if not (period_s > 0):
            raise InputError('timer period', period_s, '> 0 s')
        return _RosTimer(self.node.create_timer(period_s, self._guarded('timer callback', callback)), period_s)

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    # ---- parameters
    def declare_parameter(self, name: str, default: Any, type_: Optional[str] = None,
                          description: str = '', read_only: bool = False,
                          range_: Optional[Tuple[float, float]] = None) -> Any:
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
        if self.node.has_parameter(name) and name == 'use_sim_time':
            return self.node.get_parameter(name).value
        # rclpy infers the type from the default; an empty list has none, so let it be dynamic
        dynamic = isinstance(default, (list, tuple)) and not default
        descriptor = ParameterDescriptor(description=description, read_only=read_only, dynamic_typing=dynamic)
        if range_ is not None:  # rclpy enforces it on declare and on every set
            kind = type_ or type_of(default)
            bounds = check_range(name, kind, range_)
            if kind == 'integer':
                descriptor.integer_range = [IntegerRange(from_value=int(bounds[0]), to_value=int(bounds[1]), step=0)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(from_value=bounds[0], to_value=bounds[1],
                                                                      step=0.0)]
        param = self.node.declare_parameter(name, list(default) if isinstance(default, tuple) else default,
                                            descriptor)
        return param.value

    def get_parameter(self, name: str) -> Any:
        if not self.node.has_parameter(name):
            raise InputError('parameter name', name, 'a declared parameter')
        return self.node.get_parameter(name).value

    def set_parameters(self, changes: Mapping[str, Any]) -> SetParametersResult:
        params = []
        for name, value in changes.items():
            if self.node.has_parameter(name) and isinstance(self.node.get_parameter(name).value, float) \
                    and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            params.append(Parameter(name, value=value))
        try:
            result = self.node.set_parameters_atomically(params)
        except Exception as exc:  # undeclared / wrong type raise in rclpy
            return SetParametersResult(False, str(exc))
        return SetParametersResult(bool(result.successful), str(result.reason))

    def add_on_set_parameters_callback(self, callback: OnSetCallback) -> None:
        """Callbacks run in registration order, as on the dds backend (rclpy itself calls the newest
        first): a table's range guard (declare_table) sees a change before the node's own callback."""
        from rcl_interfaces.msg import SetParametersResult as RclResult
        callbacks = self.__dict__.setdefault('_on_set_callbacks', [])
        callbacks.append(callback)
        if len(callbacks) > 1:
            return

        def adapter(params: List[Parameter]) -> Any:
            changes = {p.name: p.value for p in params}
            for cb in list(callbacks):
                try:
                    ours = _as_result(cb(dict(changes)))
                except Exception as exc:  # noqa: BLE001 - a raising validator rejects the change
                    self.logger.error(f'exception in on-set-parameters callback: {exc!r}')
                    ours = SetParametersResult(False, f'validator raised {exc!r}')
                if not ours.successful:
                    return RclResult(successful=False, reason=ours.reason)
            return RclResult(successful=True, reason='')
        self.node.add_on_set_parameters_callback(adapter)

    # ---- execution
    @property
    def use_sim_time(self) -> bool:
        """True when the node clock follows ``/clock`` (rclpy's own ``use_sim_time`` parameter)."""
        return bool(self.node.get_parameter('use_sim_time').value)

    def wake(self) -> None:
        self._woken = True         # a running spin_once returns after its current callback
        self.executor.wake()

    def spin_once(self, timeout_s: float = 0.1) -> None:
        """Wait up to ``timeout_s`` for work, then run every callback that was ready (as the dds
        backend does; rclpy's own ``spin_once`` runs one).

        rclpy's executor builds a wait set of every entity of the node (parameter services, QoS
        event handlers, ...) per wait and takes one message per ready subscription, which cost
        ~0.3-1 ms per message here. So this makes one executor wait per call: the ready entities
        of that wait are run through the executor's generator (``condition`` ends it without a
        second wait once something ran), and a ready subscription is drained (:meth:`_drain`),
        so a burst of queued messages costs one wait (bench/bench_transport.py measures it)."""
        self._woken = False
        ran = [False]

        def done() -> bool:        # a new closure per call: the executor starts a new wait for it
            return ran[0]
        for _ in range(MAX_CALLBACKS_PER_SPIN):
            if self._shutdown.is_set() or self._woken:
                return
            try:
                handler, entity, _node = self.executor.wait_for_ready_callbacks(timeout_sec=timeout_s,
                                                                                condition=done)
            except (TimeoutException, ShutdownException, ExternalShutdownException, ConditionReachedException):
                return             # nothing (more) was ready
            ran[0] = True
            handler()
            exc = handler.exception()
            if exc is not None:  # our callbacks are guarded; a raising rclpy-internal one is logged
                self.logger.error(f'exception in an rclpy callback: {exc!r}')
            if isinstance(entity, RclpySubscription):
                self._drain(entity)

    def _drain(self, sub: RclpySubscription) -> None:
        """Run ``sub``'s callback on each message still queued for it (what the executor's handler
        does for one: ``take_message``, then the callback), up to MAX_CALLBACKS_PER_SPIN."""
        message_only = sub._callback_type is RclpySubscription.CallbackType.MessageOnly
        for _ in range(MAX_CALLBACKS_PER_SPIN):
            if self._shutdown.is_set() or self._woken:
                return
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
            except InvalidHandle:  # destroyed by a callback
                return
            if taken is None:
                return
            try:
                sub.callback(*((taken[0],) if message_only else taken))
            except Exception as exc:  # noqa: BLE001 - as the executor: log, keep spinning
                self.logger.error(f'exception in an rclpy callback: {exc!r}')

    def spin(self) -> None:
        while self.ok():
            self.spin_once(0.1)

    def ok(self) -> bool:
        return not self._shutdown.is_set() and rclpy.ok(context=self._context)

    def shutdown(self) -> None:
        global _users
        if self._shutdown.is_set():
            return
        self._shutdown.set()
        try:
            self.executor.remove_node(self.node)
            self.node.destroy_node()
        finally:
            if self._context is not None:
                self._context.try_shutdown()
            else:
                with _init_lock:
                    _users -= 1
                    if _users <= 0:
                        rclpy.try_shutdown()
