"""`tc-robot report LOG.mcap -o report.png`: draw a run from its flight-recorder log."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, metavar="LOG.mcap", help="flight-recorder log (finished or not)")
    parser.add_argument(
        "-o", "--output", type=Path, default=None, help="PNG to write (default: LOG with .png)"
    )
    parser.add_argument(
        "--cable-instants",
        type=int,
        default=3,
        metavar="N",
        help="also draw the cable at N earlier instants (default 3; 0: only at the end)",
    )


def run(args: argparse.Namespace) -> int:
    from tc_robot.shell.report import draw_report, load_run

    log: Path = args.log
    if not log.is_file():
        print(f"tc-robot report: {log}: no such file", file=sys.stderr)
        return 2
    out = args.output or log.with_suffix(".png")
    data = load_run(log)
    if data.grid is None and not len(data.path):
        print(f"tc-robot report: {log}: no /grid and no pose messages to draw", file=sys.stderr)
        return 1
    draw_report(data, out, cable_instants=max(0, args.cable_instants))
    cov = data.coverage()
    print(f"{out}" + (f"  (coverage {100 * cov:.1f}%)" if cov is not None else ""))
    return 0
