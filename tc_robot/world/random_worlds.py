"""Seeded random worlds for property tests and benchmarks.

`random_world(seed, kind)` is a pure function of its arguments (numpy Generator from the seed).
Every world is valid: S is the centre of a free cell in the largest free 4-connected region.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from tc_robot.core.geometry import cells_to_squares
from tc_robot.world.load import build_world
from tc_robot.world.model import Point, Polygon, World

KINDS = ("room", "boxes", "polygons", "internal", "corridors")
CELL_SIZES = (0.3, 0.34, 0.4)


def random_world(seed: int, kind: str | None = None) -> World:
    rng = np.random.default_rng(seed)
    if kind is None:
        kind = KINDS[int(rng.integers(len(KINDS)))]
    if kind not in KINDS:
        raise ValueError(f"unknown random world kind {kind!r} (use one of {', '.join(KINDS)})")
    d = float(rng.choice(CELL_SIZES))
    cols, rows = (int(v) for v in rng.integers(6, 26, size=2))
    boundary, obstacles = _MAKERS[kind](rng, d, cols, rows)
    length = float(rng.integers(3, 26)) * d
    name = f"random-{kind}-{seed}"
    src = f"<random_world({seed}, {kind!r})>"
    # Provisional world on the (0, 0)-aligned grid, then S moves to a free cell of the largest region.
    probe = World(
        name, d, length, (d / 2, d / 2), boundary, tuple(obstacles), (), (0.0, 0.0), cols, rows, src
    )
    free = probe.free_cells()
    cells = _largest_region(free)
    if not cells:  # everything blocked: drop the obstacles (keeps "always valid")
        obstacles, cells = [], _largest_region(dataclasses.replace(probe, obstacles=()).free_cells())
    c, r = cells[int(rng.integers(len(cells)))]
    base = ((c + 0.5) * d, (r + 0.5) * d)
    desc = f"random {kind} world, seed {seed}"
    return build_world(src, name, desc, d, length, base, boundary, obstacles, [], None)


def _rect(x0: float, y0: float, x1: float, y1: float) -> Polygon:
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def _room(rng, d, cols, rows):
    # Walls off the cell edges: the last column/row may be partly outside.
    w = (cols - rng.uniform(0.0, 0.7)) * d
    h = (rows - rng.uniform(0.0, 0.7)) * d
    return _rect(0.0, 0.0, w, h), []


def _boxes(rng, d, cols, rows):
    mask = np.zeros((cols, rows), dtype=bool)
    for _ in range(int(rng.integers(1, max(2, cols * rows // 25)))):
        w, h = (int(v) for v in rng.integers(1, 4, size=2))
        c, r = int(rng.integers(0, cols - w + 1)), int(rng.integers(0, rows - h + 1))
        mask[c : c + w, r : r + h] = True
    return _rect(0.0, 0.0, cols * d, rows * d), cells_to_squares(mask, (0.0, 0.0), d)


def _polygons(rng, d, cols, rows):
    w, h = cols * d, rows * d
    obstacles: list[Polygon] = []
    for _ in range(int(rng.integers(1, max(2, cols * rows // 30)))):
        radius = rng.uniform(0.4, 1.6) * d
        cx, cy = rng.uniform(radius, w - radius), rng.uniform(radius, h - radius)
        n = int(rng.integers(3, 8))
        # Sorted random angles give a simple star-shaped polygon; jittered radii make some non-convex.
        angles = np.sort(rng.uniform(0.0, 2 * math.pi, size=n))
        if np.min(np.diff(np.concatenate((angles, [angles[0] + 2 * math.pi])))) < 0.2:
            angles = np.linspace(0.0, 2 * math.pi, n, endpoint=False) + rng.uniform(0, 1)
        radii = radius * rng.uniform(0.5, 1.0, size=n)
        pts: tuple[Point, ...] = tuple(
            (float(cx + rr * math.cos(a)), float(cy + rr * math.sin(a)))
            for a, rr in zip(angles, radii, strict=True)
        )
        obstacles.append(pts)
    return _rect(0.0, 0.0, w, h), obstacles


def _internal(rng, d, cols, rows):
    # Boxes at least one cell away from the walls, so each is an island the cable can wrap.
    mask = np.zeros((cols, rows), dtype=bool)
    for _ in range(int(rng.integers(1, max(2, cols * rows // 40)))):
        w, h = (int(v) for v in rng.integers(1, 4, size=2))
        if cols - w - 1 <= 1 or rows - h - 1 <= 1:
            continue
        c, r = int(rng.integers(1, cols - w)), int(rng.integers(1, rows - h))
        mask[c : c + w, r : r + h] = True
    return _rect(0.0, 0.0, cols * d, rows * d), cells_to_squares(mask, (0.0, 0.0), d)


def _corridors(rng, d, cols, rows):
    # Walls on every other column leave D-wide corridors; gaps punched at random link them.
    mask = np.zeros((cols, rows), dtype=bool)
    for c in range(1, cols - 1, 2):
        mask[c, :] = True
        for _ in range(int(rng.integers(1, 3))):
            mask[c, int(rng.integers(0, rows))] = False
    return _rect(0.0, 0.0, cols * d, rows * d), cells_to_squares(mask, (0.0, 0.0), d)


_MAKERS = {
    "room": _room,
    "boxes": _boxes,
    "polygons": _polygons,
    "internal": _internal,
    "corridors": _corridors,
}


def _largest_region(free: np.ndarray) -> list[tuple[int, int]]:
    seen = np.zeros_like(free)
    best: list[tuple[int, int]] = []
    cols, rows = free.shape
    for start in zip(*np.nonzero(free), strict=True):
        if seen[start]:
            continue
        region, queue = [], deque([start])
        seen[start] = True
        while queue:
            c, r = queue.popleft()
            region.append((int(c), int(r)))
            for dc, dr in ((1, 0), (0, 1), (-1, 0), (0, -1)):
                n = (c + dc, r + dr)
                if 0 <= n[0] < cols and 0 <= n[1] < rows and free[n] and not seen[n]:
                    seen[n] = True
                    queue.append(n)
        if len(region) > len(best):
            best = region
    return best
