"""The referee: accessible cells against hand counts, crossings, tension, return to base, coverage."""

from __future__ import annotations

import json
import math
import textwrap

import numpy as np
import pytest

from tc_robot.emulator.referee import Referee, accessible_cells
from tc_robot.world import load_world

KEYS = {
    "world",
    "accessible_cells",
    "visited_cells",
    "coverage",
    "area_coverage",
    "path_length_m",
    "lower_bound_m",
    "ratio",
    "cable_crossings",
    "max_payout_m",
    "cable_length_m",
    "over_tension_events",
    "collisions",
    "returned_to_base",
    "sim_time_s",
}


def grid_world(tmp_path, grid: str, length: float, d: float = 1.0):
    p = tmp_path / "w.toml"
    p.write_text(
        f'cell_size = {d}\ncable_length = {length}\ngrid = """\n{textwrap.dedent(grid).strip()}\n"""\n'
    )
    return load_world(p)


def cells(mask: np.ndarray) -> set[tuple[int, int]]:
    return {(int(c), int(r)) for c, r in zip(*np.nonzero(mask), strict=True)}


# ---------------------------------------------------------------- accessible cells


def test_open_floor_euclidean_not_manhattan(tmp_path):
    # D = 1, S at the centre of cell (0, 0), L = 2.9. Distances from S to cell centres are
    # sqrt(c^2 + r^2) on an open floor:
    #   r=3: 3.00 3.16 3.61 4.24       all > 2.9
    #   r=2: 2.00 2.24 2.83 3.61       (0,2) (1,2) (2,2) in
    #   r=1: 1.00 1.41 2.24 3.16       (0,1) (1,1) (2,1) in
    #   r=0: 0    1.00 2.00 3.00       (0,0) (1,0) (2,0) in
    # -> 9 cells. A Manhattan (4-step) limit would give only 6: (2,2) has 4 steps > 2.9, yet it is
    # at 2.83 in a straight line.
    w = grid_world(tmp_path, "....\n....\n....\nS...", 2.9)
    acc = accessible_cells(w)
    assert cells(acc) == {(c, r) for c in range(3) for r in range(3)}
    assert Referee(w).report(0.0)["accessible_cells"] == 9


def test_geodesic_goes_around_an_obstacle_corner(tmp_path):
    # D = 1, the obstacle covers x in [0, 2], y in [1, 2]:
    #   r=2: . . .
    #   r=1: # # .
    #   r=0: S . .
    # Shortest paths from S = (0.5, 0.5) wrap the obstacle corners (2, 1) and (2, 2):
    #   (2,1): sqrt(2.5) + sqrt(0.5)           = 2.288
    #   (2,2): sqrt(2.5) + sqrt(2.5)           = 3.162
    #   (1,2): sqrt(2.5) + 1 + sqrt(0.5)       = 3.288
    #   (0,2): sqrt(2.5) + 1 + sqrt(2.5)       = 4.162
    # With L = 3.2: {(0,0), (1,0), (2,0), (2,1), (2,2)} = 5. A Manhattan limit would drop (2,2)
    # (4 steps) and a straight-line limit would wrongly add (0,2) (2.0) and (1,2) (2.24).
    grid = "...\n##.\nS.."
    assert cells(accessible_cells(grid_world(tmp_path, grid, 3.2))) == {
        (0, 0),
        (1, 0),
        (2, 0),
        (2, 1),
        (2, 2),
    }
    assert int(accessible_cells(grid_world(tmp_path, grid, 4.1)).sum()) == 6  # (0,2) still out
    assert int(accessible_cells(grid_world(tmp_path, grid, 4.2)).sum()) == 7  # everything free


def test_connected_through_free_cells_only(tmp_path):
    #   r=1: # . # .
    #   r=0: S # . #
    # Free: S, (1,1), (3,1), (2,0). (1,1) touches S's cell only at a corner (not 4-connected) although
    # it is 1.41 away; (2,0) and (3,1) are cut off too. Only S itself is accessible.
    w = grid_world(tmp_path, "#.#.\nS#.#", 10.0)
    assert int(w.free_cells().sum()) == 4
    assert cells(accessible_cells(w)) == {(0, 0)}


