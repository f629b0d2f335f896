"""Planner events: every decision the planner takes, with its data, for logging and replay.

Cells are in planner coordinates (S = (0, 0)); `to_dict()` gives JSON-safe values (cells as
[col, row] lists, lengths in metres rounded to the micrometre so replays compare exactly).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

Cell = tuple[int, int]


def _jsonable(value):
    if isinstance(value, float):
        return round(value, 6) if value == value and abs(value) != float("inf") else None
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    return value


class _EventBase:
    """Shared behaviour; subclasses are frozen dataclasses with a fixed `kind`."""

    __slots__ = ()

    def to_dict(self) -> dict:
        out = {"kind": self.kind}
        for f in dataclasses.fields(self):
            if f.name != "kind":
                out[f.name] = _jsonable(getattr(self, f.name))
        return out


@dataclass(frozen=True, slots=True)
class Extract(_EventBase):
    """O[1] taken out of the open list: the next cell to cover."""

    cell: Cell
    vbar: float
    corridor: int
    kind: str = field(default="extract", init=False)


@dataclass(frozen=True, slots=True)
class Travel(_EventBase):
    """A travel action issued: path through covered cells, checked against the cable model."""

    target: Cell
    path: tuple[Cell, ...]
    length_m: float  # as driven (corners cut diagonally)
    cable_m: float  # cable model length on arrival
    cut: tuple[int, ...] = ()  # indices of path cells driven past diagonally
    excess_m: float = 0.0  # of cable_m, what the reel has shown the model adds (set_cable_excess)
    kind: str = field(default="travel", init=False)


@dataclass(frozen=True, slots=True)
class Sense(_EventBase):
    cell: Cell
    free: tuple[Cell, ...]
    obstacle: tuple[Cell, ...]
    kind: str = field(default="sense", init=False)


@dataclass(frozen=True, slots=True)
class SplitCell(_EventBase):
    """Covering `cell` split the current corridor's contour; `chosen` is continued now,
    `stacked` are corridor ids pushed for later (nearest entry first)."""

    cell: Cell
    chosen: int
    stacked: tuple[int, ...]
    kind: str = field(default="split_cell", init=False)


@dataclass(frozen=True, slots=True)
class InternalObstacle(_EventBase):
    """The known free space closed a loop around `cells` (a hole): V̄ was recomputed."""

    cell: Cell
    cells: tuple[Cell, ...]
    vbar_decreased: int  # cells whose V̄ went down by more than D/10
    kind: str = field(default="internal_obstacle", init=False)


@dataclass(frozen=True, slots=True)
class SaddleLine(_EventBase):
    """Cells where shortest paths from the two sides of an internal obstacle meet."""

    obstacle_cell: Cell
    cells: tuple[Cell, ...]
    kind: str = field(default="saddle_line", init=False)


@dataclass(frozen=True, slots=True)
class Retreat(_EventBase):
    """Travel back along the cable (unwinding it) to `target`."""

    target: Cell
    reason: str  # "saddle_line" | "cable" | "corridor" | "home"
    path: tuple[Cell, ...]
    cable_m: float  # cable model length after the retreat
    cut: tuple[int, ...] = ()  # indices of path cells driven past diagonally
    kind: str = field(default="retreat", init=False)


@dataclass(frozen=True, slots=True)
class ReachIn(_EventBase):
    """The travel just issued ends short of its target's centre (V̄ over the limit, within L):
    at `stop` (metres), where the cable model reaches the limit."""

    cell: Cell
    stop: tuple[float, float]
    vbar: float
    kind: str = field(default="reach_in", init=False)


@dataclass(frozen=True, slots=True)
class Unreachable(_EventBase):
    cell: Cell
    vbar: float
    reason: str  # "cable_length" | "no_path"
    kind: str = field(default="unreachable", init=False)


@dataclass(frozen=True, slots=True)
class ReachableAgain(_EventBase):
    cell: Cell
    vbar: float
    kind: str = field(default="reachable_again", init=False)


@dataclass(frozen=True, slots=True)
class Blocked(_EventBase):
    cell: Cell
    blocked: Cell
    step_only: bool = False  # only the step cell -> blocked is barred, not the cell itself
    kind: str = field(default="blocked", init=False)


@dataclass(frozen=True, slots=True)
class Done(_EventBase):
    covered: int
    path_m: float
    unreachable: int
    kind: str = field(default="done", init=False)


@dataclass(frozen=True, slots=True)
class Restart(_EventBase):
    """Back at S with the real cable in, after coverage was given up over a cable model out of
    step with it: the model starts again from S and the given-up cells are open again."""

    reopened: tuple[Cell, ...]
    kind: str = field(default="restart", init=False)


Event = _EventBase

EVENT_KINDS = (
    "extract",
    "travel",
    "sense",
    "split_cell",
    "internal_obstacle",
    "saddle_line",
    "retreat",
    "unreachable",
    "reachable_again",
    "blocked",
    "done",
    "restart",
)
