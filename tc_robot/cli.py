"""The `tc-robot` command line: one subcommand per module, imported only when used.

Each command module under tc_robot/commands (and each benchmark under tc_robot/bench) provides
`add_arguments(parser)` and `run(args) -> int`, so start-up stays fast and a broken optional
module cannot stop `tc-robot estop` from working.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("tc_robot.commands.run", "run tethered coverage on a robot (or --emulator)"),
    "sim": ("tc_robot.commands.sim", "fast simulation on a virtual clock (--ideal: planner only)"),
    "emulate": ("tc_robot.commands.emulate", "emulate a Create and its tether reel on pseudo-terminals"),
    "worlds": ("tc_robot.commands.worlds", "list the bundled worlds"),
    "decode": ("tc_robot.commands.decode", "decode a raw capture of the robot's serial output"),
    "estop": ("tc_robot.commands.estop", "stop the wheels and leave the robot in Passive"),
    "replay": ("tc_robot.commands.replay", "replay a flight-recorder log through the core"),
    "report": ("tc_robot.commands.report", "draw a run from its flight-recorder log"),
    "watch": ("tc_robot.commands.watch", "follow a run's flight log while the daemon writes it"),
    "calibrate": ("tc_robot.commands.calibrate", "fit a calibration from a logged calibration run"),
}

BENCHES: dict[str, tuple[str, str]] = {
    "parser": ("tc_robot.bench.parser", "stream parser throughput"),
    "emulator": ("tc_robot.bench.emulator", "emulator CPU share and in-memory speed"),
    "coverage": ("tc_robot.bench.coverage", "planner coverage and path length over worlds"),
    "planner": ("tc_robot.bench.planner", "planner decision and potential times"),
    "localization": ("tc_robot.bench.localization", "EKF accuracy against odometry only"),
    "fullstack": ("tc_robot.bench.fullstack", "full daemon on the in-memory emulator"),
}


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tc-robot", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(_module=module)
        if name == wanted:
            importlib.import_module(module).add_arguments(p)
    bench = sub.add_parser("bench", help="benchmarks (run them on the robot's own computer)")
    bsub = bench.add_subparsers(dest="bench", metavar="NAME")
    bsub.required = True
    bench_wanted = None
    if wanted == "bench":
        rest = argv[argv.index("bench") + 1 :]
        bench_wanted = next((a for a in rest if not a.startswith("-")), None)
    for name, (module, help_) in BENCHES.items():
        p = bsub.add_parser(name, help=help_, description=help_)
        p.set_defaults(_module=module)
        if name == bench_wanted:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    from tc_robot.shell.allocator import keep_freed_memory

    keep_freed_memory()
    module = importlib.import_module(args._module)
    return int(module.run(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
