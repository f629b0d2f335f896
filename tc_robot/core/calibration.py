"""Calibration: the dataclass, its TOML file format (docs/calibration.md), helpers that turn raw
reel ticks into the Localizer's measurements, and the fit from a logged calibration run.

No I/O besides reading/writing the TOML file named by the caller (paths are explicit); the fit takes
the run's raw received bytes with their times.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from tc_robot.errors import ConfigError

FORMAT = 1

# TOML section of each field (the file groups them; the dataclass is flat).
_SECTIONS: dict[str, tuple[str, ...]] = {
    "odometry": (
        "wheel_scale_left",
        "wheel_scale_right",
        "wheel_base_m",
        "k_dist",
        "k_rot",
        "k_slip",
        "sigma_wheel_scale",
        "sigma_wheel_base",
        "sigma_wheel_diff",
        "k_bias",
    ),
    "tether": ("reel_metres_per_tick", "bearing_offset_rad", "sigma_payout_m", "sigma_bearing_rad"),
    "filter": ("gate_sigmas",),
}
_OPTIONAL = {"wheel_base_m", "reel_metres_per_tick"}  # None = take the profile's value
_POSITIVE = {"wheel_scale_left", "wheel_scale_right", "wheel_base_m", "reel_metres_per_tick"}
_POSITIVE |= {"sigma_payout_m", "sigma_bearing_rad", "gate_sigmas"}
_NON_NEGATIVE = {"k_dist", "k_rot", "k_slip", "k_bias"}
# Priors of the odometry biases the EKF estimates: relative errors, so 0 (known exactly) up to a few
# percent; beyond that the filter's linearisation of them (and a calibration) has failed.
_BIAS_SIGMAS = {"sigma_wheel_scale", "sigma_wheel_base", "sigma_wheel_diff"}
_NON_NEGATIVE |= _BIAS_SIGMAS
MAX_BIAS_SIGMA = 0.1


@dataclass(frozen=True)
class Calibration:
    wheel_scale_left: float = 1.0  # true travel / nominal travel, left wheel
    wheel_scale_right: float = 1.0
    wheel_base_m: float | None = None  # None = the profile's
    reel_metres_per_tick: float | None = None  # None = 1 / profile.tether.ticks_per_metre
    bearing_offset_rad: float = 0.0  # added to the reel's raw bearing
    sigma_payout_m: float = 0.003  # payout measurement noise (1σ) incl. cable sag/stretch
    sigma_bearing_rad: float = 0.012
    # Random slip only (the fixed errors are the biases below): as calibration/default.toml.
    k_dist: float = 2e-5  # var(ds) per metre travelled, m²/m
    k_rot: float = 5e-6  # var(dθ) per radian turned, rad²/rad
    k_slip: float = 3.6e-5  # var(dθ) per metre travelled, rad²/m
    # 1σ of what the calibration leaves of each (fixed) odometry error, relative: the EKF's priors
    # for the biases it estimates. 0 = known exactly (that bias stays 0).
    sigma_wheel_scale: float = 0.01  # common scale of both wheels
    sigma_wheel_base: float = 0.01  # wheel base
    sigma_wheel_diff: float = 0.002  # right minus left scale
    k_bias: float = 0.0  # how far each bias may drift: variance per metre of wheel travel, 1/m
    gate_sigmas: float = 3.0  # Mahalanobis gate, in sigmas (d² > gate² → reject)
    profile: str | None = None  # profile this was fitted for (informative)
    source: str = "<default>"
    # 1σ uncertainty of fitted values, by field name (informative; written to [uncertainty]).
    uncertainty: dict[str, float] = field(default_factory=dict, compare=False, hash=False)

    def wheel_base(self, profile: Any) -> float:
        return self.wheel_base_m if self.wheel_base_m is not None else float(profile.wheel_base_m)

    def metres_per_tick(self, profile: Any) -> float:
        if self.reel_metres_per_tick is not None:
            return self.reel_metres_per_tick
        return 1.0 / float(profile.tether.ticks_per_metre)

    def payout_m(self, payout_ticks: int, profile: Any) -> float:
        return payout_ticks * self.metres_per_tick(profile)

    def bearing_rad(self, bearing_ticks: int | None, profile: Any) -> float | None:
        """Cable angle at the robot relative to its heading, CCW, wrapped; None if not reported."""
        if bearing_ticks is None:
            return None
        per_rev = float(profile.tether.bearing_ticks_per_rev)
        a = bearing_ticks * math.tau / per_rev + self.bearing_offset_rad
        w = math.remainder(a, math.tau)
        return math.pi if w == -math.pi else w


def _profile_name(profile: Any) -> str | None:
    if profile is None:
        return None
    if isinstance(profile, str):
        return profile
    return getattr(profile, "name", None)


def _check_value(source: str, where: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(source, where, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(source, where, "must be finite")
    if name in _POSITIVE and v <= 0:
        raise ConfigError(source, where, f"must be > 0, got {v}")
    if name in _NON_NEGATIVE and v < 0:
        raise ConfigError(source, where, f"must be >= 0, got {v}")
    if name.startswith("wheel_scale") and not 0.5 < v < 1.5:
        raise ConfigError(source, where, f"implausible wheel scale {v} (expected about 1)")
    if name in _BIAS_SIGMAS and v > MAX_BIAS_SIGMA:
        raise ConfigError(
            source, where, f"implausible relative error {v} (expected at most {MAX_BIAS_SIGMA})"
        )
    return v


def _read_sections(source: str, table: dict, prefix: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for section, names in _SECTIONS.items():
        sub = table.get(section, {})
        if not isinstance(sub, dict):
            raise ConfigError(source, prefix + section, "must be a table")
        for key, value in sub.items():
            if key not in names:
                raise ConfigError(
                    source, f"{prefix}{section}.{key}", f"unknown field (known: {', '.join(names)})"
                )
            out[key] = _check_value(source, f"{prefix}{section}.{key}", key, value)
    return out


def calibration_from_dict(data: dict, source: str = "<memory>", profile: Any = None) -> Calibration:
    known_top = {"format", "profile", "uncertainty", "profiles", *_SECTIONS}
    for key in data:
        if key not in known_top:
            raise ConfigError(source, key, f"unknown key (known: {', '.join(sorted(known_top))})")
    fmt = data.get("format", FORMAT)
    if fmt != FORMAT:
        raise ConfigError(source, "format", f"unsupported format {fmt!r} (this version reads {FORMAT})")
    values = _read_sections(source, data, "")
    # Per-profile overrides: [profiles.<name>.odometry] etc. overlay the common values.
    name = _profile_name(profile)
    overrides = data.get("profiles", {})
    if not isinstance(overrides, dict):
        raise ConfigError(source, "profiles", "must be a table of profile names")
    if name is not None and name in overrides:
        values.update(_read_sections(source, overrides[name], f"profiles.{name}."))
    unc = data.get("uncertainty", {})
    if not isinstance(unc, dict):
        raise ConfigError(source, "uncertainty", "must be a table")
    uncertainty = {k: _check_value(source, f"uncertainty.{k}", "", v) for k, v in unc.items()}
    prof = data.get("profile")
    if prof is not None and not isinstance(prof, str):
        raise ConfigError(source, "profile", "must be a string")
    return Calibration(**values, profile=prof or name, source=source, uncertainty=uncertainty)


def resolve_calibration_path(path_or_name: str | Path | None) -> Path:
    """A path as given, or a bare name looked up as calibration/<name>.toml."""
    from tc_robot.paths import calibration_dir

    if path_or_name is None:
        path_or_name = "default"
    p = Path(path_or_name)
    if p.suffix == ".toml" or len(p.parts) > 1:
        return p
    return calibration_dir() / f"{p.name}.toml"


def load_calibration(path_or_name: str | Path | None = "default", profile: Any = None) -> Calibration:
    path = resolve_calibration_path(path_or_name)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(path), "file", "no such calibration file") from None
    except OSError as exc:
        raise ConfigError(str(path), "file", f"unreadable: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "toml", str(exc)) from None
    return calibration_from_dict(data, source=str(path), profile=profile)


def calibration_to_toml(cal: Calibration, header: str = "") -> str:
    lines = [f"# {h}" if h else "#" for h in header.splitlines()] if header else []
    lines.append(f"format = {FORMAT}")
    if cal.profile:
        lines.append(f'profile = "{cal.profile}"')
    for section, names in _SECTIONS.items():
        lines += ["", f"[{section}]"]
        for name in names:
            v = getattr(cal, name)
            if v is None:
                lines.append(f"# {name} = (profile's value)")
            else:
                lines.append(f"{name} = {float(v)!r}")
    if cal.uncertainty:
        lines += ["", "[uncertainty]  # 1-sigma of the fitted values"]
        lines += [f"{k} = {float(v)!r}" for k, v in sorted(cal.uncertainty.items())]
    return "\n".join(lines) + "\n"


def save_calibration(cal: Calibration, path: str | Path, header: str = "") -> None:
    Path(path).write_text(calibration_to_toml(cal, header), encoding="utf-8")


def with_values(cal: Calibration, **changes: Any) -> Calibration:
    """dataclasses.replace, validated like a file (so fitted values cannot be absurd)."""
    names = {f.name for f in fields(Calibration)}
    for k, v in changes.items():
        if k not in names:
            raise ConfigError(cal.source, k, "unknown calibration field")
        if k in _OPTIONAL and v is None:
            continue
        if k in _POSITIVE | _NON_NEGATIVE | {"bearing_offset_rad"}:
            _check_value(cal.source, k, k, v)
    return replace(cal, **changes)


# --- fitting ------------------------------------------------------------------------------------
#
# A calibration run on open floor, S at the origin: straight out from S and back, spins in place at
# the far end. Dead reckoning with parameters q gives poses p_k(q); against the tether readings:
#   payout:   m · ticks_j  ≈  |p(t_j)|                     (straight cable, no corners)
#   bearing:  ticks_j · 2π/rev + offset  ≈  atan2(-y, -x) - θ   (cable towards S, robot frame)
# Wheels: s_l = s̄ (1 - δ/2), s_r = s̄ (1 + δ/2); the wheel base b. Rotating the spins by the
# bearing fixes s̄/b, the straight legs' heading creep fixes δ, the payout fixes s̄ against m.
# One gauge remains (scaling s̄, b and m together changes nothing observed), fixed by a reference:
#   "reel":   m = the profile's 1/ticks_per_metre (default; the reel is the length standard)
#   "leg":    m = leg_m / max(ticks) with leg_m tape-measured from S to the far stop
#   "wheels": s̄ = 1 (the profile's wheel diameter is trusted)
# Minimised: Σ (r/σ)² by Gauss-Newton; 1σ = sqrt(diag((JᵀJ)⁻¹) · χ²/(N - n)).

MIN_FIT_RANGE_M = 0.3  # closer to S the cable direction (bearing) is ill-defined
PAYOUT_SIGMA_FLOOR_M = 0.003  # the EKF also sees reel/frame timing skew, not just encoder noise
BEARING_SIGMA_FLOOR_RAD = 0.01


@dataclass(frozen=True)
class CalibrationRun:
    """One run's samples: per odometry frame (times and raw deltas) and per tether reading."""

    mode: str  # "encoders": a = left counts, b = right counts; "distance_angle": a = mm, b = rad
    odo_t: np.ndarray
    odo_a: np.ndarray
    odo_b: np.ndarray
    teth_t: np.ndarray
    payout_ticks: np.ndarray
    bearing_ticks: np.ndarray  # float, nan where the reel reported none

    @property
    def has_bearing(self) -> bool:
        return bool(np.isfinite(self.bearing_ticks).any())