def test_small_room_everything_in_reach():
    # 9x6 cells, one 2x2 box, L = 12D; the farthest centre is < sqrt(8^2 + 5^2) + small detour < 10 D.
    w = load_world("small-room")
    assert int(accessible_cells(w).sum()) == int(w.free_cells().sum()) == 50


# ---------------------------------------------------------------- motion, coverage, path


def test_visited_cells_include_those_passed_mid_segment(tmp_path):
    w = grid_world(tmp_path, "....\n....\nS...", 10.0)
    ref = Referee(w)
    # one long straight move: S -> centre of (3, 0), then a diagonal (3,0) -> (2,2) centre
    ref.on_motion(1.0, (0.5, 0.5), (3.5, 0.5), None)
    ref.on_motion(2.0, (3.5, 0.5), (2.5, 2.5), None)
    # the diagonal passes (3,0) -> (3,1) -> (2,1) -> (2,2): x = 3 is crossed at y = 1.5 (inside row 1)
    assert cells(ref.entered) == {(0, 0), (1, 0), (2, 0), (3, 0), (3, 1), (2, 1), (2, 2)}
    rep = ref.report(2.0, (2.5, 2.5, 0.0), 0.0)
    assert rep["visited_cells"] == 7 and rep["accessible_cells"] == 12
    assert rep["coverage"] == pytest.approx(7 / 12)
    assert rep["path_length_m"] == pytest.approx(3 + math.sqrt(5))
    assert rep["lower_bound_m"] == pytest.approx(12.0)
    assert rep["ratio"] == pytest.approx((3 + math.sqrt(5)) / 12)


def test_area_coverage_of_a_corridor(tmp_path):
    # A 4x1 corridor, robot diameter D = 1, driven centre to centre in 1 cm steps: the swept capsule
    # covers 3 x 1 + pi/4 of the 4 m^2 (the two outer corners of each end cell stay unswept).
    w = grid_world(tmp_path, "S...", 10.0)
    ref = Referee(w)
    xs = np.linspace(0.5, 3.5, 301)
    for i in range(300):
        ref.on_motion(i * 0.01, (xs[i], 0.5), (xs[i + 1], 0.5), None)
    rep = ref.report(3.0, (3.5, 0.5, 0.0), 0.0)
    assert rep["area_coverage"] == pytest.approx((3 + math.pi / 4) / 4, abs=0.01)
    assert rep["visited_cells"] == 4 and rep["coverage"] == 1.0
    # a smaller robot sweeps less
    small = Referee(w, robot_diameter=0.5)
    small.on_motion(0.0, (0.5, 0.5), (3.5, 0.5), None)
    assert small.report(1.0)["area_coverage"] == pytest.approx((3 * 0.5 + math.pi / 16) / 4, abs=0.01)


def test_report_is_plain_json(tmp_path):
    w = grid_world(tmp_path, "S.", 1.0)
    ref = Referee(w)
    ref.on_motion(0.5, (0.5, 0.5), (1.5, 0.5), None)
    rep = ref.report(0.5, (1.5, 0.5, 0.0), 1.0)
    assert set(rep) == KEYS and rep["world"] == w.name
    assert json.loads(json.dumps(rep)) == rep
    for k, v in rep.items():
        assert type(v) in (int, float, bool, str), k
    assert rep["cable_length_m"] == 1.0 and rep["sim_time_s"] == 0.5


# ---------------------------------------------------------------- crossings


class HandCable:
    """A fixed polyline cable; crossing() is True when a-b meets any segment but the attached (last) one."""

    def __init__(self, points):
        self.pts = points

    def crossing(self, a, b) -> bool:
        return any(_meet(a, b, p, q) for p, q in zip(self.pts[:-2], self.pts[1:-1], strict=True))


def _meet(a, b, c, d) -> bool:
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return min(o1, o2) <= 0 <= max(o1, o2) and min(o3, o4) <= 0 <= max(o3, o4)


