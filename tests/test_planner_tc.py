import json
import warnings

import numpy as np
import pytest

from tc_robot.core.grid import COVERED, FREE, NEIGHBOURS, OBSTACLE
from tc_robot.core.planner import Action, make_planner
from tc_robot.core.planner.events import EVENT_KINDS
from tc_robot.core.planner.paths import check_path
from tc_robot.emulator.ideal import run_ideal
from tc_robot.world import load_world
from tc_robot.world.random_worlds import random_world

warnings.filterwarnings("ignore", category=RuntimeWarning)


def _sensing(world):
    """Perfect local sensing in `world`: a cell -> the states of its four neighbours."""
    free = world.free_cells()
    bc = world.base_cell

    def sense(c):
        out = {}
        for dc, dr in NEIGHBOURS:
            q = (c[0] + dc, c[1] + dr)
            w = (bc[0] + q[0], bc[1] + q[1])
            out[q] = FREE if world.in_grid(w) and free[w] else OBSTACLE
        return out

    return sense


def _drive(world, bumps_on, step_only=False):
    """The planner on `world` with perfect motion and sensing, except that a step for which
    `bumps_on(planner, here, cell, action)` is true bumps (on_blocked, with `step_only`) instead
    of arriving. Returns (planner, where the robot ended, how many bumps)."""
    sense = _sensing(world)
    p = make_planner("tc", world.base, world.cell_size, world.cable_length)
    p.start()
    p.on_arrival((0, 0), sense((0, 0)))
    here, bumps = (0, 0), 0
    for _ in range(3000):
        act = p.next_action()
        if act is None:
            break
        for c in act.driven():
            if bumps_on(p, here, c, act):
                bumps += 1
                p.on_blocked(here, c, step_only=step_only)
                break
            here = c
            p.on_arrival(c, sense(c))
    return p, here, bumps


@pytest.fixture(scope="module")
def fig6():
    world = load_world("paper-fig6")
    return world, run_ideal(world, "tc")


def obstacle_blocks(world):
    """Internal obstacles as sets of planner cells (relative to S), bottom first."""
    free = world.free_cells()
    bc = world.base_cell
    seen = set()
    blocks = []
    for i in range(world.cols):
        for j in range(world.rows):
            if free[i, j] or (i, j) in seen:
                continue
            comp, stack = set(), [(i, j)]
            seen.add((i, j))
            while stack:
                c = stack.pop()
                comp.add((c[0] - bc[0], c[1] - bc[1]))
                for d in NEIGHBOURS:
                    q = (c[0] + d[0], c[1] + d[1])
                    if world.in_grid(q) and not free[q] and q not in seen:
                        seen.add(q)
                        stack.append(q)
            blocks.append(comp)
    return sorted(blocks, key=lambda b: min(c[1] for c in b))


def test_fig6_full_coverage_no_crossing_home(fig6):
    world, run = fig6
    rep = run.report
    assert rep["coverage"] == 1.0
    assert rep["cable_crossings"] == 0 and rep["over_tension_events"] == 0
    assert rep["returned_to_base"]
    assert rep["max_payout_m"] <= world.cable_length + 1e-9
    assert run.bad_moves == 0
    assert run.model_shorter_m <= 1e-9  # the true cable is never longer than the planner's model


