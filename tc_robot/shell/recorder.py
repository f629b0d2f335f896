"""The MCAP flight recorder: JSON messages with JSON-schema schemas, crash-safe and rotating.

Crash safety: messages are collected in small chunks (64 KiB) and each chunk is written out and
flushed to the OS at least every ``flush_interval_s`` (on write(), and from the daemon's timer via
flush()), so a kill -9 loses only the messages of the last interval; the OS keeps what was flushed.
fdatasync runs at most once per ``fsync_interval_s`` so a power cut loses about that much more.
On start, any unfinished ``<prefix>-*.mcap`` in the directory (no footer, not locked by a live recorder) is
recovered first (see logread.recover: rewritten in place, original kept as ``.mcap.partial``).

write() never raises: a full disk or an unserialisable payload must not stop the daemon from
stopping the wheels. Failures are counted in ``stats.dropped`` and logged (rate-limited).
"""

from __future__ import annotations

import base64
import binascii
import fcntl
import itertools
import json
import logging
import math
import os
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any, Literal

import orjson
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import Writer

from tc_robot.core import foxglove
from tc_robot.shell.logread import _compression, recover_dir

log = logging.getLogger("tc_robot.recorder")


# ---------------------------------------------------------------------------------------------
# schemas per topic (docs/architecture.md, flight-recorder topics)


def _obj(title: str, props: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    return {
        "title": title,
        "type": "object",
        "properties": props,
        "required": required if required is not None else list(props),
    }


_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_POINTS = {"type": "array", "items": {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}}

TC_SCHEMAS: dict[str, dict[str, Any]] = {
    "tc_robot.Bytes": _obj(
        "tc_robot.Bytes", {"t": _NUM, "data": {"type": "string", "contentEncoding": "base64"}}
    ),
    "tc_robot.Timer": _obj("tc_robot.Timer", {"t": _NUM}),
    "tc_robot.Sensors": _obj(
        "tc_robot.Sensors",
        {"t": _NUM, "offset": _NUM, "packets": {"type": "object", "additionalProperties": _INT}},
        ["t", "packets"],
    ),
    "tc_robot.Tether": _obj(
        "tc_robot.Tether",
        {
            "t": _NUM,
            "seq": _INT,
            "payout_m": _NUM,
            "bearing_rad": {"type": ["number", "null"]},
            "status": _STR,
        },
        ["t", "payout_m"],
    ),
    "tc_robot.EkfState": _obj(
        "tc_robot.EkfState",
        {
            "t": _NUM,
            "x": _NUM,
            "y": _NUM,
            "theta": _NUM,
            "cov": {"type": "array", "items": {"type": "array", "items": _NUM}},
            "nis": {"type": ["number", "null"]},
            "gated": _BOOL,
            "rejected_total": _INT,
            "corner_reseeds": _INT,
        },
        ["t", "x", "y", "theta", "cov"],
    ),
    "tc_robot.Cable": _obj(
        "tc_robot.Cable", {"t": _NUM, "points": _POINTS, "length_m": _NUM}, ["t", "points"]
    ),
    "tc_robot.PlannerEvent": {
        **_obj("tc_robot.PlannerEvent", {"t": _NUM, "kind": _STR}),
        "additionalProperties": True,
    },
    "tc_robot.Motion": _obj(
        "tc_robot.Motion",
        {"t": _NUM, "right_mm_s": _NUM, "left_mm_s": _NUM, "reason": _STR},
        ["t", "right_mm_s", "left_mm_s"],
    ),
    "tc_robot.Status": _obj(
        "tc_robot.Status",
        {
            "t": _NUM,
            "coverage": _NUM,
            "cells_covered": _INT,
            "cells_known": _INT,
            "payout_m": {"type": ["number", "null"]},
            "sigma_xy_m": {"type": ["number", "null"]},
            "state": _STR,
        },
        ["t", "coverage"],
    ),
    "tc_robot.Referee": {**_obj("tc_robot.Referee", {"t": _NUM}, []), "additionalProperties": True},
}

_TOPIC_SCHEMA_NAMES: dict[str, str] = {
    "/oi/rx": "tc_robot.Bytes",
    "/tether/rx": "tc_robot.Bytes",
    "/oi/tx": "tc_robot.Bytes",
    "/clock/timer": "tc_robot.Timer",
    "/oi/sensors": "tc_robot.Sensors",
    "/tether/reading": "tc_robot.Tether",
    "/odom": "foxglove.PoseInFrame",
    "/ekf/pose": "foxglove.PoseInFrame",
    "/ekf/state": "tc_robot.EkfState",
    "/grid": "foxglove.Grid",
    "/scene": "foxglove.SceneUpdate",
    "/cable": "tc_robot.Cable",
    "/planner/event": "tc_robot.PlannerEvent",
    "/cmd/motion": "tc_robot.Motion",
    "/status": "tc_robot.Status",
    "/log": "foxglove.Log",
    "/truth/pose": "foxglove.PoseInFrame",
    "/truth/cable": "tc_robot.Cable",
    "/referee": "tc_robot.Referee",
    "/tf": "foxglove.FrameTransform",
}

_ALL_SCHEMAS = {**foxglove.SCHEMAS, **TC_SCHEMAS}
TOPIC_SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    topic: (name, _ALL_SCHEMAS[name]) for topic, name in _TOPIC_SCHEMA_NAMES.items()
}


