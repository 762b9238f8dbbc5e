"""Wire format of the message mirrors, checked against the rosbags Jazzy typestore.

rosbags is an independent implementation of ROS 2 CDR, .msg definitions and RIHS01 hashing that
carries the official Jazzy common_interfaces definitions.
"""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.transport import messages as m

rosbags_typesys = pytest.importorskip('rosbags.typesys')
TS = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)

# the message mirrors; service parts (pkg/srv/... and service_msgs/ServiceEventInfo, registered when transport.services is imported,
# which depends on what other test modules imported first) are unknown to rosbags and are checked
# against the installed ROS 2 interfaces in test_bags_play_controls
ALL = [n for n in m.all_types() if '/srv/' not in n and not n.startswith('service_msgs/')]
REQUIRED = [
    'builtin_interfaces/msg/Time', 'builtin_interfaces/msg/Duration', 'std_msgs/msg/Header',
    'std_msgs/msg/Float64MultiArray', 'std_msgs/msg/MultiArrayLayout', 'std_msgs/msg/MultiArrayDimension',
    'sensor_msgs/msg/JointState', 'trajectory_msgs/msg/JointTrajectory',
    'trajectory_msgs/msg/JointTrajectoryPoint', 'geometry_msgs/msg/Point', 'geometry_msgs/msg/Quaternion',
    'geometry_msgs/msg/Pose', 'geometry_msgs/msg/PoseStamped', 'geometry_msgs/msg/PointStamped',
    'geometry_msgs/msg/Vector3', 'geometry_msgs/msg/Wrench', 'geometry_msgs/msg/WrenchStamped',
    'diagnostic_msgs/msg/DiagnosticArray', 'diagnostic_msgs/msg/DiagnosticStatus',
    'diagnostic_msgs/msg/KeyValue', 'nav_msgs/msg/Path', 'std_msgs/msg/Bool', 'std_msgs/msg/Float64',
    'std_msgs/msg/String', 'rosgraph_msgs/msg/Clock', 'tf2_msgs/msg/TFMessage',
    'geometry_msgs/msg/TransformStamped', 'visualization_msgs/msg/Marker', 'visualization_msgs/msg/MarkerArray',
    'geometry_msgs/msg/Vector3Stamped',
]

_INT_RANGES = {'int8': (-2**7, 2**7 - 1), 'uint8': (0, 255), 'byte': (0, 255), 'char': (0, 255),
               'int16': (-2**15, 2**15 - 1), 'uint16': (0, 2**16 - 1), 'int32': (-2**31, 2**31 - 1),
               'uint32': (0, 2**32 - 1), 'int64': (-2**63, 2**63 - 1), 'uint64': (0, 2**64 - 1)}
_TEXT = st.text(st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'), max_size=12)


def _primitive(base, bound, allow_nan):
    if base in _INT_RANGES:
        lo, hi = _INT_RANGES[base]
        return st.integers(lo, hi)
    if base == 'float64':
        return st.floats(allow_nan=allow_nan, allow_infinity=True)
    if base == 'float32':
        return st.floats(allow_nan=allow_nan, allow_infinity=True, width=32)
    if base == 'bool':
        return st.booleans()
    if base == 'string':
        if bound:
            return st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=bound)
        return _TEXT
    raise AssertionError(base)


def message_strategy(ros_type, allow_nan=False, depth=0):
    entry = m.info(ros_type)

    def field_strategy(f):
        if '/' in f.base:
            element = st.deferred(lambda: message_strategy(f.base, allow_nan, depth + 1))
        else:
            element = _primitive(f.base, f.string_bound, allow_nan)
        if f.array is None:
            return element
        kind, n = f.array
        if f.base in ('uint8', 'byte', 'char') and kind == 'fixed':  # bytes in cyclonedds-python
            return st.binary(min_size=n, max_size=n)
        if kind == 'fixed':
            return st.lists(element, min_size=n, max_size=n)
        return st.lists(element, max_size=n or (4 if depth < 2 else 2))

    return st.builds(entry.cls, **{f.name: field_strategy(f) for f in entry.fields})


