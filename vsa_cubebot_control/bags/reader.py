"""Reading rosbag2 MCAP bags, tolerant of truncation and corruption.

:class:`BagReader` opens a bare ``.mcap`` (also a killed recorder's ``.mcap.part``) or a rosbag2
bag directory (``metadata.yaml`` + ``.mcap`` files, as ``ros2 bag record`` writes). It parses the
MCAP records itself (struct over an mmap), so that damage never ends the read:

- Indexed mode (intact summary, CRC checked): every chunk is read at the offset its chunk index
  gives; a chunk that fails to decompress or fails its CRC is skipped, and its messages are
  counted as lost from its message-index records (or from the Statistics record), its time range
  from the chunk index.
- Sequential mode (no or damaged summary: truncated file, killed recorder): records are read in
  order; a damaged chunk is skipped (lost count from the message indexes that follow it); after
  framing damage the reader searches forward for the next chunk that decompresses with a valid
  CRC. A chunk cut off by truncation is decompressed as far as the bytes allow and its complete
  messages are kept; the rest of it is counted as lost by ESTIMATE (remaining bytes / mean message
  record size in that chunk; :attr:`ReadReport.lost_estimated`), with the time range up to the
  chunk's recorded end time.

After iterating :meth:`BagReader.messages`, :attr:`BagReader.report` says what was read and lost.
"""

import mmap
import struct
import zlib
from pathlib import Path
from typing import Any, Dict, Iterable, Iterator, List, NamedTuple, Optional, Set, Tuple, Union

import numpy as np
from mcap.records import Channel, ChunkIndex, Schema, Statistics

from ..errors import BagError
from .loss import ChunkStats, ReadReport
from .mcap_records import (CHUNK_HEAD, FOOTER, MAGIC, MAX_RECORD, MESSAGE, MESSAGE_DATA_OFFSET, OP_CHANNEL,
                           OP_CHUNK, OP_CHUNK_INDEX, OP_FOOTER, OP_MAX, OP_MESSAGE, OP_MESSAGE_INDEX, OP_SCHEMA,
                           OP_STATISTICS, RECORD, U32, U64, RecordDamage, decompress, parse_channel,
                           parse_chunk, parse_chunk_index, parse_schema, parse_statistics)
from .metadata import TopicInfo, resolve_bag, safe_qos
from .window import check_window  # noqa: F401 - re-exported for callers of the reader

__all__ = ['BagReader', 'BagMessage', 'TopicInfo', 'ReadReport', 'check_window']


class BagMessage(NamedTuple):
    """One message as stored: ``data`` is the CDR payload (with its 4-byte encapsulation header)."""

    topic: str
    ros_type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int


class MessageBlock(NamedTuple):
    """The messages of one chunk whose records are all messages of one channel with one length:
    ``log_ns`` (m,) int64, ``data`` (m, L) uint8, row k = message k's CDR payload."""

    topic: str
    ros_type: str
    log_ns: np.ndarray
    data: np.ndarray


