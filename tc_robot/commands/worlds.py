"""`tc-robot worlds`: list the bundled worlds (or describe given world files)."""

from __future__ import annotations

import argparse
import json
import sys

from tc_robot.errors import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "worlds", nargs="*", metavar="WORLD", help="world names or files (default: all bundled)"
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per world, as a JSON list")
    parser.add_argument(
        "--show", action="store_true", help="also draw each world's grid (S base, . free, # blocked)"
    )


def describe(world) -> dict:
    from tc_robot.emulator.referee import accessible_cells

    free = world.free_cells()
    acc = accessible_cells(world)
    d = world.cell_size
    return {
        "name": world.name,
        "cols": world.cols,
        "rows": world.rows,
        "cell_size_m": d,
        "cable_length_m": world.cable_length,
        "l_over_d": round(world.cable_length / d, 3),
        "free_cells": int(free.sum()),
        "accessible_cells": int(acc.sum()),
        "base": list(world.base),
        "source": world.source,
        "description": world.description,
    }


def draw(world) -> str:
    """Top row first; ':' marks free cells beyond the cable's reach."""
    from tc_robot.emulator.referee import accessible_cells

    free, acc = world.free_cells(), accessible_cells(world)
    lines = []
    for r in range(world.rows - 1, -1, -1):
        row = []
        for c in range(world.cols):
            ch = "S" if (c, r) == world.base_cell else "." if acc[c, r] else ":" if free[c, r] else "#"
            row.append(ch)
        lines.append("".join(row))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from tc_robot.world import bundled_world_names, default_world_name, load_world

    names = args.worlds or bundled_world_names()
    try:
        worlds = [load_world(n) for n in names]
    except ConfigError as e:
        print(f"tc-robot worlds: {e}", file=sys.stderr)
        return 2
    rows = [describe(w) for w in worlds]
    if args.json:
        print(json.dumps(rows))
        return 0
    default = default_world_name()
    print(f"{'name':<18} {'cells':>7} {'D m':>5} {'L m':>6} {'L/D':>5} {'free':>5} {'reach':>5}  description")
    for w, row in zip(worlds, rows, strict=True):
        mark = " (default)" if row["name"] == default and not args.worlds else ""
        size = f"{row['cols']}x{row['rows']}"
        print(
            f"{row['name']:<18} {size:>7} {row['cell_size_m']:>5.2f} {row['cable_length_m']:>6.2f} "
            f"{row['l_over_d']:>5.1f} {row['free_cells']:>5} {row['accessible_cells']:>5}  "
            f"{row['description']}{mark}"
        )
        if args.show:
            print(draw(w) + "\n")
    return 0