def run_from_rx(
    oi_chunks: Iterable[tuple[float, bytes]],
    tether_chunks: Iterable[tuple[float, bytes]],
    profile: Any,
    firmware: Any = None,
) -> CalibrationRun:
    """Parse the logged /oi/rx and /tether/rx chunks (time, bytes) into a CalibrationRun."""
    from tc_robot.core.oi import odometry as oi_odometry
    from tc_robot.core.oi.stream import StreamParser
    from tc_robot.core.tether_proto import TetherParser

    mode = str(profile.odometry)
    sp = StreamParser()
    ts, a, b = [], [], []
    last: tuple[int, int] | None = None
    for t, data in oi_chunks:
        for fr in sp.feed(data, t):
            v = fr.values
            if mode == "encoders":
                if 43 not in v or 44 not in v:
                    continue
                enc = (int(v[43]), int(v[44]))
                if last is None:
                    ts.append(fr.t)  # the reference frame: the run starts here
                    a.append(0)
                    b.append(0)
                else:
                    ts.append(fr.t)
                    a.append(oi_odometry.encoder_delta(enc[0], last[0]))
                    b.append(oi_odometry.encoder_delta(enc[1], last[1]))
                last = enc
            elif 19 in v and 20 in v:
                ts.append(fr.t)
                a.append(float(v[19]))
                b.append(math.radians(oi_odometry.angle_deg(int(v[20]), firmware, profile)))
    tp = TetherParser(int(profile.tether.bearing_ticks_per_rev) or None)
    tt, pay, bear = [], [], []
    for t, data in tether_chunks:
        for r in tp.feed(data, t):
            if r.status != "OK":
                continue  # OVER: held at L, FAULT: no trust
            tt.append(r.t)
            pay.append(r.payout_ticks)
            bear.append(math.nan if r.bearing_ticks is None else float(r.bearing_ticks))
    return CalibrationRun(
        mode,
        np.asarray(ts, float),
        np.asarray(a, float),
        np.asarray(b, float),
        np.asarray(tt, float),
        np.asarray(pay, float),
        np.asarray(bear, float),
    )


