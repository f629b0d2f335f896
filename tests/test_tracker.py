import math

import pytest

from tc_robot.core.tracker import CellFact, CellTracker

D = 0.34
BASE = (1.17, 0.85)
TIGHT = [[1e-6, 0, 0], [0, 1e-6, 0], [0, 0, 1e-6]]
LOOSE = [[0.04, 0, 0], [0, 0.04, 0], [0, 0, 1e-6]]  # sigma 0.2 m


def tracker():
    return CellTracker(BASE, D, max_sigma=0.05)


def at(cell, dx=0.0, dy=0.0):
    return (BASE[0] + cell[0] * D + dx, BASE[1] + cell[1] * D + dy)


def test_certain_pose_enters_and_covers_once():
    t = tracker()
    facts = t.on_pose(*at((2, -1)), 0.0, TIGHT)
    assert [f.kind for f in facts] == ["entered", "covered"]
    assert facts[0].cell == (2, -1)
    assert t.on_pose(*at((2, -1), 0.03), 0.0, TIGHT) == []  # same cell: nothing new
    t.on_pose(*at((3, -1)), 0.0, TIGHT)
    back = t.on_pose(*at((2, -1)), 0.0, TIGHT)
    assert [f.kind for f in back] == ["entered"]  # already covered


def test_uncertain_pose_is_refused():
    t = tracker()
    facts = t.on_pose(*at((1, 1)), 0.0, LOOSE)
    assert [f.kind for f in facts] == ["uncertain"]
    assert t.on_pose(*at((1, 1)), 0.0, LOOSE) == []  # reported once per stretch
    assert t.cell is None and not t.covered


def test_pose_near_cell_edge_is_not_attributed():
    t = tracker()
    cov = [[0.02**2, 0, 0], [0, 0.02**2, 0], [0, 0, 1e-6]]
    # 0.16 m from the centre: the 2-sigma box reaches the next cell.
    assert t.on_pose(*at((0, 0), 0.16), 0.0, cov) == []
    assert [f.kind for f in t.on_pose(*at((0, 0), 0.05), 0.0, cov)] == ["entered", "covered"]


@pytest.mark.parametrize(
    "theta, side, expected",
    [
        (0.0, "front", (1, 0)),
        (math.pi / 2, "front", (0, 1)),
        (math.pi, "front", (-1, 0)),
        (-math.pi / 2, "front", (0, -1)),
        (0.0, "left", (0, 1)),
        (0.0, "right", (0, -1)),
        (math.pi / 4, "front_right", (1, 0)),
        (math.radians(100), "front", (0, 1)),
    ],
)
def test_bump_blocks_the_neighbour_in_that_direction(theta, side, expected):
    t = tracker()
    facts = t.on_obstacle(*at((0, 0)), theta, TIGHT, side, "bump")
    assert facts == [CellFact("obstacle", expected, {"from": [0, 0], "event": "bump", "side": side})]


def test_cliff_is_a_hazard():
    t = tracker()
    (fact,) = t.on_obstacle(*at((4, 2)), math.pi, TIGHT, "front", "cliff")
    assert fact.kind == "hazard" and fact.cell == (3, 2)


def test_diagonal_or_uncertain_bump_is_refused():
    t = tracker()
    assert t.on_obstacle(*at((0, 0)), 0.0, TIGHT, "front_left", "bump")[0].kind == "uncertain"
    assert t.on_obstacle(*at((0, 0)), 0.0, LOOSE, "front", "bump")[0].kind == "uncertain"
    wobbly = [[1e-6, 0, 0], [0, 1e-6, 0], [0, 0, math.radians(30) ** 2]]
    assert t.on_obstacle(*at((0, 0)), 0.0, wobbly, "front", "bump")[0].kind == "uncertain"


def test_bad_side_raises():
    with pytest.raises(ValueError):
        tracker().on_obstacle(0, 0, 0, TIGHT, "top", "bump")