def test_crossings_count_events_not_steps(tmp_path):
    w = grid_world(tmp_path, "....\n....\n....\nS...", 10.0)
    # The cable runs S -> (2, 0.5) -> (2, 3) -> robot: its first two segments can be stepped over.
    cable = HandCable([(0.5, 0.5), (2.0, 0.5), (2.0, 3.0), (3.5, 3.5)])
    ref = Referee(w)
    # 1 cm steps from x = 1.5 to 2.5 at y = 2: one crossing of the vertical segment x = 2 (the step
    # that ends exactly on it and the next one both meet it - still one event)
    xs = np.round(np.arange(1.5, 2.505, 0.01), 6)
    for a, b in zip(xs[:-1], xs[1:], strict=True):
        ref.on_motion(0.0, (a, 2.0), (b, 2.0), cable)
    assert ref.cable_crossings == 1
    # walking along beside the cable (x = 2.5, upwards) crosses nothing
    for y in np.arange(2.0, 2.9, 0.01):
        ref.on_motion(0.0, (2.5, y), (2.5, y + 0.01), cable)
    assert ref.cable_crossings == 1
    # back over it: a second event
    for a, b in zip(xs[::-1][:-1], xs[::-1][1:], strict=True):
        ref.on_motion(0.0, (a, 2.9), (b, 2.9), cable)
    assert ref.cable_crossings == 2
    # cell-sized moves (the ideal simulation) over the cable twice in a row are two events
    ref.on_motion(0.0, (1.5, 1.5), (2.5, 1.5), cable)
    ref.on_motion(0.0, (2.5, 1.5), (1.5, 1.5), cable)
    assert ref.cable_crossings == 4
    # a move along the attached segment (retracting) is not a crossing
    ref.on_motion(0.0, (3.5, 3.5), (2.5, 3.2), cable)
    assert ref.report(1.0)["cable_crossings"] == 4


# ---------------------------------------------------------------- tether, collisions, return


def test_over_tension_rising_edges_and_max_payout(tmp_path):
    ref = Referee(grid_world(tmp_path, "S.", 1.0))
    for i, (payout, over) in enumerate(
        [(0.2, False), (0.9, True), (1.0, True), (0.8, False), (1.0, True), (0.3, False), (0.3, False)]
    ):
        ref.on_tether(i * 0.02, payout, over)
    rep = ref.report(1.0)
    assert rep["over_tension_events"] == 2
    assert rep["max_payout_m"] == 1.0


def test_collisions_debounced(tmp_path):
    ref = Referee(grid_world(tmp_path, "S.", 1.0))
    for t in np.arange(0.0, 0.5, 0.015):  # one long contact reported every step
        ref.on_collision(float(t))
    ref.on_collision(2.0)
    ref.on_collision()  # caller-counted edge without a time
    assert ref.report(3.0)["collisions"] == 3


@pytest.mark.parametrize(
    ("pose", "payout", "back"),
    [
        ((0.5, 0.5, 1.0), 0.0, True),
        ((0.5 + 0.49, 0.5, 0.0), 0.04, True),  # within D/2 and under 5 cm
        ((0.5, 0.5 + 0.51, 0.0), 0.0, False),  # more than D/2 away
        ((0.5, 0.5, 0.0), 0.05, False),  # cable not retracted
    ],
)
def test_returned_to_base(tmp_path, pose, payout, back):
    ref = Referee(grid_world(tmp_path, "S..", 3.0))
    ref.on_motion(0.0, (0.5, 0.5), (2.5, 0.5), None)
    ref.on_motion(1.0, (2.5, 0.5), pose[:2], None)
    assert ref.report(1.0, pose, payout)["returned_to_base"] is back


def test_pose_stream_interface(tmp_path):
    ref = Referee(grid_world(tmp_path, "S..", 3.0))
    ref.on_true_pose(0.0, 0.5, 0.5, 0.0)
    ref.on_true_pose(1.0, 2.5, 0.5, 0.0)
    rep = ref.report(1.0)
    assert rep["visited_cells"] == 3 and rep["path_length_m"] == pytest.approx(2.0)
    assert rep["returned_to_base"] is False


