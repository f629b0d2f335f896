"""Faults, as real processes over real ptys: a stalled stream, garbage bytes, an unplugged port,
a robot that never comes back, and a configuration file that must refuse to start the daemon.

The emulator injects the faults (`--fault`, times in emulated seconds from its start; at
TIME_SCALE 4 an emulated second is a quarter of a wall second, and the daemon's watchdogs are in
wall time). What is asserted is what a user would see: the wheels commanded to stop, the run
completing anyway (or ending with a clear exit code and reason), and a flight log that holds
every byte the daemon received.
"""

from __future__ import annotations

import re
import time

import hil
import pytest

from tc_robot.emulator.simulation import FaultPlan
from tc_robot.shell.logread import is_finished, read_log
from tc_robot.shell.recorder import FlightRecorder
from tc_robot.shell.simloop import run_fullstack
from tc_robot.world import load_world

SCALE = hil.TIME_SCALE
FRAME_STOP_S = 0.150  # no valid frame for 100 ms stops the wheels; the 20 ms timer notices it


@pytest.fixture
def procs(tmp_path):
    with hil.Procs(tmp_path) as p:
        yield p


def run_to_the_end(procs, faults, timeout=150):
    emu = procs.emulator(faults=faults)
    run = procs.daemon(emu)
    log = run.log_path()
    rc = run.wait(timeout)
    report = emu.stop()
    return run, rc, report, log


def assert_completed(run, rc, report):
    assert rc == 0, run.stderr_tail()
    assert run.result()["reason"] == "complete", run.result()
    assert report["coverage"] >= 0.99, report
    assert report["cable_crossings"] == 0
    assert report["returned_to_base"] is True
    assert report["wheels_stopped"] is True
    assert report["oi_mode"] == "passive"


def assert_every_frame_logged(run, log):
    """Every frame the daemon decoded has its /oi/sensors record, and the log is finished."""
    assert is_finished(log)
    frames = run.result()["status"]["frames"]
    assert sum(1 for _ in read_log(log, ["/oi/sensors"])) == frames


def assert_stopped_within(tx, gap_start, gap_end, limit=FRAME_STOP_S):
    """Within `limit` of the last bytes before a gap the wheels are commanded to stop, and no
    wheel command drives them again before the robot is heard from again."""
    w = hil.wheels_commanded_at(tx, gap_start + limit)
    assert w == (0, 0), f"{limit * 1000:.0f} ms into the silence the wheels were still commanded {w}"
    moving = [
        c
        for c in tx
        if gap_start + limit < c.t < gap_end and (hil.drive_direct_speeds(c.data) or (0, 0)) != (0, 0)
    ]
    assert not moving, f"wheels driven while the robot was silent: {moving[:3]}"


def test_stream_stall_stops_wheels_and_recovers(procs):
    stall_s = 0.5  # wall seconds
    run, rc, report, log = run_to_the_end(procs, [f"stall:at=30,for={stall_s * SCALE}"])
    assert report["emulator"]["faults"]["stalled"] > 0
    assert_completed(run, rc, report)

    rx = hil.rx_times(log)
    gap_start, gap_end = hil.biggest_gap(rx)
    assert gap_end - gap_start >= 0.8 * stall_s, (gap_start, gap_end)
    tx = hil.tx_commands(log)
    assert_stopped_within(tx, gap_start, gap_end)
    # It re-syncs while stalled (asks for the stream again), and says what happened.
    resync = [c for c in tx if gap_start < c.t < gap_end and c.data[0] == 148]
    assert resync, "no stream request while the stream was stalled"
    events = [m.t for m in read_log(log, ["/planner/event"]) if m.payload.get("what") == "stream_stall"]
    assert [t for t in events if gap_start < t < gap_start + FRAME_STOP_S], (gap_start, events)
    logs = [m.payload["message"] for m in read_log(log, ["/log"])]
    assert any("no valid stream frame" in s for s in logs) and any("stream back" in s for s in logs)
    # It kept covering after the stall.
    covered_at_stall = max(
        (m.payload["cells_covered"] for m in read_log(log, ["/status"]) if m.t <= gap_start), default=0
    )
    assert run.result()["status"]["cells_covered"] > covered_at_stall
    assert hil.rx_bytes(log) == hil.bytes_that_reached_the_port(report)
    assert_every_frame_logged(run, log)


