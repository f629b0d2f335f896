"""Planner behaviour field runs asked for. Reach-in cells: a cell whose centre the cable reaches,
but only past the margin under L, is entered as far as the margin allows instead of being left
uncovered. Steps found no way stay out of every route."""

import math

import numpy as np
import pytest

from tc_robot.core.grid import COVERED
from tc_robot.core.planner.tc import REACH_IN_DEPTH
from tc_robot.core.potential import geodesic_field
from tc_robot.emulator.ideal import run_ideal
from tc_robot.world import load_world
from tc_robot.world.random_worlds import random_world


def _true_v(world) -> np.ndarray:
    return np.asarray(geodesic_field(world.free_cells(), world.base_cell, world.cell_size, world.origin).dist)


@pytest.mark.parametrize(("name", "margin"), [("comb", 0.02), ("office", 0.02), ("paper-fig6", 0.05)])
def test_cells_only_the_margin_keeps_out_are_entered_and_the_cable_stays_under_it(name, margin):
    w = load_world(name)
    v = _true_v(w)
    acc = np.argwhere(np.isfinite(v) & (v <= w.cable_length) & (v > w.cable_length - margin))
    assert len(acc), "the world must have cells in the margin band for this test to mean anything"
    run = run_ideal(w, "tc", margin=margin)
    rep = run.report
    # Every accessible cell is entered, the margin cells included ...
    assert rep["coverage"] == 1.0
    assert all(
        run.planner.grid.state((int(c) - w.base_cell[0], int(r) - w.base_cell[1])) == COVERED for c, r in acc
    )
    # ... while the true cable never goes past L minus the margin, and the run ends at home.
    assert rep["max_payout_m"] <= w.cable_length - margin + 1e-6
    assert rep["cable_crossings"] == 0 and rep["returned_to_base"]
    stops = [e for e in run.events if e.kind == "reach_in"]
    assert stops
    for e in stops:
        cx, cy = run.planner.grid.cell_center(e.cell)
        off = max(abs(e.stop[0] - cx), abs(e.stop[1] - cy))
        assert off <= (0.5 - REACH_IN_DEPTH) * w.cell_size + 1e-9  # well inside the cell


@pytest.mark.parametrize("seed", [3, 11, 27])
def test_with_a_margin_every_cell_within_reach_depth_is_entered(seed):
    """Over random worlds with a margin of a quarter cell: every accessible cell with its centre
    within L - margin + (1/2 - REACH_IN_DEPTH) D is entered; nothing pulls the cable past the
    margin; no crossing; home."""
    w = random_world(seed)
    margin = 0.25 * w.cell_size
    v = _true_v(w)
    run = run_ideal(w, "tc", margin=margin)
    rep = run.report
    reach = min(w.cable_length, w.cable_length - margin + (0.5 - REACH_IN_DEPTH) * w.cell_size)
    free = w.free_cells()
    entered = sum(
        1
        for c, r in np.argwhere(free & np.isfinite(v) & (v <= reach - 1e-9))
        if run.planner.grid.state((int(c) - w.base_cell[0], int(r) - w.base_cell[1])) == COVERED
    )
    want = int((free & np.isfinite(v) & (v <= reach - 1e-9)).sum())
    assert entered == want
    assert rep["max_payout_m"] <= w.cable_length - margin + 1e-6
    assert rep["cable_crossings"] == 0 and rep["returned_to_base"]
    assert not math.isnan(rep["ratio"])


def test_the_descent_route_never_retries_a_step_the_robot_was_stopped_on():
    """A covered step found no way (a bump between two covered cells) must not come back in
    a route down V̄: lab-map seed 1 bumped on the same step eight times and gave up coverage."""
    from tc_robot.core.planner.tc import TCPlanner

    p = TCPlanner((0.17, 0.17), 0.34, 20.0)
    p.start()
    for c in [(1, 0), (2, 0), (3, 0), (0, 1), (1, 1), (2, 1), (3, 1)]:
        p.grid.set_state(c, COVERED)
    p._recompute_vbar()
    assert p._descent_chain((3, 0)) == [(3, 0), (2, 0), (1, 0), (0, 0)]
    p.on_blocked((2, 0), (1, 0))  # covered: the step is marked no way
    chain = p._descent_chain((3, 0))
    steps = set() if chain is None else {frozenset(s) for s in zip(chain, chain[1:], strict=False)}
    assert frozenset({(1, 0), (2, 0)}) not in steps
