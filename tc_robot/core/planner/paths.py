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

DIAGONALS = ((1, 1), (-1, 1), (-1, -1), (1, -1))
SQRT2 = math.sqrt(2.0)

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
    corner: Callable[[Cell, Cell], Cell | None] | None = None,
) -> tuple[Cell, ...] | None:
    """Fewest-steps path start -> goal (start excluded, goal included; the goal itself need not be
    passable). Among equally short paths the one hugging the straight line `line` (default
    start -> goal) wins: staying near the taut string keeps the cable where the check expects it.

    With `corner(c, q)`, a diagonal step c -> q costs sqrt(2) where it returns the cell to list
    between them (the robot drives past it diagonally), and the path is the shortest driven one.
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

    def h(c: Cell) -> float:
        dx, dy = abs(c[0] - goal[0]), abs(c[1] - goal[1])
        if corner is None:
            return dx + dy
        return max(dx, dy) + (SQRT2 - 1.0) * min(dx, dy)

    moves = NEIGHBOURS if corner is None else (*NEIGHBOURS, *DIAGONALS)
    g: dict[Cell, float] = {start: 0.0}
    parent: dict[Cell, Cell] = {}
    via: dict[Cell, Cell] = {}  # the corner listed before a cell reached diagonally
    heap = [(h(start), 0.0, start)]
    while heap:
        _, gc, c = heapq.heappop(heap)
        if c == goal:
            break
        if gc > g[c]:
            continue
        for dc, dr in moves:
            q = (c[0] + dc, c[1] + dr)
            if q != goal and not passable(q):
                continue
            if dc and dr:
                b = corner(c, q) if corner is not None else None
                if b is None:
                    continue
                step = SQRT2
            else:
                if edge_ok is not None and not edge_ok(c, q):
                    continue
                b, step = None, 1.0
            gq = gc + step + eps * off_line(q)
            if gq < g.get(q, math.inf) - 1e-12:
                g[q] = gq
                parent[q] = c
                if b is None:
                    via.pop(q, None)
                else:
                    via[q] = b
                heapq.heappush(heap, (gq + h(q), gq, q))
    if goal not in parent:
        return None
    out = [goal]
    while out[-1] != start:
        q = out[-1]
        if q in via:
            out.append(via[q])
        out.append(parent[q])
    out.reverse()
    return tuple(out[1:])


def leg_blocks(a: Cell, b: Cell) -> list[Cell]:
    """The 2x2 blocks of cells (named by their lower-left cell) whose square between centres the
    straight leg between the centres of a and b crosses, in order; none for a leg along a row or
    column (it runs on the squares' edges)."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    if dx == 0 or dy == 0:
        return []
    # Where the leg crosses the lines through cell centres; between two crossings it is inside
    # one block's square.
    ts = {0.0, 1.0}
    ts.update((x - a[0]) / dx for x in range(min(a[0], b[0]) + 1, max(a[0], b[0])))
    ts.update((y - a[1]) / dy for y in range(min(a[1], b[1]) + 1, max(a[1], b[1])))
    order = sorted(ts)
    out: list[Cell] = []
    for t0, t1 in zip(order, order[1:], strict=False):
        tm = 0.5 * (t0 + t1)
        out.append((math.floor(a[0] + tm * dx), math.floor(a[1] + tm * dy)))
    return out


def straight_leg_ok(
    a: Cell,
    b: Cell,
    cell_ok: Callable[[Cell], bool],
    edge_ok: Callable[[Cell, Cell], bool],
    block_ok: Callable[[Cell], bool] | None = None,
) -> bool:
    """Whether the robot may drive straight from the centre of cell a to that of b over floor
    that steps between `cell_ok` cells (each allowed by `edge_ok`) sweep. Along a row or column
    that is each step on the way. Otherwise each block of `leg_blocks` must have its four cells and
    its four steps allowed (and pass `block_ok`): those four steps sweep the block's square grown
    by half a cell, which holds the robot's disc at any centre inside the square."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    if dx == 0 or dy == 0:
        sx, sy = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
        c = a
        while c != b:
            q = (c[0] + sx, c[1] + sy)
            if not cell_ok(q) or not edge_ok(c, q):
                return False
            c = q
        return True
    for i, j in leg_blocks(a, b):
        if block_ok is not None and not block_ok((i, j)):
            return False
        ll, lr, ul, ur = (i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)
        if not (cell_ok(ll) and cell_ok(lr) and cell_ok(ul) and cell_ok(ur)):
            return False
        if not (edge_ok(ll, lr) and edge_ok(ul, ur) and edge_ok(ll, ul) and edge_ok(lr, ur)):
            return False
    return True


@dataclass(frozen=True, slots=True)
class Check:
    ok: bool
    reason: str  # "" | "crossing" | "length"
    cable: object  # the cable copy advanced along the path (up to the failing step)
    max_length: float
    final_length: float
    step: int  # index of the failing step, or len(path)
    final_excess: float = 0.0  # of final_length, what the reel has shown the model adds (`excess`)


def check_path(
    cable,
    start: Cell,
    path: Iterable[Cell],
    center: Callable[[Cell], Point],
    limit: float,
    clearance: float = 0.0,
    final_limit: float | None = None,
    excess: Callable[[object], float] | None = None,
) -> Check:
    """Walk a copy of `cable` along `path` from `start`; every step must not cross the cable and
    must leave it at most `limit` long (the last step at most `final_limit`, if given: a reach-in
    target, whose centre the robot stops short of). `excess(cable)`, if given, is how much of a
    cable's model length is known not to be real (the reel measured it): the limit is on the rest."""
    # `start` is where the cable copy's robot already is; kept for callers' clarity.
    del start
    cab = cable.copy()
    longest = cab.length()
    path = tuple(path)
    i = -1
    x = 0.0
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
        x = excess(cab) if excess is not None else 0.0
        if n - x > limit + 1e-9:
            return Check(False, "length", cab, longest, n, i, x)
    return Check(True, "", cab, longest, cab.length(), i + 1, x)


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
