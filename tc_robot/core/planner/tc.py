"""TCPlanner: the online Tethered Coverage algorithm (Shnaps & Rimon, section IV), made exact.

Data structures (paper's names):
  M  the KnownGrid (`self.grid`), cells relative to S = (0, 0);
  O  open cells: known free, not covered, V̄ <= L - margin (`self.open`), each labelled with the
     corridor (sub-list) it belongs to; the corridor stack `self.stack` plays the role of the split
     cells stacked into O: its top is the sub-list being covered;
  U  unreachable cells: known free, not covered, V̄ > L - margin (`self.unreach`); but a cell
     whose centre is within L, that only the margin keeps the robot off, stays in O as a reach-in
     cell: the robot stops inside it where the cable model reaches the limit (`self.reach`). Where
     a daemon's reel shows the model longer than the real cable, the limit and U's bound are on
     the model's length less that excess (`set_cable_excess`).
V̄ is the exact Euclidean geodesic from S through known free cells (core.potential), recomputed after
every arrival that reveals cells (on large maps: a grid-step bound in between, exact every few
arrivals, on loop closure and before O is declared empty). A new hole in the known free space is the
paper's internal obstacle (step 3); its saddle line is where the winding angle of the shortest paths
round it jumps by more than pi, and it is a virtual boundary for travel until the robot has
retreated across it (paper step 3.4: back along the cable until past the line, then on to the
nearest open cell, see `_saddle_retreat`; after that the cable check guards the crossing).

Split cells: covering a cell that breaks the current corridor's frontier (its open and unreachable
cells, 8-connected) into more pieces; the nearest piece is continued, the others stacked. Pieces
that touch again merge. Next sub-list: the one whose nearest open cell is nearest (the current one
on ties; see `_current_corridor`). Next cell: that sub-list's cell nearest by travel, the lowest V̄
of those as near (see `_candidates`); if the near ones want a retreat first and no new saddle line
is pending, a stacked sub-list's cell reached directly in fewer steps (see `_plan_to`).

Every move is checked against the planner's own cable model: a Cable over every cell not known to be
free (unknown cells count as blocked, so the model only lies in known free space and the true cable,
over the real obstacles, is never longer). A route must not cross the model, keep it under the
limit, stay clear of its fixed part, and arrive with the cable close to V̄ (else the robot first
retreats along the cable: the paper's retreat across the saddle line). Cells no route reaches now are
deferred and retried from S before the robot gives up on them (an "unreachable" event).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from tc_robot.core.grid import COVERED, FREE, NEIGHBOURS, OBSTACLE, UNKNOWN, KnownGrid
from tc_robot.core.planner import events as ev
from tc_robot.core.planner.base import Action, CableExcess
from tc_robot.core.planner.paths import (
    Check,
    bfs,
    check_path,
    leg_blocks,
    seg_dist,
    shortest_path,
    straight_leg_ok,
)

if TYPE_CHECKING:
    from tc_robot.core.cable import Cable

Cell = tuple[int, int]
Point = tuple[float, float]

EIGHT = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))
# Candidates whose direct path is tried before falling back to retreats (keeps decisions cheap).
DIRECT_TRIES = 8
# (Retreat end, cell) pairs checked for the retreat across a new saddle line, shortest sum first.
SADDLE_TRIES = 24
# A reach-in stop must lie at least this share of D inside the cell (from each of its edges), so
# that the robot is in the cell for the tracker and the referee, not on its edge.
REACH_IN_DEPTH = 0.25
# The reel's word on the model's excess length widens the reach of O in steps of this (fewer
# O/U flips), and moves keep this much under it besides its three sigmas.
EXCESS_STEP_M = 0.05
EXCESS_SLACK_M = 0.03


def _add(c: Cell, d: Cell) -> Cell:
    return (c[0] + d[0], c[1] + d[1])


class TCPlanner:
    name = "tc"
    use_corridors = True  # split cells / sub-lists (greedy turns this off)
    # Known windows up to this many cells get the exact V̄ after every arrival that reveals cells;
    # larger ones every `exact_every` arrivals, on every loop closure and before O is found empty.
    exact_window_cells = 6400
    exact_every = 16
    # Tuning knobs (class attributes so benches and tests can vary them):
    # arriving with the cable up to this many cells over V̄ (or this share of the slack left under
    # the limit) needs no retreat first; beyond, the route is in the wrong class (paper step 3.4).
    class_tol_cells = 0.5
    slack_share = 0.0
    # A new saddle line is a hard virtual boundary for travel until the robot has retreated across
    # it (paper step 3.4); a route ignoring it is then a fallback. Otherwise a route may cross a
    # saddle line if it passes the cable check and arrives in the good class (`_good_class`): that
    # is what the boundary protects, and going round cost up to ~L extra steps (paper-experiment
    # went 15 steps round to reach the next cell across the line; paper-fig6 31 steps between two
    # cells beside B1's old line while B2's retreat was pending). True: always hard.
    virtual_hard = False
    # Keep this many cells between the robot and the fixed part of the cable model (the true
    # cable bends round the real corners, inside the model's cells).
    clearance_cells = 0.75
    # Step onto an open cell next to the robot when the contour continues diagonally (with a
    # finite band only: nearest-first never ranks a cell two steps away above one next door).
    stepping_stones = True
    # Candidates: V̄ within this many D of the lowest open V̄ in the sub-list (inf: all of it). The
    # paper takes the lowest V̄ first; nearest-first with V̄ breaking ties still grows the covered
    # region from S outwards (the Fig. 6 sequence is the paper's), while a band of 1 D cost 11 %
    # more path on 100 random worlds (mean l/nD 1.70 against 1.53): at the end of each arc the robot
    # jumped back for the band's far end. Every route is checked against the cable model anyway.
    window_cells = math.inf
    # Drive diagonally past the corners of staircase paths over covered floor (`_corner_cuts`),
    # and plan travel by driven length (a diagonal sqrt(2) cells) so that there are such corners.
    corner_cuts = True
    diagonal_paths = True
    # A leg spans at most this many cells along each axis. One: the robot stays inside the 2x2
    # block it cuts, so the controller still reads a bump from the cell it left. Longer legs
    # (up to 99) made the bundled worlds 1.519 -> 1.512 in ideal mode, but the full stack over
    # seeds 0-8 covered 75 of 81 runs fully against 77 (cluttered seed 3 did not come home); up
    # to 2 (1.5145): 5 failures in the first 72 runs.
    leg_span = 1

    def __init__(self, base: Point, cell_size: float, cable_length: float, *, margin: float = 0.0):
        self.grid = KnownGrid(base, cell_size)
        self.D = float(cell_size)
        self.L = float(cable_length)
        self.limit = self.L - float(margin)
        # Cells with limit < V̄ <= reach are reach-in cells. Their centres are within L, so they
        # are part of the floor to cover; the margin is there for the reel and the estimate, and
        # keeps only the far part of them out of reach. An axis step in with the cable at V̄ gets
        # D/2 - (V̄ - limit) inside: at least REACH_IN_DEPTH D up to this V̄. (Ideal mode has no
        # margin, hence none; with the default 2 cm margin, every cell the referee counts.)
        self.reach = min(self.L, self.limit + (0.5 - REACH_IN_DEPTH) * self.D)
        self.pos: Point = (float(base[0]), float(base[1]))  # the robot in the cable model
        # How much longer than the real cable the model is known to be (`set_cable_excess`; none
        # unless a daemon's reel says so), and what that adds to the reach of O from here.
        self._fix: CableExcess | None = None
        self._excess = 0.0
        self._stop: tuple[Cell, Point] | None = None  # the reach-in stop of the action under way
        # A path whose cable on arrival exceeds V̄(target) by more than this goes round an obstacle
        # the long way (across a saddle line); a retreat along the cable is preferred then.
        self.class_tol = self.class_tol_cells * self.D
        self.clearance = self.clearance_cells * self.D
        self.events: list = []
        self._popped = 0
        self.cell: Cell = (0, 0)
        self.path_m = 0.0
        self.open: dict[Cell, None] = {}  # insertion-ordered sets: iteration is deterministic
        self.unreach: dict[Cell, None] = {}
        self.label: dict[Cell, int] = {}
        self.stack: list[int] = []
        self._next_corridor = 0
        self._ncomp: dict[int, int] = {}
        self.deferred: dict[Cell, None] = {}
        self._home_tried: dict[Cell, None] = {}
        self.dropped: dict[Cell, None] = {}  # given up (reported as unreachable)
        self.plan: list[Cell] = []
        self.commit: Cell | None = None
        self.cable = None
        self._cable_dirty = True
        self._field = None  # (lo, GeodesicField)
        self._theta = None  # (lo, [n_holes, cols, rows]) winding angles for saddle tests
        self.holes: list[tuple[Cell, ...]] = []
        self._hole_count = 0
        self._arrivals = 0
        self._stale = False
        self._saddle_edges: dict[tuple[Cell, Cell], None] = {}
        # The saddle lines of obstacles found since the last retreat across one (their cells, and
        # the edges of their lines): hard boundaries until that retreat.
        self._pending_cells: set[Cell] = set()
        self._pending_edges: set[tuple[Cell, Cell]] = set()
        # Steps between covered cells the robot was stopped on (a sliver of an off-grid obstacle
        # between them, or a door that closed): covered stays covered, but no route uses them.
        self._no_way: set[tuple[Cell, Cell]] = set()
        self._no_leg: set[Cell] = set()  # 2x2 blocks (lower-left cell) a leg was stopped in
        self._virtual = True  # whether paths respect saddle lines (off for a fallback search)
        # A new saddle line was found: the next decision starts with the retreat across it.
        self._saddle_due = False
        # The travel planned with that retreat: (target, where the retreat ends, path).
        self._then: tuple[Cell, Cell, tuple[Cell, ...]] | None = None
        self._started = False
        self._sensed_base = False
        self._done = False

    # ------------------------------------------------------------------ protocol
    def start(self, base_cell: Cell | None = None) -> list:
        """The robot is at S; next call on_arrival((0, 0), neighbours sensed at S)."""
        mark = len(self.events)
        self._started = True
        self.grid.set_state((0, 0), COVERED)
        self.grid.set_vbar_window((0, 0), np.zeros((1, 1)))
        self.stack = [self._new_corridor()]
        self._emit(ev.Extract((0, 0), 0.0, self.stack[-1]))
        self._rebuild_cable()
        return self.events[mark:]

    def pop_events(self) -> list:
        """Events added since the last call (the full log stays in `events`)."""
        out = self.events[self._popped :]
        self._popped = len(self.events)
        return out

    def cable_points(self) -> list[Point]:
        return [] if self.cable is None else [tuple(p) for p in self.cable.points()]

    def cable_length(self) -> float:
        return 0.0 if self.cable is None else float(self.cable.length())

    def on_arrival(self, cell: Cell, neighbours: dict[Cell, int] | None = None) -> list:
        mark = len(self.events)
        cell = (int(cell[0]), int(cell[1]))
        self._advance_to(cell)
        newly = self.grid.state(cell) != COVERED
        if newly:
            self.grid.set_state(cell, COVERED)
            self._forget(cell)
            for d in NEIGHBOURS:
                # A cell deferred for want of a route may have one now, through this cell: try it
                # again (else it waits for the trip home and out at the end; paper-fig6 made that
                # trip for three cells beside B1 whose only covered neighbour was across the cable).
                self.deferred.pop(_add(cell, d), None)
        new_free = self._sense(cell, neighbours or {})
        if cell == (0, 0):
            self._sensed_base = True
            self.deferred.clear()
        if newly or new_free:
            self._update(cell, new_free, newly)
        return self.events[mark:]

    def on_blocked(self, cell: Cell, blocked_cell: Cell, *, step_only: bool = False) -> list:
        mark = len(self.events)
        self._advance_to((int(cell[0]), int(cell[1])))
        b = (int(blocked_cell[0]), int(blocked_cell[1]))
        self._emit(ev.Blocked(self.cell, b, step_only))
        self.plan = []
        self.commit = None
        adjacent = abs(b[0] - self.cell[0]) + abs(b[1] - self.cell[1]) == 1
        if step_only and adjacent:
            # What stopped the robot is on the way from here, not known to be in b (something in
            # the far part of this cell): no step here -> b again, b stays open from its other sides.
            self._no_way.add((min(self.cell, b), max(self.cell, b)))
        elif not adjacent:
            # Stopped on a straight leg past cut corners: something the covered cells do not show
            # (a chair leg where four cells meet). No leg crosses those blocks again; the cells
            # stay as they are, and the way on is replanned (in axis steps there).
            self._no_leg.update(leg_blocks(self.cell, b))
        elif self.grid.state(b) != COVERED:
            self.grid.set_state(b, OBSTACLE)
            self._forget(b)
            self._cable_dirty = True
            self._update(self.cell, [], False)
        else:
            self._no_way.add((min(self.cell, b), max(self.cell, b)))
        return self.events[mark:]

    def next_action(self) -> Action | None:
        if self._done or not self._started:
            return None
        if self._cable_dirty:
            self._rebuild_cable()
        self._update_excess()
        self.plan = []
        if self._saddle_due:
            self._saddle_due = False
            act = self._saddle_retreat()
            if act is not None:
                return act
        for _ in range(100000):  # each pass removes a corridor or defers/drops a cell
            if self.commit is not None and self.commit in self.open and self.commit not in self.deferred:
                act = self._after_retreat()
                if act is None:
                    act = self._plan_to(self.commit, [self.commit])
                if act is not None:
                    return act
            self.commit = None
            self._then = None
            # Travel steps from here through covered cells: what every choice below ranks by.
            dist = bfs(self.cell, self._covered, self._edge_ok)
            cid = self._current_corridor(dist)
            if cid is None and self._stale:
                self._recompute_vbar()  # never conclude from a provisional V̄
                self._refresh_open()
                continue
            if cid is None:
                act = self._final_phase()
                if act is not None or self._done:
                    return act
                continue
            cands = self._candidates(cid, dist)
            act = self._plan_to(None, cands, dist)
            if act is not None:
                return act
        raise RuntimeError("planner made no progress")  # pragma: no cover - a bug guard

    # ------------------------------------------------------------------ bookkeeping
    @property
    def _saddle_pending(self) -> bool:
        """A new saddle line waits for the retreat across it (paper step 3.4)."""
        return bool(self._pending_cells)

    def _emit(self, event) -> None:
        self.events.append(event)

    def _new_corridor(self) -> int:
        cid = self._next_corridor
        self._next_corridor += 1
        self._ncomp[cid] = 1
        return cid

    def _forget(self, cell: Cell) -> None:
        for d in (self.open, self.unreach, self.deferred, self._home_tried):
            d.pop(cell, None)
        self.label.pop(cell, None)
        if self.commit == cell:
            self.commit = None

    def _center(self, cell: Cell) -> Point:
        return self.grid.cell_center(cell)

    def _covered(self, cell: Cell) -> bool:
        return self.grid.state(cell) == COVERED

    def _advance_to(self, cell: Cell) -> None:
        """Move the cable model (and the odometer) through the planned cells up to `cell`."""
        if cell in self.plan:
            i = self.plan.index(cell)
            steps, self.plan = self.plan[: i + 1], self.plan[i + 1 :]
        else:
            steps, self.plan = ([cell] if cell != self.cell else []), []
        prev = self.pos
        for c in steps:
            p = self._stop[1] if self._stop is not None and c == self._stop[0] else self._center(c)
            self.path_m += math.dist(prev, p)
            if self.cable is not None:
                self.cable.move_to(p)
            prev = p
        self.cell = cell
        self.pos = prev

    def _sense(self, cell: Cell, neighbours: dict[Cell, int]) -> list[Cell]:
        new_free: list[Cell] = []
        new_obst: list[Cell] = []
        for q in sorted(neighbours):
            s = int(neighbours[q])
            q = (int(q[0]), int(q[1]))
            old = self.grid.state(q)
            if s == FREE and old == UNKNOWN:
                self.grid.set_state(q, FREE)
                new_free.append(q)
            elif s == OBSTACLE and old in (UNKNOWN, FREE):
                # A cell once believed free and now sensed blocked: the sensor wins (never covered).
                self.grid.set_state(q, OBSTACLE)
                self._forget(q)
                new_obst.append(q)
        if new_free or new_obst:
            self._cable_dirty = True
            self._emit(ev.Sense(cell, tuple(new_free), tuple(new_obst)))
        return new_free

    # ------------------------------------------------------------------ V̄, O, U, corridors
    def _update(self, cell: Cell, new_free: list[Cell], newly: bool) -> None:
        old_field = self._field
        self._arrivals += 1
        lo, cols, rows = self.grid.window(pad=1)
        exact = (
            self._field is None
            or cols * rows <= self.exact_window_cells
            or self._arrivals % self.exact_every == 0
        )
        if not exact:
            st = self.grid.states_in(lo, cols, rows)
            exact = _holes_count((st == FREE) | (st == COVERED)) != self._hole_count
        if exact:
            self._recompute_vbar()
        else:
            # Large map, no loop closed: V̄ of the new cells by one grid step from their known
            # neighbours (an upper bound: never promises more reach than there is). The exact
            # field follows every few arrivals and always before O is declared empty.
            for q in new_free:
                best = min(
                    (self.grid.vbar(_add(q, d)) for d in NEIGHBOURS if self.grid.is_passable(_add(q, d))),
                    default=math.inf,
                )
                self.grid.set_vbar(q, best + self.D)
            self._stale = True
        cur = self.stack[-1] if self.stack else None
        for q in new_free:
            if self._across_saddle(cell, q):
                continue  # a virtual boundary: q is covered from its own side (safety net later)
            self._open_cell(q, cur)
        self._refresh_open()
        if self.use_corridors:
            self._merge_corridors(new_free)
        self._detect_holes(cell, old_field)
        if self.use_corridors and newly and cur is not None and self.stack and self.stack[-1] == cur:
            self._detect_split(cell, cur)

    def _open_cell(self, q: Cell, cid: int | None) -> None:
        if self.grid.state(q) != FREE or q in self.open or q in self.unreach or q in self.dropped:
            return
        if cid is None:
            cid = self.stack[-1] if self.stack else self._push_bottom()
        self.label[q] = cid
        v = self.grid.vbar(q)
        if v <= self.reach + self._excess + 1e-9:
            self.open[q] = None
        else:
            self.unreach[q] = None
            self._emit(ev.Unreachable(q, v, "cable_length"))

    def _push_bottom(self) -> int:
        cid = self._new_corridor()
        self.stack.insert(0, cid)
        return cid

    def _refresh_open(self) -> None:
        """Move cells between O and U after V̄ or the reach (the reel's excess) changed."""
        reach = self.reach + self._excess
        for q in list(self.open):
            v = self.grid.vbar(q)
            if v > reach + 1e-9:
                del self.open[q]
                self.deferred.pop(q, None)
                self.unreach[q] = None
                self._emit(ev.Unreachable(q, v, "cable_length"))
        for q in list(self.unreach):
            v = self.grid.vbar(q)
            if v <= reach + 1e-9:
                del self.unreach[q]
                self.open[q] = None
                self._emit(ev.ReachableAgain(q, v))

    def _recompute_vbar(self) -> None:
        from tc_robot.core.potential import geodesic_field

        lo, cols, rows = self.grid.window(pad=1)
        st = self.grid.states_in(lo, cols, rows)
        passable = (st == FREE) | (st == COVERED)
        f = geodesic_field(passable, (-lo[0], -lo[1]), self.D, self.grid.window_origin(lo))
        self._field = (lo, f)
        self._stale = False
        self.grid.set_vbar_window(lo, np.asarray(f.dist, dtype=float))

    def _rebuild_cable(self) -> None:
        """The cable model over every cell not known free, with the old cable's homotopy: replay its
        points (they lie in the old known free space, which only grows)."""
        old = self.cable_points()
        self.cable = self._cable_over_known(old[1:] if old else [self._center(self.cell)])
        self._cable_dirty = False

    def _cable_over_known(self, through: Sequence[Point] = ()) -> Cable:
        """A cable at S over every cell of the known window not known to be free, its robot end
        then moved through `through` in order (a replay: it keeps that way round the obstacles)."""
        from tc_robot.core.cable import Cable

        lo, cols, rows = self.grid.window(pad=1)
        st = self.grid.states_in(lo, cols, rows)
        blocked = ~((st == FREE) | (st == COVERED))
        cab = Cable.from_cells(self.grid.base, blocked, self.grid.window_origin(lo), self.D)
        for p in through:
            cab.move_to(p)
        return cab

    def let_go_of_wraps(self, min_length: float) -> int:
        """Drop the cable model's last wrap corners while it stays at least `min_length` long: the
        daemon's reel rules those wraps out (a cell marked blocked by a bump that the real cable
        passes). The model must never be shorter than the real cable, so only as many go as the
        length allows. Returns how many were dropped."""
        cab = self.cable
        if cab is None:
            return 0
        end = cab.robot
        a = cab.anchors
        k = 0
        while k < len(a) - 1 and cab.length_dropping(k + 1, end) >= min_length:
            k += 1
        if k == 0:
            return 0
        new = self._cable_over_known([*a[1 : len(a) - k], end])
        if len(new.anchors) != len(a) - k or new.length() < min_length - 1e-9:
            return 0
        self.cable = new
        self._fix = None  # (the daemon says again at the next decision)
        return k

    def _merge_corridors(self, new_free: list[Cell]) -> None:
        """Two corridors whose open cells touch are one again (the covered area closed around
        something): their sub-lists merge into the current one."""
        if not self.stack:
            return
        cur = self.stack[-1]
        touched: list[int] = []
        for q in new_free:
            if self.label.get(q) != cur:
                continue
            for d in EIGHT:
                r = _add(q, d)
                lab = self.label.get(r)
                if lab is not None and lab != cur and lab in self.stack and lab not in touched:
                    touched.append(lab)
        for lab in touched:
            for c in [c for c, v in self.label.items() if v == lab]:
                self.label[c] = cur
            self.stack.remove(lab)
        if touched:
            self._ncomp[cur] = len(self._components(cur))

    def _components(self, cid: int) -> list[list[Cell]]:
        cells = {c: None for c in sorted(self.label) if self.label[c] == cid}
        seen: dict[Cell, None] = {}
        comps: list[list[Cell]] = []
        for c in cells:
            if c in seen:
                continue
            comp = [c]
            seen[c] = None
            queue = deque([c])
            while queue:
                x = queue.popleft()
                for d in EIGHT:
                    y = _add(x, d)
                    if y in cells and y not in seen:
                        seen[y] = None
                        comp.append(y)
                        queue.append(y)
            comps.append(sorted(comp))
        return comps

    def _detect_split(self, cell: Cell, cur: int) -> None:
        comps = self._components(cur)
        before = self._ncomp.get(cur, 1)
        self._ncomp[cur] = len(comps)
        if len(comps) <= before:
            return
        # The corridor whose entry is nearest is continued: entering it costs the least, and the
        # others are covered later from the split cell (LIFO: the nearest alternate first). Of
        # entries equally near, the one reaching farther out (higher lowest V̄) goes first and the
        # one nearer S waits on the stack: the robot then finishes nearer S and the split cell,
        # and the final retreat and the trips back to stacked corridors are shorter. (Nearer S
        # first made the bundled worlds 1.5191 against 1.4886, with paper-fig6's old B1, and the
        # random sets of bench coverage 1.4125 and 1.4219 against 1.395 and 1.4046.)
        dist = bfs(self.cell, self._covered, self._step_ok)

        def entry(comp: list[Cell]) -> tuple:
            best = min(self._steps_to(c, dist) for c in comp)
            vmin = min(self.grid.vbar(c) for c in comp)
            return (best, -vmin, comp[0])

        ranked = sorted(comps, key=entry)
        stacked: list[int] = []
        self.stack.pop()
        for comp in reversed(ranked[1:]):
            cid = self._new_corridor()
            for c in comp:
                self.label[c] = cid
            self.stack.append(cid)
            stacked.append(cid)
        self.stack.append(cur)
        self._ncomp[cur] = 1
        self.grid.split_cells.append(cell)
        self._emit(ev.SplitCell(cell, cur, tuple(reversed(stacked))))

    def _steps_to(self, c: Cell, dist: dict[Cell, int]) -> int:
        """Steps from the robot to open cell c through covered cells (inf if no covered neighbour)."""
        best = math.inf
        for d in NEIGHBOURS:
            n = _add(c, d)
            if n in dist:
                best = min(best, dist[n] + 1)
        return best

    def _current_corridor(self, dist: dict[Cell, int]) -> int | None:
        """Top of the stack after popping finished corridors; strays join the top (dist: steps
        from the robot through covered cells)."""
        stack_set = set(self.stack)
        for c in self.open:
            if self.label.get(c) not in stack_set:
                if not self.stack:
                    self.stack.append(self._new_corridor())
                    stack_set = set(self.stack)
                self.label[c] = self.stack[-1]
        while self.stack:
            cid = self.stack[-1]
            if any(self.label.get(c) == cid and c not in self.deferred for c in self.open):
                break
            self.stack.pop()
        if not self.stack:
            return None
        if len(self.stack) > 1:
            # Which sub-list comes next is open in the paper (it returns to the last split cell
            # once a corridor is done). The one whose nearest open cell is closest costs the least
            # travel, and that holds at every decision, not only when a corridor is finished: the
            # robot goes on in the current sub-list while it is as near as any (the top of the
            # stack wins ties, then recency), and otherwise does not walk past a stacked
            # corridor's cell to reach a farther one of its own, to walk back for it later.
            # (Switching only when a corridor was done: 160 random worlds l/nD 1.526 -> 1.522.)
            near: dict[int, float] = {}
            for c in self.open:
                if c not in self.deferred:
                    lab = self.label.get(c)
                    near[lab] = min(near.get(lab, math.inf), self._steps_to(c, dist))
            best = min(((near.get(cid, math.inf), -pos), cid) for pos, cid in enumerate(self.stack))
            if best[0][0] < math.inf and best[1] != self.stack[-1]:
                self.stack.remove(best[1])
                self.stack.append(best[1])
        top = self.stack[-1]
        self._ncomp[top] = len(self._components(top))
        if not any(self.label.get(c) == top and c not in self.deferred for c in self.open):
            return self._current_corridor(dist)
        return top

    def _candidates(self, cid: int, dist: dict[Cell, int]) -> list[Cell]:
        """The current sub-list's cells (within the contour band, if one is set), best first."""
        cells = [c for c in self.open if self.label.get(c) == cid and c not in self.deferred]
        vmin = min(self.grid.vbar(c) for c in cells)
        band = vmin + self.window_cells * self.D - 1e-9
        window = {c: None for c in cells if self.grid.vbar(c) < band or self.window_cells == math.inf}

        def key(c: Cell) -> tuple:
            # Nearest first (travel is the cost); then lower V̄, so the covered region keeps
            # growing from S as the paper's contours do; the cell itself breaks exact ties.
            return (self._steps_to(c, dist), round(self.grid.vbar(c), 9), c)

        ranked = sorted(window, key=key)
        if self.stepping_stones and ranked and self._steps_to(ranked[0], dist) == 2:
            # The contour goes on diagonally: rather than a detour through a covered cell, step
            # onto an open cell next to both (it must be covered anyway; its V̄ is within 2D).
            goal = ranked[0]
            stones = sorted(
                (key(q), q)
                for q in (_add(goal, d) for d in NEIGHBOURS)
                if q in self.open
                and self.label.get(q) == cid
                and q not in self.deferred
                and self._steps_to(q, dist) == 1
            )
            if stones:
                ranked.insert(0, stones[0][1])
        return ranked

    # ------------------------------------------------------------------ holes and saddle lines
    def _detect_holes(self, cell: Cell, old_field) -> None:
        lo, f = self._field
        dist = np.asarray(f.dist)
        st = self.grid.states_in(lo, dist.shape[0], dist.shape[1])
        passable = (st == FREE) | (st == COVERED)
        n = _holes_count(passable)
        if n == self._hole_count:
            return
        self._hole_count = n
        holes = _find_holes(passable)
        known = {c for h in self.holes for c in h}
        fresh: list[tuple[Cell, ...]] = []
        keep: list[tuple[Cell, ...]] = []
        for h in holes:
            cells = tuple(sorted((i + lo[0], j + lo[1]) for i, j in h))
            if not any(st[i, j] == OBSTACLE for i, j in h):
                continue  # a pocket of unknown cells, not an obstacle
            keep.append(cells)
            if not any(c in known for c in cells):
                fresh.append(cells)
        self.holes = keep
        for cells in fresh:
            self._pending_cells.update(cells)
        # TC's step 3.4 (greedy, the baseline, goes on nearest-first: no corridors, no retreat).
        self._saddle_due = self._saddle_due or (bool(fresh) and self.use_corridors)
        self._compute_saddles()
        for cells in fresh:
            decreased = 0
            if old_field is not None:
                decreased = _count_decreased(old_field, self._field, 0.1 * self.D)
            self._emit(ev.InternalObstacle(cell, cells, decreased))
            line = self._saddle_cells(self.holes.index(cells))
            self._emit(ev.SaddleLine(cells[0], tuple(line)))

    def _compute_saddles(self) -> None:
        lo, f = self._field
        if not self.holes:
            self._theta = None
            self._saddle_edges = {}
            self._pending_edges = set()
            self.grid.set_saddle_window(lo, np.zeros(np.shape(f.dist), dtype=bool))
            return
        thetas = []
        for h in self.holes:
            hx, hy = self._center(h[0])
            thetas.append(_winding(f, self.grid.window_origin(lo), self.D, (hx, hy), self.grid.base))
        theta = np.stack(thetas)
        self._theta = (lo, theta)
        mask = np.zeros(theta.shape[1:], dtype=bool)
        edges: dict[tuple[Cell, Cell], None] = {}
        pending: set[tuple[Cell, Cell]] = set()
        reach = np.isfinite(np.asarray(f.dist))
        for k in range(theta.shape[0]):
            mask |= _saddle_mask(theta[k], reach)
            new = any(c in self._pending_cells for c in self.holes[k])
            for a, b in _saddle_pairs(theta[k], reach):
                e = ((a[0] + lo[0], a[1] + lo[1]), (b[0] + lo[0], b[1] + lo[1]))
                edges[e] = None
                if new:
                    pending.add(e)
        self._saddle_edges = edges
        self._pending_edges = pending
        self.grid.set_saddle_window(lo, mask)

    def _saddle_cells(self, k: int) -> list[Cell]:
        lo, theta = self._theta
        lo_f, f = self._field
        m = _saddle_mask(theta[k], np.isfinite(np.asarray(f.dist)))
        ii, jj = np.nonzero(m)
        return sorted((int(i) + lo[0], int(j) + lo[1]) for i, j in zip(ii, jj, strict=True))

    def _edge_ok(self, a: Cell, b: Cell) -> bool:
        """A step is allowed unless it is no way, or crosses a saddle line that is a virtual
        boundary now (a new one until the retreat across it; every one with `virtual_hard`)."""
        if not self._step_ok(a, b):
            return False
        if not self._virtual or not self._saddle_edges:
            return True
        e = (min(a, b), max(a, b))
        if self.virtual_hard:
            return e not in self._saddle_edges
        return e not in self._pending_edges

    def _step_ok(self, a: Cell, b: Cell) -> bool:
        """A step is allowed unless the robot was stopped on it (`on_blocked` of a covered cell)."""
        return not self._no_way or (min(a, b), max(a, b)) not in self._no_way

    def _across_saddle(self, p: Cell, q: Cell) -> bool:
        if self._theta is None:
            return False
        lo, theta = self._theta
        i, j = p[0] - lo[0], p[1] - lo[1]
        a, b = q[0] - lo[0], q[1] - lo[1]
        n, cols, rows = theta.shape
        if not (0 <= i < cols and 0 <= j < rows and 0 <= a < cols and 0 <= b < rows):
            return False
        tp, tq = theta[:, i, j], theta[:, a, b]
        ok = np.isfinite(tp) & np.isfinite(tq)
        return bool(np.any(np.abs(tp[ok] - tq[ok]) > math.pi))

    # ------------------------------------------------------------------ planning
    def _plan_to(
        self, fixed: Cell | None, cands: list[Cell], dist: dict[Cell, int] | None = None
    ) -> Action | None:
        """An action towards the first candidate with a good direct path (or a stacked sub-list's
        cell with a shorter one), else the best candidate by any route (retreating along the
        cable first if needed); defers candidates with none. dist: steps from the robot through
        covered cells, if the caller has them."""
        got = self._first_direct(cands)
        if fixed is None and not self._saddle_pending and len(self.stack) > 1:
            # The cable check can make the sub-list's near cells want a retreat first (the cable
            # went round an obstacle the other way: it would arrive too long), so its first cell
            # reached directly may be far, or there is none. A stacked sub-list's cell reached
            # directly in fewer steps comes first: it costs only its travel, where the retreat
            # and the way back cost both (often to S and out again, 40 steps for a cell next
            # door), or the long travel walks past it to be walked back for. The sub-list waits
            # on the stack, maybe to be reached from nearer. Not while a new saddle line waits for
            # its retreat: that one is the paper's (step 3.4). (When none was direct, 160 random
            # worlds: l/nD 1.522 -> 1.512; also when the direct one is farther: 1.4552 -> 1.4373,
            # 160 of any kind 1.4654 -> 1.4505, cluttered 2.136 -> 1.915.)
            top = self.stack[-1]
            if dist is None:
                dist = bfs(self.cell, self._covered, self._edge_ok)
            limit = math.inf if got is None else len(got[1])
            others = sorted(
                (self._steps_to(c, dist), round(self.grid.vbar(c), 9), c)
                for c in self.open
                if c not in self.deferred and self.label.get(c) != top and self.label.get(c) in self.stack
            )
            alt = self._first_direct([c for s, _, c in others if s < limit])
            if alt is not None:
                self._to_top(self.label[alt[0]])
                got = alt
        if got is not None:
            return self._travel(*got)
        for c in cands:
            opt = self._best_route(c)
            if opt is None and self._saddle_edges:
                self._virtual = False  # a saddle line in the way of every route: ignore it once
                try:
                    opt = self._best_route(c)
                finally:
                    self._virtual = True
            if opt is None and self.grid.vbar(c) > self.reach + 1e-9:
                # In O only by the reel's excess, which no route to it keeps: back to U, not a
                # cell to retry from S (where there is no excess).
                del self.open[c]
                self.unreach[c] = None
                self._emit(ev.Unreachable(c, self.grid.vbar(c), "cable_length"))
                continue
            if opt is None:
                self.deferred[c] = None
                continue
            retreat, travel, chk = opt
            if retreat:
                self.commit = c
                return self._retreat(retreat, "saddle_line" if self._saddle_pending else "cable")
            return self._travel(c, travel, chk)
        return None

    def _saddle_retreat(self) -> Action | None:
        """Paper step 3.4: retreat along the cable's path across the new saddle line.

        The way home along the cable crosses the new line where the cable does; the retreat goes
        past its last such step, and no further than the shortest way on needs: from any cell of
        the cable's route after that step the robot may head for an open cell (of any sub-list on
        the stack, as `_current_corridor` would rank them from there) reached in the good class,
        and the retreat and that travel are chosen together, fewest steps in all first (the cell
        then breaks ties as in `_candidates`). Before, the retreat was whatever route the nearest
        cell of the current sub-list needed: paper-fig6 went 12 steps back round B1 to (-4, 3)
        and 10 on to (3, 0), where 6 steps took it across the line and 6 more to the open cell
        (-2, 11) beside it (l/nD: paper-fig6 1.470 -> 1.391; 160 random worlds of the kinds
        1.517 -> 1.474 and 160 of no kind 1.539 -> 1.501, where greedy makes 1.501 and 1.532).
        None if the cable does not cross the new line (the robot is on the line's side already;
        the line stays a boundary until a retreat, as before) or no such route is found (the
        route search of `_plan_to` takes over)."""
        path = self._home_path()
        if path is None:
            return None
        cells = (self.cell, *path)
        last = None
        for k in range(1, len(cells)):
            a, b = cells[k - 1], cells[k]
            if (min(a, b), max(a, b)) in self._pending_edges:
                last = k
        if last is None:
            return None
        top = self.stack[-1] if self.stack else None
        stacked = set(self.stack)
        opens = [c for c in self.open if c not in self.deferred and self.label.get(c) in stacked]
        best: dict[Cell, tuple] = {}
        for k in range(last, len(cells)):
            dist = bfs(cells[k], self._covered, self._edge_ok)
            for c in opens:
                s = self._steps_to(c, dist)
                if s < math.inf:
                    key = (k + s, self.label.get(c) != top, round(self.grid.vbar(c), 9), c, k)
                    if c not in best or key < best[c]:
                        best[c] = key
        for _, _, _, c, k in sorted(best.values())[:SADDLE_TRIES]:
            travel = self._direct_path(c, cells[k])
            if travel is None:
                continue
            retreat = tuple(path[:k])
            chk = self._check(retreat + travel)
            if chk.ok and self._good_class(c, chk.final_length):
                if self.label[c] != top:
                    self._to_top(self.label[c])
                self.commit = c
                self._then = (c, cells[k], travel)
                return self._retreat(retreat, "saddle_line")
        return None

    def _after_retreat(self) -> Action | None:
        """The travel planned with the saddle-line retreat just made, if it still checks."""
        then, self._then = self._then, None
        if then is None or then[0] != self.commit or then[1] != self.cell:
            return None
        return self._travel_if_good(then[0], then[2])

    def _to_top(self, cid: int) -> None:
        """Sub-list cid, stacked, becomes the current one."""
        self.stack.remove(cid)
        self.stack.append(cid)
        self._ncomp[cid] = len(self._components(cid))

    def _travel_if_good(self, c: Cell, path: tuple[Cell, ...]) -> Action | None:
        """Travel to c along path if it passes the cable check and arrives in the good class."""
        chk = self._check(path)
        return self._travel(c, path, chk) if chk.ok and self._good_class(c, chk.final_length) else None

    def _first_direct(self, cands: list[Cell]) -> tuple[Cell, tuple[Cell, ...], Check] | None:
        """(cell, path, check) of the first of the first few candidates whose fewest-steps path
        passes the cable check and arrives in the good class (no retreat needed), else None."""
        for c in cands[:DIRECT_TRIES]:
            path = self._direct_path(c)
            if path is None:
                continue
            chk = self._check(path)
            if chk.ok and self._good_class(c, chk.final_length):
                return c, path, chk
        return None

    def _direct_path(self, c: Cell, start: Cell | None = None) -> tuple[Cell, ...] | None:
        start = self.cell if start is None else start
        corner = self._corner_of if self.corner_cuts and self.diagonal_paths else None
        return shortest_path(start, c, self._covered, edge_ok=self._edge_ok, corner=corner)

    def _corner_of(self, a: Cell, c: Cell) -> Cell | None:
        """The corner to list between diagonal neighbours a and c, if the robot may drive a -> c
        (c may be open: a search reaches open cells only as its goal)."""
        return (c[0], a[1]) if self._leg_ok(a, c, c) else None

    def _best_route(self, c: Cell):
        """(retreat leg, travel path, check) of the shortest acceptable route to c, or None.

        Start points: here, then back along the cable to its last anchor, the one before, ..., S
        (retreating unwinds the cable). From each, two ways on: the fewest-steps path, and the
        steepest descent of V̄ from c joined where it is nearest (the geodesic's homotopy class, so
        the cable arrives short). Routes are tried shortest first; the first that passes the cable
        check and arrives in an acceptable class wins, else the shortest one passing the check.
        """
        chain = self._descent_chain(c)
        starts: list[tuple[tuple[Cell, ...], Cell]] = [((), self.cell), *self._along_cable()]
        legs, here = starts[-1]
        if here != (0, 0):
            home = shortest_path(here, (0, 0), self._covered, edge_ok=self._step_ok)
            if home is not None:
                starts.append((legs + home, (0, 0)))
        options: list[tuple[int, int, tuple[Cell, ...], tuple[Cell, ...]]] = []
        for n, (retreat, x) in enumerate(starts):
            seen = []
            for travel in (self._direct_path(c, x), self._join_descent(x, chain)):
                if travel is not None and travel not in seen:
                    seen.append(travel)
                    options.append((len(retreat) + len(travel), n, retreat, travel))
        geo = self._geodesic_route(c)
        if geo is not None:
            options.append((len(geo[0]) + len(geo[1]), -1, geo[0], geo[1]))
        options.sort(key=lambda o: (o[0], o[1]))
        best_valid = None
        for _, _, retreat, travel in options:
            chk = self._check(retreat + travel)
            if not chk.ok:
                continue
            if self._good_class(c, chk.final_length):
                return retreat, travel, chk
            if best_valid is None:
                best_valid = (retreat, travel, chk)
        return best_valid

    def _geodesic_route(self, c: Cell):
        """Unwind the cable to where it leaves V̄'s shortest path to c, then follow that path's
        bends: the paper's retreat along the cable followed by travel in the geodesic's class."""
        lo, f = self._field
        i, j = c[0] - lo[0], c[1] - lo[1]
        if not (0 <= i < f.dist.shape[0] and 0 <= j < f.dist.shape[1]) or not np.isfinite(f.dist[i, j]):
            return None
        bends = self._bend_chain(int(f.parent[i, j]))
        anchors = self.cable_points()[1:-1]
        k = 0
        while k < min(len(bends), len(anchors)) and math.dist(bends[k], anchors[k]) < 1e-6:
            k += 1
        if k == len(anchors) and k == len(bends):
            return None  # the cable already follows the geodesic: the direct routes cover this
        here = self.cell
        retreat: list[Cell] = []
        for a in range(len(anchors) - 1, k - 1, -1):
            a_cell = self._anchor_cell(anchors, a)
            if a_cell is None or a_cell == here:
                continue
            leg = shortest_path(here, a_cell, self._covered, line=(here, a_cell), edge_ok=self._step_ok)
            if leg is None:
                return None
            retreat.extend(leg)
            here = a_cell
        travel: list[Cell] = []
        pts = [*bends[k:]]
        for b in range(len(pts)):
            b_cell = self._bend_cell(pts, b)
            if b_cell is None or b_cell == here:
                continue
            leg = shortest_path(here, b_cell, self._covered, line=(here, b_cell), edge_ok=self._edge_ok)
            if leg is None:
                return None
            travel.extend(leg)
            here = b_cell
        leg = shortest_path(here, c, self._covered, edge_ok=self._edge_ok) if here != c else ()
        if leg is None:
            return None
        travel.extend(leg)
        if not travel:
            return None
        return tuple(retreat), tuple(travel)

    def _bend_chain(self, node: int) -> list[Point]:
        """Bend points (metres) of the shortest path from S ending at `node` (-1: none)."""
        lo, f = self._field
        if getattr(self, "_npar_for", None) is not f:
            nodes = np.asarray(f.nodes, dtype=float).reshape(-1, 2)
            self._npar = _node_parents(
                np.vstack([np.asarray(self.grid.base).reshape(1, 2), nodes]),
                np.concatenate([[0.0], np.asarray(f.node_dist, dtype=float)]),
            )
            self._npar_for = f
        out: list[Point] = []
        nodes = np.asarray(f.nodes, dtype=float).reshape(-1, 2)
        k = node + 1  # extended index (0 = S)
        for _ in range(len(nodes) + 1):
            if k <= 0:
                break
            out.append((float(nodes[k - 1, 0]), float(nodes[k - 1, 1])))
            k = int(self._npar[k])
        out.reverse()
        return out

    def _bend_cell(self, pts: list[Point], b: int) -> Cell | None:
        """The covered cell round bend b: diagonal to its single blocked cell (where a path bending
        there passes), else the nearest covered one."""
        bx, by = pts[b]
        around = []
        for dx in (-0.5, 0.5):
            for dy in (-0.5, 0.5):
                around.append(self.grid.cell_of(bx + dx * self.D, by + dy * self.D))
        blocked = [q for q in around if not self.grid.is_passable(q)]
        if len(blocked) == 1:
            q = blocked[0]
            cx, cy = self.grid.cell_center(q)
            opp = self.grid.cell_of(2 * bx - cx, 2 * by - cy)
            if self._covered(opp):
                return opp
        cands = sorted(q for q in around if self._covered(q))
        return cands[0] if cands else None

    def _descent_chain(self, c: Cell) -> list[Cell] | None:
        """c, then downhill in V̄ through covered cells to S (None if it gets stuck), by steps the
        robot was not stopped on (else a route along it retries a step that failed)."""
        chain = [c]
        here = c
        for _ in range(100000):
            if here == (0, 0):
                return chain
            v = self.grid.vbar(here)
            best = None
            for d in NEIGHBOURS:
                q = _add(here, d)
                if self._covered(q) and self._step_ok(here, q):  # never over a step found no way
                    key = (self.grid.vbar(q), q)
                    if key[0] < v - 1e-9 and (best is None or key < best):
                        best = key
            if best is None:
                return None
            here = best[1]
            chain.append(here)
        return None

    def _join_descent(self, x: Cell, chain: list[Cell] | None) -> tuple[Cell, ...] | None:
        """x -> the nearest cell of the descent chain -> up the chain to its head."""
        if chain is None:
            return None
        dist = bfs(x, self._covered, self._edge_ok)
        best = None
        for i in range(1, len(chain)):
            if chain[i] in dist:
                key = (dist[chain[i]] + i, i)
                if best is None or key < best:
                    best = key
        if best is None:
            return None
        i = best[1]
        lead = shortest_path(x, chain[i], self._covered, edge_ok=self._edge_ok) if x != chain[i] else ()
        if lead is None:
            return None
        return tuple(lead) + tuple(reversed(chain[:i]))

    def _good_class(self, c: Cell, cable_m: float) -> bool:
        """Whether arriving at c with this much cable is acceptable without retreating first."""
        v = self.grid.vbar(c)
        return cable_m <= v + max(self.class_tol, self.slack_share * (self.limit - v))

    def _anchor_cell(self, anchors: list[Point], k: int) -> Cell | None:
        """The covered cell at anchor k on the side the cable arrives from."""
        ax, ay = anchors[k]
        nxt = anchors[k + 1] if k + 1 < len(anchors) else self._center(self.cell)
        vx, vy = nxt[0] - ax, nxt[1] - ay
        n = math.hypot(vx, vy) or 1.0
        px, py = ax + 0.5 * self.D * vx / n, ay + 0.5 * self.D * vy / n
        best = None
        for dx in (-0.5, 0.5):
            for dy in (-0.5, 0.5):
                c = self.grid.cell_of(ax + dx * self.D, ay + dy * self.D)
                if not self._covered(c):
                    continue
                cx, cy = self._center(c)
                key = ((cx - px) ** 2 + (cy - py) ** 2, c)
                if best is None or key < best:
                    best = key
        return None if best is None else best[1]

    def _check(self, path: tuple[Cell, ...]) -> Check:
        """The cable check of a route; to a reach-in cell the last step may take the cable up to
        `reach`, if the stop short of the centre (`_stop_point`) is deep enough inside."""
        c = path[-1]
        x = self._excess_fn()
        if self.grid.vbar(c) <= self.limit + 1e-9:
            return check_path(self.cable, self.cell, path, self._center, self.limit, self.clearance, excess=x)
        chk = check_path(
            self.cable,
            self.cell,
            path,
            self._center,
            self.limit,
            self.clearance,
            final_limit=self.reach,
            excess=x,
        )
        over = chk.final_length - chk.final_excess > self.limit + 1e-9
        if chk.ok and over and self._stop_point(path) is None:
            return dataclasses.replace(chk, ok=False, reason="reach")
        return chk

    def _stop_point(self, path: tuple[Cell, ...]) -> Point | None:
        """Where the last step of `path` stops with the cable model at the limit, if that is at
        least REACH_IN_DEPTH D inside the target cell (else None).

        The cable's length along a straight step is convex (the distance to its last anchor) and
        under the limit where the step starts, so the stop is found by bisection on the step, each
        point measured on a copy of the model (it may wrap or unwrap on the way)."""
        cab = self.cable.copy()
        start = self.pos
        for cell in path[:-1]:
            start = self._center(cell)
            cab.move_to(start)
        end = self._center(path[-1])

        def at(t: float) -> Point:
            return (start[0] + t * (end[0] - start[0]), start[1] + t * (end[1] - start[1]))

        kept = self._excess_of(cab) > 0.0

        def length(t: float) -> float:  # as the limit counts it (`_excess_of`)
            c2 = cab.copy()
            c2.move_to(at(t))
            x = self._excess_of(c2)
            # A point where the cable no longer keeps the reel's anchors loses their excess: the
            # length jumps; the stop stays before it.
            return math.inf if kept and x == 0.0 else c2.length() - x

        lo, hi = 0.0, 1.0
        if length(lo) > self.limit + 1e-9:
            return None
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if length(mid) <= self.limit:
                lo = mid
            else:
                hi = mid
        q = at(lo)
        inner = (0.5 - REACH_IN_DEPTH) * self.D + 1e-9
        if max(abs(q[0] - end[0]), abs(q[1] - end[1])) > inner:
            return None
        return q

    def _travel(self, c: Cell, path: tuple[Cell, ...], chk) -> Action:
        stop = self._stop_point(path) if chk.final_length - chk.final_excess > self.limit + 1e-9 else None
        # A reach-in stop is placed on the last axis step: that corner stays.
        cut, _ = self._corner_cuts(path[:-1] if stop is not None else path, path, self.limit, self.clearance)
        act = Action("travel", path, c, stop_at=stop, cut=cut)
        driven = act.driven()
        self._emit(ev.Extract(c, self.grid.vbar(c), self.label.get(c, -1)))
        self._emit(ev.Travel(c, path, self._driven_m(driven), chk.final_length, cut, chk.final_excess))
        self.plan = list(driven)
        self.commit = None
        self._stop = None if stop is None else (c, stop)
        if stop is not None:
            self._emit(ev.ReachIn(c, stop, self.grid.vbar(c)))
        return act

    def _retreat(self, path: tuple[Cell, ...], reason: str) -> Action:
        self._stop = None
        cut, chk = self._corner_cuts(path, path, math.inf, 0.0)
        act = Action("retreat", path, path[-1], cut=cut)
        if chk is None:  # nothing cut: the path as it is
            chk = check_path(self.cable, self.cell, path, self._center, math.inf)
        self._emit(ev.Retreat(path[-1], reason, path, chk.final_length, act.cut))
        if reason == "saddle_line":
            self._pending_cells.clear()
            self._pending_edges = set()
        self.plan = list(act.driven())
        return act

    def _driven_m(self, cells: Sequence[Cell]) -> float:
        prev, out = self.pos, 0.0
        for c in cells:
            p = self._center(c)
            out += math.dist(prev, p)
            prev = p
        return out

    def _corner_cuts(
        self, head: tuple[Cell, ...], path: tuple[Cell, ...], limit: float, clearance: float
    ) -> tuple[tuple[int, ...], Check | None]:
        """Indices of the cells of `head` (a leading part of `path`) the robot may drive past:
        from each cell driven to, a straight leg (up to `leg_span`) to the farthest cell of the
        path it can reach over covered floor (`straight_leg_ok`: the sweep of steps between
        covered cells holds the robot's disc all along the leg; the open target may end it).
        Across open floor a staircase is most of a route's length: a diagonal costs sqrt(2) D for
        2 D (bundled worlds l/nD 1.554 -> 1.519, 160 random worlds 1.437 -> 1.413). Not over a
        step the robot was stopped on, a block a leg was stopped in, or a virtual boundary; and
        only if the driven polyline passes the same cable check (crossing, clearance, limit) as
        the path, else none (the path itself passed it). With them, that check of the driven
        cells (None if none are cut)."""
        if not self.corner_cuts or len(head) < 2:
            return (), None
        pts = (self.cell, *path)
        target = path[-1]
        keep: list[int] = []  # indices into pts of the cells driven to
        i = 0
        while i < len(pts) - 1:
            j = i + 1
            if i < len(head):
                # A leg spanning s cells each way passes at most 2 s cells of the path.
                for k in range(min(len(head), i + 2 * self.leg_span), i + 1, -1):
                    a, b = pts[i], pts[k]
                    if max(abs(b[0] - a[0]), abs(b[1] - a[1])) > self.leg_span:
                        continue
                    if a[0] != b[0] and a[1] != b[1] and self._leg_ok(a, b, target):
                        j = k
                        break
            keep.append(j)
            i = j
        kept = set(keep)
        cut = tuple(k - 1 for k in range(1, len(pts)) if k not in kept)
        if not cut:
            return (), None
        driven = [pts[k] for k in keep]
        final = self.reach if limit != math.inf and self.grid.vbar(target) > self.limit + 1e-9 else None
        x = self._excess_fn()
        chk = check_path(
            self.cable, self.cell, driven, self._center, limit, clearance, final_limit=final, excess=x
        )
        return (cut, chk) if chk.ok else ((), None)

    def _leg_ok(self, a: Cell, b: Cell, target: Cell) -> bool:
        """Whether the robot may drive straight from a to b over covered cells (the open target
        may be one of them): not a pair it was stopped on, nor through a block a leg was stopped
        in, nor over a virtual boundary (`straight_leg_ok`)."""

        def cell_ok(q: Cell) -> bool:
            return self._covered(q) or (q == target and self.grid.state(q) == FREE)

        return self._step_ok(a, b) and straight_leg_ok(
            a, b, cell_ok, self._edge_ok, lambda block: block not in self._no_leg
        )

    def adopt_cable(self, points: list[Point]) -> bool:
        """Take the way round the obstacles of `points` (S, wrap corners, robot: a cable the
        daemon's reel agrees with) when this model is shorter than that cable: replayed over
        this model's obstacles, its end brought back to the robot's place in this model. A model
        shorter than the real cable lets moves pay out past L. It gets that way when a cell is
        found blocked after the cable has passed over it: the replay of the old cable's points
        over the new obstacle set (`_rebuild_cable`) can then take the other side of the obstacle
        (random polygon world 9: 7.93 m by this model, 8.46 m out, the robot held at L). Returns
        whether the model was replaced (only ever by a longer one)."""
        cab = self._cable_over_known([*points[1:], self.pos])
        if cab.length() <= self.cable_length() + 1e-9:
            return False
        self.cable = cab
        self._cable_dirty = False
        self.plan = []
        return True

    def set_cable_excess(self, fix: CableExcess | None) -> None:
        """The daemon's reel on how much longer than the real cable this model is (None: nothing).

        The model wraps the corners of whole obstacle cells, the real cable the real obstacles'
        corners inside them, so the model is never shorter and round furniture off the grid much
        longer (lab-map: 5.9 m where the reel read 4.8 m, and the cells behind the partition,
        within L of S, were out of reach by the model). Moves then count the limit on the model's
        length less the excess they are known to keep (`_excess_of`), and O reaches as much
        farther as the cable here has (in EXCESS_STEP_M steps). Taken at the next decision."""
        if fix is not None and not all(map(math.isfinite, (fix.prefix, fix.sigma, fix.sigma_corner))):
            fix = None
        self._fix = fix

    def _update_excess(self) -> None:
        """O's reach from here: the excess the model's cable has now, in EXCESS_STEP_M steps."""
        x = math.floor(self._excess_of(self.cable) / EXCESS_STEP_M) * EXCESS_STEP_M if self.cable else 0.0
        if x != self._excess:
            self._excess = x
            self._refresh_open()

    def _excess_of(self, cab: Cable) -> float:
        """How much longer than the real cable model cable `cab` is known to be (CableExcess.of)."""
        return 0.0 if self._fix is None else self._fix.of(cab.points(), self.D, EXCESS_SLACK_M)

    def _excess_fn(self):
        return self._excess_of if self._fix is not None else None

    def restart_at_base(self) -> list:
        """The robot is at S and the daemon's reel says the real cable is in, after the daemon gave
        up coverage because this model was out of step with the real cable (it found no way home,
        or the reel disagreed with it) and drove the robot's own trail home. The model starts again
        straight from S, as at the start, and the cells given up for want of a path over it are
        opened again; what is known of the floor is kept. Cells beyond the cable's reach stay in U.
        """
        mark = len(self.events)
        self.cell = (0, 0)
        self.plan, self.commit, self._then, self._stop, self._fix = [], None, None, None, None
        self.pos = self._center((0, 0))
        self.cable = self._cable_over_known()
        self._cable_dirty = False
        back = [c for c in self.dropped if self.grid.state(c) == FREE]
        self.dropped.clear()
        self.deferred.clear()
        self._home_tried.clear()
        if back:
            cid = self._new_corridor()
            self.stack.append(cid)
            for c in back:
                self._open_cell(c, cid)
        self._done = False
        self._emit(ev.Restart(tuple(back)))
        return self.events[mark:]

    def retreat_action(self) -> Action | None:
        """Abandon coverage (the daemon's low battery or stuck abort): home along the cable."""
        if self.cell == (0, 0) and self.cable_length() < 1e-6:
            return None
        path = self._home_path()
        return None if path is None else self._retreat(path, "abort")

    def _along_cable(self) -> list[tuple[tuple[Cell, ...], Cell]]:
        """Back along the cable, anchor by anchor (the last wrap corner first): for each, the cells
        from here to that anchor's cell through covered cells, and that cell."""
        return self._along_cable_walk()[0]

    def _along_cable_walk(self):
        """(`_along_cable`, a copy of the cable model as it is after the last of those legs)."""
        pts = self.cable_points()
        anchors = pts[1:-1]
        legs: list[Cell] = []
        here = self.cell
        cab = self.cable.copy() if self.cable is not None else None
        prefix = [0.0]
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            prefix.append(prefix[-1] + math.dist(a, b))
        out: list[tuple[tuple[Cell, ...], Cell]] = []
        for k in range(len(anchors) - 1, -1, -1):
            a_cell = self._anchor_cell(anchors, k)
            if a_cell is None or a_cell == here:
                continue
            expect = prefix[k + 1] + math.dist(anchors[k], self._center(a_cell))
            got = self._cable_leg(cab, here, a_cell, (anchors[k], pts[k + 2]), expect)
            if got is None:
                continue
            leg, cab = got
            legs.extend(leg)
            here = a_cell
            out.append((tuple(legs), here))
        return out, cab

    def _cable_leg(self, cab, here: Cell, goal: Cell, seg: tuple[Point, Point], expect: float):
        """(cells here -> goal retracing the cable segment seg, the cable copy after them), or None.

        The fewest-steps path may pass an obstacle on the other side from the cable (equal steps
        either side of a block): that winds the cable instead of unwinding it, and a retreat home
        along it never gets the cable back. So the leg is tried on a copy of the cable (no
        crossing, no longer than `expect` on arrival); failing that, the path is kept to covered
        cells next to the segment (within about a cell), and as a last resort the fewest-steps
        path is taken if it does not cross the cable, whatever its length.
        """
        line = (self._cell_coords(seg[0]), self._cell_coords(seg[1]))
        first = shortest_path(here, goal, self._covered, line=line, edge_ok=self._step_ok)
        if cab is None:
            return None if first is None else (first, None)
        tries = [first]
        for r in (1.0, 1.45):
            reach = r * self.D

            def near(c: Cell, reach=reach) -> bool:
                return self._covered(c) and seg_dist(self._center(c), seg[0], seg[1]) <= reach

            tries.append(shortest_path(here, goal, near, line=line, edge_ok=self._step_ok))
        tol = 0.1 * self.D
        for leg in tries:
            if leg is None:
                continue
            c2 = cab.copy()
            if any(c2.move_to(self._center(c)).crossed for c in leg):
                continue
            if c2.length() <= expect + tol:
                return leg, c2
        if first is None:
            return None
        # Last resort: the fewest-steps path, longer than expected, but never one over the cable
        # (that would end "home" with the cable wound round an obstacle and across its own start).
        c2 = cab.copy()
        if any(c2.move_to(self._center(c)).crossed for c in first):
            return None
        return first, c2

    def _cell_coords(self, p: Point) -> tuple[float, float]:
        """A point in (fractional) planner cell coordinates (cell centres are integers)."""
        bx, by = self.grid.base
        return ((p[0] - bx) / self.D, (p[1] - by) / self.D)

    def _home_path(self) -> tuple[Cell, ...] | None:
        """Back along the cable: through its anchors in reverse order, then to S.

        Steps marked no way are avoided, unless that leaves no way home: the cable runs where the
        robot has been, so the way it came is worth another try before giving up."""
        path = self._home_path_legs()
        if path is None and self._no_way:
            saved, self._no_way = self._no_way, set()
            try:
                path = self._home_path_legs()
            finally:
                self._no_way = saved
        return path

    def _home_path_legs(self) -> tuple[Cell, ...] | None:
        along, cab = self._along_cable_walk()
        legs, here = along[-1] if along else ((), self.cell)
        if here == (0, 0):
            return legs
        pts = self.cable_points()
        first = pts[1] if len(pts) > 2 else pts[-1]
        got = self._cable_leg(cab, here, (0, 0), (self.grid.base, first), 0.0)
        if got is None:
            return None
        return legs + got[0]

    def _final_phase(self) -> Action | None:
        """O has no cell left to try: pick up stragglers, retry deferred cells from S, go home."""
        # Safety net: a known free cell next to a covered one that is in neither list (held back by
        # a virtual boundary, or dropped from a sub-list) is opened now rather than lost.
        strays = [
            c
            for c in self.grid.cells_with(FREE)
            if c not in self.open
            and c not in self.unreach
            and c not in self.dropped
            and any(self._covered(_add(c, d)) for d in NEIGHBOURS)
        ]
        if strays:
            cid = self._new_corridor()
            self.stack.append(cid)
            for c in strays:
                self._open_cell(c, cid)
            if any(c in self.open for c in strays):
                return None
        at_home = self.cell == (0, 0) and self.cable_length() < 1e-6
        if self.deferred:
            if not at_home:
                path = self._home_path()
                if path is not None and path:
                    return self._retreat(path, "home")
            for c in list(self.deferred):
                if c in self._home_tried:
                    del self.deferred[c]
                    self.open.pop(c, None)
                    self.dropped[c] = None
                    self._emit(ev.Unreachable(c, self.grid.vbar(c), "no_path"))
                else:
                    self._home_tried[c] = None
            self.deferred.clear()
            if self.open:
                return None
        if not at_home:
            path = self._home_path()
            if path:
                return self._retreat(path, "home")
        self._done = True
        self._emit(ev.Done(self.grid.count(COVERED), self.path_m, len(self.unreach) + len(self.dropped)))
        return None


# ---------------------------------------------------------------------- array helpers
def _holes_count(passable: np.ndarray) -> int:
    """Holes of the (4-connected, single-component) passable set: 1 - Euler number (Gray's
    bit-quad counts for 4-connectivity), all vectorised."""
    p = np.pad(passable.astype(np.int8), 1)
    a, b, c, d = p[:-1, :-1], p[1:, :-1], p[:-1, 1:], p[1:, 1:]
    s = a + b + c + d
    q1 = int(np.count_nonzero(s == 1))
    q3 = int(np.count_nonzero(s == 3))
    qd = int(np.count_nonzero((s == 2) & (a == d)))
    euler = (q1 - q3 + 2 * qd) // 4
    return max(0, 1 - euler)


def _find_holes(passable: np.ndarray) -> list[list[tuple[int, int]]]:
    """8-connected components of non-passable cells not connected to the window border."""
    cols, rows = passable.shape
    seen = np.zeros_like(passable, dtype=bool)
    holes = []
    for i in range(cols):
        for j in range(rows):
            if passable[i, j] or seen[i, j]:
                continue
            comp = [(i, j)]
            seen[i, j] = True
            border = False
            queue = deque([(i, j)])
            while queue:
                x, y = queue.popleft()
                if x in (0, cols - 1) or y in (0, rows - 1):
                    border = True
                for dx, dy in EIGHT:
                    u, v = x + dx, y + dy
                    if 0 <= u < cols and 0 <= v < rows and not passable[u, v] and not seen[u, v]:
                        seen[u, v] = True
                        comp.append((u, v))
                        queue.append((u, v))
            if not border:
                holes.append(comp)
    return holes


def _count_decreased(old_field, new_field, eps: float) -> int:
    lo0, f0 = old_field
    lo1, f1 = new_field
    d1 = np.asarray(f1.dist)
    d0 = np.asarray(f0.dist)
    ox, oy = lo0[0] - lo1[0], lo0[1] - lo1[1]
    if ox < 0 or oy < 0:
        return 0
    sub = d1[ox : ox + d0.shape[0], oy : oy + d0.shape[1]]
    if sub.shape != d0.shape:
        return 0
    ok = np.isfinite(d0) & np.isfinite(sub)
    return int(np.count_nonzero(sub[ok] < d0[ok] - eps))


def _winding(field, origin: Point, d: float, h: Point, source: Point) -> np.ndarray:
    """Angle swept around point h by the shortest path from S to each cell centre (inf where
    unreachable): the sum of the signed angles of its straight pieces, each under pi."""
    nodes = np.vstack(
        [np.asarray(source, dtype=float).reshape(1, 2), np.asarray(field.nodes, dtype=float).reshape(-1, 2)]
    )
    nd = np.concatenate([[0.0], np.asarray(field.node_dist, dtype=float)])
    npar = _node_parents(nodes, nd)
    ang = np.full(len(nodes), np.inf)
    ang[0] = 0.0
    for i in np.argsort(nd, kind="stable"):
        p = npar[i]
        if p >= 0 and np.isfinite(ang[p]):
            ang[i] = ang[p] + _signed_angle(h, nodes[p], nodes[i])
    dist = np.asarray(field.dist, dtype=float)
    parent = np.asarray(field.parent).astype(int) + 1  # -1 (straight from S) -> index 0 = S
    cols, rows = dist.shape
    xs = origin[0] + (np.arange(cols) + 0.5) * d
    ys = origin[1] + (np.arange(rows) + 0.5) * d
    cx, cy = np.meshgrid(xs, ys, indexing="ij")
    ok = np.isfinite(dist)
    out = np.full(dist.shape, np.inf)
    pi_ = parent[ok]
    px, py = nodes[pi_, 0], nodes[pi_, 1]
    a0 = np.arctan2(py - h[1], px - h[0])
    a1 = np.arctan2(cy[ok] - h[1], cx[ok] - h[0])
    da = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
    out[ok] = ang[pi_] + da
    return out


def _signed_angle(h: Point, a, b) -> float:
    a0 = math.atan2(a[1] - h[1], a[0] - h[0])
    a1 = math.atan2(b[1] - h[1], b[0] - h[0])
    return (a1 - a0 + math.pi) % (2 * math.pi) - math.pi


def _node_parents(nodes: np.ndarray, nd: np.ndarray) -> np.ndarray:
    """Each node's predecessor on its shortest path: the node j with nd[j] + |n_j n_i| == nd[i]
    (the geodesic is exact, so the match is exact up to rounding); -1 for the source."""
    k = len(nodes)
    out = np.full(k, -1, dtype=int)
    if k == 0:
        return out
    diff = nodes[:, None, :] - nodes[None, :, :]
    dd = np.hypot(diff[..., 0], diff[..., 1])  # dd[i, j] = |n_i - n_j|
    cand = nd[None, :] + dd  # via j
    for i in range(k):
        if i == 0 or not np.isfinite(nd[i]):
            continue
        err = np.abs(cand[i] - nd[i])
        err[i] = np.inf
        err[nd >= nd[i] - 1e-12] = np.inf  # predecessors are strictly closer to S
        j = int(np.argmin(err))
        if err[j] < 1e-6:
            out[i] = j
    return out


def _saddle_pairs(theta: np.ndarray, reachable: np.ndarray) -> list[tuple[Cell, Cell]]:
    """4-adjacent (lower, higher) index pairs whose shortest paths wind differently round a hole."""
    t = np.where(reachable, theta, np.nan)
    out: list[tuple[Cell, Cell]] = []
    with np.errstate(invalid="ignore"):
        ii, jj = np.nonzero(np.abs(t[1:, :] - t[:-1, :]) > math.pi)
        out += [((int(i), int(j)), (int(i) + 1, int(j))) for i, j in zip(ii, jj, strict=True)]
        ii, jj = np.nonzero(np.abs(t[:, 1:] - t[:, :-1]) > math.pi)
        out += [((int(i), int(j)), (int(i), int(j) + 1)) for i, j in zip(ii, jj, strict=True)]
    return sorted(out)


def _saddle_mask(theta: np.ndarray, reachable: np.ndarray) -> np.ndarray:
    """Cells with a 4-neighbour whose shortest path winds the other way round the hole."""
    mask = np.zeros(theta.shape, dtype=bool)
    t = np.where(reachable, theta, np.nan)
    for axis in (0, 1):
        a = np.take(t, range(0, t.shape[axis] - 1), axis=axis)
        b = np.take(t, range(1, t.shape[axis]), axis=axis)
        with np.errstate(invalid="ignore"):
            jump = np.abs(a - b) > math.pi
        if axis == 0:
            mask[:-1, :] |= jump
            mask[1:, :] |= jump
        else:
            mask[:, :-1] |= jump
            mask[:, 1:] |= jump
    return mask
