"""Bags to CSV, one file per topic, columns flattened as PlotJuggler names them.

``export_csv(path, out_dir)`` writes ``<out_dir>/<topic with / as __>.csv`` per topic of a known
type. Column names: the topic, then the field path with ``/`` between nested fields and ``[k]``
for array elements (``/joint_states/position[2]``, ``/vsa_cube_sim/pen_tip/point/x``); a
``builtin_interfaces/Time`` or ``Duration`` field is one column in seconds
(``/joint_states/header/stamp``), as PlotJuggler shows it. A unit from ``units`` (topic ->
{field path with dots: unit}, e.g. msg_docs' tables) follows the name in brackets:
``/joint_states/position[2] [rad]``.

The first column, ``time [s]``, is sim time in seconds: the log time when the bag was recorded
on sim time; in a bag logged on the system clock that holds ``/clock``, each log time mapped to
sim time through the recorded ``/clock`` messages (linear between them); else the log time.
:attr:`ExportResult.time_source` says which.

Speed: the reader slices chunks of equal-length messages straight into an (N, L) byte array
(:meth:`~.reader.BagReader.collect_rows`). When every message of a topic has the same length and
the same variable-length parts (sequence lengths, strings), the field offsets of the first
message hold for all and numpy slices the columns out of that array, ``BLOCK_ROWS`` rows at a
time; otherwise (or with ``fast=False``) each message is walked. Both paths format numbers with
:mod:`.csv_format`, whose text of a value depends on the value alone, so they write the same
bytes. Damaged bags export what can be read; the read report
(:class:`~.loss.ReadReport`) says what was lost. Each file is written to a temporary name and
renamed.
"""

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ..errors import InputError
from ..output_files import atomic_output
from ..transport import messages as msgs
from . import csv_format as cf
from .info import log_clock
from .loss import ReadReport
from .reader import BagReader
from .replay import select_topics
from .window import check_window

_ENC = 4
_TIME_TYPES = ('builtin_interfaces/msg/Time', 'builtin_interfaces/msg/Duration')
#: primitive -> (numpy dtype, size = alignment)
_PRIMITIVES = {'bool': ('?', 1), 'byte': ('u1', 1), 'char': ('u1', 1), 'uint8': ('u1', 1), 'int8': ('i1', 1),
               'int16': ('<i2', 2), 'uint16': ('<u2', 2), 'int32': ('<i4', 4), 'uint32': ('<u4', 4),
               'int64': ('<i8', 8), 'uint64': ('<u8', 8), 'float32': ('<f4', 4), 'float64': ('<f8', 8)}


@dataclass
class Leaf:
    """One column of a flattened message: ``kind`` = numpy dtype, ``'time'`` or ``'string'``."""

    path: str
    kind: str
    offset: int  # absolute byte offset in the payload
    text: str = ''


@dataclass
class TopicExport:
    topic: str
    file: str
    messages: int
    columns: int
    fast: bool
    problems: List[str] = field(default_factory=list)


@dataclass
class ExportResult:
    topics: List[TopicExport]
    skipped: Dict[str, str]
    report: ReadReport
    time_source: str


def _align(pos: int, n: int) -> int:
    return (pos + n - 1) // n * n


