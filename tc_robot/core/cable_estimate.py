"""The cable as the localizer sees it: taut over the obstacles the robot has found, to the pose estimate.

The planner keeps a conservative model (every cell not known free blocks the cable), which is right
for deciding whether a move is safe but wrong for predicting what the reel reads: in an open room
the real cable runs straight across cells the robot has not sensed yet. For the payout measurement
the cable is wrapped only over cells known to be obstacles, and moved with the pose estimate
every frame, so wrap and unwrap happen where the robot really is, not where the planner's cell is.
"""

from __future__ import annotations

import math

import numpy as np

from tc_robot.core.cable import Cable
from tc_robot.core.grid import OBSTACLE, KnownGrid

Point = tuple[float, float]
PAD = 4  # cells of assumed-free margin around the known window (outside the array blocks)


class EstimatedCable:
    def __init__(self, grid: KnownGrid) -> None:
        self.grid = grid
        self._obstacles = -1
        self._window: tuple | None = None
        self.cable = Cable(grid.base)
        self.rebuilds = 0

    def _refresh(self) -> None:
        g = self.grid
        n = g.count(OBSTACLE)
        lo, cols, rows = g.window(pad=PAD)
        if n == self._obstacles and self._window is not None:
            wlo, wc, wr = self._window
            inside = wlo[0] <= lo[0] + 1 and wlo[1] <= lo[1] + 1
            inside = inside and wlo[0] + wc >= lo[0] + cols - 1 and wlo[1] + wr >= lo[1] + rows - 1
            if inside:
                return
        # Rebuild over the new obstacle set, replaying the old cable's points: they lie in space
        # the robot has covered, which no newly found obstacle overlaps, so the homotopy is kept.
        self.cable = self._replayed(self.cable.points())
        self._obstacles = n
        self.rebuilds += 1

    def _replayed(self, points: list[Point]) -> Cable:
        g = self.grid
        lo, cols, rows = g.window(pad=2 * PAD)
        blocked = np.asarray(g.states_in(lo, cols, rows) == OBSTACLE)
        cab = Cable.from_cells(g.base, blocked, g.window_origin(lo), g.cell_size)
        for p in points[1:]:
            cab.move_to(p)
        self._window = (lo, cols, rows)
        return cab

    def lengths_dropping(self, p: Point) -> list[float]:
        """The cable's length to p with its last k wrap corners let go of, for k = 0, 1, ... ."""
        return [self.cable.length_dropping(k, p) for k in range(len(self.cable.anchors))]

    def _dropping(self, k: int, p: Point) -> Cable | None:
        """The cable rebuilt over the same obstacles through all but its last k wrap corners, then
        p; None unless that gives exactly those corners back (a taut cable holds them all)."""
        keep = self.cable.anchors[: len(self.cable.anchors) - k]
        if k <= 0 or not keep:
            return None
        self._refresh()
        cab = self._replayed([*keep, p])
        if len(cab.anchors) != len(keep) or any(
            math.dist(u, v) > 1e-6 for u, v in zip(cab.anchors, keep, strict=True)
        ):
            return None
        return cab

    def holds_dropping(self, k: int, p: Point) -> bool:
        """Whether the cable without its last k wrap corners, to p, would hold the ones kept (k = 0:
        the cable as it is). Without the later corners an earlier one may not be in the way of
        the straight line any more (a hairpin round a corner): the real cable cannot be so."""
        return k == 0 or self._dropping(k, p) is not None

    def drop_last(self, k: int, p: Point) -> bool:
        """Let go of the last k wrap corners: the cable runs straight from the one before to p.
        False (and nothing changed) if the corners kept would not hold (holds_dropping)."""
        cab = self._dropping(k, p)
        if cab is None:
            return False
        self.cable = cab
        return True

    def move_to(self, p: Point) -> None:
        self._refresh()
        self.cable.move_to(p)

    def could_hold_within(self, reach: float) -> bool:
        """Whether a cable `reach` long could hold one of the model's wrap corners: one lies
        within reach of S. If none does, a reel reading that short says the real cable runs
        straight from S, whatever the model still wraps (see straighten)."""
        base = self.grid.base
        return any(math.dist(c, base) <= reach for c in self.cable.anchors[1:])

    def straighten(self, p: Point) -> None:
        """The cable straight from S to p, whatever it wrapped before (the reel says so)."""
        self._refresh()
        self.cable = self._replayed([self.grid.base, p])

    def corners(self) -> list[Point]:
        """S and the wrap corners, in order (the robot end left off)."""
        return list(self.cable.anchors)

    def points(self) -> list[Point]:
        return self.cable.points()

    def length(self) -> float:
        return self.cable.length()
