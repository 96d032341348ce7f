"""Obstacle layouts of the paper's multi-obstacle study (Sec. VI, Fig. 7).

Pure numpy; every geometric choice is written down in docs/experiments.md.
"""

from __future__ import annotations

import numpy as np

# Obstacles are circles of this radius (m): the paper does not give their
# shape or size; a 1 m wide obstacle is as wide as the diamond of Fig. 4 is
# deep, and r = 1 m means a robot senses at most two of them at once.
OBSTACLE_RADIUS = 0.5
COUNT = 15
# The obstacle area starts this far ahead of the leader's start (m), as the
# diamond of Fig. 4 does.
AREA_START_X = 8.0


def lattice(delta: float, radius: float = OBSTACLE_RADIUS) -> np.ndarray:
    """Centres (15, 2) of a triangular lattice whose nearest obstacles are delta apart.

    Three columns along the direction of travel (+x) of five obstacles each,
    alternate columns shifted by half a spacing, so every obstacle's nearest
    neighbours (in its column and in the next) are exactly delta apart
    (boundary to boundary) and every gap the swarm can take is delta wide.
    Five across makes a barrier 4 spacings wide (8-12 m), wider than the
    swarm, so it must go through rather than around.
    """
    spacing = 2.0 * radius + delta                      # centre to centre, m
    column_step = spacing * np.sqrt(3.0) / 2.0
    centres = []
    for column in range(3):
        shift = 0.0 if column % 2 == 0 else spacing / 2.0
        for row in (-2, -1, 0, 1, 2):
            centres.append((AREA_START_X + radius + column * column_step, row * spacing + shift - spacing / 4.0))
    return np.array(centres)


def random_layout(rng: np.random.Generator, min_gap: float = 1.4, radius: float = OBSTACLE_RADIUS,
                  area: tuple[tuple[float, float], tuple[float, float]] = ((AREA_START_X, -6.0), (24.0, 6.0)),
                  max_draws: int = 200_000) -> np.ndarray:
    """Centres (15, 2) drawn uniformly in area with every boundary gap >= min_gap (m)."""
    (x0, y0), (x1, y1) = area
    centres: list[np.ndarray] = []
    for _ in range(max_draws):
        if len(centres) == COUNT:
            return np.array(centres)
        c = np.array([rng.uniform(x0 + radius, x1 - radius), rng.uniform(y0 + radius, y1 - radius)])
        if not centres or np.min(np.linalg.norm(np.array(centres) - c, axis=1)) >= 2 * radius + min_gap:
            centres.append(c)
    raise ValueError(f"cannot place {COUNT} obstacles {min_gap} m apart in {area}")


def min_gap(centres: np.ndarray, radius: float = OBSTACLE_RADIUS) -> float:
    """Smallest boundary-to-boundary distance between the circles (m)."""
    d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    return float(np.min(d[~np.eye(len(centres), dtype=bool)]) - 2 * radius)
