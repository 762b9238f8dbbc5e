"""Fixed-layout XCDR1 codec for the messages of the 1 kHz servo loop: JointState and Float64MultiArray
(decode and encode), PoseStamped and WrenchStamped (encode: the servo's feedback topics), DiagnosticArray
(encode: the 1 kHz nodes' diagnostics), JointState straight into arrays (:func:`decode_joint_state_arrays`,
the servo's input), and the visualisation's MarkerArray (encode: 1.7 ms per live
marker message through the generic code, 0.19 ms here).

cyclonedds-python (de)serialises through its generic IDL machinery: ~35 us to decode a 7-joint
``sensor_msgs/JointState`` and ~15 us to encode a ``std_msgs/Float64MultiArray`` on this team's
machine, a large share of a 1 ms cycle. These functions produce and read the same bytes
(little-endian XCDR1 with the ``00 01 00 00`` encapsulation header, float64 aligned to 8 from
the end of the header, strings as uint32 length incl. NUL + bytes + NUL) with ``struct`` and a
cache of the joint-name block (the same names arrive every cycle).

Anything outside the plain layout (big-endian data, encapsulation options, a truncated or
inconsistent buffer, a string without its NUL, values ``struct`` cannot pack) goes to the
generic cyclonedds code, so errors and edge cases behave exactly as before. Byte-for-byte
agreement with cyclonedds and rosbags is tested on random messages (test/test_transport_fixed_cdr.py).
"""

import struct
from typing import Any, Callable, Dict, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from .messages import (DiagnosticArray, Float64MultiArray, Header, JointState, MarkerArray, MultiArrayDimension,
                       MultiArrayLayout, PoseStamped, Time, WrenchStamped)

_LE_HEADER = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_U8 = struct.Struct('<B')
_TIME = struct.Struct('<iI')
_DIM_TAIL = struct.Struct('<II')
_ZEROS = bytes(8)
_doubles: Dict[int, struct.Struct] = {}


def _f64(n: int) -> struct.Struct:
    s = _doubles.get(n)
    if s is None:
        s = _doubles[n] = struct.Struct(f'<{n}d')
    return s


def _string(text: str, offset: int) -> Tuple[bytes, int]:
    """CDR string at payload ``offset`` (4-aligned): bytes incl. trailing padding to 4, new offset."""
    raw = text.encode('utf-8')
    size = len(raw) + 1
    end = offset + 4 + size
    pad = -end & 3
    return _U32.pack(size) + raw + _ZEROS[:1 + pad], end + pad


def _doubles_block(values: Any, offset: int) -> Tuple[bytes, int]:
    """CDR sequence<float64> at payload ``offset`` (4-aligned)."""
    n = len(values)
    head = _U32.pack(n)
    offset += 4
    if n == 0:
        return head, offset
    pad = -offset & 7
    return head + _ZEROS[:pad] + _f64(n).pack(*values), offset + pad + 8 * n


class _NameCache:
    """The encoded block of the last joint-name list (encode: by names; decode: by bytes)."""

    def __init__(self) -> None:
        self.names: Optional[Tuple[str, ...]] = None
        self.block = b''
        self.start = -1          # payload offset the block was encoded at (alignment depends on it)


_enc_names = _NameCache()
_dec_names = _NameCache()


def encode_joint_state(msg: JointState) -> bytes:
    """XCDR1 bytes of a JointState, identical to ``msg.serialize()``."""
    try:
        h = msg.header
        parts = [_LE_HEADER, _TIME.pack(h.stamp.sec, h.stamp.nanosec)]
        block, off = _string(h.frame_id, 8)
        parts.append(block)
        names = tuple(msg.name)
        cache = _enc_names
        if names != cache.names or off != cache.start:
            start = off
            chunks = [_U32.pack(len(names))]
            off += 4
            for name in names:
                block, off = _string(name, off)
                chunks.append(block)
            cache.names, cache.block, cache.start = names, b''.join(chunks), start
        else:
            off += len(cache.block)
        parts.append(cache.block)
        for values in (msg.position, msg.velocity, msg.effort):
            off += -off & 3
            block, off = _doubles_block(values, off)
            parts.append(block)
        return b''.join(parts)
    except (struct.error, TypeError, AttributeError, UnicodeEncodeError, ValueError):
        return msg.serialize()   # the generic path raises its own error for what it cannot encode


