"""Initial robot positions: explicit, or uniform in a box with rejection. Pure numpy."""

from __future__ import annotations

import numpy as np

from swarm.config import ConfigError
from swarm.world.obstacles import ObstacleArrays
from swarm.world.scenario import Scenario

# Rejection sampling gives up after this many draws per robot: the box is
# then too small for count robots at min_spacing.
MAX_DRAWS_PER_ROBOT = 10_000


def spawn_positions(scenario: Scenario, obstacles: ObstacleArrays,
                    rng: np.random.Generator) -> np.ndarray:
    """(N, 2) initial positions (m), world frame, in robot id order."""
    robots = scenario.robots
    if robots.positions:
        return np.array(robots.positions, dtype=float)
    (x0, y0), (x1, y1) = robots.spawn_box
    clearance = max(robots.radius, 0.5 * robots.min_spacing)
    placed: list[np.ndarray] = []
    for _ in range(robots.count * MAX_DRAWS_PER_ROBOT):
        if len(placed) == robots.count:
            break
        candidate = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if placed and np.min(np.linalg.norm(np.array(placed) - candidate, axis=1)) < robots.min_spacing:
            continue
        if obstacles.count:
            closest, inside = obstacles.closest(candidate[None])
            if inside.any() or np.min(np.linalg.norm(closest[0] - candidate, axis=1)) < clearance:
                continue
        placed.append(candidate)
    if len(placed) < robots.count:
        raise ConfigError(f"{scenario.path}: robots.spawn_box: cannot place {robots.count} robots "
                          f"{robots.min_spacing} m apart (placed {len(placed)})")
    return np.array(placed)
