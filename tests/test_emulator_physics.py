"""Physics, sensors and noise of the emulated Create, on the in-memory link (virtual clock)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from tc_robot.bench.emulator import drive_to, stop
from tc_robot.core.oi import commands as C
from tc_robot.core.oi import packets as P
from tc_robot.core.oi.odometry import encoder_delta
from tc_robot.core.oi.stream import StreamParser
from tc_robot.core.profiles import body_diameter, load_profile
from tc_robot.emulator import physics as PH
from tc_robot.emulator.noise import NoiseModel
from tc_robot.emulator.oi_machine import Mode
from tc_robot.emulator.simulation import Simulation
from tc_robot.emulator.transport import InMemoryLink
from tc_robot.world import load_world
from tc_robot.world.model import World, grid_for


@pytest.fixture(scope="module")
def profile():
    return load_profile("create2")


@pytest.fixture(scope="module")
def room():
    return load_world("empty-room")


def box_world(drops=(), L=20.0) -> World:
    boundary = ((0.0, 0.0), (4.08, 0.0), (4.08, 2.72), (0.0, 2.72))
    base = (0.51, 1.19)
    origin, cols, rows = grid_for(base, 0.34, boundary)
    return World("box", 0.34, L, base, boundary, (), tuple(drops), origin, cols, rows)


def read(sim, t, pid):
    sim.receive_oi(C.sensors(pid), t)
    out, _ = sim.advance(t + 0.001)
    return P.decode_value(pid, out[-P.packet_size(pid) :])


def encoders(sim, t):
    return read(sim, t, 43), read(sim, t + 0.002, 44)


def drive_straight(sim, t, metres, speed=250):
    x0, y0, _ = sim.truth
    sim.receive_oi(C.drive_direct(speed, speed), t)
    end = t + 3 * metres / (speed / 1000)
    while math.dist(sim.truth[:2], (x0, y0)) < metres - 0.002 * speed / 100 and t < end:
        t += 0.005
        sim.advance(t)
    return stop(sim, t)


def test_drive_one_metre_reads_one_metre_without_noise(room, profile):
    sim = Simulation(room, profile, seed=0, noise="none")
    sim.receive_oi(C.start() + C.safe(), 0.0)
    l0, r0 = encoders(sim, 0.01)
    t = drive_straight(sim, 0.1, 1.0)
    l1, r1 = encoders(sim, t)
    true = math.dist(sim.truth[:2], room.base)
    mpc = profile.metres_per_count
    for d in (encoder_delta(l1, l0), encoder_delta(r1, r0)):
        assert abs(d * mpc - true) <= 2 * mpc  # whole counts only
    assert 1.0 <= true < 1.05  # plus the ramp-down after the stop
    assert abs(sim.truth[2]) < 1e-9 and abs(sim.truth[1] - room.base[1]) < 1e-9


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_drive_one_metre_with_realistic_noise_is_within_its_bounds(room, profile, seed):
    sim = Simulation(room, profile, seed=seed, noise="realistic", start_pose=(1.0, 1.5, 0.0))
    sim.receive_oi(C.start() + C.safe(), 0.0)
    l0, r0 = encoders(sim, 0.01)
    t = drive_straight(sim, 0.1, 1.0)
    l1, r1 = encoders(sim, t)
    enc = (encoder_delta(l1, l0) + encoder_delta(r1, r0)) / 2 * profile.metres_per_count
    true = math.dist(sim.truth[:2], (1.0, 1.5))
    # The noise model: ~1% scale error, a 1 mm/sqrt(m) slip walk; 4 sigma is 4%.
    assert abs(enc - true) / true < 0.04
    assert abs(enc - true) > 1e-4  # the noise does act on the true motion
    assert abs(sim.truth[2]) < math.radians(3)


def test_same_seed_same_bytes_other_seed_other_bytes(room, profile):
    def run(seed):
        sim = Simulation(room, profile, seed=seed, noise="realistic")
        link = InMemoryLink(sim)
        link.write(C.start() + C.safe() + C.stream(list(profile.stream_packets)) + C.drive(200, 400), 0.0)
        out = b""
        while link.now < 3.0:
            _, oi, teth = link.step(3.0)
            out += oi + teth
        return out

    a, b, c = run(5), run(5), run(6)
    assert a == b and a != c


def test_acceleration_is_limited(room, profile):
    sim = Simulation(room, profile, seed=0, noise="none")
    sim.receive_oi(C.start() + C.safe() + C.drive_direct(500, 500), 0.0)
    sim.advance(0.1)
    assert 80 <= sim.wheel_speeds[0] <= 120  # 1 m/s^2
    sim.advance(0.7)
    assert sim.wheel_speeds == (500.0, 500.0)


def test_drive_spin_turns_in_place(room, profile):
    sim = Simulation(room, profile, seed=0, noise="none", start_pose=(1.5, 1.5, 0.0))
    sim.receive_oi(C.start() + C.safe() + C.drive(100, C.SPIN_CCW), 0.0)
    sim.advance(2.0)
    x, y, th = sim.truth
    assert math.dist((x, y), (1.5, 1.5)) < 1e-9
    assert th > 0.5


def test_collision_stops_at_contact_with_bumps_and_stasis(profile):
    world = box_world()
    sim = Simulation(world, profile, seed=0, noise="none", start_pose=(3.0, 1.19, 0.0))
    link = InMemoryLink(sim)
    parser = StreamParser([7, 43, 58])
    link.write(C.start() + C.safe() + C.stream([7, 43, 58]) + C.drive_direct(300, 300), 0.0)
    frames = []
    while link.now < 6.0:
        t, oi, _ = link.step(6.0)
        frames += parser.feed(oi, t)
    r = sim.physics.radius
    gap = world.boundary[1][0] - sim.truth[0]
    assert r - 1e-9 <= gap <= r + 0.002  # stopped at contact, never inside the wall
    last = frames[-1].values
    assert last[7] & (P.BUMP_LEFT | P.BUMP_RIGHT) == P.BUMP_LEFT | P.BUMP_RIGHT  # head on: both
    assert last[58] & P.STASIS_TOGGLING == 0
    assert frames[-1].values[43] == frames[-10].values[43]  # stalled wheels do not count
    assert sim.report()["collisions"] == 1
    # Backing off clears the bumper.
    link.write(C.drive_direct(-100, -100))
    sim.advance(7.0)
    assert read(sim, 7.0, 7) & 3 == 0


def test_pressed_against_a_wall_the_body_still_turns_and_the_encoders_count_the_turn(profile):
    # Touching the east wall, facing 80 degrees, a turn on the spot with a hair of forward motion
    # (anticlockwise, the right wheel 2 mm/s faster): the wall holds the body but the turn goes on (a disc
    # turning never comes closer to a wall). Cutting the turn with the translation wedged the
    # robot for good.
    world = box_world()
    r = 0.5 * body_diameter(profile, world.cell_size)
    x0 = world.boundary[1][0] - r
    sim = Simulation(world, profile, seed=0, noise="none", start_pose=(x0, 1.19, math.radians(80)))
    sim.receive_oi(C.start() + C.safe(), 0.0)
    l0, r0 = encoders(sim, 0.01)
    sim.receive_oi(C.drive_direct(101, -99), 0.05)
    sim.advance(2.0)
    sim.receive_oi(C.drive_direct(0, 0), 2.0)
    sim.advance(3.0)
    x, y, th = sim.truth
    assert world.boundary[1][0] - x >= r - 1e-9  # never into the wall
    turned = th - math.radians(80)
    assert turned > 1.0  # about a radian and a half anticlockwise
    l1, r1 = encoders(sim, 3.01)
    mpc = profile.metres_per_count
    odo_turn = (encoder_delta(r1, r0) - encoder_delta(l1, l0)) * mpc / profile.wheel_base_m
    assert odo_turn == pytest.approx(turned, abs=0.02)  # what the encoders say it turned


def test_contact_on_the_left_presses_the_left_bumper(profile):
    world = box_world()
    sim = Simulation(world, profile, seed=0, noise="none", start_pose=(2.0, 2.3, math.radians(45)))
    sim.receive_oi(C.start() + C.safe() + C.drive_direct(200, 200), 0.0)
    sim.advance(4.0)
    assert world.boundary[2][1] - sim.truth[1] >= sim.physics.radius - 1e-9
    assert read(sim, 4.0, 7) & 3 == P.BUMP_LEFT


def test_light_bumper_signal_rises_towards_a_wall(profile):
    world = box_world()
    sim = Simulation(world, profile, seed=0, noise="none", start_pose=(3.3, 1.19, 0.0))
    sim.receive_oi(C.start() + C.safe(), 0.0)
    far = read(sim, 0.01, 48)
    sim.receive_oi(C.drive_direct(100, 100), 0.02)
    t = 0.02
    while world.boundary[1][0] - sim.truth[0] - sim.physics.radius > 0.02:
        t += 0.015
        sim.advance(t)
    t = stop(sim, t)
    near = read(sim, t, 48)
    assert near > far and near > 2000
    assert read(sim, t + 0.01, 45) & (P.LIGHT_BUMP_CENTER_LEFT | P.LIGHT_BUMP_CENTER_RIGHT)


def test_cliff_in_safe_mode_stops_before_the_drop_full_mode_falls(profile):
    drop = ((2.5, 0.0), (4.08, 0.0), (4.08, 2.72), (2.5, 2.72))
    world = box_world(drops=[drop])
    sim = Simulation(world, profile, seed=0, noise="none", start_pose=(1.5, 1.19, 0.0))
    sim.receive_oi(C.start() + C.safe() + C.drive_direct(300, 300), 0.0)
    sim.advance(6.0)
    assert sim.oi.mode == Mode.PASSIVE and sim.stopped_wheels
    assert sim.truth[0] < 2.5  # the centre never got over the edge
    assert read(sim, 6.0, 9) or read(sim, 6.01, 10)
    sim.receive_oi(C.full() + C.drive_direct(300, 300), 6.1)
    sim.advance(9.0)
    assert read(sim, 9.0, 7) & (P.DROP_LEFT | P.DROP_RIGHT) == P.DROP_LEFT | P.DROP_RIGHT
    assert sim.oi.mode == Mode.FULL


def test_battery_drains_faster_when_driving(room, profile):
    sim = Simulation(room, profile, seed=0, noise="none")
    sim.receive_oi(C.start() + C.safe(), 0.0)
    idle = read(sim, 0.01, 23)
    sim.receive_oi(C.drive(300, C.SPIN_CW), 0.02)
    sim.advance(60.0)
    assert read(sim, 60.0, 23) < idle < 0
    assert read(sim, 60.01, 25) < 2500


def test_encoders_wrap_at_16_bits(room, profile):
    sim = Simulation(room, profile, seed=0, noise="none")
    sim.oi._enc_left = sim.oi._enc_right = 32760.0
    sim.receive_oi(C.start() + C.safe() + C.drive_direct(100, 100), 0.0)
    before = read(sim, 0.001, 43)
    sim.advance(1.0)
    after = read(sim, 1.0, 43)
    assert before == 32760 and after < 0
    assert encoder_delta(after, before) > 100


def test_odometry_drift_over_a_long_run_is_paper_sized(room, profile):
    """Dead reckoning from the streamed encoders over ~50 m drifts by cm to tens of cm."""
    errors = []
    for seed in (11, 12):
        sim = Simulation(room, profile, seed=seed, noise="realistic", start_pose=(0.51, 0.51, 0.0))
        parser = StreamParser([43, 44])
        odo = {"x": 0.51, "y": 0.51, "th": 0.0, "prev": None, "path": 0.0}

        def integrate(oi, _teth, t, parser=parser, odo=odo):
            for f in parser.feed(oi, t):
                enc = (f.values[43], f.values[44])
                if odo["prev"] is not None:
                    dl = encoder_delta(enc[0], odo["prev"][0]) * profile.metres_per_count
                    dr = encoder_delta(enc[1], odo["prev"][1]) * profile.metres_per_count
                    d, dth = (dl + dr) / 2, (dr - dl) / profile.wheel_base_m
                    mid = odo["th"] + dth / 2
                    odo["x"] += d * math.cos(mid)
                    odo["y"] += d * math.sin(mid)
                    odo["th"] += dth
                    odo["path"] += abs(d)
                odo["prev"] = enc

        sim.receive_oi(C.start() + C.safe() + C.stream([43, 44]), 0.0)
        t = 0.05
        for target in [(3.2, 0.51), (3.2, 2.5), (0.51, 2.5), (0.51, 0.51)] * 5:
            t = drive_to(sim, target, t, on_output=integrate)
        errors.append(math.dist((odo["x"], odo["y"]), sim.truth[:2]))
        assert odo["path"] > 45
    assert all(0.01 < e < 1.0 for e in errors), errors


# ---- the fast paths compute what the plain definitions do ----------------------------------------


def _prepared(segs):
    return [
        (ax, ay, bx - ax, by - ay, min(ax, bx), max(ax, bx), min(ay, by), max(ay, by))
        for ax, ay, bx, by in segs
    ]


def _random_case(rng):
    segs = []
    for _ in range(rng.randint(1, 5)):
        kind = rng.random()
        if kind < 0.2:
            x0 = rng.uniform(-1, 1)
            segs.append((x0, rng.uniform(-1, 1), x0, rng.uniform(-1, 1)))
        elif kind < 0.4:
            y0 = rng.uniform(-1, 1)
            segs.append((rng.uniform(-1, 1), y0, rng.uniform(-1, 1), y0))
        else:
            segs.append(tuple(rng.uniform(-1, 1) for _ in range(4)))
    x, y = rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)
    where = rng.random()
    s0 = rng.choice(segs)
    if where < 0.1:  # on an end of a segment
        x, y = s0[0], s0[1]
    elif where < 0.2:  # on a segment
        f = rng.random()
        x, y = s0[0] + f * (s0[2] - s0[0]), s0[1] + f * (s0[3] - s0[1])
    elif where < 0.3:  # on the line through a segment, beyond its end
        f = rng.uniform(1, 2)
        x, y = s0[0] + f * (s0[2] - s0[0]), s0[1] + f * (s0[3] - s0[1])
    theta = rng.uniform(-4, 4)
    if rng.random() < 0.25:  # one ray aimed exactly at an end
        end = rng.choice(((s0[0], s0[1]), (s0[2], s0[3])))
        theta = math.atan2(end[1] - y, end[0] - x) - rng.choice(PH.RAY_ANGLES)
    return segs, x, y, theta, rng.choice((0.3945, 0.8, 3.0))


def test_ray_fan_gives_what_ray_hit_gives():
    rng = random.Random(7)
    fan = PH.RayFan(PH.RAY_ANGLES)
    for _ in range(20000):
        segs, x, y, theta, max_range = _random_case(rng)
        got = fan.cast(x, y, theta, _prepared(segs), max_range)
        for g, a in zip(got, PH.RAY_ANGLES, strict=True):
            want = PH.ray_hit(x, y, theta + a, segs, max_range)
            if g != want:
                # The one difference: with the point (to rounding) on the line through a segment
                # and a ray along it, ray_hit can report a hit on that segment nearer than the
                # segment is; RayFan does not. Without such segments the two agree.
                real = [
                    sg
                    for sg in segs
                    if PH.ray_hit(x, y, theta + a, [sg], math.inf)
                    >= PH.nearest_on_segments(x, y, [sg])[0] - 1e-9
                ]
                assert len(real) < len(segs), (segs, x, y, theta, max_range)
                assert g == PH.ray_hit(x, y, theta + a, real, max_range)


def test_sensor_geometry_matches_brute_force_over_every_wall(profile):
    world = load_world("cluttered")
    sim = Simulation(world, profile, seed=0, noise="none")
    ph = sim.physics
    segs = PH.SegmentIndex(world.walls()).segments
    rng = random.Random(3)
    r = ph.radius
    free = [
        (x, y) for x, y in (world.cell_center(c) for c in zip(*np.nonzero(world.free_cells()), strict=True))
    ]
    for _ in range(300):
        x, y = rng.choice(free)
        theta = rng.uniform(-math.pi, math.pi)
        for _ in range(8):  # small moves: the near-wall lookup is reused within its slack
            x += rng.uniform(-0.008, 0.008)
            y += rng.uniform(-0.008, 0.008)
            theta += rng.uniform(-0.1, 0.1)
            ph.x, ph.y, ph.theta = x, y, theta
            ph.steps += 1
            want = tuple(PH.ray_hit(x, y, theta + a, segs, r + PH.LIGHT_RANGE_M) - r for a in PH.RAY_ANGLES)
            assert ph.gaps() == want
            d = min(PH.nearest_on_segments(x, y, segs)[0], ph.search_m)
            assert min(PH.nearest_on_segments(x, y, ph._near())[0], ph.search_m) == d


def test_analog_many_draws_as_analog_does():
    values = [0.0, 12.5, 4100.0, -3.0, 0.0, 800.2, 2.0]
    for mode in ("none", "realistic"):
        a, b = NoiseModel.make(mode, 5), NoiseModel.make(mode, 5)
        for _ in range(700):  # across refills of the block of normals
            assert a.analog_many(values) == [b.analog(v) for v in values]
            assert a.analog_many(values, 1023) == [b.analog(v, 1023) for v in values]
        assert a.analog(100.0) == b.analog(100.0)
