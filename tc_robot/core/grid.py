"""KnownGrid: the planner's map M of D x D cells, grown as the robot discovers them.

Cells are indexed relative to the base S: S is cell (0, 0), its centre is `base`, and cell (c, r)
has centre `base + (c D, r D)`. Negative indices are normal (S may sit anywhere in the world).
The backing arrays grow by doubling, so lookups stay O(1) and the map needs no prior extent.
"""

from __future__ import annotations

import math

import numpy as np

Cell = tuple[int, int]
Point = tuple[float, float]

UNKNOWN, FREE, OBSTACLE, COVERED = 0, 1, 2, 3
NEIGHBOURS: tuple[Cell, ...] = ((1, 0), (0, 1), (-1, 0), (0, -1))  # E, N, W, S

STATE_NAMES = {UNKNOWN: "unknown", FREE: "free", OBSTACLE: "obstacle", COVERED: "covered"}


def neighbours(cell: Cell) -> list[Cell]:
    c, r = cell
    return [(c + dc, r + dr) for dc, dr in NEIGHBOURS]


class KnownGrid:
    """States, the estimated potential V̄, saddle-line membership and split cells of M."""

    def __init__(self, base: Point, cell_size: float, half_extent: int = 16) -> None:
        self.base = (float(base[0]), float(base[1]))
        self.cell_size = float(cell_size)
        n = 2 * half_extent + 1
        self._off = (half_extent, half_extent)  # array index of cell (0, 0)
        self._state = np.zeros((n, n), dtype=np.uint8)
        self._vbar = np.full((n, n), np.inf)
        self._saddle = np.zeros((n, n), dtype=bool)
        # Bounding box of every cell ever set (inclusive), in cell coordinates.
        self._lo = [0, 0]
        self._hi = [0, 0]
        self.split_cells: list[Cell] = []

    # -- storage -------------------------------------------------------------------------------
    def _index(self, cell: Cell) -> tuple[int, int] | None:
        i, j = cell[0] + self._off[0], cell[1] + self._off[1]
        if 0 <= i < self._state.shape[0] and 0 <= j < self._state.shape[1]:
            return i, j
        return None

    def _grow(self, cell: Cell) -> None:
        while self._index(cell) is None:
            cols, rows = self._state.shape
            pad_c, pad_r = cols, rows  # doubling keeps the amortised cost O(1)
            state = np.zeros((cols + 2 * pad_c, rows + 2 * pad_r), dtype=np.uint8)
            vbar = np.full(state.shape, np.inf)
            saddle = np.zeros(state.shape, dtype=bool)
            state[pad_c : pad_c + cols, pad_r : pad_r + rows] = self._state
            vbar[pad_c : pad_c + cols, pad_r : pad_r + rows] = self._vbar
            saddle[pad_c : pad_c + cols, pad_r : pad_r + rows] = self._saddle
            self._state, self._vbar, self._saddle = state, vbar, saddle
            self._off = (self._off[0] + pad_c, self._off[1] + pad_r)

    # -- states ----------------------------------------------------------------------------------
    def state(self, cell: Cell) -> int:
        idx = self._index(cell)
        return UNKNOWN if idx is None else int(self._state[idx])

    def set_state(self, cell: Cell, s: int) -> None:
        if s not in STATE_NAMES:
            raise ValueError(f"bad cell state {s!r}")
        self._grow(cell)
        self._state[self._index(cell)] = s
        self._lo = [min(self._lo[0], cell[0]), min(self._lo[1], cell[1])]
        self._hi = [max(self._hi[0], cell[0]), max(self._hi[1], cell[1])]

    def is_passable(self, cell: Cell) -> bool:
        """Known to be free (covered or not): where V̄ and the cable model may pass."""
        return self.state(cell) in (FREE, COVERED)

    def vbar(self, cell: Cell) -> float:
        idx = self._index(cell)
        return math.inf if idx is None else float(self._vbar[idx])

    def set_vbar(self, cell: Cell, value: float) -> None:
        self._grow(cell)
        self._vbar[self._index(cell)] = value

    def saddle(self, cell: Cell) -> bool:
        idx = self._index(cell)
        return False if idx is None else bool(self._saddle[idx])

    def set_saddle(self, cell: Cell, value: bool = True) -> None:
        self._grow(cell)
        self._saddle[self._index(cell)] = value

    def count(self, s: int) -> int:
        return int(np.count_nonzero(self._state == s))

    # -- geometry --------------------------------------------------------------------------------
    def cell_center(self, cell: Cell) -> Point:
        d = self.cell_size
        return (self.base[0] + cell[0] * d, self.base[1] + cell[1] * d)

    def cell_of(self, x: float, y: float) -> Cell:
        d = self.cell_size
        return (math.floor((x - self.base[0]) / d + 0.5), math.floor((y - self.base[1]) / d + 0.5))

    # -- windows for vectorised work ---------------------------------------------------------------
    def window(self, pad: int = 1) -> tuple[Cell, int, int]:
        """(lowest cell, cols, rows) of the bounding box of known cells plus `pad` cells."""
        lo = (self._lo[0] - pad, self._lo[1] - pad)
        return lo, self._hi[0] - self._lo[0] + 1 + 2 * pad, self._hi[1] - self._lo[1] + 1 + 2 * pad

    def states_in(self, lo: Cell, cols: int, rows: int) -> np.ndarray:
        """uint8 [cols, rows] states of the window starting at cell `lo` (UNKNOWN outside)."""
        self._grow(lo)
        self._grow((lo[0] + cols - 1, lo[1] + rows - 1))
        i, j = self._index(lo)
        return self._state[i : i + cols, j : j + rows].copy()

    def set_vbar_window(self, lo: Cell, values: np.ndarray) -> None:
        """Replace V̄ everywhere: `values` over the window at `lo`, inf outside it."""
        self._vbar[:] = np.inf
        self._grow(lo)
        self._grow((lo[0] + values.shape[0] - 1, lo[1] + values.shape[1] - 1))
        i, j = self._index(lo)
        self._vbar[i : i + values.shape[0], j : j + values.shape[1]] = values

    def set_saddle_window(self, lo: Cell, mask: np.ndarray) -> None:
        self._saddle[:] = False
        i, j = self._index(lo)
        self._saddle[i : i + mask.shape[0], j : j + mask.shape[1]] = mask

    def window_origin(self, lo: Cell) -> Point:
        """Lower-left corner (metres) of cell `lo`: the `origin` of a window array."""
        cx, cy = self.cell_center(lo)
        return (cx - self.cell_size / 2, cy - self.cell_size / 2)

    def to_array(self) -> tuple[np.ndarray, Point]:
        """States of the known bounding box (uint8 [cols, rows]) and its lower-left corner (metres),
        for the flight recorder's foxglove.Grid."""
        lo, cols, rows = self.window(pad=0)
        return self.states_in(lo, cols, rows), self.window_origin(lo)

    def cells_with(self, s: int) -> list[Cell]:
        """Cells in state `s`, sorted (deterministic order for callers that iterate)."""
        lo, cols, rows = self.window(pad=0)
        arr = self.states_in(lo, cols, rows)
        ii, jj = np.nonzero(arr == s)
        return sorted((int(i) + lo[0], int(j) + lo[1]) for i, j in zip(ii, jj, strict=True))
