"""Recording topics of the active transport into an MCAP bag (``vsa-cubebot record``).

The recorder subscribes with serialized subscriptions (CDR bytes as received, nothing decoded)
and appends each message to a :class:`~.writer.McapBagWriter`: log time = receive time on the
node clock, publish time = the writer's source timestamp (receive time if unknown). The node
clock is the system clock, or, with ``use_sim_time`` (the argument, else the transport's
``use_sim_time`` parameter; as ``ros2 bag record --use-sim-time``), the last ``/clock`` received
by the recorder's own /clock subscription: the bag's log times are then sim time, and ``replay
--rate 1`` plays it at real pace. The recorder's timers (discovery, chunk flushing) stay on the
wall clock, so they run while sim time stands still. Messages received before the first
``/clock`` get log time 0 and are counted in :attr:`Recorder.before_clock`.

Which QoS: as ``ros2 bag record``, the subscription is reliable only if every discovered publisher
offers reliable, transient-local only if every one offers transient-local (so a latched plan is
received), with KEEP_ALL history so that bursts faster than the recorder takes them are queued
(reliable publishers then see back-pressure) instead of overwritten. The publishers' offered profiles are stored in ``offered_qos_profiles``. Offered QoS
comes from the transport's ``get_publishers_qos`` (discovery, both backends); when discovery
has none yet, from the caller's ``fallback_qos`` (the topic contract of the application, e.g.
:data:`vsa_cubebot_control.topics.CONTRACT_QOS`), else :data:`QoS.STREAM`.

Topics: the given list, or (no list) every topic announced on the bus, re-discovered every
``discovery_period_s``. Topics of an unknown type are reported once and skipped. With a list,
discovery stops once every listed topic is subscribed (as ``ros2 bag record`` does: "All requested
topics are subscribed. Stopping discovery..."): a look at the bus reads every endpoint's QoS and
cost the lockstep demo's recorder more CPU time than the recording itself.
"""

from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

from ..errors import InputError
from ..transport import QoS
from ..transport import messages as msgs
from .qos import BagQos, qos_from_any, replay_qos
from .writer import McapBagWriter

#: Topics a full recording leaves out (the DDS graph's own bookkeeping).
IGNORED_TOPICS = ('/rosout', '/parameter_events')
RECORD_DEPTH = 1000  # depth field of the KEEP_ALL subscription QoS (ignored by KEEP_ALL)


def discovered_qos(transport: Any, topic: str) -> List[BagQos]:
    """Offered QoS of the publishers of ``topic`` currently on the bus, through the public
    :meth:`~vsa_cubebot_control.transport.Transport.get_publishers_qos` (DDS discovery on the
    dds backend, ``get_publishers_info_by_topic`` on rclpy); [] when none is known yet."""
    return [qos_from_any(q) for q in transport.get_publishers_qos(topic)]


