"""The tether reel's line protocol (reel -> host), sans-I/O.

One ASCII line per reading, sent at the profile's tether.rate_hz::

    $TETH,<seq>,<payout_ticks>,<bearing_ticks>,<status>*<XX>\r\n

- seq: 0-65535, +1 per line, wrapping to 0 (gaps tell the host it lost lines).
- payout_ticks: non-negative int, cable paid out from the reel (tether.ticks_per_metre).
- bearing_ticks: int in [0, ticks_per_rev) from the swivel encoder at the base, or empty when the
  reel has no swivel encoder.
- status: OK; OVER (over-tension: the cable is at its full length and holds the robot); FAULT.
- XX: XOR of every byte between '$' and '*', two upper-case hex digits (NMEA style).

The parser takes arbitrary chunks, skips garbage, counts bad checksums and malformed lines, and
never raises. A bare "\\n" terminator is accepted as well as "\\r\\n".
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import reduce
from operator import xor

STATUSES = ("OK", "OVER", "FAULT")
TALKER = b"TETH"
MAX_LINE = 64  # longest valid line is about 40 bytes; longer means a lost terminator


@dataclass(frozen=True, slots=True)
class TetherReading:
    seq: int
    payout_ticks: int
    bearing_ticks: int | None
    status: str
    t: float = 0.0


@dataclass(frozen=True, slots=True)
class TetherStats:
    good: int
    bad_checksums: int
    malformed: int
    skipped_bytes: int


def checksum(body: bytes) -> int:
    return reduce(xor, body, 0)


def encode_tether_line(reading: TetherReading, ticks_per_rev: int | None = None) -> bytes:
    """The reel's line for `reading`; ValueError naming the field when a value is out of range."""
    if not 0 <= reading.seq <= 0xFFFF:
        raise ValueError(f"seq: {reading.seq} out of range 0..65535")
    if reading.payout_ticks < 0:
        raise ValueError(f"payout_ticks: {reading.payout_ticks} is negative")
    if reading.bearing_ticks is not None:
        if reading.bearing_ticks < 0 or (ticks_per_rev and reading.bearing_ticks >= ticks_per_rev):
            raise ValueError(f"bearing_ticks: {reading.bearing_ticks} out of range 0..{ticks_per_rev}")
    if reading.status not in STATUSES:
        raise ValueError(f"status: {reading.status!r} is not one of {STATUSES}")
    bearing = "" if reading.bearing_ticks is None else str(int(reading.bearing_ticks))
    body = f"TETH,{int(reading.seq)},{int(reading.payout_ticks)},{bearing},{reading.status}".encode("ascii")
    return b"$" + body + b"*" + f"{checksum(body):02X}".encode("ascii") + b"\r\n"


encode_line = encode_tether_line  # the name docs/architecture.md uses


def _int(field: bytes) -> int | None:
    # Only plain decimal digits: int() would also take "+1", " 1" and "1_0".
    return int(field) if field.isdigit() and len(field) <= 10 else None


class TetherParser:
    def __init__(self, ticks_per_rev: int | None = None) -> None:
        self.ticks_per_rev = ticks_per_rev or None
        self._buf = bytearray()
        self._good = 0
        self._bad = 0
        self._malformed = 0
        self._skipped = 0

    @property
    def stats(self) -> TetherStats:
        return TetherStats(self._good, self._bad, self._malformed, self._skipped)

    def feed(self, data: bytes, t: float = 0.0) -> list[TetherReading]:
        buf = self._buf
        buf += data
        out: list[TetherReading] = []
        pos = 0
        end = len(buf)
        while True:
            i = buf.find(b"$", pos)
            if i < 0:
                self._skipped += end - pos
                pos = end
                break
            self._skipped += i - pos
            pos = i
            nl = buf.find(b"\n", i + 1, i + 1 + MAX_LINE)
            nxt = buf.find(b"$", i + 1, nl if nl >= 0 else min(end, i + 1 + MAX_LINE))
            if nxt >= 0:
                # A new line started before this one ended: this one lost its tail.
                self._malformed += 1
                self._skipped += nxt - i
                pos = nxt
                continue
            if nl < 0:
                if end - i > MAX_LINE:
                    self._malformed += 1
                    self._skipped += 1
                    pos = i + 1
                    continue
                break  # wait for the rest of the line
            line = bytes(buf[i + 1 : nl])
            pos = nl + 1
            reading = self._parse(line, t)
            if reading is None:
                self._skipped += nl + 1 - i
            else:
                out.append(reading)
                self._good += 1
        if pos:
            del buf[:pos]
        return out

    def _parse(self, line: bytes, t: float) -> TetherReading | None:
        if line.endswith(b"\r"):
            line = line[:-1]
        star = line.rfind(b"*")
        if star < 0 or len(line) - star != 3:
            self._malformed += 1
            return None
        body, xx = line[:star], line[star + 1 :]
        want = int(xx, 16) if all(c in b"0123456789ABCDEFabcdef" for c in xx) else -1
        if want < 0:
            self._malformed += 1
            return None
        if checksum(body) != want:
            self._bad += 1
            return None
        fields = body.split(b",")
        if len(fields) != 5 or fields[0] != TALKER:
            self._malformed += 1
            return None
        seq, payout = _int(fields[1]), _int(fields[2])
        bearing = None if fields[3] == b"" else _int(fields[3])
        status = fields[4].decode("ascii", "replace")
        if (
            seq is None
            or seq > 0xFFFF
            or payout is None
            or (fields[3] != b"" and bearing is None)
            or (bearing is not None and self.ticks_per_rev is not None and bearing >= self.ticks_per_rev)
            or status not in STATUSES
        ):
            self._malformed += 1
            return None
        return TetherReading(seq, payout, bearing, status, t)


def seq_gap(new: int, old: int) -> int:
    """Lines lost between two sequence numbers (0 when consecutive), across the 65535 wrap."""
    return ((new - old) & 0xFFFF) - 1
