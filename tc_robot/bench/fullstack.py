"""`tc-robot bench fullstack`: the whole daemon on the in-memory emulator, over worlds and seeds.

Each run is the real core (codec, EKF, tracker, planner, motion, safety) fed through the in-memory
transport on a virtual clock, with the emulator's realistic noise, and the flight recorder
writing a real MCAP file; the referee judges it. Prints a table and, last, one JSON object
(`passed`: runs at 99.5 % or more, home, with no crossing or over-tension). `--seeds 9
--first-seed 9` is the sweep of seeds 9-17 the README reports.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--worlds", default="", help="comma-separated (default: every bundled world)")
    p.add_argument("--seeds", type=int, default=2, help="seeds per world (default 2)")
    p.add_argument("--first-seed", type=int, default=0, help="the first of them (default 0)")
    p.add_argument("--profile", default="create2")
    p.add_argument("--noise", choices=("none", "realistic"), default="realistic")
    p.add_argument("--no-log", action="store_true", help="do not record MCAP (measures the core alone)")


def _passed(r: dict) -> bool:
    """A run as the targets want it: 99.5 % covered, home, no crossing, no over-tension."""
    return (
        r["coverage"] >= 0.995
        and r["returned_to_base"]
        and r["cable_crossings"] == 0
        and r["over_tension_events"] == 0
    )


def run(args: argparse.Namespace) -> int:
    from tc_robot.shell.recorder import FlightRecorder
    from tc_robot.shell.simloop import run_fullstack
    from tc_robot.world import bundled_world_names, load_world

    names = [w.strip() for w in args.worlds.split(",") if w.strip()] or bundled_world_names()
    rows = []
    costs: list[float] = []
    sim_total = wall_total = 0.0
    tmp = Path(tempfile.mkdtemp(prefix="tc-robot-bench-"))
    print(
        f"{'world':<18}{'seed':>5}{'n':>6}{'coverage':>10}{'l/(nD)':>8}{'cross':>7}{'over':>6}"
        f"{'home':>6}{'sim s':>8}{'wall s':>8}{'x rt':>7}"
    )
    for name in names:
        world = load_world(name)
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            rec = (
                None
                if args.no_log
                else FlightRecorder(tmp, prefix=f"{name}-{seed}", recover_unfinished=False)
            )
            t0 = time.perf_counter()
            res = run_fullstack(
                world, profile=args.profile, seed=seed, noise=args.noise, recorder=rec, measure_frames=True
            )
            if rec is not None:
                rec.close()
            wall = time.perf_counter() - t0
            r = res.report
            rows.append(r)
            costs += res.frame_cost_ms
            sim_total += res.sim_time_s
            wall_total += wall
            print(
                f"{name:<18}{seed:>5}{r['accessible_cells']:>6}{r['coverage']:>10.4f}{r['ratio']:>8.3f}"
                f"{r['cable_crossings']:>7}{r['over_tension_events']:>6}{str(r['returned_to_base']):>6}"
                f"{res.sim_time_s:>8.1f}{wall:>8.1f}{res.sim_time_s / wall:>7.1f}"
            )
    summary = {
        "runs": len(rows),
        "passed": sum(_passed(r) for r in rows),
        "min_coverage": round(min(r["coverage"] for r in rows), 4),
        "cable_crossings": sum(r["cable_crossings"] for r in rows),
        "over_tension_events": sum(r["over_tension_events"] for r in rows),
        "all_returned": all(r["returned_to_base"] for r in rows),
        "mean_ratio": round(statistics.fmean(r["ratio"] for r in rows), 3),
        "x_realtime": round(sim_total / wall_total, 1),
        "frame_cost_ms": round(statistics.median(costs), 4) if costs else None,
    }
    print(
        f"frame cost (parse + EKF + tracker + planner + recorder), median {summary['frame_cost_ms']} ms, "
        f"p99 {sorted(costs)[int(0.99 * (len(costs) - 1))]:.3f} ms over {len(costs)} chunks"
        if costs
        else ""
    )
    print(json.dumps(summary))
    return 0