class Recorder:
    """Subscribe to topics on ``transport`` and write them into ``writer``.

    Args:
        transport: an active :class:`~vsa_cubebot_control.transport.Transport`.
        writer: the open bag writer.
        topics: fully qualified topic names, or None for every topic on the bus.
        discovery_period_s: how often new topics are looked for.
        log: ``log(text)`` for one-line notices (new topic, unknown type).
        fallback_qos: topic -> QoS offered by its publishers, for topics discovery has no
            publisher of yet (default: none; such topics get QoS.STREAM).
        taps: topic -> ``callback(cdr_bytes, info)``, called with every message of that topic
            after it is written (the demo feeds its in-process drawing_markers so).
    """

    def __init__(self, transport: Any, writer: McapBagWriter, topics: Optional[Sequence[str]] = None,
                 *, discovery_period_s: float = 0.5, log: Optional[Callable[[str], None]] = None,
                 fallback_qos: Optional[Mapping[str, QoS]] = None, use_sim_time: Optional[bool] = None,
                 taps: Optional[Mapping[str, Callable[[bytes, Any], None]]] = None):
        self.transport = transport
        self.taps: Dict[str, Callable[[bytes, Any], None]] = {transport.resolve_topic_name(k): v
                                                               for k, v in (taps or {}).items()}
        self.writer = writer
        self.log = log or (lambda text: None)
        self.fallback_qos: Mapping[str, QoS] = dict(fallback_qos or {})
        self.requested = None if topics is None else [transport.resolve_topic_name(t) for t in topics]
        self.counts: Dict[str, int] = {}
        self.use_sim_time = bool(transport.get_parameter('use_sim_time') if use_sim_time is None
                                 else use_sim_time)
        self.before_clock = 0  # messages recorded (log time 0) before the first /clock
        self.sim_now_ns = 0    # last /clock (ns), with use_sim_time
        self._clock_sub = (transport.create_subscription(msgs.Clock, '/clock', self._on_clock, QoS.CLOCK_SUB)
                           if self.use_sim_time else None)
        self._subscriptions: Dict[str, Any] = {}
        self._reported: set = set()
        self._discovery_timer = transport.create_timer(discovery_period_s, self.discover)
        self._timers = [self._discovery_timer, transport.create_timer(0.2, writer.flush_if_due)]
        self.discover()

    @property
    def discovering(self) -> bool:
        """False once every requested topic is subscribed (never without a list)."""
        return self.requested is None or any(t not in self._subscriptions for t in self.requested)

    def discover(self) -> None:
        """Subscribe to topics that appeared (or, for a requested list, whose type is now known)."""
        if not self.discovering:
            return
        on_bus = {info.name: info.types for info in self.transport.get_topic_names_and_types()}
        names = self.requested if self.requested is not None else sorted(on_bus)
        for topic in names:
            if topic in self._subscriptions or topic in IGNORED_TOPICS and self.requested is None:
                continue
            types = on_bus.get(topic, ())
            if not types:
                if self.requested is not None and ('wait', topic) not in self._reported:
                    self._reported.add(('wait', topic))
                    self.log(f'waiting for {topic} to be published')
                continue  # not announced yet: try again at the next discovery
            known = [t for t in types if t in set(msgs.all_types())]
            if not known:
                if topic not in self._reported:
                    self._reported.add(topic)
                    self.log(f'skipping {topic}: unknown type {", ".join(types)}')
                continue
            self._subscribe(topic, known[0])
        if not self.discovering:
            self._discovery_timer.cancel()
            self.log('all requested topics are subscribed: discovery stopped')

    def _subscribe(self, topic: str, ros_type: str) -> None:
        offered = discovered_qos(self.transport, topic)
        if not offered:
            offered = [qos_from_any(self.fallback_qos.get(topic, QoS.STREAM))]
        chosen = replay_qos(offered)
        sub_qos = QoS(chosen.reliability, chosen.durability, 'keep_all', RECORD_DEPTH)
        channel = self.writer.add_topic(topic, ros_type, msgs.schema_text(ros_type), qos=offered,
                                        type_hash=msgs.type_hash(ros_type))
        write = self.writer.write
        counts = self.counts
        counts[topic] = 0
        tap = self.taps.get(topic)

        if self.use_sim_time:
            def on_message(data: bytes, info: Any) -> None:
                log_ns = self.sim_now_ns
                if log_ns == 0:
                    self.before_clock += 1
                write(channel, data, log_ns, info.source_time_ns or info.receive_time_ns)
                counts[topic] += 1
                if tap is not None:
                    tap(data, info)
        else:
            def on_message(data: bytes, info: Any) -> None:
                write(channel, data, info.receive_time_ns, info.source_time_ns or info.receive_time_ns)
                counts[topic] += 1
                if tap is not None:
                    tap(data, info)

        self._subscriptions[topic] = self.transport.create_serialized_subscription(
            ros_type, topic, on_message, sub_qos)
        self.log(f'recording {topic} [{ros_type}] ({chosen.reliability}, {chosen.durability})')

    def _on_clock(self, msg: Any) -> None:
        self.sim_now_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        """Stop subscribing (the caller closes the writer)."""
        for timer in self._timers:
            timer.cancel()
        for sub in list(self._subscriptions.values()) + ([self._clock_sub] if self._clock_sub else []):
            try:
                self.transport.destroy(sub)
            except Exception:  # already gone with the transport
                pass
        self._subscriptions.clear()
        self._clock_sub = None


def check_topics(topics: Sequence[str]) -> List[str]:
    """Validate topic arguments (fully qualified or relative names)."""
    out = []
    for topic in topics:
        if not topic or ' ' in topic:
            raise InputError('topic', topic, 'a ROS topic name such as /joint_states')
        out.append(topic)
    return out
