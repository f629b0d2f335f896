"""`tc-robot calibrate`: fit a calibration from a logged calibration run, or perform the run.

    tc-robot calibrate LOG.mcap -o calibration/NAME.toml [--leg-m 2.400 | --reference wheels]
    tc-robot calibrate --drive --emulator [--world W --seed N] [--log-dir DIR] [-o OUT]

The run (docs/calibration.md): start at S on open floor, drive straight out `--leg` metres, spin
two turns CCW and two CW, turn half round, drive back to S. The fit uses the raw /oi/rx and
/tether/rx bytes of the log with their times, so a log of any run with straight legs and spins works.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from tc_robot.errors import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", nargs="?", help="flight-recorder log (MCAP) of a calibration run")
    p.add_argument("-o", "--output", help="write the fitted calibration here (TOML)")
    p.add_argument("--profile", help="firmware profile (default: the log's, else create2)")
    p.add_argument("--base", default="default", help="calibration whose noise figures are kept")
    p.add_argument(
        "--reference",
        choices=("reel", "leg", "wheels"),
        default="reel",
        help="length standard: the reel (default), a tape-measured leg, or the wheels",
    )
    p.add_argument("--leg-m", type=float, help="tape-measured distance S to the far stop (implies leg)")
    p.add_argument("--drive", action="store_true", help="perform the calibration run first")
    p.add_argument("--emulator", action="store_true", help="drive the in-process emulator")
    p.add_argument("--port", help="robot serial port (real robot)")
    p.add_argument("--tether-port", help="tether reel serial port (real robot)")
    p.add_argument("--world", default="empty-room", help="emulator world")
    p.add_argument("--seed", type=int, default=0, help="emulator noise seed")
    p.add_argument("--leg", type=float, default=2.0, help="length of the straight leg, m")
    p.add_argument("--log-dir", help="with --drive: also write the run's MCAP log here")


def _profile_name_from_log(path: str) -> str | None:
    try:
        from tc_robot.shell.logread import read_metadata

        meta = read_metadata(path).get("profile", {})
    except Exception:  # a log without readable metadata: fall back to --profile / create2
        return None
    return meta.get("name")


def _rx_from_log(path: str) -> tuple[list[tuple[float, bytes]], list[tuple[float, bytes]]]:
    import base64

    from tc_robot.shell.logread import read_log

    oi, teth = [], []
    for msg in read_log(path, topics=["/oi/rx", "/tether/rx"]):
        data = base64.b64decode(msg.payload.get("data", ""))
        (oi if msg.topic == "/oi/rx" else teth).append((msg.t, data))
    return oi, teth


def fit_and_report(oi, teth, profile, args, note: str = "") -> int:
    from tc_robot.core.calibration import fit_calibration, load_calibration, run_from_rx, save_calibration

    base = load_calibration(args.base, profile)
    run_ = run_from_rx(oi, teth, profile)
    print(
        f"{len(run_.odo_t)} odometry frames, {len(run_.teth_t)} tether readings"
        f"{'' if run_.has_bearing else ' (no bearing: wheel base and left/right difference not fitted)'}"
    )
    try:
        fit = fit_calibration(run_, profile, base, reference=args.reference, leg_m=args.leg_m)
    except ValueError as e:
        print(f"calibrate: {e}", file=sys.stderr)
        return 2
    for line in fit.report_lines():
        print(line)
    if note:
        print(note)
    if args.output:
        header = f"fitted by tc-robot calibrate from {args.log or 'a --drive run'}\n" + "\n".join(
            fit.report_lines()
        )
        save_calibration(fit.calibration, args.output, header=header)
        print(f"wrote {args.output}")
    return 0


def run(args: argparse.Namespace) -> int:
    from tc_robot.core.profiles import load_profile

    try:
        if args.drive:
            if args.emulator:
                return drive_emulator(args)
            print(
                "calibrate --drive on a real robot (--port/--tether-port) is not implemented yet; "
                "record a run with `tc-robot run` driving the pattern in docs/calibration.md and "
                "fit its log",
                file=sys.stderr,
            )
            return 2
        if not args.log:
            print("calibrate: give a LOG.mcap or --drive", file=sys.stderr)
            return 2
        if not Path(args.log).is_file():
            print(f"calibrate: {args.log}: no such file", file=sys.stderr)
            return 2
        name = args.profile or _profile_name_from_log(args.log) or "create2"
        profile = load_profile(name)
        oi, teth = _rx_from_log(args.log)
        return fit_and_report(oi, teth, profile, args)
    except ConfigError as e:
        print(f"calibrate: {e}", file=sys.stderr)
        return 2


# --- the calibration drive ------------------------------------------------------------------------


class CalibrationDrive:
    """Open-loop pattern on nominal odometry: turn 45°, out `leg` m, 2 turns CCW, 2 CW, half turn, back.

    `step(pose)` takes the nominal dead-reckoning pose and returns (right, left) mm/s or None (done).
    Nominal odometry is good to ~1% here, which is all the pattern needs: the fit uses the data.
    """

    def __init__(self, leg: float, speed_mm_s: int = 200, spin_mm_s: int = 100) -> None:
        # S sits in a corner cell with the walls at the robot's radius: leave diagonally first.
        self.legs = [
            ("spin", math.pi / 4),
            ("line", leg),
            ("spin", 4 * math.pi),
            ("spin", -4 * math.pi),
            ("spin", math.pi),
            ("line", leg),
        ]
        self.speed, self.spin = speed_mm_s, spin_mm_s
        self._start: tuple[float, float, float] | None = None
        self._turned = 0.0
        self._last_th = 0.0

    def step(self, pose: tuple[float, float, float]) -> tuple[int, int] | None:
        while self.legs:
            kind, amount = self.legs[0]
            if self._start is None:
                self._start, self._turned, self._last_th = pose, 0.0, pose[2]
            if kind == "line":
                if math.hypot(pose[0] - self._start[0], pose[1] - self._start[1]) < amount:
                    return (self.speed, self.speed)
            else:
                self._turned += math.remainder(pose[2] - self._last_th, math.tau)
                self._last_th = pose[2]
                if abs(self._turned) < abs(amount):
                    s = int(math.copysign(self.spin, amount))
                    return (s, -s)
            self.legs.pop(0)
            self._start = None
            return (0, 0)
        return None


def emulator_calibration_rx(world, profile, seed: int, leg: float, rec=None):
    """Drive the calibration pattern in the in-process emulator; (oi_rx, tether_rx, sim)."""
    from tc_robot.core.calibration import Calibration
    from tc_robot.core.ekf import Localizer
    from tc_robot.core.oi import commands as oic
    from tc_robot.core.oi.stream import StreamParser
    from tc_robot.emulator.simulation import Simulation

    sim = Simulation(world, profile, seed=seed, noise="realistic")
    dead = Localizer(profile, Calibration(), world.base, use_payout=False, use_bearing=False)
    drive = CalibrationDrive(leg)
    sp = StreamParser(expected_ids=profile.stream_packets)
    oi_rx: list[tuple[float, bytes]] = []
    teth_rx: list[tuple[float, bytes]] = []
    t = 0.0
    for cmd in (oic.start(), oic.safe(), oic.stream(list(profile.stream_packets))):
        sim.receive_oi(cmd, t)
    last = None
    while t < 600.0:
        t = max(sim.next_event_time(), t + 1e-6)
        oi_b, teth_b = sim.advance(t)
        if teth_b:
            teth_rx.append((t, teth_b))
            if rec:
                rec.write_bytes("/tether/rx", t, teth_b)
        if not oi_b:
            continue
        oi_rx.append((t, oi_b))
        if rec:
            rec.write_bytes("/oi/rx", t, oi_b)
        for fr in sp.feed(oi_b, t):
            dead.on_odometry(fr.values, t)
        wheels = drive.step(dead.odometry_only_pose)
        if wheels is None:
            break
        if wheels != last:
            sim.receive_oi(oic.drive_direct(*wheels), t)
            last = wheels
    sim.receive_oi(oic.drive_direct(0, 0), t)
    return oi_rx, teth_rx, sim


def drive_emulator(args: argparse.Namespace) -> int:
    from tc_robot.core.profiles import load_profile
    from tc_robot.world.load import load_world

    profile = load_profile(args.profile or "create2")
    world = load_world(args.world)
    rec = None
    if args.log_dir:
        from tc_robot.shell.recorder import FlightRecorder

        rec = FlightRecorder(args.log_dir, prefix="calibration")
        rec.metadata("profile", {"name": profile.name})
    oi_rx, teth_rx, sim = emulator_calibration_rx(world, profile, args.seed, args.leg, rec)
    if rec:
        rec.close()
        print(f"log: {rec.path}")
    n = sim.noise
    truth = (
        f"emulator truth (seed {args.seed}): wheel_scale_left {n.scale_left:.6f}, "
        f"wheel_scale_right {n.scale_right:.6f}, wheel_base_m {profile.wheel_base_m * n.base_scale:.6f}"
    )
    return fit_and_report(oi_rx, teth_rx, profile, args, note=truth)
