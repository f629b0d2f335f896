import numpy as np
import pytest

from tc_robot.core.grid import COVERED, FREE, NEIGHBOURS, OBSTACLE, UNKNOWN, KnownGrid, neighbours

D = 0.34
BASE = (1.87, -0.51)


def test_states_grow_in_every_direction():
    g = KnownGrid(BASE, D, half_extent=2)
    assert g.state((0, 0)) == UNKNOWN and g.state((-500, 900)) == UNKNOWN
    g.set_state((0, 0), COVERED)
    g.set_state((-40, 3), OBSTACLE)
    g.set_state((25, -60), FREE)
    assert (g.state((0, 0)), g.state((-40, 3)), g.state((25, -60))) == (COVERED, OBSTACLE, FREE)
    assert g.state((1, 0)) == UNKNOWN
    assert g.is_passable((0, 0)) and g.is_passable((25, -60)) and not g.is_passable((-40, 3))
    assert g.count(FREE) == 1 and g.count(COVERED) == 1


def test_bad_state_raises():
    with pytest.raises(ValueError):
        KnownGrid(BASE, D).set_state((0, 0), 7)


def test_cells_are_relative_to_the_base():
    g = KnownGrid(BASE, D)
    assert g.cell_center((0, 0)) == BASE
    x, y = g.cell_center((-3, 2))
    assert x == pytest.approx(BASE[0] - 3 * D) and y == pytest.approx(BASE[1] + 2 * D)
    assert g.cell_of(x, y) == (-3, 2)
    assert g.cell_of(BASE[0] + 0.49 * D, BASE[1] - 0.49 * D) == (0, 0)
    assert g.cell_of(BASE[0] + 0.51 * D, BASE[1]) == (1, 0)


def test_to_array_covers_known_cells_with_origin():
    g = KnownGrid(BASE, D)
    g.set_state((0, 0), COVERED)
    g.set_state((-2, 1), OBSTACLE)
    g.set_state((3, -1), FREE)
    arr, origin = g.to_array()
    assert arr.dtype == np.uint8 and arr.shape == (6, 3)
    assert arr[2, 1] == COVERED and arr[0, 2] == OBSTACLE and arr[5, 0] == FREE
    assert origin == pytest.approx((BASE[0] - 2.5 * D, BASE[1] - 1.5 * D))


def test_vbar_window_and_saddle():
    g = KnownGrid(BASE, D)
    assert g.vbar((0, 0)) == float("inf")
    g.set_vbar_window((-1, -1), np.arange(9.0).reshape(3, 3))
    assert g.vbar((-1, -1)) == 0.0 and g.vbar((1, 0)) == 7.0 and g.vbar((2, 0)) == float("inf")
    g.set_saddle((4, 4))
    assert g.saddle((4, 4)) and not g.saddle((0, 0))


def test_neighbours_order_is_e_n_w_s():
    assert NEIGHBOURS == ((1, 0), (0, 1), (-1, 0), (0, -1))
    assert neighbours((2, 3)) == [(3, 3), (2, 4), (1, 3), (2, 2)]


def test_cells_with_is_sorted():
    g = KnownGrid(BASE, D)
    for c in [(3, 1), (-2, 0), (0, -5)]:
        g.set_state(c, FREE)
    assert g.cells_with(FREE) == [(-2, 0), (0, -5), (3, 1)]