def to_rosbags(msg):
    """Build the rosbags message equivalent to ``msg`` by field reflection."""
    entry = m.info(msg)
    cls = TS.types[entry.ros_type]
    values = {}
    for f in entry.fields:
        value = getattr(msg, f.name)
        if '/' in f.base:
            value = [to_rosbags(v) for v in value] if f.array else to_rosbags(value)
        elif f.array is not None and f.base != 'string':
            dtype = {'float64': np.float64, 'float32': np.float32, 'bool': np.bool_, 'byte': np.uint8, 'char': np.uint8}.get(
                f.base, f.base)
            value = (np.frombuffer(value, dtype=np.uint8).copy() if isinstance(value, bytes)
                     else np.array(value, dtype=dtype))
        elif f.base == 'byte':
            value = value - 256 if value > 127 else value  # rosbags packs a scalar byte as signed
        values[f.name] = value
    return cls(**values)


def test_required_types_present():
    missing = [n for n in REQUIRED if n not in ALL]
    assert not missing


@pytest.mark.parametrize('name', ALL)
def test_definition_and_schema_match_rosbags(name):
    ours = m.schema_text(name)
    theirs, _ = TS.generate_msgdef(name, ros_version=2)
    assert ours == theirs
    assert ours.startswith(m.definition(name))


@pytest.mark.parametrize('name', ALL)
def test_field_order_and_types_match_official(name):
    consts, fields = TS.fielddefs[name]
    ours = m.info(name).fields
    assert [f.name for f in ours] == [f[0] for f in fields]
    assert list(m.get_type(name).__dataclass_fields__) == [f[0] for f in fields]


@pytest.mark.parametrize('name', ALL)
def test_type_hash_matches_rosbags(name):
    assert m.type_hash(name) == TS.hash_rihs01(name)


@pytest.mark.parametrize('name', ALL)
def test_dds_type_name(name):
    pkg, _, short = name.split('/')
    assert m.dds_type_name(name) == f'{pkg}::msg::dds_::{short}_'
    assert m.get_type(name).__ros_type__ == name


@pytest.mark.parametrize('name', ALL)
def test_default_message_equals_rosbags_default_bytes(name):
    data = m.serialize(m.get_type(name)())
    assert data[:4] == b'\x00\x01\x00\x00'
    back = TS.deserialize_cdr(data, name)
    assert bytes(TS.serialize_cdr(back, name)) == data


def test_ros_defaults():
    assert m.Quaternion().w == 1.0 and m.Pose().orientation.w == 1.0
    assert m.JointState().name == [] and m.Header().frame_id == ''
    assert m.Gid().data == bytes(16)
    assert m.DiagnosticStatus.ERROR == 2 and m.DiagnosticStatus().level == m.DiagnosticStatus.OK
    # instances do not share mutable defaults
    a, b = m.JointState(), m.JointState()
    a.name.append('x')
    assert b.name == []


@pytest.mark.parametrize('name', ALL)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_random_messages_bytes_equal_rosbags(name, data):
    msg = data.draw(message_strategy(name, allow_nan=True))
    ours = m.serialize(msg)
    theirs = bytes(TS.serialize_cdr(to_rosbags(msg), name))
    assert ours == theirs


@pytest.mark.parametrize('name', ALL)
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_random_messages_roundtrip_and_rosbags_readable(name, data):
    msg = data.draw(message_strategy(name))
    raw = m.serialize(msg)
    assert m.deserialize(name, raw) == msg
    # rosbags reads our bytes and writes the same bytes back
    assert bytes(TS.serialize_cdr(TS.deserialize_cdr(raw, name), name)) == raw


def test_joint_state_known_bytes():
    """Hand-computed CDR of a small JointState (header, alignment of the float64 sequence)."""
    msg = m.JointState(header=m.Header(stamp=m.Time(sec=1, nanosec=2), frame_id='a'),
                       name=['j'], position=[1.5])
    expected = (b'\x00\x01\x00\x00' + (1).to_bytes(4, 'little') + (2).to_bytes(4, 'little')
                + (2).to_bytes(4, 'little') + b'a\x00' + b'\x00\x00'        # frame_id + pad to 4
                + (1).to_bytes(4, 'little') + (2).to_bytes(4, 'little') + b'j\x00'  # name[]
                + b'\x00\x00' + (1).to_bytes(4, 'little')                    # position length
                + np.float64(1.5).tobytes()                                  # aligned to 8 (body)
                + (0).to_bytes(4, 'little') + (0).to_bytes(4, 'little'))     # velocity, effort
    assert m.serialize(msg) == expected


def test_numpy_arrays_accepted():
    msg = m.JointState(name=['a', 'b'], position=np.array([1.0, 2.0]), velocity=np.zeros(2))
    ref = m.JointState(name=['a', 'b'], position=[1.0, 2.0], velocity=[0.0, 0.0])
    assert m.serialize(msg) == m.serialize(ref)


