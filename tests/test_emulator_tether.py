"""The true tether through the emulator: wrap and unwrap, the reel's lines, L, crossings."""

from __future__ import annotations

import math

import pytest

from tc_robot.bench.emulator import drive_to
from tc_robot.core.oi import commands as C
from tc_robot.core.profiles import load_profile
from tc_robot.core.tether_proto import TetherParser
from tc_robot.emulator.simulation import Simulation
from tc_robot.world.model import World, grid_for

D = 0.34
BOX = ((1.36, 1.02), (2.04, 1.02), (2.04, 1.70), (1.36, 1.70))
S = (0.51, 1.19)


def box_world(L: float) -> World:
    boundary = ((0.0, 0.0), (4.08, 0.0), (4.08, 2.72), (0.0, 2.72))
    origin, cols, rows = grid_for(S, D, boundary)
    return World("tether-box", D, L, S, boundary, (BOX,), (), origin, cols, rows)


@pytest.fixture(scope="module")
def profile():
    return load_profile("create2")


class Host:
    """Collects the reel's lines as the daemon would parse them."""

    def __init__(self, profile):
        self.parser = TetherParser(profile.tether.bearing_ticks_per_rev)
        self.readings = []
        self.max_points = 0

    def __call__(self, _oi, teth, t, sim=None):
        self.readings += self.parser.feed(teth, t)


def go(sim, host, targets, t):
    for target in targets:

        def out(oi, teth, now):
            host(oi, teth, now)
            host.max_points = max(host.max_points, len(sim.tether.points()))

        t = drive_to(sim, target, t, on_output=out)
    return t


def test_cable_wraps_the_box_and_unwraps_on_the_way_back(profile):
    sim = Simulation(box_world(20.0), profile, seed=0, noise="none")
    host = Host(profile)
    sim.receive_oi(C.start() + C.safe(), 0.0)
    t = go(sim, host, [(1.0, 0.51), (2.72, 0.51), (2.72, 2.21)], 0.05)
    pts = sim.tether.points()
    assert len(pts) == 4  # S, two corners of the box's bottom edge, the robot
    assert math.dist(pts[1], BOX[0]) < 1e-9 and math.dist(pts[2], BOX[1]) < 1e-9
    wrapped = sim.tether.length()
    direct = math.dist(S, sim.truth[:2])
    assert wrapped > direct + 0.05
    # The reel reports the wrapped length (noise none: exact to a tick).
    last = host.readings[-1]
    assert last.status == "OK"
    tpm = profile.tether.ticks_per_metre
    assert abs(last.payout_ticks / tpm - wrapped) <= 1.0 / tpm
    # Bearing: towards the last anchor, relative to the heading.
    ax, ay = pts[-2]
    x, y, th = sim.truth
    expect = (math.atan2(ay - y, ax - x) - th) % (2 * math.pi) / (2 * math.pi) * 4096
    assert min(abs(last.bearing_ticks - expect), 4096 - abs(last.bearing_ticks - expect)) <= 1.5
    # Back the same way: the cable unwraps and is reeled in.
    t = go(sim, host, [(2.72, 0.51), (1.0, 0.51), S], t)
    assert len(sim.tether.points()) == 2
    assert sim.tether.length() < 0.02
    assert host.readings[-1].payout_ticks < 0.02 * profile.tether.ticks_per_metre
    rep = sim.report()
    assert rep["cable_crossings"] == 0  # retreating along the cable is not a crossing
    assert rep["returned_to_base"]
    # 50 Hz, no gaps.
    seqs = [r.seq for r in host.readings]
    assert seqs == list(range(len(seqs)))
    assert abs(len(seqs) / sim.now - profile.tether.rate_hz) < 0.5


def test_driving_over_the_cable_is_a_crossing(profile):
    sim = Simulation(box_world(20.0), profile, seed=0, noise="none")
    host = Host(profile)
    sim.receive_oi(C.start() + C.safe(), 0.0)
    t = go(sim, host, [(1.0, 0.51), (2.72, 0.51), (2.72, 2.21), (1.0, 2.21)], 0.05)
    assert sim.report()["cable_crossings"] == 0
    go(sim, host, [(1.0, 0.3)], t)  # down across the segment S -> box corner
    assert sim.report()["cable_crossings"] == 1


def test_robot_is_held_at_L_and_the_reel_reports_over(profile):
    L = 3 * D
    sim = Simulation(box_world(L), profile, seed=0, noise="none")
    host = Host(profile)
    sim.receive_oi(C.start() + C.safe(), 0.0)
    t = drive_to(sim, (S[0], 0.3), 0.05, on_output=host)  # away from the box first
    t = drive_to(sim, (2.5, 0.3), t, timeout=10.0, on_output=host)  # further than L allows
    assert sim.tether.length() <= L + 1e-9
    assert L - sim.tether.length() < 0.01  # it got to L
    assert sim.truth[0] < 2.5 - 0.5
    statuses = [r.status for r in host.readings]
    assert "OVER" in statuses
    assert max(r.payout_ticks for r in host.readings) <= round(L * profile.tether.ticks_per_metre) + 1
    rep = sim.report()
    assert rep["over_tension_events"] >= 1
    assert rep["max_payout_m"] <= L + 1e-9
    # Turning back releases it.
    host.readings.clear()
    drive_to(sim, S, t, on_output=host)
    assert host.readings[-1].status == "OK"


def test_reel_noise_is_seeded_and_small(profile):
    world = box_world(20.0)

    def payouts(seed):
        sim = Simulation(world, profile, seed=seed, noise="realistic", start_pose=(1.0, 0.51, 0.0))
        parser = TetherParser(4096)
        _, teth = sim.advance(2.0)
        return [r.payout_ticks for r in parser.feed(teth)], sim.tether.length()

    a, true = payouts(3)
    b, _ = payouts(3)
    assert a == b and len(a) == 100
    errs = [p / profile.tether.ticks_per_metre - true for p in a]
    assert 0.0005 < max(abs(e) for e in errs) < 0.01  # ~2 mm sigma
