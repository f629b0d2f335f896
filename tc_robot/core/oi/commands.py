"""Open Interface command encoders (range-checked) and the opcode table.

Every encoder returns the exact bytes to write and raises ValueError naming the argument when a value
is out of range; nothing is clamped or wrapped, because a wrapped velocity is a robot driving the
wrong way. Multi-byte values are 16-bit two's complement, big-endian.

`OPCODES` is the Create 2 / Roomba 500-800 table ("v3"); `OPCODES_V2` is Create 1's, which keeps
the Create 1-only scripting opcodes and where 136 (Demo) takes one data byte.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

from tc_robot.core.oi.packets import ALL_IDS


@dataclass(frozen=True, slots=True)
class OpcodeSpec:
    opcode: int
    name: str
    data_len: int | None  # data bytes after the opcode; None = variable (see command_length)


def _table(rows: list[tuple[int, str, int | None]]) -> Mapping[int, OpcodeSpec]:
    return MappingProxyType({op: OpcodeSpec(op, name, n) for op, name, n in rows})


_V3_ROWS: list[tuple[int, str, int | None]] = [
    (7, "reset", 0),
    (128, "start", 0),
    (129, "baud", 1),
    (130, "control", 0),
    (131, "safe", 0),
    (132, "full", 0),
    (133, "power", 0),
    (134, "spot", 0),
    (135, "clean", 0),
    (136, "max", 0),
    (137, "drive", 4),
    (138, "motors", 1),
    (139, "leds", 3),
    (140, "song", None),  # [number][length N][note, duration] * N
    (141, "play", 1),
    (142, "sensors", 1),
    (143, "seek_dock", 0),
    (144, "pwm_motors", 3),
    (145, "drive_direct", 4),
    (146, "drive_pwm", 4),
    (148, "stream", None),  # [N][ids] * N
    (149, "query_list", None),  # [N][ids] * N
    (150, "pause_resume_stream", 1),
    (162, "scheduling_leds", 2),
    (163, "digit_leds_raw", 4),
    (164, "digit_leds_ascii", 4),
    (165, "buttons", 1),
    (167, "schedule", 15),
    (168, "set_day_time", 3),
    (173, "stop", 0),
]

_V2_ROWS: list[tuple[int, str, int | None]] = [
    (128, "start", 0),
    (129, "baud", 1),
    (130, "control", 0),
    (131, "safe", 0),
    (132, "full", 0),
    (134, "spot", 0),  # "Spot" demo on Create 1
    (135, "clean", 0),  # "Cover" demo
    (136, "demo", 1),  # Create 1: Demo [-1..9]; Create 2 "Max" takes no data
    (137, "drive", 4),
    (138, "low_side_drivers", 1),
    (139, "leds", 3),
    (140, "song", None),
    (141, "play", 1),
    (142, "sensors", 1),
    (143, "cover_and_dock", 0),
    (144, "pwm_low_side_drivers", 3),
    (145, "drive_direct", 4),
    (147, "digital_outputs", 1),
    (148, "stream", None),
    (149, "query_list", None),
    (150, "pause_resume_stream", 1),
    (151, "send_ir", 1),
    (152, "script", None),  # [N][N bytes]
    (153, "play_script", 0),
    (154, "show_script", 0),
    (155, "wait_time", 1),
    (156, "wait_distance", 2),
    (157, "wait_angle", 2),
    (158, "wait_event", 1),
]

OPCODES: Mapping[int, OpcodeSpec] = _table(_V3_ROWS)
OPCODES_V2: Mapping[int, OpcodeSpec] = _table(_V2_ROWS)


def opcode_table(protocol: str) -> Mapping[int, OpcodeSpec]:
    """The opcode table of a protocol generation ("v2" = Create 1, "v3" = Create 2 / Roomba)."""
    if protocol == "v3":
        return OPCODES
    if protocol == "v2":
        return OPCODES_V2
    raise ValueError(f"protocol: expected 'v2' or 'v3', got {protocol!r}")


def command_length(data: bytes, protocol: str = "v3") -> int | None:
    """Full length in bytes of the command that starts `data` (opcode included).

    Returns None when more bytes are needed to know the length (a variable command whose count byte
    has not arrived), and -1 when data[0] is not an opcode of `protocol` (the robot ignores it).
    """
    if not data:
        return None
    spec = opcode_table(protocol).get(data[0])
    if spec is None:
        return -1
    if spec.data_len is not None:
        return 1 + spec.data_len
    op = data[0]
    if op == 140:  # [140][number][N] then N (note, duration) pairs
        return None if len(data) < 3 else 3 + 2 * data[2]
    # Stream, Query List, Script: [op][N] then N bytes
    return None if len(data) < 2 else 2 + data[1]


BAUD_CODES: Mapping[int, int] = MappingProxyType(
    dict(enumerate((300, 600, 1200, 2400, 4800, 9600, 14400, 19200, 28800, 38400, 57600, 115200)))
)
_BAUD_BY_RATE = {rate: code for code, rate in BAUD_CODES.items()}

# Drive radius specials (spec p13).
STRAIGHT = 32768  # 0x8000; 32767 is also accepted as straight
SPIN_CW = -1
SPIN_CCW = 1

MAX_VELOCITY_MM_S = 500
MAX_RADIUS_MM = 2000
MAX_PWM = 255


def _check(name: str, value: int, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        try:
            as_int = int(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected an integer, got {value!r}") from None
        if as_int != value:
            raise ValueError(f"{name}: expected an integer, got {value!r}")
        value = as_int
    if not lo <= value <= hi:
        raise ValueError(f"{name}: {value} out of range {lo}..{hi}")
    return value


def _s16(value: int) -> bytes:
    return struct.pack(">h", value)


def start() -> bytes:
    return b"\x80"


def safe() -> bytes:
    return b"\x83"


def full() -> bytes:
    return b"\x84"


def control() -> bytes:
    """Create 1's Control; behaves exactly like Safe on Create 2."""
    return b"\x82"


