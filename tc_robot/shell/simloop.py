"""The full stack on a virtual clock: the daemon's Runtime against the in-memory emulator.

Every byte still goes through the Open Interface codec both ways (the controller writes commands,
the emulated Create parses them and streams frames back); only the time is simulated, so a run of
several minutes takes seconds. Used by `tc-robot sim` and `tc-robot bench fullstack`.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tc_robot.config import RunConfig
from tc_robot.core import foxglove
from tc_robot.core.calibration import load_calibration
from tc_robot.core.controller import Controller
from tc_robot.core.profiles import load_profile
from tc_robot.emulator.simulation import FaultPlan, Simulation
from tc_robot.emulator.transport import InMemoryLink
from tc_robot.shell.metadata import write_run_metadata
from tc_robot.shell.runtime import Runtime

TIMER_PERIOD_S = 0.02
SETTLE_S = 0.5  # after the controller is done, time for the stop commands to take effect
TRUTH_CABLE_PERIOD_S = 0.1


@dataclass
class SimResult:
    report: dict[str, Any]
    sim_time_s: float
    wall_s: float
    frame_cost_ms: list[float]
    status: dict[str, Any]
    log_path: Path | None

    @property
    def x_realtime(self) -> float:
        return self.sim_time_s / self.wall_s if self.wall_s > 0 else float("inf")


def config_for_world(world, base: RunConfig | None = None, **overrides: Any) -> RunConfig:
    """The daemon's configuration for an emulated world: D, L and S come from the world file."""
    cfg = base or RunConfig()
    cfg = dataclasses.replace(
        cfg,
        cell_size_m=world.cell_size,
        cable_length_m=world.cable_length,
        base=tuple(world.base),
        heading_rad=0.0,
        source=f"{cfg.source} + world {world.name}",
    )
    return dataclasses.replace(cfg, **{k: v for k, v in overrides.items() if v is not None})


def run_fullstack(
    world,
    *,
    profile: str = "create2",
    seed: int = 0,
    noise: str = "realistic",
    config: RunConfig | None = None,
    calibration: str = "default",
    recorder=None,
    max_sim_s: float = 7200.0,
    faults: FaultPlan | None = None,
    measure_frames: bool = False,
) -> SimResult:
    prof = load_profile(profile)
    cal = load_calibration(calibration, prof)
    cfg = config_for_world(world, config)
    sim = Simulation(world, prof, seed=seed, noise=noise, faults=faults)
    link = InMemoryLink(sim)
    ctl = Controller(prof, cal, cfg)
    rt = Runtime(ctl, send_oi=lambda b: link.write(b), recorder=recorder)
    if recorder is not None:
        write_run_metadata(recorder, cfg, prof, cal, world, seed=seed, noise=noise)
    costs: list[float] = []
    wall0 = time.perf_counter()
    rt.start(link.now)
    next_timer = link.now + TIMER_PERIOD_S
    next_truth_cable = 0.0
    done_at: float | None = None
    while link.now < max_sim_s:
        t, oi, teth = link.step(deadline=next_timer)
        if oi:
            if measure_frames:
                c0 = time.perf_counter()
                rt.oi_rx(oi, t)
                costs.append(1000.0 * (time.perf_counter() - c0))
            else:
                rt.oi_rx(oi, t)
            if recorder is not None:
                x, y, th = sim.truth
                recorder.write("/truth/pose", t, foxglove.pose_in_frame(t, x, y, th))
                if t >= next_truth_cable:
                    next_truth_cable = t + TRUTH_CABLE_PERIOD_S
                    pts, length = sim.truth_cable()
                    recorder.write("/truth/cable", t, {"t": t, "points": pts, "length_m": length})
        if teth:
            rt.tether_rx(teth, t)
        if t >= next_timer:
            rt.timer(t)
            next_timer = t + TIMER_PERIOD_S
        if rt.done:
            if done_at is None:
                done_at = t
            elif t - done_at >= SETTLE_S:
                break
    else:
        rt.stop(link.now, "simulation time limit")
        link.advance(link.now + SETTLE_S)
    wall = time.perf_counter() - wall0
    report = dict(sim.report())
    report.update(_emulator_facts(sim))
    if recorder is not None:
        recorder.write("/referee", link.now, {"t": link.now, **report})
    return SimResult(
        report=report,
        sim_time_s=link.now,
        wall_s=wall,
        frame_cost_ms=costs,
        status=ctl.status(link.now),
        log_path=getattr(recorder, "path", None),
    )


def _emulator_facts(sim: Simulation) -> dict[str, Any]:
    st = sim.stats()
    return {
        "wheels_stopped": bool(sim.stopped_wheels),
        "oi_mode": sim.oi.mode.name.lower(),
        "frames_sent": st.get("frames_sent"),
    }
