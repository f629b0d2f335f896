"""The taut cable from the base S over obstacle corners to the robot.

The reel is on the robot and keeps the cable taut, so the cable is the shortest path homotopic to
the robot's path: a polyline S -> c_1 -> ... -> c_k -> robot whose bends are convex obstacle corners.
It is maintained event by event along each straight move r(s) = r0 + s (r1 - r0), s in [0, 1]:

- wrap: the last segment (last anchor A -> robot) sweeps over a corner q whose obstacle lies on the
  side the segment moves to; q becomes an anchor and remembers its turn side.
- unwrap: the robot passes to the other side of the line (previous anchor -> last corner), so the
  turn at the last corner reverses and the cable straightens off it; or the robot drives back over
  the last corner along the previous segment (retracting).

Events are taken in order of s (several per move), which makes the result independent of how a
path is cut into steps. Exact geometry: wrap corners are polygon vertices (or grid vertices).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tc_robot.core.geometry import (
    EPS,
    Point,
    ensure_ccw,
    point_in_polygon,
    polygon_area,
    segment_intersection_params,
)

# A wedge edge must lie this far (sine of the angle) on the turn side for a wrap: grazing a corner
# whose obstacle is on the other side (or only along the line) is not a wrap.
_SIDE_TOL = 1e-12
# Safety net against a degenerate event loop; far above any real number of events in one move.
_MAX_EVENTS = 10_000


@dataclass(frozen=True)
class CableChange:
    wrapped: tuple[Point, ...] = ()
    unwrapped: tuple[Point, ...] = ()
    # The move met a cable segment other than the attached one (same rule as Cable.crossing).
    crossed: bool = False


@dataclass(frozen=True)
class _Corners:
    """Wrap candidates: a point and the two edge directions (unit) bounding its obstacle wedge."""

    x: np.ndarray
    y: np.ndarray
    e1x: np.ndarray
    e1y: np.ndarray
    e2x: np.ndarray
    e2y: np.ndarray

    @staticmethod
    def build(rows: list[tuple[float, float, float, float, float, float]]) -> _Corners:
        a = np.asarray(rows, dtype=float).reshape(-1, 6)
        return _Corners(*(np.ascontiguousarray(a[:, i]) for i in range(6)))

    def __len__(self) -> int:
        return len(self.x)


def _unit(dx: float, dy: float) -> tuple[float, float]:
    n = math.hypot(dx, dy)
    return (dx / n, dy / n) if n > 0 else (0.0, 0.0)


def _polygon_corners(
    obstacles: Sequence[Sequence[Point]], boundary: Sequence[Point] | None
) -> list[tuple[float, float, float, float, float, float]]:
    obs = [ensure_ccw(p) for p in obstacles if len(p) >= 3]
    obs = [p for p in obs if abs(polygon_area(p)) > EPS * EPS]
    bnd = ensure_ccw(boundary) if boundary is not None and len(boundary) >= 3 else None
    rows = []
    for k, poly in enumerate([*obs, *([bnd] if bnd is not None else [])]):
        is_wall = bnd is not None and k == len(obs)
        n = len(poly)
        for i in range(n):
            u, v, w = poly[i - 1], poly[i], poly[(i + 1) % n]
            turn = (v[0] - u[0]) * (w[1] - v[1]) - (v[1] - u[1]) * (w[0] - v[0])
            scale = math.hypot(v[0] - u[0], v[1] - u[1]) * math.hypot(w[0] - v[0], w[1] - v[1])
            # Obstacles (CCW) hold the cable at their convex vertices; the outer wall at its reflex
            # ones (convex for the wall's outside).
            if (turn < -1e-12 * scale) if is_wall else (turn > 1e-12 * scale):
                # A corner buried in another obstacle or outside the wall can never be touched.
                if any(j != k and point_in_polygon(v, o, boundary=False) for j, o in enumerate(obs)):
                    continue
                if bnd is not None and not is_wall and not point_in_polygon(v, bnd, boundary=True):
                    continue
                e1 = _unit(u[0] - v[0], u[1] - v[1])
                e2 = _unit(w[0] - v[0], w[1] - v[1])
                rows.append((v[0], v[1], *e1, *e2))
    return rows


def _grid_corners(
    blocked: np.ndarray, origin: Point, d: float
) -> list[tuple[float, float, float, float, float, float]]:
    b = np.pad(np.asarray(blocked, dtype=bool), 1, constant_values=True)
    # Vertex (i, j) of the unpadded grid has cells SW=b[i, j], SE=b[i+1, j], NW=b[i, j+1], NE=b[i+1, j+1].
    sw, se, nw, ne = b[:-1, :-1], b[1:, :-1], b[:-1, 1:], b[1:, 1:]
    count = sw.astype(np.int8) + se + nw + ne
    rows = []
    ox, oy = origin
    single = count == 1
    pinch = (count == 2) & ((sw & ne) | (se & nw))
    for quad, qx, qy in ((sw, -1.0, -1.0), (se, 1.0, -1.0), (nw, -1.0, 1.0), (ne, 1.0, 1.0)):
        ii, jj = np.nonzero((single | pinch) & quad)
        for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
            rows.append((ox + i * d, oy + j * d, qx, 0.0, 0.0, qy))
    rows.sort()
    return rows


class Cable:
    """The taut cable S -> wrap corners -> robot (see the module docstring)."""

    def __init__(
        self,
        base: Point,
        obstacles: Sequence[Sequence[Point]] = (),
        robot: Point | None = None,
        *,
        boundary: Sequence[Point] | None = None,
        _corners: _Corners | None = None,
    ) -> None:
        self._base = (float(base[0]), float(base[1]))
        if _corners is None:
            obstacles = list(obstacles)
            if boundary is None:
                # A polygon around S cannot be an obstacle: it is the outer wall given in the list.
                for k, poly in enumerate(obstacles):
                    if len(poly) >= 3 and point_in_polygon(self._base, ensure_ccw(poly), boundary=False):
                        boundary = obstacles.pop(k)
                        break
            _corners = _Corners.build(_polygon_corners(obstacles, boundary))
        self._c = _corners
        self._pts: list[Point] = [self._base]
        self._idx: list[int] = [-1]  # corner index per anchor (-1 for S)
        self._side: list[int] = [0]  # turn side per anchor: +1 left (CCW), -1 right
        self._cum: list[float] = [0.0]  # cable length from S to each anchor
        r = self._base if robot is None else (float(robot[0]), float(robot[1]))
        self._robot: Point = self._base
        if r != self._base:
            self.move_to(r)

    # ---------------------------------------------------------------- construction

    @classmethod
    def from_cells(
        cls,
        base: Point,
        blocked: np.ndarray,
        origin: Point,
        cell_size: float,
        robot: Point | None = None,
    ) -> Cable:
        """Obstacles = the blocked cells (bool (cols, rows)) as squares; outside the array is blocked."""
        corners = _Corners.build(_grid_corners(blocked, origin, float(cell_size)))
        return cls(base, (), robot, _corners=corners)

    def copy(self) -> Cable:
        c = Cable.__new__(Cable)
        c._base = self._base
        c._c = self._c
        c._pts = list(self._pts)
        c._idx = list(self._idx)
        c._side = list(self._side)
        c._cum = list(self._cum)
        c._robot = self._robot
        return c

    # ---------------------------------------------------------------- queries

    @property
    def anchors(self) -> list[Point]:
        return list(self._pts)

    @property
    def robot(self) -> Point:
        return self._robot

    @property
    def base(self) -> Point:
        return self._base

    @property
    def sides(self) -> list[int]:
        """Turn side of each anchor (0 for S): +1 the cable turns left (CCW) there, -1 right."""
        return list(self._side)

    def corner_points(self) -> list[Point]:
        """All wrap candidates (convex corners) of this cable's obstacles."""
        return list(zip(self._c.x.tolist(), self._c.y.tolist(), strict=True))

    def points(self) -> list[Point]:
        return [*self._pts, self._robot]

    def last_anchor(self) -> Point:
        return self._pts[-1]

    def fixed_length(self) -> float:
        return self._cum[-1]

    def length(self) -> float:
        a = self._pts[-1]
        return self._cum[-1] + math.hypot(self._robot[0] - a[0], self._robot[1] - a[1])

    def length_dropping(self, k: int, p: Point) -> float:
        """The length to p of the cable with its last k wrap corners let go of (k = 0: as it is,
        to p): straight from the anchor before them."""
        j = len(self._pts) - 1 - k
        a = self._pts[j]
        return self._cum[j] + math.hypot(p[0] - a[0], p[1] - a[1])

    def length_if(self, p: Point) -> float:
        c = self.copy()
        c.move_to(p)
        return c.length()

    def crossing(self, a: Point, b: Point) -> bool:
        """The straight move a -> b meets a cable segment other than the one attached to the robot.
        From the robot's own position the move is followed event by event (a segment that becomes
        the attached one by unwrapping, as when driving back along the cable, is not crossed)."""
        if math.hypot(a[0] - self._robot[0], a[1] - self._robot[1]) <= EPS:
            return self.copy()._advance((float(b[0]), float(b[1])), track=True)[2]
        return self._crosses_fixed(a, b)

    # ---------------------------------------------------------------- motion

    def move_to(self, p: Point) -> CableChange:
        wrapped, unwrapped, crossed = self._advance((float(p[0]), float(p[1])), track=True)
        return CableChange(tuple(wrapped), tuple(unwrapped), crossed)

    def _push(self, q: Point, idx: int, side: int) -> None:
        a = self._pts[-1]
        self._cum.append(self._cum[-1] + math.hypot(q[0] - a[0], q[1] - a[1]))
        self._pts.append(q)
        self._idx.append(idx)
        self._side.append(side)

    def _pop(self) -> Point:
        self._cum.pop()
        self._idx.pop()
        self._side.pop()
        return self._pts.pop()

    def _crosses_fixed(self, a: Point, b: Point) -> bool:
        """a -> b meets a segment between two anchors, except at the last anchor (where the attached
        segment starts) and at S when a is S."""
        pts = self._pts
        if len(pts) < 2 or (a[0] == b[0] and a[1] == b[1]):
            return False
        allowed = [pts[-1]]
        if math.hypot(a[0] - self._base[0], a[1] - self._base[1]) <= EPS:
            allowed.append(self._base)
        minx, maxx = min(a[0], b[0]) - EPS, max(a[0], b[0]) + EPS
        miny, maxy = min(a[1], b[1]) - EPS, max(a[1], b[1]) + EPS
        for j in range(len(pts) - 1):
            u, v = pts[j], pts[j + 1]
            if max(u[0], v[0]) < minx or min(u[0], v[0]) > maxx:
                continue
            if max(u[1], v[1]) < miny or min(u[1], v[1]) > maxy:
                continue
            for t in segment_intersection_params(a, b, u, v):
                x = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
                if not any(math.hypot(x[0] - q[0], x[1] - q[1]) <= 1e3 * EPS for q in allowed):
                    return True
        return False

    def _unwrap_time(self, rs: Point, r1: Point, t: float) -> float:
        """Earliest s in [t, 1] at which the last corner comes off, or inf."""
        if len(self._pts) < 2:
            return math.inf
        a, c, side = self._pts[-2], self._pts[-1], self._side[-1]
        ux, uy = c[0] - a[0], c[1] - a[1]
        lac = math.hypot(ux, uy)
        tol = EPS * max(lac, EPS)
        f0 = side * (ux * (rs[1] - c[1]) - uy * (rs[0] - c[0]))
        f1 = side * (ux * (r1[1] - c[1]) - uy * (r1[0] - c[0]))
        if f0 < -tol:
            return t
        if f1 < -tol:
            # The robot crosses the line a-c: the turn at c reverses there.
            lam = max(f0, 0.0) / (max(f0, 0.0) - f1)
            return t + (1.0 - t) * lam
        if abs(f0) <= tol and abs(f1) <= tol:
            # Moving along the line a-c: retracting over c when passing behind it.
            h0 = ux * (rs[0] - c[0]) + uy * (rs[1] - c[1])
            h1 = ux * (r1[0] - c[0]) + uy * (r1[1] - c[1])
            if h1 < -tol:
                lam = max(h0, 0.0) / (max(h0, 0.0) - h1)
                return t + (1.0 - t) * lam
        return math.inf

    def _next_wrap(self, r0: Point, r1: Point, t: float, te: float) -> tuple[float, int, int]:
        """First corner swept by the last segment while the robot goes r(t) -> r(te):
        (s, corner index, side), or (inf, -1, 0)."""
        cs = self._c
        if len(cs) == 0:
            return math.inf, -1, 0
        ax, ay = self._pts[-1]
        mx, my = r1[0] - r0[0], r1[1] - r0[1]
        rs = (r0[0] + t * mx, r0[1] + t * my)
        re = (r0[0] + te * mx, r0[1] + te * my)
        sx, sy = rs[0] - ax, rs[1] - ay
        ex, ey = re[0] - ax, re[1] - ay
        tol0 = EPS * math.hypot(sx, sy)
        tol1 = EPS * math.hypot(ex, ey)
        dx = cs.x - ax
        dy = cs.y - ay
        g0 = sx * dy - sy * dx
        g1 = ex * dy - ey * dx
        cand = (np.abs(g1) > tol1) & ((np.abs(g0) <= tol0) | ((g0 > 0) != (g1 > 0)))
        idx = np.flatnonzero(cand)
        if len(idx) == 0:
            return math.inf, -1, 0
        hits: list[tuple[float, float, int, int]] = []
        last = self._idx[-1]
        for i in idx.tolist():
            if i == last:
                continue
            qx, qy = float(dx[i]), float(dy[i])
            lq = math.hypot(qx, qy)
            if lq <= EPS:
                continue
            a0, a1 = float(g0[i]), float(g1[i])
            lam = 0.0 if abs(a0) <= tol0 else a0 / (a0 - a1)
            s = t + (te - t) * lam
            px, py = sx + lam * (ex - sx), sy + lam * (ey - sy)  # r(s) - A
            if qx * px + qy * py < lq * lq - EPS * lq:
                continue  # the line passes q beyond the robot or behind A
            side = 1 if a0 - a1 > 0 else -1
            if not self._wedge_ok(i, qx / lq, qy / lq, side, (px - qx, py - qy), (mx, my)):
                continue
            hits.append((s, lq, i, side))
        if not hits:
            return math.inf, -1, 0
        # Corners swept at the same instant are collinear with A: the cable bends only at the
        # farthest (the nearer ones lie on the straight piece A -> far corner).
        s_min = min(h[0] for h in hits)
        tol_s = EPS / max(math.hypot(mx, my), EPS)
        same = [h for h in hits if h[0] - s_min <= tol_s]
        s, _, i, side = max(same, key=lambda h: (h[1], -h[2]))
        return s_min, i, side

    def _wedge_ok(
        self, i: int, dux: float, duy: float, side: int, rel: tuple[float, float], motion: tuple[float, float]
    ) -> bool:
        """Whether the obstacle at corner i lies where the swept segment would go next."""
        cs = self._c
        e1 = (float(cs.e1x[i]), float(cs.e1y[i]))
        e2 = (float(cs.e2x[i]), float(cs.e2y[i]))
        if math.hypot(*rel) > EPS:
            # The robot is beyond q: just after, the segment passes q on the `side` half-plane.
            return (
                side * (dux * e1[1] - duy * e1[0]) > _SIDE_TOL
                or side * (dux * e2[1] - duy * e2[0]) > _SIDE_TOL
            )
        # The robot is at q: just after, the segment near q lies in the cone of (motion, q -> A).
        m = _unit(*motion)
        back = (-dux, -duy)
        return _cones_overlap(m, back, e1, e2)

    def _advance(self, p: Point, track: bool) -> tuple[list[Point], list[Point], bool]:
        r0 = self._robot
        wrapped: list[Point] = []
        unwrapped: list[Point] = []
        crossed = False
        if p == r0:
            return wrapped, unwrapped, crossed
        mx, my = p[0] - r0[0], p[1] - r0[1]
        t = 0.0
        for _ in range(_MAX_EVENTS):
            rs = (r0[0] + t * mx, r0[1] + t * my)
            tu = self._unwrap_time(rs, p, t)
            te = min(tu, 1.0)
            tw, iw, side = self._next_wrap(r0, p, t, te)
            tn = min(tw, tu, 1.0)
            if track and not crossed:
                re = (r0[0] + tn * mx, r0[1] + tn * my)
                if math.hypot(re[0] - rs[0], re[1] - rs[1]) > EPS:
                    crossed = self._crosses_fixed(rs, re)
            # Unwrap first on a tie (within rounding of the event times).
            if tw < tu - EPS / max(math.hypot(mx, my), EPS) and tw <= 1.0:
                q = (float(self._c.x[iw]), float(self._c.y[iw]))
                self._push(q, iw, side)
                wrapped.append(q)
                t = tw
            elif tu <= 1.0:
                unwrapped.append(self._pop())
                t = tu
            else:
                break
        self._robot = p
        return wrapped, unwrapped, crossed


