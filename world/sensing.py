"""Ideal sensing (paper Sec. VI): the closest point of every object within r.

No occlusion. Robots are disks of radius R (R = 0: particles); neighbouring
robots are found with a KD-tree so the cost grows with what a robot can see,
not with N squared. Pure function of the positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from swarm.world.geometry import closest_on_disk
from swarm.world.obstacles import ObstacleArrays


@dataclass(frozen=True)
class Detections:
    """What every robot senses, as a flat list sorted by (owner, obj).

    owner (P,) robot index; obj (P,) object id: 0..N-1 robots, N.. obstacles
    in scenario order; points (P, 2) closest points, world frame (m);
    distance (P,) |points - q_owner| (m); inside (P,) owner's centre inside
    the object.
    """

    owner: np.ndarray
    obj: np.ndarray
    points: np.ndarray
    distance: np.ndarray
    inside: np.ndarray

    def rows(self, n: int) -> list[slice]:
        """The rows of each of robots 0 … n-1 (each robot's are contiguous), found at once."""
        bounds = np.searchsorted(self.owner, np.arange(n + 1)).tolist()
        return [slice(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:], strict=False)]


# Up to this many robots the neighbours are found from every pair at once, already in
# order; beyond, a KD-tree (its cost grows with what a robot sees, not with N squared).
ALL_PAIRS_MAX = 64


