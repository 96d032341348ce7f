"""The world's truth: robot states, obstacles, sensing and the integration step.

Shared by the in-process engine and the world server, so both move robots
and sense in exactly the same way (docs/contract.md, "Time").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.drive import make_drive
from swarm.limits import clip_to_bounds
from swarm.world.lidar import LidarWorld
from swarm.world.metrics import MetricsTracker
from swarm.world.obstacles import ObstacleArrays
from swarm.world.scenario import Scenario
from swarm.world.sensing import Detections, sense_ideal
from swarm.world.spawn import spawn_positions


@dataclass(frozen=True)
class Snapshot:
    """What the world knows of one state: the true closest points (what ideal
    sensing gives and the metrics use) and, with lidar sensing, every robot's
    float32 scan (N, beams) in m."""

    tick: int
    detections: Detections
    ranges: np.ndarray | None


class WorldModel:
    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.obstacles = ObstacleArrays.from_scenario(scenario.obstacles)
        rng = np.random.default_rng(scenario.world.seed)
        self.q = spawn_positions(scenario, self.obstacles, rng)
        self.p = np.zeros_like(self.q)
        robots = scenario.robots
        self.drive = make_drive(robots.model, robots.offset, robots.v_max, robots.omega_max)
        # headings drawn after the positions, from the same seeded generator
        self.heading = self.drive.initial_headings(rng, len(self.q))
        self.saturated = dict.fromkeys(self.drive.saturation, 0)   # robot-ticks clipped by the drive's limits
        self.limits = scenario.limits
        self.clamped = {"speed": 0, "bounds": 0}  # robot-ticks moved slower, or kept inside, than commanded
        self.tick = 0
        self.metrics = MetricsTracker(len(self.q), scenario.robots.radius)
        sensing = scenario.sensing
        self.lidar = (LidarWorld(self.obstacles, sensing.scanner, scenario.robots.radius, sensing.noise_std,
                                 scenario.world.seed) if sensing.mode == "lidar" else None)

    @property
    def dt(self) -> float:
        return self.scenario.world.dt

    @property
    def time(self) -> float:
        return self.tick * self.dt

    def sense(self) -> Detections:
        """The true closest points of the current state (one snapshot for every robot):
        what ideal sensing gives the robots, and what the metrics use in every mode."""
        return sense_ideal(self.q, self.scenario.robots.radius, self.obstacles,
                           self.scenario.controller.gains.r)

    @property
    def headings(self) -> np.ndarray:
        """Heading (N,) of every robot (and its scanner), rad; point robots face +x."""
        return self.heading

    def scan(self) -> np.ndarray:
        """float32 laser ranges (N, beams) of the current state, m (lidar sensing)."""
        assert self.lidar is not None, "scan() of a world with ideal sensing"
        return self.lidar.scan(self.q, self.headings, self.tick)

    def snapshot(self) -> Snapshot:
        """The world's half of a tick, before the robots act: sense every robot
        from the current state (one snapshot for all), feed the metrics, and
        cast the scans (lidar sensing)."""
        detections = self.sense()
        self.observe(detections)
        return Snapshot(self.tick, detections, self.scan() if self.lidar is not None else None)

    def observe(self, detections: Detections) -> None:
        """Feed the metrics with the current state; the initial state is excluded."""
        if self.tick > 0:
            self.metrics.observe(detections.owner, detections.obj, detections.distance,
                                 detections.inside)

    def step(self, command: np.ndarray) -> None:
        """Move every robot for one tick with its command (N, 2), as its drive
        moves (swarm/drive.py: point robots q <- q + p dt with p clamped to
        robots.max_speed; unicycles along the exact arc of their clipped (v,
        omega)). Nobody leaves world.bounds. Every clamp is counted
        (``clamped``, ``saturated``).
        """
        motion = self.drive.move(self.q, self.heading, command, self.dt, self.limits.max_speed)
        self.heading, self.p = motion.headings, motion.velocities
        self.clamped["speed"] += motion.speed_clamped
        for limit, hits in motion.saturated.items():
            self.saturated[limit] += hits
        self.q, outside = clip_to_bounds(motion.centres, self.limits)
        self.clamped["bounds"] += int(outside.sum())
        self.tick += 1

    def summary(self, q_gamma: np.ndarray, p_gamma: np.ndarray) -> dict:
        """The metrics object of the run so far (plus saturation counts for a drive with limits of its own)."""
        metrics = self.metrics.summary(self.q, self.p, q_gamma, p_gamma)
        if self.drive.saturation:
            metrics["saturation"] = dict(self.saturated)
        return metrics
