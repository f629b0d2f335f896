"""The reel's word on how much longer the planner's cable model is than the real cable.

A U of free cells round two obstacle cells; the real obstacle is a box inside them. The model's
cable wraps the cells' corners, the real one the box's: to the far end of the U the model says
4.16 m, the real cable is 3.66 m, and L is 4 m. The test plays the daemon: at every decision it
tells the planner what a reel would show (the real cable's length to its last corner, where that
corner is), computed from the real cable.
"""

import math

from tc_robot.core.cable import Cable
from tc_robot.core.grid import FREE, NEIGHBOURS, OBSTACLE
from tc_robot.core.planner import make_planner
from tc_robot.core.planner.base import CableExcess

D = 1.0
BASE = (0.5, 0.5)
FREE_CELLS = {(0, 0), (0, 1), (0, 2), (1, 2), (2, 2), (2, 1), (2, 0)}  # round cells (1, 0), (1, 1)
FAR_END = (2, 0)
REAL_BOX = [(1.1, 0.0), (1.9, 0.0), (1.9, 1.8), (1.1, 1.8)]
BOUNDARY = [(0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]
L = 4.0


def centre(c):
    return (BASE[0] + c[0] * D, BASE[1] + c[1] * D)


def sense(c):
    near = [(c[0] + dx, c[1] + dy) for dx, dy in NEIGHBOURS]
    return {q: FREE if q in FREE_CELLS else OBSTACLE for q in near}


def polyline(pts):
    return sum(math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False))


def reel_fix(planner, real: Cable, anchors=None) -> CableExcess | None:
    """What the daemon would tell the planner: the real cable wraps as many corners as it does,
    the model's first that many are the ones behind them."""
    model, truth = planner.cable.anchors, real.anchors
    j = len(truth) - 1
    if j == 0 or len(model) <= j:
        return None
    prefix = polyline(model[: j + 1]) - polyline(truth)
    kept = tuple(model[1 : j + 1]) if anchors is None else anchors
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
            p.set_cable_excess(reel_fix(p, real, anchors))
        act = p.next_action()
        if act is None:
            break
        for c in act.driven():
            real.move_to(centre(c))
            longest = max(longest, real.length())
            p.on_arrival(c, sense(c))
            entered.add(c)
    return p, entered, longest


def test_the_model_alone_leaves_the_far_end_out_of_reach():
    p, entered, _ = run(tell=False)
    assert p.grid.vbar(FAR_END) > L
    assert FAR_END not in entered
    assert FAR_END in {e.cell for e in p.events if e.kind == "unreachable"}


def test_the_reel_brings_the_far_end_into_reach_and_the_real_cable_stays_under_l():
    p, entered, longest = run(tell=True)
    assert entered == FREE_CELLS
    assert longest <= L
    assert p.events[-1].kind == "done" and p.cable_length() == 0.0
    travel = next(e for e in p.events if e.kind == "travel" and e.target == FAR_END)
    assert travel.cable_m > L  # by the model: only the reel's excess let the move pass
    assert travel.cable_m - travel.excess_m <= L  # and the event says by how much


def test_an_excess_for_other_anchors_changes_nothing():
    # The fix is for a cable that wraps some other corner first: no cable of this model keeps it.
    p, entered, _ = run(tell=True, anchors=((9.0, 9.0), (9.0, 8.0)))
    assert FAR_END not in entered
