"""Fast column extraction from CDR messages of the few types the analyses read.

Decoding 600,000 messages one by one into message objects takes far too long for the analysis
goal (10 s), so the analyses read the float fields they need straight out of the CDR bytes:
when every message of a series has the same length and the same bytes in its variable-length
prefix (frame_id, joint names), the fields sit at the same offsets in every message and numpy
slices them out of one joined buffer; otherwise a per-message ``struct`` parse is used.

CDR facts used (XCDR1, little-endian, offsets counted after the 4-byte encapsulation header):
``std_msgs/Header`` = int32 sec @0, uint32 nanosec @4, string frame_id (uint32 length incl. NUL
@8, chars @12); float64 fields align to 8; a sequence is a uint32 count (aligned 4) then its
elements.
"""

import struct
from dataclasses import dataclass
from typing import List, Sequence, Tuple

import numpy as np

from ..errors import BagError

_ENC = 4  # encapsulation header bytes
_U32 = struct.Struct('<I')


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) // n * n


def _after_header(data: bytes) -> int:
    """CDR offset (relative to the body) just after a std_msgs/Header."""
    (length,) = _U32.unpack_from(data, _ENC + 8)
    return 12 + length


def _stamps_of(arr: np.ndarray) -> np.ndarray:
    """Header stamps (ns) of equal-length messages stacked as an (N, L) uint8 array."""
    n = arr.shape[0]
    sec = arr[:, _ENC:_ENC + 4].copy().view('<i4').reshape(n).astype(np.int64)
    nsec = arr[:, _ENC + 4:_ENC + 8].copy().view('<u4').reshape(n).astype(np.int64)
    return sec * 1_000_000_000 + nsec


def header_stamps(datas: Sequence[bytes]) -> np.ndarray:
    """Header stamps (ns, int64) of stamped messages."""
    n = len(datas)
    out = np.empty(n, dtype=np.int64)
    if n == 0:
        return out
    lengths = {len(d) for d in datas}
    if len(lengths) == 1:
        return _stamps_of(np.frombuffer(b''.join(datas), dtype=np.uint8).reshape(n, -1))
    for k, d in enumerate(datas):
        sec, nsec = struct.unpack_from('<iI', d, _ENC)
        out[k] = sec * 1_000_000_000 + nsec
    return out


def stamped_floats(datas: Sequence[bytes], count: int) -> np.ndarray:
    """The ``count`` float64 fields right after the Header (PointStamped 3, PoseStamped 7,
    WrenchStamped 6) as an (N, count) array."""
    n = len(datas)
    if n == 0:
        return np.empty((0, count))
    lengths = {len(d) for d in datas}
    first = datas[0]
    off = _ENC + _align(_after_header(first), 8)
    if len(lengths) == 1 and len(first) >= off + 8 * count:
        arr = np.frombuffer(b''.join(datas), dtype=np.uint8).reshape(n, -1)
        frame = arr[:, _ENC + 8:off]
        if np.all(frame == frame[0]):
            return arr[:, off:off + 8 * count].copy().view('<f8').reshape(n, count)
    out = np.empty((n, count))
    fmt = struct.Struct('<%dd' % count)
    for k, d in enumerate(datas):
        try:
            out[k] = fmt.unpack_from(d, _ENC + _align(_after_header(d), 8))
        except struct.error:
            raise BagError(f'message {k} is too short for {count} float64 fields') from None
    return out


def bools(datas: Sequence[bytes]) -> np.ndarray:
    """``std_msgs/Bool`` data fields."""
    return np.array([d[_ENC] != 0 for d in datas], dtype=bool)


@dataclass
class JointStates:
    """Columns of a ``sensor_msgs/JointState`` series with one fixed name list."""

    stamps_ns: np.ndarray  # (N,)
    names: List[str]
    position: np.ndarray  # (N, J) rad (or m); NaN where a message had no value
    velocity: np.ndarray
    effort: np.ndarray
    fast: bool  # True when the numpy fixed-layout path was used


def _parse_joint_state(d: bytes) -> Tuple[List[str], List[Tuple[int, int]]]:
    """(names, [(offset, count)] of position/velocity/effort) for one message (absolute offsets)."""
    pos = _after_header(d)
    pos = _align(pos, 4)
    (n,) = _U32.unpack_from(d, _ENC + pos)
    pos += 4
    names = []
    for _ in range(n):
        pos = _align(pos, 4)
        (length,) = _U32.unpack_from(d, _ENC + pos)
        names.append(d[_ENC + pos + 4:_ENC + pos + 3 + length].decode('utf-8', 'replace'))
        pos += 4 + length
    arrays = []
    for _ in range(3):
        pos = _align(pos, 4)
        (count,) = _U32.unpack_from(d, _ENC + pos)
        pos += 4
        if count:
            pos = _align(pos, 8)
        arrays.append((_ENC + pos, count))
        pos += 8 * count
    if _ENC + pos > len(d):
        raise struct.error('joint state beyond message')
    return names, arrays