def encode_float64_multi_array(msg: Float64MultiArray) -> bytes:
    """XCDR1 bytes of a Float64MultiArray, identical to ``msg.serialize()``."""
    try:
        layout = msg.layout
        dims = layout.dim
        if len(dims) == 1:              # (the effort command's layout: one struct call)
            dim = dims[0]
            return one_dim_array_bytes(dim.label, dim.size, dim.stride, msg.data, layout.data_offset)
        parts = [_LE_HEADER, _U32.pack(len(dims))]
        off = 4
        for dim in dims:
            block, off = _string(dim.label, off)
            parts.append(block)
            parts.append(_DIM_TAIL.pack(dim.size, dim.stride))
            off += 8
        parts.append(_U32.pack(layout.data_offset))
        off += 4
        block, off = _doubles_block(msg.data, off)
        parts.append(block)
        return b''.join(parts)
    except (struct.error, TypeError, AttributeError, UnicodeEncodeError, ValueError):
        return msg.serialize()


_one_dim: Dict[Tuple[int, int], struct.Struct] = {}


def one_dim_array_bytes(label: str, size: int, stride: int, values: Sequence[float], data_offset: int = 0) -> bytes:
    """XCDR1 bytes of a Float64MultiArray with one layout dimension (``label``, ``size``, ``stride``),
    ``data_offset`` and ``values`` (floats) in one ``struct`` call (a layout cached per label length
    and value count): :func:`encode_float64_multi_array`'s path for the servo's effort command.
    Raises struct.error / UnicodeEncodeError for what the message could not hold either."""
    raw = label.encode('utf-8')
    n = len(values)
    key = (len(raw), n)
    layout = _one_dim.get(key)
    if layout is None:
        # payload: u32 dims | u32 len, label, NUL, pad to 4 | u32 size, u32 stride | u32 data_offset | u32 n
        # | pad to 8 | n float64
        end = 8 + len(raw) + 1
        pad = -end & 3
        off = end + pad + 16
        layout = _one_dim[key] = struct.Struct(f'<4sII{len(raw)}s{1 + pad}xIIII{-off & 7 if n else 0}x{n}d')
    return layout.pack(_LE_HEADER, 1, len(raw) + 1, raw, size, stride, data_offset, n, *values)


def stamped_doubles_bytes(sec: int, nanosec: int, frame_id: str, values: Sequence[float]) -> bytes:
    """XCDR1 bytes of a Header (stamp s + ns, frame_id) followed by float64 fields, without building
    the message: a PoseStamped (7 values: position x y z, orientation x y z w) or a WrenchStamped (6:
    force, torque), the bytes :func:`encode_pose_stamped` / :func:`encode_wrench_stamped` give.
    Raises struct.error / UnicodeEncodeError for what the message could not hold either."""
    block, off = _string(frame_id, 8)
    return b''.join((_LE_HEADER, _TIME.pack(sec, nanosec), block, _ZEROS[:-off & 7], _f64(len(values)).pack(*values)))


def _stamped_doubles(header: Header, values: Tuple[float, ...]) -> bytes:
    """A Header followed by float64 fields (PoseStamped, WrenchStamped)."""
    return stamped_doubles_bytes(header.stamp.sec, header.stamp.nanosec, header.frame_id, values)


def encode_pose_stamped(msg: PoseStamped) -> bytes:
    """XCDR1 bytes of a PoseStamped, identical to ``msg.serialize()``."""
    try:
        p, o = msg.pose.position, msg.pose.orientation
        return _stamped_doubles(msg.header, (p.x, p.y, p.z, o.x, o.y, o.z, o.w))
    except (struct.error, TypeError, AttributeError, UnicodeEncodeError, ValueError):
        return msg.serialize()


