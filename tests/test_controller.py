"""The daemon's pure core: what it sends the robot for what it receives, byte for byte."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tc_robot.config import RunConfig
from tc_robot.core.calibration import load_calibration
from tc_robot.core.controller import (
    CORNER_BOX_SLACK_M,
    CORNER_SIGMA_M,
    DROP_EXCLUDE_M,
    LOST_S,
    MAX_DOCKS,
    PAYOUT_HOLD_S,
    STUCK_STALLS,
    Controller,
    stop_commands,
)
from tc_robot.core.grid import COVERED, FREE, OBSTACLE
from tc_robot.core.oi import commands as cmd
from tc_robot.core.oi import packets as P
from tc_robot.core.oi.frames import SensorFrame
from tc_robot.core.oi.stream import encode_stream_frame
from tc_robot.core.planner.base import Action
from tc_robot.core.profiles import load_profile
from tc_robot.core.tether_proto import TetherReading, encode_tether_line

PROFILE = load_profile("create2")
CAL = load_calibration("default", PROFILE)
MODE_SAFE, MODE_PASSIVE = 2, 1


def make_controller(**cfg) -> Controller:
    return Controller(PROFILE, CAL, dataclasses.replace(RunConfig(), **cfg))


def started(frames: int) -> tuple[Controller, float]:
    """A controller started at t = 0 and fed `frames` plain stream frames; and the time now."""
    ctl = make_controller()
    ctl.start(0.0)
    t = 0.0
    for _ in range(frames):
        t += 0.015
        ctl.on_oi_rx(frame(), t)
    return ctl, t


def covered_but(ctl: Controller, cols: range, rows: range, blocked) -> None:
    """The planner started and its grid known: every cell of cols x rows covered but those for
    which blocked(cell) is true, which are obstacles."""
    ctl.planner.start()
    for i in cols:
        for j in rows:
            ctl.planner.grid.set_state((i, j), OBSTACLE if blocked((i, j)) else COVERED)


def frame(mode: int = MODE_SAFE, bumps: int = 0, cliff: int = 0, left: int = 0, right: int = 0) -> bytes:
    values = {i: 0 for i in P.expand(PROFILE.stream_packets)}
    values.update({7: bumps, 9: cliff, 35: mode, 43: left, 44: right, 25: 2000, 26: 2600})
    return encode_stream_frame(PROFILE.stream_packets, values)


def reel(seq: int, metres: float, bearing_rad: float = 0.0) -> bytes:
    ticks = round(metres * PROFILE.tether.ticks_per_metre)
    per_rev = PROFILE.tether.bearing_ticks_per_rev
    b = round(bearing_rad % (2 * math.pi) / (2 * math.pi) * per_rev) % per_rev
    return encode_tether_line(TetherReading(seq, ticks, b, "OK"), per_rev)


def test_start_enters_safe_not_full_and_starts_the_stream():
    ctl = make_controller()
    out = ctl.start(0.0)
    assert out == [cmd.start(), cmd.safe(), cmd.stream(list(PROFILE.stream_packets))]
    assert cmd.full() not in out  # Full would switch off the firmware's cliff and wheel-drop stops


def test_stop_sequence_is_wheels_off_stream_paused_passive():
    assert stop_commands() == [bytes([145, 0, 0, 0, 0]), bytes([150, 0]), bytes([128])]
    ctl = make_controller()
    ctl.start(0.0)
    assert ctl.stop(1.0, "test") == stop_commands()
    assert ctl.done


def test_no_frame_for_100_ms_stops_the_wheels_and_re_requests_the_stream():
    ctl = make_controller()
    ctl.start(0.0)
    t = 0.0
    for _ in range(10):
        t += 0.015
        ctl.on_oi_rx(frame(), t)
        ctl.on_tether_rx(reel(0, 0.0), t)
    assert ctl.state.phase in ("sensing", "moving")
    last = t
    assert ctl.on_timer(last + 0.05) == []  # 50 ms of silence is not a stall yet
    out = ctl.on_timer(last + 0.12)
    assert out[0] == cmd.drive_direct(0, 0)
    assert cmd.stream(list(PROFILE.stream_packets)) in out
    assert ctl.state.stalled


def test_a_cliff_stops_the_wheels_and_safe_is_not_forced_back_until_it_clears():
    ctl, t = started(5)
    # The firmware drops to Passive on a cliff; the daemon must stop and wait.
    sent: list[bytes] = []
    for _ in range(20):
        t += 0.015
        sent += ctl.on_oi_rx(frame(mode=MODE_PASSIVE, cliff=1), t)
    assert cmd.drive_direct(0, 0) in sent
    assert cmd.safe() not in sent
    assert ctl.state.phase == "hold" and ctl.state.hold_reason == "cliff"
    # Cliff gone, still Passive: Safe only after hazard_clear_s of clear frames.
    clear_from = t
    sent = []
    while t < clear_from + ctl.config.safety.hazard_clear_s - 0.1:
        t += 0.015
        sent += ctl.on_oi_rx(frame(mode=MODE_PASSIVE), t)
    assert cmd.safe() not in sent
    for _ in range(20):
        t += 0.015
        sent += ctl.on_oi_rx(frame(mode=MODE_PASSIVE), t)
    assert cmd.safe() in sent


def test_same_inputs_give_the_same_commands():
    def run() -> list[bytes]:
        ctl = make_controller()
        out = ctl.start(0.0)
        t = 0.0
        for k in range(200):
            t += 0.015
            out += ctl.on_oi_rx(frame(left=k, right=k), t)
            if k % 4 == 0:
                out += ctl.on_tether_rx(reel(k, 0.001 * k), t + 0.001)
            out += ctl.on_timer(t + 0.002)
        return out

    assert run() == run()


def test_the_shipped_config_example_loads():
    from pathlib import Path

    from tc_robot.config import load_config

    cfg = load_config(Path(__file__).parent.parent / "systemd" / "tc-robot.toml")
    assert cfg.port == "/dev/irobot" and cfg.safety.frame_timeout_s == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("cable_lenght_m = 5.0\n", "cable_lenght_m"),
        ("cable_length_m = 'five'\n", "cable_length_m"),
        ("cruise_mm_s = 900\n", "cruise_mm_s"),
        ("[safety]\nframe_timeout_s = -1\n", "safety.frame_timeout_s"),
        ("use_bearing = 1\n", "use_bearing"),
        ("base = [1.0]\n", "base"),
        ("planner = 'spiral'\n", "planner"),
    ],
)
def test_a_bad_config_is_refused_naming_file_and_field(tmp_path, text, field):
    from tc_robot.config import load_config
    from tc_robot.errors import ConfigError

    f = tmp_path / "config.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_config(f)
    assert str(f) in str(e.value) and field in str(e.value)


def test_full_stack_covers_a_room_without_crossing_and_comes_home():
    from tc_robot.shell.simloop import run_fullstack
    from tc_robot.world import load_world

    res = run_fullstack(load_world("small-room"), noise="realistic", seed=1, max_sim_s=1500)
    r = res.report
    assert r["coverage"] >= 0.99, r
    assert r["cable_crossings"] == 0 and r["over_tension_events"] == 0
    assert r["returned_to_base"] and r["wheels_stopped"] and r["oi_mode"] == "passive"
    assert res.status["state"] == "done"


def test_the_reel_lets_the_robot_behind_lab_maps_partition_where_the_model_says_the_cable_is_too_short(
    tmp_path,
):
    # The model's cable round the partition's cells reads 5.9 m where the reel reads 4.8 m, and the
    # cells behind it were out of reach by the model (92.9 % covered). With the reel's excess
    # (TCPlanner.set_cable_excess) they are covered, the payout staying under L.
    from tc_robot.shell.logread import read_log
    from tc_robot.shell.recorder import FlightRecorder
    from tc_robot.shell.simloop import run_fullstack
    from tc_robot.world import load_world

    world = load_world("lab-map")
    rec = FlightRecorder(tmp_path, recover_unfinished=False)
    try:
        r = run_fullstack(world, noise="realistic", seed=9, recorder=rec).report
    finally:
        rec.close()
    assert r["coverage"] >= 0.97, r
    assert r["cable_crossings"] == 0 and r["over_tension_events"] == 0
    moves = [m.payload for m in read_log(rec.path, ["/planner/event"]) if m.payload.get("kind") == "travel"]
    assert any(m["cable_m"] > world.cable_length for m in moves)  # beyond L by the model
    # The real cable stayed under the planner's limit (L less the 2 cm margin) by the planner's
    # own count, not by the daemon's hold near L, which never had to stop the robot.
    real = max(m.payload["length_m"] for m in read_log(rec.path, ["/truth/cable"]))
    assert real <= world.cable_length - 0.02
    logs = [m.payload["message"] for m in read_log(rec.path, ["/log"])]
    assert not any("near L" in msg for msg in logs)


def test_motion_executor_holds_the_line_between_cell_centres():
    from tc_robot.core.motion import MotionExecutor

    m = MotionExecutor(wheel_base_m=0.235)
    # Start 3 cm left of the line (0,0) -> (1,0), heading along it: it must come back onto it.
    x, y, th = 0.0, 0.03, 0.0
    m.follow([(1.0, 0.0)], start=(0.0, 0.0))
    dt, worst_late = 0.015, 0.0
    for _ in range(2000):
        (r, l_), done = m.step(x, y, th)
        v = (r + l_) / 2000.0
        w = (r - l_) / 1000.0 / 0.235
        th += w * dt
        x += v * math.cos(th) * dt
        y += v * math.sin(th) * dt
        if x > 0.5:
            worst_late = max(worst_late, abs(y))
        if done:
            break
    assert done
    assert math.hypot(x - 1.0, y) <= 0.03
    assert worst_late < 0.005  # back on the line well before the end


def test_a_diagonal_bump_beside_a_known_wall_is_the_wall_not_the_cell_ahead():
    # Driving east along a wall to the south: a front-right bump (contact at -50 degrees) lies
    # between the next cell and the wall. The wall is known, the next cell is not an obstacle.
    ctl = make_controller()
    ctl.cell = (3, 0)
    ctl.planner.grid.set_state((3, -1), OBSTACLE)
    assert ctl._contact_neighbour(math.radians(-50), (4, 0)) == (3, -1)
    # Both neighbours known walls: it cannot tell which one it touched.
    ctl.planner.grid.set_state((4, 0), OBSTACLE)
    assert ctl._contact_neighbour(math.radians(-50), (4, 1)) is None
    # Near an axis the neighbour that way, known or not.
    assert ctl._contact_neighbour(math.radians(10), (4, 0)) == (4, 0)


def test_a_stall_is_put_on_the_one_known_wall_the_body_can_be_touching():
    ctl = make_controller()
    ctl.cell = (0, 0)
    g = ctl.planner.grid
    for c in ((0, -1), (-1, 0)):
        g.set_state(c, OBSTACLE)
    x0, y0 = ctl.base
    r = ctl._body_radius
    # Pressed against the south wall, well clear of the west one.
    ctl.localizer.reset((x0 + 0.01, y0 - (ctl.D / 2 - r), 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    assert ctl._touching_wall((1, 0)) == 3
    # In the middle of the cell nothing known explains a stall.
    ctl.localizer.reset((x0, y0, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    assert ctl._touching_wall((1, 0)) is None


def test_a_back_off_pinned_against_a_wall_turns_away_from_it_instead_of_reversing_into_it():
    # Facing south 2° towards the west wall the body touches: straight back goes 2° into the
    # wall and the body cannot move. Once that has timed out, the back-off makes for the cell's
    # centre line, far enough that the executor turns on the spot first.
    ctl = make_controller()
    ctl.cell = (0, 0)
    ctl.planner.grid.set_state((-1, 0), OBSTACLE)
    x0, y0 = ctl.base
    r = ctl._body_radius
    th = math.radians(-88.0)
    pinned = (x0 - (ctl.D / 2 - r), y0, th)
    ctl.localizer.reset(pinned, np.diag([1e-6, 1e-6, 1e-6]))
    ctl._reverse("next")  # the first time straight back, as anywhere
    ((bx, _),) = ctl.motion.remaining
    assert bx < pinned[0]
    ctl._pinned_in = ctl.cell  # ... which timed out
    ctl._reverse("next")
    ((bx, by),) = ctl.motion.remaining
    assert bx == pytest.approx(x0)  # not further into the wall
    assert by > y0 + 0.05  # backed out along it
    wheels, _ = ctl.motion.step(*pinned)
    assert wheels[0] == -wheels[1] != 0  # a turn on the spot first
    # Clear of the wall, a back-off is straight back.
    ctl.localizer.reset((x0, y0, th), np.diag([1e-6, 1e-6, 1e-6]))
    ctl._reverse("next")
    ((bx, by),) = ctl.motion.remaining
    assert bx == pytest.approx(x0 - 0.04 * math.cos(th))
    assert by == pytest.approx(y0 - 0.04 * math.sin(th))


def _wall_ctl(pose_dy: float) -> Controller:
    ctl = make_controller()
    ctl.cell = (0, 0)
    ctl.planner.grid.set_state((0, -1), OBSTACLE)
    x0, y0 = ctl.base
    ctl.localizer.reset((x0, y0 + pose_dy, 0.0), np.diag([1e-4, 1e-4, 1e-4]))
    return ctl


def test_a_wall_on_its_cell_edge_fixes_the_position_absolutely():
    ctl = _wall_ctl(0.0)
    half = ctl.D / 2
    ctl._wall_fix(0.0, 3, half, 0.01, "light")  # seen on the edge: the wall is the edge
    ctl.localizer.reset((ctl.base[0], ctl.base[1] + 0.02, 0.0), np.diag([1e-4, 1e-4, 1e-4]))
    ctl._wall_fix(0.1, 3, half, 0.01, "light")  # the estimate drifted 2 cm: pulled back
    assert abs(ctl.localizer.pose[1] - ctl.base[1]) < 0.012


def test_a_wall_off_its_cell_edge_is_remembered_where_seen_and_fixes_relative_to_that():
    ctl = _wall_ctl(0.0)
    seen = ctl.D / 2 + 0.05  # furniture 5 cm inside the neighbour cell
    ctl._wall_fix(0.0, 3, seen, 0.01, "light")
    assert ctl.localizer.pose[1] == pytest.approx(ctl.base[1])  # first sighting: no fix
    # The estimate drifts 2 cm while the robot stands: the same reading pulls it back, not
    # onto the cell edge 5 cm away.
    ctl.localizer.reset((ctl.base[0], ctl.base[1] + 0.02, 0.0), np.diag([1e-4, 1e-4, 1e-4]))
    ctl._wall_fix(0.1, 3, seen, 0.01, "light")
    # (By the EKF's weights: the remembered place carries the first sighting's uncertainty.)
    assert 0.0 < ctl.localizer.pose[1] - ctl.base[1] < 0.018


def test_two_agreeing_wall_fixes_against_an_overconfident_estimate_move_it():
    # The estimate is 6 cm off the wall's true distance with a 5 mm sigma: one fix is gated (it
    # may be a misread), the second that agrees with it widens the position and is fused.
    ctl = _wall_ctl(0.0)
    half = ctl.D / 2
    ctl._wall_fix(0.0, 3, half, 0.01, "light")  # the wall is the cell edge
    off = (ctl.base[0], ctl.base[1] + 0.06, 0.0)
    ctl.localizer.reset(off, np.diag([2.5e-5, 2.5e-5, 1e-4]))
    ctl._wall_fix(0.1, 3, half, 0.01, "bump")
    assert ctl.localizer.pose[1] == pytest.approx(off[1])  # gated, untouched
    ctl._wall_fix(0.2, 3, half + 0.005, 0.01, "bump")
    assert abs(ctl.localizer.pose[1] - ctl.base[1]) < 0.015
    # A second fix that disagrees with the first is not taken as evidence.
    ctl = _wall_ctl(0.0)
    ctl._wall_fix(0.0, 3, half, 0.01, "light")
    ctl.localizer.reset(off, np.diag([2.5e-5, 2.5e-5, 1e-4]))
    ctl._wall_fix(0.1, 3, half - 0.015, 0.01, "bump")  # 7.5 cm against the estimate
    ctl._wall_fix(0.2, 3, half + 0.02, 0.01, "bump")  # 4 cm against it: both gated, 3.5 cm apart
    assert ctl.localizer.pose[1] == pytest.approx(off[1])


def test_a_wrap_corner_prior_moves_to_the_faces_seen_off_the_cell_edges():
    # Furniture in cell (1, 1), its west face seen 8 cm inside the cell from (0, 1): the model
    # wraps the cell's corner (D/2, D/2) from S, and the corner's prior moves across that face,
    # not along the unseen south face.
    ctl = make_controller()
    D, (bx, by) = ctl.D, ctl.base
    ctl.planner.grid.set_state((1, 1), OBSTACLE)
    q = (bx + D / 2, by + D / 2)
    mean, cov = ctl._corner_prior(q)
    assert mean == pytest.approx(q) and cov == pytest.approx(np.eye(2) * CORNER_SIGMA_M**2)
    ctl.cell = (0, 1)
    ctl.localizer.reset((bx, by + D, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    ctl._wall_fix(0.0, 0, D / 2 + 0.08, 0.01, "light")  # looking east at (1, 1)
    mean, cov = ctl._corner_prior(q)
    assert mean == pytest.approx((q[0] + 0.08, q[1]), abs=1e-6)
    assert cov[0, 0] < 0.05**2 and cov[1, 1] == pytest.approx(CORNER_SIGMA_M**2)
    # Two obstacle cells diagonal at the corner: which one the cable bends over is not known.
    ctl.planner.grid.set_state((0, 0), OBSTACLE)
    assert ctl._corner_prior(q)[0] == pytest.approx(q)


def test_a_wrap_corner_is_held_behind_the_faces_of_its_obstacle_that_were_seen():
    # The cable wraps the north-west corner q of obstacle cell (0, -1), south of S: the obstacle
    # is behind its faces, so once the light bumper has placed them the real corner cannot be
    # in S's cell (north of the north face) or west of the west face.
    ctl = make_controller()
    D, (bx, by) = ctl.D, ctl.base
    ctl.planner.grid.set_state((0, -1), OBSTACLE)
    q = (bx - D / 2, by - D / 2)
    assert ctl._corner_box(q) is None  # no face seen: no bound
    # From S, looking south: the north face on the cell edge, within its first sighting's tolerance.
    ctl.cell = (0, 0)
    ctl.localizer.reset((bx, by, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    ctl._wall_fix(0.0, 3, D / 2, 0.01, "light")
    tol = ctl._edge_tol[((0, 0), 3)]
    assert 0.0 < tol <= 0.08
    box = ctl._corner_box(q)
    assert box[:3] == (-math.inf, -math.inf, math.inf)
    assert box[3] == pytest.approx(q[1] + tol + CORNER_BOX_SLACK_M)
    # From (-1, -1), looking east: the west face seen 8 cm inside the cell (furniture off the
    # grid) bounds the corner from the west at that sighting, less three of its sigmas.
    ctl.cell = (-1, -1)
    ctl.localizer.reset((bx - D, by - D, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    ctl._wall_fix(0.1, 0, D / 2 + 0.08, 0.01, "light")
    seen, var = ctl._walls[((-1, -1), 0)]
    box = ctl._corner_box(q)
    assert box[0] == pytest.approx(q[0] + 0.08 - 3 * math.sqrt(var) - CORNER_BOX_SLACK_M, abs=1e-6)
    assert box[3] == pytest.approx(q[1] + tol + CORNER_BOX_SLACK_M)
    # Two obstacle cells at the vertex: which one holds the cable is not known.
    ctl.planner.grid.set_state((-1, 0), OBSTACLE)
    assert ctl._corner_box(q) is None


def test_a_bump_contact_off_the_cell_edge_moves_the_corner_prior_but_never_fixes_the_pose():
    # Driving north into (1, 1) from (1, 0), the front bumper meets furniture 10 cm inside the
    # cell: the contact places the obstacle's south face for the corner (D/2, D/2) of (1, 1),
    # and is not a wall to fix the pose against (the face may be slanted).
    ctl = make_controller()
    D, (bx, by) = ctl.D, ctl.base
    ctl.planner.grid.set_state((1, 1), OBSTACLE)
    ctl.cell = (1, 0)
    r = ctl._body_radius
    ctl.localizer.reset((bx + D, by + D / 2 + 0.10 - r, math.pi / 2), np.diag([1e-6, 1e-6, 1e-6]))
    ctl._note_contact(1, r, 0.01)
    assert ctl._walls == {}
    mean, cov = ctl._corner_prior((bx + D / 2, by + D / 2))
    assert mean == pytest.approx((bx + D / 2, by + D / 2 + 0.10), abs=1e-6)
    # A contact on the cell edge (within its uncertainty) leaves the cell corner as it is.
    ctl._contacts.clear()
    ctl.localizer.reset((bx + D, by + D / 2 + 0.005 - r, math.pi / 2), np.diag([1e-6, 1e-6, 1e-6]))
    ctl._note_contact(1, r, 0.01)
    assert ctl._corner_prior((bx + D / 2, by + D / 2))[0] == pytest.approx((bx + D / 2, by + D / 2))


def _bumps_blocking(ctl: Controller, target: tuple[int, int], bump: SensorFrame, n: int) -> list[int]:
    """Bump n times driving into target; the planner's count of blocked events after each."""
    out = []
    for k in range(n):
        ctl._path_cells = [target]
        ctl._on_bump(float(k), bump)
        out.append(sum(e.kind == "blocked" for e in ctl.planner.events))
    return out


