"""The fixed-layout codec of the servo loop (transport/fixed_cdr.py) against cyclonedds and rosbags.

Byte for byte on random messages: our encoder == cyclonedds' own ``serialize()`` == rosbags'
``serialize_cdr``; our decoder == cyclonedds' ``deserialize`` on our bytes and on rosbags' bytes.
Malformed buffers go to the generic decoder and fail exactly as before.
"""

import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vsa_cubebot_control.transport import fixed_cdr as fc
from vsa_cubebot_control.transport import messages as m

rosbags_typesys = pytest.importorskip('rosbags.typesys')
TS = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)

_TEXT = st.text(st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'), max_size=12)
_F64 = st.floats(allow_nan=True, allow_infinity=True)
_F64S = st.lists(_F64, max_size=9)
_TIME = st.builds(m.Time, sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 2**32 - 1))
JOINT_STATES = st.builds(m.JointState, header=st.builds(m.Header, stamp=_TIME, frame_id=_TEXT),
                         name=st.lists(_TEXT, max_size=9), position=_F64S, velocity=_F64S, effort=_F64S)
ARRAYS = st.builds(m.Float64MultiArray, layout=st.builds(
    m.MultiArrayLayout, dim=st.lists(st.builds(m.MultiArrayDimension, label=_TEXT, size=st.integers(0, 2**32 - 1),
                                               stride=st.integers(0, 2**32 - 1)), max_size=3),
    data_offset=st.integers(0, 2**32 - 1)), data=_F64S)


_XYZ = dict(x=_F64, y=_F64, z=_F64)
POSES = st.builds(m.PoseStamped, header=st.builds(m.Header, stamp=_TIME, frame_id=_TEXT), pose=st.builds(
    m.Pose, position=st.builds(m.Point, **_XYZ), orientation=st.builds(m.Quaternion, w=_F64, **_XYZ)))
WRENCHES = st.builds(m.WrenchStamped, header=st.builds(m.Header, stamp=_TIME, frame_id=_TEXT), wrench=st.builds(
    m.Wrench, force=st.builds(m.Vector3, **_XYZ), torque=st.builds(m.Vector3, **_XYZ)))


def _rosbags(msg):
    """The rosbags message equal to ours (a PoseStamped or WrenchStamped), by field reflection."""
    info = m.info(msg)
    values = {}
    for f in info.fields:
        value = getattr(msg, f.name)
        values[f.name] = _rosbags(value) if '/' in f.base else value
    return TS.types[info.ros_type](**values)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=st.one_of(POSES, WRENCHES))
def test_stamped_feedback_bytes_equal_cyclonedds_and_rosbags(msg):
    ours = fc.ENCODERS[type(msg)](msg)
    assert ours == msg.serialize()
    assert ours == bytes(TS.serialize_cdr(_rosbags(msg), m.ros_type_name(msg)))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=st.one_of(POSES, WRENCHES))
def test_stamped_feedback_bytes_from_plain_values_equal_the_message_bytes(msg):
    """stamped_doubles_bytes (the servo's feedback topics, no message built) = cyclonedds' bytes."""
    h = msg.header
    if isinstance(msg, m.PoseStamped):
        p, o = msg.pose.position, msg.pose.orientation
        values = (p.x, p.y, p.z, o.x, o.y, o.z, o.w)
    else:
        f, t = msg.wrench.force, msg.wrench.torque
        values = (f.x, f.y, f.z, t.x, t.y, t.z)
    assert fc.stamped_doubles_bytes(h.stamp.sec, h.stamp.nanosec, h.frame_id, values) == msg.serialize()


def _rosbags_joint_state(msg):
    cls = TS.types['sensor_msgs/msg/JointState']
    h = TS.types['std_msgs/msg/Header'](stamp=TS.types['builtin_interfaces/msg/Time'](
        sec=msg.header.stamp.sec, nanosec=msg.header.stamp.nanosec), frame_id=msg.header.frame_id)
    return cls(header=h, name=list(msg.name), position=np.array(msg.position, dtype=np.float64),
               velocity=np.array(msg.velocity, dtype=np.float64), effort=np.array(msg.effort, dtype=np.float64))


