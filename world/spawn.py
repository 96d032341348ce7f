"""Initial robot positions: explicit, or uniform in a box with rejection. Pure numpy and math."""

from __future__ import annotations

import math

import numpy as np

from swarm.config import ConfigError
from swarm.world.obstacles import ObstacleArrays
from swarm.world.scenario import Scenario

# Rejection sampling gives up after this many draws per robot: the box is
# then too small for count robots at min_spacing.
MAX_DRAWS_PER_ROBOT = 10_000


def spawn_positions(scenario: Scenario, obstacles: ObstacleArrays,
                    rng: np.random.Generator) -> np.ndarray:
    """(N, 2) initial positions (m), world frame, in robot id order.

    Candidates are drawn uniformly in the box, x then y, and one closer than
    min_spacing to a placed robot (or inside or near an obstacle) is
    rejected. Placed robots are kept in a grid of min_spacing cells, so a
    candidate is checked against its neighbours only: the same decisions as
    checking every placed robot, at a cost that does not grow with N.
    """
    robots = scenario.robots
    if robots.positions:
        return np.array(robots.positions, dtype=float)
    assert robots.spawn_box is not None   # the loader requires one where positions are not listed
    (x0, y0), (x1, y1) = robots.spawn_box
    spacing = robots.min_spacing
    clearance = max(robots.radius, 0.5 * spacing)
    placed: list[tuple[float, float]] = []
    grid: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for _ in range(robots.count * MAX_DRAWS_PER_ROBOT):
        if len(placed) == robots.count:
            break
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        if spacing > 0.0:
            cx, cy = math.floor(x / spacing), math.floor(y / spacing)
            # sqrt(dx dx + dy dy) is what numpy's norm computes, to the last bit
            if any(math.sqrt((px - x) * (px - x) + (py - y) * (py - y)) < spacing
                   for i in (cx - 1, cx, cx + 1) for j in (cy - 1, cy, cy + 1) for px, py in grid.get((i, j), ())):
                continue
        if obstacles.count:
            candidate = np.array([x, y])
            closest, inside = obstacles.closest(candidate[None])
            if inside.any() or np.min(np.linalg.norm(closest[0] - candidate, axis=1)) < clearance:
                continue
        placed.append((x, y))
        if spacing > 0.0:
            grid.setdefault((cx, cy), []).append((x, y))
    if len(placed) < robots.count:
        raise ConfigError(f"{scenario.path}: robots.spawn_box: cannot place {robots.count} robots "
                          f"{spacing} m apart (placed {len(placed)})")
    return np.array(placed)
