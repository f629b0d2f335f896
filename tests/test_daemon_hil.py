"""Hardware in the loop: `tc-robot emulate` on real pseudo-terminals and `tc-robot run` against
them as a separate process, with real signals, and the flight log read back.

The emulator plays the Create and the tether reel (with physics and a referee that knows the
truth); the daemon cannot tell it from the robot. What these tests assert is what a user would
notice: the referee's verdict (coverage, crossings, back at S), whether the wheels were left
stopped and the robot in Passive, the daemon's exit code and last JSON line, and the flight log.
"""

from __future__ import annotations

import json
import re
import signal
import time
from collections import Counter

import hil
import pytest
import serial

from tc_robot.core.oi.stream import StreamParser
from tc_robot.core.profiles import load_profile
from tc_robot.shell.logread import PARTIAL_SUFFIX, is_finished, read_log, read_metadata

STREAM_IDS = list(load_profile("create2").stream_packets)


@pytest.fixture
def procs(tmp_path):
    with hil.Procs(tmp_path) as p:
        yield p


def replay_check(log) -> dict:
    r = hil.run_cli("replay", log, "--check", "--json", timeout=120)
    assert r.returncode == 0, f"replay --check failed on {log}:\n{r.stdout}\n{r.stderr}"
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["identical"] is True
    return summary


def test_full_coverage_over_ptys(procs):
    emu = procs.emulator()
    run = procs.daemon(emu)
    log = run.log_path()
    rc = run.wait(timeout=150)
    report = emu.stop()
    result = run.result()

    # The daemon finished on its own, and says so.
    assert rc == 0, run.stderr_tail()
    assert result["reason"] == "complete", result
    assert result["status"]["state"] == "done"
    # The referee (ground truth): everything reachable covered, no crossing, back at S.
    assert report["coverage"] >= 0.99, report
    assert report["accessible_cells"] == 11
    assert report["cable_crossings"] == 0
    assert report["over_tension_events"] == 0
    assert report["returned_to_base"] is True
    # The robot is left stopped, in Passive, and understood every byte it was sent.
    assert report["wheels_stopped"] is True
    assert report["oi_mode"] == "passive"
    assert report["emulator"]["unknown_bytes"] == 0
    assert report["emulator"]["lost_input_bytes"] == 0
    # Progress on stderr while it ran (coverage, cells, payout, pose uncertainty).
    progress = [ln for ln in run.stderr.splitlines() if ln.startswith("t=")]
    assert len(progress) >= 5
    assert re.search(r"covered\s+\d+/\d+\s+cells payout\s+[0-9.]+ m\s+sigma\s+[0-9.]+ cm", progress[-1])

    # The flight log: finished, with its metadata and topics, every received byte in it.
    assert is_finished(log)
    assert {"config", "profile", "calibration", "versions"} <= set(read_metadata(log))
    topics = Counter(m.topic for m in read_log(log))
    for topic in ("/oi/rx", "/oi/tx", "/tether/rx", "/clock/timer", "/oi/sensors", "/tether/reading"):
        assert topics[topic] > 100, (topic, topics)
    for topic in (
        "/planner/event",
        "/cmd/motion",
        "/status",
        "/ekf/pose",
        "/ekf/state",
        "/grid",
        "/cable",
        "/log",
    ):
        assert topics[topic] > 0, (topic, topics)
    assert hil.rx_bytes(log) == hil.bytes_that_reached_the_port(report)
    tx = hil.tx_commands(log)
    assert [c.data for c in tx[-3:]] == hil.STOP_SEQUENCE  # the run ends with the stop sequence
    statuses = [m.payload for m in read_log(log, ["/status"])]
    assert statuses[-1]["state"] == "done" and statuses[-1]["coverage"] == 1.0

    summary = replay_check(log)
    assert summary["commands_recorded"] == summary["commands_replayed"] == len(tx)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_mid_run_stops_wheels_and_finishes_log(procs, sig):
    emu = procs.emulator()
    run = procs.daemon(emu)
    log = run.log_path()
    hil.wait_driving(log, run)
    t_sig = run.send(sig)
    rc = run.wait(timeout=10)
    exit_s = time.monotonic() - t_sig
    report = emu.stop()

    assert rc == 0, run.stderr_tail()
    assert exit_s < 2.0, f"the daemon took {exit_s:.2f} s to exit after {sig.name}"
    assert run.result()["reason"] == sig.name
    # The emulator saw the wheels stop and the robot left in Passive.
    assert report["wheels_stopped"] is True
    assert report["oi_mode"] == "passive"
    assert report["wheel_speeds_mm_s"] == [0.0, 0.0]

    # The log: finished; the robot was driving at the signal; the last commands are the stop
    # sequence, all written within 100 ms of the signal.
    assert is_finished(log)
    tx = hil.tx_commands(log)
    before = hil.wheels_commanded_at(tx, t_sig)
    assert before is not None and before != (0, 0), f"was not driving at the signal: {before}"
    assert [c.data for c in tx[-3:]] == hil.STOP_SEQUENCE
    delays = [c.t - t_sig for c in tx[-3:]]
    assert all(0 <= d <= 0.100 for d in delays), f"stop sequence at {delays} s after the signal"
    stops = [m.payload for m in read_log(log, ["/clock/timer"]) if m.payload.get("kind") == "stop"]
    assert [s.get("reason") for s in stops] == [sig.name]
    replay_check(log)


