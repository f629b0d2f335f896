"""The retreat across a new saddle line (paper step 3.4) and the travel that follows it."""

import warnings

import pytest

from tc_robot.emulator.ideal import run_ideal
from tc_robot.world import load_world

warnings.filterwarnings("ignore", category=RuntimeWarning)


@pytest.fixture(scope="module")
def fig6_events():
    return run_ideal(load_world("paper-fig6"), "tc").events


def test_the_retreat_across_a_new_saddle_line_stops_once_across(fig6_events):
    # The loop round B1 closes at (3, 4) with the cable over B1's top; B1's saddle line runs up
    # from the middle of B1's top. Six steps back along the cable take the robot across it, and
    # the open cell (-2, 11) is six more from there. The retreat used to go on round B1 to (-4, 3)
    # (12 steps) for the travel to (3, 0) (10 more).
    ev = fig6_events
    i = next(k for k, e in enumerate(ev) if e.kind == "saddle_line")
    line = set(ev[i].cells)
    moves = [e for e in ev[i + 1 :] if e.kind in ("travel", "retreat")]
    retreat, travel = moves[0], moves[1]
    assert retreat.kind == "retreat" and retreat.reason == "saddle_line"
    assert retreat.path[-2] in line and retreat.path[-1] in line  # its last step is the crossing
    assert travel.kind == "travel"
    assert len(retreat.path) + len(travel.path) <= 12


def test_no_retreat_for_a_new_saddle_line_the_cable_does_not_cross(fig6_events):
    # The loop round B2 closes at (0, 11) with the cable up B2's left side: the robot is on its
    # side of B2's line already, and goes on without a retreat (it used to retreat 13 steps round
    # B1 later, the retreat that B2's line was still waiting for).
    ev = fig6_events
    lines = [k for k, e in enumerate(ev) if e.kind == "saddle_line"]
    assert len(lines) == 2
    after = [e for e in ev[lines[1] + 1 :] if e.kind == "retreat"]
    assert [(e.reason, e.target) for e in after] == [("home", (0, 0))]
