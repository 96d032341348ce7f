"""Laser sensing for the world: shapes of a snapshot, range culling, scans, noise.

Robots are disks of radius R at their body centres; circle obstacles are
disks; polygons and walls are segments. Noise is Gaussian on the ranges of
beams that hit, from numpy.random.default_rng([seed, robot, tick]), so the
in-process engine and the world server draw exactly the same numbers.
"""

from __future__ import annotations

import numpy as np

from swarm.world.obstacles import ObstacleArrays
from swarm.world.raycast import Scanner, Shapes, cast
from swarm.world.sensing import robot_pairs


class LidarWorld:
    def __init__(self, obstacles: ObstacleArrays, scanner: Scanner, radius: float, noise_std: float,
                 seed: int) -> None:
        self.scanner = scanner
        self.radius = radius
        self.noise_std = noise_std
        self.seed = seed
        polygons = obstacles.polygons
        edges_a = polygons.reshape(-1, 2)
        edges_b = np.roll(polygons, -1, axis=1).reshape(-1, 2)
        keep = np.any(edges_a != edges_b, axis=1)        # padding repeats a vertex: no edge
        seg_a = np.concatenate([obstacles.wall_from, edges_a[keep]])
        seg_b = np.concatenate([obstacles.wall_to, edges_b[keep]])
        # bounding circle of each segment, for culling by range
        self.seg_a, self.seg_b = seg_a, seg_b
        self.seg_mid = 0.5 * (seg_a + seg_b)
        self.seg_half = 0.5 * np.hypot(*(seg_b - seg_a).T) if len(seg_a) else np.zeros(0)
        self.circle_center = obstacles.circle_centers
        self.circle_radius = obstacles.circle_radii

    def _near(self, q: np.ndarray, centers: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(robot, shape) pairs whose bounding circles come within range_max."""
        if not len(centers):
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        gap = np.linalg.norm(q[:, None, :] - centers[None], axis=2)
        robot, shape = np.nonzero(gap < reach[None] + self.scanner.range_max)
        return robot, shape

    def scan(self, q: np.ndarray, headings: np.ndarray, tick: int) -> np.ndarray:
        """float32 ranges (N, beams), m, of scanners at the body centres q (N, 2)."""
        n = len(q)
        i, j = robot_pairs(q, self.scanner.range_max + self.radius)
        ci, cj = self._near(q, self.circle_center, self.circle_radius)
        si, sj = self._near(q, self.seg_mid, self.seg_half)
        shapes = Shapes(disk_center=np.concatenate([q, self.circle_center]),
                        disk_radius=np.concatenate([np.full(n, self.radius), self.circle_radius]),
                        seg_a=self.seg_a, seg_b=self.seg_b)
        disks = (np.concatenate([i, ci]), np.concatenate([j, n + cj]))
        ranges = cast(q, headings, self.scanner, shapes, disks, (si, sj))
        if self.noise_std > 0.0:
            for robot in range(n):
                noise = np.random.default_rng([self.seed, robot, tick]).normal(0.0, self.noise_std,
                                                                                self.scanner.beams)
                hit = ranges[robot] < self.scanner.range_max
                ranges[robot] = np.where(hit, np.clip(ranges[robot] + noise, self.scanner.range_min,
                                                      self.scanner.range_max), ranges[robot])
        return ranges.astype(np.float32)