def schema_for(topic: str) -> tuple[str, dict[str, Any]]:
    """The table's schema, or a permissive object schema named tc_robot.<Topic> (/a/b_c -> ABC)."""
    if topic in TOPIC_SCHEMAS:
        return TOPIC_SCHEMAS[topic]
    words = [w for part in topic.strip("/").split("/") for w in part.replace("-", "_").split("_") if w]
    name = "tc_robot." + ("".join(w[:1].upper() + w[1:] for w in words) or "Unnamed")
    return name, {"title": name, "type": "object", "additionalProperties": True}


# ---------------------------------------------------------------------------------------------
# JSON encoding


def _jsonable(o: Any) -> Any:
    # numpy scalars/arrays and tuples arrive from the core; avoid importing numpy here.
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "to_dict"):
        return o.to_dict()
    if isinstance(o, set | frozenset):
        return sorted(o)
    if isinstance(o, bytes):
        return base64.b64encode(o).decode("ascii")
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# orjson: about ten times json's C encoder on these small messages (the recorder's largest
# cost in a simulated run). Non-finite floats become null, which Foxglove accepts; int keys become
# strings as json makes them; dataclasses go through _jsonable (their to_dict), not orjson's own.
_ORJSON_OPTIONS = orjson.OPT_NON_STR_KEYS | orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_PASSTHROUGH_DATACLASS


def encode_json(payload: dict[str, Any]) -> bytes:
    """Compact JSON of a message payload; raises TypeError on what cannot be encoded (a cycle)."""
    return orjson.dumps(payload, default=_jsonable, option=_ORJSON_OPTIONS)


# ---------------------------------------------------------------------------------------------
# MCAP writing

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log/publish time
_MESSAGE_HEAD_BODY = _MESSAGE_HEAD.size - 9  # the record length counts what follows opcode+length


class _MessageIndex(MessageIndex):
    """A chunk's index of one channel, written with one pack for all its (time, offset) pairs."""

    def write(self, stream: RecordBuilder) -> None:
        n = len(self.records)
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(16 * n)
        stream.write(struct.pack(f"<{2 * n}Q", *itertools.chain.from_iterable(self.records)))
        stream.finish_record()


