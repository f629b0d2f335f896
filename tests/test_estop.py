"""`tc-robot estop` as a process against the emulated Create on a real pty.

This is the unit's ExecStopPost: whatever the daemon left (a Create driving at its last speed, a
command cut off half way), estop's bytes must leave the wheels stopped and the robot in Passive.
The emulator's final JSON (wheels_stopped, oi_mode) is the judge.
"""

from __future__ import annotations

import time

import hil
import pytest
import serial

from tc_robot.core.oi import commands as C
from tc_robot.core.oi.stream import StreamParser
from tc_robot.core.profiles import load_profile

STREAM_IDS = list(load_profile("create2").stream_packets)


@pytest.fixture
def procs(tmp_path):
    with hil.Procs(tmp_path) as p:
        yield p


def drive_and_leave(port: str, tail: bytes = b"") -> None:
    """What a crashed daemon leaves behind: Safe mode, the stream on, the wheels driving (and
    perhaps the first bytes of a command that never got its data bytes)."""
    with serial.Serial(port, 115200, timeout=0) as ser:
        ser.write(C.start() + C.safe() + C.stream(STREAM_IDS) + C.drive_direct(150, 150) + tail)
        ser.flush()
        time.sleep(0.3)


def encoders_moving(port: str, wall_s: float = 0.15) -> bool:
    """Read the robot's stream for a moment: do the wheel encoders (43, 44) still count?"""
    with serial.Serial(port, 115200, timeout=0) as ser:
        ser.reset_input_buffer()
        time.sleep(wall_s)
        frames = StreamParser(STREAM_IDS).feed(ser.read(1 << 20))
    assert len(frames) >= 2, "no stream from the robot"
    a, b = frames[0].values, frames[-1].values
    return a[43] != b[43] or a[44] != b[44]


@pytest.mark.parametrize("estop", [True, False], ids=["estop", "control-no-estop"])
def test_estop_stops_a_robot_left_driving(procs, estop):
    emu = procs.emulator(time_scale=1.0)
    drive_and_leave(emu.oi)
    assert encoders_moving(emu.oi), "the robot should still be driving: the Create has no command timeout"
    if estop:
        t0 = time.monotonic()
        r = hil.run_cli("estop", "--port", emu.oi)
        assert r.returncode == 0, r.stderr
        assert emu.oi in r.stdout
        assert time.monotonic() - t0 < 5.0
        time.sleep(0.4)  # 1 m/s^2 deceleration from 150 mm/s: 0.15 s
    report = emu.stop()
    assert report["wheels_stopped"] is estop
    assert report["oi_mode"] == ("passive" if estop else "safe")
    if estop:
        assert report["wheel_speeds_mm_s"] == [0.0, 0.0]


@pytest.mark.parametrize(
    "tail",
    [
        pytest.param(bytes([145, 0, 150]), id="cut-off-drive-direct"),
        pytest.param(bytes([137, 0]), id="cut-off-drive"),
        pytest.param(C.stream(STREAM_IDS)[:5], id="cut-off-stream-request"),
    ],
)
def test_estop_stops_after_a_command_cut_off_half_way(procs, tail):
    # A daemon killed in the middle of a write leaves the robot's parser waiting for data bytes;
    # the stop sequence must still end with the wheels stopped.
    emu = procs.emulator(time_scale=1.0)
    drive_and_leave(emu.oi, tail)
    r = hil.run_cli("estop", "--port", emu.oi)
    assert r.returncode == 0, r.stderr
    time.sleep(0.4)
    report = emu.stop()
    assert report["wheels_stopped"] is True, report["wheel_speeds_mm_s"]
    assert report["oi_mode"] == "passive"


def test_estop_on_a_missing_port_fails_clearly(tmp_path):
    r = hil.run_cli("estop", "--port", tmp_path / "no-such-port")
    assert r.returncode == 1
    assert "no-such-port" in r.stderr
    assert "Traceback" not in r.stderr