def test_fig6_event_sequence_follows_the_paper(fig6):
    world, run = fig6
    b1, b2 = obstacle_blocks(world)
    ev = [e.to_dict() for e in run.events]
    kinds = [e["kind"] for e in ev]
    first_io = kinds.index("internal_obstacle")
    splits_before = [e["cell"] for e in ev[:first_io] if e["kind"] == "split_cell"]

    def touches(cell, block):
        return any((cell[0] + dc, cell[1] + dr) in block for dc, dr in NEIGHBOURS)

    # (a)-(c): contact with B1 is a split cell, then contact with B2 another one.
    assert len(splits_before) >= 2
    assert touches(splits_before[0], b1)
    assert any(touches(c, b2) for c in splits_before[1:])
    # (d): the loop round B1 closes, its saddle line is defined, the robot retreats across it.
    io1 = ev[first_io]
    assert {tuple(c) for c in io1["cells"]} == b1
    assert io1["vbar_decreased"] > 0
    assert kinds[first_io + 1] == "saddle_line" and ev[first_io + 1]["cells"]
    after = ev[first_io + 2 :]
    first_move = next(e for e in after if e["kind"] in ("travel", "retreat"))
    assert first_move["kind"] == "retreat" and first_move["reason"] == "saddle_line"
    # (e)-(h): another split cell, the cable limit, then the loop round B2 and its saddle line.
    second_io = first_io + 2 + [e["kind"] for e in after].index("internal_obstacle")
    middle = kinds[first_io + 2 : second_io]
    assert "split_cell" in middle
    assert any(e["kind"] == "unreachable" and e["reason"] == "cable_length" for e in ev[:second_io])
    assert {tuple(c) for c in ev[second_io]["cells"]} == b2
    assert kinds[second_io + 1] == "saddle_line"
    # (i): home along the cable, done.
    assert ev[-2]["kind"] == "retreat" and ev[-2]["reason"] == "home" and ev[-2]["target"] == [0, 0]
    assert ev[-1]["kind"] == "done" and ev[-1]["covered"] == run.report["accessible_cells"]


def test_events_are_json_and_known_kinds(fig6):
    _, run = fig6
    for e in run.events:
        d = e.to_dict()
        assert d["kind"] in EVENT_KINDS
        json.dumps(d, allow_nan=False)


def test_unreachable_cells_come_back_when_a_shorter_way_is_found(fig6):
    _, run = fig6
    again = [e for e in run.events if e.kind == "reachable_again"]
    assert again
    g = run.planner.grid
    assert all(g.state(e.cell) == COVERED for e in again)


def test_same_inputs_same_decisions():
    world = load_world("small-room")
    a = [e.to_dict() for e in run_ideal(world, "tc").events]
    b = [e.to_dict() for e in run_ideal(world, "tc").events]
    assert a == b


def test_an_open_room_is_swept_without_jumping_back():
    # Nearest-first: the robot sweeps on from where it is instead of jumping back to the far end
    # of a contour band (the band order took 142 steps here, 1.30 nD).
    world = load_world("empty-room")
    run = run_ideal(world, "tc")
    n = run.report["accessible_cells"]
    steps = run.report["path_length_m"] / world.cell_size
    assert run.report["coverage"] == 1.0 and run.report["returned_to_base"]
    assert steps <= 1.15 * n
    greedy = run_ideal(world, "greedy").report["path_length_m"]
    assert run.report["path_length_m"] <= greedy + 1e-9


def test_fig6_goes_home_once(fig6):
    # Cells deferred for want of a route (beside B1, their only covered neighbour across the
    # cable) are tried again as soon as a neighbour is covered, not after a trip home and out.
    _, run = fig6
    homes = [e for e in run.events if e.kind == "retreat" and e.reason == "home"]
    assert len(homes) == 1 and run.events[-2] is homes[0]
    assert run.report["coverage"] == 1.0


def _out_and_back(events):
    """(where, to) for each retreat to S followed at once by travel back to within two cells of
    where the retreat began: the trip home and out again for a cell next door."""
    moves = [e for e in events if e.kind in ("travel", "retreat")]
    here, out = (0, 0), []
    for e, nxt in zip(moves, [*moves[1:], None], strict=True):
        if e.kind == "retreat" and e.path[-1] == (0, 0) and nxt is not None and nxt.kind == "travel":
            if abs(nxt.target[0] - here[0]) + abs(nxt.target[1] - here[1]) <= 2:
                out.append((here, nxt.target))
        if e.path:
            here = tuple(e.path[-1])
    return out