def stop() -> bytes:
    """Create 2: stop all streams, OI to Off (not on Create 1 / Roomba 500)."""
    return b"\xad"


def reset() -> bytes:
    """Create 2: as if the battery were re-inserted; the boot banner carries the firmware version."""
    return b"\x07"


def power() -> bytes:
    return b"\x85"


def spot() -> bytes:
    return b"\x86"


def clean() -> bytes:
    return b"\x87"


def max_clean() -> bytes:
    return b"\x88"


def seek_dock() -> bytes:
    return b"\x8f"


def baud(rate_or_code: int) -> bytes:
    """Baud (129): accepts a code 0-11 or one of the rates in BAUD_CODES. Wait 100 ms afterwards."""
    value = _check("rate_or_code", rate_or_code, 0, 115200)
    if value in BAUD_CODES:
        code = value
    elif value in _BAUD_BY_RATE:
        code = _BAUD_BY_RATE[value]
    else:
        raise ValueError(f"rate_or_code: {value} is neither a baud code 0-11 nor a supported rate")
    return bytes((129, code))


def drive(velocity_mm_s: int, radius_mm: int) -> bytes:
    """Drive (137): mean wheel velocity and turn radius; positive radius with positive velocity turns left."""
    v = _check("velocity_mm_s", velocity_mm_s, -MAX_VELOCITY_MM_S, MAX_VELOCITY_MM_S)
    if radius_mm in (STRAIGHT, 32767):
        return bytes((137,)) + _s16(v) + struct.pack(">H", radius_mm)
    r = _check("radius_mm", radius_mm, -MAX_RADIUS_MM, MAX_RADIUS_MM)
    return bytes((137,)) + _s16(v) + _s16(r)


