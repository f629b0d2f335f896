"""`tc-robot replay LOG.mcap --check`: feed a flight log's inputs through the core again.

With --check it exits 1, printing the first difference of each stream, unless every command byte
(`/oi/tx`) and every planner decision (`/planner/event`) comes out identical. That is the
regression test for field logs: keep yesterday's log, upgrade, replay.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="a tc-robot flight log (.mcap)")
    p.add_argument("--check", action="store_true", help="exit 1 unless the replay is identical")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")


def run(args: argparse.Namespace) -> int:
    from tc_robot.shell.replay import replay

    path = Path(args.log)
    if not path.is_file():
        print(f"tc-robot replay: {path}: no such file", file=sys.stderr)
        return 2
    try:
        result = replay(path)
    except (ValueError, KeyError) as e:
        print(f"tc-robot replay: {path}: {e}", file=sys.stderr)
        return 2
    s = result.summary()
    print(
        f"{path}: {s['inputs']} inputs replayed; commands {s['commands_replayed']}/{s['commands_recorded']}, "
        f"planner events {s['events_replayed']}/{s['events_recorded']}: "
        + ("identical" if result.identical else "DIFFERENT")
    )
    for d in result.differences:
        print(d.describe())
    if args.json:
        print(json.dumps(s))
    if args.check and not result.identical:
        return 1
    return 0
