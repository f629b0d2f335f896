"""The guarantee, over seeded random worlds of every kind and several cable lengths (ideal mode):
TC visits every accessible cell, never crosses its cable, never pays out past L, comes home, and
l <= 2 (L/D) * 2 (n - 1) D (Theorem 1 with the safe upper bracket on l_opt)."""

import dataclasses
import warnings

import pytest

from tc_robot.emulator.ideal import run_ideal
from tc_robot.world.random_worlds import KINDS, random_world

warnings.filterwarnings("ignore", category=RuntimeWarning)

CASES = [(seed, kind, None) for seed in range(100, 104) for kind in KINDS]
# The same worlds again with the cable set to a short, a middling and a long multiple of D.
CASES += [
    (200 + i, kind, mult)
    for i, (kind, mult) in enumerate(
        [("boxes", 4), ("internal", 9), ("polygons", 14), ("corridors", 20), ("room", 30), ("internal", 16)]
    )
]


def check(run, world):
    rep = run.report
    n = rep["accessible_cells"]
    d, length = world.cell_size, world.cable_length
    assert rep["coverage"] == 1.0, rep
    assert rep["cable_crossings"] == 0, rep
    assert rep["over_tension_events"] == 0 and rep["max_payout_m"] <= length + 1e-9, rep
    assert rep["returned_to_base"], rep
    assert run.bad_moves == 0
    assert run.model_shorter_m <= 1e-9  # the true cable is never longer than the planner's model
    assert rep["path_length_m"] <= 2 * (length / d) * 2 * max(n - 1, 1) * d + 1e-9


@pytest.mark.parametrize("seed, kind, mult", CASES)
def test_tc_guarantee(seed, kind, mult):
    world = random_world(seed, kind)
    if mult is not None:
        world = dataclasses.replace(world, cable_length=mult * world.cell_size)
    check(run_ideal(world, "tc"), world)


@pytest.mark.parametrize("seed, kind", [(300 + i, k) for i, k in enumerate(KINDS)])
def test_greedy_same_rules(seed, kind):
    world = random_world(seed, kind)
    check(run_ideal(world, "greedy"), world)


@pytest.mark.parametrize("seed, kind", [(400, "internal"), (401, "boxes"), (402, "polygons")])
def test_provisional_vbar_on_large_maps_keeps_the_guarantee(seed, kind, monkeypatch):
    # Force the large-map path (grid-step V̄ between exact recomputes) on small worlds.
    from tc_robot.core.planner.tc import TCPlanner

    monkeypatch.setattr(TCPlanner, "exact_window_cells", 0)
    monkeypatch.setattr(TCPlanner, "exact_every", 7)
    world = random_world(seed, kind)
    check(run_ideal(world, "tc"), world)
