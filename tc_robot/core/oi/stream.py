"""Incremental parser for the robot's Stream (148) output, and the robot-side frame encoder.

A frame is `[19][N][id1][data1...][id2][data2...]...[checksum]`, N counting the bytes between
itself and the checksum (ids included); the low byte of the sum of every frame byte, header and
checksum included, is 0 (Create 2 spec; the Roomba 500 document's header-exclusive example is wrong).

19 also occurs inside data, so a candidate header is trusted only once the whole frame validates
(N, the id sequence, the checksum). After a rejected candidate the scan resumes at the next byte
inside the buffer, so a real frame that starts within a rejected one is never lost. Decisions are
made only when all the bytes they need are present, so results do not depend on chunking.

Stats: `frames` good frames; `bad_checksums` candidates whose structure was right but whose checksum
was not; `resyncs` rejected candidate headers (bad N, ids, sizes or checksum), after each of which
the parser rescans; `skipped_bytes` bytes that belong to no good frame. Every byte fed is in a good
frame, in `skipped_bytes`, or still `pending`.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

from tc_robot.core.oi import packets as P
from tc_robot.core.oi.frames import SensorFrame

HEADER = P.STREAM_HEADER
StreamFrame = SensorFrame  # the name docs/architecture.md uses


@dataclass(frozen=True, slots=True)
class ParserStats:
    frames: int
    bad_checksums: int
    resyncs: int
    skipped_bytes: int

    def to_dict(self) -> dict[str, int]:
        return {
            "frames": self.frames,
            "bad_checksums": self.bad_checksums,
            "resyncs": self.resyncs,
            "skipped_bytes": self.skipped_bytes,
        }


def frame_length(ids: Sequence[int]) -> int:
    """Bytes on the wire of one stream frame carrying `ids` (header, N, ids, data, checksum)."""
    return 3 + len(ids) + sum(P.packet_size(i) for i in ids)


@lru_cache(maxsize=1024)
def _packet_layout(packet_id: int) -> tuple[tuple[int, ...], struct.Struct]:
    members = P.expand((packet_id,))
    return members, struct.Struct(P.struct_format(members))


@lru_cache(maxsize=256)
def _frame_layout(ids: tuple[int, ...]) -> tuple[struct.Struct, tuple[int, ...], tuple[int, ...]]:
    """One struct for a whole frame (header, N, then id byte and data per packet, no checksum).

    The emulator encodes one frame every 15 ms of simulated time; packing the frame with one
    precompiled struct instead of one per packet is most of its encoding cost.
    """
    fmt = ">BB"
    members: list[int] = []
    for pid in ids:
        m, _ = _packet_layout(pid)
        fmt += "B" + P.struct_format(m)[1:]
        members.append(-1 - pid)  # a negative slot: the id byte itself
        members.extend(m)
    return struct.Struct(fmt), tuple(members), P.expand(ids)


def encode_stream_frame(ids: Sequence[int], values: Mapping[int, int]) -> bytes:
    """One stream frame as the robot sends it; `values` holds raw ints keyed by member packet id."""
    st, slots, _ = _frame_layout(tuple(ids))
    n = st.size - 2
    if n > 255:
        raise ValueError(f"ids: frame body of {n} bytes exceeds the 255 the N byte can express")
    try:
        args = [-1 - k if k < 0 else values[k] for k in slots]
    except KeyError as e:
        raise ValueError(f"values: no value for packet {e.args[0]}") from None
    try:
        out = st.pack(HEADER, n, *args)
    except struct.error:
        for k in slots:  # name the packet that does not fit
            if k >= 0:
                P.encode_value(k, values[k])
        raise
    return out + bytes(((-sum(out)) & 0xFF,))


class StreamParser:
    """Feed arbitrary chunks of robot output; get validated SensorFrames back.

    With `expected_ids` (what was requested with Stream, groups allowed) a frame must carry exactly
    that id sequence. Without it, every id must be in `known_ids` (default: every packet and group)
    and the sizes must add up to N.
    """

    def __init__(self, expected_ids: Sequence[int] | None = None, known_ids: Collection[int] | None = None):
        self._buf = bytearray()
        self._base = 0  # absolute offset of _buf[0]
        self._frames = 0
        self._bad = 0
        self._resyncs = 0
        self._skipped = 0
        self.expected_ids: tuple[int, ...] | None = None
        if expected_ids is not None:
            ids = tuple(expected_ids)
            if not ids:
                raise ValueError("expected_ids: empty (a stream frame carries at least one packet)")
            P.expand(ids)  # validates
            length = frame_length(ids)
            if length - 3 > 255:
                raise ValueError(f"expected_ids: frame body of {length - 3} bytes does not fit N")
            self.expected_ids = ids
            self._len = length
            self._n = length - 3
            # Fixed bytes (header, N, ids) as an int mask/template: one big-int compare per frame.
            fixed = [(0, HEADER), (1, self._n)]
            fmt = ">xx"
            pos = 2
            for pid in ids:
                fixed.append((pos, pid))
                fmt += "x" + P.struct_format((pid,))[1:]
                pos += 1 + P.packet_size(pid)
            fmt += "x"
            self._mask = sum(0xFF << 8 * (length - 1 - p) for p, _ in fixed)
            self._template = sum(b << 8 * (length - 1 - p) for p, b in fixed)
            self._struct = struct.Struct(fmt)
            self._members = P.expand(ids)
            self._known: frozenset[int] = frozenset(ids)
        else:
            known = frozenset(P.ALL_IDS if known_ids is None else known_ids)
            unknown = sorted(i for i in known if i not in P.ALL_IDS)
            if unknown:
                raise ValueError(f"known_ids: unknown sensor packets {unknown}")
            self._known = known
            self._sizes = {i: P.packet_size(i) for i in known}

    @property
    def stats(self) -> ParserStats:
        return ParserStats(self._frames, self._bad, self._resyncs, self._skipped)

    @property
    def pending(self) -> int:
        """Bytes held back because they may start a frame that has not fully arrived."""
        return len(self._buf)

    @property
    def offset(self) -> int:
        """Total bytes fed so far."""
        return self._base + len(self._buf)

    def feed(self, data: bytes, t: float = 0.0) -> list[SensorFrame]:
        self._buf += data
        return self._scan(t, final=False)

    def finish(self, t: float = 0.0) -> list[SensorFrame]:
        """End of input (a capture file's end): settle the held-back bytes as if no more will come.

        A candidate that cannot complete is rejected and the scan goes on inside it, so frames
        after a false header near the end are still found; what is left counts as skipped.
        """
        return self._scan(t, final=True)

    def _scan(self, t: float, final: bool) -> list[SensorFrame]:
        buf = self._buf
        if self.expected_ids is not None:
            frames, pos = self._scan_expected(buf, t, final)
        else:
            frames, pos = self._scan_known(buf, t, final)
        if pos:
            del buf[:pos]
            self._base += pos
        return frames

    def _scan_expected(self, buf: bytearray, t: float, final: bool) -> tuple[list[SensorFrame], int]:
        frames: list[SensorFrame] = []
        end = len(buf)
        length, n = self._len, self._n
        mask, template = self._mask, self._template
        unpack, members = self._struct.unpack, self._members
        base = self._base
        pos = 0
        while True:
            i = buf.find(HEADER, pos)
            if i < 0:
                self._skipped += end - pos
                return frames, end
            self._skipped += i - pos
            pos = i
            avail = end - i
            if avail < 2:
                if final:
                    self._reject(False)
                    pos = i + 1
                    continue
                return frames, pos
            if buf[i + 1] != n:
                self._reject(False)
                pos = i + 1
                continue
            if avail < length:
                # Reject early on the bytes already here, so a false header does not hold
                # back the real frames behind it; otherwise wait for the rest.
                shift = 8 * (length - avail)
                if final or int.from_bytes(buf[i:end], "big") & (mask >> shift) != template >> shift:
                    self._reject(False)
                    pos = i + 1
                    continue
                return frames, pos
            seg = bytes(buf[i : i + length])
            if int.from_bytes(seg, "big") & mask != template:
                self._reject(False)
                pos = i + 1
                continue
            if sum(seg) & 0xFF:
                self._reject(True)
                pos = i + 1
                continue
            frames.append(SensorFrame(dict(zip(members, unpack(seg), strict=True)), t, base + i))
            self._frames += 1
            pos = i + length

    def _scan_known(self, buf: bytearray, t: float, final: bool) -> tuple[list[SensorFrame], int]:
        frames: list[SensorFrame] = []
        end = len(buf)
        sizes = self._sizes
        base = self._base
        pos = 0
        while True:
            i = buf.find(HEADER, pos)
            if i < 0:
                self._skipped += end - pos
                return frames, end
            self._skipped += i - pos
            pos = i
            if end - i < 2:
                if final:
                    self._reject(False)
                    pos = i + 1
                    continue
                return frames, pos
            n = buf[i + 1]
            if n < 2:  # at least one id and one data byte
                self._reject(False)
                pos = i + 1
                continue
            length = n + 3
            stop = i + n + 2  # index of the checksum byte
            # Walk the ids as far as the bytes go: an unknown id or an overshoot rejects early.
            ids: list[int] = []
            j = i + 2
            lim = min(stop, end)
            while j < lim:
                size = sizes.get(buf[j])
                if size is None:
                    break
                ids.append(buf[j])
                j += 1 + size
            if (j < lim) or j > stop or (j < stop and (final or end >= stop)):
                self._reject(False)
                pos = i + 1
                continue
            if end - i < length:
                if final:
                    self._reject(False)
                    pos = i + 1
                    continue
                return frames, pos
            seg = bytes(buf[i : i + length])
            if sum(seg) & 0xFF:
                self._reject(True)
                pos = i + 1
                continue
            values: dict[int, int] = {}
            j = 2
            for pid in ids:
                members, st = _packet_layout(pid)
                values.update(zip(members, st.unpack_from(seg, j + 1), strict=True))
                j += 1 + st.size
            frames.append(SensorFrame(values, t, base + i))
            self._frames += 1
            pos = i + length

    def _reject(self, bad_checksum: bool) -> None:
        # The candidate header byte itself is skipped; the scan resumes right after it.
        self._resyncs += 1
        self._skipped += 1
        if bad_checksum:
            self._bad += 1
