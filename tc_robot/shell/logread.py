"""Reading flight-recorder logs, finished or not, and recovering unfinished ones.

A file the daemon did not finish (kill -9, power cut, full disk) has no summary, indexes or footer.
The mcap SeekingReader fails on such a file and a NonSeekingReader in log-time order yields nothing
before it raises, so everything here scans records linearly, keeps what precedes the first damaged
record, and sorts by log time in memory.
"""

from __future__ import annotations

import base64
import bisect
import errno
import fcntl
import io
import json
import logging
import math
import mmap
import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any, NamedTuple

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

log = logging.getLogger("tc_robot.logread")

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_TAIL = 1 + 8 + 20 + len(MAGIC)  # opcode, record length, footer body, magic
PARTIAL_SUFFIX = ".partial"  # the original of a recovered file is kept as <name>.mcap.partial
_RECOVERING_SUFFIX = ".recovering"
# A corrupt length field must not make the reader allocate gigabytes on a Pi.
_RECORD_LIMIT = 512 * 2**20


class LogMessage(NamedTuple):
    topic: str
    log_time_ns: int
    payload: dict[str, Any]

    @property
    def t(self) -> float:
        t = self.payload.get("t")
        return float(t) if isinstance(t, int | float) else self.log_time_ns / 1e9


@dataclass
class LogScan:
    """Everything a linear scan found, in file order, and why it stopped early (None: clean end)."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    finished: bool = False
    error: str | None = None


def is_finished(path: str | Path) -> bool:
    """True if the file ends with a footer record and the closing magic (finish() completed)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            if size < len(MAGIC) + _FOOTER_TAIL:
                return False
            f.seek(size - _FOOTER_TAIL)
            tail = f.read(_FOOTER_TAIL)
    except OSError:
        return False
    return tail[0] == 0x02 and tail[1:9] == (20).to_bytes(8, "little") and tail[-len(MAGIC) :] == MAGIC


def scan(path: str | Path, topics: Iterable[str] | None = None) -> LogScan:
    """Linear scan of every record up to the end or the first damaged record."""
    wanted = set(topics) if topics is not None else None
    out = LogScan()
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, record_size_limit=_RECORD_LIMIT).records:
                if isinstance(record, Message):
                    ch = out.channels.get(record.channel_id)
                    if ch is None:
                        raise ValueError(f"message on unknown channel {record.channel_id}")
                    if wanted is None or ch.topic in wanted:
                        out.messages.append(record)
                elif isinstance(record, Schema):
                    out.schemas[record.id] = record
                elif isinstance(record, Channel):
                    out.channels[record.id] = record
                elif isinstance(record, Metadata):
                    out.metadata.append(record)
                elif isinstance(record, Footer):
                    out.finished = True
        except Exception as e:  # truncation shows up as EndOfFile, struct, zstd or CRC errors
            out.error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
    return out


def _decode(channel: Channel, data: bytes) -> dict[str, Any]:
    if channel.message_encoding == "json":
        value = json.loads(data)
        return value if isinstance(value, dict) else {"value": value}
    return {"raw": base64.b64encode(data).decode("ascii"), "encoding": channel.message_encoding}


