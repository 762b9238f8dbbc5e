"""ROS 2 parameter services of a ``dds`` node, carried the way rmw_cyclonedds carries services.

Every dds node serves ``~/get_parameters``, ``~/set_parameters``, ``~/set_parameters_atomically``,
``~/list_parameters``, ``~/describe_parameters`` and ``~/get_parameter_types``
(rcl_interfaces/srv/*). On the wire (rmw_cyclonedds): the request topic is
``rq/<node fq name>/<service>Request`` with type ``rcl_interfaces::srv::dds_::<Srv>_Request_``,
the reply topic ``rr/<node fq name>/<service>Reply`` with type ``..._Response_``; both samples
start with the 16-byte request header ``{uint64 client guid, int64 sequence number}``, which the
server copies into its reply. QoS: reliable, volatile, keep-last 10 (rmw's services default).
The request reader and the reply writer are announced in ``ros_discovery_info`` under the node.

Both endpoints carry rmw's USER_DATA ``serviceid=<id>;typehash=<hash>;`` (the hash of the request
or response type, ``cls.__type_hash__``). ``ros2 param get/set/list/describe`` on a ROS 2 machine
with rmw_cyclonedds_cpp reach our on-set callbacks and print their rejection reasons (tested with
the real ros2cli in test/test_ros2_cli.py).
"""

from typing import Any, Callable, Dict, List, Tuple

from .idl import types as t
from .messages import (FloatingPointRange, IntegerRange, ListParametersResult, Parameter, ParameterDescriptor,
                       ParameterValue, composite_type_hash)
from .messages import SetParametersResult as SetParametersResultMsg
from .services import wire_struct

# ParameterType constants (rcl_interfaces/msg/ParameterType)
NOT_SET, BOOL, INTEGER, DOUBLE, STRING = 0, 1, 2, 3, 4
BYTE_ARRAY, BOOL_ARRAY, INTEGER_ARRAY, DOUBLE_ARRAY, STRING_ARRAY = 5, 6, 7, 8, 9
TYPE_CODES = {'bool': BOOL, 'integer': INTEGER, 'double': DOUBLE, 'string': STRING, 'byte_array': BYTE_ARRAY,
              'bool_array': BOOL_ARRAY, 'integer_array': INTEGER_ARRAY, 'double_array': DOUBLE_ARRAY,
              'string_array': STRING_ARRAY}
_FIELD_OF = {BOOL: 'bool_value', INTEGER: 'integer_value', DOUBLE: 'double_value', STRING: 'string_value',
             BYTE_ARRAY: 'byte_array_value', BOOL_ARRAY: 'bool_array_value',
             INTEGER_ARRAY: 'integer_array_value', DOUBLE_ARRAY: 'double_array_value',
             STRING_ARRAY: 'string_array_value'}


def to_parameter_value(value: Any, kind: str) -> ParameterValue:
    """A Python value of parameter type ``kind`` as rcl_interfaces/ParameterValue."""
    code = TYPE_CODES[kind]
    pv = ParameterValue(type=code)
    if code == BYTE_ARRAY:
        value = list(bytes(value))
    setattr(pv, _FIELD_OF[code], list(value) if isinstance(value, (list, tuple)) else value)
    return pv


def from_parameter_value(pv: ParameterValue) -> Any:
    """The Python value in a ParameterValue (``None`` for NOT_SET)."""
    if pv.type == NOT_SET or pv.type not in _FIELD_OF:
        return None
    value = getattr(pv, _FIELD_OF[pv.type])
    if pv.type == BYTE_ARRAY:
        return bytes(value)
    return list(value) if isinstance(value, (list, tuple)) else value


def _srv(name: str, kind: str, ros_fields: str, **fields: Tuple[Any, Any]) -> type:
    """The wire struct (:func:`.services.wire_struct`) of ``rcl_interfaces/srv/<name>_<kind>``;
    ``fields``: name -> (IDL type, default or default factory).

    ``ros_fields`` is the ROS field text of the request / response (without the header): its
    RIHS01 hash, ``cls.__type_hash__``, goes into the endpoints' USER_DATA as rmw_cyclonedds does.
    """
    cls = wire_struct('rcl_interfaces', f'{name}_{kind}', {f: kind_ for f, (kind_, _) in fields.items()},
                      {f: default for f, (_, default) in fields.items()})
    cls.__module__ = __name__
    cls.__ros_type__ = f'rcl_interfaces/srv/{name}_{kind}'
    cls.__type_hash__ = composite_type_hash(cls.__ros_type__, ros_fields)
    return cls


GetParameters_Request = _srv('GetParameters', 'Request', 'string[] names', names=(t.sequence[str], list))
GetParameters_Response = _srv('GetParameters', 'Response', 'rcl_interfaces/ParameterValue[] values',
                              values=(t.sequence[ParameterValue], list))
SetParameters_Request = _srv('SetParameters', 'Request', 'rcl_interfaces/Parameter[] parameters',
                             parameters=(t.sequence[Parameter], list))
SetParameters_Response = _srv('SetParameters', 'Response', 'rcl_interfaces/SetParametersResult[] results',
                              results=(t.sequence[SetParametersResultMsg], list))
