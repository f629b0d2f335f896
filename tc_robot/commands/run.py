"""`tc-robot run`: tethered coverage on a robot, or with --emulator on the built-in emulator.

With --emulator the emulated Create and its reel are served on real pseudo-terminals in this
process, and the daemon talks to them through those ptys exactly as it would to /dev/irobot; at the
end the referee's JSON object is the last stdout line.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
import tempfile
from pathlib import Path

from tc_robot.errors import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="TOML configuration file (see systemd/tc-robot.toml)")
    p.add_argument("--port", help="the Create's serial port (default /dev/irobot)")
    p.add_argument("--tether-port", help="the tether reel's serial port (default /dev/tc-reel)")
    p.add_argument("--profile", help="firmware profile name or file (default create2)")
    p.add_argument("--calibration", help="calibration name or file (default: calibration/default.toml)")
    p.add_argument("--log-dir", help="flight-recorder directory (default: logs/)")
    p.add_argument("--no-log", action="store_true", help="do not record a flight log")
    p.add_argument("--planner", choices=("tc", "greedy"))
    p.add_argument("--cable-length", type=float, dest="cable_length_m", help="L in metres")
    p.add_argument("--cell-size", type=float, dest="cell_size_m", help="D in metres")
    p.add_argument(
        "--world",
        help="take D, L and S from this world file or bundled world (for a room described as a world)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument(
        "--emulator",
        nargs="?",
        const="",
        metavar="WORLD",
        help="run against the built-in emulator on pseudo-terminals (default world if none given)",
    )
    p.add_argument("--seed", type=int, default=0, help="emulator noise seed")
    p.add_argument("--noise", choices=("none", "realistic"), default="realistic", help="emulator noise")
    p.add_argument("--time-scale", type=float, default=1.0, help="emulated seconds per wall second")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return _run(args)
    except ConfigError as e:
        print(f"tc-robot run: refusing to start: {e}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    from tc_robot.config import RunConfig, load_config, with_overrides
    from tc_robot.core.calibration import load_calibration
    from tc_robot.core.profiles import load_profile

    cfg = load_config(args.config) if args.config else RunConfig()
    cfg = with_overrides(
        cfg,
        port=args.port,
        tether_port=args.tether_port,
        profile=args.profile,
        calibration=args.calibration,
        log_dir=args.log_dir,
        planner=args.planner,
        cable_length_m=args.cable_length_m,
        cell_size_m=args.cell_size_m,
    )
    if args.world and args.emulator is None:
        from tc_robot.shell.simloop import config_for_world
        from tc_robot.world import load_world

        cfg = config_for_world(load_world(args.world), cfg)
    profile = load_profile(cfg.profile)
    calibration = load_calibration(cfg.calibration, profile)
    server = None
    world = None
    if args.emulator is not None:
        from tc_robot.emulator.server import EmulatorServer
        from tc_robot.shell.simloop import config_for_world
        from tc_robot.world import default_world_name, load_world

        world = load_world(args.emulator or args.world or default_world_name())
        tmp = Path(tempfile.mkdtemp(prefix="tc-robot-emu-"))
        server = EmulatorServer(
            world,
            profile,
            seed=args.seed,
            noise=args.noise,
            pty_link=str(tmp / "irobot"),
            tether_pty_link=str(tmp / "reel"),
            time_scale=args.time_scale,
        )
        paths = server.start_in_thread()
        cfg = config_for_world(world, cfg, port=paths["oi"], tether_port=paths["tether"])
        print(f"emulator: world {world.name} on {paths['oi']} (reel {paths['tether']})", file=sys.stderr)
    recorder = None
    if not args.no_log:
        from tc_robot.paths import default_log_dir
        from tc_robot.shell.recorder import FlightRecorder

        recorder = FlightRecorder(
            Path(cfg.log_dir) if cfg.log_dir else default_log_dir(), recover_unfinished="background"
        )
        from tc_robot.shell.metadata import write_run_metadata

        write_run_metadata(recorder, cfg, profile, calibration, world, seed=args.seed, noise=args.noise)
        # One write of the whole line: the background recovery of older logs may be logging to
        # stderr at this moment, and print's separate write of the newline let its record in
        # before it (tools that read this line then got the path with the record glued on).
        print(f"flight log: {recorder.path}\n", end="", file=sys.stderr, flush=True)
    from tc_robot.shell.daemon import Daemon

    daemon = Daemon(cfg, profile, calibration, recorder=recorder, progress=None if args.quiet else sys.stderr)
    if server is not None:
        daemon.truth = server  # the emulator's ground truth goes into the log too
    try:
        result = asyncio.run(daemon.run())
    except ConnectionError as e:
        print(f"tc-robot run: {e}", file=sys.stderr)
        print(json.dumps({"reason": str(e), "status": None}))
        return 2
    finally:
        report = server.stop() if server is not None else None
        if recorder is not None:
            if report is not None:
                recorder.write("/referee", daemon.clock(), {"t": daemon.clock(), **report})
            recorder.close()
    print(f"run ended: {result.reason}", file=sys.stderr)
    out = {"reason": result.reason, "status": result.status}
    if report is not None:
        out = {**report, "daemon": out}
    print(json.dumps(out))
    return result.exit_code
