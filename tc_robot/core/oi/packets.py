"""The Open Interface sensor packet table, as data.

Sizes and signedness follow the Create 2 / Roomba 600 OI specification (Aug 2016); Create 1 uses the
same sizes for the ids it has (0-42), which the profile's packet set restricts. Two-byte values are
big-endian. `lo`/`hi` are the documented value ranges (informative: the decoder never clamps, and
`encode_value` checks only what the wire width can carry, so an emulator can inject odd values).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType


@dataclass(frozen=True, slots=True)
class PacketSpec:
    id: int
    name: str
    size: int  # data bytes on the wire
    signed: bool
    unit: str
    lo: int
    hi: int


# Bit fields -------------------------------------------------------------------------------------
# Packet 7, bumps and wheel drops (spec p37). Bit 0 is the RIGHT bump: one public driver swaps them.
BUMP_RIGHT = 0x01
BUMP_LEFT = 0x02
DROP_RIGHT = 0x04
DROP_LEFT = 0x08
DROP_CASTER = 0x10  # Create 1 only

# Packet 14, wheel overcurrents (Create 2: bit 1 is reserved).
OVERCURRENT_SIDE_BRUSH = 0x01
OVERCURRENT_MAIN_BRUSH = 0x04
OVERCURRENT_RIGHT_WHEEL = 0x08
OVERCURRENT_LEFT_WHEEL = 0x10

# Packet 18, buttons (Create 2).
BUTTON_CLEAN = 0x01
BUTTON_SPOT = 0x02
BUTTON_DOCK = 0x04
BUTTON_MINUTE = 0x08
BUTTON_HOUR = 0x10
BUTTON_DAY = 0x20
BUTTON_SCHEDULE = 0x40
BUTTON_CLOCK = 0x80

# Packet 34, charging sources available.
CHARGER_INTERNAL = 0x01
CHARGER_HOME_BASE = 0x02

# Packet 45, light bumper (Create 2).
LIGHT_BUMP_LEFT = 0x01
LIGHT_BUMP_FRONT_LEFT = 0x02
LIGHT_BUMP_CENTER_LEFT = 0x04
LIGHT_BUMP_CENTER_RIGHT = 0x08
LIGHT_BUMP_FRONT_RIGHT = 0x10
LIGHT_BUMP_RIGHT = 0x20
LIGHT_BUMP_BITS = (
    LIGHT_BUMP_LEFT,
    LIGHT_BUMP_FRONT_LEFT,
    LIGHT_BUMP_CENTER_LEFT,
    LIGHT_BUMP_CENTER_RIGHT,
    LIGHT_BUMP_FRONT_RIGHT,
    LIGHT_BUMP_RIGHT,
)

# Packet 58, stasis.
STASIS_TOGGLING = 0x01  # forward progress
STASIS_DISABLED = 0x02  # the stasis sensor is dirty or unusable

# Packet 35 values (true modes; some Wi-Fi 6xx report these + 1, see the profile quirk).
MODE_OFF = 0
MODE_PASSIVE = 1
MODE_SAFE = 2
MODE_FULL = 3

# Packet 21 values.
CHARGING_NOT = 0
CHARGING_RECONDITIONING = 1
CHARGING_FULL = 2
CHARGING_TRICKLE = 3
CHARGING_WAITING = 4
CHARGING_FAULT = 5

_U8 = (False, 0, 255)
_S16 = (True, -32768, 32767)
_U16 = (False, 0, 65535)


def _p(id_: int, name: str, size: int, signed: bool, unit: str, lo: int, hi: int) -> PacketSpec:
    return PacketSpec(id_, name, size, signed, unit, lo, hi)


_TABLE = [
    _p(7, "bumps_wheel_drops", 1, False, "bits", 0, 31),  # 0-15 on Create 2; Create 1 adds caster bit 4
    _p(8, "wall", 1, False, "bool", 0, 1),
    _p(9, "cliff_left", 1, False, "bool", 0, 1),
    _p(10, "cliff_front_left", 1, False, "bool", 0, 1),
    _p(11, "cliff_front_right", 1, False, "bool", 0, 1),
    _p(12, "cliff_right", 1, False, "bool", 0, 1),
    _p(13, "virtual_wall", 1, False, "bool", 0, 1),
    _p(14, "overcurrents", 1, False, "bits", 0, 31),
    _p(15, "dirt_detect", 1, False, "", 0, 255),
    _p(16, "unused_16", 1, False, "", 0, 255),
    _p(17, "ir_omni", 1, False, "code", 0, 255),  # none = 0 on Create 2, 255 on Create 1
    _p(18, "buttons", 1, False, "bits", 0, 255),
    _p(19, "distance", 2, True, "mm", -32768, 32767),  # delta since last read; bad before fw 3.3.0
    _p(20, "angle", 2, True, "deg", -32768, 32767),  # delta since last read; scaled wrong <= fw 3.4.0
    _p(21, "charging_state", 1, False, "enum", 0, 6),
    _p(22, "voltage", 2, False, "mV", 0, 65535),
    _p(23, "current", 2, True, "mA", -32768, 32767),  # negative = discharging
    _p(24, "temperature", 1, True, "degC", -128, 127),
    _p(25, "battery_charge", 2, False, "mAh", 0, 65535),
    _p(26, "battery_capacity", 2, False, "mAh", 0, 65535),
    _p(27, "wall_signal", 2, False, "", 0, 4095),  # 0-1023 on Create 2, 0-4095 on Create 1
    _p(28, "cliff_left_signal", 2, False, "", 0, 4095),
    _p(29, "cliff_front_left_signal", 2, False, "", 0, 4095),
    _p(30, "cliff_front_right_signal", 2, False, "", 0, 4095),
    _p(31, "cliff_right_signal", 2, False, "", 0, 4095),
    _p(32, "unused_32", 1, False, "", 0, 255),  # Create 1: cargo-bay digital inputs
    _p(33, "unused_33", 2, False, "", 0, 65535),  # Create 1: cargo-bay analog input (10 bit)
    _p(34, "charging_sources", 1, False, "bits", 0, 3),
    _p(35, "oi_mode", 1, False, "enum", 0, 3),
    _p(36, "song_number", 1, False, "", 0, 15),
    _p(37, "song_playing", 1, False, "bool", 0, 1),
    _p(38, "stream_packet_count", 1, False, "", 0, 108),
    _p(39, "requested_velocity", 2, True, "mm/s", -500, 500),
    _p(40, "requested_radius", 2, True, "mm", -32768, 32767),
    _p(41, "requested_right_velocity", 2, True, "mm/s", -500, 500),
    _p(42, "requested_left_velocity", 2, True, "mm/s", -500, 500),
    # 43 is LEFT (the Roomba 500 document says right; every working driver uses left). Signed per
    # the Create 2 spec; counts are 16-bit modular either way (odometry.encoder_delta).
    _p(43, "encoder_left", 2, True, "counts", -32768, 32767),
    _p(44, "encoder_right", 2, True, "counts", -32768, 32767),
    _p(45, "light_bumper", 1, False, "bits", 0, 63),
    _p(46, "light_bump_left_signal", 2, False, "", 0, 4095),
    _p(47, "light_bump_front_left_signal", 2, False, "", 0, 4095),
    _p(48, "light_bump_center_left_signal", 2, False, "", 0, 4095),
    _p(49, "light_bump_center_right_signal", 2, False, "", 0, 4095),
    _p(50, "light_bump_front_right_signal", 2, False, "", 0, 4095),
    _p(51, "light_bump_right_signal", 2, False, "", 0, 4095),
    _p(52, "ir_left", 1, False, "code", 0, 255),
    _p(53, "ir_right", 1, False, "code", 0, 255),
    _p(54, "left_motor_current", 2, True, "mA", -32768, 32767),
    _p(55, "right_motor_current", 2, True, "mA", -32768, 32767),
    _p(56, "main_brush_current", 2, True, "mA", -32768, 32767),
    _p(57, "side_brush_current", 2, True, "mA", -32768, 32767),
    _p(58, "stasis", 1, False, "bits", 0, 3),
]

PACKETS: Mapping[int, PacketSpec] = MappingProxyType({p.id: p for p in _TABLE})
PACKET_BY_NAME: Mapping[str, PacketSpec] = MappingProxyType({p.name: p for p in _TABLE})

GROUPS: Mapping[int, tuple[int, ...]] = MappingProxyType(
    {
        0: tuple(range(7, 27)),
        1: tuple(range(7, 17)),
        2: tuple(range(17, 21)),
        3: tuple(range(21, 27)),
        4: tuple(range(27, 35)),
        5: tuple(range(35, 43)),
        6: tuple(range(7, 43)),
        100: tuple(range(7, 59)),
        101: tuple(range(43, 59)),
        106: tuple(range(46, 52)),
        107: tuple(range(54, 59)),
    }
)

# Ids each protocol generation can be asked for (Create 1 "v2" stops at 42, groups 0-6).
V2_IDS: frozenset[int] = frozenset(range(0, 7)) | frozenset(range(7, 43))
V3_IDS: frozenset[int] = frozenset(GROUPS) | frozenset(PACKETS)
ALL_IDS: frozenset[int] = V3_IDS

STREAM_HEADER = 19

_SIZES: dict[int, int] = {p.id: p.size for p in _TABLE}
_SIZES.update({g: sum(_SIZES[m] for m in members) for g, members in GROUPS.items()})
_CODES = {(1, False): "B", (1, True): "b", (2, False): "H", (2, True): "h"}
_FMT: dict[int, str] = {p.id: _CODES[p.size, p.signed] for p in _TABLE}


def packet_size(packet_id: int) -> int:
    """Data bytes of a packet or group (group 0 -> 26, 6 -> 52, 100 -> 80)."""
    try:
        return _SIZES[packet_id]
    except KeyError:
        raise ValueError(f"packet_id: unknown sensor packet {packet_id!r}") from None


def expand(ids: Iterable[int]) -> tuple[int, ...]:
    """Replace group ids by their members, keeping order; raises ValueError on an unknown id."""
    out: list[int] = []
    for i in ids:
        if i in GROUPS:
            out.extend(GROUPS[i])
        elif i in PACKETS:
            out.append(i)
        else:
            raise ValueError(f"ids: unknown sensor packet {i!r}")
    return tuple(out)


def struct_format(ids: Iterable[int]) -> str:
    """A big-endian struct format for the data bytes of `ids` (groups expanded), no id bytes."""
    return ">" + "".join(_FMT[i] for i in expand(ids))


def encode_value(packet_id: int, value: int) -> bytes:
    """The wire bytes of one packet's value; ValueError if the value does not fit its width/sign."""
    spec = PACKETS.get(packet_id)
    if spec is None:
        raise ValueError(f"packet_id: unknown or group sensor packet {packet_id!r}")
    value = int(value)
    if spec.signed:
        lo, hi = -(1 << (8 * spec.size - 1)), (1 << (8 * spec.size - 1)) - 1
    else:
        lo, hi = 0, (1 << (8 * spec.size)) - 1
    if not lo <= value <= hi:
        raise ValueError(f"value: {value} out of range {lo}..{hi} for packet {packet_id} ({spec.name})")
    return struct.pack(">" + _FMT[packet_id], value)


def decode_value(packet_id: int, data: bytes) -> int:
    """The raw integer of one packet from exactly its data bytes, sign applied."""
    spec = PACKETS.get(packet_id)
    if spec is None:
        raise ValueError(f"packet_id: unknown or group sensor packet {packet_id!r}")
    if len(data) != spec.size:
        raise ValueError(f"data: packet {packet_id} needs {spec.size} bytes, got {len(data)}")
    return struct.unpack(">" + _FMT[packet_id], bytes(data))[0]
