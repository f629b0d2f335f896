"""EmulatorServer: the Simulation in real time (optionally scaled) against real ports.

Used by `tc-robot emulate` (in the main thread, stopped by SIGINT/SIGTERM) and by
`tc-robot run --emulator` (in a background thread: `start_in_thread()` then `stop()`).

The loop sleeps in select() until the next output is due or the host writes, so streaming in real
time costs a few per cent of a core. Unplug faults close the robot's pty and remove its link for
their duration, then open a new pty behind the same link.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
from pathlib import Path

from tc_robot.emulator.simulation import FaultPlan, Simulation
from tc_robot.emulator.transport import PtyTransport, SerialPortTransport

MAX_SLEEP_S = 0.25  # wall seconds; bounds the reaction to unplug edges and stop requests


class EmulatorServer:
    def __init__(
        self,
        world,
        profile,
        seed: int = 0,
        noise: str = "realistic",
        pty_link: str | None = None,
        tether_pty_link: str | None = None,
        time_scale: float = 1.0,
        port: str | None = None,
        *,
        tether_port: str | None = None,
        quirks: dict | None = None,
        faults: FaultPlan | None = None,
        start_pose=None,
    ) -> None:
        if isinstance(world, str | Path):
            from tc_robot.world import load_world

            world = load_world(world)
        if isinstance(profile, str | Path):
            from tc_robot.core.profiles import load_profile

            profile = load_profile(profile)
        if not time_scale > 0:
            raise ValueError(f"time_scale: must be positive, got {time_scale}")
        self.world, self.profile = world, profile
        self.sim = Simulation(
            world, profile, seed=seed, noise=noise, quirks=quirks, faults=faults, start_pose=start_pose
        )
        self.pty_link, self.tether_pty_link = pty_link, tether_pty_link
        self.port, self.tether_port = port, tether_port
        self.time_scale = float(time_scale)
        self.oi_port = None
        self.tether = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._thread: threading.Thread | None = None
        self._wall0: float | None = None
        self._lock = threading.Lock()  # guards the Simulation against runtime fault calls
        self._report: dict | None = None
        self.loops = 0
        self.cpu_s = 0.0

    # ---- set-up --------------------------------------------------------------------------------
    def open(self) -> dict[str, str]:
        """Create the ports; returns {"oi": path, "tether": path} (the links when given)."""
        if self.oi_port is None:
            if self.port:
                self.oi_port = SerialPortTransport(self.port, self.profile.baud)
            else:
                self.oi_port = PtyTransport(self.pty_link, self.profile.baud)
            if self.tether_port:
                self.tether = SerialPortTransport(self.tether_port, self.profile.tether.baud)
            else:
                self.tether = PtyTransport(self.tether_pty_link, self.profile.tether.baud)
            self.sim.oi.on_baud = self.oi_port.set_baud
        return self.paths

    @property
    def paths(self) -> dict[str, str]:
        return {
            "oi": self.oi_port.name,
            "tether": self.tether.name,
            "oi_device": self.oi_port.path,
            "tether_device": self.tether.path,
        }

    def sim_time(self) -> float:
        if self._wall0 is None:
            return 0.0
        return (time.monotonic() - self._wall0) * self.time_scale

    # ---- running -------------------------------------------------------------------------------
    def run(self) -> dict:
        """Serve until stop is requested; returns the final report."""
        self.open()
        self._wall0 = time.monotonic()
        cpu0 = time.process_time()
        sim, oi_port, tether = self.sim, self.oi_port, self.tether
        try:
            while not self._stop.is_set():
                self.loops += 1
                with self._lock:
                    t = self.sim_time()
                    self._plug(t)
                    data = oi_port.read()
                    if data:
                        sim.receive_oi(data, t)
                    tether.read()  # the reel ignores host bytes; keep its buffer empty
                    out, teth = sim.advance(t)
                    if out:
                        oi_port.write(out)
                    if teth:
                        tether.write(teth)
                    due = sim.next_event_time()
                wait = min(MAX_SLEEP_S, max(0.0, (due - self.sim_time()) / self.time_scale))
                fds = [self._wake_r]
                if oi_port.connected:
                    fds.append(oi_port.fileno())
                if wait > 0 or not data:
                    ready, _, _ = select.select(fds, [], [], wait)
                    if self._wake_r in ready:
                        with contextlib.suppress(BlockingIOError):
                            os.read(self._wake_r, 4096)
        finally:
            self.cpu_s = time.process_time() - cpu0
            with self._lock:
                self._report = self._final_report()
            oi_port.close()
            tether.close()
        return self._report

    def _plug(self, t: float) -> None:
        down = self.sim.faults.active("unplug", t)
        if down and self.oi_port.connected:
            self.oi_port.unplug()
        elif not down and not self.oi_port.connected:
            self.oi_port.replug()

    def request_stop(self) -> None:
        """Async-signal-safe: sets a flag and wakes the loop."""
        self._stop.set()
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    def start_in_thread(self) -> dict[str, str]:
        """Open the ports, serve them from a daemon thread; returns the port paths at once."""
        paths = self.open()
        self._thread = threading.Thread(target=self.run, name="tc-robot-emulator", daemon=True)
        self._thread.start()
        return paths

    def stop(self, timeout: float = 5.0) -> dict:
        """Stop serving (thread or not) and return the final report."""
        self.request_stop()
        if self._thread is not None:
            self._thread.join(timeout)
        if self._report is None:
            with self._lock:
                self._report = self._final_report()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        return self._report

    # ---- runtime faults (sim times are "now" on the server's clock) ----------------------------
    def unplug(self, down_for: float) -> None:
        with self._lock:
            self.sim.unplug(self.sim_time(), down_for)
        self.request_wake()

    def stall(self, duration: float) -> None:
        with self._lock:
            self.sim.stall(self.sim_time(), duration)

    def flip_bytes(self, count: int = 1) -> None:
        with self._lock:
            self.sim.flip_bytes(self.sim_time(), count)

    def drop_bytes(self, count: int = 1) -> None:
        with self._lock:
            self.sim.drop_bytes(self.sim_time(), count)

    def inject(self, spec: str) -> None:
        with self._lock:
            self.sim.inject(spec)
        self.request_wake()

    def wake_robot(self) -> None:
        """A BRC pulse (what a host does by toggling RTS/DTR on a real cable)."""
        with self._lock:
            self.sim.wake(self.sim_time())

    def request_wake(self) -> None:
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    # ---- report --------------------------------------------------------------------------------
    def _final_report(self) -> dict:
        sim = self.sim
        t = max(sim.now, self.sim_time())
        if t > sim.now:
            sim.advance(t)
        report = dict(sim.report())
        stats = sim.stats()
        if self.oi_port is not None:
            stats["pty_dropped_bytes"] = self.oi_port.stats.dropped_out
            stats["reopens"] = self.oi_port.stats.reopens
        stats["loops"] = self.loops
        stats["cpu_s"] = round(self.cpu_s, 4)
        report["wheels_stopped"] = sim.stopped_wheels
        report["wheel_speeds_mm_s"] = [round(v, 3) for v in sim.wheel_speeds]
        report["oi_mode"] = sim.oi.mode.name.lower()
        report["emulator"] = stats
        return report