def test_a_move_that_keeps_grazing_a_known_wall_is_given_up_not_retried_until_the_abort():
    # Driving east along a wall to the south, the front-right bumper touches it: a graze, the
    # robot backs off and retries. Furniture poking over its cell edge grazes on every try; the
    # third time the move is marked blocked (before: retried until the 8-bump stuck abort).
    ctl = make_controller()
    ctl.planner.start()
    ctl.cell = (3, 0)
    g = ctl.planner.grid
    for c in ((2, 0), (3, 0), (4, 0)):
        g.set_state(c, COVERED)
    g.set_state((3, -1), OBSTACLE)
    x0, y0 = ctl.base
    ctl.localizer.reset((x0 + 3 * ctl.D, y0, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    blocked = _bumps_blocking(ctl, (4, 0), SensorFrame({7: 0b01}), 3)
    assert blocked == [0, 0, 1]
    assert not ctl.state.aborting
    assert not ctl.planner._step_ok((3, 0), (4, 0))  # covered stays covered, the step is no way


def test_a_payout_a_cell_off_the_estimate_for_seconds_off_the_trail_stops_the_robot_as_lost():
    ctl = make_controller()
    ctl.state.phase = "moving"
    ctl.cell = (5, 5)  # (not a cell the robot drove to: no way back it knows of)
    off = 1.2 * ctl.D
    assert ctl._check_lost(0.0, off) == []
    assert ctl._check_lost(3.0, 0.01) == []  # agreed again: the clock restarts
    assert ctl._check_lost(4.0, -off) == []
    assert ctl._check_lost(8.5, off) == []
    out = ctl._check_lost(9.1, off)
    assert out == stop_commands()
    assert ctl.state.phase == "done" and ctl.state.reason == "aborted: lost"


def _near_l_ctl() -> Controller:
    # The robot 2 m east of S heading east, the cable straight from S, payout at L.
    ctl = make_controller(cable_length_m=2.0)
    x0, y0 = ctl.base
    ctl.localizer.reset((x0 + 2.0, y0, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    ctl.cable.move_to((x0 + 2.0, y0))
    ctl.state.payout_m = 2.0
    return ctl


def test_near_l_motion_that_pays_out_by_the_model_is_stopped_and_the_way_back_allowed():
    ctl = _near_l_ctl()
    assert ctl._limit_payout(0.0, (200, 200)) == (0, 0)
    assert ctl._limit_payout(0.0, (-200, -200)) == (-200, -200)
    assert ctl._limit_payout(0.0, (100, -100)) == (100, -100)  # a turn in place


def test_near_l_a_rising_reel_stops_the_way_the_model_calls_safe():
    # The estimate is turned round (heading west while the robot really drives east): by the
    # model, forward reels in. The reel reads more and more: that way is stopped, the other not.
    ctl = _near_l_ctl()
    x0, y0 = ctl.base
    ctl.localizer.reset((x0 + 2.0, y0, math.pi), np.diag([1e-6, 1e-6, 1e-6]))
    ctl.state.wheels = (200, 200)
    for k in range(40):
        ctl.state.payout_m = 2.0 + 0.001 * k
        out = ctl._limit_payout(0.015 * k, (200, 200))
        if out == (0, 0):
            break
    assert out == (0, 0) and ctl.state.payout_m < 2.02
    assert ctl._limit_payout(1.0, (-200, -200)) == (-200, -200)
    # Clear of L again, the rule is forgotten.
    ctl.state.payout_m = 1.5
    assert ctl._limit_payout(2.0, (200, 200)) == (200, 200)


def test_near_l_a_slow_creep_up_to_l_is_stopped_before_l():
    # Random polygons 137: the robot drove on at 4-6 mm under L, the way the model said reels
    # in, while a corner the map did not know made the cable creep longer, under the 5 mm rise
    # the rule above waits for: the reel reached L (an over-tension event). Now a smoothed
    # payout within PAYOUT_AT_L_M of L stops the motion under way, and only the other way goes.
    ctl = _near_l_ctl()
    x0, y0 = ctl.base
    ctl.localizer.reset((x0 + 2.0, y0, math.pi), np.diag([1e-6, 1e-6, 1e-6]))  # forward reels in
    ctl.state.wheels = (200, 200)
    out, k = (200, 200), 0
    for k in range(200):
        ctl.state.payout_m = 2.0 - 0.0045 + 0.0001 * k
        out = ctl._limit_payout(0.015 * k, (200, 200))
        if out == (0, 0):
            break
    assert out == (0, 0) and ctl.state.payout_m < 2.0 - 0.001
    assert ctl._limit_payout(0.015 * (k + 1), (-200, -200)) == (-200, -200)


def test_a_move_held_at_l_for_long_stops_the_robot_instead_of_waiting_forever():
    # The plan wants the cell beyond (its model says the cable allows it), the reel says L: the
    # wheels stay stopped, and after PAYOUT_HOLD_S the run ends stopped, not parked for an hour.
    ctl = _near_l_ctl()
    x0, y0 = ctl.base
    ctl.state.phase = "moving"
    ctl.motion.follow([(x0 + 2.34, y0)])
    out = []
    for k in range(800):
        out = ctl._move_step(0.015 * k)
        assert ctl.state.wheels == (0, 0)
        if ctl.state.phase == "done":
            break
    assert ctl.state.reason == "aborted: held at L" and out == stop_commands()
    assert 0.015 * k > PAYOUT_HOLD_S


def _door_ctl() -> Controller:
    """At (9, 8) heading west for (8, 8), which the light bumper saw clear; nothing else known."""
    ctl = make_controller()
    ctl.planner.start()
    ctl.cell = (9, 8)
    g = ctl.planner.grid
    for c in ((9, 8), (9, 7)):
        g.set_state(c, COVERED)
    g.set_state((8, 8), 1)
    ctl._seen_clear.add((8, 8))
    x0, y0 = ctl.base
    ctl.localizer.reset((x0 + 9 * ctl.D - 0.08, y0 + 8 * ctl.D, math.pi), np.diag([1e-6, 1e-6, 1e-6]))
    return ctl


def test_a_side_bump_into_a_cell_seen_clear_shifts_the_line_and_blocks_only_the_third_time():
    # The corner of a door frame beside the way (the estimate a few cm off across it) bumps the
    # front-left bumper, and again on the retry: the cell ahead was seen clear, so the move is
    # retried on a line shifted away from the bumped side; the third such bump blocks it.
    ctl = _door_ctl()
    left_bump = SensorFrame({7: 0b10})
    blocked, shifts = [], []
    for k in range(3):
        ctl._path_cells = [(8, 8)]
        ctl._on_bump(float(k), left_bump)
        blocked.append(sum(e.kind == "blocked" for e in ctl.planner.events))
        shifts.append(ctl._nudges.get(((9, 8), (8, 8))))
    assert blocked == [0, 0, 1]
    # Heading west the left side is south: the line moves north, 2.5 cm a bump, capped at 5 cm.
    assert shifts[0] == pytest.approx((0.0, 0.025)) and shifts[1] == pytest.approx((0.0, 0.05))
    assert shifts[2] == pytest.approx((0.0, 0.05))
    # The next travel that way starts on the shifted line and aims at the shifted centre.
    ctl2 = _door_ctl()
    ctl2._nudges[((9, 8), (8, 8))] = (0.0, 0.025)
    ctl2.state.phase = "sensing"
    ctl2.planner.next_action = lambda: Action("travel", ((8, 8),), (8, 8))
    ctl2._next_action(0.0)
    ((px, py),) = ctl2.motion.remaining
    cx, cy = ctl2._centre((8, 8))
    assert (px, py) == pytest.approx((cx, cy + 0.025))


@pytest.mark.parametrize("case", ["not seen clear", "no opening beside"])
def test_a_side_bump_with_no_door_frame_to_explain_it_blocks_the_cell_the_second_time(case):
    ctl = _door_ctl()
    if case == "not seen clear":
        ctl._seen_clear.clear()  # touch sensing only (or the light bumper saw something there)
    else:
        ctl.planner.grid.set_state((9, 7), 0)  # unknown: no door beside us on the bumped side
    blocked = _bumps_blocking(ctl, (8, 8), SensorFrame({7: 0b10}), 2)
    assert blocked == [0, 1]
    assert not ctl._nudges


def test_stalls_outside_a_move_count_towards_the_stuck_abort_and_the_final_stop():
    # A body wedged so that neither a back-off nor a turn moves it used to retry for ever (a
    # stall in a back-off was not counted). Now each counts: the abort after STUCK_STALLS, the
    # stop (wheels off, a reason) after twice that. Bumps keep their own count.
    ctl = make_controller()
    ctl.planner.start()
    ctl.cell = (2, 0)
    for k in range(STUCK_STALLS - 1):
        assert ctl._count_contact(float(k), stall=True) is None
    assert ctl._count_contact(10.0) is None  # a bump: its own count
    assert not ctl.state.aborting
    assert ctl._count_contact(11.0, stall=True) is None
    assert ctl.state.aborting.startswith(f"{STUCK_STALLS} stalls")
    out = None
    for k in range(STUCK_STALLS):
        out = ctl._count_contact(20.0 + k, stall=True)
        if out is not None:
            break
    assert out == stop_commands()
    assert ctl.state.phase == "done" and ctl.state.reason.startswith("aborted: stuck in cell (2, 0)")


def test_a_payout_off_the_model_for_seconds_retraces_the_robots_own_way_home_instead_of_stopping():
    # The reel reads 1.5 m more than the model (the cable caught on something the map does not
    # know): a plan over the model cannot be trusted, but the way the robot came unwinds the cable
    # whatever it is caught on. Before: the run stopped there, away from S, "lost".
    ctl = make_controller()
    ctl.planner.start()
    for c in ((1, 0), (2, 0), (2, 1), (3, 1), (2, 1), (2, 2)):  # (3, 1) and back: no detour home
        ctl._set_cell(c)
    ctl.state.phase = "sensing"
    assert ctl._check_lost(0.0, 1.5) == []
    out = ctl._check_lost(LOST_S + 0.1, 1.5)
    assert ctl.state.phase == "backoff" and ctl.state.aborting.startswith("retracing")
    assert ctl.state.wheels == (0, 0) and len(out) <= 1
    act = ctl._retreat_action()
    assert act.kind == "retreat" and act.path == ((2, 1), (2, 0), (1, 0), (0, 0))
    assert any(r[0] == "/planner/event" and r[2]["kind"] == "retrace" for r in ctl._records)
    assert ctl._check_lost(2 * LOST_S + 1, 1.5) == []  # retracing: not asked again
    ctl.cell = (0, 0)
    assert ctl._retreat_action() is None  # home: the run ends (retreat finished)


def test_a_payout_well_under_a_phantom_wrap_lets_go_of_it_in_the_estimate_and_the_planner():
    # A wall of cells x = 1, y = -2..2 marked blocked, the robot went round it over the top to
    # (2, -2): the models wrap both top corners (8.1 D). The reel reads the straight 2.8 D: the
    # obstacle does not fill those cells and the real cable slid through. Both models let go of
    # the two corners (before: the payout was rejected until the run stopped, lost).
    ctl = make_controller()
    D, (bx, by) = ctl.D, ctl.base
    pl = ctl.planner
    covered_but(ctl, range(-1, 4), range(-3, 5), lambda c: c[0] == 1 and -2 <= c[1] <= 2)
    pl._rebuild_cable()
    route = [(0, 3), (2, 3), (2, -2)]
    for i, j in route:
        p = (bx + i * D, by + j * D)
        ctl.cable.move_to(p)
        pl.cable.move_to(p)
    assert len(ctl.cable.corners()) == 3 and len(pl.cable.anchors) == 3
    end = (bx + 2 * D, by - 2 * D)
    ctl.localizer.reset((*end, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    straight = math.dist(ctl.base, end)
    ctl.state.payout_m = straight - 0.01
    ctl.state.phase = "moving"
    innovation = ctl.state.payout_m - ctl.cable.length()
    assert innovation < -5 * D
    assert ctl._check_lost(0.0, innovation) == []
    assert ctl._check_lost(LOST_S + 0.1, innovation) == []
    assert ctl.cable.corners() == [ctl.base] and abs(ctl.cable.length() - straight) < 1e-6
    assert pl.cable.anchors == [ctl.base] and pl.cable.length() >= straight - 0.01 - 1e-9
    assert not ctl.state.aborting and ctl.state.phase == "moving"
    ev = [r[2] for r in ctl._records if r[0] == "/planner/event" and r[2]["kind"] == "cable_let_go"]
    assert len(ev) == 1 and ev[0]["planner_dropped"] == 2


def test_a_hairpin_the_real_cable_cannot_hold_does_not_stop_a_phantom_wrap_being_let_go_of():
    # A box of cells x = -3..-2, y = 0..1; the models went over its top to (-4, -1), wrapping its
    # top-right corner TR and top-left corner TL. The estimate is now just beyond TR, at
    # (-1.3, 1.6) D, and the reel reads the straight cable from S. Without TL, the cable would
    # turn back round TR on the box's free side, a hairpin no taut cable holds: it is only
    # 0.28 D longer than the payout, and used to keep the straight cable from being adopted
    # (lost, retracing home). It does not count now: both wraps go, and coverage goes on.
    ctl = make_controller()
    D, (bx, by) = ctl.D, ctl.base
    covered_but(ctl, range(-5, 2), range(-2, 4), lambda c: c[0] in (-3, -2) and c[1] in (0, 1))
    ctl.planner._rebuild_cable()
    for i, j in ((-1, 2), (-4, 2), (-4, -1)):
        ctl.cable.move_to((bx + i * D, by + j * D))
    tr, tl = (bx - 1.5 * D, by + 1.5 * D), (bx - 3.5 * D, by + 1.5 * D)
    assert [(round(a, 9), round(b, 9)) for a, b in ctl.cable.corners()[1:]] == [
        (round(tr[0], 9), round(tr[1], 9)),
        (round(tl[0], 9), round(tl[1], 9)),
    ]
    p = (bx - 1.3 * D, by + 1.6 * D)
    ctl.localizer.reset((*p, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    straight = math.dist(ctl.base, p)
    lengths = ctl.cable.lengths_dropping(p)
    assert lengths[1] - straight < DROP_EXCLUDE_M * D  # the hairpin is within the old exclusion
    assert not ctl.cable.holds_dropping(1, p) and ctl.cable.holds_dropping(2, p)
    ctl.state.payout_m = straight - 0.01
    ctl.state.phase = "moving"
    innovation = ctl.state.payout_m - ctl.cable.length()
    assert innovation < -D
    assert ctl._check_lost(0.0, innovation) == []
    assert ctl._check_lost(LOST_S + 0.1, innovation) == []
    assert ctl.cable.corners() == [ctl.base] and abs(ctl.cable.length() - straight) < 1e-6
    assert not ctl.state.aborting and ctl.state.phase == "moving"
    ev = [r[2] for r in ctl._records if r[0] == "/planner/event" and r[2]["kind"] == "cable_let_go"]
    assert len(ev) == 1 and len(ev[0]["corners"]) == 2


def test_a_phantom_wrap_is_let_go_of_on_the_retrace_home_too():
    # The robot is already retracing its trail home when the reel reads the straight cable the
    # models' two wraps over a wall of blocked cells rule out. Before, the lost check was off on a
    # retrace: the payout stayed gated all the way home and the estimate drifted by odometry
    # alone (random polygons 197 was 0.5 m off and stuck three cells from S). Now both wraps go;
    # the retrace goes on, and no second one is started.
    ctl = make_controller()
    D, (bx, by) = ctl.D, ctl.base
    covered_but(ctl, range(-1, 4), range(-3, 5), lambda c: c[0] == 1 and -2 <= c[1] <= 2)
    ctl.planner._rebuild_cable()
    for i, j in ((0, 3), (2, 3), (2, -2)):
        ctl.cable.move_to((bx + i * D, by + j * D))
    assert len(ctl.cable.corners()) == 3
    end = (bx + 2 * D, by - 2 * D)
    ctl.localizer.reset((*end, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    ctl._retracing = True
    ctl.state.aborting = "retracing: payout shorter than the model"
    ctl.state.phase = "moving"
    straight = math.dist(ctl.base, end)
    ctl.state.payout_m = straight - 0.01
    innovation = ctl.state.payout_m - ctl.cable.length()
    assert ctl._check_lost(0.0, innovation) == []
    assert ctl._check_lost(LOST_S + 0.1, innovation) == []
    assert ctl.cable.corners() == [ctl.base]
    assert ctl._retracing and ctl.state.phase == "moving"
    kinds = [r[2]["kind"] for r in ctl._records if r[0] == "/planner/event"]
    assert kinds.count("cable_let_go") == 1 and "retrace" not in kinds


def test_a_planner_with_no_way_home_over_its_model_is_not_the_end_the_robot_retraces_its_way():
    # The planner's cable model, out of step with the real cable, finds no way home from (2, 1):
    # before, the run stopped there ("no way home"); the way the robot came is one.
    ctl = make_controller()
    ctl.planner.start()
    for c in ((1, 0), (1, 1), (2, 1)):
        ctl._set_cell(c)
    ctl.planner.next_action = lambda: None
    ctl.planner.retreat_action = lambda: None
    ctl.state.phase = "sensing"
    ctl._next_action(0.0)
    assert ctl.state.phase == "moving" and ctl.action.path == ((1, 1), (1, 0), (0, 0))
    assert ctl.state.aborting.startswith("retracing")


def test_retracing_goes_round_a_step_that_keeps_bumping_but_never_round_an_obstacle():
    ctl = make_controller()
    ctl.planner.start()
    g = ctl.planner.grid
    for i in range(4):
        for j in range(3):
            g.set_state((i, j), COVERED)
    g.set_state((2, 1), OBSTACLE)
    # Out round the obstacle (2, 1) and back towards S above it.
    for c in ((1, 0), (2, 0), (3, 0), (3, 1), (3, 2), (2, 2), (1, 2)):
        ctl._set_cell(c)
    ctl._retracing = True
    ctl._retrace_bumps[((1, 2), (2, 2))] = 2
    # Every way round the bumped step would leave the cable wound round (2, 1): no detour.
    assert ctl._retreat_action().path == ((2, 2), (3, 2), (3, 1), (3, 0), (2, 0), (1, 0), (0, 0))
    # With nothing but covered cells round the bumped step, the robot goes round it.
    ctl2 = make_controller()
    ctl2.planner.start()
    for i in range(3):
        for j in range(3):
            ctl2.planner.grid.set_state((i, j), COVERED)
    for c in ((1, 0), (2, 0), (2, 1)):
        ctl2._set_cell(c)
    ctl2._retracing = True
    ctl2._retrace_bumps[((2, 1), (2, 0))] = 2
    assert ctl2._retreat_action().path == ((1, 1), (1, 0), (0, 0))
    # A detour onto a trail cell that the trail then leaves by the detour's own last step is not
    # driven out and back (cluttered seed 6 went (4, 11), (5, 11), (4, 11) so, bumping).
    ctl3 = make_controller()
    ctl3.planner.start()
    for i in range(3):
        for j in range(2):
            ctl3.planner.grid.set_state((i, j), COVERED)
    for c in ((0, 1), (1, 1), (2, 1), (2, 0), (1, 0)):
        ctl3._set_cell(c)
    ctl3._retracing = True
    ctl3._retrace_bumps[((1, 0), (2, 0))] = 2
    assert ctl3._retreat_action().path == ((1, 1), (0, 1), (0, 0))


def test_a_move_held_at_l_away_from_s_retraces_the_way_out_instead_of_stopping():
    # The reel reads L where the model has cable to spare (the cable caught on something the map
    # does not know): after PAYOUT_HOLD_S the robot heads home the way it came, it does not stop.
    ctl = _near_l_ctl()
    for i in range(1, 7):
        ctl._set_cell((i, 0))
    x0, y0 = ctl.base
    ctl.state.phase = "moving"
    ctl.motion.follow([(x0 + 2.34, y0)])
    for k in range(800):
        ctl._move_step(0.015 * k)
        if ctl.state.aborting:
            break
    assert 0.015 * k > PAYOUT_HOLD_S and ctl.state.phase == "backoff"
    assert ctl.state.aborting == "retracing the way out: held at L" and ctl.state.wheels == (0, 0)
    assert ctl._retreat_action().path == tuple((i, 0) for i in range(5, -1, -1))


def _retrace_held_at_l(blocked: tuple[int, int] | None) -> Controller:
    """Retracing from (5, 0) with the payout at L, over a trail that went out to (6, 0) round the
    row above (or, with `blocked`, round an obstacle cell there): the trail's next step, east to
    (6, 0), pays out and is held. Steps the controller for PAYOUT_HOLD_S and a little more."""
    D = RunConfig().cell_size_m
    ctl = make_controller(cable_length_m=5 * D)
    ctl.planner.start()
    top = 2 if blocked else 1
    covered_but(ctl, range(0, 7), range(0, top + 1), lambda c: c == blocked)
    for c in [(1, 0), (2, 0), (3, 0), (4, 0)] + [(4, j) for j in range(1, top + 1)]:
        ctl._set_cell(c)
    for c in [(5, top), (6, top)] + [(6, j) for j in range(top - 1, -1, -1)] + [(5, 0)]:
        ctl._set_cell(c)
    here = ctl._centre((5, 0))
    ctl.localizer.reset((*here, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    ctl.cable.move_to(here)
    ctl.state.payout_m = 5 * D
    ctl._start_retrace(0.0, "test", "the reel and the model disagree", 9)
    ctl._next_action(0.0)
    assert ctl.action.path[0] == (6, 0)
    for k in range(1, 800):
        ctl._move_step(0.015 * k)
        if ctl.state.phase == "done" or ctl.action is not None and ctl.action.path[0] != (6, 0):
            break
    assert 0.015 * k > PAYOUT_HOLD_S
    return ctl


def test_retracing_a_step_held_at_l_is_cut_off_by_a_loop_over_covered_floor_only():
    # Random polygons 137: the retrace home began at L in a cell the trail had reached round a
    # loop out, so its next step paid out, was held, and the robot stopped there for a hand (89.6 %,
    # not home). The loop encloses nothing but covered floor: cutting it off winds the cable the
    # same, so the robot goes straight on home; round an obstacle it still stops.
    ctl = _retrace_held_at_l(None)
    assert ctl.action.path == ((4, 0), (3, 0), (2, 0), (1, 0), (0, 0))
    assert ctl.state.phase == "moving" and ctl.state.aborting.startswith("retracing")
    ev = [r[2] for r in ctl._records if r[0] == "/planner/event" and r[2]["kind"] == "retrace_detour"]
    assert len(ev) == 1 and ev[0]["why"] == "is held at L" and ev[0]["cell"] == [5, 0]
    ctl = _retrace_held_at_l((5, 1))
    assert ctl.state.phase == "done" and ctl.state.wheels == (0, 0)
    assert ctl.state.aborting == "held at L"


def test_a_retreat_stuck_in_a_cell_retraces_the_way_in_before_giving_up():
    # Aborted (8 bumps), the retreat over the cable model keeps bumping in (2, 1): before, the
    # 16th bump stopped the robot there; now it backs out the way it came, and only a retrace that
    # is stuck as well stops it.
    ctl = make_controller()
    ctl.planner.start()
    for c in ((1, 0), (1, 1), (2, 1)):
        ctl._set_cell(c)
    x0, y0 = ctl.base
    ctl.localizer.reset((x0 + 2 * ctl.D, y0 + ctl.D, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    ctl.state.aborting = "8 bumps without leaving cell (2, 1)"
    ctl.state.phase = "moving"
    ctl._bump_cell, ctl._bumps_here = (2, 1), 15
    ctl._path_cells = [(3, 1)]
    ctl._on_bump(0.0, SensorFrame({7: 0b11}))
    assert (
        ctl.state.phase == "backoff" and ctl.state.aborting == "retracing the way out: stuck in cell (2, 1)"
    )
    assert ctl._retreat_action().path == ((1, 1), (1, 0), (0, 0))
    ctl._bumps_here = 15
    ctl._path_cells = [(1, 1)]
    ctl._on_bump(1.0, SensorFrame({7: 0b11}))
    assert ctl.state.phase == "done" and ctl.state.reason == "aborted: stuck in cell (2, 1)"


def test_low_battery_abandons_coverage_and_retreats_home_along_the_cable():
    from tc_robot.config import SafetyConfig
    from tc_robot.shell.simloop import run_fullstack
    from tc_robot.world import load_world

    # The emulated battery starts at 2500 of 2696 mAh and drains ~7 mAh a minute: under 92.6 %
    # within the first minute, a few cells out.
    cfg = dataclasses.replace(
        RunConfig(), safety=dataclasses.replace(SafetyConfig(), low_battery_fraction=0.926)
    )
    res = run_fullstack(load_world("small-room"), noise="none", config=cfg, max_sim_s=600)
    assert res.status["aborting"].startswith("low battery")
    assert 0.0 < res.report["coverage"] < 1.0
    assert res.report["returned_to_base"]  # went home along the cable, not stopped where it was


def _home_but_off(
    wraps: list[tuple[int, int]], obstacle: tuple[int, int] = (2, 1)
) -> tuple[Controller, tuple[float, float]]:
    """The run is over (the planner has no move left) with the estimate in the S cell 5 cm east
    of S and sure of it, and the real robot 19 cm north of S. The estimate's cable is moved
    through `wraps` (cell offsets from S) first. The reel reports the real cable once."""
    ctl = make_controller()
    D, (bx, by) = ctl.D, ctl.base
    covered_but(ctl, range(-2, 5), range(-2, 5), lambda c: c == obstacle)
    for i, j in wraps:
        ctl.cable.move_to((bx + i * D, by + j * D))
    ctl.planner.next_action = lambda: None
    ctl.planner.retreat_action = lambda: None
    est, truth, th = (bx + 0.05, by), (bx, by + 0.19), math.pi
    ctl.localizer.reset((*est, th), np.diag([1e-6, 1e-6, 1e-6]))
    ctl.cable.move_to(est)
    ctl._set_cell((0, 0))
    to_s = math.atan2(by - truth[1], bx - truth[0]) - th  # in the robot's frame
    ctl.on_tether_rx(reel(0, 0.19, to_s), 0.0)
    ctl.state.phase = "sensing"
    return ctl, truth


@pytest.mark.parametrize("wraps", [[], [(3, 0), (3, 2), (1, 2)]], ids=["straight", "phantom wraps"])
def test_home_by_the_estimate_but_not_by_the_reel_docks_by_the_reels_range_and_bearing(wraps):
    # Before: "the retreat found no way home from (0, 0)" and the run ended 19 cm from S with
    # 0.19 m of cable out (cluttered seed 1). The reel's range and bearing put the robot where
    # it is; wraps the estimate's cable kept out there cannot be held by 0.19 m of cable.
    ctl, truth = _home_but_off(wraps)
    assert (len(ctl.cable.corners()) > 1) == bool(wraps)
    ctl._next_action(1.0)
    x, y, _ = ctl.localizer.pose
    assert math.dist((x, y), truth) < 0.005
    assert ctl.cable.corners() == [ctl.base]
    assert ctl.state.phase == "moving" and not ctl.state.reason
    ev = [r[2] for r in ctl._records if r[0] == "/planner/event" and r[2]["kind"] == "dock"]
    assert len(ev) == 1 and ev[0]["attempt"] == 1 and abs(ev[0]["estimate_off_m"] - 0.197) < 0.005
    # Driving: north to south, towards S (the robot faces west: it turns left first).
    wheels = ctl.state.wheels
    assert wheels != (0, 0) and wheels[0] > wheels[1]  # (right, left): turning left
    # Arrived at S with the cable in: done, as a complete run.
    ctl.localizer.reset((*ctl.base, -math.pi / 2), np.diag([1e-6, 1e-6, 1e-6]))
    ctl.state.payout_m = 0.01
    ctl._next_action(2.0)
    assert ctl.state.phase == "done" and ctl.state.reason == "complete"


def test_docking_by_the_reel_is_tried_a_few_times_and_never_against_a_corner_it_could_hold():
    ctl, _ = _home_but_off([])
    for k in range(MAX_DOCKS):
        ctl._next_action(1.0 + k)
        assert ctl.state.phase == "moving"
    ctl._next_action(10.0)
    assert ctl.state.phase == "done" and ctl.state.reason.startswith("aborted: no way home")
    # Round the cell east of S and back: a wrap at its corner 0.24 m from S could be real
    # under 0.3 m of cable.
    ctl, _ = _home_but_off([(0, 1), (2, 1), (2, -1), (0, -1)], obstacle=(1, 0))
    corners = ctl.cable.corners()
    assert len(corners) > 1 and min(math.dist(c, ctl.base) for c in corners[1:]) < 0.3
    ctl.state.payout_m = 0.3
    ctl._next_action(1.0)
    assert ctl.state.phase == "done"
    assert not [r for r in ctl._records if r[0] == "/planner/event" and r[2]["kind"] == "dock"]


def _retraced_home_with_a_cell_given_up(aborting: str) -> Controller:
    """A corridor east of S, (1, 0) to (3, 0): the planner covered (1, 0) and (2, 0), then gave
    (3, 0) up for want of a path over its model and was done; the robot is back at S with the
    cable in. `aborting`: why coverage had been abandoned."""
    ctl = make_controller()
    pl = ctl.planner
    pl.start()
    walls = {(0, 1): OBSTACLE, (0, -1): OBSTACLE}
    pl.on_arrival((0, 0), {(1, 0): FREE, (-1, 0): OBSTACLE, **walls})
    for i in (1, 2):
        pl.on_arrival((i, 0), {(i + 1, 0): FREE, (i, 1): OBSTACLE, (i, -1): OBSTACLE})
        ctl._set_cell((i, 0))
    assert (3, 0) in pl.open
    del pl.open[(3, 0)]
    pl.dropped[(3, 0)] = None
    pl._done = True
    if aborting.startswith("retracing"):
        ctl._start_retrace(0.0, aborting.split(": ", 1)[1], "the planner finds no way home", 2)
    else:
        ctl.state.aborting = aborting
    for c in ((1, 0), (0, 0)):
        pl.on_arrival(c, {})
        ctl._set_cell(c)
    ctl.state.payout_m = 0.02
    ctl.state.phase = "sensing"
    return ctl


def test_home_by_the_trail_after_a_model_gave_up_starts_coverage_again_from_s():
    # Before: the run ended at S "aborted: retracing the way out: ..." with (3, 0) never covered
    # (cluttered seed 1: 94 %, cells next to S given up over a tangled model).
    ctl = _retraced_home_with_a_cell_given_up("retracing the way out: no way home by the cable model")
    ctl._next_action(1.0)
    assert ctl.state.aborting == "" and ctl.state.phase == "moving"
    assert ctl.action.target == (3, 0) and ctl.action.path[-1] == (3, 0)
    ev = [r[2] for r in ctl._records if r[0] == "/planner/event" and r[2]["kind"] == "restart"]
    assert [e["reopened"] for e in ev] == [[[3, 0]]]
    assert ctl.trail.way_home((0, 0)) == []  # a new trail from S


@pytest.mark.parametrize("aborting", ["low battery (20 %)", "stuck in cell (1, 0)"])
def test_other_aborts_end_at_s_without_starting_again(aborting):
    ctl = _retraced_home_with_a_cell_given_up(aborting)
    ctl._next_action(1.0)
    assert ctl.state.phase == "done" and ctl.state.reason == "aborted: " + aborting


def test_a_planner_cable_shorter_than_the_reel_takes_the_estimates_way_round_before_deciding():
    # The real cable (and the estimate's, which the reel agrees with) went over the cell east of
    # S and down to (2, -2); the planner's model runs straight from S, 0.2 m shorter: planned
    # over it, moves can pay out past L (random polygon world 9: held at L, then stopped).
    ctl = make_controller()
    D, (bx, by) = ctl.D, ctl.base
    pl = ctl.planner
    covered_but(ctl, range(-1, 4), range(-3, 3), lambda c: c == (1, 0))
    for i, j in [(0, 1), (2, 1), (2, -2)]:
        ctl.cable.move_to((bx + i * D, by + j * D))
    end = (bx + 2 * D, by - 2 * D)
    pl.cell, pl.pos = (2, -2), end
    pl.cable = pl._cable_over_known()
    pl.cable.move_to(end)
    ctl._set_cell((2, -2))
    ctl.localizer.reset((*end, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    ctl.state.payout_m = ctl.cable.length()
    assert ctl.state.payout_m - pl.cable_length() > 0.5 * D
    ctl.state.phase = "sensing"
    ctl.state.last_tether_t = -5.0  # a reading from before the reel went quiet: not used
    ctl._next_action(0.0)
    assert pl.cable_length() < ctl.state.payout_m - 0.5 * D
    ctl.state.phase, ctl.state.last_tether_t = "sensing", -0.1
    ctl._next_action(0.0)
    ev = [r[2] for r in ctl._records if r[0] == "/planner/event" and r[2]["kind"] == "cable_adopted"]
    assert len(ev) == 1 and pl.cable_length() >= ctl.state.payout_m - 1e-6
    # In step again: nothing more is done.
    ctl._next_action(1.0)
    assert len([r for r in ctl._records if r[0] == "/planner/event" and r[2]["kind"] == "cable_adopted"]) == 1


def test_a_leg_past_a_cut_corner_that_keeps_bumping_is_blocked_and_not_cut_again():
    # Driving the diagonal (3, 3) -> (4, 4) across four covered cells, the front bumper meets
    # something where they meet (a chair leg): the second bump blocks the leg, no cell becomes an
    # obstacle (their centres are free), and no leg crosses that block again.
    ctl = make_controller()
    covered_but(ctl, range(0, 6), range(0, 6), lambda c: False)
    ctl.cell = (3, 3)
    x0, y0 = ctl.base
    ctl.localizer.reset((x0 + 3.3 * ctl.D, y0 + 3.3 * ctl.D, math.pi / 4), np.diag([1e-6, 1e-6, 1e-6]))
    assert ctl.planner._corner_of((3, 3), (4, 4)) is not None
    blocked = _bumps_blocking(ctl, (4, 4), SensorFrame({7: 0b11}), 2)
    assert blocked == [0, 1]
    assert ctl.planner._corner_of((3, 3), (4, 4)) is None
    assert ctl.planner._corner_of((4, 3), (3, 4)) is None  # nor the block's other diagonal
    assert ctl.planner._corner_of((4, 4), (5, 5)) is not None  # the next block is not touched
    assert all(ctl.planner.grid.state(c) == COVERED for c in ((3, 3), (4, 3), (3, 4), (4, 4)))


@pytest.mark.parametrize("arrived_by_bump", [True, False])
def test_a_bump_on_from_a_cell_entered_against_something_bars_the_step_not_the_cell(arrived_by_bump):
    # Driving east into (2, 0), the front bumper stops the robot 3 cm short of the centre: it is
    # in the cell, against something in the cell's far part. Driving on east, the same thing
    # stops it again: that bars the step (2, 0) -> (3, 0), and (3, 0) stays open from its other
    # sides. Without the first bump, a front bump at the same place is the cell ahead.
    ctl = make_controller()
    ctl.planner.start()
    g = ctl.planner.grid
    for c in ((0, 0), (1, 0)):
        g.set_state(c, COVERED)
    for c in ((2, 0), (3, 0), (2, 1), (3, 1)):
        g.set_state(c, FREE)
    cx, cy = ctl._centre((2, 0))
    ctl.localizer.reset((cx - 0.03, cy, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
    front = SensorFrame({7: 0b11})
    if arrived_by_bump:
        ctl.cell = (1, 0)
        ctl._path_cells = [(2, 0)]
        ctl._on_bump(0.0, front)
        assert ctl.cell == (2, 0) and not [e for e in ctl.planner.events if e.kind == "blocked"]
    else:
        ctl._set_cell((2, 0))
    ctl._path_cells = [(3, 0)]
    ctl._on_bump(1.0, front)
    (blocked,) = [e for e in ctl.planner.events if e.kind == "blocked"]
    assert (blocked.cell, blocked.blocked, blocked.step_only) == ((2, 0), (3, 0), arrived_by_bump)
    assert (g.state((3, 0)) == OBSTACLE) != arrived_by_bump


def test_a_reel_reading_holds_the_estimate_within_the_cable_length_of_s():
    # The estimate has gone 1.2 m from S (odometry gone wrong, a payout model that no longer
    # fits) while the reel pays out 0.5 m: however the cable runs, the robot is within 0.5 m of
    # S, so one reading puts the estimate back inside that, though it is gated as an outlier.
    ctl, t = started(3)
    bx, by = ctl.base
    ctl.localizer.reset((bx + 1.2, by, 0.0), np.diag([1e-4, 1e-4, 1e-4]))
    ctl.on_tether_rx(reel(0, 0.5), t + 0.01)
    assert ctl.localizer.health.consecutive_rejected_payout == 1
    x, y, _ = ctl.localizer.pose
    assert 0.5 < math.hypot(x - bx, y - by) <= 0.5 + 3 * 0.003 + 0.02 + 1e-9
