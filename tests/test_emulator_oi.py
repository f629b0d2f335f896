"""The emulated Open Interface through a real pseudo-terminal, with pyserial, byte by byte."""

from __future__ import annotations

import os
import termios
import time

import pytest
import serial

from tc_robot.core.oi import commands as C
from tc_robot.core.oi import packets as P
from tc_robot.core.oi.stream import StreamParser
from tc_robot.core.profiles import load_profile
from tc_robot.emulator.oi_machine import Mode
from tc_robot.emulator.server import EmulatorServer
from tc_robot.emulator.simulation import Simulation
from tc_robot.world import load_world

WORLD = "small-room"


@pytest.fixture(scope="module")
def world():
    return load_world(WORLD)


@pytest.fixture(scope="module")
def profile():
    return load_profile("create2")


@pytest.fixture
def robot(tmp_path, world, profile, request):
    scale = getattr(request, "param", 1.0)
    server = EmulatorServer(
        world,
        profile,
        seed=1,
        noise="none",
        pty_link=str(tmp_path / "oi"),
        tether_pty_link=str(tmp_path / "tether"),
        time_scale=scale,
    )
    paths = server.start_in_thread()
    ser = serial.Serial(paths["oi"], profile.baud, timeout=0.3)
    yield server, ser
    ser.close()
    server.stop()


def send(ser: serial.Serial, data: bytes) -> None:
    """One byte per write, as a slow host would send them."""
    for b in data:
        ser.write(bytes((b,)))
        ser.flush()


def query(ser: serial.Serial, pid: int) -> bytes:
    send(ser, C.sensors(pid))
    return ser.read(P.packet_size(pid))


def mode_of(ser) -> int | None:
    data = query(ser, 35)
    return data[0] if data else None


def test_link_points_at_the_slave(robot, tmp_path):
    server, _ = robot
    assert os.path.realpath(tmp_path / "oi") == server.oi_port.path
    assert os.path.realpath(tmp_path / "tether") == server.tether.path


def test_mode_transitions(robot):
    server, ser = robot
    assert mode_of(ser) is None  # Off listens only for Start
    send(ser, C.safe())  # Safe is not reachable from Off
    assert mode_of(ser) is None
    send(ser, C.start())
    assert mode_of(ser) == P.MODE_PASSIVE
    send(ser, C.safe())
    assert mode_of(ser) == P.MODE_SAFE
    send(ser, C.full())
    assert mode_of(ser) == P.MODE_FULL
    send(ser, C.control())
    assert mode_of(ser) == P.MODE_SAFE
    send(ser, C.start())  # Start from any mode goes to Passive
    assert mode_of(ser) == P.MODE_PASSIVE
    send(ser, C.full() + C.stop())
    assert mode_of(ser) is None
    assert server.sim.oi.mode == Mode.OFF


def test_actuators_ignored_in_passive(robot):
    server, ser = robot
    send(ser, C.start())
    ignored = server.sim.oi.stats.ignored
    send(ser, C.drive_direct(200, 150))
    assert query(ser, 41) == P.encode_value(41, 0)
    assert server.sim.oi.stats.ignored == ignored + 1
    send(ser, C.safe() + C.drive_direct(200, 150))
    assert query(ser, 41) == P.encode_value(41, 200)
    assert query(ser, 42) == P.encode_value(42, 150)
    time.sleep(0.3)
    assert server.sim.wheel_speeds[0] > 100
    send(ser, C.drive_direct(0, 0))


def test_drive_radius_reported(robot):
    _, ser = robot
    send(ser, C.start() + C.safe() + C.drive(-200, 500))
    assert query(ser, 39) == P.encode_value(39, -200)
    assert query(ser, 40) == P.encode_value(40, 500)
    # Wheel targets per the spec: v * (r +- b/2) / r.
    assert abs(P.decode_value(41, query(ser, 41)) - (-200 * (500 + 117.5) / 500)) <= 1
    send(ser, C.drive(0, C.STRAIGHT))


