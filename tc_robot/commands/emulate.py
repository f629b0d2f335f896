"""`tc-robot emulate WORLD`: an emulated Create and its tether reel on pseudo-terminals.

Prints `oi_pty=PATH` and `tether_pty=PATH` (and the devices behind any links), flushes, serves until
SIGINT/SIGTERM, then prints one JSON object (the referee's report, the final OI mode, whether the
wheels were stopped, emulator counters) as the last stdout line.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys

from tc_robot.emulator.noise import MODES
from tc_robot.emulator.oi_machine import Quirks


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("world", help="bundled world name or world file (.toml, map_server .yaml)")
    p.add_argument("--profile", default="create2", help="firmware profile (default: create2)")
    p.add_argument("--pty-link", help="create a symlink to the robot's pty here")
    p.add_argument("--tether-pty-link", help="create a symlink to the tether reel's pty here")
    p.add_argument("--port", help="serve the robot on this real serial device instead of a pty")
    p.add_argument("--tether-port", help="serve the reel on this real serial device instead of a pty")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", choices=MODES, default="realistic")
    p.add_argument("--time-scale", type=float, default=1.0, help="emulated seconds per wall second")
    p.add_argument(
        "--quirk",
        action="append",
        default=[],
        metavar="NAME[=off]",
        help=f"switch a firmware quirk on (or NAME=off): {', '.join(Quirks.NAMES)}",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="inject a fault, e.g. flip:rate=1e-4, drop:at=3, stall:at=5,for=0.5, unplug:at=10,for=2, "
        "wheel-drop:at=3,for=1, cliff:at=4, charger:at=6, reel-fault:at=7,for=1",
    )
    p.add_argument("--start-pose", type=float, nargs=3, metavar=("X", "Y", "THETA"))


def parse_quirks(items: list[str]) -> dict:
    out: dict = {}
    for item in items:
        name, _, value = item.partition("=")
        name = name.strip().replace("-", "_")
        if name not in Quirks.NAMES:
            raise ValueError(f"--quirk: unknown quirk {name!r} (known: {', '.join(Quirks.NAMES)})")
        out[name] = value.strip().lower() not in ("off", "false", "0", "no")
    return out


def run(args: argparse.Namespace) -> int:
    from tc_robot.core.profiles import load_profile
    from tc_robot.emulator.server import EmulatorServer
    from tc_robot.emulator.simulation import FaultPlan
    from tc_robot.errors import ConfigError
    from tc_robot.world import load_world

    try:
        world = load_world(args.world)
        profile = load_profile(args.profile)
        quirks = parse_quirks(args.quirk)
        faults = FaultPlan.parse(args.fault)
        server = EmulatorServer(
            world,
            profile,
            seed=args.seed,
            noise=args.noise,
            pty_link=args.pty_link,
            tether_pty_link=args.tether_pty_link,
            time_scale=args.time_scale,
            port=args.port,
            tether_port=args.tether_port,
            quirks=quirks,
            faults=faults,
            start_pose=tuple(args.start_pose) if args.start_pose else None,
        )
        paths = server.open()
    except (ConfigError, ValueError, OSError) as e:
        print(f"tc-robot emulate: {e}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.request_stop())
    print(f"oi_pty={paths['oi']}")
    print(f"tether_pty={paths['tether']}")
    print(f"oi_device={paths['oi_device']}")  # the device behind a link (same path without one)
    print(f"tether_device={paths['tether_device']}")
    print(f"world={world.name} profile={profile.name} seed={args.seed} noise={args.noise}", flush=True)
    report = server.run()
    server.stop()
    print(json.dumps(report, sort_keys=True), flush=True)
    return 0
