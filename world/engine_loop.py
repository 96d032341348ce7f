"""Per-robot loop twin of the in-process engine: plain Python, one robot and
one object at a time. Slow and obviously correct; the oracle for
world.engine and the baseline of `swarm bench engine`.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.gamma import leader_state
from swarm.law_loop import olfati_saber_one, sakai_one
from swarm.world.obstacles import ObstacleArrays
from swarm.world.scenario import Circle, Obstacle, Polygon, Scenario, Wall
from swarm.world.spawn import spawn_positions

Vec = tuple[float, float]


def _on_disk(q: Vec, c: Vec, radius: float) -> Vec:
    dx, dy = q[0] - c[0], q[1] - c[1]
    length = math.hypot(dx, dy)
    if length == 0.0:
        return c[0] + radius, c[1]
    return c[0] + radius * dx / length, c[1] + radius * dy / length


def _on_segment(q: Vec, a: Vec, b: Vec) -> Vec:
    ex, ey = b[0] - a[0], b[1] - a[1]
    t = ((q[0] - a[0]) * ex + (q[1] - a[1]) * ey) / (ex * ex + ey * ey)
    t = min(1.0, max(0.0, t))
    return a[0] + t * ex, a[1] + t * ey


def closest_point(q: Vec, obstacle: Obstacle) -> Vec:
    if isinstance(obstacle, Circle):
        return _on_disk(q, obstacle.center, obstacle.radius)
    if isinstance(obstacle, Wall):
        return _on_segment(q, obstacle.start, obstacle.end)
    assert isinstance(obstacle, Polygon)
    v = obstacle.vertices
    edges = [_on_segment(q, v[k], v[(k + 1) % len(v)]) for k in range(len(v))]
    return min(edges, key=lambda c: math.hypot(c[0] - q[0], c[1] - q[1]))


def step_loop(scenario: Scenario, q: list[Vec], p: list[Vec], t: float) -> list[Vec]:
    """New velocities p + u dt of every robot, computed one robot at a time."""
    gains, law, radius = scenario.controller.gains, scenario.controller.law, scenario.robots.radius
    qg, pg = (tuple(x) for x in leader_state(scenario.leader, t))
    out = []
    for i, (qi, pi) in enumerate(zip(q, p, strict=True)):
        robots = [(j, q[j] if radius == 0.0 else _on_disk(qi, q[j], radius))
                  for j in range(len(q)) if j != i]
        robots = [(j, c) for j, c in robots if math.hypot(c[0] - qi[0], c[1] - qi[1]) < gains.r]
        walls = [closest_point(qi, o) for o in scenario.obstacles]
        walls = [c for c in walls if math.hypot(c[0] - qi[0], c[1] - qi[1]) < gains.r]
        if law == "olfati-saber":
            u = olfati_saber_one(qi, pi, qg, pg, [(q[j], p[j]) for j, _ in robots], walls, gains)
        else:
            # The engine lists robots before obstacles (by object id).
            u = sakai_one(qi, pi, qg, pg, [c for _, c in robots] + walls, gains,
                          projection=law == "sakai-projection")
        vx, vy = pi[0] + u[0] * scenario.world.dt, pi[1] + u[1] * scenario.world.dt
        speed, top = math.hypot(vx, vy), scenario.robots.max_speed
        if speed > top:  # no robot goes faster than robots.max_speed
            vx, vy = vx * (top / speed), vy * (top / speed)
        out.append((vx, vy))
    return out


def simulate_loop(scenario: Scenario, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """q, p of shape (ticks + 1, N, 2) after ``ticks`` steps from the same spawn."""
    rng = np.random.default_rng(scenario.world.seed)
    q = [tuple(x) for x in spawn_positions(scenario, ObstacleArrays.from_scenario(scenario.obstacles), rng)]
    p = [(0.0, 0.0)] * len(q)
    qs, ps = [list(q)], [list(p)]
    for k in range(ticks):
        p = step_loop(scenario, q, p, k * scenario.world.dt)
        (x0, y0), (x1, y1) = scenario.world.bounds
        q = [(min(max(x + vx * scenario.world.dt, x0), x1), min(max(y + vy * scenario.world.dt, y0), y1))
             for (x, y), (vx, vy) in zip(q, p, strict=True)]
        qs.append(list(q))
        ps.append(list(p))
    return np.array(qs), np.array(ps)
