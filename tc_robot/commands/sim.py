"""`tc-robot sim WORLD`: fast simulation, refereed; the referee's JSON object is the last stdout line.

Without --ideal it runs the whole daemon core (codec, EKF, tracker, planner, motion, safety) on the
in-memory emulator and a virtual clock: every byte still goes through the Open Interface codec.
With --ideal it runs only the planner, with perfect motion and perfect sensing of the neighbours.
"""

from __future__ import annotations

import json


def add_arguments(parser) -> None:
    parser.add_argument("world", help="bundled world name or a world file (.toml / map_server .yaml)")
    parser.add_argument("--ideal", action="store_true", help="planner only: perfect motion and sensing")
    parser.add_argument("--planner", choices=("tc", "offline", "greedy"), default="tc")
    parser.add_argument("--margin", type=float, default=0.0, help="cable margin under L in metres")
    parser.add_argument("--json", action="store_true", help="print only the referee's JSON object")
    parser.add_argument("--events", action="store_true", help="print the planner's events (JSON lines)")
    parser.add_argument("--profile", default="create2", help="firmware profile (full stack)")
    parser.add_argument("--seed", type=int, default=0, help="emulator noise seed (full stack)")
    parser.add_argument("--noise", choices=("none", "realistic"), default="realistic", help="(full stack)")
    parser.add_argument("--log", help="write the flight log (MCAP) to this file (full stack)")
    parser.add_argument("--max-sim-s", type=float, default=7200.0, help="give up after this much sim time")


def run(args) -> int:
    from tc_robot.errors import ConfigError
    from tc_robot.world import load_world

    try:
        world = load_world(args.world)
    except ConfigError as e:
        print(f"tc-robot sim: {e}")
        return 2
    if not args.ideal:
        return _fullstack(args, world)
    from tc_robot.emulator.ideal import run_ideal

    result = run_ideal(world, args.planner, margin=args.margin)
    rep = result.report
    if args.events:
        for e in result.events:
            print(json.dumps(e.to_dict()))
    if not args.json:
        kinds: dict[str, int] = {}
        for e in result.events:
            kinds[e.kind] = kinds.get(e.kind, 0) + 1
        print(
            f"world {world.name}: planner {args.planner}, D = {world.cell_size} m, L = {world.cable_length} m"
        )
        print(
            f"coverage {rep['visited_cells']}/{rep['accessible_cells']} cells "
            f"({100 * rep['coverage']:.1f}%), "
            f"path {rep['path_length_m']:.2f} m = {rep['ratio']:.3f} x nD"
        )
        print(
            f"cable crossings {rep['cable_crossings']}, max payout {rep['max_payout_m']:.3f} m "
            f"of {rep['cable_length_m']:.3f} m, returned to base {rep['returned_to_base']}"
        )
        print("events: " + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items())))
    print(json.dumps(rep))
    ok = rep["cable_crossings"] == 0 and rep["returned_to_base"] and rep["over_tension_events"] == 0
    return 0 if ok else 1


def _fullstack(args, world) -> int:
    import shutil
    import tempfile
    from pathlib import Path

    from tc_robot.shell.simloop import run_fullstack

    rec = None
    if args.log:
        from tc_robot.shell.recorder import FlightRecorder

        rec = FlightRecorder(Path(tempfile.mkdtemp(prefix="tc-robot-sim-")), recover_unfinished=False)
    try:
        res = run_fullstack(
            world,
            profile=args.profile,
            seed=args.seed,
            noise=args.noise,
            recorder=rec,
            max_sim_s=args.max_sim_s,
        )
    finally:
        if rec is not None:
            rec.close()
    rep = res.report
    if rec is not None:
        dest = Path(args.log)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(rec.path), dest)
    if not args.json:
        print(
            f"world {world.name}: profile {args.profile}, seed {args.seed}, noise {args.noise}; "
            f"{res.sim_time_s:.1f} s simulated in {res.wall_s:.1f} s ({res.x_realtime:.0f}x real time)"
        )
        print(
            f"coverage {rep['visited_cells']}/{rep['accessible_cells']} cells "
            f"({100 * rep['coverage']:.1f}%), "
            f"path {rep['path_length_m']:.2f} m = {rep['ratio']:.3f} x nD, collisions {rep['collisions']}"
        )
        print(
            f"cable crossings {rep['cable_crossings']}, over-tension {rep['over_tension_events']}, "
            f"max payout {rep['max_payout_m']:.3f} m of {rep['cable_length_m']:.3f} m, "
            f"returned to base {rep['returned_to_base']}, daemon ended: {res.status['state']}"
        )
        if args.log:
            print(f"flight log: {args.log}")
    print(json.dumps(rep))
    ok = rep["cable_crossings"] == 0 and rep["returned_to_base"] and rep["over_tension_events"] == 0
    return 0 if ok else 1