class BagReader:
    """Read a bag: ``BagReader(path).messages(topics=...)``; see the module docstring."""

    def __init__(self, path: Union[str, Path]):
        self.path = Path(path)
        layout = resolve_bag(self.path)
        self._metadata_topics: Dict[str, TopicInfo] = layout.topics
        self.files = layout.files
        self.report = ReadReport()
        self._topics: Optional[Dict[str, TopicInfo]] = None

    # -- topics -----------------------------------------------------------------------------
    def topics(self) -> Dict[str, TopicInfo]:
        """Topic -> :class:`TopicInfo` (from summaries, or from a pass over the file)."""
        if self._topics is None:
            topics: Dict[str, TopicInfo] = {}
            for path in self.files:
                pf = _McapFile(path)
                try:
                    if not pf.read_summary() or not pf.channels:
                        for _ in pf.records(ReadReport(), set()):  # channels only
                            pass
                    pf.merge_topics(topics)
                finally:
                    pf.close()
            for name, meta in self._metadata_topics.items():
                info = topics.get(name)
                if info is None:
                    topics[name] = meta
                else:
                    info.qos = info.qos or meta.qos
                    info.type_hash = info.type_hash or meta.type_hash
                    if info.message_count is None:
                        info.message_count = meta.message_count
            self._topics = topics
        return dict(self._topics)

    # -- messages ---------------------------------------------------------------------------
    def messages(self, topics: Optional[Iterable[str]] = None,
                 start_ns: Optional[int] = None, end_ns: Optional[int] = None) -> Iterator[BagMessage]:
        """Messages in file order (which is receive order for recorded bags).

        ``topics``: only these (None = all); ``start_ns``/``end_ns``: log time window, inclusive.
        Resets and fills :attr:`report` (counts cover every topic, not only the selected ones).
        """
        wanted: Optional[Set[str]] = set(topics) if topics is not None else None
        windowed = start_ns is not None or end_ns is not None
        lo = start_ns if start_ns is not None else -1
        hi = end_ns if end_ns is not None else 1 << 64
        for batch in self._batches(wanted):
            for item in batch:
                if windowed and not lo <= item[2] <= hi:
                    continue
                yield BagMessage(*item)

    def collect(self, topics: Iterable[str], start_ns: Optional[int] = None,
                end_ns: Optional[int] = None) -> Dict[str, Tuple[List[int], List[bytes]]]:
        """Fast bulk read: topic -> (log times ns, CDR payloads) for ``topics`` (fills
        :attr:`report` like :meth:`messages`)."""
        wanted = set(topics)
        out: Dict[str, Tuple[List[int], List[bytes]]] = {t: ([], []) for t in wanted}
        lo = start_ns if start_ns is not None else -1
        hi = end_ns if end_ns is not None else 1 << 64
        for batch in self._batches(wanted):
            for topic, _, log_ns, _, data, _ in batch:
                if lo <= log_ns <= hi:
                    times, datas = out[topic]
                    times.append(log_ns)
                    datas.append(data)
        return out

    def collect_rows(self, topics: Iterable[str]) -> Dict[str, Tuple[np.ndarray, Union[np.ndarray, List[bytes]]]]:
        """Bulk read as arrays: topic -> (log times ns (n,) int64, payloads), the payloads an
        (n, L) uint8 array when every message of the topic has the same length L, else a list of
        bytes; in file order, :attr:`report` filled as by :meth:`messages`. A chunk that holds
        only equal-length messages of one channel (a recorder's steady stream) is sliced with
        numpy instead of walked record by record."""
        wanted = set(topics)
        parts: Dict[str, list] = {t: [] for t in wanted}
        for batch in self._batches(wanted, blocks=True):
            loose: Dict[str, Tuple[List[int], List[bytes]]] = {}
            for item in batch:
                if isinstance(item, MessageBlock):
                    parts[item.topic].append((item.log_ns, item.data))
                else:
                    if item[0] not in loose:
                        loose[item[0]] = ([], [])
                        parts[item[0]].append(loose[item[0]])
                    loose[item[0]][0].append(item[2])
                    loose[item[0]][1].append(item[4])
        out = {}
        for topic, pieces in parts.items():
            times = np.concatenate([np.asarray(t, dtype=np.int64) for t, _ in pieces]) if pieces \
                else np.zeros(0, dtype=np.int64)
            lengths = set()
            for _, d in pieces:
                lengths.update([d.shape[1]] if isinstance(d, np.ndarray) else map(len, d))
            if len(lengths) == 1:
                width = lengths.pop()
                out[topic] = (times, np.concatenate([
                    d if isinstance(d, np.ndarray) else np.frombuffer(b''.join(d), np.uint8).reshape(len(d), width)
                    for _, d in pieces]))
            else:
                out[topic] = (times, [x for _, d in pieces for x in (
                    [row.tobytes() for row in d] if isinstance(d, np.ndarray) else d)])
        return out

    def _batches(self, wanted: Optional[Set[str]], blocks: bool = False) -> Iterator[list]:
        """Record batches of every file in order, resetting and filling :attr:`report`;
        ``wanted``: topics to keep (None = all); ``blocks``: a batch may hold a
        :class:`MessageBlock` in place of its messages."""
        self.report = report = ReadReport()
        for path in self.files:
            pf = _McapFile(path)
            pf.blocks = blocks
            try:
                yield from pf.records(report, wanted)
            finally:
                pf.close()

    def decode(self, message: BagMessage) -> Any:
        """The message as this package's mirror type (needs the type to be known)."""
        # deferred: reading bags needs no middleware binding; decoding needs the mirrors (cyclonedds)
        from ..transport import messages as msgs
        return msgs.deserialize(message.ros_type, message.data)