def read_log(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
    """Messages in log-time order (stable for equal times) with JSON payloads decoded.

    Works on finished files (indexed read, skips chunks of other topics) and on unfinished or
    truncated ones (linear scan, everything before the damage)."""
    topic_list = list(topics) if topics is not None else None
    if is_finished(path):
        try:
            yield from _read_indexed(path, topic_list)
            return
        except _IndexedReadFailed:
            pass  # nothing was yielded yet: fall back to the linear scan
    s = scan(path, topic_list)
    msgs = sorted(s.messages, key=lambda m: m.log_time)
    for m in msgs:
        ch = s.channels[m.channel_id]
        yield LogMessage(ch.topic, m.log_time, _decode(ch, m.data))


class LogFollower:
    """A flight log followed while the daemon writes it.

    Each `poll` parses only the complete top-level records (opcode, u64 length, body) written
    since the last one, so a poll costs what was written since, not the whole growing file again,
    and returns their messages (chunks expanded) in file order. A record still being written is
    left for the next poll. A record that does not parse (a chunk that does not decompress, an
    inner length past its end, an opcode no tc-robot log has) is skipped, counted in `damaged`
    with its byte offset, and the next one is read: the framing says where it starts. A top-level
    length no writer makes leaves no framing to go on: the messages before it are returned, and
    the next poll raises ValueError naming its byte.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.offset = 0  # where the next unread record starts
        self.channels: dict[int, Channel] = {}
        self.damaged: list[str] = []  # "<path>: record at byte N: <why>", one per record skipped
        self._lost: str | None = None

    def poll(self, topics: Iterable[str] | None = None) -> list[LogMessage]:
        if self._lost is not None:
            raise ValueError(self._lost)
        wanted = set(topics) if topics is not None else None
        try:
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                data = f.read()
        except FileNotFoundError:
            return []  # not created yet
        q = len(MAGIC) if self.offset == 0 else 0
        if len(data) < q:
            return []
        if q and data[:q] != MAGIC:
            raise ValueError(f"{self.path}: not an MCAP file (no magic at byte 0)")
        out: list[LogMessage] = []
        while q + 9 <= len(data):
            op, n = data[q], int.from_bytes(data[q + 1 : q + 9], "little")
            if n > _RECORD_LIMIT:
                self._lost = f"{self.path}: record at byte {self.offset + q} claims {n} bytes"
                break
            if q + 9 + n > len(data):
                break  # still being written
            try:
                body = data[q + 9 : q + 9 + n]
                inner = _chunk_records(body)[3] if op == _OP_CHUNK else data[q : q + 9 + n]
                self._take(inner, wanted, out)
            except Exception as e:  # any parse error: this record is damaged
                self.damaged.append(f"{self.path}: record at byte {self.offset + q}: {type(e).__name__}: {e}")
            q += 9 + n
        self.offset += q
        return out

    def _take(self, records: bytes, wanted: set[str] | None, out: list[LogMessage]) -> None:
        """Channels and messages of a run of whole records (a chunk's, or one top-level record)."""
        for q, op, n in _inner_records(records):
            if not _OP_HEADER <= op <= _OP_DATA_END:  # ours writes no private (0x80+) records
                raise ValueError(f"opcode {op:#04x} at {q}")
            if op == _OP_CHANNEL:
                ch = Channel.read(ReadDataStream(io.BytesIO(records[q + 9 : q + 9 + n])))
                self.channels[ch.id] = ch
            elif op == _OP_MESSAGE:
                if n < 22:
                    raise ValueError(f"message record of {n} bytes at {q}")
                ch_id, _seq, log_time = struct.unpack_from("<HIQ", records, q + 9)
                ch = self.channels.get(ch_id)
                if ch is not None and (wanted is None or ch.topic in wanted):
                    out.append(LogMessage(ch.topic, log_time, _decode(ch, records[q + 9 + 22 : q + 9 + n])))


def _inner_records(data: bytes) -> Iterator[tuple[int, int, int]]:
    """(offset, opcode, body length) of each record of a run of whole records (a chunk's
    decompressed records); ValueError where one is cut short or overruns the run."""
    q, end = 0, len(data)
    while q < end:
        if q + 9 > end:
            raise ValueError(f"record header cut at {q} of {end}")
        op, n = data[q], struct.unpack_from("<Q", data, q + 1)[0]
        if q + 9 + n > end:
            raise ValueError(f"record of {n} bytes at {q} overruns its chunk ({end})")
        yield q, op, n
        q += 9 + n


class _IndexedReadFailed(Exception):
    pass


def _read_indexed(path: str | Path, topics: list[str] | None) -> Iterator[LogMessage]:
    """Ordered read of a finished file with bounded memory, chunk by chunk.

    The mcap SeekingReader orders through a per-message heap (~20 k msg/s here); this keeps a
    buffer of decoded messages and emits those older than the earliest start time of the chunks
    still to come (from the chunk index), which is exact and several times faster."""
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except Exception as e:
            raise _IndexedReadFailed(str(e)) from e
        if summary is None or not summary.chunk_indexes:
            raise _IndexedReadFailed("no chunk index")  # unchunked or empty: the linear scan does it
        channels = summary.channels
        wanted = None if topics is None else {cid for cid, ch in channels.items() if ch.topic in topics}
        chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        later_start = [math.inf] * (len(chunks) + 1)  # min start time of chunks k.. (suffix minimum)
        for k in range(len(chunks) - 1, -1, -1):
            later_start[k] = min(later_start[k + 1], chunks[k].message_start_time)
        buffer: list[tuple[int, int, int, bytes]] = []  # (log_time, arrival, channel, data)
        arrival = 0
        for k, ci in enumerate(chunks):
            if wanted is not None and ci.message_index_offsets and not wanted & set(ci.message_index_offsets):
                pass  # no wanted topic in this chunk; still move the watermark below
            else:
                f.seek(ci.chunk_start_offset)
                record = f.read(ci.chunk_length)
                for ch_id, log_time, data in _chunk_messages(record[9:]):
                    if wanted is None or ch_id in wanted:
                        buffer.append((log_time, arrival, ch_id, data))
                        arrival += 1
            if buffer:
                buffer.sort()  # nearly sorted already: timsort merges the runs
                cut = bisect.bisect_left(buffer, (later_start[k + 1],))
                for log_time, _a, ch_id, data in buffer[:cut]:
                    ch = channels[ch_id]
                    yield LogMessage(ch.topic, log_time, _decode(ch, data))
                del buffer[:cut]


def _chunk_messages(body: bytes) -> Iterator[tuple[int, int, bytes]]:
    """(channel id, log time, data) of every message record in a chunk record's body."""
    data = _chunk_records(body)[3]
    for q, op, length in _inner_records(data):
        if op == _OP_MESSAGE:
            ch_id, _seq, log_time = struct.unpack_from("<HIQ", data, q + 9)
            yield ch_id, log_time, data[q + 9 + 22 : q + 9 + length]


def _chunk_records(body: bytes) -> tuple[int, int, int, bytes]:
    """Start and end time, uncompressed size and the decompressed records of a chunk body."""
    t0, t1, usize, _crc, clen = struct.unpack_from("<QQQII", body, 0)
    p = 32
    compression = body[p : p + clen].decode()
    p += clen
    rlen = struct.unpack_from("<Q", body, p)[0]
    p += 8
    data = _decompress(compression, body[p : p + rlen], usize)
    if len(data) != usize or p + rlen != len(body):
        raise ValueError("chunk size mismatch")
    return t0, t1, usize, data


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """All metadata records by name (a later record of the same name wins)."""
    return {m.name: dict(m.metadata) for m in scan(path, topics=()).metadata}


# ---------------------------------------------------------------------------------------------
# recovery


def _locked_by_other(f: IO[bytes]) -> bool:
    """The recorder holds an exclusive flock on the file it writes; a live file must not be touched."""
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return True
        raise
    return False


def recover(path: str | Path, *, compression: str = "zstd") -> Path:
    """Rewrite an unfinished file into a finished, indexed one under the same name.

    The original is kept next to it as ``<name>.mcap.partial`` (a field log is evidence; the
    user deletes it). A finished file is returned untouched. The new file carries a ``recovered``
    metadata record saying how many messages were kept and why the scan stopped.

    Fast path: complete chunks are copied byte for byte and only the indexes are rebuilt (no
    per-message decoding); anything it does not expect falls back to decoding every record."""
    path = Path(path)
    if is_finished(path):
        return path
    tmp = path.with_name(path.name + _RECOVERING_SUFFIX)
    info = {
        "source": path.name,
        "original": path.name + PARTIAL_SUFFIX,
        "recovered_at_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    try:
        kept, stopped = _copy_chunks(path, tmp, info)
    except _NotChunked:
        kept, stopped = _rewrite(path, tmp, info, compression)
    os.replace(path, path.with_name(path.name + PARTIAL_SUFFIX))
    os.replace(tmp, path)
    _fsync_dir(path.parent)
    log.warning(
        "recovered unfinished log %s: %d messages kept (%s); original kept as %s",
        path,
        kept,
        stopped,
        path.name + PARTIAL_SUFFIX,
    )
    return path


def _rewrite(path: Path, tmp: Path, info: dict[str, str], compression: str) -> tuple[int, str]:
    """Slow path: decode every record of the readable prefix and write a new file."""
    s = scan(path)
    with open(tmp, "wb") as f:
        w = Writer(f, chunk_size=1024 * 1024, compression=_compression(compression))
        w.start(profile="", library="tc-robot recover")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for old_id, sc in s.schemas.items():
            schema_ids[old_id] = w.register_schema(sc.name, sc.encoding, sc.data)
        for old_id, ch in s.channels.items():
            channel_ids[old_id] = w.register_channel(
                ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), dict(ch.metadata)
            )
        for m in s.messages:
            w.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
        for md in s.metadata:
            w.add_metadata(md.name, dict(md.metadata))
        stopped = s.error or "end of file"
        w.add_metadata("recovered", {**info, "messages": str(len(s.messages)), "stopped_at": stopped})
        w.finish()
        f.flush()
        os.fsync(f.fileno())
    return len(s.messages), stopped


class _NotChunked(Exception):
    """The fast path met something it does not handle (the slow path will)."""


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise _NotChunked(f"compression {compression!r}")


_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MESSAGE_INDEX, _OP_METADATA, _OP_DATA_END = 0x06, 0x07, 0x0C, 0x0F


def _copy_chunks(path: Path, tmp: Path, info: dict[str, str]) -> tuple[int, str]:
    """Copy the header, every complete chunk (with freshly built message indexes) and every
    metadata record to tmp, then append DataEnd, a summary and the footer."""
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size < len(MAGIC) + 9:
            raise _NotChunked("too short")
        # mmap: a 256 MiB log need not be read into memory on a Pi.
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            return _copy_chunks_from(buf, tmp, info)


def _copy_chunks_from(buf: mmap.mmap, tmp: Path, info: dict[str, str]) -> tuple[int, str]:
    if buf[: len(MAGIC)] != MAGIC or buf[len(MAGIC)] != _OP_HEADER:
        raise _NotChunked("no MCAP magic and header")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    chunk_indexes: list[ChunkIndex] = []
    metadata_indexes: list[MetadataIndex] = []
    counts: dict[int, int] = {}
    t_start, t_end = None, 0
    stopped = "end of file"
    with open(tmp, "wb") as out:
        out.write(MAGIC)
        pos = len(MAGIC)
        while pos < len(buf):
            if pos + 9 > len(buf):
                stopped = f"truncated record header at byte {pos}"
                break
            op, length = buf[pos], struct.unpack_from("<Q", buf, pos + 1)[0]
            end = pos + 9 + length
            if end > len(buf):
                stopped = f"truncated record (opcode {op:#04x}) at byte {pos}"
                break
            body = buf[pos + 9 : end]  # a copy: no buffer export may outlive the mmap
            if op == _OP_HEADER and pos == len(MAGIC):
                out.write(buf[pos:end])
            elif op == _OP_CHUNK:
                try:
                    records, idx = _chunk(body, schemas, channels, counts)
                except _NotChunked:
                    raise
                except Exception as e:  # a damaged chunk ends the readable prefix
                    stopped = f"damaged chunk at byte {pos}: {e}"
                    break
                start = out.tell()
                out.write(buf[pos:end])
                mi_start = out.tell()
                offsets: dict[int, int] = {}
                for ch_id, entries in records.items():
                    offsets[ch_id] = out.tell()
                    packed = struct.pack(f"<{2 * len(entries)}Q", *(v for e in entries for v in e))
                    out.write(
                        struct.pack("<BQHI", _OP_MESSAGE_INDEX, 2 + 4 + len(packed), ch_id, len(packed))
                    )
                    out.write(packed)
                idx.chunk_start_offset, idx.chunk_length = start, end - pos
                idx.message_index_offsets, idx.message_index_length = offsets, out.tell() - mi_start
                chunk_indexes.append(idx)
                if records:
                    t_start = (
                        idx.message_start_time if t_start is None else min(t_start, idx.message_start_time)
                    )
                    t_end = max(t_end, idx.message_end_time)
            elif op == _OP_METADATA:
                name_len = struct.unpack_from("<I", body, 0)[0]
                name = body[4 : 4 + name_len].decode()
                metadata_indexes.append(MetadataIndex(offset=out.tell(), length=end - pos, name=name))
                out.write(buf[pos:end])
            elif op in (_OP_MESSAGE, _OP_SCHEMA, _OP_CHANNEL):
                raise _NotChunked("records outside chunks")
            elif op in (_OP_DATA_END, _OP_FOOTER):
                raise _NotChunked("a data end or footer record in an unfinished file")
            # Old message indexes are dropped (rebuilt above); anything else is skipped.
            pos = end
        kept = sum(counts.values())
        b = RecordBuilder()
        meta_offset = out.tell()
        Metadata(name="recovered", metadata={**info, "messages": str(kept), "stopped_at": stopped}).write(b)
        out.write(b.end())
        metadata_indexes.append(
            MetadataIndex(offset=meta_offset, length=out.tell() - meta_offset, name="recovered")
        )
        DataEnd(data_section_crc=0).write(b)
        out.write(b.end())
        _write_summary(out, schemas, channels, chunk_indexes, metadata_indexes, counts, t_start or 0, t_end)
        out.flush()
        os.fsync(out.fileno())
    return kept, stopped


def _chunk(body: bytes, schemas: dict, channels: dict, counts: dict) -> tuple[dict, ChunkIndex]:
    t0, t1, usize, data = _chunk_records(body)
    clen = struct.unpack_from("<I", body, 28)[0]
    compression = body[32 : 32 + clen].decode()
    rlen = struct.unpack_from("<Q", body, 32 + clen)[0]
    records: dict[int, list[tuple[int, int]]] = {}
    local: dict[int, int] = {}  # merged into counts only if the whole chunk is sound
    for q, op, length in _inner_records(data):
        if op == _OP_MESSAGE:
            ch_id, _seq, log_time = struct.unpack_from("<HIQ", data, q + 9)
            if ch_id not in channels:
                raise ValueError(f"message on unknown channel {ch_id}")
            records.setdefault(ch_id, []).append((log_time, q))
            local[ch_id] = local.get(ch_id, 0) + 1
        elif op == _OP_SCHEMA:
            sc = Schema.read(ReadDataStream(io.BytesIO(data[q + 9 : q + 9 + length])))
            schemas[sc.id] = sc
        elif op == _OP_CHANNEL:
            ch = Channel.read(ReadDataStream(io.BytesIO(data[q + 9 : q + 9 + length])))
            channels[ch.id] = ch
    for ch_id, k in local.items():
        counts[ch_id] = counts.get(ch_id, 0) + k
    idx = ChunkIndex(
        message_start_time=t0,
        message_end_time=t1,
        chunk_start_offset=0,
        chunk_length=0,
        message_index_offsets={},
        message_index_length=0,
        compression=compression,
        compressed_size=rlen,
        uncompressed_size=usize,
    )
    return records, idx


def _write_summary(out, schemas, channels, chunk_indexes, metadata_indexes, counts, t_start, t_end) -> None:
    summary_start = out.tell()
    b = RecordBuilder()
    offsets: list[SummaryOffset] = []

    def group(opcode: int, items: Iterable[Any]) -> None:
        start = b.count
        for item in items:
            item.write(b)
        offsets.append(
            SummaryOffset(
                group_opcode=opcode, group_start=summary_start + start, group_length=b.count - start
            )
        )

    group(Opcode.SCHEMA, schemas.values())
    group(Opcode.CHANNEL, channels.values())
    stats = Statistics(
        attachment_count=0,
        channel_count=len(channels),
        channel_message_counts=dict(counts),
        chunk_count=len(chunk_indexes),
        message_count=sum(counts.values()),
        message_end_time=t_end,
        message_start_time=t_start,
        metadata_count=len(metadata_indexes),
        schema_count=len(schemas),
    )
    group(Opcode.STATISTICS, [stats])
    group(Opcode.CHUNK_INDEX, chunk_indexes)
    group(Opcode.METADATA_INDEX, metadata_indexes)
    summary_offset_start = summary_start + b.count
    for off in offsets:
        off.write(b)
    out.write(b.end())
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=0).write(b)
    out.write(b.end())
    out.write(MAGIC)


def recover_dir(log_dir: str | Path, pattern: str = "*.mcap", *, compression: str = "zstd") -> list[Path]:
    """Recover every unfinished, unlocked ``pattern`` file in log_dir; returns the recovered paths.

    A file that cannot be recovered is logged and left as it is: recovery must never stop the
    daemon from starting (and stopping wheels)."""
    done: list[Path] = []
    for p in sorted(Path(log_dir).glob(pattern)):
        try:
            if is_finished(p):
                continue
            with open(p, "rb") as f:
                if _locked_by_other(f):
                    log.info("not recovering %s: another recorder is writing it", p)
                    continue
                done.append(recover(p, compression=compression))
        except Exception as e:
            log.error("could not recover %s: %s", p, e)
    for stale in Path(log_dir).glob("*" + _RECOVERING_SUFFIX):
        stale.unlink(missing_ok=True)  # leftovers of a recovery that was itself interrupted
    return done


def _compression(name: str) -> CompressionType:
    try:
        return {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[name]
    except KeyError:
        raise ValueError(f"compression must be zstd, lz4 or none, not {name!r}") from None


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
