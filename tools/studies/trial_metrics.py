"""What one trial of a study measures: the paper's Sec. VI metrics of a finished run.

The one definition that `swarm experiment` and `swarm sweep` share: the rate
of robots that passed the obstacle area, the minimum distance between
objects, collisions, and for the robots that passed the velocity and
position error to the leader at the final time.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm.world.engine import RunResult
from swarm.world.scenario import Circle, Obstacle, Scenario, Wall

# The metric columns a trial's row carries, in table order.
METRICS = ("pass_rate", "min_distance", "collisions", "velocity_error", "position_error", "escaped")


def area_end(scenario: Scenario) -> float:
    """x beyond which a robot has passed the obstacle area (m)."""
    def far_edge(o: Obstacle) -> float:
        if isinstance(o, Circle):
            return o.center[0] + o.radius
        if isinstance(o, Wall):
            return max(o.start[0], o.end[0])
        return max(x for x, _ in o.vertices)
    return max(far_edge(o) for o in scenario.obstacles)


def trial_metrics(scenario: Scenario, result: RunResult) -> dict[str, Any]:
    """The METRICS of one finished run; an error is None when no robot passed,
    `escaped` (robots that escaped at least once) None when the layer was off."""
    q, p = result.q[-1], result.p[-1]
    passed = q[:, 0] > area_end(scenario)
    velocity = np.linalg.norm(p - result.p_gamma[-1], axis=1)[passed]
    position = np.linalg.norm(q - result.q_gamma[-1], axis=1)[passed]
    return {"pass_rate": float(passed.mean()), "min_distance": result.metrics["min_distance"],
            "collisions": result.metrics["collisions"],
            "velocity_error": float(velocity.max()) if len(velocity) else None,
            "position_error": float(position.max()) if len(position) else None,
            "escaped": None if result.escape_ticks is None else int((result.escape_ticks > 0).sum())}
