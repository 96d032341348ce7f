"""The all-pairs twin of swarm.world.spawn: every candidate against every placed robot.

Slow (quadratic in N) and obviously correct; the oracle the grid placement is
tested against and the baseline of `swarm bench spawn`.
"""

from __future__ import annotations

import numpy as np

from swarm.world.obstacles import ObstacleArrays
from swarm.world.scenario import Scenario


def spawn_twin(scenario: Scenario, obstacles: ObstacleArrays, rng: np.random.Generator) -> np.ndarray:
    """(N, 2) initial positions (m), drawn from the same candidate stream as spawn_positions."""
    robots = scenario.robots
    assert robots.spawn_box is not None   # the twin of drawing: positions listed in the scenario are not drawn
    (x0, y0), (x1, y1) = robots.spawn_box
    clearance = max(robots.radius, 0.5 * robots.min_spacing)
    placed: list[np.ndarray] = []
    while len(placed) < robots.count:
        candidate = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if placed and np.min(np.linalg.norm(np.array(placed) - candidate, axis=1)) < robots.min_spacing:
            continue
        if obstacles.count:
            closest, inside = obstacles.closest(candidate[None])
            if inside.any() or np.min(np.linalg.norm(closest[0] - candidate, axis=1)) < clearance:
                continue
        placed.append(candidate)
    return np.array(placed)
