"""Static obstacles of a scenario as arrays, and their closest points. Pure numpy."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm.world.geometry import closest_on_disks, closest_on_polygons, closest_on_segments, pad_polygons


@dataclass(frozen=True)
class ObstacleArrays:
    """Obstacles grouped by kind; ``order`` maps back to the scenario's order."""

    circle_centers: np.ndarray   # (C, 2) m
    circle_radii: np.ndarray     # (C,) m
    wall_from: np.ndarray        # (W, 2) m
    wall_to: np.ndarray          # (W, 2) m
    polygons: np.ndarray         # (G, V, 2) m, counter-clockwise, padded
    order: np.ndarray            # (M,) position in scenario order of each kind-grouped column
    bound_centers: np.ndarray    # (M, 2) m, bounding circle of each obstacle, scenario order
    bound_radii: np.ndarray      # (M,) m

    @property
    def count(self) -> int:
        return len(self.order)

    @classmethod
    def from_scenario(cls, obstacles: tuple[Any, ...]) -> ObstacleArrays:
        """From world.scenario's Circle (center, radius), Wall (start, end) and
        Polygon (vertices) records, told apart by their fields (Any: a pure
        module cannot import world.scenario to name them)."""
        circles = [o for o in obstacles if hasattr(o, "radius")]
        walls = [o for o in obstacles if hasattr(o, "start")]
        polygons = [o for o in obstacles if hasattr(o, "vertices")]
        grouped = circles + walls + polygons
        bounds = [_bounding_circle(o) for o in obstacles]
        order = np.array([next(k for k, o in enumerate(obstacles) if o is g) for g in grouped],
                         dtype=np.int64)
        return cls(circle_centers=np.array([c.center for c in circles], dtype=float).reshape(-1, 2),
                   circle_radii=np.array([c.radius for c in circles], dtype=float),
                   wall_from=np.array([w.start for w in walls], dtype=float).reshape(-1, 2),
                   wall_to=np.array([w.end for w in walls], dtype=float).reshape(-1, 2),
                   polygons=pad_polygons([np.array(p.vertices, dtype=float) for p in polygons]),
                   order=order,
                   bound_centers=np.array([c for c, _ in bounds], dtype=float).reshape(-1, 2),
                   bound_radii=np.array([r for _, r in bounds], dtype=float))

    def near(self, q: np.ndarray, reach: float) -> np.ndarray:
        """Indices of the points q (N, 2) within reach (m) of some obstacle's bounding circle."""
        gap = q[:, None, :] - self.bound_centers[None]
        close = np.einsum("nmi,nmi->nm", gap, gap) < (self.bound_radii + reach) ** 2
        return np.nonzero(close.any(axis=1))[0]

    def closest(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest boundary point of every obstacle to each of q (N, 2).

        Returns points (N, M, 2) and inside (N, M), columns in scenario order.
        """
        n = q.shape[0]
        parts, insides = [], []
        if len(self.circle_radii):
            points = closest_on_disks(q, self.circle_centers, self.circle_radii)
            gap = q[:, None, :] - self.circle_centers[None]
            parts.append(points)
            insides.append(np.einsum("nmi,nmi->nm", gap, gap) < self.circle_radii ** 2)
        if len(self.wall_from):
            parts.append(closest_on_segments(q, self.wall_from, self.wall_to))
            insides.append(np.zeros((n, len(self.wall_from)), dtype=bool))
        if len(self.polygons):
            points, inside = closest_on_polygons(q, self.polygons)
            parts.append(points)
            insides.append(inside)
        if not parts:
            return np.zeros((n, 0, 2)), np.zeros((n, 0), dtype=bool)
        points = np.concatenate(parts, axis=1)
        inside = np.concatenate(insides, axis=1)
        back = np.argsort(self.order)
        return points[:, back], inside[:, back]


def _bounding_circle(obstacle: Any) -> tuple[np.ndarray, float]:
    """A circle that contains the obstacle: centre (2,) and radius (m)."""
    if hasattr(obstacle, "radius"):
        return np.array(obstacle.center, dtype=float), float(obstacle.radius)
    corners = (np.array([obstacle.start, obstacle.end], dtype=float) if hasattr(obstacle, "start")
               else np.array(obstacle.vertices, dtype=float))
    center = corners.mean(axis=0)
    return center, float(np.max(np.linalg.norm(corners - center, axis=1)))