def test_safe_drops_to_passive_on_wheel_drop_but_full_does_not(robot):
    server, ser = robot
    send(ser, C.start() + C.full())
    server.inject(f"wheel-drop:at={server.sim_time():.3f},for=0.3")
    time.sleep(0.1)
    assert P.decode_value(7, query(ser, 7)) & (P.DROP_LEFT | P.DROP_RIGHT)
    assert mode_of(ser) == P.MODE_FULL
    time.sleep(0.3)
    send(ser, C.safe() + C.drive_direct(100, 100))
    server.inject(f"wheel-drop:at={server.sim_time():.3f},for=0.3")
    time.sleep(0.1)
    assert mode_of(ser) == P.MODE_PASSIVE
    assert server.sim.stopped_wheels
    assert query(ser, 41) == P.encode_value(41, 0)


def test_safe_drops_to_passive_on_cliff_only_when_driving_forward(robot):
    server, ser = robot
    send(ser, C.start() + C.safe())
    server.inject(f"cliff:at={server.sim_time():.3f},for=0.2")
    time.sleep(0.1)
    assert mode_of(ser) == P.MODE_SAFE  # standing still over a cliff is allowed
    time.sleep(0.2)
    send(ser, C.drive_direct(100, 100))
    server.inject(f"cliff:at={server.sim_time():.3f},for=0.2")
    time.sleep(0.1)
    assert mode_of(ser) == P.MODE_PASSIVE
    assert server.sim.stopped_wheels


def test_short_command_leaves_it_waiting(robot):
    server, ser = robot
    send(ser, C.start())
    send(ser, C.drive_direct(100, 100)[:3])  # 3 of 5 bytes
    send(ser, C.sensors(35))  # completes the Drive Direct instead of being a query
    assert ser.read(1) == b""
    assert server.sim.oi.waiting == 0
    assert mode_of(ser) == P.MODE_PASSIVE  # now the parser is back in step


def test_unknown_opcode_is_ignored_and_counted(robot):
    server, ser = robot
    send(ser, C.start())
    before = server.sim.oi.stats.unknown
    send(ser, bytes((147, 151)))  # Create 1 only opcodes
    assert mode_of(ser) == P.MODE_PASSIVE
    assert server.sim.oi.stats.unknown == before + 2


def test_sensors_and_query_list_reply_raw_bytes(robot):
    _, ser = robot
    send(ser, C.start())
    assert len(query(ser, 100)) == 80
    assert len(query(ser, 6)) == 52
    send(ser, C.query_list([7, 43, 44, 35]))
    data = ser.read(6)
    assert len(data) == 6 and data[5] == P.MODE_PASSIVE
    assert query(ser, 26) == P.encode_value(26, 2696)


def test_stream_pause_resume_and_stop(robot):
    server, ser = robot
    send(ser, C.start() + C.stream([7, 35, 43]))
    parser = StreamParser([7, 35, 43])
    time.sleep(0.3)
    frames = parser.feed(ser.read(ser.in_waiting or 1))
    assert len(frames) >= 10 and parser.stats.bad_checksums == 0
    assert frames[-1].values[35] == P.MODE_PASSIVE
    send(ser, C.pause_resume(False))
    time.sleep(0.05)
    ser.reset_input_buffer()
    time.sleep(0.2)
    assert ser.in_waiting == 0
    send(ser, C.pause_resume(True))
    time.sleep(0.2)
    assert len(parser.feed(ser.read(ser.in_waiting or 1))) >= 5
    send(ser, C.stop())
    time.sleep(0.05)
    ser.reset_input_buffer()
    time.sleep(0.2)
    assert ser.in_waiting == 0
    assert server.sim.oi.mode == Mode.OFF


@pytest.mark.parametrize("robot", [8.0], indirect=True)
def test_reset_prints_a_banner_with_the_firmware_version(robot, profile):
    server, ser = robot
    send(ser, C.start() + C.reset())
    deadline = time.monotonic() + 2.0
    text = b""
    while b"CLEAN" not in text and time.monotonic() < deadline:
        text += ser.read(ser.in_waiting or 1)
    assert b"bl-start" in text
    assert f"r3_robot/tags/release-{profile.firmware_version}".encode() in text
    assert server.sim.oi.mode == Mode.OFF
    assert server.sim.now >= 4.0