def drive_direct(right_mm_s: int, left_mm_s: int) -> bytes:
    """Drive Direct (145): RIGHT wheel first on the wire, then left."""
    r = _check("right_mm_s", right_mm_s, -MAX_VELOCITY_MM_S, MAX_VELOCITY_MM_S)
    l_ = _check("left_mm_s", left_mm_s, -MAX_VELOCITY_MM_S, MAX_VELOCITY_MM_S)
    return bytes((145,)) + _s16(r) + _s16(l_)


def drive_pwm(right: int, left: int) -> bytes:
    """Drive PWM (146, Create 2 only): right first, each -255..255."""
    r = _check("right", right, -MAX_PWM, MAX_PWM)
    l_ = _check("left", left, -MAX_PWM, MAX_PWM)
    return bytes((146,)) + _s16(r) + _s16(l_)


def motors(bits: int) -> bytes:
    """Motors (138): bit0 side brush, bit1 vacuum, bit2 main brush, bit3/4 direction."""
    return bytes((138, _check("bits", bits, 0, 31)))


def pwm_motors(main: int, side: int, vacuum: int) -> bytes:
    """PWM Motors (144): main and side brush -127..127, vacuum 0..127."""
    m = _check("main", main, -127, 127)
    s = _check("side", side, -127, 127)
    v = _check("vacuum", vacuum, 0, 127)
    return bytes((144, m & 0xFF, s & 0xFF, v))


def leds(bits: int, color: int, intensity: int) -> bytes:
    """LEDs (139): LED bits, power LED colour (0 green .. 255 red), power LED intensity."""
    b = _check("bits", bits, 0, 255)
    c = _check("color", color, 0, 255)
    return bytes((139, b, c, _check("intensity", intensity, 0, 255)))


def song(number: int, notes: Sequence[tuple[int, int]], *, max_song: int = 4) -> bytes:
    """Song (140): 1-16 (note, duration) pairs; note 31-127 (lower values are rests), duration in 1/64 s.

    Create 2 keeps songs 0-4; pass max_song=15 for Create 1.
    """
    n = _check("number", number, 0, max_song)
    if not 1 <= len(notes) <= 16:
        raise ValueError(f"notes: a song has 1..16 notes, got {len(notes)}")
    out = bytearray((140, n, len(notes)))
    for k, (note, duration) in enumerate(notes):
        out.append(_check(f"notes[{k}].note", note, 0, 127))
        out.append(_check(f"notes[{k}].duration", duration, 0, 255))
    return bytes(out)


def play(number: int, *, max_song: int = 4) -> bytes:
    return bytes((141, _check("number", number, 0, max_song)))


def _check_id(name: str, packet_id: int) -> int:
    packet_id = _check(name, packet_id, 0, 255)
    if packet_id not in ALL_IDS:
        raise ValueError(f"{name}: unknown sensor packet {packet_id}")
    return packet_id


def sensors(packet_id: int) -> bytes:
    """Sensors (142): one packet or group, replied once with its raw data bytes (no id, no checksum)."""
    return bytes((142, _check_id("packet_id", packet_id)))


def _id_list(opcode: int, ids: Sequence[int], allow_empty: bool) -> bytes:
    ids = list(ids)
    if not (0 if allow_empty else 1) <= len(ids) <= 255:
        raise ValueError(f"ids: {len(ids)} packet ids (allowed {0 if allow_empty else 1}..255)")
    return bytes((opcode, len(ids), *(_check_id(f"ids[{k}]", i) for k, i in enumerate(ids))))


def query_list(ids: Sequence[int]) -> bytes:
    return _id_list(149, ids, allow_empty=False)


def stream(ids: Sequence[int]) -> bytes:
    """Stream (148): frames every 15 ms; an empty list stops the stream."""
    return _id_list(148, ids, allow_empty=True)


def pause_resume(run: bool) -> bytes:
    """Pause/Resume Stream (150): False pauses (the packet list is kept), True resumes."""
    if not isinstance(run, bool):
        raise ValueError(f"run: expected a bool, got {run!r}")
    return bytes((150, 1 if run else 0))
