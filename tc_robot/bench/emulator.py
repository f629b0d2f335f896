"""`tc-robot bench emulator`: the emulator's CPU share in real time and its in-memory speed.

1. Real time: the pty server streams the profile's packets for ~5 s while a host thread reads the
   pty; CPU share = the server thread's process time (time.thread_time) over wall time. Target < 5%.
2. In memory: a scripted wanderer (forward, back off and turn on bumps, light bumps or a held
   tether) drives each paper world for a fixed emulated time; every frame and reel line goes
   through the real codecs (StreamParser, TetherParser). Target >= 200x real time.

The last stdout line is `{"cpu_share_realtime": ..., "x_realtime_inmemory": ...}`.
"""

from __future__ import annotations

import argparse
import json
import math
import threading
import time

import numpy as np

from tc_robot.core.oi import commands as C
from tc_robot.core.oi.stream import StreamParser
from tc_robot.core.tether_proto import TetherParser

PAPER_WORLDS = ("paper-fig4", "paper-fig6", "paper-experiment")
COMMAND_PERIOD_S = 0.015


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def drive_to(
    sim, target, t: float, *, speed: float = 250.0, tol: float = 0.01, timeout: float = 120.0, on_output=None
):
    """Steer the robot (from its TRUE pose: a test/bench helper) to `target`; stop there.

    Sends Drive Direct every 15 ms of emulated time; returns the time when stopped. Gives up at
    `timeout` (e.g. when the tether holds the robot back) and stops anyway. `on_output(oi, tether,
    t)` receives the bytes the robot and the reel sent meanwhile.
    """
    b = sim.profile.wheel_base_m * 1000.0
    end = t + timeout
    while t < end:
        x, y, th = sim.truth
        dx, dy = target[0] - x, target[1] - y
        d = math.hypot(dx, dy)
        if d < tol:
            break
        err = _wrap(math.atan2(dy, dx) - th)
        if abs(err) > 0.35:
            w = math.copysign(min(120.0, 300.0 * abs(err)), err)
            r, l_ = w, -w
        else:
            v = min(speed, 60.0 + 1500.0 * d)
            w = 3.0 * err  # rad/s
            r, l_ = v + w * b / 2, v - w * b / 2
        sim.receive_oi(C.drive_direct(int(max(-500, min(500, r))), int(max(-500, min(500, l_)))), t)
        t += COMMAND_PERIOD_S
        out = sim.advance(t)
        if on_output is not None:
            on_output(*out, t)
    return stop(sim, t, on_output)


def stop(sim, t: float, on_output=None) -> float:
    sim.receive_oi(C.drive_direct(0, 0), t)
    t += 0.6  # the wheels ramp down
    out = sim.advance(t)
    if on_output is not None:
        on_output(*out, t)
    return t


class Wanderer:
    """A host that only reads the robot's bytes: forward; on a bump, a close light bump or a held
    tether (stasis says no progress) it backs off and turns by a seeded random angle."""

    def __init__(self, profile, seed: int = 0) -> None:
        self.profile = profile
        self.rng = np.random.default_rng(seed)
        self.parser = StreamParser(profile.stream_packets)
        self.reel = TetherParser(profile.tether.bearing_ticks_per_rev)
        self.until = 0.0
        self.state = "forward"
        self.frames = 0
        self.lines = 0

    def start(self) -> bytes:
        return C.start() + C.safe() + C.stream(list(self.profile.stream_packets))

    def on_bytes(self, oi: bytes, tether: bytes, t: float) -> bytes:
        frames = self.parser.feed(oi, t)
        self.lines += len(self.reel.feed(tether, t))
        self.frames += len(frames)
        if not frames:
            return b""
        v = frames[-1].values
        if self.state == "forward":
            blocked = v.get(7, 0) & 3 or v.get(45, 0) & 0b001100 or (t > self.until and not v.get(58, 1))
            if blocked:
                self.state, self.until = "back", t + 0.4
                return C.drive_direct(-150, -150)
            return b""
        if t < self.until:
            return b""
        if self.state == "back":
            turn = float(self.rng.uniform(0.6, 2.6))  # s of spinning at 120 mm/s each way
            sign = 1 if self.rng.random() < 0.5 else -1
            self.state, self.until = "turn", t + turn
            return C.drive_direct(120 * sign, -120 * sign)
        self.state, self.until = "forward", t + 1.0  # grace period for stasis while accelerating
        return C.drive_direct(300, 300)