class _McapFile:
    """One MCAP file, memory-mapped; schemas and channels as mcap's records, the summary's
    chunk indexes (sorted by offset) and Statistics when the summary is intact."""

    def __init__(self, path: Path):
        self.path = path
        self._file = open(path, 'rb')
        size = self._file.seek(0, 2)
        self.size = size
        if size < len(MAGIC):
            self._file.close()
            raise BagError(f'{path}: empty or too short to be an MCAP file ({size} bytes)')
        self._map = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        self.buf = memoryview(self._map)
        if bytes(self.buf[:8]) != MAGIC:
            self.close()
            raise BagError(f'{path}: not an MCAP file (bad magic)')
        self.schemas: Dict[int, Schema] = {}
        self.channels: Dict[int, Channel] = {}
        self.chunk_indexes: List[ChunkIndex] = []
        self.statistics: Optional[Statistics] = None
        self._resolved: Dict[int, Optional[Tuple[str, str]]] = {}
        self.verified: Set[int] = set()  # channel ids defined by a CRC-checked record (chunk or summary)
        self.used: Set[int] = set()      # channel ids of messages read
        self._seen_records = 0  # message records and their bytes in the chunks read so far
        self._seen_bytes = 0
        self.blocks = False      # whether _chunk_messages may give a MessageBlock (see _uniform_chunk)

    def close(self) -> None:
        try:
            self.buf.release()
            self._map.close()
        except (BufferError, ValueError):
            pass
        self._file.close()

    # -- summary ----------------------------------------------------------------------------
    def read_summary(self) -> bool:
        """Parse footer + summary if intact (CRC-checked); True when chunk indexes are usable."""
        buf, size = self.buf, self.size
        footer_at = size - 8 - FOOTER.size
        if footer_at < 8 or bytes(buf[size - 8:]) != MAGIC:
            return False
        op, length, summary_start, offsets_start, crc = FOOTER.unpack_from(buf, footer_at)
        if op != OP_FOOTER or length != 20 or summary_start == 0 or summary_start >= footer_at:
            return False
        if crc:
            calc = zlib.crc32(buf[summary_start:footer_at + 1 + 8 + 16])
            if calc != crc:
                return False
        pos = summary_start
        try:
            while pos + 9 <= footer_at:
                op, length = RECORD.unpack_from(buf, pos)
                body = buf[pos + 9:pos + 9 + length]
                if op == OP_SCHEMA:
                    schema = parse_schema(body)
                    self.schemas[schema.id] = schema
                elif op == OP_CHANNEL:
                    ch = parse_channel(body)
                    self.channels[ch.id] = ch
                    if crc:
                        self.verified.add(ch.id)
                elif op == OP_CHUNK_INDEX:
                    self.chunk_indexes.append(parse_chunk_index(body))
                elif op == OP_STATISTICS:
                    self.statistics = parse_statistics(body)
                pos += 9 + length
        except (struct.error, RecordDamage, UnicodeDecodeError):
            self.chunk_indexes.clear()
            return False
        self.chunk_indexes.sort(key=lambda ci: ci.chunk_start_offset)
        return bool(self.chunk_indexes)

    def merge_topics(self, topics: Dict[str, TopicInfo]) -> None:
        counts = self.statistics.channel_message_counts if self.statistics else None
        for cid, ch in self.channels.items():
            schema = self.schemas.get(ch.schema_id)
            info = topics.get(ch.topic)
            count = counts.get(cid, 0) if counts is not None else None
            if info is None:
                topics[ch.topic] = TopicInfo(
                    topic=ch.topic, ros_type=schema.name if schema else '',
                    schema_text=schema.data.decode('utf-8', 'replace') if schema else '',
                    qos=safe_qos(ch.metadata.get('offered_qos_profiles')),
                    type_hash=ch.metadata.get('topic_type_hash', ''), message_count=count,
                    encoding=ch.message_encoding)
            elif count is not None:
                info.message_count = (info.message_count or 0) + count

    # -- records ----------------------------------------------------------------------------
    def _resolve(self, cid: int) -> Optional[Tuple[str, str]]:
        hit = self._resolved.get(cid)
        if hit is None and cid in self.channels:
            ch = self.channels[cid]
            schema = self.schemas.get(ch.schema_id)
            hit = (ch.topic, schema.name if schema else '')
            self._resolved[cid] = hit
            self.used.add(cid)
        return hit

    def records(self, report: ReadReport, wanted: Optional[Set[str]]):
        """Yield batches (lists) of (topic, type, log_ns, pub_ns, data, seq), fill ``report``."""
        if self.read_summary():
            report.summary_used = True
            yield from self._indexed(report, wanted)
            return
        yield from self._sequential(report, wanted)
        for cid in sorted(self.used - self.verified):
            # only an unchecked copy (data section, damaged summary) named this channel: its
            # messages are intact (CRC-checked chunks) but their topic label cannot be confirmed
            ch = self.channels.get(cid)
            report.problems.append(f'{self.path.name}: channel {cid} ({ch.topic if ch else "?"}): '
                                   f'definition not confirmed by a CRC-checked record')

    def _chunk_messages(self, raw, wanted: Optional[Set[str]], stats: ChunkStats, out: list) -> None:
        """Append the wanted messages of decompressed chunk records to ``out`` and count them in
        ``stats`` (committed to the report by :meth:`_commit` once the chunk is known good). On
        damage the exception propagates with ``stats`` describing what was parsed before it."""
        if self.blocks and self._uniform_chunk(raw, wanted, stats, out):
            return
        pos, n = 0, len(raw)
        rec_unpack, msg_unpack = RECORD.unpack_from, MESSAGE.unpack_from
        data_at = MESSAGE_DATA_OFFSET
        resolved = self._resolved
        append = out.append
        count = nbytes = read = skipped = 0
        last = stats.last_time_ns
        tmin, tmax = stats.min_time_ns, stats.max_time_ns
        try:
            while pos + 9 <= n:
                op, length = rec_unpack(raw, pos)
                start = pos + 9
                end = start + length
                if end > n:
                    break
                if op == OP_MESSAGE:
                    cid, seq, last, pub_ns = msg_unpack(raw, start)
                    hit = resolved.get(cid) or self._resolve(cid)
                    count += 1
                    nbytes += 9 + length
                    if hit is None:
                        skipped += 1
                    else:
                        read += 1
                        if last < tmin:
                            tmin = last
                        if last > tmax:
                            tmax = last
                        if wanted is None or hit[0] in wanted:
                            append((hit[0], hit[1], last, pub_ns, raw[start + data_at:end], seq))
                elif op == OP_SCHEMA:  # inside a CRC-checked chunk: wins over unchecked copies
                    schema = parse_schema(raw[start:end])
                    if self.schemas.get(schema.id) != schema:
                        self.schemas[schema.id] = schema
                        self._resolved.clear()
                elif op == OP_CHANNEL:
                    ch = parse_channel(raw[start:end])
                    if self.channels.get(ch.id) != ch:
                        self.channels[ch.id] = ch
                        self._resolved.clear()
                    self.verified.add(ch.id)
                pos = end
        finally:
            stats.records += count
            stats.record_bytes += nbytes
            stats.last_time_ns = last
            stats.end_pos = pos
            stats.read += read
            stats.skipped += skipped
            stats.min_time_ns, stats.max_time_ns = tmin, tmax

    def _uniform_chunk(self, raw, wanted: Optional[Set[str]], stats: ChunkStats, out: list) -> bool:
        """:meth:`_chunk_messages` for a chunk of equal-length message records of one known
        channel, in numpy: appends one :class:`MessageBlock`, counts as the record walk does, and
        returns True; False (nothing done) for any other chunk."""
        n = len(raw)
        if n < 9 + MESSAGE.size:
            return False
        op, length = RECORD.unpack_from(raw, 0)
        size = 9 + length
        if op != OP_MESSAGE or length < MESSAGE.size or n % size:
            return False
        (cid,) = struct.unpack_from('<H', raw, 9)
        hit = self._resolved.get(cid) or self._resolve(cid)
        if hit is None:
            return False
        m = n // size
        rec = np.frombuffer(raw if isinstance(raw, bytes) else bytes(raw), dtype=np.uint8).reshape(m, size)
        head = rec[:, :11]                   # opcode, record length, channel id
        if not (head == head[0]).all():
            return False
        log_ns = rec[:, 15:23].copy().view('<u8').reshape(m).astype(np.int64)
        stats.records += m
        stats.record_bytes += n
        stats.last_time_ns = int(log_ns[-1])
        stats.end_pos = n
        stats.read += m
        stats.min_time_ns = min(stats.min_time_ns, int(log_ns.min()))
        stats.max_time_ns = max(stats.max_time_ns, int(log_ns.max()))
        if wanted is None or hit[0] in wanted:
            out.append(MessageBlock(hit[0], hit[1], log_ns, rec[:, 9 + MESSAGE_DATA_OFFSET:]))
        return True

    def _commit(self, report: ReadReport, stats: ChunkStats) -> None:
        """Count a chunk's messages (see :meth:`_chunk_messages`)."""
        self._seen_records += stats.records
        self._seen_bytes += stats.record_bytes
        report.add_read(stats)

    def _count_index_entries(self, offsets: Iterable[int]) -> Optional[int]:
        total = 0
        for off in offsets:
            try:
                op, length = RECORD.unpack_from(self.buf, off)
                if op != OP_MESSAGE_INDEX:
                    return None
                (n,) = U32.unpack_from(self.buf, off + 9 + 2)
                total += n // 16
            except struct.error:
                return None
        return total

    def _indexed(self, report: ReadReport, wanted):
        buf = self.buf
        read_before = report.messages_read + report.skipped_messages
        indexed_lost = 0
        for index in self.chunk_indexes:
            offset, clen = index.chunk_start_offset, index.chunk_length
            try:
                op, length = RECORD.unpack_from(buf, offset)
                if op != OP_CHUNK or 9 + length != clen or offset + clen > self.size:
                    raise RecordDamage('chunk index points at no chunk')
                chunk, complete = parse_chunk(buf[offset + 9:offset + clen], length)
                raw, _ = decompress(chunk, complete)
                stats, batch = ChunkStats(), []
                self._chunk_messages(raw, wanted, stats, batch)
                if stats.end_pos != len(raw):
                    raise RecordDamage('chunk records end early')
            except (RecordDamage, struct.error, UnicodeDecodeError) as exc:
                report.corrupt_chunks += 1
                report.problems.append(f'{self.path.name}: chunk at byte {offset}: {exc}')
                count = self._count_index_entries(index.message_index_offsets.values())
                if count is None:
                    count = 0
                indexed_lost += count
                report.add_lost(count, index.message_start_time, index.message_end_time)
                continue
            self._commit(report, stats)
            yield batch
        if self.statistics is not None:
            expected = self.statistics.message_count
            got = report.messages_read + report.skipped_messages - read_before
            missing = expected - got - indexed_lost
            if missing > 0:  # damage the indexes could not count
                report.messages_lost += missing

    def _sequential(self, report: ReadReport, wanted):
        buf, size = self.buf, self.size
        pos = 8
        pending_lost: Optional[Tuple[int, int]] = None  # damaged chunk awaiting its indexes
        pending_count = 0
        last_good_ns = 0
        while True:
            if pos + 9 > size:  # ran out of bytes before a footer
                report.truncated = True
                break
            op, length = RECORD.unpack_from(buf, pos)
            body_start = pos + 9
            if op == OP_MESSAGE_INDEX and pending_lost is not None:
                try:
                    (n,) = U32.unpack_from(buf, body_start + 2)
                    pending_count += n // 16
                except struct.error:
                    pass
                pos = body_start + length
                continue
            if pending_lost is not None:
                report.add_lost(pending_count, *pending_lost)
                pending_lost, pending_count = None, 0
            if op == 0 or op > OP_MAX or length > MAX_RECORD:
                report.problems.append(f'{self.path.name}: bad record at byte {pos}; resynchronising')
                nxt = self._resync(pos + 1)
                report.corrupt_chunks += 1
                end_ns = self._peek_chunk_start(nxt) if nxt is not None else None
                count = self._index_chain(pos + 1, nxt if nxt is not None else size)
                lost_end = end_ns if end_ns is not None else last_good_ns
                if count or lost_end > last_good_ns:
                    report.add_lost(count, last_good_ns, lost_end, estimated=(nxt is None))
                if nxt is None:
                    report.truncated = True
                    break
                pos = nxt
                continue
            available = size - body_start
            if length > available:
                report.truncated = True
                if op == OP_CHUNK and available >= CHUNK_HEAD.size + 4:
                    yield self._cut_chunk(buf[body_start:size], available, report, wanted)
                break
            body = buf[body_start:body_start + length]
            try:
                if op == OP_CHUNK:
                    chunk, complete = parse_chunk(body, length)
                    try:
                        raw, _ = decompress(chunk, complete)
                        stats, batch = ChunkStats(), []
                        self._chunk_messages(raw, wanted, stats, batch)
                    except (RecordDamage, struct.error, UnicodeDecodeError) as exc:
                        report.corrupt_chunks += 1
                        report.problems.append(f'{self.path.name}: chunk at byte {pos}: {exc}')
                        pending_lost, pending_count = (chunk.message_start_time, chunk.message_end_time), 0
                    else:
                        self._commit(report, stats)
                        if stats.records:
                            last_good_ns = max(last_good_ns, chunk.message_end_time)
                        yield batch
                elif op == OP_MESSAGE:
                    cid, seq, log_ns, pub_ns = MESSAGE.unpack_from(body, 0)
                    hit = self._resolve(cid)
                    if hit is None:
                        report.skipped_messages += 1
                    else:
                        report.messages_read += 1
                        report.first_time_ns = log_ns if report.first_time_ns is None else min(report.first_time_ns, log_ns)
                        report.last_time_ns = log_ns if report.last_time_ns is None else max(report.last_time_ns, log_ns)
                        if wanted is None or hit[0] in wanted:
                            yield [(hit[0], hit[1], log_ns, pub_ns, bytes(body[MESSAGE_DATA_OFFSET:]), seq)]
                elif op == OP_SCHEMA:
                    schema = parse_schema(body)
                    self.schemas.setdefault(schema.id, schema)
                    self._resolved.clear()
                elif op == OP_CHANNEL:
                    ch = parse_channel(body)
                    self.channels.setdefault(ch.id, ch)
                    self._resolved.clear()
                elif op == OP_STATISTICS:
                    self.statistics = parse_statistics(body, with_counts=False)
                elif op == OP_FOOTER:
                    break
            except (RecordDamage, struct.error, UnicodeDecodeError) as exc:
                report.problems.append(f'{self.path.name}: record at byte {pos}: {exc}')
            pos = body_start + length
        if pending_lost is not None:
            report.add_lost(pending_count, *pending_lost)
        if report.truncated:
            ends = [t for t in (report.last_time_ns, last_good_ns) if t]
            ends += [b for _, b in report.lost_ranges]
            report.truncated_after_ns = max(ends) if ends else 0

    def _index_chain(self, start: int, stop: int) -> int:
        """Messages listed by the message-index records of a damaged chunk found in
        [start, stop): the last chain of valid MessageIndex records ending exactly at ``stop``."""
        buf, raw = self.buf, self._map
        q = start
        while True:
            q = raw.find(bytes([OP_MESSAGE_INDEX]), q, stop)
            if q < 0:
                return 0
            total, r = 0, q
            try:
                while r < stop:
                    op, length = RECORD.unpack_from(buf, r)
                    if op != OP_MESSAGE_INDEX:
                        break
                    (n,) = U32.unpack_from(buf, r + 11)
                    if length != 6 + n or n % 16:
                        break
                    total += n // 16
                    r += 9 + length
            except struct.error:
                pass
            if r == stop and total:
                return total
            q += 1

    def _cut_chunk(self, body, available: int, report: ReadReport, wanted) -> list:
        """The last chunk of a truncated file: keep what decompresses, estimate the rest."""
        try:
            chunk, complete = parse_chunk(body, available)
        except (RecordDamage, struct.error):
            return []
        raw, _ = decompress(chunk, complete)
        stats, batch = ChunkStats(), []
        try:
            self._chunk_messages(raw, wanted, stats, batch)
        except (RecordDamage, struct.error, UnicodeDecodeError):
            pass  # keep the messages parsed before the damage
        self._commit(report, stats)
        remaining = max(0, chunk.uncompressed_size - stats.end_pos)
        count, size = ((stats.records, stats.record_bytes) if stats.records
                       else (self._seen_records, self._seen_bytes))
        if count:  # mean message record size in this chunk, else in the chunks before it
            estimate = int(round(remaining / (size / count)))
        else:
            estimate = max(1, remaining // 256) if remaining else 0
        lost_from = stats.last_time_ns if stats.records else chunk.message_start_time
        if remaining:
            report.add_lost(estimate, lost_from, chunk.message_end_time, estimated=True)
        return batch

    def _peek_chunk_start(self, pos: int) -> Optional[int]:
        try:
            return U64.unpack_from(self.buf, pos + 9)[0]
        except struct.error:
            return None

    def _resync(self, pos: int) -> Optional[int]:
        """Offset of the next chunk record at or after ``pos`` that validates, or None."""
        buf, size = self.buf, self.size
        raw = self._map
        marker = bytes([OP_CHUNK])
        while True:
            pos = raw.find(marker, pos)
            if pos < 0 or pos + 9 > size:
                return None
            try:
                op, length = RECORD.unpack_from(buf, pos)
                if 40 <= length <= size - pos - 9:
                    chunk, complete = parse_chunk(buf[pos + 9:pos + 9 + length], length)
                    if complete and chunk.message_start_time <= chunk.message_end_time:
                        decompress(chunk, complete)
                        return pos
            except (RecordDamage, struct.error, UnicodeDecodeError):
                pass
            pos += 1