def test_crossing_the_true_cable_after_wrapping_a_box(tmp_path):
    from tc_robot.core.cable import Cable

    # D = 1; a box at x in [1, 3], y in [2, 4]. Driving S -> (4.5, 0.5) -> (4.5, 4.5) -> (0.5, 4.5)
    # -> (0.5, 1.5) wraps the cable over the box corners (3, 2), (3, 4), (1, 4); its first segment
    # runs S -> (3, 2) and passes y = 1.5 at x = 2.17, so driving right along y = 1.5 steps over it
    # once. Before that, nothing was crossed.
    w = grid_world(tmp_path, ".....\n.##..\n.##..\n.....\nS....", 30.0)
    cable = Cable(w.base, w.obstacles, boundary=w.boundary)
    ref = Referee(w)
    pos = w.base
    for goal in [(4.5, 0.5), (4.5, 4.5), (0.5, 4.5), (0.5, 1.5), (2.5, 1.5)]:
        n = round(math.dist(pos, goal) / 0.02)
        for k in range(1, n + 1):
            p = (pos[0] + (goal[0] - pos[0]) * k / n, pos[1] + (goal[1] - pos[1]) * k / n)
            prev = cable.robot
            ref.on_motion(0.0, prev, p, cable)
            cable.move_to(p)
        pos = goal
        if goal == (0.5, 1.5):
            assert cable.points()[1:-1] == [(3.0, 2.0), (3.0, 4.0), (1.0, 4.0)]
            assert ref.cable_crossings == 0
    assert ref.cable_crossings == 1


# ---------------------------------------------------------------- swept footprint raster


def _sweep_reference(ref: Referee, a, b) -> None:
    """The footprint raster as first written (meshgrid and clip): _sweep must mark the same."""
    h = ref._pitch
    ox, oy = ref.world.origin
    r = ref.diameter / 2
    nx, ny = ref._swept.shape
    i0 = max(0, math.floor((min(a[0], b[0]) - r - ox) / h))
    i1 = min(nx, math.ceil((max(a[0], b[0]) + r - ox) / h) + 1)
    j0 = max(0, math.floor((min(a[1], b[1]) - r - oy) / h))
    j1 = min(ny, math.ceil((max(a[1], b[1]) + r - oy) / h) + 1)
    if i0 >= i1 or j0 >= j1:
        return
    xs = ox + (np.arange(i0, i1) + 0.5) * h
    ys = oy + (np.arange(j0, j1) + 0.5) * h
    px, py = np.meshgrid(xs, ys, indexing="ij")
    vx, vy = b[0] - a[0], b[1] - a[1]
    vv = vx * vx + vy * vy
    s = np.clip(((px - a[0]) * vx + (py - a[1]) * vy) / vv, 0.0, 1.0) if vv > 0 else 0.0
    dx, dy = px - (a[0] + s * vx), py - (a[1] + s * vy)
    ref._swept[i0:i1, j0:j1] |= dx * dx + dy * dy < r * r


def test_sweep_marks_what_the_plain_raster_marks():
    world = load_world("paper-fig6")
    fast, plain = Referee(world, 0.289), Referee(world, 0.289)
    rng = np.random.default_rng(2)
    p = np.array(world.base)
    for _ in range(3000):
        step = rng.choice([0.0, 0.02, 0.3, 2.0])
        q = np.clip(p + rng.normal(0.0, 1.0, 2) * step, -0.5, 7.5)
        a, b = (float(p[0]), float(p[1])), (float(q[0]), float(q[1]))
        fast._sweep(a, b)
        _sweep_reference(plain, a, b)
        p = q if rng.random() < 0.9 else np.array(world.base)
    fast._flush_sweeps()  # the fast raster marks in batches
    assert fast._swept.any()
    assert np.array_equal(fast._swept, plain._swept)