def _in_open_cone(v: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> bool:
    """v strictly inside the convex cone from a to b (angle below pi)."""
    ab = a[0] * b[1] - a[1] * b[0]
    s = 1.0 if ab > 0 else -1.0
    return s * (a[0] * v[1] - a[1] * v[0]) > _SIDE_TOL and s * (v[0] * b[1] - v[1] * b[0]) > _SIDE_TOL


def _cones_overlap(a1, b1, a2, b2) -> bool:
    """The open convex cones (a1, b1) and (a2, b2) intersect."""
    if abs(a1[0] * b1[1] - a1[1] * b1[0]) <= _SIDE_TOL or abs(a2[0] * b2[1] - a2[1] * b2[0]) <= _SIDE_TOL:
        return False  # a degenerate cone (a ray or a half-plane boundary) has no interior here
    if any(_in_open_cone(v, a2, b2) for v in (a1, b1)) or any(_in_open_cone(v, a1, b1) for v in (a2, b2)):
        return True

    def same(u, v):
        return abs(u[0] * v[1] - u[1] * v[0]) <= _SIDE_TOL and u[0] * v[0] + u[1] * v[1] > 0

    # Equal cones have no boundary ray strictly inside the other.
    return (same(a1, a2) and same(b1, b2)) or (same(a1, b2) and same(b1, a2))
