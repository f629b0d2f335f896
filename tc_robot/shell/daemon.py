"""The asyncio daemon: serial links in, the core's commands out, the flight recorder, systemd.

Thin on purpose: bytes and their receive times go to the Runtime (and so to the pure
Controller); a 20 ms timer feeds the core's watchdogs. Every way out of here stops the wheels
first: the normal end (the core sends the stop sequence), SIGTERM/SIGINT (handled on the loop,
stop sequence written at once), an exception (stop sequence written in `finally`), and a crash or
kill -9 (the unit's ExecStopPost runs `tc-robot estop`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
import time
from dataclasses import dataclass
from typing import TextIO

from tc_robot.config import RunConfig
from tc_robot.core import foxglove
from tc_robot.core.calibration import Calibration
from tc_robot.core.controller import Controller, stop_commands
from tc_robot.core.profiles import Profile
from tc_robot.shell import notify
from tc_robot.shell.runtime import Runtime
from tc_robot.shell.serial_link import SerialLink

log = logging.getLogger("tc_robot.daemon")

TIMER_PERIOD_S = 0.02
PROGRESS_PERIOD_S = 1.0
GIVE_UP_S = 30.0  # no robot for this long: end the run (wheels already stopped) with an error
DRAIN_S = 0.2  # after the stop sequence, time for the bytes to leave the port


@dataclass
class DaemonResult:
    exit_code: int
    reason: str
    status: dict


class Daemon:
    def __init__(
        self,
        config: RunConfig,
        profile: Profile,
        calibration: Calibration,
        *,
        recorder=None,
        progress: TextIO | None = sys.stderr,
        clock=time.monotonic,
    ) -> None:
        self.config = config
        self.profile = profile
        self.clock = clock
        self.recorder = recorder
        self.progress = progress
        self.controller = Controller(profile, calibration, config)
        self.oi = SerialLink(config.port, profile.baud, self._on_oi, clock=clock)
        self.reel = SerialLink(config.tether_port, profile.tether.baud, self._on_reel, clock=clock)
        self.runtime = Runtime(self.controller, self._send, recorder)
        self.notifier = notify.Notifier()
        self._stop = asyncio.Event()
        self._reason = ""
        self._exit_code = 0
        self._last_progress = -1e9
        self.truth = None  # an in-process EmulatorServer: its ground truth is logged too
        self._next_truth_cable = 0.0

    # -- I/O callbacks (on the loop) --------------------------------------------------------------
    def _send(self, data: bytes) -> bool:
        if not self.oi.write(data):
            log.debug("not connected: %d command bytes not sent", len(data))
            return False
        return True

    def _on_oi(self, data: bytes, t: float) -> None:
        self.runtime.oi_rx(data, t)
        if self.truth is not None and self.recorder is not None:
            self._record_truth(t)
        if self.runtime.done:
            self._stop.set()

    def _record_truth(self, t: float) -> None:
        sim = self.truth.sim
        x, y, th = sim.truth  # read from the emulator thread: a tuple swap, consistent
        self.recorder.write("/truth/pose", t, foxglove.pose_in_frame(t, x, y, th))
        if t >= self._next_truth_cable:
            self._next_truth_cable = t + 0.1
            with contextlib.suppress(Exception):
                pts, length = sim.truth_cable()
                self.recorder.write("/truth/cable", t, {"t": t, "points": pts, "length_m": length})

    def _on_reel(self, data: bytes, t: float) -> None:
        self.runtime.tether_rx(data, t)

    def _signal(self, signame: str) -> None:
        # Wheels first: the stop sequence goes out now, before anything else happens.
        if not self._reason:
            self._reason = signame
            notify.stopping(f"stopping on {signame}")
        self.runtime.stop(self.clock(), signame)
        self._stop.set()

    # -- main ------------------------------------------------------------------------------------
    async def run(self) -> DaemonResult:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, self._signal, sig.name)
        tasks: list[asyncio.Task] = []
        try:
            tasks = [
                asyncio.create_task(self.oi.run(), name="oi-link"),
                asyncio.create_task(self.reel.run(), name="reel-link"),
            ]
            await self._wait_connected()
            self.runtime.start(self.clock())
            notify.ready("connected; covering")
            await self._control_loop()
        except BaseException as e:  # noqa: BLE001 - every way out stops the wheels
            if not self._reason:
                self._reason = f"error: {type(e).__name__}: {e}"
                self._exit_code = 1
                log.exception("daemon failed")
            raise
        finally:
            self._emergency_stop()
            await asyncio.sleep(DRAIN_S)
            for t in tasks:
                t.cancel()
            for t in tasks:
                with contextlib.suppress(BaseException):
                    await t
            await self.oi.close()
            await self.reel.close()
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.remove_signal_handler(sig)
        ctl = self.controller
        reason = self._reason or ctl.state.reason or "done"
        return DaemonResult(self._exit_code, reason, ctl.status(self.clock()))

    async def _wait_connected(self) -> None:
        t0 = self.clock()
        while not self.oi.connected:
            if self._stop.is_set():
                return
            if self.clock() - t0 > GIVE_UP_S:
                self._exit_code = 2
                self._reason = f"cannot open {self.config.port}: {self.oi.last_error}"
                raise ConnectionError(self._reason)
            await asyncio.sleep(0.05)

    async def _control_loop(self) -> None:
        next_t = self.clock()
        while not self._stop.is_set():
            now = self.clock()
            if now >= next_t:
                self.runtime.timer(now)
                next_t = now + TIMER_PERIOD_S
                self._housekeeping(now)
                if self.runtime.done:
                    break
            try:
                await asyncio.wait_for(self._stop.wait(), timeout=max(0.0, next_t - self.clock()))
            except TimeoutError:
                pass

    def _housekeeping(self, now: float) -> None:
        st = self.controller.state
        last = st.last_frame_t
        healthy = last is not None and now - last < self.config.safety.frame_timeout_s
        self.notifier.maybe_ping(now, healthy)
        if last is not None and now - last > GIVE_UP_S and not self._reason:
            self._reason = f"no data from the robot for {GIVE_UP_S:.0f} s"
            self._exit_code = 3
            self.runtime.stop(now, self._reason)
            self._stop.set()
        if self.recorder is not None:
            self.recorder.flush()
        if now - self._last_progress >= PROGRESS_PERIOD_S:
            self._last_progress = now
            p = self.runtime.progress(now)
            notify.status(p.line())
            if self.progress is not None:
                # One write per line: a logging thread (log recovery) may write to the same stream.
                print(p.line() + "\n", end="", file=self.progress, flush=True)

    def _emergency_stop(self) -> None:
        """Whatever happened, the last bytes to the robot are the stop sequence."""
        if not self.controller.done:
            with contextlib.suppress(Exception):
                self.runtime.stop(self.clock(), self._reason or "daemon ending")
                return
        for c in stop_commands():
            with contextlib.suppress(Exception):
                self.oi.write(c)