def _rosbags_array(msg):
    dims = [TS.types['std_msgs/msg/MultiArrayDimension'](label=d.label, size=d.size, stride=d.stride)
            for d in msg.layout.dim]
    layout = TS.types['std_msgs/msg/MultiArrayLayout'](dim=dims, data_offset=msg.layout.data_offset)
    return TS.types['std_msgs/msg/Float64MultiArray'](layout=layout, data=np.array(msg.data, dtype=np.float64))


def _same(a, b):
    """Message equality with NaN == NaN (dataclass == compares floats with ==)."""
    return fc.encode_joint_state(a) == fc.encode_joint_state(b) if isinstance(a, m.JointState) else \
        fc.encode_float64_multi_array(a) == fc.encode_float64_multi_array(b)


def _bytes_equal_cyclonedds_and_rosbags(ours, msg, rosbags_msg, ros_type):
    """Our encoding ``ours`` of ``msg`` is byte for byte cyclonedds' and rosbags' (an independent CDR)."""
    assert ours == msg.serialize()
    assert ours == bytes(TS.serialize_cdr(rosbags_msg, ros_type))


#: hypothesis settings of the byte-equality properties (each case is cheap; no deadline on a loaded machine)
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(msg=JOINT_STATES)
def test_joint_state_bytes_equal_cyclonedds_and_rosbags(msg):
    ours = fc.encode_joint_state(msg)
    _bytes_equal_cyclonedds_and_rosbags(ours, msg, _rosbags_joint_state(msg), 'sensor_msgs/msg/JointState')
    assert fc.encode_joint_state(msg) == ours            # second time through the name cache


@FUZZ
@given(msg=JOINT_STATES)
def test_joint_state_decodes_as_cyclonedds(msg):
    raw = msg.serialize()
    for _ in range(2):                                   # first parse, then the name-cache hit
        ours = fc.decode_joint_state(raw)
        theirs = m.JointState.deserialize(raw)
        assert type(ours) is m.JointState and type(ours.header) is m.Header and type(ours.header.stamp) is m.Time
        assert ours.name == theirs.name and ours.header == theirs.header
        for field in ('position', 'velocity', 'effort'):
            a, b = getattr(ours, field), getattr(theirs, field)
            assert type(a) is list and struct.pack(f'<{len(a)}d', *a) == struct.pack(f'<{len(b)}d', *b)
    theirs_raw = bytes(TS.serialize_cdr(_rosbags_joint_state(msg), 'sensor_msgs/msg/JointState'))
    assert _same(fc.decode_joint_state(theirs_raw), msg)


