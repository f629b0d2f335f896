"""The reel's word on how much longer the planner's cable model is than the real cable.

A U of free cells round a column of obstacle cells; the real obstacle is a box inside them. The
model's cable wraps the cells' corners, the real one the box's: to cell (2, 0) the model says
4.16 m, the real cable 3.66 m, and L is 4 m; cells (2, -1) and (2, -2) are beyond L by the real
cable too (4.61 m, 5.6 m). The test plays the daemon: at every decision it tells the planner what
a reel would show (the real cable's length to its last corner, where that corner is), computed
from the real cable.
"""

import math
import random

from tc_robot.core.cable import Cable
from tc_robot.core.grid import FREE, NEIGHBOURS, OBSTACLE
from tc_robot.core.planner import make_planner
from tc_robot.core.planner.base import CableExcess

D = 1.0
BASE = (0.5, 0.5)
FREE_CELLS = {(0, 0), (0, 1), (0, 2), (1, 2), (2, 2), (2, 1), (2, 0), (2, -1), (2, -2)}
IN_REACH = (2, 0)
BEYOND = {(2, -1), (2, -2)}
REAL_BOX = [(1.1, -2.0), (1.9, -2.0), (1.9, 1.8), (1.1, 1.8)]
MODEL_BOX = [(1.0, -2.0), (2.0, -2.0), (2.0, 2.0), (1.0, 2.0)]  # the obstacle cells (1, -2..1)
BOUNDARY = [(0.0, 0.0), (1.0, 0.0), (1.0, -2.0), (3.0, -2.0), (3.0, 3.0), (0.0, 3.0)]
L = 4.0


def centre(c):
    return (BASE[0] + c[0] * D, BASE[1] + c[1] * D)


def sense(c):
    near = [(c[0] + dx, c[1] + dy) for dx, dy in NEIGHBOURS]
    return {q: FREE if q in FREE_CELLS else OBSTACLE for q in near}


def polyline(pts):
    return sum(math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False))


def reel_fix(model: Cable, real: Cable, anchors=None) -> CableExcess | None:
    """What the daemon would tell the planner: the real cable wraps as many corners as it does,
    the model's first that many are the ones behind them."""
    m, truth = model.anchors, real.anchors
    j = len(truth) - 1
    if j == 0 or len(m) <= j:
        return None
    prefix = polyline(m[: j + 1]) - polyline(truth)
    kept = tuple(m[1 : j + 1]) if anchors is None else anchors
    return CableExcess(kept, truth[-1], prefix, real.robot, 0.003, 0.01)


def run(tell: bool, anchors=None):
    """The planner on the U with perfect motion and sensing; returns (planner, cells entered,
    longest real cable at any cell centre)."""
    p = make_planner("tc", BASE, D, L)
    real = Cable(BASE, [REAL_BOX], boundary=BOUNDARY)
    p.start()
    p.on_arrival((0, 0), sense((0, 0)))
    entered, longest = {(0, 0)}, 0.0
    for _ in range(200):
        if tell:
            p.set_cable_excess(reel_fix(p.cable, real, anchors))
        act = p.next_action()
        if act is None:
            break
        for c in act.driven():
            real.move_to(centre(c))
            longest = max(longest, real.length())
            p.on_arrival(c, sense(c))
            entered.add(c)
    return p, entered, longest


def test_the_model_alone_leaves_a_cell_in_reach_out_of_it():
    p, entered, _ = run(tell=False)
    assert p.grid.vbar(IN_REACH) > L
    assert entered == FREE_CELLS - BEYOND - {IN_REACH}
    assert IN_REACH in {e.cell for e in p.events if e.kind == "unreachable"}


def test_the_reel_brings_it_into_reach_and_no_farther():
    p, entered, longest = run(tell=True)
    assert entered == FREE_CELLS - BEYOND
    assert longest <= L
    assert p.events[-1].kind == "done" and p.cable_length() == 0.0
    travel = next(e for e in p.events if e.kind == "travel" and e.target == IN_REACH)
    assert travel.cable_m > L  # by the model: only the reel's excess let the move pass
    assert travel.cable_m - travel.excess_m <= L  # and the event says by how much


def test_an_excess_for_other_anchors_changes_nothing():
    # The fix is for a cable that wraps some other corner first: no cable of this model keeps it.
    bare = [e.to_dict() for e in run(tell=False)[0].events]
    other = [e.to_dict() for e in run(tell=True, anchors=((9.0, 9.0), (9.0, 8.0)))[0].events]
    assert other == bare


def test_the_excess_claimed_is_never_more_than_the_model_really_has():
    # Model and real cable taken from S round the column's top to a place beside it where the
    # reel is read, then on to random places down the column's far side, small steps at a time
    # (the robot drags both): the excess the fix claims for the model there never exceeds the
    # model's length less the real cable's.
    rng = random.Random(7)
    claims = 0
    for _ in range(200):
        model = Cable(BASE, [MODEL_BOX], boundary=BOUNDARY)
        real = Cable(BASE, [REAL_BOX], boundary=BOUNDARY)
        way = [(0.5, 2.5), (2.5, 2.5), (rng.uniform(2.1, 2.9), rng.uniform(0.0, 2.9))]
        for p in way:
            model.move_to(p)
            real.move_to(p)
        fix = reel_fix(model, real)
        if fix is None:
            continue
        goal = (rng.uniform(2.1, 2.9), rng.uniform(-1.9, 2.9))
        here = way[-1]
        for k in range(1, 21):
            p = (here[0] + (goal[0] - here[0]) * k / 20, here[1] + (goal[1] - here[1]) * k / 20)
            model.move_to(p)
            real.move_to(p)
        claim = fix.of(model.points(), D)
        if claim > 0:
            claims += 1
        assert claim <= model.length() - real.length() + 1e-9
    assert claims > 50