@pytest.mark.parametrize("seed,kind", [(204, "polygons"), (208, "internal")])
def test_no_trip_home_and_out_for_a_cell_next_door(seed, kind):
    # The near cells of the current sub-list want the cable the other way round an obstacle (it
    # would arrive too long), while a stacked corridor's cell is reached directly: that one comes
    # first. The sub-list-only order went to S and out again for the cell next door, twice in each
    # of these worlds (polygons 204: (7, -17) -> S -> (7, -16), 47 steps; l/nD 2.04, now 1.68).
    run = run_ideal(random_world(seed, kind), "tc")
    rep = run.report
    assert rep["coverage"] == 1.0 and rep["returned_to_base"] and rep["cable_crossings"] == 0
    assert _out_and_back(run.events) == []


def test_no_long_travel_past_a_stacked_corridors_cell_next_door(monkeypatch):
    # The current sub-list's near cells want the cable the other way round an obstacle, and its
    # first cell reached directly is far; a stacked corridor's cell next door is reached directly:
    # that one comes first. Only-when-none-is-direct went 14 steps round the box from the split
    # cell (-5, 7) of random world 5118, and the corridor above it, entered later from the other
    # side, then cost a trip to S and out (l/nD 1.64, now 1.30).
    from tc_robot.core.planner.tc import TCPlanner

    passed = []
    travel = TCPlanner._travel

    def spy(self, c, path, chk):
        if len(path) > 1 and self.commit is None and not self._saddle_pending and len(self.stack) > 1:
            for d in NEIGHBOURS:
                q = (self.cell[0] + d[0], self.cell[1] + d[1])
                lab = self.label.get(q)
                stacked = lab in self.stack and lab != self.label.get(c)
                if q not in self.open or q in self.deferred or not stacked:
                    continue
                step = self._check((q,))
                if self._edge_ok(self.cell, q) and step.ok and self._good_class(q, step.final_length):
                    passed.append((self.cell, q, c, len(path)))
        return travel(self, c, path, chk)

    monkeypatch.setattr(TCPlanner, "_travel", spy)
    rep = run_ideal(random_world(5118), "tc").report
    assert rep["coverage"] == 1.0 and rep["returned_to_base"] and rep["cable_crossings"] == 0
    assert passed == []


def test_only_the_new_saddle_line_is_a_boundary_until_its_retreat(monkeypatch):
    # When the loop round B2 closes, B2's saddle line bars travel until the robot has retreated
    # across it; B1's line, retreated across long ago, does not (going round it cost 31 steps
    # between two cells beside it).
    from tc_robot.core.planner.tc import TCPlanner

    seen = []
    detect = TCPlanner._detect_holes

    def spy(self, cell, old_field):
        before = len(self.holes)
        detect(self, cell, old_field)
        if before == 1 and len(self.holes) == 2 and not seen:
            lines = [{tuple(c) for c in e.cells} for e in self.events if e.kind == "saddle_line"]
            steps = {e: self._edge_ok(*e) for e in self._saddle_edges}
            seen.append((lines, steps))

    monkeypatch.setattr(TCPlanner, "_detect_holes", spy)
    run_ideal(load_world("paper-fig6"), "tc")
    (b1_line, b2_line), steps = seen[0]
    across_b2 = [ok for (a, b), ok in steps.items() if a in b2_line or b in b2_line]
    across_b1 = [ok for (a, b), ok in steps.items() if (a in b1_line or b in b1_line)]
    assert across_b2 and not any(across_b2)
    assert across_b1 and all(across_b1)


def test_margin_keeps_the_cable_short():
    world = load_world("small-room")
    run = run_ideal(world, "tc", margin=0.5)
    assert run.report["max_payout_m"] <= world.cable_length - 0.5 + 1e-9
    assert run.report["cable_crossings"] == 0 and run.report["returned_to_base"]


def test_actions_are_4_adjacent_paths_ending_at_target():
    world = load_world("paper-experiment")
    p = make_planner("tc", world.base, world.cell_size, world.cable_length)
    p.start()

    sense = _sensing(world)

    p.on_arrival((0, 0), sense((0, 0)))
    here = (0, 0)
    for _ in range(2000):
        act = p.next_action()
        if act is None:
            break
        assert isinstance(act, Action) and act.kind in ("travel", "retreat")
        assert act.path and act.path[-1] == act.target
        for c in act.path[:-1]:
            assert abs(c[0] - here[0]) + abs(c[1] - here[1]) == 1
            here = c
            p.on_arrival(c, {})  # intermediate cells: no sensing
        assert abs(act.target[0] - here[0]) + abs(act.target[1] - here[1]) == 1
        here = act.target
        p.on_arrival(here, sense(here))
    assert here == (0, 0) and p.cable_length() < 1e-9
    assert p.events[-1].kind == "done"
    assert p.next_action() is None