def dead_reckon(run: CalibrationRun, profile: Any, s_mean: float, delta: float, b: float) -> np.ndarray:
    """Poses (N, 3) after each odometry sample, from (0, 0, 0); exact arcs, vectorised."""
    if run.mode == "encoders":
        mpc = float(profile.metres_per_count)
        dl = s_mean * (1 - delta / 2) * run.odo_a * mpc
        dr = s_mean * (1 + delta / 2) * run.odo_b * mpc
        ds, dth = 0.5 * (dl + dr), (dr - dl) / b
    else:
        ds = s_mean * run.odo_a / 1000.0
        dth = s_mean * run.odo_b * float(profile.wheel_base_m) / b
    th = np.cumsum(dth)
    half = 0.5 * dth
    chord = np.where(np.abs(half) < 1e-9, 1.0, np.sin(half) / np.where(half == 0, 1.0, half))
    phi = th - half
    x = np.cumsum(chord * ds * np.cos(phi))
    y = np.cumsum(chord * ds * np.sin(phi))
    return np.column_stack([x, y, th])


@dataclass(frozen=True)
class FitResult:
    calibration: Calibration
    values: dict[str, float]  # fitted parameters (calibration field names)
    sigmas: dict[str, float]  # their 1σ
    payout_rms_m: float
    bearing_rms_rad: float
    n_payout: int
    n_bearing: int
    reference: str
    fixed: dict[str, float]  # what the reference held fixed

    def report_lines(self) -> list[str]:
        out = [f"reference: {self.reference} ({', '.join(f'{k}={v:.6g}' for k, v in self.fixed.items())})"]
        for k, v in self.values.items():
            out.append(f"{k:22s} {v:.6f} ± {self.sigmas.get(k, math.nan):.6f}")
        out.append(f"payout residual rms {self.payout_rms_m * 1000:.2f} mm over {self.n_payout} readings")
        if self.n_bearing:
            out.append(
                f"bearing residual rms {math.degrees(self.bearing_rms_rad):.3f} deg over {self.n_bearing}"
            )
        return out