def _arrays_equal_message(arrays, msg):
    """A JointStateArrays holds exactly the message's stamp, names, positions and velocities (bitwise)."""
    assert (arrays.sec, arrays.nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
    assert type(arrays.name) is tuple and list(arrays.name) == list(msg.name)
    for field in ('position', 'velocity'):
        a, b = getattr(arrays, field), getattr(msg, field)
        assert isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == (len(b),)
        assert a.tobytes() == struct.pack(f'<{len(b)}d', *b)


@FUZZ
@given(msg=JOINT_STATES)
def test_joint_state_arrays_hold_the_message_values(msg):
    raw = msg.serialize()
    for _ in range(2):                                   # first parse, then the name-cache hit
        _arrays_equal_message(fc.decode_joint_state_arrays(raw), m.JointState.deserialize(raw))
    theirs_raw = bytes(TS.serialize_cdr(_rosbags_joint_state(msg), 'sensor_msgs/msg/JointState'))
    _arrays_equal_message(fc.decode_joint_state_arrays(theirs_raw), msg)


def test_joint_state_arrays_take_the_fixed_path_and_keep_the_names_object(monkeypatch):
    js = m.JointState(header=m.Header(stamp=m.Time(sec=5, nanosec=7), frame_id='f'),
                      name=[f'joint{i}' for i in range(1, 8)], position=list(np.arange(7.0)), velocity=[0.2] * 7)
    raw = js.serialize()

    def refuse(*_args, **_kwargs):
        raise AssertionError('generic codec called')
    monkeypatch.setattr(m.JointState, 'deserialize', refuse)
    first, second = fc.decode_joint_state_arrays(raw), fc.decode_joint_state_arrays(raw)
    _arrays_equal_message(first, js)
    assert second.name is first.name                     # one names tuple while the names repeat
    assert not second.position.flags.writeable           # a view of the sample: a consumer copies


def test_big_endian_joint_state_arrays_go_through_the_generic_decoder():
    be = b'\x00\x00\x00\x00' + struct.pack('>iiI', 4, 9, 1) + b'\x00\x00\x00\x00' + struct.pack('>I', 1) \
        + struct.pack('>I', 2) + b'a\x00\x00\x00' + struct.pack('>I', 1) + struct.pack('>d', math.pi) \
        + struct.pack('>II', 0, 0)
    arrays = fc.decode_joint_state_arrays(be)
    _arrays_equal_message(arrays, m.JointState.deserialize(be))
    assert arrays.position.tolist() == [math.pi] and (arrays.sec, arrays.nanosec) == (4, 9)


@FUZZ
@given(msg=ARRAYS)
def test_float64_multi_array_bytes_and_decode(msg):
    ours = fc.encode_float64_multi_array(msg)
    _bytes_equal_cyclonedds_and_rosbags(ours, msg, _rosbags_array(msg), 'std_msgs/msg/Float64MultiArray')
    back = fc.decode_float64_multi_array(ours)
    theirs = m.Float64MultiArray.deserialize(ours)
    assert back.layout == theirs.layout and type(back.data) is list
    assert _same(back, theirs)


@FUZZ
@given(label=_TEXT, size=st.integers(0, 2**32 - 1), stride=st.integers(0, 2**32 - 1),
       offset=st.integers(0, 2**32 - 1), data=_F64S)
def test_one_dim_array_bytes_equal_cyclonedds_and_rosbags(label, size, stride, offset, data):
    """A one-dimension layout (the servo's effort command: one struct call) = cyclonedds' and rosbags' bytes."""
    msg = m.Float64MultiArray(layout=m.MultiArrayLayout(dim=[m.MultiArrayDimension(label, size, stride)],
                                                        data_offset=offset), data=data)
    ours = fc.one_dim_array_bytes(label, size, stride, data, offset)
    _bytes_equal_cyclonedds_and_rosbags(ours, msg, _rosbags_array(msg), 'std_msgs/msg/Float64MultiArray')
    assert fc.one_dim_array_bytes(label, size, stride, data, offset) == ours    # again, through the layout cache
    assert fc.encode_float64_multi_array(msg) == ours


def test_plain_messages_take_the_fixed_path(monkeypatch):
    """No silent fallback: with the generic decoders disabled, plain messages still decode."""
    js = m.JointState(header=m.Header(stamp=m.Time(sec=5, nanosec=7), frame_id='f'),
                      name=[f'joint{i}' for i in range(1, 8)], position=[0.1] * 7, velocity=[0.2] * 7,
                      effort=[0.3] * 7)
    arr = m.Float64MultiArray(layout=m.MultiArrayLayout(dim=[m.MultiArrayDimension('joints stamp=1.000000002', 7, 7)]),
                              data=[1.5] * 7)
    raw_js, raw_arr = js.serialize(), arr.serialize()

    def refuse(*_args, **_kwargs):
        raise AssertionError('generic codec called')
    for cls in (m.JointState, m.Float64MultiArray):
        monkeypatch.setattr(cls, 'deserialize', refuse)
        monkeypatch.setattr(cls, 'serialize', refuse)
    for _ in range(2):
        assert fc.decode_joint_state(raw_js) == js
        assert fc.decode_float64_multi_array(raw_arr) == arr
        assert fc.encode_joint_state(js) == raw_js
        assert fc.encode_float64_multi_array(arr) == raw_arr


def test_name_cache_does_not_leak_between_name_lists():
    a = m.JointState(name=['j1', 'j2'], position=[1.0, 2.0])
    b = m.JointState(name=['j1', 'jX'], position=[1.0, 2.0])
    c = m.JointState(header=m.Header(frame_id='longer frame'), name=['j1', 'j2'], position=[1.0, 2.0])
    for msg in (a, b, a, c, a):
        raw = fc.encode_joint_state(msg)
        assert raw == msg.serialize()
        assert fc.decode_joint_state(raw) == m.JointState.deserialize(raw)


def test_numpy_values_encode_like_lists():
    msg = m.Float64MultiArray(data=np.arange(7.0))
    assert fc.encode_float64_multi_array(msg) == m.Float64MultiArray(data=list(np.arange(7.0))).serialize()


@pytest.mark.parametrize('cut', [0, 3, 4, 11, 20, 40, -9, -1])
@pytest.mark.parametrize('decoder', ['message', 'arrays'])
def test_truncated_buffers_fail_as_the_generic_decoder(cut, decoder):
    raw = m.JointState(header=m.Header(stamp=m.Time(sec=3), frame_id='base'), name=['a', 'b'],
                       position=[1.0, 2.0], velocity=[0.0, 0.5], effort=[1.0, 1.0]).serialize()
    bad = raw[:cut]
    decode = fc.decode_joint_state if decoder == 'message' else fc.decode_joint_state_arrays
    try:
        expected = m.JointState.deserialize(bad)
    except Exception as exc:   # noqa: BLE001 - whatever cyclonedds raises, we raise the same
        with pytest.raises(type(exc)):
            decode(bad)
    else:
        if decoder == 'message':
            assert decode(bad) == expected
        else:
            _arrays_equal_message(decode(bad), expected)


def test_big_endian_goes_to_the_generic_decoder():
    msg = m.JointState(name=['a'], position=[math.pi])
    le = msg.serialize()
    be = b'\x00\x00\x00\x00' + struct.pack('>iiI', 0, 0, 1) + b'\x00\x00\x00\x00' + struct.pack('>I', 1) \
        + struct.pack('>I', 2) + b'a\x00\x00\x00' + struct.pack('>I', 1) + struct.pack('>d', math.pi) \
        + struct.pack('>II', 0, 0)
    assert len(be) != len(le) or be != le
    assert fc.decode_joint_state(be) == m.JointState.deserialize(be)


def test_unencodable_values_raise_like_cyclonedds():
    msg = m.JointState(name=[3])
    with pytest.raises(Exception) as theirs:
        msg.serialize()
    with pytest.raises(type(theirs.value)):
        fc.encode_joint_state(msg)


def _random_marker(rng):
    def text():
        return ''.join(rng.choice(list('abz/_ é')) for _ in range(int(rng.integers(0, 9))))

    def f():
        return float(rng.uniform(-1e3, 1e3))
    return m.Marker(
        header=m.Header(stamp=m.Time(sec=int(rng.integers(-5, 10**6)), nanosec=int(rng.integers(0, 10**9))),
                        frame_id=text()),
        ns=text(), id=int(rng.integers(-100, 100)), type=int(rng.integers(0, 13)), action=int(rng.choice([0, 2, 3])),
        pose=m.Pose(position=m.Point(x=f(), y=f(), z=f()), orientation=m.Quaternion(x=f(), y=f(), z=f(), w=f())),
        scale=m.Vector3(x=f(), y=f(), z=f()), color=m.ColorRGBA(r=0.25, g=float(rng.random()), b=0.5, a=1.0),
        lifetime=m.Duration(sec=int(rng.integers(0, 9)), nanosec=int(rng.integers(0, 10**9))),
        frame_locked=bool(rng.random() < 0.5),
        points=[m.Point(x=f(), y=f(), z=f()) for _ in range(int(rng.integers(0, 6)))],
        colors=[m.ColorRGBA(r=float(rng.random()), g=0.0, b=1.0, a=0.5) for _ in range(int(rng.integers(0, 3)))],
        texture_resource=text(),
        texture=m.CompressedImage(header=m.Header(frame_id=text()), format=text(),
                                  data=[int(v) for v in rng.integers(0, 256, int(rng.integers(0, 7)))]),
        uv_coordinates=[m.UVCoordinate(u=float(rng.random()), v=0.5) for _ in range(int(rng.integers(0, 3)))],
        text=text(), mesh_resource=text(),
        mesh_file=m.MeshFile(filename=text(), data=[int(v) for v in rng.integers(0, 256, int(rng.integers(0, 5)))]),
        mesh_use_embedded_materials=bool(rng.random() < 0.5))


def test_marker_array_bytes_equal_cyclonedds_and_decode_in_rosbags():
    rng = np.random.default_rng(11)
    for _ in range(200):
        msg = m.MarkerArray(markers=[_random_marker(rng) for _ in range(int(rng.integers(0, 5)))])
        ours = fc.encode_marker_array(msg)
        assert ours == msg.serialize()
        back = TS.deserialize_cdr(ours, 'visualization_msgs/msg/MarkerArray')
        assert [(x.ns, x.id, x.text, len(x.points)) for x in back.markers] == [
            (x.ns, x.id, x.text, len(x.points)) for x in msg.markers]
        for x, y in zip(back.markers, msg.markers):
            assert [(p.x, p.y, p.z) for p in x.points] == [(p.x, p.y, p.z) for p in y.points]
            assert x.mesh_use_embedded_materials == y.mesh_use_embedded_materials
            assert list(x.mesh_file.data) == list(y.mesh_file.data)
    assert fc.ENCODERS[m.MarkerArray] is fc.encode_marker_array


_KEY_VALUES = st.lists(st.builds(m.KeyValue, key=_TEXT, value=_TEXT), max_size=4)
DIAGNOSTICS = st.builds(m.DiagnosticArray, header=st.builds(m.Header, stamp=_TIME, frame_id=_TEXT), status=st.lists(
    st.builds(m.DiagnosticStatus, level=st.integers(0, 127),   # rosbags packs `byte` signed name=_TEXT, message=_TEXT, hardware_id=_TEXT,
              values=_KEY_VALUES), max_size=3))


def _rosbags_diagnostics(msg):
    types = TS.types
    header = types['std_msgs/msg/Header'](stamp=types['builtin_interfaces/msg/Time'](
        sec=msg.header.stamp.sec, nanosec=msg.header.stamp.nanosec), frame_id=msg.header.frame_id)
    status = [types['diagnostic_msgs/msg/DiagnosticStatus'](
        level=s.level, name=s.name, message=s.message, hardware_id=s.hardware_id,
        values=[types['diagnostic_msgs/msg/KeyValue'](key=kv.key, value=kv.value) for kv in s.values])
        for s in msg.status]
    return types['diagnostic_msgs/msg/DiagnosticArray'](header=header, status=status)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=DIAGNOSTICS)
def test_diagnostics_bytes_equal_cyclonedds_and_rosbags(msg):
    ours = fc.ENCODERS[m.DiagnosticArray](msg)
    assert ours == msg.serialize()
    assert ours == bytes(TS.serialize_cdr(_rosbags_diagnostics(msg), 'diagnostic_msgs/msg/DiagnosticArray'))


def test_diagnostics_out_of_range_level_goes_to_the_generic_encoder():
    msg = m.DiagnosticArray(status=[m.DiagnosticStatus(level=-3)])    # not an octet
    with pytest.raises(Exception) as ours:
        fc.encode_diagnostic_array(msg)
    with pytest.raises(Exception) as generic:
        msg.serialize()
    assert type(ours.value) is type(generic.value)