def test_bump_marks_the_cell_and_replans():
    world = load_world("small-room")
    ghost = (2, 1)  # sensed free (a sensor miss), but the move into it bumps
    p, here, bumps = _drive(world, lambda p, here, c, act: c == ghost)
    assert bumps == 1
    assert p.grid.state(ghost) == OBSTACLE
    assert any(e.kind == "blocked" and e.blocked == ghost for e in p.events)
    assert here == (0, 0) and p.events[-1].kind == "done"
    covered = {c for c in p.grid.cells_with(COVERED)}
    assert len(covered) >= int(np.sum(world.free_cells())) * 0.9


def test_a_covered_cell_that_bumps_is_not_planned_through_again():
    # A sliver of furniture between two covered cells: the step between them bumps every time.
    # The cell stays covered (it was), but no later route takes that step (it was retried until
    # the daemon's stuck abort, seen in the cluttered world).
    world = load_world("small-room")
    wall = []

    def bumps_on(p, here, c, act):
        step = (min(here, c), max(here, c))
        if not wall and p.grid.state(c) == COVERED and act.kind == "travel":
            wall.append(step)  # the first step back into a covered cell is the one that bumps
        return bool(wall) and step == wall[0]

    p, here, bumps = _drive(world, bumps_on)
    assert wall and bumps == 1
    assert p.grid.state(max(wall[0])) == COVERED and p.grid.state(min(wall[0])) == COVERED
    assert here == (0, 0) and p.events[-1].kind == "done"
    assert len(set(p.grid.cells_with(COVERED))) == int(np.sum(world.free_cells()))


def test_make_planner_errors():
    with pytest.raises(ValueError):
        make_planner("nope", (0, 0), 0.34, 3.0)
    with pytest.raises(ValueError):
        make_planner("offline", (0, 0), 0.34, 3.0)


def _wound_round_a_block():
    """S, the cell left of S and a 3-cell block blocked, all else covered; the robot has gone
    under the cell left of S and along the top of the block to beyond its far end."""
    p = make_planner("tc", (0.5, 0.5), 1.0, 40.0)
    p.start()
    blocked = {(-1, 0), (-7, -1), (-6, -1), (-5, -1)}
    for i in range(-12, 2):
        for j in range(-3, 2):
            p.grid.set_state((i, j), OBSTACLE if (i, j) in blocked else COVERED)
    p._recompute_vbar()
    p._rebuild_cable()
    route = [(0, -1), (-1, -1), (-2, -1), (-2, 0), *((x, 0) for x in range(-3, -9, -1))]
    route += [(-8, -1), (-8, -2), (-9, -2), (-10, -2), (-11, -2)]
    p.plan = list(route)
    p._advance_to(route[-1])
    return p


def test_home_path_unwinds_the_cable_round_a_block():
    # The cable runs from S under the cell left of S and along the top of a 3-cell block; back from
    # the block's corner, going under the block is as few steps as going over it. The way home must
    # follow the cable (over): under, it winds the cable round the block, and the robot "home" at S
    # still has 16 m out, retreats again the same way, forever (seen on random_world(1031, "boxes")).
    p = _wound_round_a_block()
    assert len(p.cable_points()) == 4  # S, under the cell left of S, the block's corner, the robot
    home = p._home_path()
    assert home[-1] == (0, 0)
    chk = check_path(p.cable, p.cell, home, p._center, float("inf"))
    assert chk.ok and chk.final_length < 1e-9


def test_random_boxes_world_that_wound_its_cable_home_finishes():
    run = run_ideal(random_world(1031, "boxes"), "tc")
    rep = run.report
    assert rep["coverage"] == 1.0 and rep["returned_to_base"] and rep["cable_crossings"] == 0


