"""The ``dds`` backend: Cyclone DDS (PyPI ``cyclonedds``) following the rmw_cyclonedds conventions.

What a ROS 2 Jazzy machine running ``rmw_cyclonedds_cpp`` on the same ``ROS_DOMAIN_ID`` sees:

- topics ``rt/<fully qualified name>`` with types ``<pkg>::msg::dds_::<Name>_``, keyless,
  XCDR1 data (``DataRepresentation`` XCDR1 only), QoS mapped as rmw does (reliable with
  infinite blocking, transient-local with a matching durability service, keep-last depth /
  keep-all), USER_DATA ``typehash=RIHS01_<hex>;`` on every reader and writer;
- one DomainParticipant per process and domain with USER_DATA ``enclave=/;``;
- announcements on ``ros_discovery_info`` (reliable, transient-local, keep-last 1,
  ``rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_``) listing every node of the process
  with the 16-byte GIDs (DDS GUIDs) of its readers and writers, so ``ros2 node list`` and
  ``ros2 node info`` list our nodes.

- the six rcl parameter services of every node over ``rq/`` / ``rr/`` topics with the rmw request
  header (:mod:`.param_services`), so ``ros2 param`` can reach a dds node; both endpoints of a
  service carry rmw's USER_DATA ``serviceid=<id>;typehash=<request / response type hash>;`` and a
  reply waits (at most 100 ms, queued, not blocking the node) until the client's reply reader
  -- found by its ``clientid`` -- has matched, as ``rmw_send_response`` does.

- user services of the types in :mod:`.services` (:meth:`DdsTransport.create_service`), carried
  the same way.

Not implemented (honest limits): actions, service clients, ``/parameter_events``, ``/rosout``,
content filters, deadline / lifespan / liveliness QoS.

Configuration: when ``CYCLONEDDS_URI`` is unset the shipped ``config/cyclonedds_loopback.xml``
is used (loopback only, unicast discovery); ``ROS_DOMAIN_ID`` (default 0) selects the domain.

Private cyclonedds internals (unavoidable, and only here): raw CDR in and out. The public
``DataWriter.write`` / ``DataReader.take`` of cyclonedds-python always go through the IDL
class (serialise / deserialise), so serialized subscriptions (the recorder, the bag replay),
pre-serialised publishes and the zero-copy-of-Python take loop use ``cyclonedds._clayer``'s
``ddspy_write(ref, bytes)`` and ``ddspy_take(ref, mask, n)`` with the entity handle
``Entity._ref``. Checked with cyclonedds 11.0.1 (the version requirements.txt pins); a
cyclonedds without them fails at import with a message naming this module.

Execution: every transport owns a WaitSet with one ReadCondition per reader and a guard
condition; :meth:`DdsTransport.spin_once` blocks in ``dds_waitset_wait`` until data arrives, a
timer is due or someone wakes it, takes the samples (raw CDR via ``ddspy_take``) of the readers
whose condition triggered (the C call fills in their attach keys; cyclonedds-python's
``WaitSet.wait`` passes no array, so its ``_waitset_wait`` binding is called with one), and runs
the callbacks on the calling thread, one at a time, topic readers before service readers.
"""

import ctypes
import os
import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple, Union

from cyclonedds.core import (GuardCondition, InstanceState, Policy, Qos, ReadCondition, SampleState,
                             ViewState, WaitSet)
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import dds_c_t
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
try:  # private: see the module docstring
    from cyclonedds._clayer import ddspy_take, ddspy_write
except ImportError as exc:  # pragma: no cover - a cyclonedds other than the pinned one
    raise ImportError(f'vsa_cubebot_control.transport.dds_backend needs cyclonedds._clayer.ddspy_take/ddspy_write '
                      f'(private API, checked with cyclonedds 11.0.1; see requirements.txt): {exc}') from exc

from ..config_files import share_file
from ..errors import ConfigError, InputError
from . import messages as msgs
from .fixed_cdr import DECODERS, ENCODERS
from .interface import (BEST_EFFORT, KEEP_ALL, RELIABLE, TRANSIENT_LOCAL, NodeLogger, Publisher, QoS,
                        ReceivedInfo, Service, Subscription, Timer, TopicInfo, Transport)
from .names import dds_topic_name, expand_topic_name, fully_qualified_node_name, remap, ros_topic_name
from .param_services import ParameterServices
from .parameters import OnSetCallback, ParameterStore, SetParametersResult
from .services import service_type

_ANY = SampleState.Any | ViewState.Any | InstanceState.Any
_INFINITY = 0x7FFFFFFFFFFFFFFF
_TAKE_BATCH = 64
DISCOVERY_TOPIC = 'ros_discovery_info'
LOOPBACK_CONFIG = 'config/cyclonedds_loopback.xml'
#: rmw_qos_profile_services_default
SERVICE_QOS = QoS(RELIABLE, 'volatile', 'keep_last', 10)


def ensure_cyclonedds_config() -> str:
    """Point ``CYCLONEDDS_URI`` at the shipped loopback config unless the user set it; returns it."""
    uri = os.environ.get('CYCLONEDDS_URI')
    if uri is None:
        uri = 'file://' + str(share_file(LOOPBACK_CONFIG))
        os.environ['CYCLONEDDS_URI'] = uri
    return uri


