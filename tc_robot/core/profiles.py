"""Firmware profiles: what a robot model speaks, streams and gets wrong, loaded from TOML.

The bundled profiles live in firmware_profiles/ (see docs/profiles.md for the format). Loading is
strict: unknown keys, missing or mistyped fields, packet ids the model does not have, opcodes it
does not know and a stream that overruns the robot's 15 ms slot all raise ConfigError naming the
file and the field, because a silently wrong profile shows up later as a robot that drives blind.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tc_robot import paths
from tc_robot.core.oi import packets as P
from tc_robot.core.oi.commands import opcode_table
from tc_robot.errors import ConfigError

PROTOCOLS = ("v2", "v3")
ODOMETRY_SOURCES = ("encoders", "distance_angle")
STREAM_SLOT_S = 0.015  # the robot sends one stream frame per 15 ms sensor update
_VERSION_RE = re.compile(r"^\d+\.\d+\.\d+$")


@dataclass(frozen=True, slots=True)
class Quirks:
    mode_off_by_one: bool  # packet 35 reports mode + 1 (some Wi-Fi Roomba 6xx)
    angle_bug_max_firmware: str | None  # packet 20 scaled wrong at or below this firmware
    angle_bug_factor: float  # reported = true * factor at buggy firmware (spec: 0.324056)
    distance_bug_below_firmware: str | None  # packet 19 wrong below this firmware
    ir_none_value: int  # IR byte meaning "nothing received" (Create 1: 255, Create 2: 0)
    has_caster_drop: bool  # packet 7 bit 4 (Create 1)
    encoders_signed: bool  # packets 43/44 documented signed (Create 2) or unsigned (Roomba 500)


@dataclass(frozen=True, slots=True)
class TetherSpec:
    baud: int
    rate_hz: float
    ticks_per_metre: float
    bearing_ticks_per_rev: int  # 0 = the reel has no swivel (bearing) encoder


@dataclass(frozen=True, slots=True)
class Profile:
    name: str
    model: str
    protocol: str
    baud: int
    stream_packets: tuple[int, ...]
    odometry: str
    wheel_diameter_m: float
    wheel_base_m: float
    counts_per_rev: float
    robot_diameter_m: float
    max_wheel_speed_mm_s: int
    has_light_bumper: bool
    opcodes: frozenset[int]
    firmware_version: str  # assumed firmware when the banner was not read: "X.Y.Z" or "unknown"
    quirks: Quirks
    tether: TetherSpec
    source: str = ""

    @property
    def metres_per_count(self) -> float:
        return math.pi * self.wheel_diameter_m / self.counts_per_rev

    @property
    def stream_frame_bytes(self) -> int:
        return 3 + len(self.stream_packets) + sum(P.packet_size(i) for i in self.stream_packets)

    @property
    def stream_budget_bytes(self) -> int:
        """Bytes the link carries in one 15 ms slot (8N1: 10 bits a byte)."""
        return math.floor(self.baud / 10 * STREAM_SLOT_S)

    @property
    def packet_ids(self) -> frozenset[int]:
        """Every packet and group id this model can be asked for."""
        return packet_ids_for(self.protocol)

    @property
    def stream_members(self) -> tuple[int, ...]:
        return P.expand(self.stream_packets)

    @property
    def max_song(self) -> int:
        return 15 if self.protocol == "v2" else 4


def packet_ids_for(protocol: str) -> frozenset[int]:
    return P.V2_IDS if protocol == "v2" else P.V3_IDS


def profile_names() -> list[str]:
    d = paths.profiles_dir()
    return sorted(p.stem for p in d.glob("*.toml")) if d.is_dir() else []


def load_profile(name_or_path: str | Path) -> Profile:
    """Load a profile by bare name (looked up in paths.profiles_dir()) or by file path."""
    s = str(name_or_path)
    if "/" in s or s.endswith(".toml") or isinstance(name_or_path, Path):
        path = Path(name_or_path)
    else:
        path = paths.profiles_dir() / f"{s}.toml"
        if not path.is_file():
            known = ", ".join(profile_names()) or "none"
            raise ConfigError(str(path), "name", f"no profile named {s!r} (known: {known})")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(str(path), "file", "not found") from None
    except OSError as e:
        raise ConfigError(str(path), "file", e.strerror or str(e)) from None
    except UnicodeDecodeError as e:
        raise ConfigError(str(path), "file", f"not UTF-8 text ({e.reason})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(path), "toml", str(e)) from None
    return profile_from_dict(raw, str(path))


# --- validation ---------------------------------------------------------------------------------

_TOP = {
    "name": str,
    "model": str,
    "protocol": str,
    "baud": int,
    "firmware_version": str,
    "odometry": str,
    "stream_packets": list,
    "opcodes": list,
    "has_light_bumper": bool,
    "geometry": dict,
    "quirks": dict,
    "tether": dict,
}
_GEOMETRY = {
    "wheel_diameter_m": float,
    "wheel_base_m": float,
    "counts_per_rev": float,
    "robot_diameter_m": float,
    "max_wheel_speed_mm_s": int,
}
_QUIRKS = {
    "mode_off_by_one": bool,
    "angle_bug_max_firmware": str,
    "angle_bug_factor": float,
    "distance_bug_below_firmware": str,
    "ir_none_value": int,
    "has_caster_drop": bool,
    "encoders_signed": bool,
}
_TETHER = {"baud": int, "rate_hz": float, "ticks_per_metre": float, "bearing_ticks_per_rev": int}
_TYPE_NAMES = {str: "a string", int: "an integer", float: "a number", bool: "true or false", list: "a list"}


def _section(source: str, table: Any, spec: dict[str, type], prefix: str) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ConfigError(source, prefix.rstrip(".") or "file", "expected a table")
    for key in table:
        if key not in spec:
            raise ConfigError(source, prefix + key, f"unknown key (expected one of {', '.join(spec)})")
    out: dict[str, Any] = {}
    for key, typ in spec.items():
        field = prefix + key
        if key not in table:
            raise ConfigError(source, field, "missing")
        v = table[key]
        if typ is float:
            ok = isinstance(v, int | float) and not isinstance(v, bool)
            v = float(v) if ok else v
        elif typ is int:
            ok = isinstance(v, int) and not isinstance(v, bool)
        elif typ is dict:
            ok = isinstance(v, dict)
        else:
            ok = isinstance(v, typ)
        if not ok:
            what = _TYPE_NAMES.get(typ, "a table")
            raise ConfigError(source, field, f"expected {what}, got {type(v).__name__} {v!r}")
        out[key] = v
    return out


def _positive(source: str, field: str, v: float) -> None:
    if not (v > 0 and math.isfinite(v)):
        raise ConfigError(source, field, f"must be a positive number, got {v!r}")


def _version_or_none(source: str, field: str, v: str, allow_unknown: bool = False) -> str | None:
    if v in ("", "none") or (allow_unknown and v == "unknown"):
        return None
    if not _VERSION_RE.match(v):
        raise ConfigError(source, field, f"expected a firmware version like '3.4.1', got {v!r}")
    return v


def profile_from_dict(raw: dict[str, Any], source: str = "<profile>") -> Profile:
    top = _section(source, raw, _TOP, "")
    geo = _section(source, top["geometry"], _GEOMETRY, "geometry.")
    qk = _section(source, top["quirks"], _QUIRKS, "quirks.")
    th = _section(source, top["tether"], _TETHER, "tether.")

    protocol = top["protocol"]
    if protocol not in PROTOCOLS:
        raise ConfigError(source, "protocol", f"expected one of {PROTOCOLS}, got {protocol!r}")
    if top["odometry"] not in ODOMETRY_SOURCES:
        raise ConfigError(source, "odometry", f"expected one of {ODOMETRY_SOURCES}, got {top['odometry']!r}")
    if top["baud"] not in (19200, 38400, 57600, 115200, 9600, 4800, 2400, 1200, 600, 300, 14400, 28800):
        raise ConfigError(source, "baud", f"{top['baud']} is not a rate the Open Interface supports")
    if not top["name"]:
        raise ConfigError(source, "name", "empty")

    allowed = packet_ids_for(protocol)
    stream: list[int] = []
    for k, pid in enumerate(top["stream_packets"]):
        field = f"stream_packets[{k}]"
        if isinstance(pid, bool) or not isinstance(pid, int):
            raise ConfigError(source, field, f"expected a packet id, got {pid!r}")
        if pid not in P.ALL_IDS:
            raise ConfigError(source, field, f"unknown sensor packet {pid}")
        if pid not in allowed:
            raise ConfigError(source, field, f"packet {pid} does not exist on protocol {protocol}")
        stream.append(pid)
    if not stream:
        raise ConfigError(source, "stream_packets", "empty")
    members = P.expand(stream)
    if len(set(members)) != len(members):
        raise ConfigError(source, "stream_packets", "a packet is streamed twice (directly or via a group)")
    need = (43, 44) if top["odometry"] == "encoders" else (19, 20)
    missing = [i for i in need if i not in members]
    if missing:
        raise ConfigError(source, "stream_packets", f"odometry {top['odometry']!r} needs packets {missing}")

    table = opcode_table(protocol)
    opcodes: set[int] = set()
    for k, op in enumerate(top["opcodes"]):
        if isinstance(op, bool) or not isinstance(op, int) or op not in table:
            raise ConfigError(source, f"opcodes[{k}]", f"{op!r} is not a {protocol} opcode")
        opcodes.add(op)
    for op in (128, 142, 148):  # start, sensors, stream: the daemon cannot work without them
        if op not in opcodes:
            raise ConfigError(source, "opcodes", f"must include {op} ({table[op].name})")

    for key in ("wheel_diameter_m", "wheel_base_m", "counts_per_rev", "robot_diameter_m"):
        _positive(source, "geometry." + key, geo[key])
    if not 0 < geo["max_wheel_speed_mm_s"] <= 500:
        raise ConfigError(source, "geometry.max_wheel_speed_mm_s", "must be in 1..500")

    fw = _version_or_none(source, "firmware_version", top["firmware_version"], allow_unknown=True)
    factor = qk["angle_bug_factor"]
    if not 0 < factor <= 10:
        raise ConfigError(source, "quirks.angle_bug_factor", f"must be in (0, 10], got {factor}")
    if not 0 <= qk["ir_none_value"] <= 255:
        raise ConfigError(source, "quirks.ir_none_value", "must be a byte value 0..255")
    quirks = Quirks(
        mode_off_by_one=qk["mode_off_by_one"],
        angle_bug_max_firmware=_version_or_none(
            source, "quirks.angle_bug_max_firmware", qk["angle_bug_max_firmware"]
        ),
        angle_bug_factor=qk["angle_bug_factor"],
        distance_bug_below_firmware=_version_or_none(
            source, "quirks.distance_bug_below_firmware", qk["distance_bug_below_firmware"]
        ),
        ir_none_value=qk["ir_none_value"],
        has_caster_drop=qk["has_caster_drop"],
        encoders_signed=qk["encoders_signed"],
    )

    if th["baud"] <= 0:
        raise ConfigError(source, "tether.baud", "must be positive")
    _positive(source, "tether.rate_hz", th["rate_hz"])
    _positive(source, "tether.ticks_per_metre", th["ticks_per_metre"])
    if th["bearing_ticks_per_rev"] < 0:
        raise ConfigError(source, "tether.bearing_ticks_per_rev", "must be >= 0 (0 = no swivel encoder)")
    tether = TetherSpec(th["baud"], th["rate_hz"], th["ticks_per_metre"], th["bearing_ticks_per_rev"])

    profile = Profile(
        name=top["name"],
        model=top["model"],
        protocol=protocol,
        baud=top["baud"],
        stream_packets=tuple(stream),
        odometry=top["odometry"],
        wheel_diameter_m=geo["wheel_diameter_m"],
        wheel_base_m=geo["wheel_base_m"],
        counts_per_rev=geo["counts_per_rev"],
        robot_diameter_m=geo["robot_diameter_m"],
        max_wheel_speed_mm_s=geo["max_wheel_speed_mm_s"],
        has_light_bumper=top["has_light_bumper"],
        opcodes=frozenset(opcodes),
        firmware_version=fw or "unknown",
        quirks=quirks,
        tether=tether,
        source=source,
    )
    if profile.stream_frame_bytes > profile.stream_budget_bytes:
        raise ConfigError(
            source,
            "stream_packets",
            f"a frame of {profile.stream_frame_bytes} bytes overruns the 15 ms budget of "
            f"{profile.stream_budget_bytes} bytes at {profile.baud} baud",
        )
    return profile


# A cell of side D must hold the robot with room for localization and tracking error: the bundled
# worlds use the paper's D = 0.34 m, so the emulated body is 0.85 D (2.5 cm clear on each side of
# a D-wide corridor). A real Create 2 (0.3485 m) wants D >= 0.41 m for the same margin.
BODY_FRACTION = 0.85


def body_diameter(profile: Profile, cell_size: float) -> float:
    """The robot's round body as the emulator collides it and the sensing geometry assumes it."""
    return min(profile.robot_diameter_m, BODY_FRACTION * cell_size)
