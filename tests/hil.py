"""Shared helpers for the hardware-in-the-loop and process tests.

Everything here runs real processes (`tc-robot emulate`, `tc-robot run`, `tc-robot estop`, ...)
that talk over real pseudo-terminals. Their stdout and stderr go to files in the test's tmp_path
(a pipe that nobody drains fills up and blocks the child), and every process started through a
`Procs` registry is killed (by its own pid) when the test ends, whether it passed or not.

The daemon stamps its flight-log messages with `time.monotonic()` of its own process; on Linux
that is CLOCK_MONOTONIC, the same clock as `time.monotonic()` here, so a test can compare the
time it sent a signal with the times in the log.
"""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from tc_robot.core.controller import stop_commands
from tc_robot.core.oi import commands as C
from tc_robot.shell.logread import LogFollower, LogMessage, read_log

TESTS = Path(__file__).resolve().parent
TINY_ROOM = TESTS / "data" / "tiny-room.toml"
CLI = [sys.executable, "-m", "tc_robot"]

# Emulated seconds per wall second for the HIL runs. Measured on a 2-core machine: the daemon
# covers tiny-room at 4x in ~20 s wall with the same result as at 1x (the daemon's watchdogs
# are in wall time, and 4x still leaves them a wide margin: a frame every 3.75 ms of wall time).
TIME_SCALE = 4.0

DRIVE_STOP = C.drive_direct(0, 0)
STOP_SEQUENCE = stop_commands()  # Drive Direct 0 0, Pause stream, Start (Passive)


# --------------------------------------------------------------------------- processes


class Proc:
    """A child process with stdout/stderr in files (`<name>.out`, `<name>.err` in workdir)."""

    def __init__(self, name: str, args: list[str], workdir: Path, env: dict | None = None) -> None:
        self.name = name
        self.args = [str(a) for a in args]
        self.out_path = workdir / f"{name}.out"
        self.err_path = workdir / f"{name}.err"
        self._out = open(self.out_path, "wb")  # noqa: SIM115 - closed in close()
        self._err = open(self.err_path, "wb")  # noqa: SIM115
        self.t_start = time.monotonic()
        self.popen = subprocess.Popen(
            self.args,
            stdin=subprocess.DEVNULL,
            stdout=self._out,
            stderr=self._err,
            cwd=workdir,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
        )

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def running(self) -> bool:
        return self.popen.poll() is None

    def send(self, sig: int) -> float:
        """Send a signal; returns time.monotonic() just before it was sent."""
        t = time.monotonic()
        self.popen.send_signal(sig)
        return t

    def wait(self, timeout: float) -> int:
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"{self.name} still running after {timeout} s\n--- stderr tail ---\n{self.stderr_tail()}"
            ) from None

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            try:
                self.popen.wait(5)
            except subprocess.TimeoutExpired:
                pass
        self.close()

    def close(self) -> None:
        for f in (self._out, self._err):
            if not f.closed:
                f.close()

    @property
    def stdout(self) -> str:
        return self.out_path.read_text(errors="replace")

    @property
    def stderr(self) -> str:
        return self.err_path.read_text(errors="replace")

    def stderr_tail(self, n: int = 30) -> str:
        return "\n".join(self.stderr.splitlines()[-n:])

    def last_json(self) -> dict:
        lines = [ln for ln in self.stdout.splitlines() if ln.strip()]
        assert lines, f"{self.name}: no stdout\n--- stderr ---\n{self.stderr_tail()}"
        try:
            return json.loads(lines[-1])
        except json.JSONDecodeError:
            raise AssertionError(f"{self.name}: last stdout line is not JSON: {lines[-1]!r}") from None

    def wait_for(self, pattern: str, timeout: float, stream: str = "stderr") -> re.Match:
        """Wait until `pattern` (a regex) appears in the process's stderr (or stdout)."""
        rx = re.compile(pattern, re.MULTILINE)
        deadline = time.monotonic() + timeout
        while True:
            text = self.stderr if stream == "stderr" else self.stdout
            m = rx.search(text)
            if m:
                return m
            if not self.running():
                raise AssertionError(
                    f"{self.name} exited ({self.returncode}) before {pattern!r} appeared\n"
                    f"--- stdout ---\n{self.stdout[-2000:]}\n--- stderr ---\n{self.stderr_tail()}"
                )
            if time.monotonic() > deadline:
                raise AssertionError(f"{self.name}: no {pattern!r} after {timeout} s\n{self.stderr_tail()}")
            time.sleep(0.02)


