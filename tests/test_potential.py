import heapq
import math
import time
from fractions import Fraction

import numpy as np
import pytest

from tc_robot.core.potential import bfs_steps, geodesic_field


def centres(shape, src):
    cx, cy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    return np.hypot(cx - src[0], cy - src[1])


def test_open_floor_is_straight_line_distance():
    p = np.ones((23, 17), dtype=bool)
    f = geodesic_field(p, (5, 9), 0.34, origin=(-1.87, -3.23))
    assert np.max(np.abs(f.dist - 0.34 * centres(p.shape, (5, 9)))) < 1e-9
    assert (f.parent == -1).all()


def test_euclidean_not_manhattan_decides_reach():
    p = np.ones((12, 12), dtype=bool)
    f = geodesic_field(p, (0, 0), 1.0)
    steps = bfs_steps(p, (0, 0))
    L = 5.0
    assert f.dist[3, 4] == pytest.approx(5.0) and f.dist[3, 4] <= L < steps[3, 4]
    assert f.dist[4, 4] > L
    reach_geo = int((f.dist <= L + 1e-9).sum())
    reach_bfs = int((steps <= L + 1e-9).sum())
    assert reach_geo > reach_bfs  # the quarter disc holds more cells than the quarter diamond
    assert steps[3, 4] == 7.0


def test_box_shadow_goes_round_the_corner():
    p = np.ones((10, 10), dtype=bool)
    p[3:6, 3:6] = False  # square [3, 6] x [3, 6]
    f = geodesic_field(p, (1, 1), 1.0)
    # (7, 7) is hidden behind the box; the two corners (6, 3) and (3, 6) tie.
    assert f.dist[7, 7] == pytest.approx(2 * math.hypot(4.5, 1.5))
    # (6, 5): via corner (6, 3).
    assert f.dist[6, 5] == pytest.approx(math.hypot(4.5, 1.5) + math.hypot(0.5, 2.5))
    k = f.parent[6, 5]
    assert tuple(f.nodes[k]) == (6.0, 3.0)
    assert f.node_dist[k] == pytest.approx(math.hypot(4.5, 1.5))
    assert np.isinf(f.dist[3:6, 3:6]).all()
    # Visible cells keep the straight distance.
    assert f.dist[8, 1] == pytest.approx(7.0)


def test_l_corridor_hand_computed():
    p = np.zeros((6, 6), dtype=bool)
    p[0, :] = True  # vertical corridor, column 0
    p[:, 5] = True  # horizontal corridor, top row
    f = geodesic_field(p, (0, 0), 0.5, origin=(10.0, 20.0))
    # Inner corner at grid vertex (1, 5): from (0.5, 0.5) up to it, then along the top row.
    to_corner = math.hypot(0.5, 4.5)
    for col in range(1, 6):
        want = to_corner + math.hypot(col + 0.5 - 1, 0.5)
        assert f.dist[col, 5] == pytest.approx(0.5 * want, abs=1e-9)
    assert f.dist[0, 5] == pytest.approx(0.5 * 5.0)
    assert np.isinf(f.dist[1:, :5]).all()
    assert tuple(f.nodes[f.parent[5, 5]]) == (10.5, 22.5)


def test_enclosed_and_diagonal_touch_are_unreachable():
    p = np.ones((7, 7), dtype=bool)
    p[2:5, 2:5] = False
    p[3, 3] = True  # enclosed
    p[5, 5] = False
    p[6, 6] = True  # touches the rest only at its corners? no: (6,5) and (5,6) are free
    f = geodesic_field(p, (0, 0), 1.0)
    assert np.isinf(f.dist[3, 3])
    q = np.zeros((4, 4), dtype=bool)
    q[0, 0] = q[1, 1] = q[2, 2] = True  # a diagonal chain: only corner touches
    g = geodesic_field(q, (0, 0), 1.0)
    assert g.dist[0, 0] == 0.0 and np.isinf(g.dist[1, 1]) and np.isinf(g.dist[2, 2])
    assert np.isinf(bfs_steps(q, (0, 0))[1, 1])
    assert np.isinf(geodesic_field(q, (3, 3), 1.0).dist).all()  # source not passable


def test_no_slipping_through_a_pinch():
    # Two blocked cells touching at a corner (2, 2); the cells on either side connect the long way.
    p = np.ones((4, 4), dtype=bool)
    p[1, 2] = False  # NW of vertex (2, 2)
    p[2, 1] = False  # SE of vertex (2, 2)
    f = geodesic_field(p, (1, 1), 1.0)
    # Straight from (1.5, 1.5) to (2.5, 2.5) would pass through the pinch vertex (2, 2).
    assert f.dist[2, 2] > math.sqrt(2) + 0.1
    # Round the blocked cell (2, 1): (1.5, 1.5) -> (2, 1) -> (3, 1) -> (3, 2) -> (2.5, 2.5).
    assert f.dist[2, 2] == pytest.approx(2 * math.hypot(0.5, 0.5) + 2.0)


