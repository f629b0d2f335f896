"""`tc-robot emulate` as a process: paths on stdout, SIGINT, the final JSON line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import serial

from tc_robot.core.oi import commands as C
from tc_robot.core.oi.stream import StreamParser


def start(tmp_path, *extra):
    cmd = [
        sys.executable,
        "-m",
        "tc_robot",
        "emulate",
        "small-room",
        "--noise",
        "none",
        "--seed",
        "3",
        "--pty-link",
        str(tmp_path / "oi"),
        "--tether-pty-link",
        str(tmp_path / "reel"),
        *extra,
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = {}
    while "world" not in lines:
        line = proc.stdout.readline()
        assert line, proc.stderr.read()
        for item in line.split():
            key, _, value = item.partition("=")
            lines[key] = value
    return proc, lines


def finish(proc, sig=signal.SIGINT) -> dict:
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def test_emulate_prints_paths_serves_and_reports(tmp_path):
    proc, lines = start(tmp_path)
    try:
        assert lines["oi_pty"] == str(tmp_path / "oi")
        assert lines["tether_pty"] == str(tmp_path / "reel")
        assert os.path.realpath(lines["oi_pty"]) == lines["oi_device"]
        ser = serial.Serial(lines["oi_pty"], 115200, timeout=0.2)
        parser = StreamParser([35, 43])
        ser.write(C.start() + C.safe() + C.stream([35, 43]) + C.drive_direct(200, 200))
        time.sleep(0.5)
        frames = parser.feed(ser.read(ser.in_waiting))
        assert frames and frames[-1].values[35] == 2 and frames[-1].values[43] > 0
        ser.write(C.drive_direct(0, 0) + C.start())  # what the daemon does on shutdown
        time.sleep(0.8)
        ser.close()
    finally:
        report = finish(proc)
    assert report["wheels_stopped"] is True
    assert report["oi_mode"] == "passive"
    assert report["emulator"]["frames_sent"] >= len(frames)
    assert report["emulator"]["commands_received"] == 6
    assert report["path_length_m"] > 0.05
    for key in ("accessible_cells", "coverage", "cable_crossings", "returned_to_base", "sim_time_s"):
        assert key in report
    assert not os.path.lexists(tmp_path / "oi")


def test_emulate_reports_moving_wheels_on_sigterm(tmp_path):
    proc, lines = start(tmp_path, "--quirk", "mode_off_by_one")
    try:
        ser = serial.Serial(lines["oi_pty"], 115200, timeout=0.2)
        ser.write(C.start() + C.full() + C.drive_direct(100, -100) + C.sensors(35))
        assert ser.read(1) == bytes((4,))  # Full reported as 3 + 1
        time.sleep(0.3)
        ser.close()
    finally:
        report = finish(proc, signal.SIGTERM)
    assert report["wheels_stopped"] is False
    assert report["oi_mode"] == "full"


def test_emulate_rejects_a_bad_fault_spec(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "tc_robot", "emulate", "small-room", "--fault", "explode"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert res.returncode == 2 and "unknown kind" in res.stderr
