"""ROS 2 service types: mirrors of their request / response messages, type hashes, wire forms.

A service type ``pkg/srv/Name`` is three registered messages of :mod:`.messages`
(``pkg/srv/Name_Request``, ``pkg/srv/Name_Response`` and, for the type hash only,
``pkg/srv/Name_Event`` = ``service_msgs/msg/ServiceEventInfo info`` + the request and the
response as bounded sequences of one), as rosidl generates them in Jazzy. :func:`service_type`
gives a :class:`ServiceType`; its :meth:`ServiceType.type_hash` is the RIHS01 of the service
(fields ``request_message``, ``response_message``, ``event_message``), what ``ros2 interface``
and rmw compute.

Mirrored: the ``rosbag2_interfaces`` services of ``ros2 bag play`` (Pause, Resume,
TogglePaused, PlayNext, SetRate, IsPaused, GetRate, Seek), texts from rosbag2's
``rosbag2_interfaces/srv/*.srv`` (Jazzy), and the ``lifecycle_msgs`` services of a managed node
(ChangeState, GetState, GetAvailableStates, GetAvailableTransitions), comments dropped.

On the ``dds`` backend a service is carried as rmw_cyclonedds carries it (see
:mod:`.param_services`): :func:`wire_struct` builds the request / response IdlStruct with the
16-byte request header ``{uint64 client guid, int64 sequence number}`` in front of the fields.
"""

import types
from dataclasses import dataclass, field
from typing import Any, Dict, Tuple

from ..errors import InputError
from . import messages as msgs
from .idl import IdlStruct
from .idl import types as t

_EMPTY = 'structure_needs_at_least_one_member'


def _struct(typename: str, name: str, annotations: Dict[str, Any], defaults: Dict[str, Any]) -> type:
    namespace: Dict[str, Any] = {'__annotations__': dict(annotations)}
    for key, default in defaults.items():
        namespace[key] = field(default_factory=default) if callable(default) else default
    cls = types.new_class(name, (IdlStruct,), {'typename': typename}, lambda ns: ns.update(namespace))
    cls.__module__ = __name__
    return dataclass(cls)


def wire_struct(package: str, name: str, annotations: Dict[str, Any], defaults: Dict[str, Any]) -> type:
    """The rmw_cyclonedds wire form of ``package/srv/<name>`` (``name`` = ``Srv_Request`` or
    ``Srv_Response``): request header ``guid``, ``seq`` then the fields (at least one, as rosidl)."""
    annotations = {'guid': t.uint64, 'seq': t.int64, **(annotations or {_EMPTY: t.uint8})}
    defaults = {'guid': 0, 'seq': 0, **(defaults or {_EMPTY: 0})}
    return _struct(f'{package}::srv::dds_::{name}_', name, annotations, defaults)


@dataclass
class ServiceEventInfo(IdlStruct, typename='service_msgs::msg::dds_::ServiceEventInfo_'):
    event_type: t.uint8 = 0
    stamp: msgs.Time = field(default_factory=msgs.Time)
    client_gid: t.array[t.uint8, 16] = bytes(16)
    sequence_number: t.int64 = 0


# the .msg says ``char[16] client_gid``; rosidl maps a .msg ``char`` to uint8 (type id 3), so the
# normalised text says uint8, as the installed type description does
msgs.register(ServiceEventInfo, 'service_msgs/msg/ServiceEventInfo',
              'uint8 REQUEST_SENT=0\nuint8 REQUEST_RECEIVED=1\nuint8 RESPONSE_SENT=2\n'
              'uint8 RESPONSE_RECEIVED=3\nuint8 event_type\nbuiltin_interfaces/Time stamp\n'
              'uint8[16] client_gid\nint64 sequence_number\n')


@dataclass(frozen=True)
class ServiceType:
    """One service type: ROS name, request / response mirrors and their wire forms."""

    ros_type: str
    request: type
    response: type
    wire_request: type
    wire_response: type

    def type_hash(self) -> str:
        return msgs.composite_type_hash(self.ros_type, (
            f'{self.ros_type}_Request request_message\n{self.ros_type}_Response response_message\n'
            f'{self.ros_type}_Event event_message\n'))

    def to_wire(self, message: Any, wire_cls: type) -> Any:
        """A request / response mirror as its wire struct (header zero)."""
        return wire_cls(**{f.name: getattr(message, f.name) for f in msgs.info(message).fields})

    def from_wire(self, wire: Any, cls: type) -> Any:
        return cls(**{f.name: getattr(wire, f.name) for f in msgs.info(cls).fields})


_SERVICES: Dict[str, ServiceType] = {}

#: field text, annotations, defaults per part
_Part = Tuple[str, Dict[str, Any], Dict[str, Any]]


