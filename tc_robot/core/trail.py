"""The robot's own way out from S, cell by cell: the one way home that needs no cable model.

The cable lies along where the robot has been, pulled taut: whatever it is caught on (an obstacle
the map does not know, a sliver of furniture inside a cell marked blocked, a wrap the model took
the wrong way round), driving the way the robot came, backwards, winds it back the way it was laid
out. So when the reel and the cable model disagree for good, retracing this trail is the safe way
home; it is also the slow one, so it is only the fallback.

The trail is kept reduced: stepping back into the cell before the last one undoes the last step
(A, B, A is A), which never changes the cable's homotopy (the excursion encloses nothing). Longer
loops are kept as driven: one of them may be what the cable is caught on.
"""

from __future__ import annotations

Cell = tuple[int, int]


class Trail:
    def __init__(self, start: Cell = (0, 0)) -> None:
        self.cells: list[Cell] = [start]

    def visit(self, cell: Cell) -> None:
        """The robot is now in `cell` (a neighbour of the last one, or the last one)."""
        cell = (int(cell[0]), int(cell[1]))
        if cell == self.cells[-1]:
            return
        if len(self.cells) >= 2 and cell == self.cells[-2]:
            self.cells.pop()
            return
        self.cells.append(cell)

    def way_home(self, cell: Cell) -> list[Cell] | None:
        """The cells from `cell` (left out) back to the start, the way the robot came; None if the
        robot is not on its trail."""
        cell = (int(cell[0]), int(cell[1]))
        for i in range(len(self.cells) - 1, -1, -1):
            if self.cells[i] == cell:
                return self.cells[:i][::-1]
        return None

    def reroute(self, cell: Cell, k: int, detour: tuple[Cell, ...]) -> None:
        """From `cell` (the trail's last), go home by `detour` (cell excluded, ending on the trail
        cell k + 1 steps back) instead of the k + 1 steps of the trail."""
        assert self.cells[-1] == cell and detour and self.cells[-k - 2] == detour[-1]
        del self.cells[len(self.cells) - k - 1 :]
        for c in [*detour[-2::-1], cell]:  # reduced as if driven: a detour may go back along it
            self.visit(c)

    def __len__(self) -> int:
        return len(self.cells)