def encode_wrench_stamped(msg: WrenchStamped) -> bytes:
    """XCDR1 bytes of a WrenchStamped, identical to ``msg.serialize()``."""
    try:
        f, t = msg.wrench.force, msg.wrench.torque
        return _stamped_doubles(msg.header, (f.x, f.y, f.z, t.x, t.y, t.z))
    except (struct.error, TypeError, AttributeError, UnicodeEncodeError, ValueError):
        return msg.serialize()


class _Writer:
    """XCDR1 little-endian payload under construction (alignment counted from the end of the
    4-byte encapsulation header)."""

    __slots__ = ('buf',)

    def __init__(self) -> None:
        self.buf = bytearray(_LE_HEADER)

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += _ZEROS[:pad]

    def pack(self, fmt: struct.Struct, align: int, *values: Any) -> None:
        self.align(align)
        self.buf += fmt.pack(*values)

    def string(self, text: str) -> None:
        raw = text.encode('utf-8')
        self.align(4)
        self.buf += _U32.pack(len(raw) + 1)
        self.buf += raw
        self.buf += b'\x00'

    def octets(self, data: Any) -> None:
        self.align(4)
        self.buf += _U32.pack(len(data))
        self.buf += bytes(data)

    def header(self, header: Header) -> None:
        self.pack(_TIME, 4, header.stamp.sec, header.stamp.nanosec)
        self.string(header.frame_id)


_MARKER_HEAD = struct.Struct('<3i')        # id, type, action
_F64X7 = struct.Struct('<7d')              # pose: position, orientation
_F64X3 = struct.Struct('<3d')
_F32X4 = struct.Struct('<4f')              # ColorRGBA
_F32X2 = struct.Struct('<2f')              # UVCoordinate
_BOOL = struct.Struct('<?')


def _marker(w: _Writer, m: Any) -> None:
    w.header(m.header)
    w.string(m.ns)
    w.pack(_MARKER_HEAD, 4, m.id, m.type, m.action)
    p, o = m.pose.position, m.pose.orientation
    w.pack(_F64X7, 8, p.x, p.y, p.z, o.x, o.y, o.z, o.w)
    w.pack(_F64X3, 8, m.scale.x, m.scale.y, m.scale.z)
    c = m.color
    w.pack(_F32X4, 4, c.r, c.g, c.b, c.a)
    w.pack(_TIME, 4, m.lifetime.sec, m.lifetime.nanosec)
    w.pack(_BOOL, 1, m.frame_locked)
    w.pack(_U32, 4, len(m.points))
    if m.points:
        w.align(8)
        w.buf += _f64(3 * len(m.points)).pack(*[v for q in m.points for v in (q.x, q.y, q.z)])
    w.pack(_U32, 4, len(m.colors))
    if m.colors:
        w.buf += struct.pack(f'<{4 * len(m.colors)}f', *[v for q in m.colors for v in (q.r, q.g, q.b, q.a)])
    w.string(m.texture_resource)
    w.header(m.texture.header)
    w.string(m.texture.format)
    w.octets(m.texture.data)
    w.pack(_U32, 4, len(m.uv_coordinates))
    if m.uv_coordinates:
        w.buf += struct.pack(f'<{2 * len(m.uv_coordinates)}f', *[v for q in m.uv_coordinates for v in (q.u, q.v)])
    w.string(m.text)
    w.string(m.mesh_resource)
    w.string(m.mesh_file.filename)
    w.octets(m.mesh_file.data)
    w.pack(_BOOL, 1, m.mesh_use_embedded_materials)


def encode_marker_array(msg: MarkerArray) -> bytes:
    """XCDR1 bytes of a MarkerArray, identical to ``msg.serialize()`` (1.7 ms for a live marker
    message through the generic code, 0.19 ms here)."""
    try:
        w = _Writer()
        w.pack(_U32, 4, len(msg.markers))
        for m in msg.markers:
            _marker(w, m)
        return bytes(w.buf)
    except (struct.error, TypeError, AttributeError, UnicodeEncodeError, ValueError, OverflowError):
        return msg.serialize()