def flatten(ros_type: str, data: bytes) -> Tuple[List[Leaf], List[Tuple[int, int]], int]:
    """(leaves, structural byte spans (offset, length) that fix the layout, end offset) of one
    CDR payload of ``ros_type``. Raises ``struct.error`` / ``IndexError`` / ``ValueError`` on a
    payload that does not fit the type."""
    leaves: List[Leaf] = []
    spans: List[Tuple[int, int]] = []
    u32 = struct.Struct('<I').unpack_from

    def walk(type_name: str, pos: int, prefix: str) -> int:
        for f in msgs.info(type_name).fields:
            name = prefix + f.name
            if f.array is None:
                count, indexed = 1, False
            elif f.array[0] == 'fixed':
                count, indexed = f.array[1], True
            else:
                pos = _align(pos, 4)
                (count,) = u32(data, _ENC + pos)
                spans.append((_ENC + pos, 4))
                pos += 4
                indexed = True
                if count > len(data):
                    raise ValueError(f'{name}: sequence length {count} beyond the message')
            for k in range(count):
                here = f'{name}[{k}]' if indexed else name
                if f.base in _TIME_TYPES:
                    pos = _align(pos, 4)
                    leaves.append(Leaf(here, 'time', _ENC + pos))
                    pos += 8
                elif '/' in f.base:
                    pos = walk(f.base, pos, here + '/')
                elif f.base == 'string':
                    pos = _align(pos, 4)
                    (n,) = u32(data, _ENC + pos)
                    if _ENC + pos + 4 + n > len(data):
                        raise ValueError(f'{here}: string beyond the message')
                    spans.append((_ENC + pos, 4 + n))
                    text = bytes(data[_ENC + pos + 4:_ENC + pos + 3 + n]).decode('utf-8', 'replace')
                    leaves.append(Leaf(here, 'string', _ENC + pos, text))
                    pos += 4 + n
                else:
                    dtype, size = _PRIMITIVES[f.base]
                    pos = _align(pos, size)
                    leaves.append(Leaf(here, dtype, _ENC + pos))
                    pos += size
        return pos

    end = _ENC + walk(ros_type, 0, '')
    if end > len(data):
        raise ValueError('message shorter than its fields')
    return leaves, spans, end


def _unit(units: Mapping[str, str], path: str) -> str:
    """The unit of the longest documented field path that ``path`` (slashes, [k]) falls under."""
    plain = path.replace('/', '.')
    while '[' in plain:
        a = plain.index('[')
        plain = plain[:a] + plain[plain.index(']', a) + 1:]
    best, unit = -1, ''
    for doc, value in units.items():
        if (plain == doc or plain.startswith(doc + '.')) and len(doc) > best and value:
            best, unit = len(doc), value
    return unit


def _header(topic: str, ros_type: str, paths: Sequence[str], units: Mapping[str, str]) -> bytes:
    names = ['time [s]']
    for path in paths:
        unit = _unit(units, path) or ('s' if _is_time_path(ros_type, path) else '')
        name = f'{topic}/{path}' + (f' [{unit}]' if unit else '')
        names.append(cf._quote(name))
    return (','.join(names) + '\n').encode('utf-8')


#: rows formatted at a time on the fast path (bounds memory and keeps a block's bytes in cache)
BLOCK_ROWS = 16384


def _fast_layout(ros_type: str, datas: Union[np.ndarray, Sequence[bytes]]
                 ) -> Optional[Tuple[List[Leaf], np.ndarray]]:
    """(leaves, (n, L) uint8 payloads) when the first message's layout holds for every message
    (same length, same sequence lengths and strings), else None. ``datas``: an (n, L) uint8
    array or a list of bytes."""
    if isinstance(datas, np.ndarray):
        arr = datas
    else:
        if len(set(map(len, datas))) != 1:
            return None
        arr = np.frombuffer(b''.join(datas), dtype=np.uint8).reshape(len(datas), len(datas[0]))
    try:
        leaves, spans, _ = flatten(ros_type, arr[0].tobytes())
    except (struct.error, IndexError, ValueError, KeyError):
        return None
    merged: List[List[int]] = []     # adjacent spans as one range: one comparison each
    for offset, length in sorted(spans):
        if merged and offset <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], offset + length)
        else:
            merged.append([offset, offset + length])
    for a, b in merged:
        if not (arr[:, a:b] == arr[0, a:b]).all():
            return None
    return leaves, arr


def _runs(leaves: Sequence[Leaf]) -> List[Tuple[str, int, int, List[Leaf]]]:
    """Leaves grouped into runs of one kind at consecutive offsets (a fixed array or a sequence of
    numbers is one run): (kind, first offset, count, leaves)."""
    runs: List[Tuple[str, int, int, List[Leaf]]] = []
    for leaf in leaves:
        if leaf.kind not in ('string', 'time') and runs and runs[-1][0] == leaf.kind:
            kind, start, count, members = runs[-1]
            if start + count * np.dtype(kind).itemsize == leaf.offset:
                runs[-1] = (kind, start, count + 1, members + [leaf])
                continue
        runs.append((leaf.kind, leaf.offset, 1, [leaf]))
    return runs