def test_baud_change(robot):
    server, ser = robot
    send(ser, C.start() + C.baud(57600))
    ser.baudrate = 57600
    assert mode_of(ser) is None or server.sim.oi.stats.lost_in > 0  # inside the 100 ms settle time
    time.sleep(0.15)
    assert mode_of(ser) == P.MODE_PASSIVE
    assert server.sim.oi.baud == 57600
    speed = termios.tcgetattr(server.oi_port.slave)[4]
    assert speed == termios.B57600


def test_passive_sleeps_after_five_minutes_and_wakes_on_brc(world, profile):
    sim = Simulation(world, profile, seed=0, noise="none")
    sim.receive_oi(C.start() + C.stream([35]), 0.0)
    sim.advance(299.0)
    assert not sim.oi.asleep
    sim.advance(301.0)
    assert sim.oi.asleep
    assert sim.advance(302.0)[0] == b""  # the stream stops with the robot asleep
    sim.receive_oi(C.safe(), 302.0)
    assert sim.oi.mode == Mode.PASSIVE
    sim.wake(303.0)
    sim.receive_oi(C.safe() + C.sensors(35), 303.0)
    assert sim.advance(303.1)[0][-1:] == bytes((P.MODE_SAFE,))


def test_quirks_mode_off_by_one_and_angle_bug(world, profile):
    quirks = {"mode_off_by_one": True, "angle_bug": True}
    sim = Simulation(world, profile, seed=0, noise="none", quirks=quirks)
    sim.receive_oi(C.start() + C.safe() + C.drive_direct(100, -100), 0.0)
    sim.advance(2.0)
    sim.receive_oi(C.drive_direct(0, 0) + C.sensors(35) + C.sensors(20), 2.0)
    out, _ = sim.advance(2.001)
    assert out[0] == P.MODE_SAFE + 1
    reported = P.decode_value(20, out[1:3])
    left, right = sim.oi.encoder_counts
    true_deg = (right - left) * profile.metres_per_count / profile.wheel_base_m * 180 / 3.141592653589793
    assert abs(reported - true_deg * 0.324056) <= 1.0


def test_create1_ir_none_and_no_reset(world):
    c1 = load_profile("create1")
    sim = Simulation(world, c1, seed=0, noise="none")
    sim.receive_oi(C.start() + C.reset() + C.sensors(17), 0.0)
    out, _ = sim.advance(0.1)
    assert out == bytes((255,))  # Create 1: 255 = no IR byte; Reset is not a Create 1 opcode
    assert sim.oi.stats.unknown == 1


@pytest.mark.parametrize(
    "ids",
    [
        None,  # the profile's stream
        (6,),
        (0, 101),
        (100,),
        (7, 7, 46),  # a member twice: read once
        (0, 9),
        (19, 20, 27, 28, 29, 30, 31, 46, 47, 48, 49, 50, 51),
    ],
)
def test_stream_frame_is_the_reference_encoding(world, profile, ids):
    """The generated frame encoder gives encode_stream_frame's bytes, reading values in its order."""
    from tc_robot.core.oi.stream import encode_stream_frame

    ids = tuple(profile.stream_packets) if ids is None else ids
    fast, ref = (Simulation(world, profile, seed=3, noise="realistic") for _ in range(2))
    for sim in (fast, ref):
        sim.receive_oi(C.start() + C.safe() + C.stream(list(ids)) + C.drive_direct(200, 150), 0.0)
    t = 0.0
    for _ in range(150):  # towards a wall: light bumper signals with noise, odometry deltas
        t += 0.015
        fast.physics.steps += 1
        ref.physics.steps += 1
        ref_frame = encode_stream_frame(ids, ref.oi._values(P.expand(ids)))
        assert fast.oi.frame() == ref_frame
        fast.advance(t)
        ref.advance(t)


def test_stream_frame_value_out_of_range_names_the_packet(world, profile):
    sim = Simulation(world, profile, seed=0, noise="none")
    sim.receive_oi(C.start() + C.stream([7, 22, 45]), 0.0)
    sim.physics._getters[22] = lambda: 70000  # more than 2 unsigned bytes hold
    with pytest.raises(ValueError, match="packet 22"):
        sim.advance(0.1)
