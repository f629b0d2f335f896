"""Odometry arithmetic and firmware-dependent corrections (pure).

Encoder counters (43/44) are 16-bit and wrap; the delta between two samples is the minimal signed
16-bit difference, valid while the wheel moves less than 32768 counts (about 14.5 m) between them.
Two public drivers get the backward wrap wrong (one jumps about 29 m).
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from tc_robot.core.profiles import Profile


def encoder_delta(new: int, old: int) -> int:
    """Counts moved from `old` to `new`, across a wrap in either direction (signed or unsigned raw)."""
    return ((new - old + 32768) & 0xFFFF) - 32768


class FirmwareVersion(NamedTuple):
    """A firmware release number; tuples compare element-wise, so 3.4.0 < 3.4.1 < 3.10.0."""

    major: int
    minor: int
    patch: int

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch}"


# "r3_robot/tags/release-3.3.0:4975", "r3-robot/tags/release-stm32-3.7.1:6174", or a bare "3.4.1".
_RELEASE_RE = re.compile(r"release-(?:[A-Za-z][A-Za-z0-9]*-)*(\d+)\.(\d+)\.(\d+)")
_BARE_RE = re.compile(r"^\s*(\d+)\.(\d+)\.(\d+)\s*$")


def parse_firmware_version(banner: bytes | str) -> FirmwareVersion | None:
    """The firmware version in a Reset boot banner (or a bare "X.Y.Z"); None if there is none.

    The banner also carries a bootloader date (e.g. 2007) that is not the firmware version.
    """
    text = banner.decode("latin-1") if isinstance(banner, bytes | bytearray) else banner
    m = _RELEASE_RE.search(text) or _BARE_RE.match(text)
    if m is None:
        return None
    return FirmwareVersion(int(m.group(1)), int(m.group(2)), int(m.group(3)))


def _version(v: FirmwareVersion | str | None) -> FirmwareVersion | None:
    if v is None or isinstance(v, FirmwareVersion):
        return v
    return parse_firmware_version(v)


def _effective(firmware: FirmwareVersion | str | None, profile: Profile) -> FirmwareVersion | None:
    fw = _version(firmware)
    return fw if fw is not None else _version(profile.firmware_version)


def angle_deg(raw: int, firmware: FirmwareVersion | str | None, profile: Profile) -> float:
    """Packet 20 in degrees, undoing the scale bug of firmware at or below the profile's limit.

    `firmware` None means "not read": the profile's assumed firmware_version decides; if that is
    "unknown" too, the value is taken as correct (and callers should prefer encoders).
    """
    limit = _version(profile.quirks.angle_bug_max_firmware)
    fw = _effective(firmware, profile)
    if limit is not None and fw is not None and fw <= limit:
        return raw / profile.quirks.angle_bug_factor
    return float(raw)


def distance_valid(firmware: FirmwareVersion | str | None, profile: Profile) -> bool:
    """False when packet 19 (distance) is known to be wrong on this firmware (below 3.3.0)."""
    limit = _version(profile.quirks.distance_bug_below_firmware)
    fw = _effective(firmware, profile)
    return not (limit is not None and fw is not None and fw < limit)


def oi_mode(raw: int, profile: Profile) -> int:
    """Packet 35 as the true mode 0-3, undoing the Wi-Fi 6xx off-by-one report when configured."""
    return raw - 1 if profile.quirks.mode_off_by_one and raw > 0 else raw


def ir_byte(raw: int, profile: Profile) -> int | None:
    """An IR character byte (17, 52, 53), None when it is the model's "nothing received" value."""
    return None if raw == profile.quirks.ir_none_value else raw
