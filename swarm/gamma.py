"""The gamma agent (virtual leader, eq. 5): its parameters and trajectory.

``leader_state`` is pure: the leader process, the world and the in-process
engine all evaluate it at t = k * dt, so they agree to the last bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LeaderParams:
    """Constant velocity from ``position``, or, if ``waypoints`` is given,
    straight legs through them at ``speed`` (m/s), stopping at the last one."""

    position: tuple[float, float] = (0.0, 0.0)
    velocity: tuple[float, float] = (0.1, 0.0)
    waypoints: tuple[tuple[float, float], ...] = ()
    speed: float = 0.1


def leader_state(params: LeaderParams, t: float) -> tuple[np.ndarray, np.ndarray]:
    """q_gamma (2,) in m and p_gamma (2,) in m/s at time t (s), world frame."""
    start = np.array(params.position, dtype=float)
    if not params.waypoints:
        velocity = np.array(params.velocity, dtype=float)
        return start + velocity * t, velocity
    travelled = params.speed * t
    here = start
    for waypoint in params.waypoints:
        target = np.array(waypoint, dtype=float)
        leg = target - here
        length = float(np.hypot(leg[0], leg[1]))
        if length > 0.0 and travelled < length:
            direction = leg / length
            return here + direction * travelled, direction * params.speed
        travelled -= length
        here = target
    return here, np.zeros(2)