def test_garbage_bytes_are_counted_and_the_run_completes(procs):
    run, rc, report, log = run_to_the_end(procs, ["flip:rate=1e-4"])
    assert report["emulator"]["faults"]["flipped"] > 5
    assert_completed(run, rc, report)
    status = run.result()["status"]
    assert status["bad_checksums"] > 0 and status["resyncs"] > 0, status
    last_status = [m.payload for m in read_log(log, ["/status"])][-1]
    assert last_status["bad_checksums"] == status["bad_checksums"]
    assert re.search(r"\(bad [1-9]\d*\)", run.stderr), "progress lines do not show the bad frames"
    # The garbage is in the log as received: the flight recorder keeps the raw bytes.
    assert hil.rx_bytes(log) == hil.bytes_that_reached_the_port(report)
    assert_every_frame_logged(run, log)
    r = hil.run_cli("replay", log, "--check", timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_unplugged_port_stops_wheels_reconnects_and_completes(procs):
    # 2 emulated seconds (0.5 s wall) without the port. The Create drives on at its last speed
    # meanwhile (it has no command timeout and nothing can reach it) until the daemon has
    # reopened the port (its back-off: 0.1, 0.2, 0.4 s ...).
    down_s = 2.0 / SCALE  # wall seconds
    run, rc, report, log = run_to_the_end(procs, [f"unplug:at=30,for={down_s * SCALE}"])
    assert report["emulator"]["reopens"] == 1
    assert report["emulator"]["faults"]["unplugged_out"] > 0
    # Recovery or a clear exit: the run ends by itself, says why, and leaves the robot stopped
    # in Passive. (Whether the coverage survives the blind driving is the test below.)
    assert rc == 0, run.stderr_tail()
    assert run.result()["reason"] == "complete" or run.result()["reason"].startswith("aborted: "), (
        run.result()
    )
    assert report["cable_crossings"] == 0
    assert report["wheels_stopped"] is True
    assert report["oi_mode"] == "passive"
    # The daemon noticed the device vanish and opened it again.
    oi = re.escape(str(procs.workdir / "oi"))
    assert re.search(rf"serial link {oi} lost", run.stderr)
    assert len(re.findall(rf"serial link {oi} open", run.stderr)) == 2

    rx = hil.rx_times(log)
    gap_start, gap_end = hil.biggest_gap(rx)
    assert gap_end - gap_start >= 0.8 * down_s
    tx = hil.tx_commands(log)
    # The stop is commanded at once; it cannot reach the robot until the port is back.
    assert_stopped_within(tx, gap_start, gap_end)
    # Nothing lost from the log: the stream is continuous up to the outage and after it, and
    # every decoded frame is there.
    others = [b - a for a, b in zip(rx, rx[1:], strict=False) if a != gap_start]
    assert max(others) < 0.25, f"another gap of {max(others):.3f} s in /oi/rx"
    assert_every_frame_logged(run, log)
    r = hil.run_cli("replay", log, "--check", timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def _outage_run(fault: str):
    # Deterministic (virtual clock, same Controller): the robot drives on blind for the outage.
    res = run_fullstack(
        load_world(hil.TINY_ROOM), noise="none", faults=FaultPlan.parse([fault]), max_sim_s=400
    )
    return res.report, res.status


def test_robot_moved_during_a_short_outage_still_completes():
    # 2 s blind at the last speed: back to the last arrived cell's centre, then plan afresh.
    rep, st = _outage_run("unplug:at=18,for=2")
    assert rep["returned_to_base"] and rep["coverage"] >= 0.99 and not st["aborting"], (rep, st)


def test_robot_moved_during_a_long_outage_completes_or_stops_for_a_hand():
    # 8 s blind at the last speed carries the robot (and its cable) round the obstacle. It finds
    # its way back through known cells; where it then ends pinned it stops and says so. What it
    # must never do is report a finished run away from S (it once did: no way home = "done").
    rep, st = _outage_run("unplug:at=32,for=8")
    assert rep["cable_crossings"] == 0 and rep["wheels_stopped"], rep
    done = rep["returned_to_base"] and rep["coverage"] >= 0.99 and not st["aborting"]
    assert done or (st["aborting"] and not rep["returned_to_base"]), (rep, st)


def test_robot_gone_for_good_ends_the_run_with_exit_3(procs):
    # The cable is pulled and never comes back: after 30 s without data the daemon gives up.
    emu = procs.emulator(faults=["unplug:at=20"])  # 5 s wall: the daemon is connected by then
    run = procs.daemon(emu)
    log = run.log_path()
    rc = run.wait(timeout=90)
    t_exit = time.monotonic()
    emu.stop()
    assert rc == 3, run.stderr_tail()
    result = run.result()
    assert "no data from the robot" in result["reason"], result
    assert result["status"]["state"] == "stopped"
    rx = hil.rx_times(log)
    assert 30.0 <= t_exit - rx[-1] < 36.0, f"gave up {t_exit - rx[-1]:.1f} s after the last byte"
    assert is_finished(log)
    tx = hil.tx_commands(log)
    assert [c.data for c in tx[-3:]] == hil.STOP_SEQUENCE  # tried to stop it anyway
    w = hil.wheels_commanded_at(tx, rx[-1] + FRAME_STOP_S)
    assert w == (0, 0)


def test_every_passive_hold_waits_hazard_clear_s(tmp_path):
    # Two stream stalls on the virtual clock (deterministic): each re-sync sends Start, the robot
    # is then in Passive, and the controller holds before asking for Safe again.
    rec = FlightRecorder(tmp_path, recover_unfinished=False)
    faults = FaultPlan.parse(["stall:at=10,for=0.5", "stall:at=30,for=0.5"])
    res = run_fullstack(load_world(hil.TINY_ROOM), noise="none", faults=faults, recorder=rec, max_sim_s=200)
    rec.close()
    lines = [(m.t, m.payload["message"]) for m in read_log(res.log_path, ["/log"])]
    holds = [t for t, msg in lines if msg.startswith("robot dropped to Passive")]
    asks = [t for t, msg in lines if msg.startswith("hazard clear: asking for Safe")]
    assert len(holds) == 2, lines
    waits = [min(a for a in asks if a >= h) - h for h in holds]
    assert all(w >= 2.0 - 0.05 for w in waits), f"held {waits} s before asking for Safe again"


# ------------------------------------------------------------------------ configuration


@pytest.mark.parametrize(
    ("text", "field"),
    [
        pytest.param('planer = "tc"\n', "planer", id="unknown-key"),
        pytest.param('cruise_mm_s = "fast"\n', "cruise_mm_s", id="wrong-type"),
        pytest.param("use_bearing = 1\n", "use_bearing", id="int-for-bool"),
        pytest.param("cable_length_m = true\n", "cable_length_m", id="bool-for-number"),
        pytest.param("[safety]\nframe_timeout = 0.1\n", "safety.frame_timeout", id="unknown-safety-key"),
        pytest.param("[safety]\nframe_timeout_s = -1\n", "safety.frame_timeout_s", id="negative-timeout"),
        pytest.param("cruise_mm_s = 900\n", "cruise_mm_s", id="out-of-range"),
        pytest.param("cell_size_m = 0.34\ncell_size_m = 0.5\n", "(syntax)", id="toml-syntax"),
    ],
)
def test_bad_config_refuses_to_start(tmp_path, text, field):
    cfg = tmp_path / "config.toml"
    cfg.write_text(text)
    t0 = time.monotonic()
    r = hil.run_cli("run", "--config", cfg, "--port", "/dev/null", "--log-dir", tmp_path / "logs", timeout=30)
    assert r.returncode == 2, r.stdout + r.stderr
    assert time.monotonic() - t0 < 15
    assert f"{cfg}: {field}:" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not list(tmp_path.glob("logs/*.mcap")), "a refused start must not leave a flight log"


def test_missing_config_file_refuses_to_start(tmp_path):
    cfg = tmp_path / "nope.toml"
    r = hil.run_cli("run", "--config", cfg, "--port", "/dev/null", "--no-log", timeout=30)
    assert r.returncode == 2
    assert str(cfg) in r.stderr and "no such file" in r.stderr
