import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tc_robot.core.cable import Cable
from tc_robot.core.geometry import cells_to_squares

BOX = ((2.0, 2.0), (4.0, 2.0), (4.0, 4.0), (2.0, 4.0))
S = (0.0, 0.0)


def close(a, b, tol=1e-9):
    return len(a) == len(b) and all(math.dist(p, q) <= tol for p, q in zip(a, b, strict=True))


def fine_walk(cable, pts, n=50):
    for q in pts:
        r = cable.robot
        for k in range(1, n + 1):
            cable.move_to((r[0] + (q[0] - r[0]) * k / n, r[1] + (q[1] - r[1]) * k / n))


def test_wraps_around_box_and_unwraps_in_reverse():
    c = Cable(S, [BOX])
    assert c.move_to((5, 1)).wrapped == ()
    ch = c.move_to((5, 5))
    assert ch.wrapped == ((4.0, 2.0),)
    ch = c.move_to((3, 6))
    assert ch.wrapped == ((4.0, 4.0),)
    c.move_to((1, 5))
    assert c.anchors == [S, (4.0, 2.0), (4.0, 4.0)]
    assert c.fixed_length() == pytest.approx(math.sqrt(20) + 2)
    assert c.length() == pytest.approx(math.sqrt(20) + 2 + math.sqrt(10))
    assert c.last_anchor() == (4.0, 4.0)
    assert c.points()[-1] == (1.0, 5.0)
    # Way back: the corners come off last-in first-out.
    c.move_to((3, 6))
    assert c.move_to((5, 5)).unwrapped == ((4.0, 4.0),)
    assert c.move_to((5, 1)).unwrapped == ((4.0, 2.0),)
    c.move_to(S)
    assert c.anchors == [S] and c.length() == 0.0


def test_coarse_move_wraps_several_corners_in_order():
    # One straight move sweeps the last segment over two corners of two boxes.
    boxes = [((2, 1), (3, 1), (3, 2), (2, 2)), ((5, 3), (6, 3), (6, 4), (5, 4))]
    coarse = Cable(S, boxes, robot=(8, 0))
    ch = coarse.move_to((8, 10))
    fine = Cable(S, boxes, robot=(8, 0))
    fine_walk(fine, [(8, 10)], 400)
    assert close(coarse.anchors, fine.anchors)
    assert len(ch.wrapped) >= 1
    assert coarse.length() == pytest.approx(fine.length(), abs=1e-9)


def test_crossing_own_cable_after_circling():
    c = Cable(S, [BOX])
    for p in [(5, 1), (5, 5), (1, 5), (1, 1)]:
        assert not c.crossing(c.robot, p)
        c.move_to(p)
    # The last segment (2, 4) -> (1, 1) passes left of (2, 2): not wrapped.
    assert c.anchors == [S, (4.0, 2.0), (4.0, 4.0), (2.0, 4.0)]
    # Closing the loop steps over the first segment S -> (4, 2).
    assert c.crossing((1, 1), (1, 0))
    assert c.move_to((1, 0)).crossed
    # A move from elsewhere is tested against the current cable too.
    assert c.crossing((3, 1), (3, 1.9))
    assert not c.crossing((5, 0), (6, 0))


def test_driving_back_along_the_cable_is_not_a_crossing():
    c = Cable(S, [BOX])
    for p in [(5, 1), (5, 5), (3, 6)]:
        c.move_to(p)
    path = [(4, 4), (4, 2), S]  # retract over the anchors exactly
    for p in path:
        assert not c.crossing(c.robot, p)
        assert not c.move_to(p).crossed
    assert c.anchors == [S] and c.length() == 0.0
    # Touching the attached segment is not a crossing either.
    d = Cable(S, [BOX], robot=(5, 5))
    assert not d.crossing((5, 5), (4.5, 3.5))


def test_move_through_corner_along_edge_and_zero_length():
    box = ((0.5, 0.0), (1.0, 0.0), (1.0, 0.5), (0.5, 0.5))
    c = Cable(S, [box], robot=(1, -1))
    c.move_to((1, 1))  # passes exactly through (1, 0) and runs up the edge x = 1
    assert c.anchors == [S, (1.0, 0.0)]
    assert c.length() == pytest.approx(2.0)
    assert c.move_to((1, 1)).wrapped == ()  # zero-length move
    # Running along an obstacle's edge through its corners, obstacle on the far side: no wrap.
    d = Cable(S, [((1, 2), (2, 2), (2, 3), (1, 3))], robot=(0, 2))
    d.move_to((3, 2))
    assert d.anchors == [S]
    # The same run under the obstacle (cable would cut its corner at (1, 2)): wraps there.
    u = Cable(S, [((1, 1), (2, 1), (2, 2), (1, 2))], robot=(0, 2))
    u.move_to((3, 2))
    assert u.anchors == [S, (1.0, 2.0)]
    # Ending exactly on the line through a corner leaves the cable straight over it; the next move
    # that bends it wraps the corner.
    g = Cable(S, [((1, 0), (2, 0), (2, 1), (1, 1))], robot=(0, 2))
    g.move_to((2, 2))
    assert g.anchors == [S]
    g.move_to((3, 2))
    assert g.anchors == [S, (1.0, 1.0)]
    # Moving along an edge line that passes through the anchor does not wrap the far corner.
    e = Cable(S, [BOX], robot=(4, 0))
    e.move_to((4, 1))
    e.move_to((4, 1.5))
    assert e.anchors == [S]