# ---------------------------------------------------------------- independent exact reference


def _seg_ok(p, q, free):
    """Exact (Fractions): every point of p-q lies in the union of free closed squares, and the
    segment does not pass through a vertex between two diagonal blocked cells."""
    cols, rows = free.shape

    def isfree(c, r):
        return 0 <= c < cols and 0 <= r < rows and free[c, r]

    ts = {Fraction(0), Fraction(1)}
    for k in (0, 1):
        a, b = p[k], q[k]
        if a != b:
            lo, hi = sorted((a, b))
            for g in range(math.ceil(lo), math.floor(hi) + 1):
                ts.add((g - a) / (b - a))
    ts = sorted(t for t in ts if 0 <= t <= 1)
    pts = [(p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])) for t in ts]
    for a, b in zip(pts, pts[1:], strict=False):
        mx, my = (a[0] + b[0]) / 2, (a[1] + b[1]) / 2
        cs = [math.floor(mx)] if mx.denominator != 1 else [int(mx) - 1, int(mx)]
        rs = [math.floor(my)] if my.denominator != 1 else [int(my) - 1, int(my)]
        if not any(isfree(c, r) for c in cs for r in rs):
            return False
    for x, y in pts[1:-1]:
        if x.denominator == 1 and y.denominator == 1:
            i, j = int(x), int(y)
            sw, se, nw, ne = isfree(i - 1, j - 1), isfree(i, j - 1), isfree(i - 1, j), isfree(i, j)
            if (not sw and not ne and se and nw) or (not se and not nw and sw and ne):
                return False
    return True


def _reference(free, src):
    cols, rows = free.shape
    s = (Fraction(2 * src[0] + 1, 2), Fraction(2 * src[1] + 1, 2))

    def pinch(i, j):
        cell = [
            0 <= c < cols and 0 <= r < rows and free[c, r]
            for c, r in ((i - 1, j - 1), (i, j), (i, j - 1), (i - 1, j))
        ]
        return cell in ([True, True, False, False], [False, False, True, True])

    # Bend points: every grid vertex except pinches (bending there slips through the pinch).
    verts = [(Fraction(i), Fraction(j)) for i in range(cols + 1) for j in range(rows + 1) if not pinch(i, j)]
    pts = [s, *verts]
    best = {0: 0.0}
    heap = [(0.0, 0)]
    done = set()
    while heap:
        d, i = heapq.heappop(heap)
        if i in done:
            continue
        done.add(i)
        for j in range(1, len(pts)):
            if j in done:
                continue
            nd = d + math.dist(pts[i], pts[j])
            if nd < best.get(j, math.inf) - 1e-12 and _seg_ok(pts[i], pts[j], free):
                best[j] = nd
                heapq.heappush(heap, (nd, j))
    out = np.full(free.shape, np.inf)
    for c in range(cols):
        for r in range(rows):
            if not free[c, r]:
                continue
            t = (Fraction(2 * c + 1, 2), Fraction(2 * r + 1, 2))
            for i, d in best.items():
                if d + math.dist(pts[i], t) < out[c, r] and _seg_ok(pts[i], t, free):
                    out[c, r] = d + math.dist(pts[i], t)
    return out, {(int(pts[i][0]), int(pts[i][1])): d for i, d in best.items() if i > 0}


def _check_against_reference(free, src):
    """Cells and convex corners (node_dist) against the exact reference, on the 4-connected
    component (the reference ignores 4-connectivity); parents consistent with the distances."""
    f = geodesic_field(free, src, 1.0)
    ref, vert = _reference(free, src)
    comp = np.isfinite(f.dist)
    assert np.all(np.isfinite(ref[comp]))
    assert np.allclose(f.dist[comp], ref[comp], atol=1e-9)
    for (x, y), d in zip(f.nodes.tolist(), f.node_dist.tolist(), strict=True):
        assert d == pytest.approx(vert[(int(x), int(y))], abs=1e-9)
    _check_parents(f, src, 1.0, (0.0, 0.0))
    return f


