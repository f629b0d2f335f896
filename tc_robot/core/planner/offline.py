"""OfflinePlanner: the paper's off-line methodology (section III) with the full map known.

The same machinery as TC, but M starts as the true map: V̄ is the true potential V from the start,
every internal obstacle and its saddle line is known before the first move, and the saddle lines
are virtual boundaries from the outset. The robot follows increasing contours of V within one
corridor, stacks the others at split cells, and visits each free cell once when no D-wide corridor
forces it back (paper Fig. 4).
"""

from __future__ import annotations

from tc_robot.core.grid import COVERED, FREE, NEIGHBOURS, OBSTACLE
from tc_robot.core.planner.tc import TCPlanner

Cell = tuple[int, int]


class OfflinePlanner(TCPlanner):
    name = "offline"

    def __init__(self, base, cell_size, cable_length, *, margin: float = 0.0, world) -> None:
        super().__init__(base, cell_size, cable_length, margin=margin)
        free = world.free_cells()
        bc = world.base_cell
        for i in range(world.cols):
            for j in range(world.rows):
                self.grid.set_state((i - bc[0], j - bc[1]), FREE if free[i, j] else OBSTACLE)
        self._static = False

    def start(self, base_cell=None) -> list:
        mark = len(self.events)
        super().start(base_cell)
        self._recompute_vbar()
        self._static = True  # the map never changes: V is computed once
        self._detect_holes((0, 0), None)
        return self.events[mark:]

    def _recompute_vbar(self) -> None:
        if not self._static:
            super()._recompute_vbar()

    def _sense(self, cell: Cell, neighbours: dict) -> list[Cell]:
        # The map is known: "sensing" only discovers which free neighbours join the frontier.
        out = []
        for dc, dr in NEIGHBOURS:
            q = (cell[0] + dc, cell[1] + dr)
            if self.grid.state(q) == FREE and q not in self.open and q not in self.unreach:
                out.append(q)
        return out

    def _covered(self, cell: Cell) -> bool:
        return self.grid.state(cell) == COVERED