def _fast_cells(leaves: Sequence[Leaf], arr: np.ndarray) -> List[cf.Cell]:
    """The cells of the leaves' columns of (m, L) payload rows ``arr``; a run of k numbers that
    all vary is formatted as one column of m * k values, its cell holding the k columns and the
    commas between them."""
    m = arr.shape[0]
    cells = []
    for kind, offset, count, members in _runs(leaves):
        if kind == 'string':
            cells.append(cf.constant_cell(members[0].text, m))
        elif kind == 'time':
            stamp = np.ascontiguousarray(arr[:, offset:offset + 8])
            sec = stamp[:, :4].copy().view('<i4').reshape(m).astype(np.int64)
            nsec = stamp[:, 4:].copy().view('<u4').reshape(m).astype(np.int64)
            cells.append(cf.time_cell(sec * 1_000_000_000 + nsec))
        else:
            size = np.dtype(kind).itemsize
            values = np.ascontiguousarray(arr[:, offset:offset + count * size]).view(kind).reshape(m, count)
            if count > 1 and m > 1 and not (values == values[0]).all(axis=0).any():
                cells.append(cf.joined_cells(cf.number_cell(values.reshape(-1)), m, count))
            else:
                cells.extend(cf.number_cell(values[:, j]) for j in range(count))
    return cells


def _slow_columns(ros_type: str, datas: Sequence[bytes], problems: List[str]
                  ) -> Tuple[List[str], List[cf.Cell], np.ndarray]:
    """Columns by walking each message (varying layouts); the union of fields in first-seen
    order, empty where a message lacks one; also the mask of messages that decoded. Each
    column's values are formatted together by :mod:`.csv_format` (a value prints as it does on
    the fast path)."""
    columns: Dict[str, Tuple[str, List[int], list]] = {}   # path -> (kind, rows, values)
    ok = np.ones(len(datas), dtype=bool)
    bad = row = 0
    u32 = struct.Struct('<iI').unpack_from
    for k, data in enumerate(datas):
        try:
            leaves, _, _ = flatten(ros_type, data)
        except (struct.error, IndexError, ValueError, KeyError, UnicodeDecodeError):
            ok[k] = False
            bad += 1
            continue
        for leaf in leaves:
            column = columns.get(leaf.path)
            if column is None:
                column = columns[leaf.path] = (leaf.kind, [], [])
            column[1].append(row)
            if leaf.kind == 'string':
                column[2].append(leaf.text)
            elif leaf.kind == 'time':
                sec, nsec = u32(data, leaf.offset)
                column[2].append(sec * 1_000_000_000 + nsec)
            else:
                column[2].append(np.frombuffer(data, dtype=leaf.kind, count=1, offset=leaf.offset)[0])
        row += 1
    if bad:
        problems.append(f'{bad} malformed message(s) skipped (the CDR does not decode as {ros_type})')
    cells = []
    for kind, rows, values in columns.values():
        if kind == 'string':
            cell = cf.text_cell(values)
        elif kind == 'time':
            cell = cf.time_cell(np.array(values, dtype=np.int64))
        else:
            cell = cf.number_cell(np.array(values, dtype=kind))
        full = np.full((row, cell.shape[1]), cf.PAD, dtype=np.uint8)   # empty where a message lacks the field
        full[rows] = cell
        cells.append(full)
    return list(columns), cells, ok


def _is_time_path(ros_type: str, path: str) -> bool:
    """Whether a flattened path of ``ros_type`` is a Time/Duration field (printed in s)."""
    type_name = ros_type
    parts = path.split('/')
    for k, part in enumerate(parts):
        name = part.split('[')[0]
        spec = next((f for f in msgs.info(type_name).fields if f.name == name), None)
        if spec is None:
            return False
        if spec.base in _TIME_TYPES:
            return k == len(parts) - 1
        type_name = spec.base
    return False


