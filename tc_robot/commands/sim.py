"""`tc-robot sim WORLD --ideal`: a planner on a world with perfect motion and sensing, refereed.

The referee's JSON object is the last stdout line. (The full-stack mode comes later.)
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


def run(args) -> int:
    from tc_robot.world import load_world

    if not args.ideal:
        print("tc-robot sim: only --ideal is available for now")
        return 2
    from tc_robot.emulator.ideal import run_ideal

    world = load_world(args.world)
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