def test_the_way_home_takes_a_no_way_step_when_there_is_no_other():
    # A corridor S - (1,0) - (2,0): the step (1,0) -> S once bumped. Routes avoid it, but going
    # home it is the only way, and the way the cable runs: try it again rather than give up.
    p = make_planner("tc", (0.5, 0.5), 1.0, 10.0)
    p.start()
    for i in range(-1, 4):
        for j in (-1, 0, 1):
            p.grid.set_state((i, j), COVERED if j == 0 and 0 <= i <= 2 else OBSTACLE)
    p._recompute_vbar()
    p._rebuild_cable()
    p.plan = [(1, 0), (2, 0)]
    p._advance_to((2, 0))
    p._no_way.add(((0, 0), (1, 0)))
    assert p._direct_path((0, 0)) is None
    assert p._home_path() == ((1, 0), (0, 0))


DOOR = """
name = "door"
cell_size = 0.34
cable_length = 4.08
grid = '''
.....
.....
##.##
S....
'''
"""


def test_a_bumped_door_that_is_the_only_way_home_is_tried_again(tmp_path):
    # A bump on the step back through the only door (a noisy pose estimate in the full stack) made
    # that step "no way"; the room beyond then had no way home and the planner declared the job done
    # with the robot still in it. The step is tried again instead.
    path = tmp_path / "door.toml"
    path.write_text(DOOR)
    world = load_world(path)
    door = (2, 1)

    def bumps_on(p, here, c, act):
        first = not any(e.kind == "blocked" for e in p.events)
        return first and c == door and here[1] > door[1] and p.grid.state(door) == COVERED

    p, here, bumps = _drive(world, bumps_on)
    assert bumps == 1
    assert here == (0, 0) and p.events[-1].kind == "done"
    assert len(set(p.grid.cells_with(COVERED))) == int(np.sum(world.free_cells()))


def test_the_way_home_is_never_one_over_the_cable():
    # As above, but a cell of the way back over the block is found blocked (furniture the noisy
    # full stack bumped): the cable's way is cut. The fewest-steps way under the block crosses
    # the cable near S (seen on cluttered seed 3: 84 crossings "going home"); no way home is
    # the answer then (the daemon stops and asks for a hand), never that path.
    p = _wound_round_a_block()
    for j in (0, 1):
        p.grid.set_state((-4, j), OBSTACLE)
    p._rebuild_cable()
    home = p._home_path()
    if home is not None:
        assert check_path(p.cable, p.cell, home, p._center, float("inf")).reason != "crossing"


def test_restart_at_base_covers_the_given_up_cells_with_a_model_straight_from_s():
    # The daemon gave up coverage over a model out of step with the real cable and drove the
    # robot's own trail home (which unwinds the real cable): at S with the cable in, the planner
    # starts again from S and covers what it had given up, then comes home again.
    world = load_world("paper-fig6")
    sense = _sensing(world)
    p = make_planner("tc", world.base, world.cell_size, world.cable_length)
    p.start()
    p.on_arrival((0, 0), sense((0, 0)))
    trail = [(0, 0)]
    for _ in range(80):
        for c in p.next_action().path:
            p.on_arrival(c, sense(c))
            trail.append(c)
    given_up = [c for c in p.open if p.grid.vbar(c) < world.cable_length][:6]
    assert len(given_up) == 6
    for c in given_up:  # (as the final phase does when it finds no path over the model)
        del p.open[c]
        p.dropped[c] = None
    p._done = True
    assert p.next_action() is None
    for c in reversed(trail[:-1]):  # the trail home, not the model's way
        p.on_arrival(c, {})
    events = p.restart_at_base()
    assert [e.kind for e in events] == ["restart"] and set(events[0].reopened) == set(given_up)
    assert p.cable_length() == 0.0 and not p.dropped
    assert all(c in p.open for c in given_up)
    here = (0, 0)
    for _ in range(3000):
        act = p.next_action()
        if act is None:
            break
        for c in act.path:
            assert check_path(p.cable, here, [c], p._center, world.cable_length + 1e-9).ok
            p.on_arrival(c, sense(c))
            here = c
    assert here == (0, 0) and p.cable_length() < 1e-9
    full = run_ideal(world, "tc").report
    assert p.grid.count(COVERED) == full["visited_cells"] and all(
        p.grid.state(c) == COVERED for c in given_up
    )