def encode_diagnostic_array(msg: DiagnosticArray) -> bytes:
    """XCDR1 bytes of a DiagnosticArray, identical to ``msg.serialize()`` (the 1 kHz nodes publish one
    at 10 Hz: the generic encoder took ~0.3 ms of the slack between two cycles)."""
    try:
        h = msg.header
        parts = [_LE_HEADER, _TIME.pack(h.stamp.sec, h.stamp.nanosec)]
        off = 8                                   # payload offset (alignment counts from here)

        def aligned_u32(value: int) -> None:      # a uint32 or a string's length, 4-aligned
            nonlocal off
            pad = -off & 3
            parts.append(_ZEROS[:pad] + _U32.pack(value))
            off += pad + 4

        def text(value: str) -> None:             # no trailing padding: a byte may follow
            nonlocal off
            raw = value.encode('utf-8') + b'\0'
            aligned_u32(len(raw))
            parts.append(raw)
            off += len(raw)
        text(h.frame_id)
        aligned_u32(len(msg.status))
        for status in msg.status:
            parts.append(_U8.pack(status.level))
            off += 1
            text(status.name)
            text(status.message)
            text(status.hardware_id)
            aligned_u32(len(status.values))
            for kv in status.values:
                text(kv.key)
                text(kv.value)
        return b''.join(parts)
    except (struct.error, TypeError, AttributeError, UnicodeEncodeError, ValueError):
        return msg.serialize()


class _Malformed(Exception):
    """The buffer is not the plain layout: let the generic decoder handle (and report) it."""


def _read_string(data: bytes, off: int) -> Tuple[str, int]:
    off += -off & 3
    (size,) = _U32.unpack_from(data, off + 4)
    start = off + 8
    end = start + size
    if size == 0 or end > len(data) or data[end - 1] != 0:
        raise _Malformed
    return data[start:end - 1].decode('utf-8'), end - 4     # payload offset after the string


def _doubles_at(data: bytes, off: int) -> Tuple[int, int, int]:
    """sequence<float64> at payload ``off`` (4-aligned length, 8-aligned values): (count, byte index
    of the first value in ``data``, payload offset after the sequence); _Malformed if truncated."""
    off += -off & 3
    (n,) = _U32.unpack_from(data, off + 4)
    off += 4
    if n == 0:
        return 0, off + 4, off
    off += -off & 7
    if off + 4 + 8 * n > len(data):
        raise _Malformed
    return n, off + 4, off + 8 * n


def _read_doubles(data: bytes, off: int) -> Tuple[List[float], int]:
    n, start, off = _doubles_at(data, off)
    return (list(_f64(n).unpack_from(data, start)) if n else []), off


def _new(cls: type, **fields: Any) -> Any:
    obj = object.__new__(cls)        # the dataclass fields only, as the generic decoder sets them
    obj.__dict__.update(fields)
    return obj


def _joint_state_head(data: bytes) -> Tuple[int, int, str, Tuple[str, ...], int]:
    """(sec, nanosec, frame_id, names, payload offset after the names) of a plain-layout JointState;
    ``names`` is the cached tuple (the same object) while the name block repeats."""
    if data[:4] != _LE_HEADER:
        raise _Malformed
    sec, nanosec = _TIME.unpack_from(data, 4)
    frame_id, off = _read_string(data, 8)
    off += -off & 3
    cache = _dec_names
    block = cache.block
    if cache.start == off and block and data[off + 4:off + 4 + len(block)] == block:
        return sec, nanosec, frame_id, cache.names, off + len(block)
    start = off
    (count,) = _U32.unpack_from(data, off + 4)
    if 8 * count > len(data):
        raise _Malformed
    off += 4
    name_list = []
    for _ in range(count):
        text, off = _read_string(data, off)
        name_list.append(text)
    cache.names, cache.block, cache.start = tuple(name_list), data[start + 4:off + 4], start
    return sec, nanosec, frame_id, cache.names, off


