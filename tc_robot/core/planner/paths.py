"""Shortest cell paths in M and their check against the cable model.

Paths are 4-connected cell sequences. The check walks a copy of the planner's cable model along
the path: no step may meet the cable (other than the attached segment) and the cable may never
get longer than the limit (L minus the margin).
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from tc_robot.core.grid import NEIGHBOURS

Cell = tuple[int, int]
Point = tuple[float, float]


def bfs(
    start: Cell, passable: Callable[[Cell], bool], edge_ok: Callable[[Cell, Cell], bool] | None = None
) -> dict[Cell, int]:
    """Step distances from `start` over passable cells (start included even if not passable);
    `edge_ok(a, b)` may forbid single steps (virtual boundaries)."""
    dist = {start: 0}
    queue = deque([start])
    while queue:
        c = queue.popleft()
        d = dist[c] + 1
        for dc, dr in NEIGHBOURS:
            q = (c[0] + dc, c[1] + dr)
            if q not in dist and passable(q) and (edge_ok is None or edge_ok(c, q)):
                dist[q] = d
                queue.append(q)
    return dist


def shortest_path(
    start: Cell,
    goal: Cell,
    passable: Callable[[Cell], bool],
    *,
    line: tuple[Cell, Cell] | None = None,
    edge_ok: Callable[[Cell, Cell], bool] | None = None,
) -> tuple[Cell, ...] | None:
    """Fewest-steps path start -> goal (start excluded, goal included; the goal itself need not be
    passable). Among equally short paths the one hugging the straight line `line` (default
    start -> goal) wins: staying near the taut string keeps the cable where the check expects it.
    """
    if start == goal:
        return ()
    a, b = line if line is not None else (start, goal)
    ax, ay = a
    vx, vy = b[0] - a[0], b[1] - a[1]
    norm = math.hypot(vx, vy) or 1.0

    def off_line(c: Cell) -> float:
        return abs((c[0] - ax) * vy - (c[1] - ay) * vx) / norm

    # A* on steps with an admissible Manhattan heuristic; the line bias is a tiny tie-breaker
    # (< 1 step over any path of under 10^4 cells), so step optimality is kept.
    eps = 1e-5

    def h(c: Cell) -> int:
        return abs(c[0] - goal[0]) + abs(c[1] - goal[1])

    g: dict[Cell, float] = {start: 0.0}
    parent: dict[Cell, Cell] = {}
    heap = [(h(start), 0.0, start)]
    while heap:
        _, gc, c = heapq.heappop(heap)
        if c == goal:
            break
        if gc > g[c]:
            continue
        for dc, dr in NEIGHBOURS:
            q = (c[0] + dc, c[1] + dr)
            if q != goal and not passable(q):
                continue
            if edge_ok is not None and not edge_ok(c, q):
                continue
            gq = gc + 1.0 + eps * off_line(q)
            if gq < g.get(q, math.inf) - 1e-12:
                g[q] = gq
                parent[q] = c
                heapq.heappush(heap, (gq + h(q), gq, q))
    if goal not in parent:
        return None
    out = [goal]
    while out[-1] != start:
        out.append(parent[out[-1]])
    out.reverse()
    return tuple(out[1:])


@dataclass(frozen=True, slots=True)
class Check:
    ok: bool
    reason: str  # "" | "crossing" | "length"
    cable: object  # the cable copy advanced along the path (up to the failing step)
    max_length: float
    final_length: float
    step: int  # index of the failing step, or len(path)


def check_path(
    cable,
    start: Cell,
    path: Iterable[Cell],
    center: Callable[[Cell], Point],
    limit: float,
    clearance: float = 0.0,
    final_limit: float | None = None,
) -> Check:
    """Walk a copy of `cable` along `path` from `start`; every step must not cross the cable and
    must leave it at most `limit` long (the last step at most `final_limit`, if given: a reach-in
    target, whose centre the robot stops short of)."""
    # `start` is where the cable copy's robot already is; kept for callers' clarity.
    del start
    cab = cable.copy()
    longest = cab.length()
    path = tuple(path)
    i = -1
    for i, cell in enumerate(path):
        if final_limit is not None and i == len(path) - 1:
            limit = final_limit
        p = center(cell)
        if cab.move_to(p).crossed:
            return Check(False, "crossing", cab, longest, cab.length(), i)
        if clearance > 0 and _too_close(cab, p, clearance):
            return Check(False, "clearance", cab, longest, cab.length(), i)
        n = cab.length()
        longest = max(longest, n)
        if n > limit + 1e-9:
            return Check(False, "length", cab, longest, n, i)
    return Check(True, "", cab, longest, cab.length(), i + 1)


def _too_close(cab, p: Point, clearance: float) -> bool:
    """Whether p lies within `clearance` of a fixed cable segment (not the attached one; the last
    fixed one only away from its end, where the robot retreating along the cable must get to).

    The model's corners are cell corners while the true cable bends round the real, smaller
    obstacles, so the two may lie up to about a cell apart: keeping clear of the model by that much
    keeps the robot off the true cable too."""
    pts = cab.anchors
    for k in range(len(pts) - 1):
        a, b = pts[k], pts[k + 1]
        if k == len(pts) - 2:
            # Shorten the last fixed segment by the clearance at its end (the last anchor).
            ln = math.dist(a, b)
            if ln <= clearance:
                continue
            t = (ln - clearance) / ln
            b = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
        if seg_dist(p, a, b) < clearance:
            return True
    return False


def seg_dist(p: Point, a: Point, b: Point) -> float:
    vx, vy = b[0] - a[0], b[1] - a[1]
    vv = vx * vx + vy * vy
    t = 0.0 if vv == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * vx + (p[1] - a[1]) * vy) / vv))
    return math.hypot(p[0] - a[0] - t * vx, p[1] - a[1] - t * vy)
