"""`tc-robot bench localization`: odometry only vs the EKF with payout vs payout and bearing.

Each run is the whole daemon core covering a bundled world on the in-memory emulator with its
realistic noise, the robot steering on its own estimate. Two runs per world and seed: the EKF fusing
the payout only, and the payout and the reel's bearing (the default). Odometry only is the dead
reckoning the same controller keeps beside its EKF (`/odom`), with the same calibration, along the
payout run's path. Errors are against the emulator's truth at every stream frame.

NEES: the payout-and-bearing EKF's position (2 dof) against the two-sided 95% chi-square band for
2 dof, [0.0506, 7.378], at its 10 Hz `/ekf/state` records. Frame cost: one predict plus the updates
of one reel line in the Localizer, median microseconds, timed on recorded inputs.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

NEES_BAND_2DOF = (0.0506, 7.378)
DEFAULT_WORLDS = "small-room,empty-room,paper-fig6"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--worlds", default=DEFAULT_WORLDS, help=f"comma-separated (default {DEFAULT_WORLDS})")
    p.add_argument("--seeds", type=int, default=2, help="seeds 0..N-1 per world (default 2)")
    p.add_argument("--profile", default="create2")


@dataclass
class _Capture:
    """Takes the flight recorder's place; keeps truth, estimates and the Localizer's inputs."""

    truth: list[tuple[float, float, float]] = field(default_factory=list)
    ekf: list[tuple[float, float, float]] = field(default_factory=list)
    odom: list[tuple[float, float, float]] = field(default_factory=list)
    states: list[dict[str, Any]] = field(default_factory=list)
    frames: list[tuple[float, dict[int, int]]] = field(default_factory=list)
    reel: list[tuple[float, float]] = field(default_factory=list)

    def write(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        if topic in ("/truth/pose", "/ekf/pose", "/odom"):
            p = payload["pose"]["position"]
            {"/truth/pose": self.truth, "/ekf/pose": self.ekf, "/odom": self.odom}[topic].append(
                (t, p["x"], p["y"])
            )
        elif topic == "/ekf/state":
            self.states.append(payload)
        elif topic == "/oi/sensors":
            self.frames.append((t, {int(k): v for k, v in payload["packets"].items()}))
        elif topic == "/tether/reading":
            self.reel.append((t, payload["payout_m"]))

    def write_bytes(self, topic: str, t: float, data: bytes) -> None:
        pass

    def metadata(self, name: str, values: dict[str, str]) -> None:
        pass


def _errors(track: list[tuple[float, float, float]], truth: list[tuple[float, float, float]]) -> list[float]:
    """|estimate - truth| at each estimate time (truth sampled at every frame, same clock)."""
    if not track or not truth:
        return []
    tt = np.array([p[0] for p in truth])
    out = []
    for t, x, y in track:
        i = min(int(np.searchsorted(tt, t)), len(truth) - 1)
        out.append(math.hypot(x - truth[i][1], y - truth[i][2]))
    return out


def _rms(e: list[float]) -> float:
    return math.sqrt(sum(v * v for v in e) / len(e)) if e else math.nan


def _nees_sides(states: list[dict[str, Any]], truth: list[tuple[float, float, float]]) -> list[int]:
    """Per record: 0 inside the band, -1 below it, +1 above it."""
    tt = np.array([p[0] for p in truth])
    out = []
    for s in states:
        i = min(int(np.searchsorted(tt, s["t"])), len(truth) - 1)
        e = np.array([s["x"] - truth[i][1], s["y"] - truth[i][2]])
        P = np.array(s["cov"])[:2, :2]
        n = float(e @ np.linalg.solve(P, e))
        out.append(-1 if n < NEES_BAND_2DOF[0] else 1 if n > NEES_BAND_2DOF[1] else 0)
    return out


def _frame_cost_us(cap: _Capture, profile, cal, base) -> float:
    from tc_robot.core.ekf import Localizer

    loc = Localizer(profile, cal, base, 0.0)
    costs = []
    reel = iter(cap.reel)
    nxt = next(reel, None)
    for t, values in cap.frames[:4000]:
        c0 = time.perf_counter()
        loc.on_odometry(values, t)
        if nxt is not None and nxt[0] <= t:
            loc.on_payout(nxt[1], [base], t)
            loc.on_bearing(0.0, base, t)
            nxt = next(reel, None)
        costs.append(1e6 * (time.perf_counter() - c0))
    return statistics.median(costs)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from tc_robot.config import RunConfig
    from tc_robot.core.calibration import load_calibration
    from tc_robot.core.profiles import load_profile
    from tc_robot.shell.simloop import run_fullstack
    from tc_robot.world import load_world

    profile = load_profile(args.profile)
    cal = load_calibration("default", profile)
    rows = []
    odo_all: list[float] = []
    pay_all: list[float] = []
    both_all: list[float] = []
    nees: list[bool] = []
    cost = math.nan
    print(
        f"{'world':<16}{'seed':>5}{'odom rms':>10}{'payout rms':>12}{'+bearing rms':>14}{'odom final':>12}"
        f"{'payout fin':>12}{'+bear fin':>11}{'coverage':>10}{'nees in':>9}{'below':>7}{'above':>7}"
    )
    for name in [w.strip() for w in args.worlds.split(",") if w.strip()]:
        world = load_world(name)
        for seed in range(args.seeds):
            caps = {}
            for variant, bearing in (("payout", False), ("both", True)):
                cap = _Capture()
                cfg = dataclasses.replace(RunConfig(), use_bearing=bearing)
                res = run_fullstack(world, profile=args.profile, seed=seed, config=cfg, recorder=cap)
                caps[variant] = (cap, res)
            pcap, pres = caps["payout"]
            bcap, bres = caps["both"]
            e_odo = _errors(pcap.odom, pcap.truth)
            e_pay = _errors(pcap.ekf, pcap.truth)
            e_both = _errors(bcap.ekf, bcap.truth)
            odo_all += e_odo
            pay_all += e_pay
            both_all += e_both
            row_nees = _nees_sides(bcap.states, bcap.truth)
            nees += [v == 0 for v in row_nees]
            # The run's share inside the band, and below it (cautious) or above (over-confident).
            share = [sum(1 for v in row_nees if v == k) / max(len(row_nees), 1) for k in (0, -1, 1)]
            if math.isnan(cost):
                cost = _frame_cost_us(bcap, profile, cal, world.base)
            rows.append((name, seed))
            print(
                f"{name:<16}{seed:>5}{_rms(e_odo):>10.4f}{_rms(e_pay):>12.4f}{_rms(e_both):>14.4f}"
                f"{e_odo[-1]:>12.4f}{e_pay[-1]:>12.4f}{e_both[-1]:>11.4f}{bres.report['coverage']:>10.3f}"
                f"{share[0]:>9.3f}{share[1]:>7.3f}{share[2]:>7.3f}"
            )
    D = load_world(rows[0][0]).cell_size
    summary = {
        "odometry_rms_m": round(_rms(odo_all), 4),
        "payout_rms_m": round(_rms(pay_all), 4),
        "payout_bearing_rms_m": round(_rms(both_all), 4),
        "payout_rms_over_cell": round(_rms(pay_all) / D, 4),
        "improvement_x": round(_rms(odo_all) / _rms(pay_all), 2),
        "nees_in_band": round(sum(nees) / len(nees), 3) if nees else None,
        "frame_cost_us": round(cost, 1),
    }
    print(
        f"ratio to odometry only: payout {summary['payout_rms_m'] / summary['odometry_rms_m']:.3f}, "
        f"payout+bearing {summary['payout_bearing_rms_m'] / summary['odometry_rms_m']:.3f}"
    )
    print(json.dumps(summary))
    return 0
