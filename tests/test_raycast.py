"""The vectorised raycaster against the per-ray loop twin, and perception on synthetic scans."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.perception import beta_points, group_labels
from swarm.world.raycast import Scanner, Shapes, cast
from swarm.world.raycast_loop import cast_loop

FULL = Scanner(beams=360, start=-np.pi, increment=2 * np.pi / 360, range_min=0.02, range_max=4.0)
PARTIAL = Scanner(beams=120, start=-2.0, increment=4.0 / 120, range_min=0.02, range_max=4.0)


@st.composite
def scenes(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(1, 6))
    q = rng.uniform(-3, 3, (n, 2))
    headings = rng.uniform(-np.pi, np.pi, n)
    c = draw(st.integers(0, 4))
    s = draw(st.integers(0, 4))
    shapes = Shapes(disk_center=np.concatenate([q, rng.uniform(-4, 4, (c, 2))]),
                    disk_radius=np.concatenate([np.full(n, 0.18), rng.uniform(0.05, 1.0, c)]),
                    seg_a=rng.uniform(-4, 4, (s, 2)), seg_b=rng.uniform(-4, 4, (s, 2)))
    return q, headings, shapes, n


def _all_pairs(n, shapes):
    disks = [(i, j) for i in range(n) for j in range(len(shapes.disk_radius)) if j != i]
    segs = [(i, j) for i in range(n) for j in range(len(shapes.seg_a))]
    def as_arrays(pairs):
        return tuple(np.array(x, dtype=np.int64).reshape(-1) for x in zip(*pairs, strict=True)) if pairs \
            else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    return as_arrays(disks), as_arrays(segs)


@settings(max_examples=60, deadline=None)
@given(scenes(), st.sampled_from([FULL, PARTIAL]))
def test_vectorised_raycast_equals_per_ray_loop(scene, scanner):
    q, headings, shapes, n = scene
    disks, segs = _all_pairs(n, shapes)
    fast = cast(q, headings, scanner, shapes, disks, segs)
    slow = cast_loop(q, headings, scanner, shapes, list(range(n)))
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9)


def test_a_beam_that_hits_nothing_returns_max_range_and_close_hits_clip_to_min():
    shapes = Shapes(disk_center=np.array([[0.0, 0.0], [1.0, 0.0]]), disk_radius=np.array([0.18, 0.99]),
                    seg_a=np.zeros((0, 2)), seg_b=np.zeros((0, 2)))
    ranges = cast(np.zeros((1, 2)), np.zeros(1), FULL, shapes, (np.array([0]), np.array([1])),
                  (np.zeros(0, np.int64), np.zeros(0, np.int64)))
    assert ranges[0, 0] == 4.0                      # beam 0 points at -pi, away from the disk
    assert ranges[0, 180] == FULL.range_min          # straight at it, 0.01 m away


def _synthetic(shapes, scanner=FULL):
    n = 1
    disks = (np.zeros(len(shapes.disk_radius), np.int64), np.arange(len(shapes.disk_radius)))
    segs = (np.zeros(len(shapes.seg_a), np.int64), np.arange(len(shapes.seg_a)))
    return cast(np.zeros((n, 2)), np.zeros(n), scanner, shapes, disks, segs)[0].astype(np.float32)


def test_perception_finds_each_object_and_its_closest_point():
    fine = Scanner(beams=1000, start=-np.pi, increment=2 * np.pi / 1000, range_min=0.02, range_max=4.0)
    shapes = Shapes(disk_center=np.array([[0.8, 0.0], [0.0, -0.7]]), disk_radius=np.array([0.18, 0.18]),
                    seg_a=np.array([[-0.6, -1.0]]), seg_b=np.array([[-0.6, 1.0]]))
    ranges = _synthetic(shapes, fine)
    points = beta_points(np.zeros(3), np.zeros(2), fine.start, fine.increment, ranges, fine.range_max,
                         0.05, 1.0, True)
    assert len(points) == 3
    expected = np.array([[0.62, 0.0], [0.0, -0.52], [-0.6, 0.0]])
    for e in expected:   # each within the angular resolution of the true closest point
        assert np.min(np.linalg.norm(points - e, axis=1)) < 0.01


def test_an_object_partly_hidden_behind_another_is_still_seen():
    fine = Scanner(beams=1000, start=-np.pi, increment=2 * np.pi / 1000, range_min=0.02, range_max=4.0)
    # a small disk in front of the middle of a wall: the wall shows on both sides of it
    shapes = Shapes(disk_center=np.array([[0.5, 0.0]]), disk_radius=np.array([0.1]),
                    seg_a=np.array([[0.9, -0.6]]), seg_b=np.array([[0.9, 0.6]]))
    ranges = _synthetic(shapes, fine)
    points = beta_points(np.zeros(3), np.zeros(2), fine.start, fine.increment, ranges, fine.range_max,
                         0.05, 1.0, True)
    # the disk, and the wall as two pieces (left and right of the shadow)
    assert len(points) == 3
    assert np.min(np.linalg.norm(points - [0.4, 0.0], axis=1)) < 0.01
    wall = points[np.abs(points[:, 0] - 0.9) < 1e-6]
    assert len(wall) == 2 and np.all(np.abs(wall[:, 1]) > 0.05)


def test_an_object_at_the_edge_of_the_range():
    fine = Scanner(beams=1000, start=-np.pi, increment=2 * np.pi / 1000, range_min=0.02, range_max=4.0)
    shapes = Shapes(disk_center=np.array([[0.0, 1.15]]), disk_radius=np.array([0.18]),
                    seg_a=np.zeros((0, 2)), seg_b=np.zeros((0, 2)))
    ranges = _synthetic(shapes, fine)
    near = beta_points(np.zeros(3), np.zeros(2), fine.start, fine.increment, ranges, fine.range_max, 0.05, 1.0, True)
    assert len(near) == 1 and abs(near[0, 1] - 0.97) < 1e-3     # 0.97 m: inside r = 1
    shapes = Shapes(disk_center=np.array([[0.0, 1.2]]), disk_radius=np.array([0.18]),
                    seg_a=np.zeros((0, 2)), seg_b=np.zeros((0, 2)))
    far = beta_points(np.zeros(3), np.zeros(2), fine.start, fine.increment, _synthetic(shapes, fine),
                      fine.range_max, 0.05, 1.0, True)
    assert len(far) == 0                                          # 1.02 m: beyond r


def test_groups_wrap_around_a_full_circle():
    angles = np.linspace(-np.pi, np.pi, 400, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    assert set(group_labels(ring, 0.05, wrap=True)) == {0}
    assert len(set(group_labels(ring[100:300], 0.05, wrap=True))) == 1


def test_a_beam_along_a_wall_hits_its_near_end():
    """Degenerate geometry: a beam exactly collinear with a wall (the ray-segment
    formula divides by zero) reads the distance to the wall's nearer end."""
    ahead = Scanner(beams=4, start=0.0, increment=np.pi / 2, range_min=0.02, range_max=4.0)
    origins = np.array([[0.0, 0.0], [0.0, 5.0], [0.0, 10.0]])
    shapes = Shapes(disk_center=np.zeros((0, 2)), disk_radius=np.zeros(0),
                    seg_a=np.array([[3.0, 0.0], [1.5, 5.0], [-1.0, 10.0]]),
                    seg_b=np.array([[1.0, 0.0], [3.0, 5.0], [1.0, 10.0]]))
    pairs = (np.arange(3), np.arange(3))   # each scanner sees its own wall
    fast = cast(origins, np.zeros(3), ahead, shapes, (np.zeros(0, np.int64),) * 2, pairs)
    # beam 0 points along +x exactly: a wall from 3 m to 1 m ahead reads 1 m, one
    # from 1.5 m to 3 m reads 1.5 m; a scanner on a wall's line, inside it, sees out
    np.testing.assert_array_equal(fast[:, 0], [1.0, 1.5, 4.0])
    own: list[int | None] = [None] * 3
    for i in range(3):   # the per-ray twin, one scanner and its wall at a time
        one = Shapes(disk_center=np.zeros((0, 2)), disk_radius=np.zeros(0), seg_a=shapes.seg_a[i:i + 1],
                     seg_b=shapes.seg_b[i:i + 1])
        np.testing.assert_array_equal(cast_loop(origins[i:i + 1], np.zeros(1), ahead, one, own[:1])[0], fast[i])
