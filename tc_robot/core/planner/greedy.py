"""GreedyPlanner: the online baseline. Always the nearest reachable uncovered cell (travel steps
through covered cells), under the same cable rules as TC, with no contours and no corridors."""

from __future__ import annotations

import math

from tc_robot.core.planner.paths import bfs
from tc_robot.core.planner.tc import TCPlanner

Cell = tuple[int, int]


class GreedyPlanner(TCPlanner):
    name = "greedy"
    use_corridors = False
    window_cells = math.inf

    def _candidates(self, cid: int, dist: dict[Cell, int]) -> list[Cell]:
        cells = [c for c in self.open if self.label.get(c) == cid and c not in self.deferred]
        # Ranked by steps that ignore saddle lines (greedy knows no contours), not TC's dist.
        dist = bfs(self.cell, self._covered)
        return sorted(cells, key=lambda c: (self._steps_to(c, dist), round(self.grid.vbar(c), 9), c))