class _Writer(Writer):
    """mcap's Writer with a leaner add_message: the same bytes in a fraction of the time.

    mcap's generic path (a Message dataclass, six small writes and a seek back per record) was a
    fifth of a simulated run's time. This one only queues the message; the queue is written into
    the chunk in one pass (headers packed, one write, statistics and message index kept as mcap
    keeps them) when the chunk would be full (at the message where mcap would finish it), and
    before anything else touches the chunk (a schema, a channel, flush, finish). The queue lives
    in memory exactly as long as mcap's own chunk buffer would, so nothing changes for crash
    safety. It uses the Writer's private state, so it falls back to the stock add_message if that
    state is not there (another mcap version); tests/test_recorder.py checks both write the same
    file.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._stats = getattr(self, "_Writer__statistics", None)
        self._chunk = getattr(self, "_Writer__chunk_builder", None)
        self._chunk_size = getattr(self, "_Writer__chunk_size", None)
        self._finish_chunk = getattr(self, "_Writer__finalize_chunk", None)
        self._queue: list[tuple[int, int, bytes, int, int]] = []
        self._queue_end = 0  # the chunk's size with the queue written
        private = (self._stats, self._chunk, self._chunk_size, self._finish_chunk)
        chunk_state = ("record_writer", "message_indices", "num_messages", "message_start_time")
        if None in private or not all(hasattr(self._chunk, a) for a in chunk_state):
            self.add_message = super().add_message

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> bool:
        """True when the message finished a chunk (the file grew); mcap's own returns None."""
        q = self._queue
        if not q:
            self._queue_end = self._chunk.record_writer.count
        q.append((channel_id, log_time, data, publish_time, sequence))
        self._queue_end += _MESSAGE_HEAD.size + len(data)
        if self._queue_end > self._chunk_size:  # what mcap's __maybe_finalize_chunk tests
            self._write_queue()
            self._finish_chunk()
            return True
        return False

    def _write_queue(self) -> None:
        q = self._queue
        if not q:
            return
        self._queue = []
        st, cb = self._stats, self._chunk
        lo = min(m[1] for m in q)
        hi = max(m[1] for m in q)
        if st.message_count == 0 or lo < st.message_start_time:
            st.message_start_time = lo
        st.message_end_time = max(st.message_end_time, hi)
        st.message_count += len(q)
        if cb.num_messages == 0 or lo < cb.message_start_time:
            cb.message_start_time = lo
        cb.message_end_time = max(cb.message_end_time, hi)
        cb.num_messages += len(q)
        counts, indices = st.channel_message_counts, cb.message_indices
        rw = cb.record_writer
        offset = rw.count
        pack, head, body, opcode = _MESSAGE_HEAD.pack, _MESSAGE_HEAD.size, _MESSAGE_HEAD_BODY, Opcode.MESSAGE
        parts = []
        for channel_id, log_time, data, publish_time, sequence in q:
            counts[channel_id] += 1
            index = indices.get(channel_id)
            if index is None:
                index = indices[channel_id] = _MessageIndex(channel_id=channel_id, records=[])
            index.records.append((log_time, offset))
            parts.append(pack(opcode, body + len(data), channel_id, sequence, log_time, publish_time))
            parts.append(data)
            offset += head + len(data)
        rw.write(b"".join(parts))

    # Everything else that writes into the chunk or ends it takes the queue first.
    def register_schema(self, *args: Any, **kwargs: Any) -> int:
        self._write_queue()
        return super().register_schema(*args, **kwargs)

    def register_channel(self, *args: Any, **kwargs: Any) -> int:
        self._write_queue()
        return super().register_channel(*args, **kwargs)

    def flush(self) -> None:
        self._write_queue()
        super().flush()

    def finish(self) -> None:
        self._write_queue()
        super().finish()


# ---------------------------------------------------------------------------------------------


@dataclass
class RecorderStats:
    messages: int = 0  # messages handed to the MCAP writer
    bytes: int = 0  # bytes written to files (all files of this recorder)
    files: int = 0  # files opened
    dropped: int = 0  # messages lost to errors (encoding, disk) or written after close()


