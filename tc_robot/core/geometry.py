"""Plane geometry shared by the cable, the potential, the emulator and the planner.

Points are (x, y) tuples in metres. Predicates take an absolute tolerance EPS (metres), far
below any physical size here (cells are ~0.3 m) yet far above float rounding at room scale.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

Point = tuple[float, float]
Polygon = Sequence[Point]

EPS = 1e-9


def cross(o: Point, a: Point, b: Point) -> float:
    """z of (a - o) x (b - o): > 0 when o -> a -> b turns left."""
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def orientation(o: Point, a: Point, b: Point, eps: float = EPS) -> int:
    """+1 left turn, -1 right turn, 0 collinear (b within eps of the line o-a, or o == a)."""
    c = cross(o, a, b)
    scale = math.hypot(a[0] - o[0], a[1] - o[1])
    if abs(c) <= eps * max(scale, eps):
        return 0
    return 1 if c > 0 else -1


def dist(a: Point, b: Point) -> float:
    return math.hypot(b[0] - a[0], b[1] - a[1])


def _on_segment(p: Point, a: Point, b: Point, eps: float) -> bool:
    """p on the closed segment a-b (within eps)."""
    return distance_point_segment(p, a, b) <= eps


def segments_intersect(a: Point, b: Point, c: Point, d: Point, eps: float = EPS) -> bool:
    """The closed segments a-b and c-d share at least one point (touching counts)."""
    if (
        max(a[0], b[0]) + eps < min(c[0], d[0])
        or max(c[0], d[0]) + eps < min(a[0], b[0])
        or max(a[1], b[1]) + eps < min(c[1], d[1])
        or max(c[1], d[1]) + eps < min(a[1], b[1])
    ):
        return False
    o1 = orientation(a, b, c, eps)
    o2 = orientation(a, b, d, eps)
    o3 = orientation(c, d, a, eps)
    o4 = orientation(c, d, b, eps)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    return (
        _on_segment(c, a, b, eps)
        or _on_segment(d, a, b, eps)
        or _on_segment(a, c, d, eps)
        or _on_segment(b, c, d, eps)
    )


def segments_cross_properly(a: Point, b: Point, c: Point, d: Point, eps: float = EPS) -> bool:
    """The segments cross at a single interior point of both (touching or overlap does not count)."""
    o1 = orientation(a, b, c, eps)
    o2 = orientation(a, b, d, eps)
    o3 = orientation(c, d, a, eps)
    o4 = orientation(c, d, b, eps)
    return o1 * o2 < 0 and o3 * o4 < 0


def segment_intersection_params(a: Point, b: Point, c: Point, d: Point, eps: float = EPS) -> list[float]:
    """Parameters t in [0, 1] along a-b of the common points with c-d (both ends of an overlap)."""
    rx, ry = b[0] - a[0], b[1] - a[1]
    sx, sy = d[0] - c[0], d[1] - c[1]
    den = rx * sy - ry * sx
    rr = rx * rx + ry * ry
    if rr <= eps * eps:
        return [0.0] if _on_segment(a, c, d, eps) else []
    qx, qy = c[0] - a[0], c[1] - a[1]
    if abs(den) <= eps * math.sqrt(rr) * max(math.hypot(sx, sy), eps):
        # Parallel: only collinear overlaps give points.
        if abs(qx * ry - qy * rx) > eps * math.sqrt(rr):
            return []
        t0 = (qx * rx + qy * ry) / rr
        t1 = ((d[0] - a[0]) * rx + (d[1] - a[1]) * ry) / rr
        lo, hi = max(0.0, min(t0, t1)), min(1.0, max(t0, t1))
        tol = eps / math.sqrt(rr)
        if lo > hi + tol:
            return []
        return [lo, hi] if hi - lo > tol else [min(max(lo, 0.0), 1.0)]
    t = (qx * sy - qy * sx) / den
    u = (qx * ry - qy * rx) / den
    tol_t = eps / math.sqrt(rr)
    tol_u = eps / max(math.hypot(sx, sy), eps)
    if -tol_t <= t <= 1 + tol_t and -tol_u <= u <= 1 + tol_u:
        return [min(max(t, 0.0), 1.0)]
    return []


def distance_point_segment(p: Point, a: Point, b: Point) -> float:
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    ll = dx * dx + dy * dy
    if ll == 0.0:
        return math.hypot(p[0] - ax, p[1] - ay)
    t = ((p[0] - ax) * dx + (p[1] - ay) * dy) / ll
    t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
    return math.hypot(p[0] - (ax + t * dx), p[1] - (ay + t * dy))


def polygon_area(poly: Polygon) -> float:
    """Signed area (> 0 for counter-clockwise)."""
    s = 0.0
    n = len(poly)
    for i in range(n):
        x0, y0 = poly[i]
        x1, y1 = poly[(i + 1) % n]
        s += x0 * y1 - x1 * y0
    return 0.5 * s


def ensure_ccw(poly: Polygon) -> tuple[Point, ...]:
    """The polygon counter-clockwise, without a repeated closing vertex or duplicate vertices."""
    pts = [(float(x), float(y)) for x, y in poly]
    if len(pts) > 1 and dist(pts[0], pts[-1]) <= EPS:
        pts.pop()
    out: list[Point] = []
    for p in pts:
        if not out or dist(out[-1], p) > EPS:
            out.append(p)
    if len(out) > 1 and dist(out[0], out[-1]) <= EPS:
        out.pop()
    if polygon_area(out) < 0:
        out.reverse()
    return tuple(out)


def point_on_boundary(p: Point, poly: Polygon, eps: float = EPS) -> bool:
    n = len(poly)
    return any(distance_point_segment(p, poly[i], poly[(i + 1) % n]) <= eps for i in range(n))


def point_in_polygon(p: Point, poly: Polygon, *, boundary: bool = True, eps: float = EPS) -> bool:
    """p inside the polygon; points on the boundary (within eps) count iff `boundary`."""
    if point_on_boundary(p, poly, eps):
        return boundary
    x, y = p
    inside = False
    n = len(poly)
    for i in range(n):
        x0, y0 = poly[i]
        x1, y1 = poly[(i + 1) % n]
        if (y0 > y) != (y1 > y):
            xi = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            if xi > x:
                inside = not inside
    return inside


def segment_intersects_polygon_interior(a: Point, b: Point, poly: Polygon, eps: float = EPS) -> bool:
    """The segment a-b passes through the open interior of the polygon. Grazing a corner or running
    along an edge does not count (a taut string may do both)."""
    xs = [q[0] for q in poly]
    ys = [q[1] for q in poly]
    if (
        max(a[0], b[0]) <= min(xs) + eps
        or min(a[0], b[0]) >= max(xs) - eps
        or max(a[1], b[1]) <= min(ys) + eps
        or min(a[1], b[1]) >= max(ys) - eps
    ):
        return False
    # Split a-b at every boundary contact; each open piece is wholly inside or wholly outside, so
    # testing its midpoint decides it.
    ts = {0.0, 1.0}
    n = len(poly)
    for i in range(n):
        ts.update(segment_intersection_params(a, b, poly[i], poly[(i + 1) % n], eps))
    order = sorted(ts)
    length = dist(a, b)
    for t0, t1 in zip(order, order[1:], strict=False):
        if (t1 - t0) * length <= eps:
            continue
        tm = 0.5 * (t0 + t1)
        m = (a[0] + tm * (b[0] - a[0]), a[1] + tm * (b[1] - a[1]))
        if point_in_polygon(m, poly, boundary=False, eps=eps):
            return True
    return False


def polygon_edges(polygons: Iterable[Polygon]) -> np.ndarray:
    """(E, 4) array of edges x0, y0, x1, y1 of all polygons."""
    rows: list[tuple[float, float, float, float]] = []
    for poly in polygons:
        n = len(poly)
        for i in range(n):
            (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % n]
            rows.append((float(x0), float(y0), float(x1), float(y1)))
    return np.asarray(rows, dtype=float).reshape(-1, 4)


def _edges(polygons) -> np.ndarray:
    if isinstance(polygons, np.ndarray) and polygons.ndim == 2 and polygons.shape[1] == 4:
        return polygons
    return polygon_edges(polygons)


def distance_to_polygons(p: Point, polygons) -> float:
    """Distance from p to the nearest polygon edge (unsigned: a point inside an obstacle or inside the
    outer wall gets its distance to the boundary). `polygons` may be a precomputed polygon_edges()
    array (faster when called often). inf when there are no edges."""
    e = _edges(polygons)
    if len(e) == 0:
        return math.inf
    ax, ay, bx, by = e[:, 0], e[:, 1], e[:, 2], e[:, 3]
    dx, dy = bx - ax, by - ay
    ll = dx * dx + dy * dy
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(ll > 0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / np.where(ll > 0, ll, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return float(np.min(np.hypot(p[0] - (ax + t * dx), p[1] - (ay + t * dy))))


def ray_cast(p: Point, angle: float, polygons, max_range: float) -> float:
    """Distance along the ray from p at `angle` to the first polygon edge, capped at max_range.
    `polygons` may be a precomputed polygon_edges() array."""
    e = _edges(polygons)
    if len(e) == 0:
        return float(max_range)
    ux, uy = math.cos(angle), math.sin(angle)
    ax, ay = e[:, 0] - p[0], e[:, 1] - p[1]
    sx, sy = e[:, 2] - e[:, 0], e[:, 3] - e[:, 1]
    den = ux * sy - uy * sx
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (ax * sy - ay * sx) / den
        u = (ax * uy - ay * ux) / den
    ok = (np.abs(den) > 1e-15) & (t >= 0.0) & (u >= -1e-12) & (u <= 1.0 + 1e-12)
    if not np.any(ok):
        return float(max_range)
    return float(min(max_range, np.min(t[ok])))


def cells_to_rects(blocked: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cover the True cells of a (cols, rows) array by disjoint rectangles (c0, r0, c1, r1), cells
    c0 <= c < c1, r0 <= r < r1: runs along columns merged with identical runs of the next columns."""
    b = np.asarray(blocked, dtype=bool)
    cols = b.shape[0]
    rects: list[tuple[int, int, int, int]] = []
    open_runs: dict[tuple[int, int], int] = {}  # (r0, r1) -> start column
    for c in range(cols + 1):
        runs: set[tuple[int, int]] = set()
        if c < cols:
            col = b[c]
            if col.any():
                d = np.diff(np.concatenate(([0], col.astype(np.int8), [0])))
                starts = np.flatnonzero(d == 1)
                ends = np.flatnonzero(d == -1)
                runs = {(int(s), int(e)) for s, e in zip(starts, ends, strict=True)}
        for run in list(open_runs):
            if run not in runs:
                rects.append((open_runs.pop(run), run[0], c, run[1]))
        for run in runs:
            if run not in open_runs:
                open_runs[run] = c
    return rects


def cells_to_squares(blocked: np.ndarray, origin: Point, D: float) -> list[tuple[Point, ...]]:
    """Blocked cells (bool (cols, rows)) as CCW rectangle polygons in metres (merged, disjoint)."""
    ox, oy = origin
    out = []
    for c0, r0, c1, r1 in cells_to_rects(blocked):
        x0, y0, x1, y1 = ox + c0 * D, oy + r0 * D, ox + c1 * D, oy + r1 * D
        out.append(((x0, y0), (x1, y0), (x1, y1), (x0, y1)))
    return out
