import math

import numpy as np
import pytest

from tc_robot.core.geometry import (
    cells_to_rects,
    cells_to_squares,
    distance_point_segment,
    distance_to_polygons,
    ensure_ccw,
    orientation,
    point_in_polygon,
    polygon_area,
    polygon_edges,
    ray_cast,
    segment_intersects_polygon_interior,
    segments_cross_properly,
    segments_intersect,
)

SQ = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))


def test_orientation_and_area():
    assert orientation((0, 0), (1, 0), (0, 1)) == 1
    assert orientation((0, 0), (1, 0), (0, -1)) == -1
    assert orientation((0, 0), (1, 0), (2, 1e-12)) == 0
    assert polygon_area(SQ) == pytest.approx(1.0)
    cw = tuple(reversed(SQ))
    assert polygon_area(ensure_ccw(cw)) == pytest.approx(1.0)
    assert len(ensure_ccw([*SQ, SQ[0]])) == 4


def test_segment_intersection_proper_vs_touching():
    assert segments_cross_properly((0, 0), (2, 2), (0, 2), (2, 0))
    # Touching at an end point intersects but does not cross properly.
    assert segments_intersect((0, 0), (1, 1), (1, 1), (2, 0))
    assert not segments_cross_properly((0, 0), (1, 1), (1, 1), (2, 0))
    # Collinear overlap.
    assert segments_intersect((0, 0), (2, 0), (1, 0), (3, 0))
    assert not segments_intersect((0, 0), (1, 0), (1.5, 0), (3, 0))
    assert not segments_intersect((0, 0), (1, 1), (0, 1), (0.4, 0.6))


def test_point_in_polygon_boundary_flag():
    assert point_in_polygon((0.5, 0.5), SQ)
    assert point_in_polygon((1.0, 0.5), SQ)
    assert not point_in_polygon((1.0, 0.5), SQ, boundary=False)
    assert not point_in_polygon((1.5, 0.5), SQ)


def test_segment_polygon_interior_grazing_is_free():
    assert segment_intersects_polygon_interior((-1, 0.5), (2, 0.5), SQ)
    # Along an edge, through a corner, and touching a corner are not blocked.
    assert not segment_intersects_polygon_interior((-1, 0), (2, 0), SQ)
    assert not segment_intersects_polygon_interior((-1, -1), (0, 0), SQ)
    assert not segment_intersects_polygon_interior((-1, 1), (1, -1), SQ)
    assert segment_intersects_polygon_interior((-1, 1.5), (1.5, -1), SQ)  # cuts the corner
    # Ending inside counts.
    assert segment_intersects_polygon_interior((-1, 0.5), (0.5, 0.5), SQ)
    # A segment between two reflex corners of an L crossing the notch is blocked.
    ell = ((0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2))
    assert not segment_intersects_polygon_interior((2, 1), (1, 2), ell)
    assert segment_intersects_polygon_interior((2, 0.5), (0.5, 2), ell)


def test_distances_and_ray_cast():
    assert distance_point_segment((0, 1), (-1, 0), (1, 0)) == pytest.approx(1.0)
    assert distance_point_segment((3, 0), (-1, 0), (1, 0)) == pytest.approx(2.0)
    polys = [SQ, ((3, 0), (4, 0), (4, 1), (3, 1))]
    assert distance_to_polygons((2, 0.5), polys) == pytest.approx(1.0)
    edges = polygon_edges(polys)
    assert distance_to_polygons((2, 0.5), edges) == pytest.approx(1.0)
    assert ray_cast((2, 0.5), 0.0, polys, 10.0) == pytest.approx(1.0)
    assert ray_cast((2, 0.5), math.pi, edges, 10.0) == pytest.approx(1.0)
    assert ray_cast((2, 0.5), math.pi / 2, polys, 10.0) == 10.0
    assert distance_to_polygons((0, 0), []) == math.inf


def test_cells_to_squares_cover_exactly():
    rng = np.random.default_rng(3)
    b = rng.random((9, 7)) < 0.4
    rects = cells_to_rects(b)
    cover = np.zeros_like(b, dtype=int)
    for c0, r0, c1, r1 in rects:
        cover[c0:c1, r0:r1] += 1
    assert np.array_equal(cover, b.astype(int))  # disjoint and exact
    squares = cells_to_squares(b, (1.0, 2.0), 0.5)
    assert sum(polygon_area(s) for s in squares) == pytest.approx(b.sum() * 0.25)
    full = np.ones((4, 3), dtype=bool)
    assert cells_to_squares(full, (0.0, 0.0), 1.0) == [((0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0))]