class Emulator(Proc):
    """`tc-robot emulate WORLD` on pseudo-terminals linked from workdir/oi and workdir/reel."""

    def __init__(
        self,
        workdir: Path,
        world: Path | str = TINY_ROOM,
        *,
        seed: int = 1,
        noise: str = "none",
        time_scale: float = TIME_SCALE,
        faults: Iterable[str] = (),
        name: str = "emulate",
        extra: Iterable[str] = (),
    ) -> None:
        self.oi = str(workdir / "oi")
        self.reel = str(workdir / "reel")
        self.time_scale = time_scale
        args = [*CLI, "emulate", str(world), "--seed", str(seed), "--noise", noise]
        args += ["--time-scale", str(time_scale), "--pty-link", self.oi, "--tether-pty-link", self.reel]
        for f in faults:
            args += ["--fault", f]
        super().__init__(name, [*args, *extra], workdir)
        try:
            m = self.wait_for(r"^world=.*$", timeout=20, stream="stdout")
        except BaseException:
            self.kill()
            raise
        self.t_ready = time.monotonic()
        self.info = dict(item.partition("=")[::2] for item in self.stdout.split() if "=" in item)
        assert self.info["oi_pty"] == self.oi, m.group(0)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15.0) -> dict:
        """Stop the emulator and return its final JSON report."""
        self.send(sig)
        rc = self.wait(timeout)
        self.close()
        assert rc == 0, f"emulate exited {rc}\n{self.stderr_tail()}"
        return self.last_json()


class Daemon(Proc):
    """`tc-robot run --port OI --tether-port REEL --world WORLD --log-dir workdir/logs`."""

    def __init__(
        self,
        workdir: Path,
        emulator: Emulator | None = None,
        *,
        port: str | None = None,
        tether_port: str | None = None,
        world: Path | str | None = TINY_ROOM,
        log_dir: Path | None = None,
        extra: Iterable[str] = (),
        name: str = "run",
    ) -> None:
        self.log_dir = log_dir or workdir / "logs"
        port = port or emulator.oi
        tether_port = tether_port or emulator.reel
        args = [*CLI, "run", "--port", port, "--tether-port", tether_port, "--log-dir", str(self.log_dir)]
        if world is not None:
            args += ["--world", str(world)]
        super().__init__(name, [*args, *extra], workdir)

    def log_path(self, timeout: float = 20.0) -> Path:
        m = self.wait_for(r"^flight log: (.+)$", timeout)
        p = Path(m.group(1).strip())
        return p if p.is_absolute() else self.out_path.parent / p

    def wait_phase(self, phase: str, timeout: float = 30.0) -> float:
        """Wait for a progress line in `phase` (e.g. "moving"); returns the wall time seen."""
        self.wait_for(rf"^t=\s*[0-9.]+s {phase}\b", timeout)
        return time.monotonic()

    def result(self) -> dict:
        """The daemon's last stdout line: {"reason": ..., "status": {...}}."""
        return self.last_json()


