"""The referee: ground truth about a run, from the true robot centre and the true cable.

It is fed by the emulator's physics (small steps) and by the planner's ideal simulation
(cell-centre to cell-centre moves); both print `report()` as their last JSON line.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from tc_robot.world.model import Point, World

# Sub-cells per cell side for the swept-footprint raster (the issue asks for D/8 or finer); a power
# of two keeps the raster points off the cell edges and centres, where footprints start and end.
AREA_SUBDIV = 16
# Collision calls closer together than this belong to one contact (callers may call every step).
COLLISION_DEBOUNCE_S = 0.1
RETURN_PAYOUT_M = 0.05
# Footprint capsules are marked in batches of up to this many, over a union box of at most this
# many raster points (consecutive capsules of a path overlap: the union stays small).
SWEEP_BATCH = 8
SWEEP_BOX_POINTS = 2048
REACH_EPS = 1e-9


class _Crossable(Protocol):
    def crossing(self, a: Point, b: Point) -> bool: ...


def accessible_cells(world: World) -> np.ndarray:
    """bool [cols, rows]: free, 4-connected to S through free cells, centre within L of S
    along the shortest path through the union of free cell squares (core.potential)."""
    from tc_robot.core.potential import geodesic_field

    free = world.free_cells()
    base = world.base_cell
    if not free[base]:
        return np.zeros_like(free)
    field = geodesic_field(free, base, world.cell_size, world.origin)
    # Connectivity is checked here too, so the count never hinges on how the potential treats
    # cells that touch only at a corner.
    return connected_to(free, base) & (np.asarray(field.dist) <= world.cable_length + REACH_EPS)


def connected_to(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Cells 4-connected to `start` through free cells."""
    seen = np.zeros_like(free, dtype=bool)
    cols, rows = free.shape
    seen[start] = True
    stack = [start]
    while stack:
        c, r = stack.pop()
        for n in ((c + 1, r), (c, r + 1), (c - 1, r), (c, r - 1)):
            if 0 <= n[0] < cols and 0 <= n[1] < rows and free[n] and not seen[n]:
                seen[n] = True
                stack.append(n)
    return seen


