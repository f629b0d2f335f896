"""`tc-robot watch [LOG.mcap | DIR]`: follow a run's flight log while the daemon writes it.

Prints the daemon's log lines as they are recorded and a status line every few seconds of the
run's own clock (state, coverage, payout, position sigma, bumps), and ends by itself when the
run's log is finished. Given a directory (default: the daemon's log directory), it follows the
newest log there and moves on to the next file when the recorder rotates.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

LEVELS = {1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "FATAL"}
# The recorder rotates by finishing a file, then opening the next: in a directory, a finished
# file is the end of the run only once no successor has appeared for this long.
ROTATION_GRACE_S = 2.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "log",
        type=Path,
        nargs="?",
        default=None,
        metavar="LOG.mcap|DIR",
        help="a flight log, or a directory to follow the newest one in (default: the daemon's logs/)",
    )
    parser.add_argument(
        "--every", type=float, default=5.0, help="a status line every this many run seconds (default 5)"
    )
    parser.add_argument("--once", action="store_true", help="print what is recorded so far and exit")
    parser.add_argument("--timeout", type=float, default=None, help="give up after this many wall seconds")


def _logs(d: Path) -> list[Path]:
    """The flight logs in d, oldest first (by modification time: a rotated file is finished
    before the next is opened)."""
    # iterdir, not glob: glob takes a directory this user may not read for an empty one ("no
    # flight log yet"), where iterdir raises the PermissionError that says what is wrong.
    logs = (p for p in d.iterdir() if p.suffix == ".mcap" and p.is_file())
    return sorted(logs, key=lambda p: (p.stat().st_mtime, p.name))


def _newest(d: Path) -> Path | None:
    logs = _logs(d)
    return logs[-1] if logs else None


def _next(d: Path, after: Path) -> Path | None:
    """The log that follows `after` in d (the next file of a rotation), if there is one yet."""
    logs = _logs(d)
    k = logs.index(after) + 1 if after in logs else len(logs)
    return logs[k] if k < len(logs) else None


def _status_line(t: float, s: dict) -> str:
    sigma = s.get("sigma_xy_m")
    payout = s.get("payout_m")
    parts = [
        f"{t:9.2f}  status  {s.get('state', '?'):<9}",
        f"covered {s.get('cells_covered', '?')} of {s.get('cells_known', '?')} known cells",
        f"payout {payout:.2f} m" if isinstance(payout, (int, float)) else "payout -",
        f"sigma {100 * sigma:.1f} cm" if isinstance(sigma, (int, float)) else "sigma -",
        f"bumps {s.get('bumps', 0)}",
    ]
    if s.get("hold"):
        parts.append(f"hold: {s['hold']}")
    if s.get("aborting"):
        parts.append(f"aborting: {s['aborting']}")
    return "  ".join(parts)


def run(args: argparse.Namespace) -> int:
    try:
        return _watch(args)
    except PermissionError as e:
        # The unit's logs are 0750/0640, owned by the daemon's user and group (systemd/).
        print(
            f"tc-robot watch: {e.filename}: permission denied; the daemon's flight logs are"
            " readable by its group: add this user to it (sudo usermod -aG tc-robot $USER, then"
            " log in again) or run watch with sudo",
            file=sys.stderr,
        )
        return 1
    except OSError as e:
        print(f"tc-robot watch: {e}", file=sys.stderr)
        return 1


def _watch(args: argparse.Namespace) -> int:
    from tc_robot.shell.logread import LogFollower, is_finished

    target: Path = args.log
    if target is None:
        from tc_robot.paths import default_log_dir

        target = default_log_dir()
    follow_dir = target.is_dir()
    if not follow_dir and not target.exists():
        print(f"tc-robot watch: {target}: no such file or directory", file=sys.stderr)
        return 2
    deadline = None if args.timeout is None else time.monotonic() + args.timeout
    path = _newest(target) if follow_dir else target
    while path is None:  # an empty directory: wait for the daemon to start a log
        if args.once or (deadline is not None and time.monotonic() > deadline):
            print(f"tc-robot watch: {target}: no flight log yet", file=sys.stderr)
            return 1
        time.sleep(0.5)
        path = _newest(target)
    print(f"following {path}", flush=True)
    follower = LogFollower(path)
    last_status_t = None
    reported = 0  # damaged records said so far
    finished_at: float | None = None  # when the followed file was first seen finished
    status: tuple[float, dict] | None = None
    try:
        while True:
            # Whether it was finished before this poll: then the poll has read it to its end.
            finished = is_finished(path)
            try:
                msgs = follower.poll(["/log", "/status", "/referee"])
            except ValueError as e:
                print(f"tc-robot watch: {e}", file=sys.stderr)
                return 1
            while reported < len(follower.damaged):  # skipped, the rest read on
                print(f"tc-robot watch: skipped {follower.damaged[reported]}", file=sys.stderr, flush=True)
                reported += 1
            for m in msgs:
                t = float(m.payload.get("t", m.log_time_ns / 1e9))
                if m.topic == "/log":
                    level = LEVELS.get(int(m.payload.get("level", 2)), "INFO")
                    print(f"{t:9.2f}  {level:<5}   {m.payload.get('message', '')}", flush=True)
                elif m.topic == "/status":
                    status = (t, m.payload)
                    if last_status_t is None or t - last_status_t >= args.every:
                        print(_status_line(t, m.payload), flush=True)
                        last_status_t = t
                elif m.topic == "/referee":  # an emulated run: the ground truth
                    r = m.payload
                    print(
                        f"{t:9.2f}  referee coverage {100 * float(r.get('coverage', 0.0)):.1f}%"
                        f"  l/nD {float(r.get('ratio', 0.0)):.3f}  crossings {r.get('cable_crossings')}"
                        f"  over-tension {r.get('over_tension_events')}  home {r.get('returned_to_base')}",
                        flush=True,
                    )
            if finished and follow_dir:
                nxt = _next(target, path)
                if nxt is not None:  # the recorder rotated: the run goes on in the next file
                    path, follower, reported, finished_at = nxt, LogFollower(nxt), 0, None
                    print(f"following {path}", flush=True)
                    continue
                finished_at = finished_at or time.monotonic()
                if not args.once and time.monotonic() - finished_at < ROTATION_GRACE_S:
                    time.sleep(0.2)
                    continue
            if finished or args.once:
                if status is not None and status[0] != last_status_t:
                    print(_status_line(*status), flush=True)
                if finished:
                    print(f"{path}: finished", flush=True)
                return 0
            if deadline is not None and time.monotonic() > deadline:
                print(f"tc-robot watch: {path}: still being written after {args.timeout} s", file=sys.stderr)
                return 1
            time.sleep(0.2)
    except KeyboardInterrupt:
        return 0
