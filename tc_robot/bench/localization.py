"""Localization bench: odometry only vs EKF with payout vs EKF with payout and bearing.

For each world and seed: the emulator (realistic noise) drives a full coverage route (the ideal TC
planner's cell sequence, sensed from the true map) under a closed-loop cell-to-cell follower
(core.motion.MotionExecutor) whose pose input is the payout EKF's estimate. Three filters are fed the
same stream frames and reel lines; their errors against the emulator's truth are compared.

The payout measurement's corner sequence comes from a Cable over the known map (the world's
obstacles) moved to the payout EKF's estimate at each reel line.
NEES: position (2 dof) of the payout EKF, inside the two-sided 95% chi-square band for 2 dof,
[0.0506, 7.378], sampled at every frame (after the first metre of travel).
Frame cost: predict plus the updates a frame triggers, in the payout EKF, median µs.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from tc_robot.core.calibration import Calibration, load_calibration
from tc_robot.core.ekf import Localizer

NEES_BAND_2DOF = (0.0506, 7.378)  # chi2.ppf(0.025, 2), chi2.ppf(0.975, 2)
DEFAULT_WORLDS = ("empty-room", "small-room", "office")
FREE, OBSTACLE = 1, 2


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--worlds", default=",".join(DEFAULT_WORLDS), help="comma-separated bundled worlds")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per world")
    p.add_argument("--profile", default="create2")
    p.add_argument("--calibration", default="default", help="calibration name or path")
    p.add_argument("--max-cells", type=int, default=400, help="cap the route length (cells)")
    p.add_argument("--max-sim-s", type=float, default=900.0, help="cap on simulated seconds per run")


# --- the route --------------------------------------------------------------------------------------


def coverage_route(world, max_cells: int) -> tuple[list[list[tuple[float, float]]], str]:
    """World points of each planner action (cell centres, the current one excluded), and the source."""
    from tc_robot.core.planner.base import make_planner

    free = world.free_cells()
    bc = world.base_cell
    d = world.cell_size

    def sensed(cell):
        out = {}
        for dc, dr in ((1, 0), (0, 1), (-1, 0), (0, -1)):
            n = (cell[0] + dc, cell[1] + dr)
            g = (bc[0] + n[0], bc[1] + n[1])
            ok = 0 <= g[0] < world.cols and 0 <= g[1] < world.rows and bool(free[g])
            out[n] = FREE if ok else OBSTACLE
        return out

    try:
        planner = make_planner("tc", world.base, d, world.cable_length)
        planner.start()
        planner.on_arrival((0, 0), sensed((0, 0)))
    except ImportError:  # the planner is not complete in this checkout: a simple sweep instead
        return fallback_route(world, max_cells), "fallback-greedy"
    actions: list[list[tuple[float, float]]] = []
    cells = 0
    while cells < max_cells:
        a = planner.next_action()
        if a is None:
            break
        for c in a.path:
            planner.on_arrival(c, sensed(c) if c == a.target else {})
        actions.append([(world.base[0] + c[0] * d, world.base[1] + c[1] * d) for c in a.path])
        cells += len(a.path)
    return actions, "tc"


def fallback_route(world, max_cells: int) -> list[list[tuple[float, float]]]:
    """Nearest-uncovered-cell sweep (BFS over free cells) within 0.8 L of S in a straight line."""
    free = world.free_cells()
    bc = world.base_cell
    reach = 0.8 * world.cable_length

    def ok(c):
        if not (0 <= c[0] < world.cols and 0 <= c[1] < world.rows) or not free[c]:
            return False
        p = world.cell_center(c)
        return math.dist(p, world.base) <= reach

    here, covered, actions = bc, {bc}, []
    while len(covered) < max_cells:
        prev = {here: None}
        q = deque([here])
        goal = None
        while q:
            c = q.popleft()
            if c not in covered:
                goal = c
                break
            for dc, dr in ((1, 0), (0, 1), (-1, 0), (0, -1)):
                n = (c[0] + dc, c[1] + dr)
                if n not in prev and ok(n):
                    prev[n] = c
                    q.append(n)
        if goal is None:
            break
        path = []
        c = goal
        while c != here:
            path.append(c)
            c = prev[c]
        path.reverse()
        covered.update(path)
        actions.append([world.cell_center(c) for c in path])
        here = goal
    if here != bc:  # home again
        prev = {here: None}
        q = deque([here])
        while q:
            c = q.popleft()
            if c == bc:
                break
            for dc, dr in ((1, 0), (0, 1), (-1, 0), (0, -1)):
                n = (c[0] + dc, c[1] + dr)
                if n not in prev and ok(n):
                    prev[n] = c
                    q.append(n)
        path, c = [], bc
        while c != here:
            path.append(c)
            c = prev[c]
        actions.append([world.cell_center(c) for c in reversed(path)])
    return actions


# --- one run ----------------------------------------------------------------------------------------


@dataclass
class RunResult:
    world: str
    seed: int
    errors: dict[str, list[float]] = field(default_factory=dict)
    nees: list[float] = field(default_factory=list)
    nees_pb: list[float] = field(default_factory=list)
    cost_us: list[float] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)
    sim_s: float = 0.0
    distance_m: float = 0.0
    completed: bool = False

    def rms(self, k: str) -> float:
        e = np.asarray(self.errors[k])
        return float(np.sqrt(np.mean(e**2)))


def run_one(world, profile, cal: Calibration, seed: int, route, max_sim_s: float) -> RunResult:
    from tc_robot.core.motion import MotionExecutor
    from tc_robot.core.oi import commands as oic
    from tc_robot.core.oi.stream import StreamParser
    from tc_robot.core.tether_proto import TetherParser
    from tc_robot.emulator.simulation import Simulation

    try:
        from tc_robot.core.cable import Cable

        cable = Cable(world.base, world.obstacles, robot=world.base)
    except ImportError:  # no cable model yet: only valid in worlds without obstacles
        cable = None
    sim = Simulation(world, profile, seed=seed, noise="realistic")
    base = world.base
    odo = Localizer(profile, cal, base, use_payout=False, use_bearing=False)
    ekf_p = Localizer(profile, cal, base, use_bearing=False)
    ekf_pb = Localizer(profile, cal, base)
    filters = {"odometry": odo, "payout": ekf_p, "payout_bearing": ekf_pb}
    res = RunResult(world.name, seed, {k: [] for k in filters})
    sp = StreamParser(expected_ids=profile.stream_packets)
    tp = TetherParser(int(profile.tether.bearing_ticks_per_rev) or None)
    ex = MotionExecutor(profile.wheel_base_m, float(profile.max_wheel_speed_mm_s))
    t = 0.0
    for cmd in (oic.start(), oic.safe(), oic.stream(list(profile.stream_packets))):
        sim.receive_oi(cmd, t)
    actions = deque(route)
    last_cmd = None
    pending: list = []  # reel lines waiting for the next frame (costed with it)
    prev_truth = sim.truth
    while t < max_sim_s:
        if ex.idle:
            if not actions:
                res.completed = True
                break
            ex.follow(actions.popleft())
        t = max(sim.next_event_time(), t + 1e-6)
        oi_bytes, teth_bytes = sim.advance(t)
        if teth_bytes:
            pending += tp.feed(teth_bytes, t)
        if not oi_bytes:
            continue
        for fr in sp.feed(oi_bytes, t):
            truth = sim.truth
            res.distance_m += math.hypot(truth[0] - prev_truth[0], truth[1] - prev_truth[1])
            prev_truth = truth
            odo.on_odometry(fr.values, t)
            ekf_pb.on_odometry(fr.values, t)
            c0 = time.perf_counter()
            ekf_p.on_odometry(fr.values, t)
            readings, pending = pending, []
            corners = [base]
            for r in readings:
                if r.status != "OK":
                    continue
                if cable is not None:
                    x, y, _ = ekf_p.pose
                    cable.move_to((x, y))
                    corners = cable.anchors
                ekf_p.on_payout(cal.payout_m(r.payout_ticks, profile), corners, t)
            res.cost_us.append((time.perf_counter() - c0) * 1e6)
            for r in readings:
                if r.status != "OK":
                    continue
                ekf_pb.on_payout(cal.payout_m(r.payout_ticks, profile), corners, t)
                b = cal.bearing_rad(r.bearing_ticks, profile)
                if b is not None:
                    ekf_pb.on_bearing(b, corners[-1], t)
            for k, f in filters.items():
                p = f.pose if k != "odometry" else f.odometry_only_pose
                res.errors[k].append(math.hypot(p[0] - truth[0], p[1] - truth[1]))
            if res.distance_m > 1.0:
                res.nees.append(ekf_p.nees(truth))
                res.nees_pb.append(ekf_pb.nees(truth))
            wheels, _ = ex.step(*ekf_p.pose)
            if wheels != last_cmd:
                sim.receive_oi(oic.drive_direct(*wheels), t)
                last_cmd = wheels
    sim.receive_oi(oic.drive_direct(0, 0), t)
    res.sim_s = t
    res.rejected = {
        "payout": ekf_p.health.rejected_payout,
        "payout_bearing": ekf_pb.health.rejected_payout + ekf_pb.health.rejected_bearing,
    }
    return res


def run(args: argparse.Namespace) -> int:
    from tc_robot.core.profiles import load_profile
    from tc_robot.world.load import load_world

    profile = load_profile(args.profile)
    cal = load_calibration(args.calibration, profile)
    results: list[RunResult] = []
    cell_sizes = []
    wall0 = time.perf_counter()
    for name in [w for w in args.worlds.split(",") if w]:
        world = load_world(name)
        route, source = coverage_route(world, args.max_cells)
        cells = sum(len(a) for a in route)
        for seed in range(args.seeds):
            r = run_one(world, profile, cal, seed, route, args.max_sim_s)
            results.append(r)
            cell_sizes.append(world.cell_size)
            print(
                f"{name:14s} seed {seed}  D={world.cell_size:.2f} m  {cells} cells ({source})  "
                f"{r.distance_m:6.1f} m {r.sim_s:6.0f} s{'' if r.completed else ' (cut)'}  "
                f"rms odo {r.rms('odometry'):.3f}  payout {r.rms('payout'):.3f}  "
                f"payout+bearing {r.rms('payout_bearing'):.3f}  final "
                f"{r.errors['odometry'][-1]:.3f}/{r.errors['payout'][-1]:.3f}/"
                f"{r.errors['payout_bearing'][-1]:.3f} m  rejected {r.rejected}",
                flush=True,
            )

    def pooled_rms(k: str) -> float:
        return float(np.sqrt(np.mean(np.concatenate([np.asarray(r.errors[k]) ** 2 for r in results]))))

    odo_rms, p_rms, pb_rms = pooled_rms("odometry"), pooled_rms("payout"), pooled_rms("payout_bearing")
    over_cell = max(r.rms("payout") / d for r, d in zip(results, cell_sizes, strict=True))
    nees = np.concatenate([r.nees for r in results])
    nees_pb = np.concatenate([r.nees_pb for r in results])
    lo, hi = NEES_BAND_2DOF

    def frac(v: np.ndarray) -> float:
        return float(np.mean((v >= lo) & (v <= hi))) if len(v) else math.nan

    cost = statistics.median(c for r in results for c in r.cost_us)
    print(f"pooled RMS: odometry {odo_rms:.3f} m, payout {p_rms:.3f} m, payout+bearing {pb_rms:.3f} m")
    print(f"ratio to odometry: payout {p_rms / odo_rms:.3f}, payout+bearing {pb_rms / odo_rms:.3f}")
    print(f"worst run payout RMS / D = {over_cell:.3f} (target <= 0.25)")
    print(
        f"NEES (xy, 2 dof) inside 95% band [{lo}, {hi}]: payout {frac(nees):.3f}, "
        f"payout+bearing {frac(nees_pb):.3f}; mean NEES {float(np.mean(nees)):.2f} / "
        f"{float(np.mean(nees_pb)):.2f} (ideal 2)"
    )
    wall = time.perf_counter() - wall0
    print(f"frame cost (predict + updates, payout EKF) median {cost:.1f} us; wall {wall:.1f} s")
    out = {
        "odometry_rms_m": round(odo_rms, 4),
        "payout_rms_m": round(p_rms, 4),
        "payout_bearing_rms_m": round(pb_rms, 4),
        "payout_rms_over_cell": round(over_cell, 4),
        "improvement_x": round(odo_rms / p_rms, 2),
        "nees_in_band": round(frac(nees), 3),
        "frame_cost_us": round(cost, 1),
    }
    print(json.dumps(out))
    return 0