def joint_state_message(data: bytes) -> Tuple[int, List[str], List[float]]:
    """(stamp ns, names, positions) of one JointState message, straight from its CDR bytes (~30 us,
    a tenth of a full decode); :class:`BagError` if the bytes are too short."""
    try:
        names, arrays = _parse_joint_state(data)
        sec, nsec = struct.unpack_from('<iI', data, _ENC)
        off, count = arrays[0]
        positions = list(struct.unpack_from('<%dd' % count, data, off)) if count else []
    except struct.error:
        raise BagError('joint state message too short for its fields') from None
    return sec * 1_000_000_000 + nsec, names, positions


def tf_message(data: bytes) -> List[Tuple[int, str, str, Tuple[float, ...]]]:
    """The transforms of one tf2_msgs/TFMessage straight from its CDR bytes: (stamp ns, parent
    frame, child frame, (x, y, z, qx, qy, qz, qw)) each; :class:`BagError` if the bytes do not fit."""
    out = []
    try:
        (n,) = _U32.unpack_from(data, _ENC)
        if n > len(data):
            raise struct.error('count beyond message')
        pos = 4
        for _ in range(n):
            pos = _align(pos, 4)
            sec, nsec = struct.unpack_from('<iI', data, _ENC + pos)
            pos += 8
            names = []
            for _ in range(2):
                pos = _align(pos, 4)
                (length,) = _U32.unpack_from(data, _ENC + pos)
                if length < 1 or _ENC + pos + 4 + length > len(data):
                    raise struct.error('string beyond message')
                names.append(bytes(data[_ENC + pos + 4:_ENC + pos + 3 + length]).decode('utf-8', 'replace'))
                pos += 4 + length
            pos = _align(pos, 8)
            out.append((sec * 1_000_000_000 + nsec, names[0], names[1], _SEVEN_F64.unpack_from(data, _ENC + pos)))
            pos += 56
    except struct.error:
        raise BagError('TF message too short for its fields') from None
    return out


_SEVEN_F64 = struct.Struct('<7d')


def stamped_message(data: bytes, count: int) -> Tuple[int, Tuple[float, ...]]:
    """(stamp ns, the ``count`` float64 fields after the Header) of one stamped message."""
    try:
        sec, nsec = struct.unpack_from('<iI', data, _ENC)
        return sec * 1_000_000_000 + nsec, struct.unpack_from('<%dd' % count, data, _ENC + _align(_after_header(data), 8))
    except struct.error:
        raise BagError(f'stamped message too short for {count} float64 fields') from None


def joint_states(datas: Sequence[bytes]) -> JointStates:
    """Columns of JointState messages; the name list is the first message's (others matched by
    name; missing values are NaN)."""
    n = len(datas)
    if n == 0:
        empty = np.empty((0, 0))
        return JointStates(np.empty(0, np.int64), [], empty, empty, empty, True)
    names, arrays = _parse_joint_state(datas[0])
    j = len(names)
    lengths = {len(d) for d in datas}
    if len(lengths) == 1:
        arr = np.frombuffer(b''.join(datas), dtype=np.uint8).reshape(n, -1)
        stamps = _stamps_of(arr)
        prefix_end = arrays[0][0]
        prefix = arr[:, _ENC + 8:prefix_end]
        if np.all(prefix == prefix[0]):
            cols = []
            for off, count in arrays:
                if count == j:
                    cols.append(arr[:, off:off + 8 * j].copy().view('<f8').reshape(n, j))
                else:
                    cols.append(np.full((n, j), np.nan))
            return JointStates(stamps, names, cols[0], cols[1], cols[2], True)
    stamps = header_stamps(datas)
    index = {name: k for k, name in enumerate(names)}
    cols = [np.full((n, j), np.nan) for _ in range(3)]
    for row, d in enumerate(datas):
        try:
            these, arrs = _parse_joint_state(d)
        except struct.error:
            continue
        where = [index.get(name) for name in these]
        for c, (off, count) in enumerate(arrs):
            if count != len(these):
                continue
            values = struct.unpack_from('<%dd' % count, d, off)
            for k, v in zip(where, values):
                if k is not None:
                    cols[c][row, k] = v
    return JointStates(stamps, names, cols[0], cols[1], cols[2], False)


def float64_multi_array(data: bytes) -> np.ndarray:
    """The ``data`` of a std_msgs/Float64MultiArray."""
    pos = 0
    (dims,) = _U32.unpack_from(data, _ENC + pos)
    pos += 4
    for _ in range(dims):
        pos = _align(pos, 4)
        (length,) = _U32.unpack_from(data, _ENC + pos)
        pos = _align(pos + 4 + length, 4) + 8  # label, size, stride
    pos = _align(pos, 4) + 4  # data_offset
    (count,) = _U32.unpack_from(data, _ENC + pos)
    pos += 4
    if count:
        pos = _align(pos, 8)
    return np.array(struct.unpack_from('<%dd' % count, data, _ENC + pos))


def sample_times(stamps_ns: np.ndarray, log_ns: np.ndarray) -> np.ndarray:
    """Sample times (ns): the header stamps, unless they are all zero or not non-decreasing,
    then the log (receive) times."""
    if stamps_ns.size and np.any(stamps_ns != 0) and np.all(np.diff(stamps_ns) >= 0):
        return stamps_ns
    return np.asarray(log_ns, dtype=np.int64)
