"""CellTracker: from a pose estimate (with covariance) and sensor events to facts about cells.

Cells are the planner's: relative to the base S (S = (0, 0), centre of cell (c, r) = S + (c D, r D)).
A fact is only stated when the estimate says which cell it concerns: the k-sigma bounding box of the
position must lie inside the cell shrunk by `margin`, and the position sigma must be under
`max_sigma`. Otherwise the tracker says "uncertain" (once per stretch of uncertainty) and nothing else,
so a drifting estimate can never mark the wrong cell covered or blocked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

Cell = tuple[int, int]

# Bearing of each body side relative to the heading (radians, CCW).
SIDES = {
    "front": 0.0,
    "front_left": math.pi / 4,
    "left": math.pi / 2,
    "front_right": -math.pi / 4,
    "right": -math.pi / 2,
    "back": math.pi,
    "back_left": 3 * math.pi / 4,
    "back_right": -3 * math.pi / 4,
}
OBSTACLE_KINDS = {"bump": "obstacle", "light": "obstacle", "wall": "obstacle", "cliff": "hazard"}
DIRS = ((1, 0), (0, 1), (-1, 0), (0, -1))  # E, N, W, S: index = round(angle / (pi/2)) mod 4


@dataclass(frozen=True, slots=True)
class CellFact:
    kind: str  # "entered" | "covered" | "obstacle" | "hazard" | "uncertain"
    cell: Cell | None
    data: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "cell": None if self.cell is None else list(self.cell), **self.data}


class CellTracker:
    def __init__(
        self,
        base: tuple[float, float],
        cell_size: float,
        max_sigma: float = 0.05,
        *,
        margin: float | None = None,
        k_sigma: float = 2.0,
        max_heading_sigma: float = math.radians(10),
        angle_guard: float = math.radians(10),
    ) -> None:
        self.base = (float(base[0]), float(base[1]))
        self.D = float(cell_size)
        self.max_sigma = float(max_sigma)
        self.margin = 0.05 * self.D if margin is None else float(margin)
        self.k = float(k_sigma)
        self.max_heading_sigma = float(max_heading_sigma)
        # A side whose bearing is within this of a diagonal could mean either of two neighbours.
        self.angle_guard = float(angle_guard)
        self.cell: Cell | None = None  # last cell the robot was certainly in
        self.covered: set[Cell] = set()
        self._uncertain = False

    def cell_of(self, x: float, y: float) -> Cell:
        return (
            math.floor((x - self.base[0]) / self.D + 0.5),
            math.floor((y - self.base[1]) / self.D + 0.5),
        )

    def cell_center(self, cell: Cell) -> tuple[float, float]:
        return (self.base[0] + cell[0] * self.D, self.base[1] + cell[1] * self.D)

    def certain_cell(self, x: float, y: float, cov) -> Cell | None:
        """The cell the k-sigma box of the position lies in (shrunk by the margin), or None."""
        sx = math.sqrt(max(0.0, float(cov[0][0])))
        sy = math.sqrt(max(0.0, float(cov[1][1])))
        if max(sx, sy) > self.max_sigma:
            return None
        cell = self.cell_of(x, y)
        cx, cy = self.cell_center(cell)
        half = self.D / 2 - self.margin
        if abs(x - cx) + self.k * sx <= half and abs(y - cy) + self.k * sy <= half:
            return cell
        return None

    def on_pose(self, x: float, y: float, theta: float, cov) -> list[CellFact]:
        cell = self.certain_cell(x, y, cov)
        if cell is None:
            sigma = math.sqrt(max(0.0, float(cov[0][0])) + max(0.0, float(cov[1][1])))
            if sigma > self.max_sigma and not self._uncertain:
                # Only an estimate too poor to place the robot is news; straddling a cell edge
                # on the way between two cells is the normal case and says nothing.
                self._uncertain = True
                return [CellFact("uncertain", None, {"sigma_m": round(sigma, 6)})]
            return []
        self._uncertain = False
        if cell == self.cell:
            return []
        self.cell = cell
        facts = [CellFact("entered", cell)]
        if cell not in self.covered:
            self.covered.add(cell)
            facts.append(CellFact("covered", cell))
        return facts

    def on_obstacle(self, x: float, y: float, theta: float, cov, side: str, kind: str) -> list[CellFact]:
        """Which 4-neighbour of the robot's cell a sensor event blocks (or marks a hazard)."""
        if side not in SIDES:
            raise ValueError(f"unknown side {side!r} (one of {', '.join(SIDES)})")
        if kind not in OBSTACLE_KINDS:
            raise ValueError(f"unknown obstacle kind {kind!r} (one of {', '.join(OBSTACLE_KINDS)})")
        cell = self.certain_cell(x, y, cov)
        sth = math.sqrt(max(0.0, float(cov[2][2]))) if len(cov) > 2 else 0.0
        if cell is None or sth > self.max_heading_sigma:
            return [CellFact("uncertain", None, {"event": kind, "side": side})]
        bearing = theta + SIDES[side]
        q = bearing / (math.pi / 2)
        k = round(q)
        # Distance (radians) from the nearest diagonal, widened by the heading uncertainty.
        off_diag = (0.5 - abs(q - k)) * (math.pi / 2)
        if off_diag < self.angle_guard + self.k * sth:
            return [CellFact("uncertain", cell, {"event": kind, "side": side, "reason": "diagonal"})]
        dc, dr = DIRS[k % 4]
        target = (cell[0] + dc, cell[1] + dr)
        return [CellFact(OBSTACLE_KINDS[kind], target, {"from": list(cell), "event": kind, "side": side})]