def run_inmemory(world_name: str, profile, seconds: float, seed: int = 0) -> dict:
    from tc_robot.emulator.simulation import Simulation
    from tc_robot.emulator.transport import InMemoryLink
    from tc_robot.world import load_world

    world = load_world(world_name)
    sim = Simulation(world, profile, seed=seed, noise="realistic")
    link = InMemoryLink(sim)
    host = Wanderer(profile, seed)
    wall0 = time.perf_counter()  # after set-up: the referee's reach map is not emulation
    link.write(host.start() + C.drive_direct(300, 300), 0.0)
    while link.now < seconds:
        t, oi, teth = link.step(seconds)
        cmd = host.on_bytes(oi, teth, t)
        if cmd:
            link.write(cmd)
    wall = time.perf_counter() - wall0
    rep = sim.report()
    return {
        "world": world_name,
        "sim_s": seconds,
        "wall_s": wall,
        "x_realtime": seconds / wall,
        "frames": host.frames,
        "reel_lines": host.lines,
        "path_m": rep["path_length_m"],
        "collisions": rep["collisions"],
    }


def run_realtime(profile, seconds: float) -> dict:
    import serial

    from tc_robot.emulator.server import EmulatorServer

    server = EmulatorServer("paper-experiment", profile, seed=0, noise="realistic")
    paths = server.start_in_thread()
    ser = serial.Serial(paths["oi"], profile.baud, timeout=0.05)
    teth = serial.Serial(paths["tether"], profile.tether.baud, timeout=0.05)
    ser.write(C.start() + C.safe() + C.stream(list(profile.stream_packets)) + C.drive_direct(100, -100))
    got = [0, 0]
    done = threading.Event()

    def reader() -> None:
        while not done.is_set():
            try:
                got[0] += len(ser.read(4096))
                got[1] += len(teth.read(4096))
            except serial.SerialException:  # the server closed the ports
                return

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    time.sleep(0.2)  # settle, then measure the server thread alone
    cpu_thread = _thread_cpu(server)
    wall0 = time.monotonic()
    cpu0 = cpu_thread()
    time.sleep(seconds)
    cpu = cpu_thread() - cpu0
    wall = time.monotonic() - wall0
    ser.write(C.drive_direct(0, 0) + C.stop())
    time.sleep(0.05)
    done.set()
    th.join(1.0)
    report = server.stop()
    ser.close()
    teth.close()
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "cpu_share": cpu / wall,
        "frames": report["emulator"]["frames_sent"],
        "bytes_read": got[0],
        "reel_bytes_read": got[1],
    }


def _thread_cpu(server):
    """CPU seconds of the server's thread (Linux: clock of its native id)."""
    tid = server._thread.native_id
    try:
        clk = time.pthread_getcpuclockid(server._thread.ident)
        return lambda: time.clock_gettime(clk)
    except (AttributeError, OSError):
        path = f"/proc/self/task/{tid}/stat"

        def read() -> float:
            with open(path) as f:
                fields = f.read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / 100.0

        return read


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="create2")
    p.add_argument("--realtime-s", type=float, default=5.0, help="wall seconds of real-time streaming")
    p.add_argument("--inmemory-s", type=float, default=300.0, help="emulated seconds per paper world")
    p.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> int:
    from tc_robot.core.profiles import load_profile

    profile = load_profile(args.profile)
    rt = run_realtime(profile, args.realtime_s)
    print(f"real time, {profile.name}, {rt['wall_s']:.1f} s wall, {rt['frames']} frames streamed")
    share = 100 * rt["cpu_share"]
    print(f"  emulator thread CPU {rt['cpu_s']:.3f} s = {share:.2f}% of one core (target < 5%)")
    print(f"  host read {rt['bytes_read']} OI bytes, {rt['reel_bytes_read']} reel bytes")
    print()
    print(f"{'world':<18}{'sim s':>8}{'wall s':>8}{'x real':>9}{'frames':>8}{'path m':>8}{'bumps':>7}")
    rows = [run_inmemory(w, profile, args.inmemory_s, args.seed) for w in PAPER_WORLDS]
    for r in rows:
        print(
            f"{r['world']:<18}{r['sim_s']:>8.0f}{r['wall_s']:>8.2f}{r['x_realtime']:>9.0f}"
            f"{r['frames']:>8}{r['path_m']:>8.1f}{r['collisions']:>7}"
        )
    x = min(r["x_realtime"] for r in rows)
    print(f"slowest world: {x:.0f}x real time (target >= 200x)")
    print(json.dumps({"cpu_share_realtime": round(rt["cpu_share"], 4), "x_realtime_inmemory": round(x, 1)}))
    return 0