def robot_pairs(q: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """All ordered pairs (i, j), i != j, with |q_i - q_j| < reach (m)."""
    pairs = cKDTree(q).query_pairs(reach, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    return i.astype(np.int64), j.astype(np.int64)


def close_pairs(q: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """robot_pairs of the robots of each of T trials, q (T, N, 2), sorted by (i, j), rows
    i = t N + robot; and |q_i - q_j|^2 of each, as einsum sums it (x^2, then + y^2)."""
    t, n, _ = q.shape
    if n <= ALL_PAIRS_MAX:
        x, y = q[:, :, 0], q[:, :, 1]
        square = x[:, :, None] - x[:, None, :]
        dy = y[:, :, None] - y[:, None, :]
        square *= square
        dy *= dy
        square += dy
        close = square < reach * reach
        close.reshape(t, n * n)[:, ::n + 1] = False   # each trial's diagonal, i = j
        trial, i, j = np.nonzero(close)
        return trial * n + i, trial * n + j, square[close]   # a mask's order is nonzero's
    rows = t * n
    # one key i rows + j per pair, sorted: the pairs in (i, j) order (a sort of the keys
    # themselves, cheaper than an argsort and the gathers it needs)
    key = np.sort(np.concatenate([(k * n + a) * rows + (k * n + b)
                                  for k, (a, b) in enumerate(robot_pairs(q[k], reach) for k in range(t))]))
    i, j = np.divmod(key, rows)
    flat = q.reshape(-1, 2)
    x, y = flat[:, 0], flat[:, 1]
    # the all-pairs squares above, written the same way (x^2, then + y^2, as einsum sums them)
    square = x[i] - x[j]
    dy = y[i] - y[j]
    square *= square
    dy *= dy
    square += dy
    return i, j, square


def near_obstacles(q: np.ndarray, centers: np.ndarray, radii: np.ndarray,
                   reach: float) -> tuple[np.ndarray, np.ndarray]:
    """(row t N + robot, obstacle column) of robots q (T, N, 2) within reach (m) of the bounding
    circles (T, M, 2), radii (T, M) of their own trial's obstacles, sorted. An obstacle's closest
    point lies within its bounding circle, so no other pair is closer than reach."""
    gx = q[:, :, None, 0] - centers[:, None, :, 0]
    gy = q[:, :, None, 1] - centers[:, None, :, 1]
    gx *= gx
    gy *= gy
    gx += gy
    trial, robot, column = np.nonzero(gx < (radii[:, None] + reach) ** 2)
    return trial * q.shape[1] + robot, column


def closest_of_pairs(q: np.ndarray, obstacles: ObstacleArrays, column: np.ndarray,
                     trial: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """ObstacleArrays.closest of each point q (K, 2) to one obstacle, column (K,) in scenario
    order: points (K, 2) and inside (K,). With trial (K,), the obstacles' arrays are stacked
    per trial ((T, C, 2), ...) and each point takes its own trial's (world/batch.py)."""
    def pick(values: np.ndarray, index: np.ndarray, rows: np.ndarray) -> np.ndarray:
        return np.take(values, index, axis=0) if trial is None else values[trial[rows], index]

    points, inside = np.empty((len(q), 2)), np.zeros(len(q), dtype=bool)
    grouped = np.argsort(obstacles.order)[column]   # index in kind order: circles, walls, polygons
    circles, walls = obstacles.circle_radii.shape[-1], obstacles.wall_from.shape[-2]
    rows = np.nonzero(grouped < circles)[0]
    if len(rows):
        centers, radii = pick(obstacles.circle_centers, grouped[rows], rows), pick(obstacles.circle_radii,
                                                                                 grouped[rows], rows)
        here = np.take(q, rows, axis=0)
        points[rows] = closest_on_disk(here, centers, radii)
        gap = here - centers
        inside[rows] = np.einsum("ki,ki->k", gap, gap) < radii ** 2
    rows = np.nonzero((grouped >= circles) & (grouped < circles + walls))[0]
    if len(rows):
        wall = grouped[rows] - circles
        a, b = pick(obstacles.wall_from, wall, rows), pick(obstacles.wall_to, wall, rows)
        points[rows] = _closest_on_own_segments(np.take(q, rows, axis=0), a[:, None], b[:, None])[:, 0]
    rows = np.nonzero(grouped >= circles + walls)[0]
    if len(rows):
        points[rows], inside[rows] = _closest_on_own_polygon(np.take(q, rows, axis=0), pick(obstacles.polygons,
                                                                           grouped[rows] - circles - walls, rows))
    return points, inside


def _closest_on_own_segments(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """world.geometry.closest_on_segments with every point's own segments: q (K, 2), a, b (K, M, 2) -> (K, M, 2)."""
    edge = b - a
    length2 = np.einsum("nmi,nmi->nm", edge, edge)
    rel = q[:, None, :] - a
    t = np.einsum("nmi,nmi->nm", rel, edge) / np.where(length2 > 0.0, length2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    return a + t[..., None] * edge


def _closest_on_own_polygon(q: np.ndarray, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """world.geometry.closest_on_polygons of every point q (K, 2) to its own polygon, vertices (K, V, 2):
    points (K, 2) and inside (K,)."""
    b = np.concatenate([vertices[:, 1:], vertices[:, :1]], axis=1)   # np.roll(vertices, -1, axis=1), cheaper
    candidates = _closest_on_own_segments(q, vertices, b)
    gap = candidates - q[:, None, :]
    best = np.argmin(np.einsum("kvi,kvi->kv", gap, gap), axis=1)
    edge = b - vertices
    rel = q[:, None, :] - vertices
    cross = edge[..., 0] * rel[..., 1] - edge[..., 1] * rel[..., 0]
    return candidates[np.arange(len(q)), best], np.all(cross >= 0.0, axis=1)


def sense_ideal(q: np.ndarray, radius: float, obstacles: ObstacleArrays, r: float) -> Detections:
    """Closest points within r of every robot at q (N, 2) with body radius R (m)."""
    return sense_trials(q[None], radius, obstacles, r)


def sense_trials(q: np.ndarray, radius: float, obstacles: ObstacleArrays, r: float,
                 stacked: bool = False) -> Detections:
    """sense_ideal of T trials at once, q (T, N, 2): owner is the row t N + i, obj the object
    within the owner's trial (0..N-1 robots, N.. obstacles). stacked: the obstacles' arrays
    are per trial ((T, C, 2), ..., world/batch.py); otherwise every trial has the same."""
    n = q.shape[1]
    flat = q.reshape(-1, 2)
    i, j, square = close_pairs(q, r + radius)
    centre = np.sqrt(square)
    # np.take(a, index, axis=0): the rows a[index], an order of magnitude faster on (P, 2) arrays
    if radius > 0.0:
        here = np.take(flat, i, axis=0)
        points = closest_on_disk(here, np.take(flat, j, axis=0), np.full(len(j), radius))
        gap = points - here
        dist = np.sqrt(np.einsum("ki,ki->k", gap, gap))
    else:   # the gap to a particle is -offset: the same squares, the same distance
        points, dist = np.take(flat, j, axis=0), centre
    owner, obj, pts, dst, ins = i, j % n if len(q) > 1 else j, points, dist, centre < radius
    keep = dist < r
    if not keep.all():
        owner, obj, pts, dst, ins = owner[keep], obj[keep], pts[keep], dst[keep], ins[keep]
    rows = np.zeros(0, dtype=np.int64)
    if obstacles.count:
        centers, radii = obstacles.bound_centers, obstacles.bound_radii
        rows, cols = near_obstacles(q, centers if stacked else centers[None], radii if stacked else radii[None], r)
    if len(rows):
        near = np.take(flat, rows, axis=0)
        closest, inside = closest_of_pairs(near, obstacles, cols, rows // n if stacked else None)
        gap = closest - near
        odist = np.sqrt(np.einsum("ki,ki->k", gap, gap))
        seen = odist < r
        if seen.any():
            owner = np.concatenate([owner, rows[seen]])
            obj = np.concatenate([obj, n + cols[seen]])
            pts = np.concatenate([pts, closest[seen]])
            dst = np.concatenate([dst, odist[seen]])
            ins = np.concatenate([ins, inside[seen]])
            order = np.argsort(owner * (n + obstacles.count) + obj)   # unique keys: any sort gives the one order
            owner, obj, pts, dst, ins = owner[order], obj[order], np.take(pts, order, axis=0), dst[order], ins[order]
    return Detections(owner=owner, obj=obj, points=pts.reshape(-1, 2), distance=dst, inside=ins)