def test_a_cable_model_shorter_than_the_real_cable_takes_the_real_way_round_never_a_shorter():
    # The model's cable has gone under the block (as a replay over a newly blocked cell can make
    # it), the real one over it: 0.25 m shorter than the real one, moves planned over it could pay
    # out past L. Given the real cable's points, it takes their way round; a cable shorter than
    # the model is refused.
    real = _wound_round_a_block()
    p = _wound_round_a_block()
    points = real.cable_points()
    wrong = p._cable_over_known()
    for q in [(-4.5, -2.5), p.pos]:  # under the block
        wrong.move_to(q)
    p.cable = wrong
    assert p.cable_length() < real.cable_length() - 0.2
    assert p.adopt_cable(points)
    assert p.cable_length() == pytest.approx(real.cable_length())
    assert p.cable_points() == points
    assert not p.adopt_cable([points[0], points[-1]])  # straight: shorter, refused
    assert p.cable_points() == points


def _covered_disc(grid, target):
    """Whether the robot's disc over (fractional) cell coordinates (x, y) is over cells the
    planner had covered (or the action's target): an independent sampled test."""

    def ok(x, y):
        r = 0.5 - 1e-6
        for i in range(int(np.floor(x - r + 0.5)), int(np.floor(x + r + 0.5)) + 1):
            for j in range(int(np.floor(y - r + 0.5)), int(np.floor(y + r + 0.5)) + 1):
                gx, gy = max(abs(x - i) - 0.5, 0.0), max(abs(y - j) - 0.5, 0.0)
                if gx * gx + gy * gy < r * r and not (grid.state((i, j)) == COVERED or (i, j) == target):
                    return False
        return True

    return ok


@pytest.mark.parametrize(("seed", "kind"), [(31, "boxes"), (32, "polygons"), (33, "internal"), (37, "room")])
def test_cut_corners_are_driven_over_covered_floor_only(seed, kind):
    # A leg past cut corners must keep the robot's whole disc over cells the planner has covered
    # (sampled along the leg, apart from the planner's own block test), and there must be such
    # legs: across open floor a staircase is driven as straight lines.
    legs = []

    def check(p, here, c, act):
        if abs(c[0] - here[0]) + abs(c[1] - here[1]) != 1:
            legs.append((here, c))
            ok = _covered_disc(p.grid, act.target)
            n = int(np.ceil(20 * np.hypot(c[0] - here[0], c[1] - here[1])))
            for k in range(n + 1):
                x = here[0] + (c[0] - here[0]) * k / n
                y = here[1] + (c[1] - here[1]) * k / n
                assert ok(x, y), (here, c, act)
        return False  # never bumps

    p, here, _ = _drive(random_world(seed, kind), check)
    assert here == (0, 0) and p.events[-1].kind == "done"
    assert legs


def test_the_way_home_across_an_open_room_is_driven_straight_not_as_a_staircase(tmp_path):
    path = tmp_path / "open.toml"
    path.write_text(OPEN_ROOM)
    world = load_world(path)
    p = make_planner("tc", world.base, world.cell_size, world.cable_length)
    sense = _sensing(world)
    p.start()
    p.on_arrival((0, 0), sense((0, 0)))
    here = (0, 0)

    def rectangle_covered(c):
        return all(p.grid.state((i, j)) == COVERED for i in range(c[0] + 1) for j in range(c[1] + 1))

    # Drive until the robot is well off the axes through S, all the floor between it and S covered.
    while min(here) < 3 or not rectangle_covered(here):
        act = p.next_action()
        for c in act.driven():
            here = c
            p.on_arrival(c, sense(c) if c == act.target else {})
    home = p.retreat_action()  # the daemon's abort: home along the cable
    assert home.kind == "retreat" and home.target == (0, 0)
    pts = [here, *home.driven()]
    driven = sum(float(np.hypot(b[0] - a[0], b[1] - a[1])) for a, b in zip(pts, pts[1:], strict=False))
    # The room is open: the way home is a staircase of len(path) steps, driven as diagonals
    # (sqrt(2) a step pair) and straight runs: no longer than the 8-connected distance.
    dx, dy = sorted(abs(v) for v in here)
    assert driven <= dy + (np.sqrt(2) - 1) * dx + 1e-9
    assert driven < 0.8 * len(home.path)


