"""The daemon's brain: bytes and times in, commands and flight-recorder records out. Pure.

Everything that decides anything lives here: stream parsing, localization, cell tracking, the
planner, the motion executor and the safety supervisor. The asyncio shell (and the fast virtual
clock loop, and replay) only move bytes and times in and commands out, so the same inputs always
give the same commands: a field log replays exactly.

Inputs: `start(t)`, `on_oi_rx(data, t)`, `on_tether_rx(data, t)`, `on_timer(t)`, `stop(t, reason)`.
Each returns the command bytes to write to the robot, in order. `drain_records()` hands the
flight recorder what happened, as (topic, t, payload) triples.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tc_robot.config import RunConfig
from tc_robot.core import foxglove
from tc_robot.core.cable_estimate import EstimatedCable
from tc_robot.core.calibration import Calibration
from tc_robot.core.ekf import Localizer
from tc_robot.core.grid import COVERED, FREE, NEIGHBOURS, OBSTACLE
from tc_robot.core.motion import MotionConfig, MotionExecutor, wrap_angle
from tc_robot.core.oi import commands as cmd
from tc_robot.core.oi.frames import SensorFrame
from tc_robot.core.oi.stream import StreamParser
from tc_robot.core.planner.base import Action, CableExcess, make_planner
from tc_robot.core.planner.paths import shortest_path
from tc_robot.core.profiles import Profile, body_diameter
from tc_robot.core.sensing import SensorGeometry, classify_neighbour, create2_light_bumper, sensors_for
from tc_robot.core.tether_proto import TetherParser, TetherReading
from tc_robot.core.tracker import CellTracker
from tc_robot.core.trail import Trail

Cell = tuple[int, int]
Point = tuple[float, float]
Record = tuple[str, float, dict[str, Any]]

OI_MODES = ("off", "passive", "safe", "full")
_KEYS = {i: str(i) for i in range(256)}  # packet id -> JSON key, built once (every frame uses it)
SETTLE_FRAMES = 3  # frames to wait after stopping before reading the light bumper
READ_FRAMES = 3  # frames averaged per look
BACKOFF_M = 0.04
PINNED_BACKOFF_M = 0.06  # ... when the body touches a wall (see _reverse)
ARRIVAL_BUMP_M = 0.05  # a bump this close to the next cell's centre means we are in that cell
UNCERTAIN_WAIT_S = 3.0  # standing still this long for the estimate to place the robot in a cell
LIGHT_FIX_SIGMA_M = 0.015  # a wall's place from a light-bumper reading (signal model, floor)
BUMP_FIX_SIGMA_M = 0.01  # the body touching a wall: centre one radius from it
WALL_FIX_MAX_M = 0.08  # a wall fix that would move the estimate further than this is refused
WALL_EDGE_TOL_M = 0.01  # a first sighting this close to the cell edge puts the wall on the edge
WALL_AGREE_M = 0.02  # two gated fixes on one wall this close together: the estimate is off, not the wall
STALL_S = 1.5  # wheels driven this long without odometry motion: blocked
STUCK_BUMPS = 8  # bumps without reaching another cell: abandon coverage, go home
STUCK_STALLS = 12  # ... stalls in back-offs and turns (wedged: nothing moves the body)
GRAZES_PER_MOVE = 3  # the same move grazing a known wall this often: that way is blocked
SIDE_BUMPS_PER_MOVE = 3  # ... bumping on one side into a cell the light bumper saw clear
NUDGE_M = 0.025  # each such bump moves that move's line this far away from the bumped side ...
NUDGE_MAX_M = 0.05  # ... up to this far
HOME_PAYOUT_M = 0.1  # payout under this at the S cell: home with the cable retracted
LOST_S = 5.0  # the payout off the estimate by a cell's width this long: lost, stop
DROP_AGREE_M = 0.5  # the payout this close (x D) to the cable with its last wraps let go: adopt it
DROP_EXCLUDE_M = 1.0  # ... and at least this far (x D) under each cable holding more of them
DROP_MAX_SIGMA = 0.25  # ... only while the pose's 1σ is under this (x D)
MAX_DROPS = 3  # wraps let go of this many times in a run; after that a disagreement retraces
DOCK_MAX_M = 1.0  # x D: at the S cell with more payout than HOME_PAYOUT_M, dock by the reel under this
MAX_DOCKS = 3  # docking attempts by the reel's range and bearing before giving up
MAX_RESTARTS = 2  # times coverage starts again from S after a retrace home (see _restart_at_s)
PLANNER_SHORT = 0.25  # x D: the planner's cable this much shorter than the reel's is out of step
REEL_FRESH_S = 1.0  # a reel reading older than this is not compared with the planner's model
BACKOFF_TIMEOUT_S = 6.0  # a back-off that has not finished by then is given up
STATUS_PERIOD_S = 1.0
GRID_PERIOD_S = 1.0
POSE_PERIOD_S = 0.1  # /ekf/state and /odom at 10 Hz; /ekf/pose every frame
CORNER_SIGMA_M = 0.10  # how far a wrap corner may be from the obstacle cell's corner
CORNER_FACE_SIGMA_M = 0.04  # ... and from the faces of its cell seen off the cell edges
# The robot is held within payout + REACH_SIGMAS of the reading + REACH_SLACK_M of S.
REACH_SIGMAS = 3.0
REACH_SLACK_M = 0.02
CORNER_BOX_SLACK_M = 0.01  # how far past a face seen a corner may be held (beyond the sighting's own)
CONTACT_SIGMA_M = 0.03  # a bump's contact point along the way it drove (the bumper arc)
PAYOUT_HOLD_S = 10.0  # a move held at L this long: stop (the plan and the reel disagree)
PAYOUT_RISE_M = 0.005  # near L, a payout this much above its least since: the motion pays out
# Near L, a smoothed payout this close to L stops the motion under way whatever the model says: a
# slow creep up to L (a corner the map does not know) stays under PAYOUT_RISE_M in the reel's noise.
PAYOUT_AT_L_M = 0.003
FUSE_MOVE_M = 0.01  # fuse a reel reading after this much motion ...
FUSE_TURN_RAD = 0.03  # ... or this much turning ...
FUSE_IDLE_S = 1.0  # ... or this long standing still


@dataclass
class _Look:
    """One neighbour the robot still has to look at from its current cell."""

    cell: Cell
    direction: float  # world angle from the current cell centre to the neighbour


@dataclass
class ControllerState:
    phase: str = "connecting"  # connecting, sensing, moving, backoff, hold, done, stopped
    reason: str = ""
    mode: str = "unknown"
    hold_reason: str = ""
    aborting: str = ""  # why coverage was abandoned (low battery, time), "" while covering
    frames: int = 0
    last_frame_t: float | None = None
    last_tether_t: float | None = None
    stalled: bool = False
    payout_m: float = 0.0
    tether_status: str = "OK"
    wheels: tuple[int, int] = (0, 0)
    bumps: int = 0


@dataclass
class Controller:
    profile: Profile
    calibration: Calibration
    config: RunConfig
    state: ControllerState = field(default_factory=ControllerState)

    def __post_init__(self) -> None:
        p, cfg = self.profile, self.config
        self.D = cfg.cell_size_m
        self.L = cfg.cable_length_m
        self.base: Point = cfg.base
        self.parser = StreamParser(expected_ids=p.stream_packets)
        self.tether_parser = TetherParser(p.tether.bearing_ticks_per_rev or None)
        self.localizer = Localizer(
            p, self.calibration, self.base, cfg.heading_rad, use_payout=True, use_bearing=cfg.use_bearing
        )
        self.planner = make_planner(cfg.planner, self.base, self.D, self.L, margin=cfg.cable_margin_m)
        self.cable = EstimatedCable(self.planner.grid)
        # k_sigma 0.5 was chosen when the covariance was several times wider than the error; the
        # filter is now near-consistent, so this gate is lenient (a tighter one is untested).
        self.tracker = CellTracker(self.base, self.D, max_sigma=cfg.max_sigma_m, k_sigma=0.5)
        self._uncertain_since: float | None = None
        self.motion = MotionExecutor(
            wheel_base_m=p.wheel_base_m,
            max_wheel_mm_s=min(p.max_wheel_speed_mm_s, 500),
            config=MotionConfig(cruise_mm_s=cfg.cruise_mm_s),
        )
        self._body_radius = body_diameter(p, self.D) / 2
        self.sensors: SensorGeometry | None = (
            create2_light_bumper(self._body_radius) if p.has_light_bumper else None
        )
        self.cell: Cell = (0, 0)  # planner cells are relative to S
        self.action: Action | None = None
        self._path_cells: list[Cell] = []
        self._looks: list[_Look] = []
        self._look_wait = 0
        self._look_signals: list[tuple[int, ...]] = []
        self._looking: _Look | None = None
        self._sensed: dict[Cell, int] = {}
        self._records: list[Record] = []
        self._hazard_clear_since: float | None = None
        self._safe_requested_t: float | None = None
        self._last_resync_t: float = -math.inf
        self._last_status_t = -math.inf
        self._last_grid_t = -math.inf
        self._last_pose_t = -math.inf
        self._t0: float | None = None
        self._started = False
        self._last_cmd_wheels: tuple[int, int] | None = None
        self._payout_hold = False
        self._payout_near_min = math.inf  # the least payout read since it came near L
        self._paying_out_sign = 0.0  # near L: the sign of forward speed the reel saw pay out
        self._payout_ema: float | None = None
        self._payout_held_since: float | None = None  # a move has been held at L since
        self._held_phase = "sensing"
        self._bump_cell: Cell | None = None
        self._bumps_here = 0
        self._stall_cell: Cell | None = None
        self._stalls_here = 0
        self._bump_move: tuple[Cell, Cell | None] | None = None
        self._move_bumps = 0
        self._graze_move: tuple[Cell, Cell | None] | None = None
        self._move_grazes = 0
        self._corner_reseeds = 0
        # At the last fused reel reading: (time, the model's S and corners, how many of them the
        # real cable wraps, the payout as of the estimate's time, the pose). See _on_tether.
        self._wraps: tuple[float, list[Point], int, float, Point] | None = None
        self._lost_since: float | None = None
        self.trail = Trail((0, 0))  # the robot's own way out, cell by cell (see _retrace_home)
        self._retracing = False  # coverage abandoned: home the way the robot came
        self._retrace_bumps: dict[tuple[Cell, Cell], int] = {}  # trail steps bumped, retracing
        self._drops = 0  # times the cable model let go of wraps the reel said it does not hold
        self._docks = 0  # docking attempts by the reel at S (see _dock_by_reel)
        self._restarts = 0  # coverage started again from S after a retrace (see _restart_at_s)
        self._last_bearing: float | None = None  # the reel's last bearing (calibrated), radians
        self._way_back_pending = False
        self._backoff_legs = 1
        self._backoff_since: float | None = None
        self._stall_ref: tuple[float, float, float, float] | None = None
        self._after_backoff = "next"  # after a back-off: "next" action, "return" to centre, "sense"
        self._frame_t: float | None = None
        self._fused_at: tuple[float, float, float, float] | None = None
        self._vel = (0.0, 0.0, 0.0)  # from odometry: to bring the pose to a reel reading's time
        self._bump_held = False  # the bumper has not released since the last bump was handled
        # (cell, direction it was entered in) when a bump short of its centre counted as arrival.
        self._bumped_in: tuple[Cell, Cell] | None = None
        # Where each wall face met so far lies along its normal, with its variance (0: on its edge).
        self._walls: dict[tuple[Cell, int], tuple[float, float]] = {}
        # How far from its cell edge a wall taken as on the edge may really be (its first sighting).
        self._edge_tol: dict[tuple[Cell, int], float] = {}
        self._wall_gated: dict[tuple[Cell, int], float] = {}  # the last gated fix's innovation
        self._pinned_in: Cell | None = None  # the cell where a back-off last timed out
        self._stops: dict[Cell, Point] = {}  # reach-in cells: where the robot stands in them
        self._seen_clear: set[Cell] = set()  # cells the light bumper saw nothing near the edge of
        self._nudges: dict[tuple[Cell, Cell], Point] = {}  # moves whose line is shifted sideways
        # Where bumps into a cell met its obstacle, the same way (for wrap-corner priors only).
        self._contacts: dict[tuple[Cell, int], tuple[float, float]] = {}

    # ------------------------------------------------------------------ inputs
    def start(self, t: float) -> list[bytes]:
        self._t0 = t
        self._log(
            t,
            2,
            f"start: profile {self.profile.name}, D={self.D} m, L={self.L} m, planner {self.config.planner}",
        )
        self.planner.start()
        self._planner_events(t)
        self._started = True
        # Passive first (Start), then Safe: Safe keeps the firmware's cliff and wheel-drop stops,
        # which Full would switch off. Then the stream that everything else runs on.
        return [cmd.start(), cmd.safe(), cmd.stream(list(self.profile.stream_packets))]

    def on_oi_rx(self, data: bytes, t: float) -> list[bytes]:
        out: list[bytes] = []
        for frame in self.parser.feed(data, t):
            out += self._on_frame(frame, t)
        return out

    def on_tether_rx(self, data: bytes, t: float) -> list[bytes]:
        out: list[bytes] = []
        for reading in self.tether_parser.feed(data, t):
            out += self._on_tether(reading, t)
        return out

    def on_timer(self, t: float) -> list[bytes]:
        s = self.state
        out: list[bytes] = []
        if s.phase in ("done", "stopped"):
            return out
        cfg = self.config.safety
        last = s.last_frame_t if s.last_frame_t is not None else self._t0
        if last is not None and t - last > cfg.frame_timeout_s:
            if not s.stalled:
                s.stalled = True
                self._log(
                    t, 3, f"no valid stream frame for {1000 * (t - last):.0f} ms: wheels stopped, re-syncing"
                )
                self._emit(t, "/planner/event", {"kind": "safety", "what": "stream_stall"})
            out += self._wheels(t, (0, 0), "stream stall")
            if t - self._last_resync_t >= cfg.resync_interval_s:
                self._last_resync_t = t
                # A robot that lost power or was reset sits in Off and ignores Stream: Start
                # wakes the OI (to Passive) without driving anything; Safe follows only once a
                # frame shows no hazard (see _check_mode).
                out += [cmd.start(), cmd.stream(list(self.profile.stream_packets))]
        lt = s.last_tether_t if s.last_tether_t is not None else self._t0
        if lt is not None and t - lt > cfg.tether_timeout_s and s.phase in ("moving", "sensing", "backoff"):
            # The reel is a safety input (it is what says the cable is near L): no reel, no motion.
            self._log(t, 3, f"no tether reading for {t - lt:.2f} s: wheels stopped")
            self._enter_hold(t, "tether silent")
            out += self._wheels(t, (0, 0), "tether silent")
        if self._started and self._t0 is not None and t - self._t0 > self.config.max_run_s and not s.aborting:
            self._abort(t, "run time limit")
        if t - self._last_status_t >= STATUS_PERIOD_S:
            self._last_status_t = t
            self._emit(t, "/status", self.status(t))
        return out

    def stop(self, t: float, reason: str) -> list[bytes]:
        """Wheels off, stream off, robot left in Passive. Safe to call more than once."""
        s = self.state
        if s.phase != "stopped":
            self._log(t, 2, f"stop: {reason}")
        s.phase = "stopped"
        s.reason = reason
        self.motion.cancel()
        s.wheels = (0, 0)
        self._emit(t, "/cmd/motion", {"right_mm_s": 0, "left_mm_s": 0, "reason": reason})
        self._emit(t, "/status", self.status(t))
        return stop_commands()

    # ------------------------------------------------------------------ state
    @property
    def done(self) -> bool:
        return self.state.phase in ("done", "stopped")

    def drain_records(self) -> list[Record]:
        r, self._records = self._records, []
        return r

    def status(self, t: float) -> dict[str, Any]:
        g = self.planner.grid
        covered = g.count(COVERED)
        known_free = covered + g.count(FREE)
        x, y, th = self.localizer.pose
        return {
            "state": self.state.phase,
            "mode": self.state.mode,
            "coverage_cells": covered,
            "cells_covered": covered,
            "cells_known": known_free,
            "coverage": covered / known_free if known_free else 0.0,
            "payout_m": round(self.state.payout_m, 4),
            "sigma_xy_m": round(self.localizer.sigma_xy, 4),
            "pose": [round(x, 4), round(y, 4), round(th, 4)],
            "frames": self.parser.stats.frames,
            "bad_checksums": self.parser.stats.bad_checksums,
            "resyncs": self.parser.stats.resyncs,
            "bumps": self.state.bumps,
            "hold": self.state.hold_reason,
            "aborting": self.state.aborting,
        }

    # ------------------------------------------------------------------ frames
    def _on_frame(self, f: SensorFrame, t: float) -> list[bytes]:
        s = self.state
        out: list[bytes] = []
        if s.stalled:
            s.stalled = False
            self._log(t, 2, "stream back")
            if s.phase in ("moving", "sensing", "backoff"):
                # Blind for a while (the robot may have rolled on at its last speed): go back to the
                # centre of the cell the planner last saw us arrive in, then plan afresh from there.
                self._after_backoff = "next"
                self._resume(t)
        s.frames += 1
        s.last_frame_t = t
        self._emit(
            t, "/oi/sensors", {"offset": f.offset, "packets": {_KEYS[k]: v for k, v in f.values.items()}}
        )
        dr0 = self.localizer.odometry_only_pose
        self.localizer.on_odometry(f.values, t)
        if self._way_back_pending:
            self._way_back()
        dr1 = self.localizer.odometry_only_pose
        if self._frame_t is not None and t > self._frame_t:
            dt = t - self._frame_t
            self._vel = ((dr1[0] - dr0[0]) / dt, (dr1[1] - dr0[1]) / dt, wrap_angle(dr1[2] - dr0[2]) / dt)
        self._frame_t = t
        x, y, th = self.localizer.pose
        for fact in self.tracker.on_pose(x, y, th, self.localizer.cov):
            self._emit(t, "/tracker/fact", fact.to_dict())
        self._emit_pose(t)
        if s.phase in ("done", "stopped"):
            return out
        out += self._check_mode(f, t)
        if s.phase == "hold":
            return out
        out += self._check_battery(f, t)
        if s.phase == "connecting":
            if s.mode in ("safe", "full"):
                s.phase = "sensing"
                self._begin_sensing(t)
            return out
        if not self._bumped(f):
            self._bump_held = False
        elif s.phase == "moving":
            if self._bump_held:
                # Still pressed from the bump just handled (the back-off ended in contact): not
                # news about the way ahead. Reverse straight out of it before going on.
                out += self._wheels(t, (0, 0), "bump held")
                self.action = None
                self._path_cells = []
                self._reverse("next")
                return out
            self._bump_held = True
            return out + self._on_bump(t, f)
        if self._stalled(t) and s.phase in ("moving", "backoff", "sensing"):
            # Wheels driven but going nowhere (pinned against something the bumper no longer
            # reports, or held by the cable): treat it as a bump ahead.
            self._log(t, 3, f"no motion for {STALL_S:.1f} s with the wheels driven: treating it as a bump")
            self._stall_ref = None
            if s.phase == "moving":
                return out + self._on_bump(t, f, stall=True)
            self.motion.cancel()
            # A stall out of a move counts as a contact too: a body wedged so that neither the
            # back-off nor the turn to look can move would otherwise try for ever.
            stuck = self._count_contact(t, stall=True)
            if stuck is not None:
                return out + stuck
            # Stalled while turning to look: back off, then finish the looking (the planner has
            # not been told of this arrival yet); stalled in a back-off: carry on with the plan.
            self._reverse("sense" if s.phase == "sensing" else "next")
        if s.phase == "sensing":
            out += self._sense_step(f, t)
        elif s.phase in ("moving", "backoff"):
            out += self._move_step(t)
        return out

    def _check_mode(self, f: SensorFrame, t: float) -> list[bytes]:
        s = self.state
        raw = f.oi_mode_raw
        out: list[bytes] = []
        if raw is not None:
            m = raw - 1 if self.profile.quirks.mode_off_by_one else raw
            s.mode = OI_MODES[m] if 0 <= m < 4 else f"invalid({raw})"
        hazard = _hazard(f)
        cfg = self.config.safety
        if hazard:
            self._hazard_clear_since = None
            if s.phase != "hold" or s.hold_reason != hazard:
                self._log(t, 3, f"{hazard}: wheels stopped, waiting for a safe state")
                self._emit(t, "/planner/event", {"kind": "safety", "what": hazard})
                self._enter_hold(t, hazard)
                if hazard == "cliff" and s.phase == "hold":
                    self._mark_ahead_blocked(t)
            out += self._wheels(t, (0, 0), hazard)
            return out
        if s.phase == "connecting":
            if s.mode == "passive" and (self._safe_requested_t is None or t - self._safe_requested_t > 0.5):
                self._safe_requested_t = t
                out.append(cmd.safe())
            return out
        if s.mode == "passive" and s.phase not in ("hold",):
            # The firmware dropped to Passive on its own (charger, a hazard we did not see, a
            # user's button): do not force Safe straight back; hold and see.
            self._log(t, 3, "robot dropped to Passive: holding")
            self._enter_hold(t, "passive")
            return out + self._wheels(t, (0, 0), "passive")
        if s.phase == "hold" and s.hold_reason == "tether silent":
            lt = s.last_tether_t
            if lt is not None and t - lt < cfg.tether_timeout_s / 2:
                self._log(t, 2, "tether readings back: resuming")
                s.hold_reason = ""
                self._resume(t)
            return out
        if s.phase == "hold":
            if self._hazard_clear_since is None:
                self._hazard_clear_since = t
            if t - self._hazard_clear_since < cfg.hazard_clear_s:
                return out
            if s.mode == "passive":
                if self._safe_requested_t is None or t - self._safe_requested_t > 1.0:
                    self._safe_requested_t = t
                    self._log(t, 2, "hazard clear: asking for Safe again")
                    out.append(cmd.safe())
                return out
            if s.mode in ("safe", "full"):
                self._log(t, 2, f"resuming after {s.hold_reason}")
                s.hold_reason = ""
                self._resume(t)
        return out

    def _enter_hold(self, t: float, why: str) -> None:
        s = self.state
        if s.phase != "hold":
            self._held_phase = s.phase
            self._hazard_clear_since = None  # every hold waits its full hazard_clear_s
        s.phase = "hold"
        s.hold_reason = why
        self.motion.cancel()

    def _resume(self, t: float) -> None:
        s = self.state
        prev = getattr(self, "_held_phase", "sensing")
        if prev == "connecting":
            s.phase = "sensing"
            self._begin_sensing(t)
            return
        # Go back to the centre of the cell we are in, then carry on with a fresh plan. (The way
        # back is chosen on the next frame, once the encoders have told how far we rolled.)
        self.action = None
        self._path_cells = []
        s.phase = "backoff"
        self.motion.follow([self._home(self.cell)])
        self._way_back_pending = True

    def _way_back(self) -> None:
        """After a blind spell: back to our cell through known cells, not straight across.

        Rolled on at the last speed, the robot may be cells away, with an obstacle between.
        """
        self._way_back_pending = False
        if self.state.phase != "backoff":
            return
        x, y, _ = self.localizer.pose
        here = self.planner.grid.cell_of(x, y)
        if here == self.cell:
            return
        g = self.planner.grid
        path = shortest_path(here, self.cell, lambda c: g.state(c) in (COVERED, FREE))
        if path:
            self.motion.follow([self._centre(here), *(self._home(c) for c in path)])
            self._backoff_legs = 1 + len(path)  # time for each cell on the way

    def _check_battery(self, f: SensorFrame, t: float) -> list[bytes]:
        charge, cap = f.battery_charge_mah, f.battery_capacity_mah
        if charge is None or not cap or self.state.aborting:
            return []
        if charge / cap < self.config.safety.low_battery_fraction:
            self._abort(t, f"low battery ({charge}/{cap} mAh)")
        return []

    def _abort(self, t: float, why: str) -> None:
        s = self.state
        s.aborting = why
        self._log(t, 3, f"abandoning coverage: {why}; retreating to S along the cable")
        self._emit(t, "/planner/event", {"kind": "abort", "why": why})
        if s.phase in ("moving", "sensing"):
            self._back_to_cell()

    def _back_to_cell(self) -> None:
        """Drop the move or the looking under way and go back to this cell's place."""
        self.motion.cancel()
        self._looks = []
        self._looking = None
        self.state.phase = "backoff"
        self.action = None
        self.motion.follow([self._home(self.cell)])

    # ------------------------------------------------------------------ sensing
    def _begin_sensing(self, t: float) -> None:
        """Look at every neighbour of the current cell the planner does not know yet."""
        g = self.planner.grid
        cx, cy = self.cell
        self._looks = []
        self._sensed = {}
        for dx, dy in NEIGHBOURS:
            nb = (cx + dx, cy + dy)
            st = g.state(nb)
            if st in (OBSTACLE, COVERED, FREE):
                continue
            self._looks.append(_Look(nb, math.atan2(dy, dx)))
        self._looking = None
        if self.sensors is None:
            # Touch sensing (Create 1): assume free; a bump on the way in will say otherwise.
            for lk in self._looks:
                self._sensed[lk.cell] = FREE
            self._looks = []
        self.state.phase = "sensing"

    def _sense_step(self, f: SensorFrame, t: float) -> list[bytes]:
        assert self.state.phase == "sensing"
        x, y, th = self.localizer.pose
        geom = self.sensors
        if self._looking is None:
            if not self._looks:
                return self._finish_sensing(t)
            # Pick the neighbour a sensor already points at; otherwise turn to face the first.
            for lk in self._looks:
                if geom is not None and sensors_for(geom, th, lk.direction):
                    self._looking = lk
                    break
            if self._looking is None:
                lk = self._looks[0]
                self._looking = lk
                self.motion.turn_to(lk.direction)
            self._look_wait = SETTLE_FRAMES
            self._look_signals = []
        if not self.motion.idle:
            wheels, _ = self.motion.step(x, y, th)
            if self.motion.idle:
                wheels = (0, 0)
            return self._wheels(t, wheels, "turn to look")
        out = self._wheels(t, (0, 0), "look")
        if self._look_wait > 0:
            self._look_wait -= 1
            return out
        sig = f.light_bump_signals
        if sig is not None:
            self._look_signals.append(sig)
        if len(self._look_signals) < READ_FRAMES:
            return out
        lk = self._looking
        self._looking = None
        self._looks.remove(lk)
        assert geom is not None
        sensors = sensors_for(geom, th, lk.direction)
        avg = [sum(s[i] for s in self._look_signals) / len(self._look_signals) for i in range(6)]
        readings = [(sn, avg[sn.packet - 46]) for sn in sensors]
        lo = self._cell_lo(lk.cell)
        verdict = classify_neighbour(geom, (x, y, th), lo, self.D, readings) if readings else None
        if verdict is None:
            # The sensors that see it do not decide: face it squarely and look again.
            if not sensors or abs(wrap_angle(lk.direction - th)) > 0.05:
                self._looks.insert(0, lk)
                self._looking = lk
                self.motion.turn_to(lk.direction)
                self._look_wait = SETTLE_FRAMES
                self._look_signals = []
                return out
            verdict = "free"  # squarely faced, nothing within range
        self._sensed[lk.cell] = OBSTACLE if verdict == "obstacle" else FREE
        if verdict == "free" and all(geom.gap(sig) >= self.D / 4 for _, sig in readings):
            self._seen_clear.add(lk.cell)
        if verdict == "obstacle":
            k = NEIGHBOURS.index((lk.cell[0] - self.cell[0], lk.cell[1] - self.cell[1]))
            oblique = math.inf
            for sn, sig in readings:
                hit = geom.bumper_radius_m + geom.gap(sig)
                c = math.cos(th + sn.angle_rad - lk.direction)
                if hit < math.inf and c > 0.9:
                    self._wall_fix(t, k, hit * c, LIGHT_FIX_SIGMA_M, "light")
                elif hit < math.inf and c > 0.5:
                    oblique = min(oblique, hit * c)
            if oblique < math.inf:
                self._note_contact(k, oblique, CONTACT_SIGMA_M)
        self._emit(
            t, "/planner/event", {"kind": "look", "cell": list(lk.cell), "verdict": verdict, "signals": avg}
        )
        return out

    def _finish_sensing(self, t: float) -> list[bytes]:
        x, y, _ = self.localizer.pose
        cell = self.tracker.certain_cell(x, y, self.localizer.cov)
        if cell != self.cell:
            # The estimate cannot say we are in this cell: what was sensed might belong to
            # another one. Stand still and let the reel readings tighten the estimate; if they
            # do not, report the arrival without the sensed neighbours (they stay unknown and
            # are looked at again from another cell) rather than mark the wrong cells.
            if self._uncertain_since is None:
                self._uncertain_since = t
                self._log(t, 3, f"pose too uncertain to place the robot in {self.cell}: waiting")
            if t - self._uncertain_since < UNCERTAIN_WAIT_S:
                return self._wheels(t, (0, 0), "uncertain")
            self._log(t, 3, f"still uncertain in {self.cell}: its neighbours are left unknown")
            self._sensed = {}
        self._uncertain_since = None
        sensed = dict(self._sensed)
        self._sensed = {}
        self.planner.on_arrival(self.cell, sensed)
        self._planner_events(t)
        self._emit_grid(t, force=True)
        return self._next_action(t)

    # ------------------------------------------------------------------ moving
    def _next_action(self, t: float) -> list[bytes]:
        s = self.state
        if s.aborting:
            act = self._retreat_action(t)
        else:
            self._check_planner_cable(t)
            self._tell_cable_excess(t)
            act = self.planner.next_action()
        self._planner_events(t)
        away = self.cell != (0, 0) or s.payout_m > HOME_PAYOUT_M
        if act is None and away and not self._retracing and (way := self.trail.way_home(self.cell)):
            # The planner finds no way home over its cable model (a wrap it let go of, or one it
            # never had, leaves it out of step with the real cable): the way the robot came is one.
            self._start_retrace(
                t,
                "no way home by the cable model",
                f"the planner finds no way home from {self.cell} along its cable model",
                len(way),
            )
            act = self._retreat_action(t)
        if act is None and away and (out := self._dock_by_reel(t)) is not None:
            return out
        if act is None and not away and self._restart_at_s(t):
            act = self.planner.next_action()
            self._planner_events(t)
        if act is None:
            if not s.aborting and away:
                # The planner has no move left but the robot is not home: no way back was found.
                # Do not report success; stop here and say so.
                self._log(t, 4, f"no way home from {self.cell}: stopping; the robot needs a hand")
                s.aborting = f"no way home from {self.cell}"
            elif s.aborting and away:
                self._log(t, 4, f"the retreat found no way home from {self.cell}: stopping here")
            return self._finish(t)
        self.action = act
        # Cut corners are not driven through (a diagonal leg instead), nor reported as entered.
        driven = act.driven()
        self._path_cells = list(driven)
        self._emit(t, "/planner/event", {**act.to_dict(), "kind": "action", "action": act.kind})
        s.phase = "moving"
        if act.stop_at is not None:
            self._stops[act.target] = (float(act.stop_at[0]), float(act.stop_at[1]))
        points = [self._home(c) for c in driven]
        start = self._home(self.cell)
        shift = self._nudges.get((self.cell, driven[0])) if driven else None
        if shift is not None:
            start = (start[0] + shift[0], start[1] + shift[1])
            points[0] = (points[0][0] + shift[0], points[0][1] + shift[1])
        self.motion.follow(points, start=start)
        return self._move_step(t)

    def _tell_cable_excess(self, t: float) -> None:
        """Tell the planner what the reel shows of its cable model's excess length: at the last
        reading the filter took, the real cable wrapped the estimated corners c1..cj (the model's
        a1..aj) and ran straight to the robot, so the real length to cj was the payout less
        |cj - robot|, and never less than the polyline through S and c1..cj
        (TCPlanner.set_cable_excess). Nothing from a reading older than REEL_FRESH_S, or once the
        model's first j corners have changed."""
        tell = getattr(self.planner, "set_cable_excess", None)
        if tell is None:
            return
        snap = self._wraps
        if snap is None or t - snap[0] > REEL_FRESH_S or snap[2] == 0:
            tell(None)
            return
        _, model, j, payout, robot = snap
        loc = self.localizer
        sigma_c = loc.corner_sigma(j - 1)
        if len(model) <= j or self.cable.corners()[: j + 1] != model[: j + 1] or not math.isfinite(sigma_c):
            tell(None)
            return
        pts = [self.base, *loc.corner_points()[:j]]  # as that reading left them
        sigma = self.calibration.sigma_payout_m + loc.sigma_xy
        real = max(payout - math.dist(pts[j], robot), _polyline(pts) - 3.0 * sigma_c)
        prefix = _polyline(model[: j + 1]) - real
        tell(CableExcess(tuple(model[1 : j + 1]), pts[j], prefix, robot, sigma, sigma_c))

    def _dock_by_reel(self, t: float) -> list[bytes] | None:
        """In the S cell by the estimate, with the reel still paying out more than HOME_PAYOUT_M:
        drive to S by the reel's range and bearing. None if that cannot be done (then the robot
        stops where it is and says so).

        The estimate can end a long run a cell's fraction off with a covariance too small to let
        the reel's payout pull it back (every reading gated out: cluttered seed 1 ended 19 cm
        from S, the estimate 5 cm from it). With the cable straight from S, and short, the reel
        measures where S is from the robot directly: the range along the bearing, the heading's
        error turning it by payout x dθ (millimetres here). The pose is re-seated on that fix
        and the robot driven to S; on arrival the check repeats, MAX_DOCKS times at most.
        """
        s = self.state
        b = self._last_bearing if self.config.use_bearing else None
        r = s.payout_m
        if self.cell != (0, 0) or b is None or self._docks >= MAX_DOCKS or r > DOCK_MAX_M * self.D:
            return None
        # Wraps the model still has further out (one it failed to unwind) are not real.
        if self.cable.could_hold_within(r):
            return None
        wraps = len(self.cable.corners()) - 1
        self._docks += 1
        loc = self.localizer
        x, y, th = loc.pose
        fix = (self.base[0] - r * math.cos(th + b), self.base[1] - r * math.sin(th + b))
        cal = self.calibration
        var_th = float(loc.cov[2, 2])
        var_xy = cal.sigma_payout_m**2 + r * r * (cal.sigma_bearing_rad**2 + var_th) + 1e-6
        cov = np.diag([var_xy, var_xy, var_th])
        loc.reset((*fix, th), cov, odometry_too=False)
        self.cable.straighten(fix)
        off = math.dist(fix, (x, y))
        self._log(
            t,
            3,
            f"at S by the estimate but the reel pays out {r:.3f} m: docking by its range and bearing"
            f" (the estimate was {off:.3f} m off; attempt {self._docks} of {MAX_DOCKS}"
            + (f"; the cable model's {wraps} wrap(s) let go of)" if wraps else ")"),
        )
        self._emit(
            t,
            "/planner/event",
            {
                "kind": "dock",
                "payout_m": round(r, 4),
                "bearing_rad": round(b, 4),
                "estimate_off_m": round(off, 4),
                "wraps_let_go": wraps,
                "attempt": self._docks,
            },
        )
        self.action = None
        self._path_cells = []
        s.phase = "moving"
        self.motion.follow([self.base], start=fix)
        return self._move_step(t)

    def _restart_at_s(self, t: float) -> bool:
        """Home by the robot's own trail with the cable in, after coverage was given up over a
        cable model that the reel (or the planner's search for a way home) found out of step with
        the real cable: start coverage again from S. At S with the cable in, the model is right
        again (straight from S), and the floor known so far is kept: only what was left is
        driven. Not after the other aborts (battery, time, stuck: their cause has not gone away),
        and MAX_RESTARTS times at most (a model that goes wrong the same way again retraces
        again). Before, the run ended there: cluttered seed 1 stopped at 94 % with cells near S
        given up for want of a path over the tangled model."""
        s = self.state
        fn: Callable[[], list] | None = getattr(self.planner, "restart_at_base", None)
        if (
            fn is None
            or not self._retracing
            or self._restarts >= MAX_RESTARTS
            or self.cell != (0, 0)
            or s.payout_m > HOME_PAYOUT_M
        ):
            return False
        self._restarts += 1
        why = s.aborting
        if not self.cable.could_hold_within(s.payout_m):
            x, y, _ = self.localizer.pose
            self.cable.straighten((x, y))
        fn()
        self._retracing = False
        self._retrace_bumps = {}
        self.trail = Trail((0, 0))
        s.aborting = ""
        self._bumps_here = self._stalls_here = 0
        self._log(
            t,
            3,
            f"home by the trail with the cable in ({why}): starting coverage again from S"
            f" ({self._restarts} of {MAX_RESTARTS})",
        )
        return True

    def _set_cell(self, c: Cell) -> None:
        if self._bumped_in is not None and self._bumped_in[0] != c:
            self._bumped_in = None
        self.cell = c
        self.trail.visit(c)

    def _retreat_action(self, t: float | None = None) -> Action | None:
        if self._retracing:
            if self.cell == (0, 0):
                return None
            way = self.trail.way_home(self.cell)
            if way and self._retrace_bumps.get((self.cell, way[0]), 0) >= 2:
                nxt = way[0]
                if self._retrace_detour(way):
                    way = self.trail.way_home(self.cell)
                    if t is not None:
                        self._detour_taken(t, nxt, way, "keeps bumping")
            if not way:
                return None  # (not on the trail: _next_action says there is no way home)
            return Action("retreat", tuple(way), (0, 0))
        fn: Callable[[], Action | None] | None = getattr(self.planner, "retreat_action", None)
        if fn is not None:
            return fn()
        # A planner without one: the shortest way home through covered cells.
        if self.cell == (0, 0):
            return None
        g = self.planner.grid
        path = shortest_path(self.cell, (0, 0), lambda c: g.state(c) == COVERED)
        return None if not path else Action("retreat", tuple(path), (0, 0))

    def _retrace_round_hold(self, t: float) -> bool:
        """Retracing, the trail's next step is held at L: it pays out where the robot, on its way
        out, stopped short of L (a reach-in's stop short of the cell's centre, or the estimate off
        by a few cm). Go round it as round a step that keeps bumping (`_retrace_detour`: only by a
        loop with the trail that encloses nothing but covered cells, so the cable unwinds the
        same). False if there is no such way round."""
        here = self.cell
        way = self.trail.way_home(here)
        if not way:
            return False
        self._retrace_bumps[(here, way[0])] = 2
        if not self._retrace_detour(way, farthest=True):
            return False
        self._detour_taken(t, way[0], self.trail.way_home(here) or [], "is held at L")
        self.motion.cancel()
        self.action = None
        self._path_cells = []
        return True

    def _detour_taken(self, t: float, nxt: Cell, via: list[Cell], why: str) -> None:
        self._log(t, 3, f"retracing: the step {self.cell} -> {nxt} {why}; round it by {via[:4]}")
        self._emit(
            t,
            "/planner/event",
            {
                "kind": "retrace_detour",
                "cell": list(self.cell),
                "via": [list(c) for c in via[:4]],
                "why": why,
            },
        )

    def _retrace_detour(self, way: list[Cell], *, farthest: bool = False) -> bool:
        """The trail's next step keeps bumping (an obstacle off the grid, the estimate a few cm off
        where it once passed): go round it through covered cells to a trail cell a few steps on,
        provided the loop the detour makes with the trail encloses no cell that is not covered
        (then the cable, which lies along the trail, is unwound the same way). The nearest such
        cell, to stay by the trail; with `farthest`, the farthest (a step held at L is the start
        of a loop out, which the detour should cut off whole)."""
        from tc_robot.core.geometry import point_in_polygon

        g = self.planner.grid
        here = self.cell
        if self.trail.cells[-1] != here:
            return False

        def step_ok(a: Cell, b: Cell) -> bool:
            return self._retrace_bumps.get((a, b), 0) < 2 and self._retrace_bumps.get((b, a), 0) < 2

        ks = range(1, min(len(way), 8))
        for k in reversed(ks) if farthest else ks:
            goal = way[k]
            path = shortest_path(here, goal, lambda c: g.state(c) == COVERED, edge_ok=step_ok)
            if not path or len(path) > k + 4:
                continue
            loop = [here, *path, *way[:k][::-1]]
            poly = [(float(c[0]), float(c[1])) for c in loop]
            xs, ys = [c[0] for c in loop], [c[1] for c in loop]
            inside = [
                (i, j)
                for i in range(min(xs), max(xs) + 1)
                for j in range(min(ys), max(ys) + 1)
                if g.state((i, j)) != COVERED and point_in_polygon((float(i), float(j)), poly)
            ]
            if inside:
                continue
            self.trail.reroute(here, k, path)
            return True
        return False

    def _move_step(self, t: float) -> list[bytes]:
        s = self.state
        if s.phase == "backoff":
            if self._backoff_since is None:
                self._backoff_since = t
            elif t - self._backoff_since > BACKOFF_TIMEOUT_S * self._backoff_legs:
                # Pinned against something (the body stalls in contact): stop trying to reach
                # the exact point; carry on from here.
                self._log(
                    t,
                    3,
                    f"back-off did not finish in {BACKOFF_TIMEOUT_S * self._backoff_legs:.0f} s:"
                    " carrying on from here",
                )
                self.motion.cancel()
                self._backoff_since, self._backoff_legs = None, 1
                self._pinned_in = self.cell
                after, self._after_backoff = self._after_backoff, "next"
                if after == "sense":
                    self._begin_sensing(t)
                    return self._wheels(t, (0, 0), "back-off timeout")
                s.phase = "moving"
                return self._wheels(t, (0, 0), "back-off timeout") + self._next_action(t)
        else:
            self._backoff_since, self._backoff_legs = None, 1
        x, y, th = self.localizer.pose
        before = self.motion.passed
        wheels, arrived = self.motion.step(x, y, th)
        if s.phase == "moving":
            for _ in range(self.motion.passed - before):
                if not self._path_cells:
                    break
                c = self._path_cells.pop(0)
                self._set_cell(c)
                if self._path_cells:
                    self.planner.on_arrival(c, {})
                    self._planner_events(t)
        wanted = wheels
        wheels = self._limit_payout(t, wheels)
        if wanted != (0, 0) and wheels == (0, 0):
            if self._payout_held_since is None:
                self._payout_held_since = t
            elif t - self._payout_held_since > PAYOUT_HOLD_S:
                # The plan keeps asking for cable the reel says is not there: the estimate or the
                # cable model is off by more than the margins. Waiting changes nothing.
                if self._retracing and self._retrace_round_hold(t):
                    self._payout_held_since = None
                    return self._wheels(t, (0, 0), "retrace detour") + self._next_action(t)
                way = None if self._retracing else self.trail.way_home(self.cell)
                if way:
                    # The real cable is longer than the model: caught on something the map does
                    # not know. Back the way the robot came, which unwinds it.
                    self._payout_held_since = None
                    self._start_retrace(
                        t,
                        "held at L",
                        f"held at L for {PAYOUT_HOLD_S:.0f} s: the plan and the reel disagree",
                        len(way),
                    )
                    self._back_to_cell_then_retrace()
                    return self._wheels(t, (0, 0), "retrace")
                self._log(
                    t,
                    4,
                    f"held at L for {PAYOUT_HOLD_S:.0f} s: the plan and the reel disagree;"
                    " stopping, the robot needs a hand",
                )
                s.aborting = "held at L"
                return self._finish(t)
        else:
            self._payout_held_since = None
        out = self._wheels(t, wheels, s.phase)
        if arrived:
            out = self._wheels(t, (0, 0), "arrived")
            if s.phase == "backoff":
                self._backoff_legs = 1
                after, self._after_backoff = self._after_backoff, "next"
                if after == "return":
                    self.motion.follow([self._home(self.cell)])
                    return out
                if after == "sense":
                    self._begin_sensing(t)
                    return out
                s.phase = "moving"
                out += self._next_action(t)
            else:
                self.action = None
                self._begin_sensing(t)
        return out

    def _limit_payout(self, t: float, wheels: tuple[int, int]) -> tuple[int, int]:
        """Near L, or while the reel reports over-tension, refuse motion that pays out more cable:
        by the model (the motion's component away from the last corner), and once the reel has
        seen a motion pay out anyway (the estimate is off), that way whatever the model says."""
        s = self.state
        near = s.payout_m >= self.L - self.config.safety.payout_stop_margin_m or s.tether_status == "OVER"
        v = 0.5 * (wheels[0] + wheels[1])
        if not near:
            self._payout_hold = False
            self._payout_near_min, self._paying_out_sign, self._payout_ema = math.inf, 0.0, None
            return wheels
        # Smoothed (the reel's noise is a few mm a reading), per frame.
        ema = self._payout_ema = (
            s.payout_m if self._payout_ema is None else (0.8 * self._payout_ema + 0.2 * s.payout_m)
        )
        self._payout_near_min = min(self._payout_near_min, ema)
        last_v = 0.5 * (s.wheels[0] + s.wheels[1])  # what has been driving since the last frame
        at_l = ema >= self.L - PAYOUT_AT_L_M and not self._paying_out_sign
        if (ema > self._payout_near_min + PAYOUT_RISE_M or at_l) and last_v != 0.0:
            # The reel says the motion under way pays out, whatever the model says (the estimate
            # or the cable model is wrong): from here on only the opposite way is allowed.
            self._paying_out_sign = math.copysign(1.0, last_v)
            self._payout_near_min = ema
            how = "at L" if at_l else "rising"
            self._log(t, 3, f"payout {s.payout_m:.3f} m near L = {self.L} m and {how}: that way is stopped")
        if self._paying_out_sign:  # the reel has spoken: it overrules the model
            blocked = v * self._paying_out_sign > 0.0 and wheels[0] * wheels[1] >= 0
            return (0, 0) if blocked else wheels
        anchor = self.cable.corners()[-1]
        x, y, th = self.localizer.pose
        ux, uy = x - anchor[0], y - anchor[1]
        if v * (ux * math.cos(th) + uy * math.sin(th)) <= 0.0:
            return wheels
        if not self._payout_hold:
            self._payout_hold = True
            self._log(t, 3, f"payout {s.payout_m:.3f} m near L = {self.L} m: forward motion stopped")
            self._emit(
                t, "/planner/event", {"kind": "safety", "what": "payout_limit", "payout_m": s.payout_m}
            )
        return (0, 0) if wheels[0] * wheels[1] >= 0 else wheels

    def _stalled(self, t: float) -> bool:
        """True once the wheels have been commanded to move for STALL_S with no odometry motion."""
        r, l_ = self.state.wheels
        od = self.localizer.odometry_only_pose
        if abs(r) < 20 and abs(l_) < 20:
            self._stall_ref = None
            return False
        ref = self._stall_ref
        if (
            ref is None
            or math.hypot(od[0] - ref[1], od[1] - ref[2]) > 0.01
            or abs(wrap_angle(od[2] - ref[3])) > 0.03
        ):
            self._stall_ref = (t, od[0], od[1], od[2])
            return False
        return t - ref[0] > STALL_S

    def _bumped(self, f: SensorFrame) -> bool:
        return bool(f.bump_left or f.bump_right)

    def _on_bump(self, t: float, f: SensorFrame, stall: bool = False) -> list[bytes]:
        """Stop; mark the cell the bumper hit if it is the one we were driving into; recover.

        A bump on one side only while passing a known obstacle or wall is a graze (the pose is a
        centimetre off), not news about the next cell: the robot recovers and tries again.
        """
        s = self.state
        s.bumps += 1
        out = self._wheels(t, (0, 0), "bump")
        x, y, th = self.localizer.pose
        left, right = bool(f.bump_left), bool(f.bump_right)
        front = left == right
        side = "front" if front else ("front_left" if left else "front_right")
        if stall:
            side = "stall"
        # The neighbour the contact points at, if the estimate can say which cell we are in.
        # (The heading is taken as it is: the bumper only says front / front-left / front-right.)
        nxt = self._path_cells[0] if self._path_cells else None
        hit = None
        # On a straight leg past cut corners the robot may be a cell away from `self.cell` (the
        # leg's start): what it touched is not told from there (no wall fix from it); the leg
        # counts its bumps like any move, then is marked blocked (no leg through there again).
        on_leg = nxt is not None and abs(nxt[0] - self.cell[0]) + abs(nxt[1] - self.cell[1]) > 1
        if not on_leg and self.tracker.certain_cell(x, y, self.localizer.cov) is not None:
            if stall:
                k = self._touching_wall(nxt)
                if k is not None:
                    hit = (self.cell[0] + NEIGHBOURS[k][0], self.cell[1] + NEIGHBOURS[k][1])
                elif nxt is not None and nxt != self.cell:
                    hit = nxt  # nothing known explains it: the way ahead is blocked
            else:
                a = (
                    th
                    + {"front": 0.0, "front_left": math.radians(50), "front_right": -math.radians(50)}[side]
                )
                hit = self._contact_neighbour(a, nxt)
        grazed = hit is not None and hit != nxt and self.planner.grid.state(hit) == OBSTACLE
        if grazed:
            # Only a wall the light bumper already placed: a bump into the cell we were driving
            # into may be a partial obstacle (or a graze), whose face is not on the cell edge.
            k = NEIGHBOURS.index((hit[0] - self.cell[0], hit[1] - self.cell[1]))
            self._wall_fix(t, k, self._body_radius, BUMP_FIX_SIGMA_M, "bump")
        if self._retracing and nxt is not None:
            self._retrace_bumps[(self.cell, nxt)] = self._retrace_bumps.get((self.cell, nxt), 0) + 1
        stuck = self._count_contact(t)
        if stuck is not None:
            return out + stuck
        if nxt is not None and math.dist((x, y), self._home(nxt)) < ARRIVAL_BUMP_M:
            # Touched the wall beyond the target (the estimate is a centimetre off): the robot is
            # in the cell; back off a little and carry on as if it had stopped on the centre.
            self._log(t, 2, f"bump on arrival in {nxt}: treated as arrived")
            self._path_cells.pop(0)
            came = (nxt[0] - self.cell[0], nxt[1] - self.cell[1])
            self._set_cell(nxt)
            self._bumped_in = (nxt, came)
            if self._path_cells:
                self.planner.on_arrival(nxt, {})
                self._planner_events(t)
            self.action = None
            self._path_cells = []
            self._reverse("sense")
            return out
        move = (self.cell, nxt)
        # A graze of a known wall says nothing about the cell ahead, once; the same move grazing
        # again and again does: the wall reaches into the way (furniture off its cell edge).
        if grazed:
            self._move_grazes = self._move_grazes + 1 if move == self._graze_move else 1
            self._graze_move = move
        else:
            self._move_bumps = self._move_bumps + 1 if move == self._bump_move else 1
            self._bump_move = move
        # The same move bumped twice: whatever the bumper's side, the body does not fit into that
        # cell (an obstacle reaching into its far part, beyond the light bumper's range). But a
        # bump on one side, off the way ahead, into a cell the light bumper saw clear is more
        # likely the corner of a door frame the robot passes a few centimetres off its line (the
        # estimate is off across it), if there is an opening beside us on that side: that move
        # is retried on a line shifted away from the bumped side, and only a third such bump
        # blocks the cell. (Without the opening test, off-grid rooms, where furniture pokes into
        # cells everywhere, bumped more and gave up more cells.)
        per_move = 2
        if (
            side in ("front_left", "front_right")
            and not grazed
            and hit != nxt
            and nxt in self._seen_clear
            and self._opening_beside(nxt, side)
        ):
            per_move = SIDE_BUMPS_PER_MOVE
            self._nudge(move, 1.0 if side == "front_right" else -1.0)
        if (
            nxt is not None
            and nxt != self.cell
            and (
                (not grazed and ((hit is not None and hit == nxt) or self._move_bumps >= per_move))
                or (grazed and self._move_grazes >= GRAZES_PER_MOVE)
            )
        ):
            self._log(t, 3, f"bump moving from {self.cell} to {nxt}: marked blocked, backing off, replanning")
            step = (nxt[0] - self.cell[0], nxt[1] - self.cell[1])
            if not grazed and side != "stall" and step in NEIGHBOURS:
                k = NEIGHBOURS.index(step)
                a = th + {"front": 0.0, "front_left": 0.87, "front_right": -0.87}[side]  # ±50°
                along = self._body_radius * (NEIGHBOURS[k][0] * math.cos(a) + NEIGHBOURS[k][1] * math.sin(a))
                self._note_contact(k, along, CONTACT_SIGMA_M)
            # On from a cell it was stopped in short of the centre, the same way: that was
            # something in this cell's far part, and it is what stops the robot again. The step
            # is barred; the cell beyond is not known to be blocked (it may be open from its other
            # sides: lab-map seeds 9-17 lost cell (9, 5) so in seven of nine runs).
            self.planner.on_blocked(self.cell, nxt, step_only=self._bumped_in == (self.cell, step))
            self._planner_events(t)
        else:
            self._log(t, 3, f"{side} bump near {hit} moving from {self.cell}: recovering, then retrying")
        self.action = None
        self._path_cells = []
        s.phase = "backoff"
        centre = self._home(self.cell)
        if math.dist((x, y), centre) < BACKOFF_M and front:
            # Bumped at the centre (the obstacle reaches into our cell's edge): still back away a
            # little so the bumper releases, then return.
            self._reverse("return")
        else:
            # A front bump backs straight out; a side graze turns towards the centre first, since
            # reversing would drag the bumper along the wall.
            self.motion.follow([centre], reverse_ok=front)
        return out

    def _count_contact(self, t: float, stall: bool = False) -> list[bytes] | None:
        """One more bump (or stall out of a move) without leaving this cell: abandon coverage
        after STUCK_BUMPS (STUCK_STALLS), stop for good after twice that (the commands to send
        then), else None."""
        s = self.state
        if stall:
            self._stalls_here = self._stalls_here + 1 if self._stall_cell == self.cell else 1
            self._stall_cell = self.cell
            n, limit, what = self._stalls_here, STUCK_STALLS, "stalls"
        else:
            self._bumps_here = self._bumps_here + 1 if self._bump_cell == self.cell else 1
            self._bump_cell = self.cell
            n, limit, what = self._bumps_here, STUCK_BUMPS, "bumps"
        if n >= 2 * limit and s.aborting:
            way = None if self._retracing else self.trail.way_home(self.cell)
            if way:
                # The retreat over the cable model keeps running into something here: the way
                # the robot came into this cell is one it has driven (and the cable lies along).
                self._start_retrace(
                    t,
                    f"stuck in cell {self.cell}",
                    f"the retreat is stuck in cell {self.cell} ({n} {what})",
                    len(way),
                )
                return None
            # Cannot get out even to go home: stop here (wheels off) and say so.
            self._log(t, 4, f"stuck in cell {self.cell}: stopping; the robot needs a hand")
            s.aborting = f"stuck in cell {self.cell}"
            return self._finish(t)
        if n >= limit and not s.aborting:
            # Pinned: the estimate and the world disagree here and retrying will not fix it.
            self._abort(t, f"{n} {what} without leaving cell {self.cell}")
        return None

    def _reverse(self, after: str) -> None:
        """Back straight out by BACKOFF_M, then `after` ("next", "sense" or "return")."""
        x, y, th = self.localizer.pose
        self.state.phase = "backoff"
        self._after_backoff = after
        bx, by = x - BACKOFF_M * math.cos(th), y - BACKOFF_M * math.sin(th)
        k = self._touching_wall(None) if self._pinned_in == self.cell else None
        if k is not None:
            # Backing out at a slant into a wall the body touches goes nowhere: pinned, it stalls
            # until the back-off times out, again and again. Once a back-off here has timed out,
            # back out towards the cell's centre line instead, away from the wall, far enough
            # (past the motion's 5 cm creep zone) that the executor turns on the spot first: a
            # turn is free of the wall.
            cx, cy = self._centre(self.cell)
            dx, dy = NEIGHBOURS[k]
            bx, by = x - PINNED_BACKOFF_M * math.cos(th), y - PINNED_BACKOFF_M * math.sin(th)
            if dx and (cx - x) * dx < 0:
                bx = cx
            if dy and (cy - y) * dy < 0:
                by = cy
        self.motion.follow([(bx, by)])

    def _opening_beside(self, nxt: Cell, side: str) -> bool:
        """Whether the cell beside ours on the bumped side, across the move to nxt, is known free:
        an opening there (a door just come through), whose frame's corner the body can catch."""
        dx, dy = nxt[0] - self.cell[0], nxt[1] - self.cell[1]
        sx, sy = (-dy, dx) if side == "front_left" else (dy, -dx)
        return self.planner.grid.state((self.cell[0] + sx, self.cell[1] + sy)) in (FREE, COVERED)

    def _nudge(self, move: tuple[Cell, Cell | None], sign: float) -> None:
        """Shift the line of `move` NUDGE_M to its left (sign +1) or right (-1), up to NUDGE_MAX_M."""
        a, b = move
        if b is None or b == a:
            return
        n = math.hypot(b[0] - a[0], b[1] - a[1])  # a diagonal leg (cut corner) too
        dx, dy = (b[0] - a[0]) / n, (b[1] - a[1]) / n
        ox, oy = self._nudges.get((a, b), (0.0, 0.0))
        off = max(-NUDGE_MAX_M, min(NUDGE_MAX_M, (ox * -dy + oy * dx) + sign * NUDGE_M))
        self._nudges[(a, b)] = (-dy * off, dx * off)

    def _contact_neighbour(self, a: float, nxt: Cell | None) -> Cell | None:
        """The neighbour of our cell that a contact at world angle `a` touched, if one can tell.

        Near an axis it is the neighbour that way. Near a diagonal (a front-left or front-right
        bump when driving along a wall) it is whichever of the two neighbours either side is a
        known obstacle, if only one is and it is not the cell we were driving into: grazing a
        wall the robot already found is by far the likelier touch than news about the next cell.
        """
        q = a / (math.pi / 2)
        if abs(q - round(q)) < 0.4:
            dx, dy = NEIGHBOURS[round(q) % 4]
            return (self.cell[0] + dx, self.cell[1] + dy)
        g = self.planner.grid
        known = []
        for k in (math.floor(q) % 4, math.ceil(q) % 4):
            dx, dy = NEIGHBOURS[k]
            c = (self.cell[0] + dx, self.cell[1] + dy)
            if c != nxt and g.state(c) == OBSTACLE:
                known.append(c)
        return known[0] if len(known) == 1 else None

    def _touching_wall(self, nxt: Cell | None) -> int | None:
        """Direction k of the one known wall the body can be touching now (None if not exactly one).

        A stall reports no bumper side: the walls of our cell whose face the estimate puts within
        three sigmas of the body's edge are the candidates.
        """
        x, y, _ = self.localizer.pose
        P = self.localizer.cov
        cx, cy = self._centre(self.cell)
        g = self.planner.grid
        found = []
        for k, (dx, dy) in enumerate(NEIGHBOURS):
            c = (self.cell[0] + dx, self.cell[1] + dy)
            if c == nxt or g.state(c) != OBSTACLE:
                continue
            gap = (cx + dx * self.D / 2 - x) * dx + (cy + dy * self.D / 2 - y) * dy
            sig = math.sqrt(max(P[0, 0] if dx else P[1, 1], 0.0))
            if gap - self._body_radius < 3 * sig + 0.005:
                found.append(k)
        return found[0] if len(found) == 1 else None

    def _mark_ahead_blocked(self, t: float) -> None:
        if self._path_cells:
            blocked = self._path_cells[0]
            self.planner.on_blocked(self.cell, blocked)
            self._planner_events(t)
            self._path_cells = []
            self.action = None

    def _finish(self, t: float) -> list[bytes]:
        s = self.state
        self._log(
            t, 2, "coverage finished: at S with the cable retracted" if not s.aborting else "retreat finished"
        )
        self._emit_grid(t, force=True)
        s.phase = "done"
        s.reason = "aborted: " + s.aborting if s.aborting else "complete"
        self._emit(t, "/status", self.status(t))
        self.motion.cancel()
        s.wheels = (0, 0)
        self._emit(t, "/cmd/motion", {"right_mm_s": 0, "left_mm_s": 0, "reason": "done"})
        return stop_commands()

    # ------------------------------------------------------------------ tether
    def _on_tether(self, r: TetherReading, t: float) -> list[bytes]:
        s = self.state
        s.last_tether_t = t
        cal = self.calibration
        mpt = cal.reel_metres_per_tick or 1.0 / self.profile.tether.ticks_per_metre
        payout = r.payout_ticks * mpt
        s.payout_m = payout
        s.tether_status = r.status
        bearing = None
        if r.bearing_ticks is not None and self.profile.tether.bearing_ticks_per_rev:
            bearing = wrap_angle(
                2 * math.pi * r.bearing_ticks / self.profile.tether.bearing_ticks_per_rev
                + cal.bearing_offset_rad
            )
        self._last_bearing = bearing
        self._emit(
            t,
            "/tether/reading",
            {"seq": r.seq, "payout_m": payout, "bearing_rad": bearing, "status": r.status},
        )
        if self.state.stalled or not self._reel_worth_fusing(t):
            # (Blind, the estimate stands at the last frame while the robot may be rolling on: a
            # reading from an unknown place is not fused against it; the encoders catch up.)
            return []
        x, y, _ = self.localizer.pose
        self.cable.move_to((x, y))
        # The wrap corners are corners of obstacle CELLS; a real obstacle that does not fill its
        # cells holds the cable up to a cell away from there: the localizer estimates every
        # corner the cable holds together with the pose.
        loc = self.localizer
        pts, var_p = loc.track_corners(self.cable.corners(), self._corner_prior)
        from_s = len(pts) == 1  # the model's cable runs straight from S
        if not self.config.use_bearing:
            bearing = None
        # The reel samples between stream frames; the estimate is at the last frame. Move the
        # measurement back to the estimate's time by the motion since (at 0.25 m/s a 15 ms
        # offset is ~4 mm, and a consistent bias of that size bends the heading estimate).
        dz, db = self._measurement_lead(t, pts[-1])
        zb = None if bearing is None else wrap_angle(bearing - db)
        via = True
        if len(pts) > 1:
            wrapped, straight = loc.wrap_nis(payout - dz, zb, pts, var_p)
            if straight < wrapped:  # the real cable has not reached (or has left) this corner
                via = False
                pts = pts[:-1]
                dz, _ = self._measurement_lead(t, pts[-1])  # (no bearing through a corner: below)
        res = loc.on_payout(payout - dz, pts, t, extra_var=var_p, via_corner=via)
        # The corners as estimated stay behind the faces of their obstacles seen so far.
        loc.keep_corners_within([self._corner_box(q) for q in self.cable.corners()[1:]])
        # And the robot within the cable's length of S, whatever the model makes of the cable.
        sigma_z = math.sqrt(cal.sigma_payout_m**2 + var_p)
        loc.keep_within_reach(self.base, payout - dz + REACH_SIGMAS * sigma_z + REACH_SLACK_M)
        # The bearing only while the cable runs straight from S, the one point known exactly.
        # Through a wrap corner the reference direction is the corner's estimate (off the grid up
        # to a cell from the real one) or a guess that the cable has not wrapped yet; either
        # error, |Δc|/r or the bend's angle, turns the heading a degree a second while the
        # estimate stays self-consistent (measured: 10° in 12 s in lab-map, where the odometry
        # alone holds it to a fraction of a degree). The payout only constrains the range.
        if zb is not None and from_s:
            loc.on_bearing(zb, pts[-1], t)
        # For the planner's next decision (_tell_cable_excess): only a reading the filter took.
        x, y, _ = loc.pose
        self._wraps = (t, self.cable.corners(), len(pts) - 1, payout - dz, (x, y)) if res.accepted else None
        if not res.accepted and res.reason == "gated":
            h = self.localizer.health
            if h.consecutive_rejected_payout in (10, 100, 1000):
                self._log(t, 3, f"payout rejected {h.consecutive_rejected_payout} times in a row: snag?")
        if loc.corner_reseeds != self._corner_reseeds:
            self._corner_reseeds = loc.corner_reseeds
            self._log(t, 2, "the cable's wrap corner is not where the map puts it: re-seeded")
        return self._check_lost(t, res.innovation)

    def _corner_faces(self, q: Point) -> tuple[Cell, list[tuple[int, int, tuple[Cell, int]]]] | None:
        """For model wrap corner q (a grid vertex): the one obstacle cell B beside it, and for each
        axis (axis, side, wall key): q on B's +side (1) or -side (-1) along that axis, and the key
        of B's face on q's side as seen from the cell beside it. None if q is not by exactly one
        obstacle cell (which of them holds the cable is not known)."""
        D, (bx, by) = self.D, self.base
        iw, js = round((q[0] - bx) / D - 0.5), round((q[1] - by) / D - 0.5)  # the cell SW of q
        around = [(iw + a, js + b) for a in (0, 1) for b in (0, 1)]
        blocked = [c for c in around if self.planner.grid.state(c) == OBSTACLE]
        if len(blocked) != 1:
            return None
        B = blocked[0]
        faces = []
        for axis in (0, 1):
            side = 1 if (B[axis] == (iw, js)[axis]) else -1
            step = (side, 0) if axis == 0 else (0, side)
            seer = (B[0] + step[0], B[1] + step[1])
            faces.append((axis, side, (seer, NEIGHBOURS.index((-step[0], -step[1])))))
        return B, faces

    def _corner_box(self, q: Point) -> tuple[float, float, float, float] | None:
        """Where the real corner at model corner q can be: behind each face of its obstacle cell
        on q's sides that the light bumper has placed, since the obstacle is there. Each bound has
        the face's own slack (three sigmas of its sighting, or for a wall taken as on its cell
        edge the tolerance that decided it) and a centimetre. None: no such face seen, or q is not
        by exactly one obstacle cell."""
        found = self._corner_faces(q)
        if found is None:
            return None
        box = [-math.inf, -math.inf, math.inf, math.inf]
        for axis, side, key in found[1]:
            face = self._walls.get(key)
            if face is None:
                continue
            seen = -side * face[0]  # the face's coordinate (face[0] is along the look direction)
            slack = self._edge_tol.get(key, 3.0 * math.sqrt(face[1])) + CORNER_BOX_SLACK_M
            if side > 0:
                box[2 + axis] = seen + slack
            else:
                box[axis] = seen - slack
        return None if all(math.isinf(v) for v in box) else (box[0], box[1], box[2], box[3])

    def _corner_prior(self, q: Point) -> tuple[np.ndarray, np.ndarray]:
        """Where the real obstacle's corner is likely to be, for the model's wrap corner q.

        q is a grid vertex with one obstacle cell B beside it. A face of B that the robot has seen
        off its cell edge (furniture off the grid), or met there with the bumper or an oblique
        light reading, puts the corner's coordinate across that face where it was met; along a
        face on its edge, or not met, the cell corner stands, with CORNER_SIGMA_M.
        """
        mean = np.array([float(q[0]), float(q[1])])
        var = np.full(2, CORNER_SIGMA_M**2)
        found = self._corner_faces(q)
        if found is None:
            return mean, np.diag(var)
        B, faces = found
        for axis, side, key in faces:
            face = self._walls.get(key) or self._contacts.get(key)
            if face is None or face[1] <= 0.0:
                continue
            # The face's coordinate along the look direction, kept within B; one that agrees with
            # the cell edge within its uncertainty says nothing new.
            lo = self._cell_lo(B)[axis]
            seen = min(max(-side * face[0], lo), lo + self.D)
            if abs(seen - q[axis]) <= 2.0 * math.sqrt(face[1]):
                continue
            mean[axis] = seen
            var[axis] = face[1] + CORNER_FACE_SIGMA_M**2
        return mean, np.diag(var)

    def _check_lost(self, t: float, innovation: float) -> list[bytes]:
        """Stop when the reel and the estimate disagree by a cell's width for LOST_S on end.

        Where the map's corners are off the real ones the payout is off by centimetres; by a
        cell, the estimate is somewhere else: every move from here is planned in the wrong
        place (over the real cable, into walls), so the robot stops and asks for a hand.
        """
        s = self.state
        if s.phase in ("done", "stopped") or math.isnan(innovation) or abs(innovation) < self.D:
            self._lost_since = None
            return []
        if self._lost_since is None:
            self._lost_since = t
        if t - self._lost_since < LOST_S:
            return []
        if innovation < 0 and self._drops < MAX_DROPS and self._let_go_of_phantom_wraps(t):
            self._lost_since = None
            return []
        if self._retracing:
            # Already on the way home by the trail; phantom wraps are still let go of on the way
            # (with them the payout stays gated and the estimate drifts by odometry alone).
            self._lost_since = None
            return []
        return self._retrace_home(t, innovation)

    def _let_go_of_phantom_wraps(self, t: float) -> bool:
        """The reel reads well under the cable model: is the model holding wraps the cable is not?

        Off the grid, an obstacle that reaches into a cell without filling it gets the cell marked
        blocked (by a bump or the light bumper), and the model wraps the cell's corner where the
        real cable slides past inside the cell. The reel measures the real length to a few mm:
        the hypotheses are the model with its last k wrap corners let go of (k = 1, 2, ...); the
        one with the fewest let go whose length agrees with the payout (DROP_AGREE_M D), every one
        with fewer being at least DROP_EXCLUDE_M D longer, is adopted, by the cable estimate (and
        so the EKF's corner states) and by the planner's model. Only a cable that would hold its
        corners counts (without the later ones, an earlier corner may be a hairpin the real cable
        slides off): it alone is a length the real cable can have. The planner's model lets go only
        of wraps without which it is still no shorter than the reel says the real cable is: its
        length is what keeps moves inside L.
        """
        s = self.state
        if self.localizer.sigma_xy > DROP_MAX_SIGMA * self.D:
            return False  # the pose itself is in doubt: the length says nothing about the wraps
        x, y, _ = self.localizer.pose
        payout = s.payout_m
        lengths = self.cable.lengths_dropping((x, y))

        def held(j: int) -> bool:  # a replay of the cable: asked only where the length decides
            return self.cable.holds_dropping(j, (x, y))

        k = next(
            (
                k
                for k in range(1, len(lengths))
                if abs(lengths[k] - payout) <= DROP_AGREE_M * self.D
                and held(k)
                and all(lengths[j] - payout >= DROP_EXCLUDE_M * self.D or not held(j) for j in range(k))
            ),
            None,
        )
        if k is None:
            return False
        corners = self.cable.corners()
        dropped = corners[len(corners) - k :]
        if not self.cable.drop_last(k, (x, y)):
            return False
        self._drops += 1
        planner_k = self._planner_let_go(payout)
        pretty = ", ".join(f"({a:.2f}, {b:.2f})" for a, b in dropped)
        self._log(
            t,
            3,
            f"the reel's payout ({payout:.2f} m) is {lengths[0] - payout:.2f} m under the cable model"
            f" for {LOST_S:.0f} s: the cable does not hold the wrap corner(s) {pretty} (cells marked"
            f" blocked where the obstacle does not fill them); let go of them: model {lengths[k]:.2f} m,"
            f" the planner's model let go of {planner_k}",
        )
        self._emit(
            t,
            "/planner/event",
            {
                "kind": "cable_let_go",
                "corners": [[round(a, 4), round(b, 4)] for a, b in dropped],
                "payout_m": round(payout, 4),
                "model_m": round(lengths[0], 4),
                "adopted_m": round(lengths[k], 4),
                "planner_dropped": planner_k,
            },
        )
        return True

    def _check_planner_cable(self, t: float) -> None:
        """Before a decision: the planner's cable model must not be shorter than the real cable
        (the reel's payout), else its moves can pay out past L. Where it is shorter by more than
        PLANNER_SHORT D (beyond the way from the robot to the model's end, the cell's centre), it
        takes the localizer's cable, which the reel agrees with, round the obstacles."""
        adopt = getattr(self.planner, "adopt_cable", None)
        ends = getattr(self.planner, "cable_points", lambda: [])()
        last = self.state.last_tether_t
        if adopt is None or not ends or last is None or t - last > REEL_FRESH_S:
            return  # (a payout from before the reel went quiet says nothing about the cable now)
        x, y, _ = self.localizer.pose
        model = self.planner.cable_length() + math.dist((x, y), ends[-1])
        short = self.state.payout_m - model
        if short <= PLANNER_SHORT * self.D:
            return
        if adopt(self.cable.points()):
            self._log(
                t,
                3,
                f"the planner's cable model is {short:.2f} m shorter than the reel's payout"
                f" ({self.state.payout_m:.2f} m): it takes the estimate's way round the obstacles"
                f" ({self.planner.cable_length():.2f} m)",
            )
            self._emit(
                t,
                "/planner/event",
                {
                    "kind": "cable_adopted",
                    "payout_m": round(self.state.payout_m, 4),
                    "short_m": round(short, 4),
                    "model_m": round(self.planner.cable_length(), 4),
                },
            )

    def _planner_let_go(self, payout: float) -> int:
        """Let the planner's cable model go of its last wraps while it stays no shorter than the real
        cable can be (the payout, plus the way from the robot to the model's robot end, the cell's
        centre). Returns how many it let go of."""
        let_go = getattr(self.planner, "let_go_of_wraps", None)
        robot_end = getattr(self.planner, "cable_points", lambda: [])()
        if let_go is None or not robot_end:
            return 0
        x, y, _ = self.localizer.pose
        return let_go(payout + math.dist((x, y), robot_end[-1]))

    def _start_retrace(self, t: float, why: str, message: str, cells: int, **extra: Any) -> None:
        s = self.state
        self._lost_since = None
        self._retracing = True
        self._bumps_here = 0  # the retrace gets its own 2 * STUCK_BUMPS before "stuck"
        self._stalls_here = 0
        self._log(
            t, 4, f"{message}; abandoning coverage and retracing the robot's own path home ({cells} cells)"
        )
        self._emit(
            t,
            "/planner/event",
            {"kind": "retrace", "why": why, "payout_m": round(s.payout_m, 4), "cells": cells, **extra},
        )
        s.aborting = "retracing the way out: " + why

    def _retrace_home(self, t: float, innovation: float) -> list[bytes]:
        """The reel and the model disagree for good: abandon coverage, home the way the robot came.

        Whichever is wrong, the cable model (a wrap it does not have, a snag on something the map
        does not know) or the pose, no plan over the model can be trusted: a retreat along the
        model's cable may wind the real one. The robot's own trail, driven backwards, unwinds the
        cable whatever it is caught on. If the pose is what is wrong, the trail bumps; the stuck
        rule (2 * STUCK_BUMPS in one cell while aborting) then stops the robot for a hand.
        """
        s = self.state
        way = self.trail.way_home(self.cell)
        if way is None:
            self._log(
                t,
                4,
                f"lost: the reel's payout and the estimate disagree by {abs(innovation):.2f} m for"
                f" {LOST_S:.0f} s and {self.cell} is not on the robot's trail; stopping, the robot"
                " needs a hand",
            )
            s.aborting = "lost"
            return self._finish(t)
        kind = "longer" if innovation > 0 else "shorter"
        self._start_retrace(
            t,
            f"payout {kind} than the model",
            f"lost: the reel's payout ({s.payout_m:.2f} m) is {abs(innovation):.2f} m {kind} than the"
            f" cable model for {LOST_S:.0f} s: the cable is not where the model puts it",
            len(way),
            innovation_m=round(float(innovation), 4),
        )
        if s.phase in ("moving", "sensing"):
            self._back_to_cell_then_retrace()
        return self._wheels(t, (0, 0), "retrace")

    def _back_to_cell_then_retrace(self) -> None:
        self._after_backoff = "next"
        self._path_cells = []
        self._back_to_cell()

    def _reel_worth_fusing(self, t: float) -> bool:
        """Fuse a reel reading only after the robot moved (or now and then while it stands).

        The reel's ticks are quantised: a parked robot reads the same few ticks fifty times a
        second, and fusing each as if its error were independent drags the estimate onto the
        quantisation error and, through the cross-covariances, bends the heading.
        """
        od = self.localizer.odometry_only_pose
        last = self._fused_at
        if last is not None:
            lt, lx, ly, lth = last
            if (
                math.hypot(od[0] - lx, od[1] - ly) < FUSE_MOVE_M
                and abs(wrap_angle(od[2] - lth)) < FUSE_TURN_RAD
                and t - lt < FUSE_IDLE_S
            ):
                return False
        self._fused_at = (t, od[0], od[1], od[2])
        return True

    def _wall_fix(self, t: float, k: int, distance: float, sigma: float, source: str) -> None:
        """A wall seen or touched in neighbour direction k of our cell, `distance` from the centre.

        The first sighting decides where this wall is. In cell worlds walls lie on cell edges: a
        sighting that agrees with the edge (within its uncertainty) makes the edge the wall's
        place, a known line that fixes the position across it absolutely. Furniture off the grid
        is remembered where it was seen, with the uncertainty of that sighting, and later
        readings fix the position relative to it: that keeps the body clear of what it has met.
        """
        x, y, _ = self.localizer.pose
        if self.tracker.certain_cell(x, y, self.localizer.cov) != self.cell:
            return
        dx, dy = NEIGHBOURS[k]
        n_p, seen, var_seen = self._face_seen(k, distance, sigma)
        wall = (self.cell, k)
        place = self._walls.get(wall)
        if place is None:
            cx, cy = self._centre(self.cell)
            edge = dx * (cx + dx * self.D / 2) if dx else dy * (cy + dy * self.D / 2)
            tol = min(WALL_FIX_MAX_M, max(3.0 * math.sqrt(var_seen), WALL_EDGE_TOL_M))
            if abs(seen - edge) <= tol:
                place = (edge, 0.0)
                self._edge_tol[wall] = tol
            else:
                self._walls[wall] = (seen, var_seen)
                self._emit_wall(t, source, k, False, edge - seen, None)
                return
            self._walls[wall] = place
        face, var_face = place
        offset = face - distance
        if abs(offset - n_p) > WALL_FIX_MAX_M:  # however wide the covariance: not this wall
            self._emit_wall(t, source, k, False, offset - n_p, None)
            return
        normal, s_fix = (float(dx), float(dy)), math.sqrt(sigma * sigma + var_face)
        res = self.localizer.on_wall(normal, offset, s_fix, t)
        if res.reason == "gated":
            # One fix against the estimate may be a misread; two in a row on the same wall that
            # agree are the estimate being off by more than its covariance admits (off the grid
            # the cable model can pull it there). Widen the position across the wall by what
            # they say and fuse: otherwise the robot keeps driving into a wall it cannot see.
            last = self._wall_gated.get(wall)
            self._wall_gated[wall] = res.innovation
            if last is not None and abs(last - res.innovation) <= WALL_AGREE_M:
                self.localizer.widen_position(normal, res.innovation * res.innovation)
                self._log(t, 3, f"two wall fixes agree the estimate is {res.innovation:+.3f} m off: widened")
                del self._wall_gated[wall]
                res = self.localizer.on_wall(normal, offset, s_fix, t)
        elif res.accepted:
            self._wall_gated.pop(wall, None)
        self._emit_wall(t, source, k, res.accepted, res.innovation, res.nis)

    def _note_contact(self, k: int, along: float, sigma: float) -> None:
        """The obstacle in neighbour direction k met `along` the normal from the centre (a bump's
        contact, a light bumper's oblique hit): kept for wrap-corner priors only, since the point
        is on the obstacle but not necessarily on a face square to the cell edge."""
        key = (self.cell, k)
        if key in self._walls or key in self._contacts:
            return
        # (No certain-cell test as for wall fixes: a bump happens at the cell's edge, where the
        # tracker is rarely sure, and the point only shapes a prior the cable then corrects.)
        _, seen, var = self._face_seen(k, along, sigma)
        self._contacts[key] = (seen, var)

    def _face_seen(self, k: int, distance: float, sigma: float) -> tuple[float, float, float]:
        """For a reading `distance` from the centre in neighbour direction k: the centre's
        coordinate along that normal, where the reading puts the face, and that place's variance."""
        x, y, _ = self.localizer.pose
        P = self.localizer.cov
        dx, dy = NEIGHBOURS[k]
        n_p = dx * x + dy * y
        return n_p, n_p + distance, (P[0, 0] if dx else P[1, 1]) + sigma * sigma

    def _emit_wall(
        self, t: float, source: str, k: int, accepted: bool, innovation: float, nis: float | None
    ) -> None:
        self._emit(
            t,
            "/ekf/wall",
            {"source": source, "dir": k, "accepted": accepted, "innovation": innovation, "nis": nis},
        )

    def _measurement_lead(self, t: float, corner: Point) -> tuple[float, float]:
        """How much payout and bearing change between the last frame and t, by the odometry's motion."""
        if self._frame_t is None or t <= self._frame_t:
            return 0.0, 0.0
        dt = min(t - self._frame_t, 0.05)
        x, y, th = self.localizer.pose
        vx, vy, w = self._vel
        x2, y2, th2 = x + vx * dt, y + vy * dt, th + w * dt
        r1 = math.hypot(x - corner[0], y - corner[1])
        r2 = math.hypot(x2 - corner[0], y2 - corner[1])
        b1 = math.atan2(corner[1] - y, corner[0] - x) - th
        b2 = math.atan2(corner[1] - y2, corner[0] - x2) - th2
        return r2 - r1, wrap_angle(b2 - b1)

    # ------------------------------------------------------------------ output helpers
    def _wheels(self, t: float, wheels: tuple[int, int], reason: str) -> list[bytes]:
        s = self.state
        s.wheels = wheels
        if wheels == self._last_cmd_wheels and s.frames % 10:
            return []  # unchanged: re-sent every 10th frame only, so a lost byte heals
        changed = wheels != self._last_cmd_wheels
        self._last_cmd_wheels = wheels
        if changed:
            self._emit(t, "/cmd/motion", {"right_mm_s": wheels[0], "left_mm_s": wheels[1], "reason": reason})
        return [cmd.drive_direct(wheels[0], wheels[1])]

    def _centre(self, c: Cell) -> Point:
        return (self.base[0] + c[0] * self.D, self.base[1] + c[1] * self.D)

    def _home(self, c: Cell) -> Point:
        """Where the robot stands in cell c: its centre, or for a reach-in cell (the planner's
        stop short of a centre out of reach under the margin) that stop."""
        return self._stops.get(c) or self._centre(c)

    def _cell_lo(self, c: Cell) -> Point:
        cx, cy = self._centre(c)
        return (cx - self.D / 2, cy - self.D / 2)

    def _emit(self, t: float, topic: str, payload: dict[str, Any]) -> None:
        self._records.append((topic, t, {"t": t, **payload}))

    def _planner_events(self, t: float) -> None:
        """Record what the planner decided since the last call (every planner call is followed by one)."""
        for e in self.planner.pop_events():
            d = e.to_dict() if hasattr(e, "to_dict") else dict(e)
            self._emit(t, "/planner/event", d)

    def _log(self, t: float, level: int, message: str) -> None:
        self._records.append(("/log", t, foxglove.log(t, level, message, "tc_robot.controller")))

    def _emit_pose(self, t: float) -> None:
        x, y, th = self.localizer.pose
        self._records.append(("/ekf/pose", t, foxglove.pose_in_frame(t, x, y, th)))
        if t - self._last_pose_t >= POSE_PERIOD_S:
            self._last_pose_t = t
            h = self.localizer.health
            ox, oy, oth = self.localizer.odometry_only_pose
            self._records.append(("/odom", t, foxglove.pose_in_frame(t, ox, oy, oth)))
            self._emit(
                t,
                "/ekf/state",
                {
                    "x": x,
                    "y": y,
                    "theta": th,
                    "cov": self.localizer.cov.tolist(),
                    "sigma_xy": self.localizer.sigma_xy,
                    "nis": None if math.isnan(h.nis_last) else h.nis_last,
                    "accepted_payout": h.accepted_payout,
                    "rejected_total": h.rejected_payout + h.rejected_bearing,
                    "corner_reseeds": h.corner_reseeds,
                },
            )
            self._emit_grid(t)

    def _emit_grid(self, t: float, force: bool = False) -> None:
        if not force and t - self._last_grid_t < GRID_PERIOD_S:
            return
        self._last_grid_t = t
        states, origin = self.planner.grid.to_array()
        self._records.append(("/grid", t, foxglove.grid(t, states, origin, self.D)))
        pts = [list(p) for p in self.cable.points()]
        self._emit(t, "/cable", {"points": pts, "length_m": self.cable.length()})


def _hazard(f: SensorFrame) -> str:
    if f.wheel_drop_left or f.wheel_drop_right or f.caster_drop:
        return "wheel drop"
    if f.cliff_left or f.cliff_front_left or f.cliff_front_right or f.cliff_right:
        return "cliff"
    return ""


def stop_commands() -> list[bytes]:
    """Wheels off, stream paused, OI to Passive (Start): what every ending path sends."""
    return [cmd.drive_direct(0, 0), cmd.pause_resume(False), cmd.start()]


def _polyline(pts: list[Point]) -> float:
    return sum(math.dist(pts[i], pts[i + 1]) for i in range(len(pts) - 1))