class Referee:
    def __init__(self, world: World, robot_diameter: float | None = None) -> None:
        self.world = world
        self.diameter = float(robot_diameter if robot_diameter is not None else world.cell_size)
        self.accessible = accessible_cells(world)
        self.entered = np.zeros((world.cols, world.rows), dtype=bool)  # every cell the centre entered
        k = AREA_SUBDIV
        self._pitch = world.cell_size / k
        self._swept = np.zeros((world.cols * k, world.rows * k), dtype=bool)
        # Raster point coordinates along each axis (what _sweep slices; same values as computing
        # ox + (np.arange(i0, i1) + 0.5) * pitch for each call).
        self._xs = world.origin[0] + (np.arange(self._swept.shape[0]) + 0.5) * self._pitch
        self._ys = world.origin[1] + (np.arange(self._swept.shape[1]) + 0.5) * self._pitch
        self._acc_fine = np.kron(self.accessible, np.ones((k, k), dtype=bool))
        self._ii = np.arange(max(self._swept.shape), dtype=float)  # raster indices, for box masks
        self._pending: list[tuple[float, ...]] = []  # capsules not yet marked (see _sweep)
        self._pending_box = (0, 0, 0, 0)  # the union of their raster boxes
        self.path_length_m = 0.0
        self.cable_crossings = 0
        self._crossing_prev = False
        self.max_payout_m = 0.0
        self.payout_m = 0.0
        self.over_tension_events = 0
        self._over_prev = False
        self.collisions = 0
        self._last_collision_t: float | None = None
        self.pose: Point | None = None
        self._mark_from: Point | None = None  # start of the not-yet-rasterised stretch of path
        self.t = 0.0

    # ------------------------------------------------------------ inputs

    def on_motion(self, t: float, p_from: Point, p_to: Point, cable: _Crossable | None) -> None:
        """The true centre moved straight p_from -> p_to; `cable` is the true cable before the move."""
        self.t = max(self.t, t)
        step = math.dist(p_from, p_to)
        self.path_length_m += step
        crossed = bool(cable is not None and step > 0 and cable.crossing(p_from, p_to))
        # A physical crossing may show in two successive small steps (one ends on the cable);
        # count runs of crossing steps once. Cell-sized steps (ideal simulation) are each an event.
        if crossed and (not self._crossing_prev or step >= self.world.cell_size / 2):
            self.cable_crossings += 1
        self._crossing_prev = crossed
        self._enter_cells(p_from, p_to)
        if self.pose is None or math.dist(self.pose, p_from) > 1e-9:
            # First call or a jump: finish the pending stretch, start a new one at p_from.
            if self._mark_from is not None and self.pose is not None:
                self._sweep(self._mark_from, self.pose)
            self._mark_from = p_from
        self.pose = (float(p_to[0]), float(p_to[1]))
        if math.dist(self._mark_from, self.pose) >= self._pitch:
            self._sweep(self._mark_from, self.pose)
            self._mark_from = self.pose

    def on_true_pose(self, t: float, x: float, y: float, theta: float = 0.0, cable=None) -> None:
        """Pose-stream form: a motion from the last pose (the first call only places the robot)."""
        if self.pose is None:
            self.pose = self._mark_from = (float(x), float(y))
            self._enter_cells(self.pose, self.pose)
            self._sweep(self.pose, self.pose)
            self.t = max(self.t, t)
            return
        self.on_motion(t, self.pose, (x, y), cable)

    def on_tether(self, t: float, payout_m: float, over_tension: bool) -> None:
        self.t = max(self.t, t)
        self.payout_m = float(payout_m)
        self.max_payout_m = max(self.max_payout_m, self.payout_m)
        if over_tension and not self._over_prev:
            self.over_tension_events += 1
        self._over_prev = bool(over_tension)

    def on_collision(self, t: float | None = None) -> None:
        if t is None:
            self.collisions += 1
            return
        if self._last_collision_t is None or t - self._last_collision_t > COLLISION_DEBOUNCE_S:
            self.collisions += 1
        self._last_collision_t = t

    # ------------------------------------------------------------ output

    def report(
        self, t: float | None = None, pose: tuple[float, ...] | None = None, payout_m: float | None = None
    ) -> dict[str, Any]:
        w = self.world
        t = self.t if t is None else float(t)
        if self._mark_from is not None and self.pose is not None:
            self._sweep(self._mark_from, self.pose)
            self._mark_from = self.pose
        if pose is not None:
            end = (float(pose[0]), float(pose[1]))
            self._enter_cells(end, end)
            self._sweep(end, end)
        else:
            end = self.pose if self.pose is not None else w.base
        self._flush_sweeps()
        payout = self.payout_m if payout_m is None else float(payout_m)
        n_acc = int(self.accessible.sum())
        visited = int((self.entered & self.accessible).sum())
        lower = n_acc * w.cell_size
        acc_fine = int(self._acc_fine.sum())
        swept = int((self._swept & self._acc_fine).sum())
        return {
            "world": w.name,
            "accessible_cells": n_acc,
            "visited_cells": visited,
            "coverage": visited / n_acc if n_acc else 0.0,
            "area_coverage": swept / acc_fine if acc_fine else 0.0,
            "path_length_m": float(self.path_length_m),
            "lower_bound_m": float(lower),
            "ratio": float(self.path_length_m / lower) if lower else 0.0,
            "cable_crossings": int(self.cable_crossings),
            "max_payout_m": float(self.max_payout_m),
            "cable_length_m": float(w.cable_length),
            "over_tension_events": int(self.over_tension_events),
            "collisions": int(self.collisions),
            "returned_to_base": bool(
                math.dist(end, w.base) <= w.cell_size / 2 + 1e-9 and payout < RETURN_PAYOUT_M
            ),
            "sim_time_s": float(t),
        }

    # ------------------------------------------------------------ internals

    def _enter_cells(self, a: Point, b: Point) -> None:
        """Mark every cell the segment a-b passes through (exact: split at grid lines)."""
        w = self.world
        ca, cb = w.cell_of(*a), w.cell_of(*b)
        if ca == cb:
            self._mark_cell(ca)
            return
        d = w.cell_size
        ts = {0.0, 1.0}
        for axis in (0, 1):
            lo, hi = sorted((a[axis], b[axis]))
            if hi == lo:
                continue
            o = w.origin[axis]
            for k in range(math.ceil((lo - o) / d), math.floor((hi - o) / d) + 1):
                ts.add(((o + k * d) - a[axis]) / (b[axis] - a[axis]))
        ts_sorted = sorted(x for x in ts if 0.0 <= x <= 1.0)
        self._mark_cell(ca)
        self._mark_cell(cb)
        for t0, t1 in zip(ts_sorted, ts_sorted[1:], strict=False):
            tm = (t0 + t1) / 2
            self._mark_cell(w.cell_of(a[0] + tm * (b[0] - a[0]), a[1] + tm * (b[1] - a[1])))

    def _mark_cell(self, cell: tuple[int, int]) -> None:
        if self.world.in_grid(cell):
            self.entered[cell] = True

    def _sweep(self, a: Point, b: Point) -> None:
        """Mark raster points within the footprint radius of segment a-b (the swept capsule).

        Capsules are queued and marked a batch at a time (_flush_sweeps): for a capsule of a few
        hundred raster points numpy's cost per call, not the arithmetic, is what counts.
        """
        h = self._pitch
        ox, oy = self.world.origin
        r = self.diameter / 2
        nx, ny = self._swept.shape
        i0 = max(0, math.floor((min(a[0], b[0]) - r - ox) / h))
        i1 = min(nx, math.ceil((max(a[0], b[0]) + r - ox) / h) + 1)
        j0 = max(0, math.floor((min(a[1], b[1]) - r - oy) / h))
        j1 = min(ny, math.ceil((max(a[1], b[1]) + r - oy) / h) + 1)
        if i0 >= i1 or j0 >= j1:
            return
        ax, ay = a
        vx, vy = b[0] - ax, b[1] - ay
        vv = vx * vx + vy * vy
        if not vv > 0:
            vx = vy = 0.0  # a point: the projection is a itself (s = 0), as for any vv = 0
            vv = 1.0
        pend = self._pending
        if pend:
            u0, u1, v0, v1 = self._pending_box
            u0, u1, v0, v1 = min(u0, i0), max(u1, i1), min(v0, j0), max(v1, j1)
            if (u1 - u0) * (v1 - v0) > SWEEP_BOX_POINTS:  # far apart: mark what is queued first
                self._flush_sweeps()
                u0, u1, v0, v1 = i0, i1, j0, j1
        else:
            u0, u1, v0, v1 = i0, i1, j0, j1
        self._pending.append((ax, ay, vx, vy, vv, i0, i1, j0, j1))
        self._pending_box = (u0, u1, v0, v1)
        if len(self._pending) >= SWEEP_BATCH:
            self._flush_sweeps()

    def _flush_sweeps(self) -> None:
        """Mark the queued capsules: each point of each capsule's own box whose distance to its
        segment is below the radius, with the same arithmetic per point as one capsule at a time
        (the batch is a leading array axis over the union of the boxes)."""
        pend = self._pending
        if not pend:
            return
        self._pending = []
        i0, i1, j0, j1 = self._pending_box
        patch = self._swept[i0:i1, j0:j1]
        if patch.all():
            return  # revisiting: nothing left to mark
        ax, ay, vx, vy, vv, bi0, bi1, bj0, bj1 = np.array(pend).T[:, :, None, None]  # each (k, 1, 1)
        xs = self._xs[None, i0:i1, None]
        ys = self._ys[None, None, j0:j1]
        s = ((xs - ax) * vx + (ys - ay) * vy) / vv
        np.maximum(s, 0.0, out=s)
        np.minimum(s, 1.0, out=s)
        dx = xs - (ax + s * vx)
        dy = ys - (ay + s * vy)
        r = self.diameter / 2
        hit = dx * dx + dy * dy < r * r
        if len(pend) > 1:  # keep each capsule to its own box
            ii = self._ii[None, i0:i1, None]
            jj = self._ii[None, None, j0:j1]
            hit &= (ii >= bi0) & (ii < bi1)
            hit &= (jj >= bj0) & (jj < bj1)
        patch |= hit.any(axis=0)