def _sim_time_ns(log_ns: np.ndarray, clock: Optional[Tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    if clock is None:
        return log_ns
    clock_log, clock_sim = clock
    return np.rint(np.interp(log_ns.astype(np.float64), clock_log, clock_sim)).astype(np.int64)


def export_csv(path: Any, out_dir: Any, *, topics: Optional[Sequence[str]] = None,
               start_s: Optional[float] = None, end_s: Optional[float] = None,
               units: Optional[Mapping[str, Mapping[str, str]]] = None, progress=None,
               fast: bool = True) -> ExportResult:
    """Write one CSV per topic of the bag at ``path`` into ``out_dir`` (created); see module
    docstring. ``topics``: names or regexes (None = all); ``start_s``/``end_s``: window in s
    from the bag's first message; ``fast=False`` walks every message (the general path, which
    writes the same bytes). :class:`InputError` for a bad window, topic or directory."""
    check_window(start_s, end_s)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError('--csv', str(out), 'a directory (or a name that does not exist yet), not a file')
    reader = BagReader(path)
    info = reader.topics()
    chosen = select_topics(sorted(info), topics) or sorted(info)
    known = set(msgs.all_types())
    skipped = {t: f'unknown type {info[t].ros_type}' for t in chosen if info[t].ros_type not in known}
    wanted = [t for t in chosen if t not in skipped]
    needed = set(wanted) | ({'/clock'} if '/clock' in info else set())
    series = reader.collect_rows(needed)
    report = reader.report
    first_ns = report.first_time_ns or 0
    lo = None if start_s is None else first_ns + int(start_s * 1e9)
    hi = None if end_s is None else first_ns + int(end_s * 1e9)
    clock_kind = log_clock(report.first_time_ns, info)
    clock_map = None
    time_source = {'sim': 'log time (sim time: recorded with use_sim_time)',
                   'ros': 'log time (ROS time)', 'system': 'log time (system clock)',
                   'unknown': 'log time'}[clock_kind]
    if clock_kind == 'system' and len(series.get('/clock', ([], []))[0]):
        times, datas = series['/clock']
        values = []
        for data in datas:
            try:
                sec, nsec = struct.unpack_from('<iI', bytes(data[_ENC:_ENC + 8]))
                values.append(sec * 1_000_000_000 + nsec)
            except struct.error:
                values.append(np.nan)
        keep = np.isfinite(np.array(values, dtype=np.float64))
        if keep.sum() >= 1:
            clock_map = (np.array(times, dtype=np.float64)[keep], np.array(values, dtype=np.float64)[keep])
            time_source = 'sim time from the recorded /clock (log times mapped)'
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError('--csv', str(out), f'a directory that can be created ({exc.strerror})') from None
    exports = []
    for topic in wanted:
        times, datas = series.get(topic, ([], []))
        log_ns = np.array(times, dtype=np.int64)
        if lo is not None or hi is not None:
            inside = np.ones(log_ns.size, dtype=bool)
            if lo is not None:
                inside &= log_ns >= lo
            if hi is not None:
                inside &= log_ns <= hi
            log_ns = log_ns[inside]
            datas = datas[inside] if isinstance(datas, np.ndarray) else [d for d, keep in zip(datas, inside) if keep]
        file = out / (topic.strip('/').replace('/', '__') + '.csv')
        entry = TopicExport(topic, str(file), len(datas), 0, True)
        exports.append(entry)
        if not len(datas):
            entry.problems.append('no readable message')
            continue
        ros_type = info[topic].ros_type
        layout = _fast_layout(ros_type, datas) if fast else None
        if layout is not None:
            leaves, arr = layout
            paths = [leaf.path for leaf in leaves]
            sim_ns = _sim_time_ns(log_ns, clock_map)
            blocks = ([cf.time_cell(sim_ns[lo:lo + BLOCK_ROWS])] + _fast_cells(leaves, arr[lo:lo + BLOCK_ROWS])
                      for lo in range(0, len(arr), BLOCK_ROWS))
        else:
            entry.fast = False
            if isinstance(datas, np.ndarray):
                datas = [row.tobytes() for row in datas]
            paths, cells, ok = _slow_columns(ros_type, datas, entry.problems)
            log_ns = log_ns[ok]
            entry.messages = int(ok.sum())
            blocks = iter([[cf.time_cell(_sim_time_ns(log_ns, clock_map))] + cells])
        entry.columns = len(paths) + 1
        def write(tmp: str, header: bytes = _header(topic, ros_type, paths, (units or {}).get(topic, {})),
                  blocks=blocks) -> None:
            with open(tmp, 'wb') as fh:
                fh.write(header)
                for cells in blocks:
                    cf.write_rows(fh, cells)
        atomic_output(file, write)
        if progress is not None:
            progress(entry)
    return ExportResult(exports, skipped, report, time_source)