def _wrap_arr(a: np.ndarray) -> np.ndarray:
    return np.remainder(a + np.pi, 2 * np.pi) - np.pi


def fit_calibration(
    run: CalibrationRun,
    profile: Any,
    base: Calibration | None = None,
    *,
    reference: str = "reel",
    leg_m: float | None = None,
    leg_sigma_m: float = 0.002,
    sigma_payout_m: float = 0.003,
    sigma_bearing_rad: float = 0.01,
    iterations: int = 30,
) -> FitResult:
    """Fit wheel scales, wheel base, reel metres/tick and bearing offset from a calibration run."""
    base = base or Calibration()
    if leg_m is not None:
        reference = "leg"
    if reference not in ("reel", "leg", "wheels"):
        raise ValueError(f"reference: expected reel, leg or wheels, got {reference!r}")
    if len(run.odo_t) < 2 or len(run.teth_t) < 10:
        raise ValueError("calibration run: too few odometry frames or tether readings")
    rev = float(profile.tether.bearing_ticks_per_rev) or 1.0
    use_bearing = run.has_bearing
    encoders = run.mode == "encoders"
    b0 = float(profile.wheel_base_m)
    fixed: dict[str, float] = {}
    m_fixed: float | None = None
    if reference == "reel":
        m_fixed = 1.0 / float(profile.tether.ticks_per_metre)
        fixed["reel_metres_per_tick"] = m_fixed
    elif reference == "leg":
        if leg_m is None or leg_m <= 0:
            raise ValueError("reference leg needs leg_m > 0 (tape-measured S to the far stop)")
        # The far stop: readings near the maximum (the robot dwells there spinning); their median,
        # because the maximum itself is biased up by the reel noise.
        ticks = run.payout_ticks
        near = ticks[ticks >= ticks.max() - 4 * sigma_payout_m * float(profile.tether.ticks_per_metre)]
        m_fixed = leg_m / float(np.median(near))
        fixed["leg_m"] = leg_m
    else:
        fixed["wheel_scale_mean"] = 1.0
    # Free parameters, in order: s̄ (or m), δ, b, offset — as identifiable by this run.
    names = ["reel_metres_per_tick" if reference == "wheels" else "s_mean"]
    if use_bearing:
        if encoders:
            names.append("delta")
        names += ["wheel_base_m", "bearing_offset_rad"]
    start = {"s_mean": 1.0, "reel_metres_per_tick": 1.0 / float(profile.tether.ticks_per_metre)}
    start |= {"delta": 0.0, "wheel_base_m": b0, "bearing_offset_rad": 0.0}
    q = np.array([start[n] for n in names], float)
    t0 = run.odo_t[0]

    def unpack(qv: np.ndarray) -> dict[str, float]:
        d = dict(zip(names, qv, strict=True))
        return {
            "s_mean": d.get("s_mean", 1.0),
            "delta": d.get("delta", 0.0),
            "wheel_base_m": d.get("wheel_base_m", b0),
            "bearing_offset_rad": d.get("bearing_offset_rad", 0.0),
            "m": d.get("reel_metres_per_tick", m_fixed if m_fixed is not None else 0.0),
        }

    sel = run.teth_t >= t0

    def residuals(qv: np.ndarray, split: bool = False):
        p = unpack(qv)
        poses = dead_reckon(run, profile, p["s_mean"], p["delta"], p["wheel_base_m"])
        tq = run.teth_t[sel]
        x = np.interp(tq, run.odo_t, poses[:, 0])
        y = np.interp(tq, run.odo_t, poses[:, 1])
        th = np.interp(tq, run.odo_t, poses[:, 2])
        r = np.hypot(x, y)
        far = r > MIN_FIT_RANGE_M
        res_p = (p["m"] * run.payout_ticks[sel] - r)[far]
        parts = [res_p / sigma_payout_m]
        res_b = np.zeros(0)
        if use_bearing:
            bt = run.bearing_ticks[sel]
            ok = far & np.isfinite(bt)
            zb = bt[ok] * (2 * np.pi / rev) + p["bearing_offset_rad"]
            hb = np.arctan2(-y[ok], -x[ok]) - th[ok]
            res_b = _wrap_arr(zb - hb)
            parts.append(res_b / sigma_bearing_rad)
        if split:
            return res_p, res_b
        return np.concatenate(parts)

    steps = np.array([1e-6 if n != "reel_metres_per_tick" else 1e-9 for n in names])
    for _ in range(iterations):
        r0 = residuals(q)
        J = np.column_stack([(residuals(q + e) - residuals(q - e)) / (2 * e.sum()) for e in np.diag(steps)])
        dq = np.linalg.lstsq(J, -r0, rcond=None)[0]
        q = q + dq
        if np.all(np.abs(dq) < 1e-10 * np.maximum(1.0, np.abs(q))):
            break
    r0 = residuals(q)
    J = np.column_stack([(residuals(q + e) - residuals(q - e)) / (2 * e.sum()) for e in np.diag(steps)])
    dof = max(len(r0) - len(q), 1)
    cov = np.linalg.inv(J.T @ J) * float(r0 @ r0) / dof
    qs = np.sqrt(np.diag(cov))
    p = unpack(q)
    res_p, res_b = residuals(q, split=True)
    # Back to calibration fields, with first-order uncertainty of the derived wheel scales.
    i_s = names.index("s_mean") if "s_mean" in names else None
    i_d = names.index("delta") if "delta" in names else None

    def sd(i: int | None) -> float:
        return float(qs[i]) if i is not None else 0.0

    if reference == "leg":
        # The tape fixes the length scale: its error scales s̄, b and m alike (the gauge).
        g = math.hypot(leg_sigma_m, sigma_payout_m) / float(leg_m)  # type: ignore[arg-type]
        for n in ("s_mean", "wheel_base_m"):
            if n in names:
                i = names.index(n)
                qs[i] = math.hypot(qs[i], g * q[i])
    sl = p["s_mean"] * (1 - p["delta"] / 2)
    sr = p["s_mean"] * (1 + p["delta"] / 2)
    values = {"wheel_scale_left": sl, "wheel_scale_right": sr}
    sig_l = math.hypot(sd(i_s) * (1 - p["delta"] / 2), sd(i_d) * p["s_mean"] / 2)
    sig_r = math.hypot(sd(i_s) * (1 + p["delta"] / 2), sd(i_d) * p["s_mean"] / 2)
    sigmas = {"wheel_scale_left": sig_l, "wheel_scale_right": sig_r}
    changes: dict[str, Any] = {"wheel_scale_left": sl, "wheel_scale_right": sr}
    if "wheel_base_m" in names:
        values["wheel_base_m"] = p["wheel_base_m"]
        sigmas["wheel_base_m"] = sd(names.index("wheel_base_m"))
        changes["wheel_base_m"] = p["wheel_base_m"]
    values["reel_metres_per_tick"] = p["m"]
    if "reel_metres_per_tick" in names:
        sigmas["reel_metres_per_tick"] = sd(names.index("reel_metres_per_tick"))
    elif reference == "leg":
        # Quantisation and reel noise on max(ticks) against the leg: about σ_payout / leg.
        sigmas["reel_metres_per_tick"] = p["m"] * g
    else:
        sigmas["reel_metres_per_tick"] = 0.0
    changes["reel_metres_per_tick"] = p["m"]
    payout_rms = float(np.sqrt(np.mean(res_p**2))) if len(res_p) else math.nan
    bearing_rms = float(np.sqrt(np.mean(res_b**2))) if len(res_b) else math.nan
    changes["sigma_payout_m"] = max(payout_rms, PAYOUT_SIGMA_FLOOR_M) if len(res_p) else base.sigma_payout_m
    if use_bearing:
        values["bearing_offset_rad"] = p["bearing_offset_rad"]
        sigmas["bearing_offset_rad"] = sd(names.index("bearing_offset_rad"))
        changes["bearing_offset_rad"] = p["bearing_offset_rad"]
        changes["sigma_bearing_rad"] = max(bearing_rms, BEARING_SIGMA_FLOOR_RAD)
    cal = with_values(base, **changes)
    cal = replace(cal, profile=getattr(profile, "name", None), source="<fit>", uncertainty=dict(sigmas))
    return FitResult(cal, values, sigmas, payout_rms, bearing_rms, len(res_p), len(res_b), reference, fixed)