SetParametersAtomically_Request = _srv('SetParametersAtomically', 'Request', 'rcl_interfaces/Parameter[] parameters',
                                       parameters=(t.sequence[Parameter], list))
SetParametersAtomically_Response = _srv('SetParametersAtomically', 'Response',
                                        'rcl_interfaces/SetParametersResult result',
                                        result=(SetParametersResultMsg, SetParametersResultMsg))
ListParameters_Request = _srv('ListParameters', 'Request', 'string[] prefixes\nuint64 depth',
                              prefixes=(t.sequence[str], list), depth=(t.uint64, 0))
ListParameters_Response = _srv('ListParameters', 'Response', 'rcl_interfaces/ListParametersResult result',
                               result=(ListParametersResult, ListParametersResult))
DescribeParameters_Request = _srv('DescribeParameters', 'Request', 'string[] names', names=(t.sequence[str], list))
DescribeParameters_Response = _srv('DescribeParameters', 'Response', 'rcl_interfaces/ParameterDescriptor[] descriptors',
                                   descriptors=(t.sequence[ParameterDescriptor], list))
GetParameterTypes_Request = _srv('GetParameterTypes', 'Request', 'string[] names', names=(t.sequence[str], list))
GetParameterTypes_Response = _srv('GetParameterTypes', 'Response', 'uint8[] types', types=(t.sequence[t.uint8], list))


class ParameterServices:
    """Handlers of the six parameter services for one :class:`ParameterStore`."""

    def __init__(self, store: Any) -> None:
        self.store = store

    def services(self) -> List[Tuple[str, type, type, Callable[[Any], Any]]]:
        """``(service name, request class, response class, handler(request) -> response)``."""
        return [
            ('get_parameters', GetParameters_Request, GetParameters_Response, self.get_parameters),
            ('set_parameters', SetParameters_Request, SetParameters_Response, self.set_parameters),
            ('set_parameters_atomically', SetParametersAtomically_Request, SetParametersAtomically_Response,
             self.set_parameters_atomically),
            ('list_parameters', ListParameters_Request, ListParameters_Response, self.list_parameters),
            ('describe_parameters', DescribeParameters_Request, DescribeParameters_Response,
             self.describe_parameters),
            ('get_parameter_types', GetParameterTypes_Request, GetParameterTypes_Response,
             self.get_parameter_types),
        ]

    def get_parameters(self, req: Any) -> Any:
        values = []
        for name in req.names:
            if self.store.has(name):
                values.append(to_parameter_value(self.store.get(name), self.store.descriptor(name).type))
            else:
                values.append(ParameterValue())
        return GetParameters_Response(values=values)

    def _changes(self, params: List[Parameter]) -> Dict[str, Any]:
        return {p.name: from_parameter_value(p.value) for p in params}

    def set_parameters(self, req: Any) -> Any:
        results = []
        for name, value in self._changes(req.parameters).items():
            if value is None:
                results.append(SetParametersResultMsg(False, f'parameter "{name}": undeclaring is not supported'))
                continue
            r = self.store.set({name: value})
            results.append(SetParametersResultMsg(r.successful, r.reason))
        return SetParameters_Response(results=results)

    def set_parameters_atomically(self, req: Any) -> Any:
        changes = self._changes(req.parameters)
        if any(v is None for v in changes.values()):
            return SetParametersAtomically_Response(
                result=SetParametersResultMsg(False, 'undeclaring parameters is not supported'))
        r = self.store.set(changes)
        return SetParametersAtomically_Response(result=SetParametersResultMsg(r.successful, r.reason))

    def list_parameters(self, req: Any) -> Any:
        depth = int(req.depth)
        names = []
        for name in self.store.names():
            if req.prefixes and not any(name == p or name.startswith(p + '.') for p in req.prefixes):
                continue
            if depth and name.count('.') >= depth:
                continue
            names.append(name)
        prefixes = sorted({n.rsplit('.', 1)[0] for n in names if '.' in n})
        return ListParameters_Response(result=ListParametersResult(names=names, prefixes=prefixes))

    def describe_parameters(self, req: Any) -> Any:
        out = []
        for name in req.names:
            if self.store.has(name):
                d = self.store.descriptor(name)
                out.append(ParameterDescriptor(name=name, type=TYPE_CODES[d.type], description=d.description,
                                               read_only=d.read_only, **_range_fields(d)))
            else:
                out.append(ParameterDescriptor(name=name, type=NOT_SET))
        return DescribeParameters_Response(descriptors=out)

    def get_parameter_types(self, req: Any) -> Any:
        return GetParameterTypes_Response(types=[TYPE_CODES[self.store.descriptor(n).type] if self.store.has(n)
                                                 else NOT_SET for n in req.names])


def _range_fields(d) -> Dict[str, Any]:
    """``floating_point_range`` / ``integer_range`` of a parameter's descriptor (step 0: any value)."""
    if d.range is None:
        return {}
    lo, hi = d.range
    if d.type == 'integer':
        return {'integer_range': [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]}
    return {'floating_point_range': [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]}
