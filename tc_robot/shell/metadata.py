"""Run metadata in the flight log: enough to rebuild the exact core that made the run (replay)."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from tc_robot import __version__
from tc_robot.config import RunConfig, config_from_dict, config_to_dict
from tc_robot.core.calibration import Calibration
from tc_robot.core.profiles import Profile, load_profile


def write_run_metadata(
    recorder, cfg: RunConfig, profile: Profile, calibration: Calibration, world=None, **extra: Any
) -> None:
    """Values are JSON text, so numbers and lists come back exactly."""
    cfg_d = config_to_dict(cfg)
    cfg_d.pop("source", None)
    recorder.metadata("config", {k: json.dumps(v) for k, v in cfg_d.items()})
    recorder.metadata(
        "profile", {"name": profile.name, "source": str(profile.source), "model": profile.model}
    )
    recorder.metadata("calibration", {k: json.dumps(v) for k, v in dataclasses.asdict(calibration).items()})
    recorder.metadata("versions", {"tc_robot": __version__, "python": sys.version.split()[0]})
    if world is not None:
        recorder.metadata(
            "world",
            {"name": world.name, "source": str(world.source), **{k: str(v) for k, v in extra.items()}},
        )


def read_run_metadata(path: str | Path) -> tuple[RunConfig, Profile, Calibration, dict[str, dict[str, str]]]:
    from tc_robot.shell.logread import read_metadata

    meta = read_metadata(path)
    for name in ("config", "profile", "calibration"):
        if name not in meta:
            raise ValueError(f"{path}: metadata record {name!r} missing: not a tc-robot run log?")
    cfg_raw = {k: json.loads(v) for k, v in meta["config"].items()}
    safety = cfg_raw.pop("safety", None)
    cfg_raw = {k: v for k, v in cfg_raw.items() if v is not None}
    if safety:
        cfg_raw["safety"] = safety
    cfg = config_from_dict(cfg_raw, f"{path} (metadata config)")
    prof_meta = meta["profile"]
    src = prof_meta.get("source", "")
    profile = load_profile(src if src and Path(src).exists() else prof_meta["name"])
    cal_raw = {k: json.loads(v) for k, v in meta["calibration"].items()}
    known = {f.name for f in dataclasses.fields(Calibration)}
    calibration = Calibration(**{k: v for k, v in cal_raw.items() if k in known})
    return cfg, profile, calibration, meta