class Procs:
    """Registry of the processes a test started; `close()` kills whatever is still running."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.all: list[Proc] = []

    def add(self, p: Proc) -> Proc:
        self.all.append(p)
        return p

    def emulator(self, **kw) -> Emulator:
        return self.add(Emulator(self.workdir, **kw))

    def daemon(self, emulator: Emulator | None = None, **kw) -> Daemon:
        return self.add(Daemon(self.workdir, emulator, **kw))

    def close(self) -> None:
        # Daemons first (so they stop writing to a pty that is about to vanish), then the rest.
        for p in sorted(self.all, key=lambda p: not isinstance(p, Daemon)):
            p.kill()

    def __enter__(self) -> Procs:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_cli(*args: str, timeout: float = 60.0, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run a short tc-robot command to completion (output captured)."""
    return subprocess.run(
        [*CLI, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        stdin=subprocess.DEVNULL,
    )


# --------------------------------------------------------------------------- flight logs


@dataclass(frozen=True)
class Tx:
    t: float
    data: bytes


def messages(path: Path | str, topics: Iterable[str] | None = None) -> list[LogMessage]:
    return list(read_log(path, topics))


def raw(m: LogMessage) -> bytes:
    return base64.b64decode(m.payload["data"])


def tx_commands(path: Path | str) -> list[Tx]:
    return [Tx(m.t, raw(m)) for m in read_log(path, ["/oi/tx"])]


def rx_times(path: Path | str) -> list[float]:
    return [m.t for m in read_log(path, ["/oi/rx"])]


def drive_direct_speeds(data: bytes) -> tuple[int, int] | None:
    """(right, left) mm/s of a Drive Direct command, None for any other command."""
    if len(data) != 5 or data[0] != 145:
        return None
    r = int.from_bytes(data[1:3], "big", signed=True)
    lft = int.from_bytes(data[3:5], "big", signed=True)
    return r, lft


def wheels_commanded_at(tx: list[Tx], t: float) -> tuple[int, int] | None:
    """The wheel speeds in effect at time t by the last Drive Direct (or Start) sent at or before t."""
    w: tuple[int, int] | None = None
    for c in tx:
        if c.t > t:
            break
        s = drive_direct_speeds(c.data)
        if s is not None:
            w = s
        elif c.data == C.start():  # Start puts the robot in Passive: motors off
            w = (0, 0)
    return w


def biggest_gap(times: list[float]) -> tuple[float, float]:
    """(start, end) of the longest interval between consecutive times."""
    best = (times[0], times[0])
    for a, b in zip(times, times[1:], strict=False):
        if b - a > best[1] - best[0]:
            best = (a, b)
    return best


def find_log(log_dir: Path) -> Path:
    logs = sorted(p for p in log_dir.glob("*.mcap"))
    assert len(logs) == 1, f"expected one log in {log_dir}, found {logs}"
    return logs[0]


def wait_driving(log: Path, proc: Proc, timeout: float = 30.0, min_mm_s: int = 100) -> tuple[int, int]:
    """Follow the daemon's live flight log (it is flushed every timer tick) until its latest wheel
    command drives both wheels forward at min_mm_s or more; returns that command's speeds."""
    deadline = time.monotonic() + timeout
    tail = LogFollower(log)
    w = None
    while True:
        if not proc.running():
            raise AssertionError(
                f"{proc.name} exited ({proc.returncode}) before driving (last command {w})\n"
                f"{proc.stderr_tail()}"
            )
        for m in tail.poll(["/oi/tx"]):
            w = drive_direct_speeds(raw(m)) or w
        if w is not None and min(w) >= min_mm_s:
            return w
        if time.monotonic() > deadline:
            raise AssertionError(f"the robot did not drive within {timeout} s (last command {w})")
        time.sleep(0.02)


def rx_bytes(path: Path | str, topic: str = "/oi/rx") -> int:
    return sum(len(raw(m)) for m in read_log(path, [topic]))


def bytes_that_reached_the_port(report: dict) -> int:
    """What the emulated robot sent minus what its faults and its pty threw away: every one of
    these bytes must be in the daemon's /oi/rx."""
    e = report["emulator"]
    f = e["faults"]
    return e["oi_bytes_out"] - f["stalled"] - f["unplugged_out"] - f["dropped"] - e["pty_dropped_bytes"]