class FlightRecorder:
    """One recorder per daemon run; see the module docstring for the crash-safety policy."""

    REOPEN_BACKOFF_S = 5.0  # after a disk error, try a new file at most this often

    def __init__(
        self,
        log_dir: Path | str,
        *,
        prefix: str = "tc-robot",
        chunk_size: int = 64 * 1024,
        flush_interval_s: float = 0.5,
        rotate_bytes: int = 256 * 2**20,
        clock_ns: Callable[[], int] | None = None,
        compression: str = "zstd",
        fsync_interval_s: float | None = 1.0,
        recover_unfinished: bool | Literal["background"] = True,
    ) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.prefix = prefix
        self.chunk_size = chunk_size
        self.flush_interval_s = flush_interval_s
        self.rotate_bytes = rotate_bytes
        self.fsync_interval_s = fsync_interval_s
        # clock_ns is the daemon's clock (the one `t` comes from); it is used only to record the
        # wall-clock offset. Flushing runs on the real monotonic clock: crash loss is real time.
        self._clock_ns = clock_ns or time.monotonic_ns
        self._compression_name = compression
        self._compression = _compression(compression)
        self.stats = RecorderStats()
        # Recovery runs before our own file exists (so it is never a candidate). It copies whole
        # chunks (~300 k messages/s here: a 256 MiB file in ~25 s, a few times that on a Pi);
        # "background" runs it in a thread after our file is open and locked.
        self.recovered: list[Path] = []
        self.recovery_thread: threading.Thread | None = None
        if recover_unfinished == "background":
            self.recovery_thread = threading.Thread(
                target=lambda: self.recovered.extend(recover_dir(self.log_dir, f"{prefix}-*.mcap")),
                name="mcap-recovery",
                daemon=True,
            )
        elif recover_unfinished:
            self.recovered = recover_dir(self.log_dir, f"{prefix}-*.mcap")
        self._session = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
        self._n = 0
        self._metadata: dict[str, dict[str, str]] = {}  # repeated in every rotated file
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._path: Path | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._bytes_done = 0  # bytes of files already closed
        self._closed = False
        self._busy = False  # inside write()/flush(): a close() from a signal handler is deferred
        self._close_pending = False
        self._last_flush = time.monotonic()
        self._last_fsync = self._last_flush
        self._retry_at = 0.0
        self._last_error_log = -math.inf
        self._open()
        if self.recovery_thread is not None:
            self.recovery_thread.start()  # after _open(): our own file is locked, so it is skipped

    # -- public -----------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        assert self._path is not None
        return self._path

    @property
    def closed(self) -> bool:
        return self._closed

    def write(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        if self._closed:
            self.stats.dropped += 1
            return
        try:
            if "t" not in payload:
                payload = {"t": t, **payload}
            data = encode_json(payload)
        except Exception as e:
            self._drop(f"cannot encode a {topic} message", e)
            return
        self._add(topic, t, data)

    def write_bytes(self, topic: str, t: float, data: bytes) -> None:
        if self._closed:
            self.stats.dropped += 1
            return
        try:
            # Built by hand: faster than json.dumps for the commonest message (every rx chunk).
            b64 = binascii.b2a_base64(bytes(data), newline=False)  # base64.b64encode, one call less
            ft = float(t)
            if not math.isfinite(ft):
                raise ValueError(f"time {ft} is not finite")
            msg = b'{"t":%s,"data":"%s"}' % (repr(ft).encode(), b64)
        except Exception as e:
            self._drop(f"cannot encode a {topic} message", e)
            return
        self._add(topic, ft, msg)

    def metadata(self, name: str, values: dict[str, str]) -> None:
        clean = {str(k): str(v) for k, v in values.items()}
        self._metadata[name] = clean
        if self._closed or self._writer is None:
            return
        self._guarded(lambda: self._writer.add_metadata(name, clean), f"cannot write metadata {name!r}")

    def flush(self) -> None:
        """Finish the current chunk, hand it to the OS; fdatasync at most once per fsync interval."""
        if self._closed or self._busy:
            return
        self._busy = True
        try:
            self._flush_now()
        finally:
            self._busy = False
            if self._close_pending:
                self.close()

    def close(self) -> bool:
        """Write the summary, indexes and footer and close the file; idempotent. True when the
        file is closed on return.

        From a raw signal handler that interrupted write()/flush() it is deferred to the end of
        that call (finishing a half-built chunk would corrupt the file) and returns False; such a
        handler must then raise (sys.exit), not os._exit, so that write() unwinds and finishes.
        asyncio's loop.add_signal_handler never interrupts write(), so there it always closes."""
        if self._closed:
            return True
        if self._busy:
            self._close_pending = True
            return False
        self._closed = True
        self._busy = True
        try:
            self._finish_file()
        finally:
            self._busy = False
        return True

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals --------------------------------------------------------------------------

    def _add(self, topic: str, t: float, data: bytes) -> None:
        if self._writer is None and not self._reopen():
            self.stats.dropped += 1
            return
        self._busy = True
        try:
            w = self._writer
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._register(topic)
            ns = int(t * 1e9) if t > 0 else 0  # MCAP times are unsigned
            # The file grows only when a chunk is finished or flushed: only then can it need
            # rotating (tell() on every message was a few per cent of a simulated run).
            grew = w.add_message(ch, ns, data, ns) is not False
            self.stats.messages += 1
            now = time.monotonic()
            if now - self._last_flush >= self.flush_interval_s:
                self._flush_now(now)
                grew = True
            if grew and self._file is not None and self._file.tell() >= self.rotate_bytes:
                self._rotate()
        except Exception as e:
            self._drop(f"cannot write {topic}", e)
            self._abandon_file()
        finally:
            self._busy = False
            if self._close_pending:
                self.close()

    def _register(self, topic: str) -> int:
        name, schema = schema_for(topic)
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._writer.register_schema(name, SchemaEncoding.JSONSchema, json.dumps(schema).encode())
            self._schemas[name] = sid
        ch = self._writer.register_channel(topic, MessageEncoding.JSON, sid)
        self._channels[topic] = ch
        return ch

    def _flush_now(self, now: float | None = None) -> None:
        if self._writer is None:
            return
        now = time.monotonic() if now is None else now
        self._last_flush = now
        try:
            self._writer.flush()
            if self.fsync_interval_s is not None and now - self._last_fsync >= self.fsync_interval_s:
                self._last_fsync = now
                os.fdatasync(self._file.fileno())
            self.stats.bytes = self._bytes_done + self._file.tell()
        except Exception as e:
            self._drop("cannot flush the log", e, count=0)
            self._abandon_file()

    def _open(self) -> bool:
        n = self._n
        while True:
            path = self.log_dir / f"{self.prefix}-{self._session}-{n}.mcap"
            try:
                f = open(path, "xb")  # never clobber: a same-second restart takes the next n
                break
            except FileExistsError:
                n += 1
            except OSError as e:
                self._drop(f"cannot create a log file in {self.log_dir}", e, count=0)
                self._retry_at = time.monotonic() + self.REOPEN_BACKOFF_S
                return False
        self._n = n
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)  # keeps recover_dir() off it
            w = _Writer(f, chunk_size=self.chunk_size, compression=self._compression)
            w.start(profile="", library="tc-robot flight recorder")
            w.add_metadata("clock", self._clock_metadata())
            for name, values in self._metadata.items():
                w.add_metadata(name, values)
            w.flush()  # the header reaches the file at once
        except Exception as e:
            try:
                f.close()
            except OSError:
                pass
            path.unlink(missing_ok=True)  # a full disk must not fill the directory with stubs
            self._drop(f"cannot start {path}", e, count=0)
            self._retry_at = time.monotonic() + self.REOPEN_BACKOFF_S
            return False
        self._file, self._writer, self._path = f, w, path
        self._channels, self._schemas = {}, {}
        self.stats.files += 1
        log.info("flight recorder writing %s", path)
        return True

    def _clock_metadata(self) -> dict[str, str]:
        daemon_ns = self._clock_ns()
        wall_ns = time.time_ns()
        return {
            "log_time": "daemon clock, ns (message field t is the same clock in s)",
            "wall_minus_daemon_ns": str(wall_ns - daemon_ns),
            "daemon_ns_at_open": str(daemon_ns),
            "wall_utc_at_open": datetime.fromtimestamp(wall_ns / 1e9, UTC).isoformat(timespec="milliseconds"),
        }

    def _reopen(self) -> bool:
        if self._closed or time.monotonic() < self._retry_at:
            return False
        self._n += 1
        return self._open()

    def _rotate(self) -> None:
        self._finish_file()
        self._n += 1
        self._open()

    def _finish_file(self) -> None:
        w, f = self._writer, self._file
        self._writer = None
        if w is None or f is None:
            return
        try:
            w.finish()
            f.flush()
            os.fdatasync(f.fileno())
        except Exception as e:
            self._drop(f"cannot finish {self._path}", e, count=0)
        finally:
            self._close_file()

    def _abandon_file(self) -> None:
        """After a disk error the writer's state is unknown: leave the file unfinished (it is
        recovered on the next start) and try a fresh file after a back-off."""
        self._writer = None
        self._close_file()
        self._retry_at = time.monotonic() + self.REOPEN_BACKOFF_S

    def _close_file(self) -> None:
        f, self._file = self._file, None
        if f is None:
            return
        try:
            self._bytes_done += f.tell()
        except Exception:
            pass
        self.stats.bytes = self._bytes_done
        try:
            f.close()  # also drops the flock
        except Exception:
            pass

    def _guarded(self, fn: Callable[[], object], what: str) -> None:
        self._busy = True
        try:
            fn()
        except Exception as e:
            self._drop(what, e, count=0)
        finally:
            self._busy = False
            if self._close_pending:
                self.close()

    def _drop(self, what: str, err: BaseException, count: int = 1) -> None:
        self.stats.dropped += count
        now = time.monotonic()
        if now - self._last_error_log >= 10.0:  # a full disk must not flood the journal
            self._last_error_log = now
            log.error("flight recorder: %s: %s (%d dropped so far)", what, err, self.stats.dropped)


class RecorderLogHandler(logging.Handler):
    """Forwards Python log records to ``/log`` (foxglove.Log) at the daemon's clock ``clock()`` (s).

    The recorder's own messages are not forwarded: a failing disk must not recurse into write()."""

    def __init__(self, recorder: FlightRecorder, clock: Callable[[], float], level: int = logging.INFO):
        super().__init__(level)
        self.recorder = recorder
        self.clock = clock

    def emit(self, record: logging.LogRecord) -> None:
        if record.name.startswith(("tc_robot.recorder", "tc_robot.logread")):
            return
        try:
            t = self.clock()
            msg = foxglove.log(
                t,
                foxglove.python_log_level(record.levelno),
                record.getMessage(),
                record.name,
                record.pathname or "",
                record.lineno or 0,
            )
            self.recorder.write("/log", t, msg)
        except Exception:
            self.handleError(record)
