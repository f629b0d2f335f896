"""The daemon's configuration: a TOML file (e.g. /etc/tc-robot/config.toml) with CLI overrides.

Loading is strict, because a robot that starts with a misread setting is worse than one that does
not start: unknown keys, wrong types and out-of-range values are refused with the file, the field
and the reason.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tc_robot.errors import ConfigError


@dataclass(frozen=True)
class SafetyConfig:
    frame_timeout_s: float = 0.10  # no valid stream frame for this long: wheels stop, re-sync
    resync_interval_s: float = 0.5  # re-send the stream request this often while stalled
    hazard_clear_s: float = 2.0  # a cliff / wheel drop must be clear this long before Safe again
    payout_stop_margin_m: float = 0.01  # payout within this of L stops motion that pays out more
    low_battery_fraction: float = 0.12  # charge/capacity below this: abort and retreat to S
    tether_timeout_s: float = 0.5  # no reel line for this long: stop (the reel is a safety input)


@dataclass(frozen=True)
class RunConfig:
    port: str = "/dev/irobot"
    tether_port: str = "/dev/tc-reel"
    profile: str = "create2"
    calibration: str = "default"
    log_dir: str | None = None  # default: the project's logs/ directory
    planner: str = "tc"
    cell_size_m: float = 0.34  # D
    cable_length_m: float = 5.0  # L
    base: tuple[float, float] = (0.17, 0.17)  # S in the daemon's map frame
    heading_rad: float = 0.0  # the robot's heading at S
    cable_margin_m: float = 0.02  # the planner keeps the cable this far under L (pose error ~1 cm)
    cruise_mm_s: float = 250.0
    max_sigma_m: float = 0.30  # 1-sigma above which cells are not marked (the EKF covariance is wide)
    use_bearing: bool = True
    max_run_s: float = 3600.0  # give up (retreat) after this long
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    source: str = "<defaults>"


_TOP_TYPES: dict[str, tuple[type, ...]] = {
    "port": (str,),
    "tether_port": (str,),
    "profile": (str,),
    "calibration": (str,),
    "log_dir": (str,),
    "planner": (str,),
    "cell_size_m": (int, float),
    "cable_length_m": (int, float),
    "base": (list,),
    "heading_rad": (int, float),
    "cable_margin_m": (int, float),
    "cruise_mm_s": (int, float),
    "max_sigma_m": (int, float),
    "use_bearing": (bool,),
    "max_run_s": (int, float),
}
PLANNERS = ("tc", "greedy")


def _check_type(source: str, key: str, value: Any, types: tuple[type, ...]) -> None:
    # bool is an int in Python; a boolean where a number belongs is a typo, not a value.
    if isinstance(value, bool) and bool not in types:
        raise ConfigError(source, key, f"expected {types[0].__name__}, got a boolean")
    if not isinstance(value, types):
        raise ConfigError(source, key, f"expected {types[0].__name__}, got {type(value).__name__}")


def config_from_dict(raw: dict[str, Any], source: str = "<config>") -> RunConfig:
    values: dict[str, Any] = {}
    for key, value in raw.items():
        if key == "safety":
            values["safety"] = _safety_from_dict(value, source)
            continue
        if key not in _TOP_TYPES:
            raise ConfigError(source, key, f"unknown key (known: {', '.join(sorted(_TOP_TYPES))}, safety)")
        _check_type(source, key, value, _TOP_TYPES[key])
        values[key] = value
    if "base" in values:
        b = values["base"]
        if len(b) != 2 or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in b):
            raise ConfigError(source, "base", "expected [x, y] in metres")
        values["base"] = (float(b[0]), float(b[1]))
    cfg = RunConfig(**values, source=source)
    return validate(cfg)


def _safety_from_dict(raw: Any, source: str) -> SafetyConfig:
    if not isinstance(raw, dict):
        raise ConfigError(source, "safety", "expected a table")
    known = {f.name for f in dataclasses.fields(SafetyConfig)}
    out: dict[str, float] = {}
    for key, value in raw.items():
        if key not in known:
            raise ConfigError(source, f"safety.{key}", f"unknown key (known: {', '.join(sorted(known))})")
        _check_type(source, f"safety.{key}", value, (int, float))
        if value <= 0:
            raise ConfigError(source, f"safety.{key}", f"must be positive, got {value}")
        out[key] = float(value)
    return SafetyConfig(**out)


def validate(cfg: RunConfig) -> RunConfig:
    s = cfg.source
    if cfg.cell_size_m <= 0:
        raise ConfigError(s, "cell_size_m", f"must be positive, got {cfg.cell_size_m}")
    if cfg.cable_length_m <= 0:
        raise ConfigError(s, "cable_length_m", f"must be positive, got {cfg.cable_length_m}")
    if not 0 <= cfg.cable_margin_m < cfg.cable_length_m:
        raise ConfigError(s, "cable_margin_m", "must be at least 0 and less than cable_length_m")
    if not 20 <= cfg.cruise_mm_s <= 500:
        raise ConfigError(s, "cruise_mm_s", f"must be within 20..500 mm/s, got {cfg.cruise_mm_s}")
    if cfg.max_sigma_m <= 0:
        raise ConfigError(s, "max_sigma_m", "must be positive")
    if cfg.planner not in PLANNERS:
        raise ConfigError(s, "planner", f"{cfg.planner!r} is not one of {', '.join(PLANNERS)}")
    if cfg.max_run_s <= 0:
        raise ConfigError(s, "max_run_s", "must be positive")
    return cfg


def load_config(path: str | Path) -> RunConfig:
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(str(p), "(file)", "no such file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(p), "(syntax)", str(e)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(str(p), "(file)", str(e)) from None
    return config_from_dict(raw, str(p))


def with_overrides(cfg: RunConfig, **overrides: Any) -> RunConfig:
    """CLI overrides (None means not given) on top of the file; validated again."""
    changes = {k: v for k, v in overrides.items() if v is not None}
    if not changes:
        return cfg
    return validate(dataclasses.replace(cfg, **changes))


def config_to_dict(cfg: RunConfig) -> dict[str, Any]:
    d = dataclasses.asdict(cfg)
    d["base"] = list(cfg.base)
    return d