def test_length_if_does_not_change_state_and_copy_is_independent():
    c = Cable(S, [BOX], robot=(5, 1))
    before = c.anchors
    assert c.length_if((5, 5)) == pytest.approx(math.sqrt(20) + math.sqrt(1 + 9))
    assert c.anchors == before and c.robot == (5.0, 1.0)
    d = c.copy()
    d.move_to((5, 5))
    assert c.anchors == before and len(d.anchors) == 2


def test_outer_wall_reflex_corner_holds_the_cable():
    # L-shaped room: the inner corner (2, 2) is convex for the wall's outside.
    room = ((0, 0), (4, 0), (4, 2), (2, 2), (2, 4), (0, 4))
    c = Cable((3.5, 1.0), [], boundary=room)
    c.move_to((1.0, 1.0))
    c.move_to((1.0, 3.5))
    assert c.anchors == [(3.5, 1.0), (2.0, 2.0)]
    # Given inside the obstacle list, a polygon around S is taken as the wall.
    d = Cable((3.5, 1.0), [room])
    fine_walk(d, [(1.0, 1.0), (1.0, 3.5)])
    assert d.anchors == c.anchors


def _grid_world(seed):
    rng = np.random.default_rng(seed)
    cols, rows = 14, 11
    blocked = np.zeros((cols, rows), dtype=bool)
    for _ in range(4):
        w, h = rng.integers(1, 4, 2)
        x, y = rng.integers(1, cols - w - 1), rng.integers(1, rows - h - 1)
        blocked[x : x + w, y : y + h] = True
    blocked[0, 0] = False
    return blocked


def _walk(blocked, rng, steps):
    cols, rows = blocked.shape
    cell = (0, 0)
    out = []
    for _ in range(steps):
        moves = [(1, 0), (0, 1), (-1, 0), (0, -1)]
        rng.shuffle(moves)
        for dx, dy in moves:
            n = (cell[0] + dx, cell[1] + dy)
            if 0 <= n[0] < cols and 0 <= n[1] < rows and not blocked[n]:
                cell = n
                break
        out.append(cell)
    return out


@pytest.mark.parametrize("seed", range(4))
def test_from_cells_equals_polygons_and_fine_equals_coarse(seed):
    d = 0.34
    origin = (-0.17, -0.17)  # S is the centre of cell (0, 0)
    blocked = _grid_world(seed)
    cols, rows = blocked.shape
    room = (
        (origin[0], origin[1]),
        (origin[0] + cols * d, origin[1]),
        (origin[0] + cols * d, origin[1] + rows * d),
        (origin[0], origin[1] + rows * d),
    )
    grid = Cable.from_cells((0.0, 0.0), blocked, origin, d)
    poly = Cable((0.0, 0.0), cells_to_squares(blocked, origin, d), boundary=room)
    fine = grid.copy()
    rng = np.random.default_rng(100 + seed)
    for cell in _walk(blocked, rng, 150):
        p = (origin[0] + (cell[0] + 0.5) * d, origin[1] + (cell[1] + 0.5) * d)
        grid.move_to(p)
        poly.move_to(p)
        fine_walk(fine, [p], 7)
        assert close(grid.anchors, poly.anchors)
        assert close(grid.anchors, fine.anchors)
        assert grid.length() == pytest.approx(poly.length(), abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), fine=st.booleans())
def test_length_bounds_property(seed, fine):
    """Cable length <= path length driven from S, and >= the straight distance to S."""
    blocked = _grid_world(seed % 50)
    rng = np.random.default_rng(seed)
    c = Cable.from_cells((0.5, 0.5), blocked, (0.0, 0.0), 1.0)
    travelled = 0.0
    for cell in _walk(blocked, rng, 80):
        p = (cell[0] + 0.5, cell[1] + 0.5)
        if fine:
            r = c.robot
            for k in range(1, 6):
                c.move_to((r[0] + (p[0] - r[0]) * k / 5, r[1] + (p[1] - r[1]) * k / 5))
        else:
            c.move_to(p)
        travelled += 1.0
        assert c.length() <= travelled + 1e-9
        assert c.length() >= math.dist(p, (0.5, 0.5)) - 1e-9
        # Every anchor after S is a wrap corner with a recorded side.
        assert all(s in (-1, 1) for s in c.sides[1:])


def test_move_to_is_fast_with_hundreds_of_corners():
    import time

    rng = np.random.default_rng(7)
    boxes = []
    for _ in range(100):  # 400 corners
        x, y = rng.uniform(0, 20, 2)
        boxes.append(((x, y), (x + 0.2, y), (x + 0.2, y + 0.2), (x, y + 0.2)))
    c = Cable((-1.0, -1.0), boxes)
    t0 = time.perf_counter()
    n = 2000
    for k in range(n):
        c.move_to((-1.0 + 0.005 * k, -1.0 + 0.003 * k))
    per_call = (time.perf_counter() - t0) / n
    assert per_call < 500e-6  # generous on a loaded CI box; typical is far below
