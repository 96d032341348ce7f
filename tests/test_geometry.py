"""Closest points against dense sampling of each boundary, and no NaN inside."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm.world.geometry import closest_on_disks, closest_on_polygons, closest_on_segments, is_convex_ccw, pad_polygons

DIAMOND = np.array([[10.0, -1.5], [11.5, 0.0], [10.0, 1.5], [8.5, 0.0]])
TRIANGLE = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])


def _sampled_boundary(vertices, per_edge=4000):
    t = np.linspace(0.0, 1.0, per_edge)[:, None]
    return np.concatenate([a + t * (b - a) for a, b in zip(vertices, np.roll(vertices, -1, axis=0), strict=True)])


points = arrays(float, (5, 2), elements=st.floats(-3.0, 14.0))


@settings(max_examples=60, deadline=None)
@given(points)
def test_polygon_closest_point_matches_sampled_boundary(q):
    found, _ = closest_on_polygons(q, pad_polygons([DIAMOND, TRIANGLE]))
    for m, poly in enumerate([DIAMOND, TRIANGLE]):
        boundary = _sampled_boundary(poly)
        for n in range(len(q)):
            best = np.min(np.linalg.norm(boundary - q[n], axis=1))
            got = np.linalg.norm(found[n, m] - q[n])
            # sampling step 2.1 m / 4000: the sampled minimum is within 3e-4 m
            assert got <= best + 1e-12 and got >= best - 3e-4


def test_inside_polygon_gives_a_finite_boundary_point():
    found, inside = closest_on_polygons(np.array([[10.0, 0.0], [10.2, 0.1], [20.0, 0.0]]),
                                        pad_polygons([DIAMOND]))
    assert inside[:, 0].tolist() == [True, True, False]
    assert np.all(np.isfinite(found))
    np.testing.assert_allclose(np.linalg.norm(found[0, 0] - [10.0, 0.0]), 1.5 / np.sqrt(2))


def test_disk_closest_point_and_centre_case():
    found = closest_on_disks(np.array([[3.0, 4.0], [0.0, 0.0], [0.1, 0.0]]),
                             np.array([[0.0, 0.0]]), np.array([1.0]))
    np.testing.assert_allclose(found[:, 0], [[0.6, 0.8], [1.0, 0.0], [1.0, 0.0]])


def test_segment_closest_point_clamps_to_end_points():
    found = closest_on_segments(np.array([[-1.0, 1.0], [0.5, 2.0], [3.0, -1.0]]),
                                np.array([[0.0, 0.0]]), np.array([[2.0, 0.0]]))
    np.testing.assert_allclose(found[:, 0], [[0.0, 0.0], [0.5, 0.0], [2.0, 0.0]])


def test_convexity_check():
    assert is_convex_ccw(DIAMOND)
    assert not is_convex_ccw(DIAMOND[::-1])                      # clockwise
    assert not is_convex_ccw(np.array([[0, 0], [2, 0], [1, 0.2], [1, 2]], float))  # dent
    star = np.array([[np.cos(a), np.sin(a)] for a in np.arange(5) * 4 * np.pi / 5])
    assert not is_convex_ccw(star)                               # all left turns, twice round


def test_a_robot_exactly_on_a_boundary_is_touching_it():
    """Degenerate geometry: a point on a polygon's edge or vertex, or on a circle, is its
    own closest point (distance 0) and counts as inside (so as a collision)."""
    square = pad_polygons([np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])])
    on = np.array([[0.5, 0.0], [1.0, 1.0], [0.0, 0.25]])
    points, inside = closest_on_polygons(on, square)
    np.testing.assert_array_equal(points[:, 0], on)
    assert inside.all()
    on_circle = np.array([[1.0, 0.0], [0.0, -2.0]])
    closest = closest_on_disks(on_circle, np.array([[0.0, 0.0], [0.0, 0.0]]), np.array([1.0, 2.0]))
    np.testing.assert_allclose(closest[[0, 1], [0, 1]], on_circle, atol=0, rtol=0)