def test_kill9_mid_run_log_readable_and_estop_stops_the_wheels(procs, tmp_path):
    emu = procs.emulator()
    run = procs.daemon(emu)
    log = run.log_path()
    hil.wait_driving(log, run)
    time.sleep(0.2)  # the recorder flushes every 20 ms timer tick; the robot is still driving
    t_kill = run.send(signal.SIGKILL)
    assert run.wait(timeout=5) == -signal.SIGKILL

    # The unfinished log is readable up to about a second before the kill.
    assert not is_finished(log)
    msgs = list(read_log(log))
    assert len(msgs) > 500
    last_t = max(m.t for m in msgs)
    assert t_kill - last_t <= 1.2, f"{t_kill - last_t:.2f} s lost before the kill"
    assert {"/oi/rx", "/oi/tx", "/clock/timer", "/planner/event"} <= {m.topic for m in msgs}
    tx = hil.tx_commands(log)
    assert [c.data for c in tx[-3:]] != hil.STOP_SEQUENCE  # it never got to stop the robot

    # A killed daemon leaves the Create driving at its last speed: the encoders still count...
    with serial.Serial(emu.oi, 115200, timeout=0) as ser:
        ser.reset_input_buffer()
        time.sleep(0.1)
        frames = StreamParser(STREAM_IDS).feed(ser.read(1 << 20))
    assert len(frames) >= 5, "the stream should still be running"
    assert frames[-1].values[43] != frames[0].values[43] or frames[-1].values[44] != frames[0].values[44]
    # ... until ExecStopPost's `tc-robot estop` stops it.
    r = hil.run_cli("estop", "--port", emu.oi)
    assert r.returncode == 0, r.stderr
    time.sleep(0.5)
    report = emu.stop()
    assert report["wheels_stopped"] is True
    assert report["oi_mode"] == "passive"

    # The next start recovers the unfinished file (into a finished one, the original kept).
    # No robot on this port: the daemon waits for it, and a SIGTERM then ends it cleanly.
    again = procs.daemon(port=str(tmp_path / "no-robot"), tether_port=str(tmp_path / "no-reel"), name="run2")
    again.log_path()
    deadline = time.monotonic() + 20
    while not (is_finished(log) and log.with_name(log.name + PARTIAL_SUFFIX).exists()):
        assert time.monotonic() < deadline, f"{log} not recovered\n{again.stderr_tail()}"
        time.sleep(0.1)
    recovered = list(read_log(log))
    assert len(recovered) >= len(msgs) - 10  # at most a partial last chunk's worth
    again.send(signal.SIGTERM)
    assert again.wait(timeout=5) == 0, again.stderr_tail()


def test_run_emulator_in_one_process(tmp_path):
    """The README's main command: `tc-robot run --emulator WORLD` (the emulator in-process, on ptys)."""
    r = hil.run_cli(
        "run",
        "--emulator",
        hil.TINY_ROOM,
        "--time-scale",
        str(hil.TIME_SCALE),
        "--noise",
        "none",
        "--seed",
        "1",
        "--quiet",
        "--log-dir",
        tmp_path / "logs",
        timeout=150,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["daemon"]["reason"] == "complete"
    assert out["coverage"] >= 0.99
    assert out["cable_crossings"] == 0
    assert out["returned_to_base"] is True
    assert out["wheels_stopped"] is True
    assert out["oi_mode"] == "passive"
    assert not [ln for ln in r.stderr.splitlines() if ln.startswith("t=")]  # --quiet
    log = hil.find_log(tmp_path / "logs")
    assert is_finished(log)
    topics = {m.topic for m in read_log(log, ["/truth/pose", "/referee"])}
    assert topics == {"/truth/pose", "/referee"}


def test_watch_follows_the_live_log_and_ends_with_the_run(procs, tmp_path):
    """`tc-robot watch DIR`, started before the daemon, finds its log, follows it while it grows
    and ends by itself when the daemon finishes it, having printed the run's progress."""
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    args = [*hil.CLI, "watch", log_dir, "--every", "2", "--timeout", "150"]
    watch = procs.add(hil.Proc("watch", args, tmp_path))
    emu = procs.emulator()
    run = procs.daemon(emu, log_dir=log_dir)
    log = run.log_path()
    assert run.wait(timeout=150) == 0, run.stderr_tail()
    assert watch.wait(timeout=30) == 0, watch.stderr_tail()
    emu.stop()
    out = watch.stdout.splitlines()
    assert out[0] == f"following {log}"
    assert out[-1] == f"{log}: finished"
    status = [ln for ln in out if "  status  " in ln]
    # Progress while the run went on (a line every 2 s of the run's clock), then the last one.
    assert len(status) >= 5
    assert re.search(r"status  done\s+covered (\d+) of \1 known cells", status[-1]), status[-1]
    assert any("coverage finished" in ln for ln in out)
    # What it printed as it went is what the finished log holds.
    logged = [m.payload["message"] for m in read_log(log, ["/log"])]
    line = re.compile(r"^\s*[0-9.]+  (INFO|WARN|ERROR|DEBUG|FATAL)")
    printed = [ln.split(None, 2)[2] for ln in out if line.match(ln)]
    assert printed == logged
