"""The world's truth: robot states, obstacles, sensing and the integration step.

Shared by the in-process engine and the world server, so both move robots
and sense in exactly the same way (design.md section 2).
"""

from __future__ import annotations

import numpy as np

from world.lidar import LidarWorld
from world.metrics import MetricsTracker
from world.obstacles import ObstacleArrays
from world.scenario import Scenario
from world.sensing import Detections, sense_ideal
from world.spawn import spawn_positions


class WorldModel:
    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.obstacles = ObstacleArrays.from_scenario(scenario.obstacles)
        rng = np.random.default_rng(scenario.world.seed)
        self.q = spawn_positions(scenario, self.obstacles, rng)
        self.p = np.zeros_like(self.q)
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
        """Heading (N,) of every robot's scanner, rad; point robots face +x."""
        return np.zeros(len(self.q))

    def scan(self) -> np.ndarray:
        """float32 laser ranges (N, beams) of the current state, m (lidar sensing)."""
        return self.lidar.scan(self.q, self.headings, self.tick)

    def observe(self, detections: Detections) -> None:
        """Feed the metrics with the current state; the initial state is excluded."""
        if self.tick > 0:
            self.metrics.observe(detections.owner, detections.obj, detections.distance,
                                 detections.inside)

    def step(self, velocity: np.ndarray) -> None:
        """Semi-implicit Euler, world half: q <- q + p dt with the commanded p (N, 2)."""
        self.p = velocity
        self.q = self.q + velocity * self.dt
        self.tick += 1
