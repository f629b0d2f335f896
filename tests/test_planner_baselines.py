import math
import warnings

import numpy as np
import pytest

from tc_robot.emulator.ideal import run_ideal
from tc_robot.emulator.referee import Referee
from tc_robot.world import load_world

warnings.filterwarnings("ignore", category=RuntimeWarning)

RING = """
name = "ring"
cell_size = 0.34
cable_length = 3.4
grid = '''
........
........
..###...
..###...
........
...S....
'''
"""


def test_offline_visits_every_cell_once_before_the_final_retreat(tmp_path):
    path = tmp_path / "ring.toml"
    path.write_text(RING)
    world = load_world(path)
    run = run_ideal(world, "offline")
    rep = run.report
    assert rep["coverage"] == 1.0 and rep["cable_crossings"] == 0 and rep["returned_to_base"]
    moves = [e for e in run.events if e.kind in ("travel", "retreat")]
    final = moves[-1]
    assert final.kind == "retreat" and final.reason == "home"
    before = moves[:-1]
    assert all(m.kind == "travel" and len(m.path) == 1 for m in before)  # one new cell per step
    cells = [(0, 0)] + [m.target for m in before]
    assert len(cells) == len(set(cells)) == rep["accessible_cells"]
    # The way home is driven past its staircase corners diagonally: never longer than its steps.
    cut = set(final.cut)
    home = [cells[-1]] + [c for i, c in enumerate(final.path) if i not in cut]
    home_m = sum(math.dist(a, b) for a, b in zip(home, home[1:], strict=False)) * world.cell_size
    assert home_m <= len(final.path) * world.cell_size + 1e-9
    assert rep["path_length_m"] == pytest.approx((len(cells) - 1) * world.cell_size + home_m)


def test_bundled_fig4_admits_no_single_visit_sweep():
    # Documented limit: with L = 15D the accessible cells of the bundled paper-fig4 have one cell
    # more of the other colour than S's (the grid graph is bipartite), so no path from S visits each
    # exactly once; the offline planner then falls back to contours and corridors.
    world = load_world("paper-fig4")
    acc = Referee(world).accessible
    ii, jj = np.nonzero(acc)
    bc = world.base_cell
    same = int(sum((i + j) % 2 == (bc[0] + bc[1]) % 2 for i, j in zip(ii, jj, strict=True)))
    assert same < acc.sum() - same
    rep = run_ideal(world, "offline").report
    assert rep["coverage"] == 1.0 and rep["cable_crossings"] == 0 and rep["returned_to_base"]
    assert rep["ratio"] < 1.5


def test_offline_knows_the_saddle_lines_from_the_start():
    world = load_world("paper-fig4")
    run = run_ideal(world, "offline")
    kinds = [e.kind for e in run.events]
    first_move = kinds.index("travel")
    assert kinds[:first_move].count("internal_obstacle") == 2
    assert kinds[:first_move].count("saddle_line") == 2


@pytest.mark.parametrize("planner", ["greedy", "offline"])
@pytest.mark.parametrize("name", ["small-room", "paper-fig6", "cluttered"])
def test_baselines_cover_everything_without_crossing(planner, name):
    world = load_world(name)
    rep = run_ideal(world, planner).report
    assert rep["coverage"] == 1.0
    assert rep["cable_crossings"] == 0 and rep["over_tension_events"] == 0
    assert rep["returned_to_base"]


def test_greedy_goes_to_the_nearest_cell():
    world = load_world("empty-room")
    run = run_ideal(world, "greedy")
    travels = [e for e in run.events if e.kind == "travel"]
    # In an empty room the nearest uncovered cell is almost always next door.
    assert sum(1 for t in travels if len(t.path) == 1) >= 0.9 * len(travels)
