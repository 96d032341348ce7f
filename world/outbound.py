"""The messages the world sends about one state, built in one place.

The world server publishes them and `swarm sim --record` writes them, so a
recording of either has the same sense and state messages.
"""

from __future__ import annotations

import numpy as np

from swarm.messages import Leader, Scan, Sense, WorldState, now_ns
from swarm.world.model import WorldModel
from swarm.world.sensing import Detections


def state_message(world: WorldModel, alive: np.ndarray, drops: dict | None = None,
                  stamp_ns: int | None = None, late: np.ndarray | None = None,
                  losses: np.ndarray | None = None) -> WorldState:
    tracked = world.metrics.min_distance
    return WorldState(tick=world.tick, time=world.time, q=world.q, p=world.p, alive=alive.astype(np.uint8),
                      min_distance=tracked if np.isfinite(tracked) else -1.0, drops=drops or {},
                      stamp_ns=now_ns() if stamp_ns is None else stamp_ns, late=late,
                      losses=losses)


def sense_messages(world: WorldModel, detections: Detections, ranges: np.ndarray | None,
                   stamp_ns: int | None = None, leader: Leader | None = None) -> list[Sense]:
    """Every robot's sense message: its own detections (ideal), or its scan (lidar), and
    γ (the leader's message the world relays; None before it has one)."""
    stamp = now_ns() if stamp_ns is None else stamp_ns
    scanner = world.scenario.sensing.scanner
    none = np.zeros((0, 2))
    messages = []
    rows = detections.rows(len(world.q)) if ranges is None else []
    poses = np.column_stack((world.q, world.headings))   # one array for every robot's pose, a row each
    for i, pose in enumerate(poses):
        if ranges is None:
            points, scan = detections.points[rows[i]], None
        else:
            points = none
            scan = Scan(start=scanner.start, increment=scanner.increment, range_min=scanner.range_min,
                        range_max=scanner.range_max, ranges=ranges[i])
        messages.append(Sense(robot=i, tick=world.tick, time=world.time, dt=world.dt, pose=pose,
                              velocity=world.p[i], points=points, stamp_ns=stamp, scan=scan, leader=leader))
    return messages
