"""Replay a flight log through the core and compare every decision and every command byte.

The log's inputs (`/oi/rx`, `/tether/rx` with their receive times, and `/clock/timer`: the
start, every timer tick and the stop) are fed in their recorded order to a Controller rebuilt from
the log's metadata (configuration, profile, calibration). The core is pure, so a log made by this
version replays to the same `/oi/tx` bytes and the same `/planner/event` records; anything else
is a behaviour change (or a damaged log) and is reported with the first difference.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tc_robot.core.controller import Controller
from tc_robot.shell.logread import read_log
from tc_robot.shell.metadata import read_run_metadata
from tc_robot.shell.runtime import Runtime

INPUT_TOPICS = ("/oi/rx", "/tether/rx", "/clock/timer")
COMPARED_TOPICS = ("/oi/tx", "/planner/event")


@dataclass
class _Capture:
    """Stands where the flight recorder stands, keeping what the replayed core produced."""

    tx: list[bytes] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)

    def write(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        if topic == "/planner/event":
            self.events.append(payload)

    def write_bytes(self, topic: str, t: float, data: bytes) -> None:
        if topic == "/oi/tx":
            self.tx.append(data)


@dataclass
class Difference:
    stream: str  # "/oi/tx" or "/planner/event"
    index: int
    recorded: Any
    replayed: Any
    context: list[Any]

    def describe(self) -> str:
        lines = [f"{self.stream}: first difference at message #{self.index}"]
        for c in self.context:
            lines.append(f"    same     {_show(c)}")
        lines.append(f"  - recorded {_show(self.recorded)}")
        lines.append(f"  + replayed {_show(self.replayed)}")
        return "\n".join(lines)


@dataclass
class ReplayResult:
    inputs: int
    commands_recorded: int
    commands_replayed: int
    events_recorded: int
    events_replayed: int
    differences: list[Difference]

    @property
    def identical(self) -> bool:
        return not self.differences

    def summary(self) -> dict[str, Any]:
        return {
            "identical": self.identical,
            "inputs": self.inputs,
            "commands_recorded": self.commands_recorded,
            "commands_replayed": self.commands_replayed,
            "events_recorded": self.events_recorded,
            "events_replayed": self.events_replayed,
        }


def _show(v: Any) -> str:
    if isinstance(v, bytes):
        return f"[{' '.join(str(b) for b in v)}]"
    if v is None:
        return "(nothing)"
    return json.dumps(v, sort_keys=True)


def replay(path: str | Path) -> ReplayResult:
    cfg, profile, calibration, _meta = read_run_metadata(path)
    ctl = Controller(profile, calibration, cfg)
    cap = _Capture()
    rt = Runtime(ctl, send_oi=lambda _b: None, recorder=cap)
    rec_tx: list[bytes] = []
    rec_events: list[dict[str, Any]] = []
    inputs = 0
    for m in read_log(path, INPUT_TOPICS + COMPARED_TOPICS):
        p = m.payload
        if m.topic == "/oi/tx":
            rec_tx.append(base64.b64decode(p["data"]))
        elif m.topic == "/planner/event":
            rec_events.append(p)
        elif m.topic == "/oi/rx":
            inputs += 1
            rt.oi_rx(base64.b64decode(p["data"]), float(p["t"]))
        elif m.topic == "/tether/rx":
            inputs += 1
            rt.tether_rx(base64.b64decode(p["data"]), float(p["t"]))
        elif m.topic == "/clock/timer":
            inputs += 1
            kind = p.get("kind", "timer")
            t = float(p["t"])
            if kind == "start":
                rt.start(t)
            elif kind == "stop":
                rt.stop(t, p.get("reason", "stop"))
            else:
                rt.timer(t)
    diffs = []
    for stream, rec, rep in (("/oi/tx", rec_tx, cap.tx), ("/planner/event", rec_events, cap.events)):
        d = _first_difference(stream, rec, rep)
        if d is not None:
            diffs.append(d)
    return ReplayResult(inputs, len(rec_tx), len(cap.tx), len(rec_events), len(cap.events), diffs)


def _first_difference(stream: str, recorded: list, replayed: list) -> Difference | None:
    n = max(len(recorded), len(replayed))
    for i in range(n):
        a = recorded[i] if i < len(recorded) else None
        b = replayed[i] if i < len(replayed) else None
        if a != b:
            return Difference(stream, i, a, b, recorded[max(0, i - 3) : i])
    return None
