"""The interface every planner (tc, offline, greedy) offers the daemon and the ideal simulation.

Driving protocol (all planners):
  1. `start()`: the robot stands at S (cell (0, 0) in planner coordinates).
  2. `on_arrival((0, 0), neighbours)`: report what was sensed at S.
  3. loop: `a = next_action()`; None means done (at S, cable retracted). Otherwise drive through
     `a.path` (4-adjacent cells, the current one excluded, ending at `a.target`) and call
     `on_arrival(cell, {})` for every intermediate cell entered and `on_arrival(a.target, nb)` with
     the sensed 4-neighbour states at the target (FREE or OBSTACLE; missing ones stay unknown).
     Intermediate cells may also carry neighbours (used if given). A failed move into a cell
     (bump) is reported with `on_blocked(current_cell, blocked_cell)`; the rest of the action is
     then void and `next_action()` replans. With `step_only=True` only that step is barred (what
     stopped the robot is in its own cell's far part), and the cell stays open from other sides.
     The cells listed in `a.cut` are corners not driven through: the robot drives straight to the
     centres of `a.driven()` (a step is then a straight leg over covered cells: a diagonal across
     a 2x2 block, by default) and reports arrivals at those cells only.
Retreat actions look like travel actions (kind "retreat"): a path back along the cable.
A travel action may carry `stop_at`: the target cell's centre is out of the cable's reach under the
margin, so the last step ends at that point inside the cell (a "reach-in") instead of its centre.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from tc_robot.core.grid import KnownGrid

Cell = tuple[int, int]
Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class CableExcess:
    """What the daemon's reel shows of how much longer the planner's cable model is than the real
    cable (metres), for model cables that wrap `anchors` first: the real cable wraps the real
    corners behind them, the last of which is estimated at `corner`.

    `prefix` is the model's length from S to anchors[-1] less the real length from S to `corner`
    (the payout less |corner - robot| when measured, the robot at `robot`); `sigma` is its
    standard deviation from the payout and the pose, `sigma_corner` the corner's."""

    anchors: tuple[Point, ...]
    corner: Point
    prefix: float
    robot: Point
    sigma: float
    sigma_corner: float

    def of(self, points: Sequence[Point], cell_size: float, slack: float = 0.0) -> float:
        """How much longer than the real cable a model cable through `points` (S, its anchors, the
        robot) is known to be: zero unless it wraps `anchors` a1..aj first.

        The real cable runs from S round the real corners to cj (`corner`), `prefix` shorter than
        the model's to aj, and on from cj no longer than the model's way on from aj with cj -> aj
        put first: the model is longer by at least prefix - |aj cj|. Or, with the chord cj -> q to
        the model's next point q (a corner or the robot) in place of cj -> aj -> q: prefix +
        |aj q| - |cj q|, less what the real cable can lose hugging a round obstacle no wider than
        a cell past cj (cell_size (phi - sin phi), phi the turn of the direction from cj between
        the robot when measured and q). The larger, less three sigmas (cj's error counts twice
        through aj, by the turn through the chord) and `slack`."""
        k = len(self.anchors)
        if len(points) < k + 2:
            return 0.0
        for a, b in zip(points[1 : k + 1], self.anchors, strict=True):
            if abs(a[0] - b[0]) > 1e-6 or abs(a[1] - b[1]) > 1e-6:
                return 0.0
        q, c, a = points[k + 1], self.corner, self.anchors[-1]
        best = self.prefix - math.dist(a, c) - 3.0 * (self.sigma + 2.0 * self.sigma_corner)  # via aj
        dq, dr = math.dist(c, q), math.dist(c, self.robot)
        if dq > 0 and dr > 0:
            ux = (q[0] - c[0]) / dq - (self.robot[0] - c[0]) / dr
            uy = (q[1] - c[1]) / dq - (self.robot[1] - c[1]) / dr
            chord = math.hypot(ux, uy)  # 2 sin(phi / 2)
            phi = 2.0 * math.asin(min(1.0, chord / 2.0))
            arc = cell_size * (phi - math.sin(phi))
            best = max(
                best,
                self.prefix + math.dist(a, q) - dq - arc - 3.0 * (self.sigma + self.sigma_corner * chord),
            )
        return max(0.0, best - slack)


@dataclass(frozen=True, slots=True)
class Action:
    kind: str  # "travel" | "retreat"
    path: tuple[Cell, ...]  # cells in order, current cell excluded, ending at target
    target: Cell
    stop_at: Point | None = None  # metres: where the last step stops short of the centre
    # Indices into `path` of corner cells the robot does not drive through: it goes straight from
    # the cell before to the cell after, over covered cells (`TCPlanner._corner_cuts`).
    cut: tuple[int, ...] = ()

    def driven(self) -> tuple[Cell, ...]:
        """The cells whose centres the robot drives to, in order (`path` less the cut corners)."""
        if not self.cut:
            return self.path
        cut = set(self.cut)
        return tuple(c for i, c in enumerate(self.path) if i not in cut)

    def to_dict(self) -> dict:
        out = {"kind": self.kind, "path": [list(c) for c in self.path], "target": list(self.target)}
        if self.stop_at is not None:
            out["stop_at"] = [round(self.stop_at[0], 6), round(self.stop_at[1], 6)]
        if self.cut:
            out["cut"] = list(self.cut)
        return out


class Planner(Protocol):
    grid: KnownGrid
    events: list

    def start(self, base_cell: Cell | None = None) -> list: ...

    def next_action(self) -> Action | None: ...

    def on_arrival(self, cell: Cell, neighbours: dict[Cell, int]) -> list: ...

    def on_blocked(self, cell: Cell, blocked_cell: Cell, *, step_only: bool = False) -> list: ...

    def cable_points(self) -> list[Point]: ...

    def pop_events(self) -> list: ...


def make_planner(
    name: str,
    base: Point,
    cell_size: float,
    cable_length: float,
    *,
    margin: float = 0.0,
    world=None,
) -> Planner:
    """ "tc" | "offline" (needs `world`: the full map) | "greedy"."""
    if name == "tc":
        from tc_robot.core.planner.tc import TCPlanner

        return TCPlanner(base, cell_size, cable_length, margin=margin)
    if name == "greedy":
        from tc_robot.core.planner.greedy import GreedyPlanner

        return GreedyPlanner(base, cell_size, cable_length, margin=margin)
    if name == "offline":
        if world is None:
            raise ValueError("the offline planner needs the world (full map)")
        from tc_robot.core.planner.offline import OfflinePlanner

        return OfflinePlanner(base, cell_size, cable_length, margin=margin, world=world)
    raise ValueError(f"unknown planner {name!r} (tc, offline, greedy)")
