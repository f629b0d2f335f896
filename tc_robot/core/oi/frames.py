"""Decoded sensor data: the immutable SensorFrame and the Sensors/Query List reply decoder."""

from __future__ import annotations

import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache

from tc_robot.core.oi import packets as P


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """One set of sensor values as the robot sent it.

    `values` holds raw integers (sign applied, no unit conversion, no quirk correction) keyed by
    packet id, groups expanded into members. `t` is the receive time, `offset` the absolute byte
    offset of the frame's header in the parsed byte stream (-1 for replies without a header).
    Properties return None when the packet is absent.
    """

    values: Mapping[int, int]
    t: float = 0.0
    offset: int = -1

    def get(self, packet_id: int) -> int | None:
        return self.values.get(packet_id)

    def _bit(self, packet_id: int, mask: int) -> bool | None:
        v = self.values.get(packet_id)
        return None if v is None else bool(v & mask)

    def _flag(self, packet_id: int) -> bool | None:
        v = self.values.get(packet_id)
        return None if v is None else bool(v)

    # packet 7
    @property
    def bump_left(self) -> bool | None:
        return self._bit(7, P.BUMP_LEFT)

    @property
    def bump_right(self) -> bool | None:
        return self._bit(7, P.BUMP_RIGHT)

    @property
    def wheel_drop_left(self) -> bool | None:
        return self._bit(7, P.DROP_LEFT)

    @property
    def wheel_drop_right(self) -> bool | None:
        return self._bit(7, P.DROP_RIGHT)

    @property
    def caster_drop(self) -> bool | None:
        """Create 1 only (bit 4); always False on a Create 2."""
        return self._bit(7, P.DROP_CASTER)

    @property
    def wall(self) -> bool | None:
        return self._flag(8)

    @property
    def cliff_left(self) -> bool | None:
        return self._flag(9)

    @property
    def cliff_front_left(self) -> bool | None:
        return self._flag(10)

    @property
    def cliff_front_right(self) -> bool | None:
        return self._flag(11)

    @property
    def cliff_right(self) -> bool | None:
        return self._flag(12)

    @property
    def virtual_wall(self) -> bool | None:
        return self._flag(13)

    @property
    def overcurrents(self) -> int | None:
        return self.values.get(14)

    @property
    def ir_omni(self) -> int | None:
        return self.values.get(17)

    @property
    def buttons(self) -> int | None:
        return self.values.get(18)

    @property
    def distance_mm(self) -> int | None:
        """Packet 19 as sent (delta since the previous read; wrong before firmware 3.3.0)."""
        return self.values.get(19)

    @property
    def angle_raw(self) -> int | None:
        """Packet 20 as sent; convert with odometry.angle_deg (firmware scale bug)."""
        return self.values.get(20)

    @property
    def charging_state(self) -> int | None:
        return self.values.get(21)

    @property
    def battery_voltage_mv(self) -> int | None:
        return self.values.get(22)

    @property
    def battery_current_ma(self) -> int | None:
        return self.values.get(23)

    @property
    def battery_temperature_c(self) -> int | None:
        return self.values.get(24)

    @property
    def battery_charge_mah(self) -> int | None:
        return self.values.get(25)

    @property
    def battery_capacity_mah(self) -> int | None:
        return self.values.get(26)

    @property
    def charging_sources(self) -> int | None:
        return self.values.get(34)

    @property
    def oi_mode_raw(self) -> int | None:
        """Packet 35 as sent (some Wi-Fi 6xx report mode + 1; see Quirks.mode_off_by_one)."""
        return self.values.get(35)

    @property
    def encoder_left(self) -> int | None:
        return self.values.get(43)

    @property
    def encoder_right(self) -> int | None:
        return self.values.get(44)

    @property
    def light_bumper(self) -> tuple[bool, bool, bool, bool, bool, bool] | None:
        """Light bumper bits in the order L, FL, CL, CR, FR, R."""
        v = self.values.get(45)
        if v is None:
            return None
        return tuple(bool(v & m) for m in P.LIGHT_BUMP_BITS)  # type: ignore[return-value]

    @property
    def light_bump_signals(self) -> tuple[int, int, int, int, int, int] | None:
        """Light bump signals 46-51 (L, FL, CL, CR, FR, R); None unless all six are present."""
        vals = self.values
        try:
            return (vals[46], vals[47], vals[48], vals[49], vals[50], vals[51])
        except KeyError:
            return None

    @property
    def stasis(self) -> int | None:
        return self.values.get(58)

    def to_dict(self) -> dict[str, object]:
        return {"t": self.t, "offset": self.offset, "packets": {str(k): v for k, v in self.values.items()}}


@lru_cache(maxsize=256)
def _layout(ids: tuple[int, ...]) -> tuple[tuple[int, ...], struct.Struct]:
    members = P.expand(ids)
    return members, struct.Struct(P.struct_format(members))


def decode_packets(ids: Iterable[int], data: bytes) -> dict[int, int]:
    """Decode a Sensors (142) or Query List (149) reply: the data bytes of `ids` in order, no ids.

    Groups are expanded into their members. Raises ValueError on an unknown id or a wrong length.
    """
    members, st = _layout(tuple(ids))
    if len(data) != st.size:
        raise ValueError(f"data: {len(data)} bytes, the requested packets need {st.size}")
    return dict(zip(members, st.unpack(data), strict=True))
