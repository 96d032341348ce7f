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


def robot_pairs(q: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """All ordered pairs (i, j), i != j, with |q_i - q_j| < reach (m)."""
    pairs = cKDTree(q).query_pairs(reach, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    return i.astype(np.int64), j.astype(np.int64)


def sense_ideal(q: np.ndarray, radius: float, obstacles: ObstacleArrays, r: float) -> Detections:
    """Closest points within r of every robot at q (N, 2) with body radius R (m)."""
    n = q.shape[0]
    i, j = robot_pairs(q, r + radius)
    offset = q[i] - q[j]
    centre = np.sqrt(np.einsum("ki,ki->k", offset, offset))
    points = closest_on_disk(q[i], q[j], np.full(len(j), radius)) if radius > 0.0 else q[j]
    gap = points - q[i]
    dist = np.sqrt(np.einsum("ki,ki->k", gap, gap))
    keep = dist < r
    owner, obj, pts, dst, ins = i[keep], j[keep], points[keep], dist[keep], (centre < radius)[keep]

    # Only robots near some obstacle's bounding circle can see it.
    near = obstacles.near(q, r) if obstacles.count else np.zeros(0, dtype=np.int64)
    if len(near):
        closest, inside = obstacles.closest(q[near])
        gap = closest - q[near][:, None, :]
        odist = np.sqrt(np.einsum("nmi,nmi->nm", gap, gap))
        local, cols = np.nonzero(odist < r)
        rows = near[local]
        closest, inside, odist = closest[local, cols], inside[local, cols], odist[local, cols]
        owner = np.concatenate([owner, rows])
        obj = np.concatenate([obj, n + cols])
        pts = np.concatenate([pts, closest])
        dst = np.concatenate([dst, odist])
        ins = np.concatenate([ins, inside])

    order = np.argsort(owner * (n + obstacles.count) + obj, kind="stable")
    return Detections(owner=owner[order], obj=obj[order], points=pts[order].reshape(-1, 2),
                      distance=dst[order], inside=ins[order])
