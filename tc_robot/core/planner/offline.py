"""OfflinePlanner: the paper's off-line methodology (section III) with the full map known.

M starts as the true map: V̄ is the true potential V from the start, every internal obstacle and its
saddle line is known before the first move, and saddle lines are virtual boundaries from the outset.

The sweep: when the accessible cells admit a path from S through every one of them (the grid is
bipartite, so the two colour counts must allow it), it is searched for directly: a depth-first
search that prefers the neighbour with the fewest free neighbours left (Warnsdorff), then the lower
V (the paper's increasing contours), checks every step against the cable (length and crossing)
and backtracks out of dead ends. That is the paper's Fig. 4 behaviour: every free cell visited
exactly once, then the retreat along the cable. Without such a path (or past the search budget) it
falls back to the contour and corridor machinery shared with TC.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from tc_robot.core.grid import COVERED, FREE, NEIGHBOURS, OBSTACLE
from tc_robot.core.planner import events as ev
from tc_robot.core.planner.base import Action
from tc_robot.core.planner.tc import TCPlanner

Cell = tuple[int, int]
# Node expansions of the sweep search before giving up (a few seconds in CPython), and the
# largest accessible area it is tried on (the search is exponential in the worst case).
SEARCH_BUDGET = 20000
SEARCH_MAX_CELLS = 150


class OfflinePlanner(TCPlanner):
    name = "offline"
    sweep_slack = 2.0  # cells of cable beyond V a sweep may carry (keeps the search in good classes)

    def __init__(self, base, cell_size, cable_length, *, margin: float = 0.0, world) -> None:
        super().__init__(base, cell_size, cable_length, margin=margin)
        free = world.free_cells()
        bc = world.base_cell
        for i in range(world.cols):
            for j in range(world.rows):
                self.grid.set_state((i - bc[0], j - bc[1]), FREE if free[i, j] else OBSTACLE)
        self._static = False
        self.sweep: list[Cell] | None = None

    def start(self, base_cell=None) -> list:
        mark = len(self.events)
        super().start(base_cell)
        self._recompute_vbar()
        self._static = True  # the map never changes: V is computed once
        self._detect_holes((0, 0), None)
        self.sweep = self._search_sweep()
        return self.events[mark:]

    def _recompute_vbar(self) -> None:
        if not self._static:
            super()._recompute_vbar()

    def _sense(self, cell: Cell, neighbours: dict) -> list[Cell]:
        # The map is known: "sensing" only tells which free neighbours join the frontier.
        out = []
        for dc, dr in NEIGHBOURS:
            q = (cell[0] + dc, cell[1] + dr)
            if self.grid.state(q) == FREE and q not in self.open and q not in self.unreach:
                out.append(q)
        return out

    def next_action(self) -> Action | None:
        if self.sweep:
            while self.sweep and self.grid.state(self.sweep[0]) == COVERED:
                self.sweep.pop(0)
            if self.sweep:
                c = self.sweep.pop(0)
                if abs(c[0] - self.cell[0]) + abs(c[1] - self.cell[1]) == 1:
                    if self._cable_dirty:
                        self._rebuild_cable()
                    self._emit(ev.Extract(c, self.grid.vbar(c), -1))
                    self.cable.copy()  # (the check was done by the search)
                    self._emit(ev.Travel(c, (c,), self.D, self.cable.length_if(self._center(c))))
                    self.plan = [c]
                    return Action("travel", (c,), c)
                self.sweep = None  # off the sweep (a bump?): the general machinery takes over
        return super().next_action()

    # ------------------------------------------------------------------ the sweep search
    def _accessible(self) -> list[Cell]:
        lo, f = self._field
        dist = np.asarray(f.dist)
        ii, jj = np.nonzero(np.isfinite(dist) & (dist <= self.limit + 1e-9))
        return sorted((int(i) + lo[0], int(j) + lo[1]) for i, j in zip(ii, jj, strict=True))

    def _search_sweep(self) -> list[Cell] | None:
        cells = self._accessible()
        n = len(cells)
        if n <= 1 or n > SEARCH_MAX_CELLS:
            return None
        same = sum(1 for c in cells if (c[0] + c[1]) % 2 == 0)  # S = (0, 0) has colour 0
        if same not in (n - same, n - same + 1):
            return None  # a path through every cell from S cannot exist (bipartite colours)
        todo = set(cells)
        todo.discard((0, 0))

        def free_nbrs(c: Cell) -> list[Cell]:
            return [q for q in ((c[0] + d[0], c[1] + d[1]) for d in NEIGHBOURS) if q in todo]

        def connected(head: Cell) -> bool:
            if not todo:
                return True
            seen = set()
            queue = deque(free_nbrs(head))
            seen.update(queue)
            while queue:
                c = queue.popleft()
                for q in free_nbrs(c):
                    if q not in seen:
                        seen.add(q)
                        queue.append(q)
            return len(seen) == len(todo)

        def dead_ends(head: Cell) -> int:
            # Cells with at most one way in (not counting the head) must end the path: more
            # than one of them means this branch is dead.
            near = set(free_nbrs(head))
            return sum(1 for c in todo if c not in near and len(free_nbrs(c)) <= 1)

        def order(head: Cell) -> list[Cell]:
            return sorted(free_nbrs(head), key=lambda q: (len(free_nbrs(q)), round(self.grid.vbar(q), 9), q))

        path: list[Cell] = [(0, 0)]
        cables = [self.cable.copy()]
        stack = [order((0, 0))]
        budget = SEARCH_BUDGET
        while stack and todo:
            budget -= 1
            if budget < 0:
                return None
            if not stack[-1]:
                stack.pop()
                cables.pop()
                todo.add(path.pop())
                continue
            q = stack[-1].pop(0)
            cab = cables[-1].copy()
            p = self._center(q)
            if cab.move_to(p).crossed or cab.length() > self.limit + 1e-9:
                continue
            if cab.length() > self.grid.vbar(q) + self.sweep_slack * self.D:
                continue  # wound round an obstacle the long way: such branches die at the far cells
            todo.discard(q)
            if dead_ends(q) > 1 or not connected(q):
                todo.add(q)
                continue
            path.append(q)
            cables.append(cab)
            stack.append(order(q))
        if todo:
            return None
        return path[1:]
