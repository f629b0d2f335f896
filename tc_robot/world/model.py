"""The World: exact polygons (the truth) plus the D-grid the planner works on.

The grid is aligned so the base S is a cell centre; `origin` is the lower-left corner of cell (0, 0).
A cell is free when its square lies inside the boundary and overlaps neither the interior of an
obstacle nor of a drop-off area (touching an edge is fine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tc_robot.core.geometry import polygon_area

Point = tuple[float, float]
Polygon = tuple[Point, ...]

# Area fractions below this count as "no overlap": walls that sit exactly on a cell edge must not
# make the neighbouring cell blocked through float noise.
AREA_EPS = 1e-6


@dataclass(frozen=True)
class World:
    name: str
    cell_size: float
    cable_length: float
    base: Point
    boundary: Polygon
    obstacles: tuple[Polygon, ...]
    drops: tuple[Polygon, ...]
    origin: Point
    cols: int
    rows: int
    source: str = "<memory>"
    description: str = ""
    # Lazily computed free-cell raster (the dataclass is frozen, so cache in a mutable holder).
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False, hash=False)

    @property
    def base_cell(self) -> tuple[int, int]:
        return self.cell_of(*self.base)

    def cell_center(self, cell: tuple[int, int]) -> Point:
        c, r = cell
        d = self.cell_size
        return (self.origin[0] + (c + 0.5) * d, self.origin[1] + (r + 0.5) * d)

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        d = self.cell_size
        return (math.floor((x - self.origin[0]) / d), math.floor((y - self.origin[1]) / d))

    def in_grid(self, cell: tuple[int, int]) -> bool:
        return 0 <= cell[0] < self.cols and 0 <= cell[1] < self.rows

    def free_cells(self) -> np.ndarray:
        """bool [cols, rows]; a fresh copy each call (the cached raster stays untouched)."""
        if "free" not in self._cache:
            self._cache["free"] = compute_free_cells(self)
        return self._cache["free"].copy()

    def walls(self) -> list[Polygon]:
        return [self.boundary, *self.obstacles]


def grid_for(base: Point, d: float, boundary: Polygon) -> tuple[Point, int, int]:
    """Origin and extent of the grid that has `base` at a cell centre and covers `boundary`."""
    xs = [p[0] for p in boundary]
    ys = [p[1] for p in boundary]
    tol = 1e-9
    kx = math.ceil((base[0] - d / 2 - min(xs)) / d - tol)
    ky = math.ceil((base[1] - d / 2 - min(ys)) / d - tol)
    ox = base[0] - d / 2 - kx * d
    oy = base[1] - d / 2 - ky * d
    cols = max(1, math.ceil((max(xs) - ox) / d - tol))
    rows = max(1, math.ceil((max(ys) - oy) / d - tol))
    return (ox, oy), cols, rows


def compute_free_cells(world: World) -> np.ndarray:
    args = (world.origin, world.cell_size, world.cols, world.rows)
    free = cover_fraction(world.boundary, *args) >= 1.0 - AREA_EPS
    for poly in (*world.obstacles, *world.drops):
        free &= cover_fraction(poly, *args) <= AREA_EPS
    return free


def cover_fraction(poly: Polygon, origin: Point, d: float, cols: int, rows: int) -> np.ndarray:
    """Fraction of each cell's square covered by `poly` (float [cols, rows]), exact up to rounding.

    Cells no edge passes near are wholly in or out (decided by their centre); the others are
    clipped exactly (Sutherland-Hodgman of the polygon against the square gives the right area
    even for non-convex polygons).
    """
    ox, oy = origin
    frac = np.zeros((cols, rows))
    xs = ox + (np.arange(cols) + 0.5) * d
    ys = oy + (np.arange(rows) + 0.5) * d
    cx, cy = np.meshgrid(xs, ys, indexing="ij")
    frac[points_in_polygon(poly, cx, cy)] = 1.0
    near = np.zeros((cols, rows), dtype=bool)
    n = len(poly)
    pad = 1e-9 * d
    for i in range(n):
        (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % n]
        c0 = max(0, math.floor((min(x0, x1) - pad - ox) / d))
        c1 = min(cols - 1, math.floor((max(x0, x1) + pad - ox) / d))
        r0 = max(0, math.floor((min(y0, y1) - pad - oy) / d))
        r1 = min(rows - 1, math.floor((max(y0, y1) + pad - oy) / d))
        if c0 <= c1 and r0 <= r1:
            near[c0 : c1 + 1, r0 : r1 + 1] = True
    area = d * d
    for c, r in zip(*np.nonzero(near), strict=True):
        x0, y0 = ox + c * d, oy + r * d
        frac[c, r] = abs(polygon_area(clip_to_box(poly, x0, y0, x0 + d, y0 + d))) / area
    return frac


def points_in_polygon(poly: Polygon, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Even-odd rule, vectorised over arrays of points."""
    inside = np.zeros(np.shape(x), dtype=bool)
    n = len(poly)
    for i in range(n):
        (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % n]
        if y0 == y1:
            continue
        cond = (y0 > y) != (y1 > y)
        xint = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= cond & (x < xint)
    return inside


def clip_to_box(poly, xmin: float, ymin: float, xmax: float, ymax: float) -> list[Point]:
    out = list(poly)
    # Each clip edge as (inside test, intersection) on one coordinate axis.
    for axis, bound, keep_le in ((0, xmin, False), (0, xmax, True), (1, ymin, False), (1, ymax, True)):
        if not out:
            break
        src, out = out, []

        def inside(p, axis=axis, bound=bound, keep_le=keep_le):
            return p[axis] <= bound if keep_le else p[axis] >= bound

        prev = src[-1]
        for cur in src:
            if inside(cur):
                if not inside(prev):
                    out.append(_cut(prev, cur, axis, bound))
                out.append(cur)
            elif inside(prev):
                out.append(_cut(prev, cur, axis, bound))
            prev = cur
    return out


def _cut(p: Point, q: Point, axis: int, bound: float) -> Point:
    t = (bound - p[axis]) / (q[axis] - p[axis])
    x = p[0] + t * (q[0] - p[0])
    y = p[1] + t * (q[1] - p[1])
    return (bound, y) if axis == 0 else (x, bound)