def domain_id_from_env() -> int:
    """``ROS_DOMAIN_ID`` as an int (default 0); ConfigError if malformed or outside 0..232."""
    raw = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if not raw:
        return 0
    try:
        value = int(raw)
    except ValueError:
        raise ConfigError('ROS_DOMAIN_ID', f'{raw!r} is not an integer in 0..232') from None
    if not 0 <= value <= 232:
        raise ConfigError('ROS_DOMAIN_ID', f'{value} outside 0..232')
    return value


def other_participants(domain_id: int, wait_s: float = 0.5) -> int:
    """How many DDS participants besides a probe of ours show up on ``domain_id`` within ``wait_s``
    (through the active Cyclone configuration); the probe is deleted again."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant
    ensure_cyclonedds_config()
    dp = DomainParticipant(domain_id)
    try:
        reader = BuiltinDataReader(dp, BuiltinTopicDcpsParticipant)
        deadline = time.monotonic() + wait_s
        seen = set()
        while True:
            seen |= {s.key.bytes for s in reader.read(N=1000) if _alive(s)}
            if len(seen - {dp.guid.bytes}) or time.monotonic() > deadline:
                return len(seen - {dp.guid.bytes})
            time.sleep(0.05)
    finally:
        _delete(dp)


def dds_qos(qos: QoS, type_hash: Optional[str] = None, user_data: str = '') -> Qos:
    """rmw_cyclonedds' mapping of a ROS QoS profile; USER_DATA is ``user_data`` followed by
    ``typehash=<hash>;`` (rmw puts e.g. ``serviceid=...;`` first on service endpoints)."""
    policies: List[Any] = []
    if qos.reliability == RELIABLE:
        policies.append(Policy.Reliability.Reliable(max_blocking_time=_INFINITY))
    else:
        policies.append(Policy.Reliability.BestEffort)
    history = Policy.History.KeepAll if qos.history == KEEP_ALL else Policy.History.KeepLast(qos.depth)
    policies.append(history)
    if qos.durability == TRANSIENT_LOCAL:
        policies.append(Policy.Durability.TransientLocal)
        policies.append(Policy.DurabilityService(cleanup_delay=0, history=history, max_samples=-1,
                                                 max_instances=-1, max_samples_per_instance=-1))
    else:
        policies.append(Policy.Durability.Volatile)
    policies.append(Policy.DataRepresentation(use_cdrv0_representation=True))
    policies.append(Policy.WriterDataLifecycle(autodispose=False))
    data = user_data + (f'typehash={type_hash};' if type_hash else '')
    if data:
        policies.append(Policy.Userdata(data=data.encode()))
    return Qos(*policies)


def service_user_data(role: str, service_id: bytes) -> str:
    """rmw_cyclonedds' USER_DATA key of a service (``role='service'``) or client endpoint pair:
    ``serviceid= 1.10.2.f5...;`` -- the 16-byte id as hex octets without leading zeros joined by
    ``.``, the first one right-aligned in two characters (rmw's ``std::setw(2)``)."""
    if role not in ('service', 'client') or len(service_id) != 16:
        raise InputError('service endpoint id', (role, service_id.hex()), "role 'service' or 'client', 16 bytes")
    octets = [f'{b:x}' for b in service_id]
    return f'{"serviceid" if role == "service" else "clientid"}={octets[0]:>2}.{".".join(octets[1:])};'


def user_data_value(qos: Any, key: str) -> Optional[str]:
    """The value of ``key=value;`` in an endpoint's USER_DATA (``None`` if absent), as rmw parses it."""
    try:
        raw = bytes(qos[Policy.Userdata].data)
    except (KeyError, TypeError, AttributeError):
        return None
    for item in raw.decode('utf-8', 'replace').split(';'):
        name, sep, value = item.partition('=')
        if sep and name == key:
            return value
    return None


def qos_from_dds(qos: Qos) -> QoS:
    """The ROS view (reliability, durability, history, depth) of a discovered endpoint's QoS."""
    def policy(cls: Any) -> Any:
        try:
            return qos[cls]
        except (KeyError, TypeError):
            return None
    rel = policy(Policy.Reliability)
    dur = policy(Policy.Durability)
    hist = policy(Policy.History)
    reliability = BEST_EFFORT if rel is None or rel == Policy.Reliability.BestEffort else RELIABLE
    durability = TRANSIENT_LOCAL if dur is not None and dur != Policy.Durability.Volatile else 'volatile'
    if hist is not None and hist == Policy.History.KeepAll:
        return QoS(reliability, durability, KEEP_ALL, 1)
    depth = getattr(hist, 'depth', 1) or 1
    return QoS(reliability, durability, 'keep_last', max(1, int(depth)))


def ros_type_from_dds(dds_type: str) -> str:
    """``'sensor_msgs::msg::dds_::JointState_'`` -> ``'sensor_msgs/msg/JointState'``."""
    parts = dds_type.split('::')
    if len(parts) == 4 and parts[2] == 'dds_' and parts[3].endswith('_'):
        return f'{parts[0]}/{parts[1]}/{parts[3][:-1]}'
    return dds_type


class _Participant:
    """The process-wide DomainParticipant of one domain, shared by all dds transports."""

    _instances: Dict[int, '_Participant'] = {}
    _lock = threading.Lock()

    @classmethod
    def get(cls, domain_id: int) -> '_Participant':
        with cls._lock:
            inst = cls._instances.get(domain_id)
            if inst is None:
                inst = cls._instances[domain_id] = cls(domain_id)
            return inst

    def __init__(self, domain_id: int) -> None:
        uri = ensure_cyclonedds_config()
        self.domain_id = domain_id
        try:
            self.dp = DomainParticipant(domain_id, qos=Qos(Policy.Userdata(data=b'enclave=/;')))
        except Exception as exc:  # cyclonedds raises DDSException for bad configurations
            raise ConfigError('CYCLONEDDS_URI', f'{uri or "(Cyclone defaults)"}: cannot create the DDS '
                              f'participant on domain {domain_id} ({exc})') from None
        self.gid = self.dp.guid.bytes
        self._topics: Dict[Tuple[str, type], Topic] = {}
        self._nodes: Dict[int, Tuple[str, str, List[bytes], List[bytes]]] = {}
        self._lock = threading.RLock()
        info_qos = dds_qos(QoS.PLAN, msgs.type_hash(msgs.ParticipantEntitiesInfo))
        self._info_writer = DataWriter(self.dp, self.topic(DISCOVERY_TOPIC, msgs.ParticipantEntitiesInfo),
                                       qos=info_qos)
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant, BuiltinTopicDcpsPublication
        self._pubs = _AliveSamples(BuiltinDataReader(self.dp, BuiltinTopicDcpsPublication))
        self._parts = _AliveSamples(BuiltinDataReader(self.dp, BuiltinTopicDcpsParticipant))
        # ros_discovery_info is keyless: keep a deep reader history and fold it into a graph cache
        self._info_reader = DataReader(self.dp, self.topic(DISCOVERY_TOPIC, msgs.ParticipantEntitiesInfo),
                                       qos=dds_qos(QoS(RELIABLE, TRANSIENT_LOCAL, 'keep_last', 100),
                                                   msgs.type_hash(msgs.ParticipantEntitiesInfo)))
        self._service_ids = 0
        self._graph: Dict[bytes, List[Tuple[str, str]]] = {}
        self.announce()

    def next_service_id(self) -> bytes:
        """A process-unique 16-byte client/service id: the participant GUID prefix (12 bytes) and a
        big-endian counter, as rmw_cyclonedds' ``get_unique_csid``."""
        with self._lock:
            self._service_ids += 1
            return self.gid[:12] + self._service_ids.to_bytes(4, 'big')

    def topic(self, dds_name: str, cls: type) -> Topic:
        with self._lock:
            key = (dds_name, cls)
            found = self._topics.get(key)
            if found is None:
                found = self._topics[key] = Topic(self.dp, dds_name, cls)
            return found

    def register_node(self, key: int, namespace: str, name: str) -> None:
        with self._lock:
            self._nodes[key] = (namespace, name, [], [])
        self.announce()

    def unregister_node(self, key: int) -> None:
        with self._lock:
            self._nodes.pop(key, None)
        self.announce()

    def add_endpoint(self, key: int, gid: bytes, is_reader: bool, announce: bool = True) -> None:
        with self._lock:
            self._nodes[key][2 if is_reader else 3].append(gid)
        if announce:
            self.announce()

    def remove_endpoint(self, key: int, gid: bytes) -> None:
        with self._lock:
            node = self._nodes.get(key)
            if node is not None:
                for seq in (node[2], node[3]):
                    if gid in seq:
                        seq.remove(gid)
        self.announce()

    def announce(self) -> None:
        with self._lock:
            nodes = [msgs.NodeEntitiesInfo(node_namespace=ns, node_name=name,
                                           reader_gid_seq=[msgs.Gid(data=g) for g in readers],
                                           writer_gid_seq=[msgs.Gid(data=g) for g in writers])
                     for ns, name, readers, writers in self._nodes.values()]
            self._info_writer.write(msgs.ParticipantEntitiesInfo(gid=msgs.Gid(data=self.gid),
                                                                 node_entities_info_seq=nodes))

    def publications(self) -> List[Any]:
        """Alive DCPSPublication samples (all writers known to this participant, ours included).
        A writer that goes away shows as an unread sample of its instance that is not alive."""
        with self._lock:
            return self._pubs.read()

    def processes(self) -> Dict[bytes, Tuple[str, Optional[int]]]:
        """Participant GUID -> (host name, process id) of every alive participant, from the
        ``__Hostname`` / ``__Pid`` properties Cyclone DDS announces ('' / None where absent)."""
        from cyclonedds.core import Policy as _Policy
        out: Dict[bytes, Tuple[str, Optional[int]]] = {}
        with self._lock:
            samples = self._parts.read()
        for sample in samples:
            props = {p.key: p.value for p in (sample.qos or []) if isinstance(p, _Policy.Property)}
            pid = props.get('__Pid', '')
            out[sample.key.bytes] = (props.get('__Hostname', ''), int(pid) if pid.isdigit() else None)
        return out

    def node_names(self) -> List[Tuple[str, str]]:
        """``(name, namespace)`` of every ROS node announced on ``ros_discovery_info`` by a live
        participant (other processes, ROS 2 nodes on rmw_cyclonedds, and ours), sorted."""
        with self._lock:
            for sample in self._info_reader.take(N=1000):
                self._graph[bytes(sample.gid.data)] = [(n.node_name, n.node_namespace)
                                                       for n in sample.node_entities_info_seq]
            alive = {p.key.bytes for p in self._parts.read()} | {self.gid}
            return sorted(node for gid, nodes in self._graph.items() if gid in alive for node in nodes)


class _AliveSamples:
    """The alive instances of a builtin-topic reader (DCPSPublication, DCPSParticipant), kept from
    its unread samples only: a new or changed entity is an unread sample, one that is gone an unread
    sample of an instance that is no longer alive. Reading every sample at each look converted
    every entity's QoS in Python (~0.1 s per look at the demo's ~150 writers). Call under a lock."""

    def __init__(self, reader: Any) -> None:
        self.reader = reader
        self.unread = ReadCondition(reader, ViewState.Any | SampleState.NotRead | InstanceState.Any)
        self.alive: Dict[int, Any] = {}   # instance handle -> newest sample

    def read(self) -> List[Any]:
        for sample in self.reader.read(N=100000, condition=self.unread):
            handle = sample.sample_info.instance_handle
            if not _alive(sample):
                self.alive.pop(handle, None)
            elif sample.sample_info.valid_data:
                self.alive[handle] = sample
        return list(self.alive.values())


def _alive(sample: Any) -> bool:
    info = getattr(sample, 'sample_info', None)
    return info is None or info.instance_state == InstanceState.Alive


def _attach_key(waitset: Any, entity: Any) -> int:
    """The attach argument cyclonedds-python gave ``entity`` on ``waitset`` (the address of a
    per-entity int): what ``dds_waitset_wait`` returns for it when it triggers."""
    for attached, value in waitset.attached:
        if attached is entity:
            return ctypes.addressof(value)
    raise InputError('waitset entity', repr(entity), 'an entity attached to this waitset')


def _rank(item: Tuple[int, Any]) -> int:
    return item[0]


def _delete(entity: Any) -> None:
    """Delete a cyclonedds entity now (instead of whenever Python collects it)."""
    if entity is not None:
        try:
            entity.__del__()
        except Exception:  # noqa: BLE001 - already gone
            pass


class _DdsPublisher(Publisher):
    def __init__(self, owner: 'DdsTransport', msg_type: type, topic: str, qos: QoS,
                 dds_name: Optional[str] = None, user_data: str = '') -> None:
        self.owner, self.msg_type, self.topic, self.qos = owner, msg_type, topic, qos
        part = owner._participant
        typehash = getattr(msg_type, '__type_hash__', None) if dds_name else msgs.type_hash(msg_type)
        self.writer = DataWriter(part.dp, part.topic(dds_name or dds_topic_name(topic), msg_type),
                                 qos=dds_qos(qos.for_writer(), typehash, user_data))
        self.gid = self.writer.guid.bytes
        self._ref = self.writer._ref
        # the servo loop's messages have a fixed-layout codec (same bytes, a fraction of the time)
        self._encode = ENCODERS.get(msg_type, msg_type.serialize)
        self._matched = dds_c_t.publication_matched_status()     # get_subscription_count's status buffer

    def publish(self, msg: Any) -> None:
        if type(msg) is not self.msg_type:
            raise InputError(f'message for {self.topic}', type(msg).__name__, self.msg_type.__name__)
        try:
            data = self._encode(msg)
        except Exception:
            data = msgs.serialize(msg)  # numpy arrays etc.: normalise and retry
        self.publish_serialized(data)

    def publish_serialized(self, data: bytes) -> None:
        if self.writer is None:
            raise InputError(f'publisher of {self.topic}', 'destroyed', 'a live publisher (transport shut down?)')
        if len(data) & 3:
            data = bytes(data) + b'\0' * (4 - (len(data) & 3))
        ret = ddspy_write(self._ref, bytes(data))
        if ret < 0:
            raise InputError(f'write on {self.topic}', ret, 'DDS return code 0')

    def get_subscription_count(self) -> int:
        # (the writer's publication-matched status: one C call, no list of handles; cheap enough to ask
        # every few cycles whether a feedback topic has a reader at all)
        if self.writer is None:
            return 0
        if self.writer._get_publication_matched_status(self._ref, ctypes.byref(self._matched)) != 0:
            return len(self.writer.get_matched_subscriptions())
        return int(self._matched.current_count)


class _DdsSubscription(Subscription):
    def __init__(self, owner: 'DdsTransport', msg_type: type, topic: str, qos: QoS,
                 callback: Callable[..., None], raw: bool, dds_name: Optional[str] = None,
                 user_data: str = '', with_writer: bool = False,
                 decode: Optional[Callable[[bytes], Any]] = None) -> None:
        self.owner, self.msg_type, self.topic, self.qos = owner, msg_type, topic, qos
        self.raw = raw
        self.with_writer = with_writer  # callback(msg, publication handle of the sample's writer)
        self.callback = callback
        part = owner._participant
        typehash = getattr(msg_type, '__type_hash__', None) if dds_name else msgs.type_hash(msg_type)
        self.reader = DataReader(part.dp, part.topic(dds_name or dds_topic_name(topic), msg_type),
                                 qos=dds_qos(qos, typehash, user_data))
        self.condition = ReadCondition(self.reader, _ANY)
        self.gid = self.reader.guid.bytes
        self._ref = self.reader._ref
        self._deserialize = decode or DECODERS.get(msg_type, msg_type.deserialize)
        self.malformed = 0  # samples that did not decode (logged, rate-limited, and dropped)
        self.serves_requests = False   # a service's request reader (set by DdsTransport._add_subscription)
        self.attach_key = 0            # its condition's key on the owner's waitset (set there)

    def get_publisher_count(self) -> int:
        return len(self.reader.get_matched_publications()) if self.reader is not None else 0

    def dispatch(self) -> int:
        """Take what is available and run the callback per valid sample; returns the count."""
        count = 0
        while self.reader is not None:
            batch = ddspy_take(self._ref, _ANY, _TAKE_BATCH)
            if isinstance(batch, int) or not batch:
                return count
            now = time.time_ns()
            for data, info in batch:
                if not info.valid_data:
                    continue
                if self.reader is None:  # destroyed by a callback of this batch
                    return count
                count += 1
                if self.raw:
                    self.callback(data, ReceivedInfo(now, int(info.source_timestamp)))
                    continue
                try:
                    msg = self._deserialize(data)
                except Exception as exc:  # noqa: BLE001 - a foreign writer's bad sample must not stop the node
                    self.malformed += 1
                    self.owner.warn_malformed(self.malformed, self.topic, self.msg_type, exc)
                    continue
                if self.with_writer:
                    self.callback(msg, int(info.publication_handle))
                else:
                    self.callback(msg)
            if len(batch) < _TAKE_BATCH:
                return count
        return count


class _DdsService(Service):
    def __init__(self, name: str, srv_type: str, reader: _DdsSubscription, writer: _DdsPublisher) -> None:
        self.name, self.srv_type, self.reader, self.writer = name, srv_type, reader, writer


class _DdsTimer(Timer):
    def __init__(self, owner: 'DdsTransport', period_s: float, callback: Callable[[], None]) -> None:
        if not (period_s > 0):
            raise InputError('timer period', period_s, '> 0 s')
        self.owner, self.period_s, self.callback = owner, float(period_s), callback
        self.period_ns = max(1, int(round(period_s * 1e9)))
        self.next_ns = owner._timer_now_ns() + self.period_ns
        self.cancelled = False

    def cancel(self) -> None:
        self.cancelled = True
        self.owner._wake()

    def reset(self) -> None:
        self.next_ns = self.owner._timer_now_ns() + self.period_ns
        if self.cancelled:                # re-activated, as rclpy does; else the deadline only moved later
            self.cancelled = False
            self.owner._wake()


_CLIENT_MATCHED, _CLIENT_PENDING, _CLIENT_GONE = 'matched', 'pending', 'gone'
#: how long a reply waits for the client's reply reader to match (rmw_cyclonedds: 100 ms)
REPLY_MATCH_TIMEOUT_S = 0.1
_REPLY_RETRY_NS = 10_000_000


@dataclass
class _PendingReply:
    """A service reply that waits for its client's reply reader (found by the ``clientid`` in the
    USER_DATA of the request's writer) to match the reply writer."""
    service: str
    writer: '_DdsPublisher'
    reader: '_DdsSubscription'
    client_writer: int  # instance handle of the client's request writer, from the request's sample info
    data: bytes
    deadline: float  # time.monotonic()

    def client_state(self) -> str:
        try:
            request_writer = self.reader.reader.get_matched_publication_data(self.client_writer)
        except Exception:  # noqa: BLE001 - cyclonedds raises for a handle that is no longer matched
            request_writer = None
        if request_writer is None:
            return _CLIENT_GONE
        client_id = user_data_value(request_writer.qos, 'clientid')
        if client_id is None:
            return _CLIENT_MATCHED  # a client without an id (older rmw, plain DDS): assume all is well
        for handle in self.writer.writer.get_matched_subscriptions():
            try:
                reply_reader = self.writer.writer.get_matched_subscription_data(handle)
            except Exception:  # noqa: BLE001 - unmatched meanwhile
                continue
            if reply_reader is not None and user_data_value(reply_reader.qos, 'clientid') == client_id:
                return _CLIENT_MATCHED
        return _CLIENT_PENDING


class DdsTransport(Transport):
    """A ROS node on Cyclone DDS. Create through :func:`~vsa_cubebot_control.transport.create_transport`.

    Extra API for tools: :meth:`get_topic_names_and_types` reads DCPSPublication (topics with at
    least one writer, sorted).
    """

    backend = 'dds'

    def __init__(self, node_name: str, namespace: str = '/', parameter_overrides: Optional[Mapping[str, Any]] = None,
                 remappings: Optional[Mapping[str, str]] = None, domain_id: Optional[int] = None,
                 parameter_services: bool = True) -> None:
        self.fq_name = fully_qualified_node_name(namespace, node_name)
        self.node_name = node_name
        self.namespace = '/' + namespace.strip('/') if namespace.strip('/') else '/'
        self.remappings = dict(remappings or {})
        self.logger = NodeLogger(self.fq_name.lstrip('/'))
        self._params = ParameterStore(parameter_overrides)
        self._participant = _Participant.get(domain_id_from_env() if domain_id is None else domain_id)
        self._key = id(self)
        self._participant.register_node(self._key, self.namespace, node_name)
        self._waitset = WaitSet(self._participant.dp)
        self._guard = GuardCondition(self._participant.dp)
        self._waitset.attach(self._guard)
        self._guard_key = _attach_key(self._waitset, self._guard)
        self._subs: List[_DdsSubscription] = []
        self._by_key: Dict[int, Tuple[int, '_DdsSubscription']] = {}   # waitset attach key -> (rank, sub)
        self._triggered = (ctypes.c_void_p * 1)()   # dds_waitset_wait's output: the keys of what triggered
        self._pubs: List[_DdsPublisher] = []
        self._timers: List[_DdsTimer] = []
        self._lock = threading.RLock()
        self._spin_lock = threading.RLock()  # re-entrant: shutdown() from inside a callback
        self._shutdown = threading.Event()
        self._sim_now_ns = 0
        self._pending_replies: List[_PendingReply] = []
        self.use_sim_time = bool(self._params.declare('use_sim_time', False))
        if self.use_sim_time:
            self.create_subscription(msgs.Clock, '/clock', self._on_clock, QoS.CLOCK_SUB)
        if parameter_services:
            self._start_parameter_services()

    def _start_parameter_services(self) -> None:
        """Serve rcl_interfaces parameter services (see :mod:`.param_services`).

        Each service is a request reader + reply writer pair carrying rmw_cyclonedds' USER_DATA
        ``serviceid=<id>;typehash=<hash of the request / response type>;``.
        """
        for service, req_cls, resp_cls, handler in ParameterServices(self._params).services():
            self._serve(f'{self.fq_name}/{service}', req_cls, resp_cls, handler, f'parameter service {service}')
        self._participant.announce()

    def _serve(self, name: str, req_cls: type, resp_cls: type, handler: Callable[[Any], Any],
               what: str) -> Tuple[_DdsSubscription, _DdsPublisher]:
        """Request reader ``rq<name>Request`` and reply writer ``rr<name>Reply`` (rmw_cyclonedds),
        both carrying USER_DATA ``serviceid=<id>;typehash=<request / response type hash>;``;
        ``handler(wire request) -> wire response``; the reply carries the request's header and
        waits (bounded, queued) for the client's reply reader, see :meth:`_send_reply`."""
        user_data = service_user_data('service', self._participant.next_service_id())
        writer = _DdsPublisher(self, resp_cls, name, SERVICE_QOS, dds_name=f'rr{name}Reply', user_data=user_data)
        with self._lock:
            self._pubs.append(writer)
        self._participant.add_endpoint(self._key, writer.gid, is_reader=False, announce=False)
        reader_box: List[_DdsSubscription] = []

        def serve(request: Any, client_writer: int) -> None:
            response = handler(request)
            response.guid = request.guid
            response.seq = request.seq
            self._send_reply(_PendingReply(name, writer, reader_box[0], client_writer, response.serialize(),
                                           time.monotonic() + REPLY_MATCH_TIMEOUT_S))
        reader_box.append(self._add_subscription(_DdsSubscription(
            self, req_cls, name, SERVICE_QOS, self._guarded(what, serve), raw=False,
            dds_name=f'rq{name}Request', user_data=user_data, with_writer=True), announce=False))
        return reader_box[0], writer

    def create_service(self, srv_type: str, name: str, handler: Callable[[Any], Any]) -> '_DdsService':
        st = service_type(srv_type)
        resolved = self.resolve_topic_name(name)

        def on_request(wire: Any) -> Any:
            try:
                response = handler(st.from_wire(wire, st.request))
            except Exception:  # noqa: BLE001 - the client still gets an answer
                self.logger.error(f'exception in service {resolved}:\n{traceback.format_exc().rstrip()}')
                response = st.response()
            return st.to_wire(response, st.wire_response)
        reader, writer = self._serve(resolved, st.wire_request, st.wire_response, on_request, f'service {resolved}')
        self._participant.announce()
        return _DdsService(resolved, srv_type, reader, writer)

    def _send_reply(self, reply: '_PendingReply') -> None:
        """Send ``reply`` once the client's reply reader matches our reply writer (as rmw_cyclonedds'
        ``rmw_send_response``, which waits up to 100 ms); until then it waits in a queue that
        :meth:`spin_once` retries every 10 ms, so the node's other callbacks keep running."""
        state = reply.client_state()
        if state == _CLIENT_MATCHED:
            reply.writer.publish_serialized(reply.data)
        elif state == _CLIENT_PENDING:
            if time.monotonic() < reply.deadline:
                with self._lock:
                    self._pending_replies.append(reply)
                return
            self.logger.warning(f'reply on {reply.service} dropped: the client\'s reply reader did not match '
                                f'within {REPLY_MATCH_TIMEOUT_S * 1e3:.0f} ms', throttle_duration_sec=5.0)
        # _CLIENT_GONE: the client left; nothing to send (rmw does the same)

    def _retry_replies(self) -> None:
        with self._lock:
            pending, self._pending_replies = self._pending_replies, []
        for reply in pending:
            if reply.writer.writer is not None and reply.reader.reader is not None:
                self._send_reply(reply)

    # ---- names
    def resolve_topic_name(self, topic: str) -> str:
        expanded = expand_topic_name(topic, self.node_name, self.namespace)
        return remap(expanded, self.remappings, self.node_name, self.namespace)

    @property
    def domain_id(self) -> int:
        return self._participant.domain_id

    # ---- pub / sub
    def create_publisher(self, msg_type: type, topic: str, qos: QoS = QoS.STREAM) -> Publisher:
        msgs.info(msg_type)
        pub = _DdsPublisher(self, msg_type, self.resolve_topic_name(topic), qos)
        with self._lock:
            self._pubs.append(pub)  # the node owns its entities, as an rclpy Node does
        self._participant.add_endpoint(self._key, pub.gid, is_reader=False)
        return pub

    def _add_subscription(self, sub: _DdsSubscription, announce: bool = True) -> _DdsSubscription:
        """Attach ``sub`` (``announce=False``: a service's request reader, announced with its service)."""
        sub.serves_requests = not announce
        with self._lock:
            # topic readers first, service request readers after them: a wake-up dispatches a node's
            # streams (the 1 kHz joint states) before the rarely busy parameter / lifecycle services,
            # which a node creates first
            subs = self._subs + [sub]
            self._subs = [s for s in subs if not s.serves_requests] + [s for s in subs if s.serves_requests]
            self._waitset.attach(sub.condition)
            sub.attach_key = _attach_key(self._waitset, sub.condition)
            self._index_readers()
        self._participant.add_endpoint(self._key, sub.gid, is_reader=True, announce=announce)
        self._wake()
        return sub

    def create_subscription(self, msg_type: type, topic: str, callback: Callable[[Any], None],
                            qos: QoS = QoS.STREAM, decode: Optional[Callable[[bytes], Any]] = None) -> Subscription:
        msgs.info(msg_type)
        name = self.resolve_topic_name(topic)
        return self._add_subscription(_DdsSubscription(
            self, msg_type, name, qos, self._guarded(f'subscription callback of {name}', callback), raw=False,
            decode=decode))

    def create_serialized_subscription(self, msg_type: Union[str, type], topic: str,
                                       callback: Callable[[bytes, ReceivedInfo], None],
                                       qos: QoS = QoS.STREAM) -> Subscription:
        cls = msgs.info(msg_type).cls
        name = self.resolve_topic_name(topic)
        return self._add_subscription(_DdsSubscription(
            self, cls, name, qos, self._guarded(f'serialized subscription callback of {name}', callback),
            raw=True))

    def destroy(self, entity: Any) -> None:
        if isinstance(entity, _DdsService):
            self.destroy(entity.reader)
            self.destroy(entity.writer)
        elif isinstance(entity, _DdsTimer):
            entity.cancel()
            with self._lock:
                self._timers = [t for t in self._timers if t is not entity]
        elif isinstance(entity, _DdsSubscription):
            with self._lock:
                self._subs = [s for s in self._subs if s is not entity]
                self._waitset.detach(entity.condition)
                self._index_readers()
            self._participant.remove_endpoint(self._key, entity.gid)
            _delete(entity.condition), _delete(entity.reader)
            entity.reader = entity.condition = None
        elif isinstance(entity, _DdsPublisher):
            with self._lock:
                self._pubs = [p for p in self._pubs if p is not entity]
            self._participant.remove_endpoint(self._key, entity.gid)
            _delete(entity.writer)
            entity.writer = None
        else:
            raise InputError('entity', type(entity).__name__, 'a publisher, subscription or timer of this transport')

    def get_topic_names_and_types(self) -> List[TopicInfo]:
        found: Dict[str, set] = {}
        for sample in self._participant.publications():
            name = ros_topic_name(sample.topic_name)
            if name is not None:
                found.setdefault(name, set()).add(ros_type_from_dds(sample.type_name))
        return [TopicInfo(n, tuple(sorted(t))) for n, t in sorted(found.items())]

    def get_node_names_and_namespaces(self) -> List[Tuple[str, str]]:
        return self._participant.node_names()

    @property
    def malformed_samples(self) -> int:
        return sum(sub.malformed for sub in self._subs)

    def get_publisher_processes(self, topic: str) -> List[Tuple[str, Optional[int]]]:
        """(host name, process id) of the process behind every writer on ``topic`` (this one's included),
        ('', None) for a participant that does not announce them."""
        dds_name = dds_topic_name(self.resolve_topic_name(topic))
        procs = self._participant.processes()
        return [procs.get(s.participant_key.bytes, ('', None)) for s in self._participant.publications()
                if s.topic_name == dds_name]

    def get_publishers_qos(self, topic: str) -> List[QoS]:
        dds_name = dds_topic_name(self.resolve_topic_name(topic))
        return [qos_from_dds(s.qos) for s in self._participant.publications() if s.topic_name == dds_name]

    # ---- timers and time
    def create_timer(self, period_s: float, callback: Callable[[], None]) -> Timer:
        timer = _DdsTimer(self, period_s, self._guarded('timer callback', callback))
        with self._lock:
            self._timers = self._timers + [timer]
        self._wake()
        return timer

    def _on_clock(self, msg: Any) -> None:
        self._sim_now_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def now_ns(self) -> int:
        return self._sim_now_ns if self.use_sim_time else time.time_ns()

    def _timer_now_ns(self) -> int:
        return self._sim_now_ns if self.use_sim_time else time.monotonic_ns()

    # ---- parameters
    def declare_parameter(self, name: str, default: Any, type_: Optional[str] = None,
                          description: str = '', read_only: bool = False,
                          range_: Optional[Tuple[float, float]] = None) -> Any:
        return self._params.declare(name, default, type_, description, read_only, range_)

    def get_parameter(self, name: str) -> Any:
        return self._params.get(name)

    def set_parameters(self, changes: Mapping[str, Any]) -> SetParametersResult:
        return self._params.set(changes)

    def add_on_set_parameters_callback(self, callback: OnSetCallback) -> None:
        self._params.add_on_set_callback(callback)

    @property
    def parameters(self) -> ParameterStore:
        return self._params

    # ---- execution
    def wake(self) -> None:
        self._wake()

    def _wake(self) -> None:
        guard = getattr(self, '_guard', None)
        if guard is not None:
            guard.set(True)

    def _index_readers(self) -> None:
        """Waitset attach key -> (dispatch rank, reader), and an output array for every attached entity
        (under ``_lock``, whenever the readers change)."""
        self._by_key = {sub.attach_key: (rank, sub) for rank, sub in enumerate(self._subs)}
        self._triggered = (ctypes.c_void_p * (len(self._subs) + 1))()

    def _wait(self, wait_ns: int) -> List['_DdsSubscription']:
        """Block in the waitset up to ``wait_ns`` (0: just look); the readers whose condition triggered,
        in dispatch order (topic readers first). Takes the guard condition if it triggered."""
        out = self._triggered
        ws = self._waitset
        count = ws._waitset_wait(ws._ref, out, len(out), wait_ns)   # dds_waitset_wait (cyclonedds' binding)
        if count < 0:
            raise InputError('dds_waitset_wait', count, 'DDS return code >= 0')
        if count > len(out):                # (attached meanwhile: more than the array holds) dispatch all
            self._guard.take()
            return list(self._subs)
        by_key, ready = self._by_key, []
        for i in range(count):
            key = out[i]
            found = by_key.get(key)
            if found is not None:
                ready.append(found)
            elif key == self._guard_key:
                self._guard.take()
        if len(ready) > 1:
            ready.sort(key=_rank)
        return [sub for _, sub in ready]

    def spin_once(self, timeout_s: float = 0.1) -> None:
        with self._spin_lock:
            if self._shutdown.is_set():
                return
            timers = self._timers
            wait_ns = max(0, int(timeout_s * 1e9))
            due = None                    # the earliest deadline of the active timers (monotonic ns)
            if timers and not self.use_sim_time:
                for t in timers:
                    if not t.cancelled and (due is None or t.next_ns < due):
                        due = t.next_ns
                if due is not None:
                    wait_ns = max(0, min(wait_ns, due - time.monotonic_ns()))
            if self._pending_replies:
                wait_ns = min(wait_ns, _REPLY_RETRY_NS)
            # only the readers that have samples (the waitset says which): a node has a dozen readers
            # (topics, parameter and lifecycle services), and one look at an empty one costs a take
            for sub in self._wait(wait_ns):
                if self._shutdown.is_set():
                    return
                sub.dispatch()
            if self._pending_replies:
                self._retry_replies()
            if timers:
                now = self._timer_now_ns()
                if due is not None and now < due:   # none due (callbacks only move deadlines later)
                    return
                for timer in timers:
                    if timer.cancelled or now < timer.next_ns:
                        continue
                    timer.next_ns += timer.period_ns
                    if timer.next_ns <= now:  # overrun: skip missed periods, as rclpy does
                        timer.next_ns = now + timer.period_ns - (now - timer.next_ns) % timer.period_ns
                    timer.callback()

    def spin(self) -> None:
        while not self._shutdown.is_set():
            self.spin_once(1.0)

    def ok(self) -> bool:
        return not self._shutdown.is_set()

    def shutdown(self) -> None:
        if self._shutdown.is_set():
            return
        self._shutdown.set()
        self._wake()
        with self._spin_lock:  # wait for a running spin_once on another thread to finish
            with self._lock:
                subs, pubs, self._subs, self._pubs, self._timers = self._subs, self._pubs, [], [], []
            for sub in subs:
                try:
                    self._waitset.detach(sub.condition)
                except Exception:  # noqa: BLE001
                    pass
                _delete(sub.condition), _delete(sub.reader)
                sub.reader = sub.condition = None
            for pub in pubs:
                _delete(pub.writer)
                pub.writer = None
        try:
            self._participant.unregister_node(self._key)
        except Exception:  # noqa: BLE001 - best effort during interpreter shutdown
            pass