def _define(ros_type: str, request: _Part, response: _Part) -> ServiceType:
    package, _, name = ros_type.split('/')
    parts = []
    for kind, (text, annotations, defaults) in (('Request', request), ('Response', response)):
        plain = _struct(f'{package}::srv::dds_::{name}_{kind}_', f'{name}_{kind}',
                        annotations or {_EMPTY: t.uint8}, defaults or {_EMPTY: 0})
        msgs.register(plain, f'{ros_type}_{kind}', text)
        parts.append(plain)
    event = _struct(f'{package}::srv::dds_::{name}_Event_', f'{name}_Event',
                    {'info': ServiceEventInfo, 'request': t.sequence[parts[0], 1],
                     'response': t.sequence[parts[1], 1]},
                    {'info': ServiceEventInfo, 'request': list, 'response': list})
    msgs.register(event, f'{ros_type}_Event',
                  f'service_msgs/msg/ServiceEventInfo info\n{ros_type}_Request[<=1] request\n'
                  f'{ros_type}_Response[<=1] response\n')
    wires = [wire_struct(package, f'{name}_{kind}', part[1], part[2])
             for kind, part in (('Request', request), ('Response', response))]
    for wire, plain in zip(wires, parts):   # rmw_cyclonedds' endpoint USER_DATA typehash (the dds backend)
        wire.__type_hash__ = msgs.type_hash(plain)
    entry = ServiceType(ros_type, parts[0], parts[1], wires[0], wires[1])
    _SERVICES[ros_type] = entry
    return entry


_NONE: _Part = ('', {}, {})
_SUCCESS: _Part = ('bool success\n', {'success': bool}, {'success': False})
Pause = _define('rosbag2_interfaces/srv/Pause', _NONE, _NONE)
Resume = _define('rosbag2_interfaces/srv/Resume', _NONE, _NONE)
TogglePaused = _define('rosbag2_interfaces/srv/TogglePaused', _NONE, _NONE)
PlayNext = _define('rosbag2_interfaces/srv/PlayNext', _NONE, _SUCCESS)
SetRate = _define('rosbag2_interfaces/srv/SetRate', ('float64 rate\n', {'rate': t.float64}, {'rate': 0.0}),
                  _SUCCESS)
IsPaused = _define('rosbag2_interfaces/srv/IsPaused', _NONE,
                   ('bool paused\n', {'paused': bool}, {'paused': False}))
GetRate = _define('rosbag2_interfaces/srv/GetRate', _NONE,
                  ('float64 rate\n', {'rate': t.float64}, {'rate': 0.0}))
Seek = _define('rosbag2_interfaces/srv/Seek',
               ('builtin_interfaces/Time time\n', {'time': msgs.Time}, {'time': msgs.Time}), _SUCCESS)

# lifecycle_msgs (the managed-node services, :mod:`.lifecycle_services`); texts from lifecycle_msgs/srv (Jazzy)
ChangeState = _define('lifecycle_msgs/srv/ChangeState',
                      ('lifecycle_msgs/Transition transition\n', {'transition': msgs.Transition},
                       {'transition': msgs.Transition}), _SUCCESS)
GetState = _define('lifecycle_msgs/srv/GetState', _NONE,
                   ('lifecycle_msgs/State current_state\n', {'current_state': msgs.State},
                    {'current_state': msgs.State}))
GetAvailableStates = _define('lifecycle_msgs/srv/GetAvailableStates', _NONE,
                             ('lifecycle_msgs/State[] available_states\n',
                              {'available_states': t.sequence[msgs.State]}, {'available_states': list}))
GetAvailableTransitions = _define('lifecycle_msgs/srv/GetAvailableTransitions', _NONE,
                                  ('lifecycle_msgs/TransitionDescription[] available_transitions\n',
                                   {'available_transitions': t.sequence[msgs.TransitionDescription]},
                                   {'available_transitions': list}))


def service_type(ros_type: str) -> ServiceType:
    """The :class:`ServiceType` of ``'pkg/srv/Name'``."""
    entry = _SERVICES.get(ros_type)
    if entry is None:
        raise InputError('service type', ros_type, 'one of ' + ', '.join(sorted(_SERVICES)))
    return entry


def all_service_types() -> Tuple[str, ...]:
    return tuple(sorted(_SERVICES))


__all__ = ['ServiceType', 'service_type', 'all_service_types', 'wire_struct', 'ServiceEventInfo',
           'Pause', 'Resume', 'TogglePaused', 'PlayNext', 'SetRate', 'IsPaused', 'GetRate', 'Seek',
           'ChangeState', 'GetState', 'GetAvailableStates', 'GetAvailableTransitions']
