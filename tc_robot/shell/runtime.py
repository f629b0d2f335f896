"""What every driver of the controller shares: record the inputs, call the core, send and record
the commands, record what the core decided.

The asyncio daemon, the virtual-clock simulation and replay all go through a Runtime, so the
flight recorder sees the same topics however the run was driven, and a recorded run's inputs
(`/oi/rx`, `/tether/rx`, `/clock/timer`) are exactly what the core was fed.
"""

from __future__ import annotations

import base64
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from tc_robot.core.controller import Controller


class Recorder(Protocol):
    def write(self, topic: str, t: float, payload: dict[str, Any]) -> None: ...
    def write_bytes(self, topic: str, t: float, data: bytes) -> None: ...


@dataclass
class Progress:
    """The numbers a user watches while it runs (and systemd's STATUS line)."""

    t: float
    phase: str
    covered: int
    known: int
    payout_m: float
    sigma_xy_m: float
    frames: int
    bad_checksums: int

    def line(self) -> str:
        return (
            f"t={self.t:7.1f}s {self.phase:<10} covered {self.covered:4d}/{self.known:<4d} cells "
            f"payout {self.payout_m:5.2f} m  sigma {100 * self.sigma_xy_m:4.1f} cm  "
            f"frames {self.frames} (bad {self.bad_checksums})"
        )


class Runtime:
    def __init__(
        self,
        controller: Controller,
        send_oi: Callable[[bytes], object],
        recorder: Recorder | None = None,
    ) -> None:
        self.ctl = controller
        self.send_oi = send_oi
        self.recorder = recorder
        self.commands_sent = 0
        self._t_first: float | None = None

    # Inputs: record first (so a crash inside the core still leaves the input in the log), then feed.
    def start(self, t: float) -> None:
        self._t_first = t
        self._timer(t, "start")
        self._send(t, self.ctl.start(t))

    def oi_rx(self, data: bytes, t: float) -> None:
        if self.recorder is not None:
            self.recorder.write_bytes("/oi/rx", t, data)
        self._send(t, self.ctl.on_oi_rx(data, t))

    def tether_rx(self, data: bytes, t: float) -> None:
        if self.recorder is not None:
            self.recorder.write_bytes("/tether/rx", t, data)
        self._send(t, self.ctl.on_tether_rx(data, t))

    def timer(self, t: float) -> None:
        self._timer(t, "timer")
        self._send(t, self.ctl.on_timer(t))

    def stop(self, t: float, reason: str) -> None:
        self._timer(t, "stop", reason)
        self._send(t, self.ctl.stop(t, reason))

    @property
    def done(self) -> bool:
        return self.ctl.done

    def progress(self, t: float) -> Progress:
        st = self.ctl.status(t)
        return Progress(
            t=t - (self._t_first or t),
            phase=st["state"],
            covered=st["cells_covered"],
            known=st["cells_known"],
            payout_m=st["payout_m"],
            sigma_xy_m=st["sigma_xy_m"],
            frames=st["frames"],
            bad_checksums=st["bad_checksums"],
        )

    def _timer(self, t: float, kind: str, reason: str = "") -> None:
        if self.recorder is not None:
            payload: dict[str, Any] = {"t": t, "kind": kind}
            if reason:
                payload["reason"] = reason
            self.recorder.write("/clock/timer", t, payload)

    def _send(self, t: float, commands: list[bytes]) -> None:
        for c in commands:
            sent = self.send_oi(c) is not False
            self.commands_sent += 1
            if self.recorder is not None:
                if sent:
                    self.recorder.write_bytes("/oi/tx", t, c)
                else:
                    # Commanded but not written (port gone): logged so, so a reader is not misled.
                    data = base64.b64encode(c).decode("ascii")
                    self.recorder.write("/oi/tx", t, {"t": t, "data": data, "sent": False})
        if self.recorder is not None:
            for topic, rt, payload in self.ctl.drain_records():
                self.recorder.write(topic, rt, payload)
        else:
            self.ctl.drain_records()
