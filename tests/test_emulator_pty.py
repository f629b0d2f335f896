"""Pty plumbing: links, the reel's port, unplug/replug, time scale, stream cadence."""

from __future__ import annotations

import os
import time

import pytest
import serial

from tc_robot.core.oi import commands as C
from tc_robot.core.oi.stream import StreamParser
from tc_robot.core.profiles import load_profile
from tc_robot.core.tether_proto import TetherParser
from tc_robot.emulator.server import EmulatorServer
from tc_robot.emulator.simulation import FaultPlan, Simulation
from tc_robot.emulator.transport import InMemoryLink
from tc_robot.world import load_world


@pytest.fixture(scope="module")
def world():
    return load_world("small-room")


@pytest.fixture(scope="module")
def profile():
    return load_profile("create2")


def test_stream_cadence_over_ten_emulated_seconds_in_memory(world, profile):
    sim = Simulation(world, profile, seed=0, noise="realistic")
    link = InMemoryLink(sim)
    parser = StreamParser(profile.stream_packets)
    link.write(C.start() + C.safe() + C.stream(list(profile.stream_packets)) + C.drive(200, 300), 0.0123)
    times = []
    while link.now < 10.5:
        t, oi, _ = link.step(10.5)
        times += [t for _ in parser.feed(oi, t)]
    periods = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert len(times) >= 690
    mean = sum(periods) / len(periods)
    assert abs(mean - 0.015) < 0.001
    assert max(abs(p - 0.015) for p in periods) < 1e-6  # in memory the grid is exact
    assert parser.stats.bad_checksums == 0


def test_stream_cadence_through_a_pty_at_time_scale_5(tmp_path, world, profile):
    server = EmulatorServer(world, profile, seed=0, noise="none", time_scale=5.0)
    paths = server.start_in_thread()
    try:
        ser = serial.Serial(paths["oi"], profile.baud, timeout=0.1)
        parser = StreamParser([7, 43, 44])
        ser.write(C.start() + C.stream([7, 43, 44]))
        got = []
        wall0 = time.monotonic()
        while time.monotonic() - wall0 < 2.1:  # ~10 emulated seconds
            data = ser.read(4096)
            got += [time.monotonic() for _ in parser.feed(data)]
        ser.close()
    finally:
        report = server.stop()
    n = len(got)
    mean_emulated = (got[-1] - got[0]) * 5.0 / (n - 1)
    assert n > 600
    assert abs(mean_emulated - 0.015) < 0.001
    assert report["emulator"]["frames_sent"] >= n


def test_tether_pty_sends_reel_lines(tmp_path, world, profile):
    server = EmulatorServer(world, profile, seed=0, noise="none", tether_pty_link=str(tmp_path / "reel"))
    paths = server.start_in_thread()
    try:
        assert os.path.islink(tmp_path / "reel")
        reel = serial.Serial(paths["tether"], profile.tether.baud, timeout=0.1)
        reel.reset_input_buffer()
        parser = TetherParser(profile.tether.bearing_ticks_per_rev)
        readings = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:
            readings += parser.feed(reel.read(4096))
        reel.close()
    finally:
        server.stop()
    assert 15 <= len(readings) <= 30  # 50 Hz
    assert all(r.status == "OK" and r.payout_ticks == 0 for r in readings)
    assert readings[-1].bearing_ticks is None  # at S the cable has no direction
    assert not os.path.exists(tmp_path / "reel")  # the link goes with the server


def test_unplug_removes_the_device_and_replug_restores_the_link(tmp_path, world, profile):
    link = tmp_path / "robot"
    plan = FaultPlan.parse(["unplug:at=0.3,for=0.4"])
    server = EmulatorServer(world, profile, seed=0, noise="none", pty_link=str(link), faults=plan)
    paths = server.start_in_thread()
    try:
        before = os.path.realpath(link)
        ser = serial.Serial(paths["oi"], profile.baud, timeout=0.1)
        ser.write(C.start() + C.sensors(35))
        assert ser.read(1) == b"\x01"
        time.sleep(0.45)
        assert not os.path.lexists(link)
        with pytest.raises(serial.SerialException):
            for _ in range(5):
                ser.write(C.sensors(35))
                ser.read(1)
        ser.close()
        time.sleep(0.45)
        assert os.path.islink(link)
        assert server.oi_port.stats.reopens == 1
        ser = serial.Serial(str(link), profile.baud, timeout=0.2)
        ser.write(C.sensors(35))
        assert ser.read(1) == b"\x01"  # the robot kept its state while unplugged
        ser.close()
        assert before.startswith("/dev/pts/")
    finally:
        server.stop()


def test_flipped_and_dropped_bytes_and_a_stall_reach_the_host(world, profile):
    plan = FaultPlan.parse(["flip:rate=0.002", "drop:at=1.0,count=3", "stall:at=2,for=0.3"])
    sim = Simulation(world, profile, seed=4, noise="none", faults=plan)
    link = InMemoryLink(sim)
    parser = StreamParser(profile.stream_packets)
    link.write(C.start() + C.stream(list(profile.stream_packets)), 0.0)
    times = []
    while link.now < 4.0:
        t, oi, _ = link.step(4.0)
        times += [t for _ in parser.feed(oi, t)]
    st = parser.stats
    assert st.bad_checksums + st.resyncs > 0
    assert sim.fault_stats.flipped > 0 and sim.fault_stats.dropped == 3 and sim.fault_stats.stalled > 0
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert max(gaps) >= 0.3  # the stall
    assert len(times) > 150  # the parser recovers


def test_fault_spec_errors_name_the_problem():
    with pytest.raises(ValueError, match="unknown kind"):
        FaultPlan.parse(["explode:at=1"])
    with pytest.raises(ValueError, match="needs at="):
        FaultPlan.parse(["stall:for=1"])