def _check_parents(f, src, d, origin):
    """dist is node_dist[parent] + |node - centre| (or straight from S for parent -1)."""
    ii, jj = np.nonzero(np.isfinite(f.dist))
    cx = origin[0] + (ii + 0.5) * d
    cy = origin[1] + (jj + 0.5) * d
    k = f.parent[ii, jj]
    sx, sy = origin[0] + (src[0] + 0.5) * d, origin[1] + (src[1] + 0.5) * d
    px = np.where(k >= 0, f.nodes[np.maximum(k, 0), 0] if len(f.nodes) else sx, sx)
    py = np.where(k >= 0, f.nodes[np.maximum(k, 0), 1] if len(f.nodes) else sy, sy)
    base = np.where(k >= 0, f.node_dist[np.maximum(k, 0)] if len(f.nodes) else 0.0, 0.0)
    assert np.allclose(f.dist[ii, jj], base + np.hypot(cx - px, cy - py), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_matches_exact_reference_on_random_grids(seed):
    rng = np.random.default_rng(seed)
    free = rng.random((6, 5)) > 0.3
    src = (int(rng.integers(6)), int(rng.integers(5)))
    free[src] = True
    _check_against_reference(free, src)


@pytest.mark.parametrize("seed", range(4))
def test_pinches_and_boxes_match_exact_reference(seed):
    """Diagonal pinches (paths may not slip through) and box corners in line with each other."""
    rng = np.random.default_rng(100 + seed)
    free = np.ones((9, 8), dtype=bool)
    for _ in range(5):
        x, y = rng.integers(0, 8), rng.integers(0, 7)
        free[x, y] = free[x + 1, y + 1] = False  # a pinch at (x + 1, y + 1)
    for _ in range(2):
        x, y = rng.integers(0, 7), rng.integers(0, 6)
        free[x : x + 2, y : y + 2] = False
    src = (int(rng.integers(9)), int(rng.integers(8)))
    free[src] = True
    _check_against_reference(free, src)


def test_ring_comb_and_grazing_edges_match_exact_reference():
    # A ring round a block: two ways round (ties on the far side).
    ring = np.ones((8, 8), dtype=bool)
    ring[3:5, 2:5] = False
    f = _check_against_reference(ring, (1, 3))
    assert f.dist[6, 3] > 5.0 + 1e-3  # behind the block
    assert f.dist[6, 2] == pytest.approx(f.dist[6, 4])
    # A comb: teeth open at the top, reached over the spine.
    comb = np.ones((9, 7), dtype=bool)
    comb[1::2, :5] = False
    _check_against_reference(comb, (0, 0))
    # Walls in line: shortest paths run along their edges from corner to corner.
    walls = np.ones((9, 7), dtype=bool)
    walls[2:7, 3] = False
    walls[4, 0:3] = False
    walls[6, 4:7] = False
    _check_against_reference(walls, (0, 3))
    _check_against_reference(walls, (8, 0))


@pytest.mark.parametrize("seed", range(3))
def test_invariants_on_larger_grids(seed):
    """Where the exact reference is too slow: parents consistent with the distances, S-visible
    cells straight, distances 1-Lipschitz across free neighbours, and each cell's distance no more
    than a neighbour's plus the step (the field is a shortest-path field)."""
    n = (60, 90, 40)[seed]
    rng = np.random.default_rng(seed)
    p = _boxes(n, n * n // 40, seed)
    if seed == 2:  # a maze-like map: long detours, many corners per viewpoint
        p = np.ones((n, n), dtype=bool)
        p[1::4, : n - 2] = False
        p[3::4, 2:] = False
        p &= rng.random(p.shape) > 0.05
    src = (n // 2, n // 2)
    p[src] = True
    d = 0.34
    f = geodesic_field(p, src, d, origin=(-1.5, 2.0))
    _check_parents(f, src, d, (-1.5, 2.0))
    fin = np.isfinite(f.dist)
    assert (fin == (bfs_steps(p, src) < np.inf)).all()
    for a, b in (
        ((slice(1, None), slice(None)), (slice(None, -1), slice(None))),
        ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
    ):
        both = fin[a] & fin[b]
        assert np.all(np.abs(f.dist[a][both] - f.dist[b][both]) <= d + 1e-9)
    cx, cy = np.meshgrid(np.arange(n) + 0.5, np.arange(n) + 0.5, indexing="ij")
    straight = f.parent == -1
    assert np.allclose(
        f.dist[straight & fin], d * np.hypot(cx - src[0] - 0.5, cy - src[1] - 0.5)[straight & fin]
    )


def _boxes(n, count, seed):
    rng = np.random.default_rng(seed)
    p = np.ones((n, n), dtype=bool)
    for _ in range(count):
        w, h = rng.integers(2, max(3, n // 10), 2)
        x, y = rng.integers(0, n - w), rng.integers(0, n - h)
        p[x : x + w, y : y + h] = False
    p[n // 2, n // 2] = True
    return p


def test_speed_100_and_300():
    for n, limit in ((100, 0.5), (300, 2.0)):  # generous under load; the bench reports the figures
        p = _boxes(n, 30, 1)
        t0 = time.perf_counter()
        f = geodesic_field(p, (n // 2, n // 2), 0.34)
        assert time.perf_counter() - t0 < limit
        assert np.isfinite(f.dist[n // 2, n // 2])