def test_diagnostic_level_is_a_byte_on_the_wire():
    msg = m.DiagnosticStatus(level=m.DiagnosticStatus.STALE, name='n')
    raw = m.serialize(msg)
    assert raw[4] == 3 and raw[5:8] == b'\x00\x00\x00'  # one octet, then pad to the string length
    back = TS.deserialize_cdr(raw, 'diagnostic_msgs/msg/DiagnosticStatus')
    assert back.level == 3 and back.name == 'n'
    assert m.serialize(m.DiagnosticStatus(level=200))[4] == 200  # octet: 0..255


def test_lookup_by_name_and_errors():
    assert m.get_type('sensor_msgs/msg/JointState') is m.JointState
    assert m.get_type('sensor_msgs/JointState') is m.JointState
    assert m.ros_type_name(m.JointState()) == 'sensor_msgs/msg/JointState'
    with pytest.raises(InputError, match='message type'):
        m.get_type('sensor_msgs/msg/Image')
    with pytest.raises(InputError):
        m.serialize(object())


def test_copy_is_deep():
    a = m.JointTrajectory(points=[m.JointTrajectoryPoint(positions=[1.0])])
    b = m.copy_message(a)
    b.points[0].positions[0] = 2.0
    assert a.points[0].positions[0] == 1.0 and not math.isnan(b.points[0].positions[0])


def test_idlstruct_modules_have_no_future_annotations():
    """cyclonedds needs real annotations: `from __future__ import annotations` breaks IdlStruct."""
    from pathlib import Path
    root = Path(m.__file__).resolve().parent
    import ast
    for path in root.glob('*.py'):
        text = path.read_text()
        if 'IdlStruct' in text:
            futures = [a.name for node in ast.walk(ast.parse(text)) if isinstance(node, ast.ImportFrom)
                       and node.module == '__future__' for a in node.names]
            assert 'annotations' not in futures, path.name


@pytest.mark.parametrize('bad', [b'', b'\x00\x01', b'\x00\x01\x00\x00', b'\x00\x01\x00\x00' + b'\xff' * 8,
                                 b'\x07\x03\x00\x00' + bytes(40)])
def test_malformed_cdr_is_a_specific_error_never_a_default_message(bad):
    good = m.serialize(m.JointState(name=['a'], position=[1.0]))
    assert m.deserialize('sensor_msgs/msg/JointState', good).name == ['a']
    with pytest.raises(InputError, match='sensor_msgs/msg/JointState CDR data'):
        m.deserialize('sensor_msgs/msg/JointState', bad)
    with pytest.raises(InputError, match='CDR data'):
        m.deserialize(m.JointState, good[:-3])  # truncated: the last float64 is incomplete


def test_mirrors_import_without_cyclonedds_bindings_and_share_the_dds_backends_idl():
    """transport/idl.py: importing the mirrors (and a node's parameter services) loads cyclonedds' IDL
    layer only, not its C bindings (libddsc); the dds backend, imported after them, loads the real
    package, whose cyclonedds.idl is the one the mirrors derive from, and its topics carry them."""
    code = '''
import sys
from vsa_cubebot_control.transport import messages, param_services, services
assert 'cyclonedds' not in sys.modules, 'the cyclonedds package ran'
loaded = sorted(k for k in sys.modules if k.startswith('cyclonedds.') and not k.startswith('cyclonedds.idl'))
assert not loaded, loaded
assert messages.serialize(messages.Bool(data=True)) == bytes([0, 1, 0, 0, 1])
from vsa_cubebot_control.transport import dds_backend
import cyclonedds, cyclonedds.idl, cyclonedds.topic
assert cyclonedds.idl.IdlStruct is messages.IdlStruct and issubclass(messages.JointState, cyclonedds.idl.IdlStruct)
assert cyclonedds.qos.Qos is dds_backend.Qos
from cyclonedds.domain import DomainParticipant
topic = cyclonedds.topic.Topic(DomainParticipant(0), 'idl_check', messages.JointState)
assert topic.data_type is messages.JointState
print('ok')
'''
    loopback = Path(__file__).resolve().parent.parent / 'config' / 'cyclonedds_loopback.xml'
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, 'CYCLONEDDS_URI': f'file://{loopback}'})
    assert r.returncode == 0 and r.stdout.strip() == 'ok', r.stderr[-3000:]