OPEN_ROOM = """
name = "open"
cell_size = 0.34
cable_length = 5.0
grid = '''
........
........
........
........
........
S.......
'''
"""


@pytest.mark.parametrize(
    ("b", "blocked", "edge", "ok"),
    [
        ((1, 1), set(), None, True),
        ((1, 1), {(1, 0)}, None, False),  # the diagonal's block lacks a cell
        ((3, 1), set(), None, True),
        ((3, 1), {(0, 1)}, None, False),  # the first block the leg crosses
        ((3, 1), {(3, 0)}, None, False),  # the last one
        ((3, 1), {(1, -1), (-1, 0), (4, 1)}, None, True),  # cells the leg does not reach
        ((2, 2), {(2, 0), (0, 2)}, None, True),  # through the centre of (1, 1): two blocks only
        ((2, 2), {(0, 1)}, None, False),
        ((1, 1), set(), ((0, 1), (1, 1)), False),  # a step of its block is forbidden
        ((3, 0), {(2, 0)}, None, False),  # along a row: each step
        ((3, 0), {(1, 1)}, None, True),
    ],
)
def test_straight_leg_ok(b, blocked, edge, ok):
    from tc_robot.core.planner.paths import straight_leg_ok

    def edge_ok(p, q):
        return edge is None or {p, q} != set(edge)

    assert straight_leg_ok((0, 0), b, lambda c: c not in blocked, edge_ok) is ok


def test_a_leg_stopped_where_four_covered_cells_meet_is_not_driven_again():
    # A chair leg where four covered cells meet: the cells are free at their centres, and axis
    # steps pass it, but a leg through the corner is stopped. No later leg crosses those blocks.
    from tc_robot.core.planner.paths import leg_blocks

    world = load_world("small-room")
    stopped: set = set()
    later = []

    def bumps_on(p, here, c, act):
        if abs(c[0] - here[0]) + abs(c[1] - here[1]) == 1:
            return False
        blocks = set(leg_blocks(here, c))
        if not stopped:
            stopped.update(blocks)
            return True
        if blocks & stopped:
            later.append((here, c))
        return False

    p, here, bumps = _drive(world, bumps_on)
    assert stopped and bumps == 1 and not later
    assert here == (0, 0) and p.events[-1].kind == "done"
    assert len(set(p.grid.cells_with(COVERED))) == int(np.sum(world.free_cells()))


@pytest.mark.parametrize("step_only", [True, False])
def test_a_step_barred_leaves_the_cell_beyond_to_be_covered_from_another_side(step_only):
    # Every step from (2, 1) into (2, 2) bumps (something in the far part of (2, 1)). Reported
    # as the step only, the step is never tried again and (2, 2) is covered from elsewhere; as
    # the cell, (2, 2) is an obstacle and is never covered.
    world = load_world("small-room")
    step = ((2, 1), (2, 2))

    def bumps_on(p, here, c, act):
        return (here, c) == step

    p, here, bumps = _drive(world, bumps_on, step_only)
    assert bumps == 1 and here == (0, 0) and p.next_action() is None
    blocked = [e for e in p.events if e.kind == "blocked"]
    assert [(e.cell, e.blocked, e.step_only) for e in blocked] == [(*step, step_only)]
    assert (p.grid.state((2, 2)) == COVERED) == step_only
    assert (p.grid.state((2, 2)) == OBSTACLE) != step_only
