"""`tc-robot bench coverage`: tc, offline and greedy in the ideal simulation over a set of worlds.

A table of n (accessible cells), coverage, l/(nD) and planner time per world and planner, tc's
ratio to each baseline; the last line is one JSON object with the summary. `--random N` adds N
seeded random worlds (tc against greedy, summarised: the bundled suite is small, and it is on
worlds nobody tuned for that the planner is judged).
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

PLANNERS = ("tc", "offline", "greedy")


def add_arguments(parser) -> None:
    parser.add_argument("--worlds", metavar="DIR", help="also every world .toml / map_server .yaml in DIR")
    parser.add_argument("--only-dir", action="store_true", help="skip the bundled worlds")
    parser.add_argument("--random", type=int, default=0, metavar="N", help="also N random worlds")
    parser.add_argument("--random-seed", type=int, default=1000, help="first seed (default 1000)")
    parser.add_argument(
        "--random-kind",
        choices=("cycle", "any"),
        default="cycle",
        help="cycle: the kinds in turn (room, boxes, ...); any: each seed picks its own",
    )


def world_list(args) -> list:
    from tc_robot.world import bundled_world_names, load_world

    worlds = [] if args.only_dir else [load_world(n) for n in bundled_world_names()]
    if args.worlds:
        for p in sorted(Path(args.worlds).iterdir()):
            if p.suffix in (".toml", ".yaml", ".yml") and "." not in p.stem:
                worlds.append(load_world(p))
    return worlds


def run(args) -> int:
    from tc_robot.emulator.ideal import run_ideal

    rows = []
    print(
        f"{'world':<22}{'n':>6}  "
        + "".join(f"{p + ' cov':>14}{'l/nD':>7}{'ms':>7}" for p in PLANNERS)
        + f"{'tc/off':>8}{'tc/gr':>7}"
    )
    for world in world_list(args):
        res = {}
        for name in PLANNERS:
            r = run_ideal(world, name)
            res[name] = (r.report, 1000 * sum(r.decision_s))
        n = res["tc"][0]["accessible_cells"]
        line = f"{world.name:<22}{n:>6}  "
        for name in PLANNERS:
            rep, ms = res[name]
            line += f"{100 * rep['coverage']:>13.1f}%{rep['ratio']:>7.3f}{ms:>7.0f}"
        tc_r = res["tc"][0]["ratio"]
        off_r = res["offline"][0]["ratio"]
        gr_r = res["greedy"][0]["ratio"]
        line += f"{tc_r / off_r if off_r else 0:>8.3f}{tc_r / gr_r if gr_r else 0:>7.3f}"
        print(line, flush=True)
        rows.append(res)
    extra = _random_worlds(args) if args.random > 0 else {}
    if not rows:
        print(json.dumps({"worlds": 0, **_rounded(extra)}))
        return 0 if extra else 1
    summary = {
        "worlds": len(rows),
        "tc_min_coverage": min(r["tc"][0]["coverage"] for r in rows),
        "tc_mean_ratio": statistics.fmean(r["tc"][0]["ratio"] for r in rows),
        "tc_max_ratio": max(r["tc"][0]["ratio"] for r in rows),
        "offline_mean_ratio": statistics.fmean(r["offline"][0]["ratio"] for r in rows),
        "greedy_mean_ratio": statistics.fmean(r["greedy"][0]["ratio"] for r in rows),
        "tc_crossings": sum(r["tc"][0]["cable_crossings"] for r in rows),
        **extra,
    }
    print(json.dumps(_rounded(summary)))
    return 0


def _rounded(figures: dict) -> dict:
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in figures.items()}


def _random_worlds(args) -> dict:
    """tc and greedy on args.random seeded random worlds: a line of figures, and their keys."""
    from tc_robot.emulator.ideal import run_ideal
    from tc_robot.world.random_worlds import KINDS, random_world

    tc, gr, bad = [], [], 0
    for i in range(args.random):
        kind = KINDS[i % len(KINDS)] if args.random_kind == "cycle" else None
        world = random_world(args.random_seed + i, kind)
        t = run_ideal(world, "tc").report
        tc.append(t["ratio"])
        gr.append(run_ideal(world, "greedy").report["ratio"])
        bad += t["coverage"] < 1.0 or t["cable_crossings"] > 0 or not t["returned_to_base"]
    last = args.random_seed + args.random - 1
    worse = sum(a > b + 1e-9 for a, b in zip(tc, gr, strict=True))
    better = sum(a < b - 1e-9 for a, b in zip(tc, gr, strict=True))
    print(
        f"random worlds ({args.random}, seeds {args.random_seed}-{last}, kinds {args.random_kind}):"
        f" tc l/nD {statistics.fmean(tc):.4f}, greedy {statistics.fmean(gr):.4f};"
        f" tc better on {better}, worse on {worse}; tc not 100 % / crossing / not home on {bad}"
    )
    return {
        "random_worlds": args.random,
        "random_tc_mean_ratio": statistics.fmean(tc),
        "random_greedy_mean_ratio": statistics.fmean(gr),
        "random_tc_failures": bad,
    }