def decode_joint_state(data: bytes) -> JointState:
    """JointState from XCDR1 bytes, equal to ``JointState.deserialize(data)``."""
    try:
        data = bytes(data)
        sec, nanosec, frame_id, names, off = _joint_state_head(data)
        position, off = _read_doubles(data, off)
        velocity, off = _read_doubles(data, off)
        effort, off = _read_doubles(data, off)
    except (_Malformed, struct.error, UnicodeDecodeError, IndexError):
        return JointState.deserialize(data)
    header = _new(Header, stamp=_new(Time, sec=sec, nanosec=nanosec), frame_id=frame_id)
    return _new(JointState, header=header, name=list(names), position=position, velocity=velocity, effort=effort)


class JointStateArrays(NamedTuple):
    """What a joint-state consumer of the 1 kHz loop reads of a ``sensor_msgs/JointState``: the
    stamp (s, ns), the names (a tuple; the same object while the names repeat) and the positions
    (rad or m) and velocities (rad/s or m/s) as read-only float64 arrays (effort and frame_id are
    not read)."""
    sec: int
    nanosec: int
    name: Tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray


_NO_VALUES = np.zeros(0)
_NO_VALUES.flags.writeable = False


def _read_array(data: bytes, off: int) -> Tuple[np.ndarray, int]:
    """sequence<float64> at payload ``off`` as a read-only array view of ``data``, new offset."""
    n, start, off = _doubles_at(data, off)
    return (np.frombuffer(data, '<f8', n, start) if n else _NO_VALUES), off


def decode_joint_state_arrays(data: bytes) -> JointStateArrays:
    """:class:`JointStateArrays` from XCDR1 bytes: the plain layout read in place (names cached by
    their bytes, the values as array views), anything else through ``JointState.deserialize``
    (which raises for a malformed sample); the values equal that message's."""
    try:
        data = bytes(data)
        sec, nanosec, _frame, names, off = _joint_state_head(data)
        position, off = _read_array(data, off)
        velocity, off = _read_array(data, off)
        _read_array(data, off)                  # effort: not read, but a truncated one is not the plain layout
    except (_Malformed, struct.error, UnicodeDecodeError, IndexError, ValueError):
        msg = JointState.deserialize(data)
        return JointStateArrays(int(msg.header.stamp.sec), int(msg.header.stamp.nanosec), tuple(msg.name),
                                np.asarray(msg.position, dtype=float), np.asarray(msg.velocity, dtype=float))
    return JointStateArrays(sec, nanosec, names, position, velocity)


def decode_float64_multi_array(data: bytes) -> Float64MultiArray:
    """Float64MultiArray from XCDR1 bytes, equal to ``Float64MultiArray.deserialize(data)``."""
    try:
        data = bytes(data)
        if data[:4] != _LE_HEADER:
            raise _Malformed
        (count,) = _U32.unpack_from(data, 4)
        if 12 * count > len(data):
            raise _Malformed
        off = 4
        dims = []
        for _ in range(count):
            label, off = _read_string(data, off)
            off += -off & 3
            size, stride = _DIM_TAIL.unpack_from(data, off + 4)
            off += 8
            dims.append(_new(MultiArrayDimension, label=label, size=size, stride=stride))
        off += -off & 3
        (data_offset,) = _U32.unpack_from(data, off + 4)
        off += 4
        values, off = _read_doubles(data, off)
    except (_Malformed, struct.error, UnicodeDecodeError, IndexError):
        return Float64MultiArray.deserialize(data)
    return _new(Float64MultiArray, layout=_new(MultiArrayLayout, dim=dims, data_offset=data_offset), data=values)


ENCODERS: Dict[type, Callable[[Any], bytes]] = {JointState: encode_joint_state,
                                                 Float64MultiArray: encode_float64_multi_array,
                                                 PoseStamped: encode_pose_stamped, WrenchStamped: encode_wrench_stamped,
                                                 MarkerArray: encode_marker_array,
                                                 DiagnosticArray: encode_diagnostic_array}
DECODERS: Dict[type, Callable[[bytes], Any]] = {JointState: decode_joint_state,
                                                 Float64MultiArray: decode_float64_multi_array}
