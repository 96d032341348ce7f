"""The in-process engine (`swarm sim`): every robot's law in one process, vectorised.

It is the oracle for the distributed runtime and the engine for experiments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from swarm import law
from swarm.gamma import leader_state
from swarm.hamiltonian import hamiltonian
from swarm.kinematics import wheel_command
from swarm.perception import beta_points
from world.model import WorldModel
from world.scenario import Scenario
from world.sensing import Detections


@dataclass
class RunResult:
    """Arrays of design.md section 6 (row 0 = initial state) and the metrics."""

    t: np.ndarray
    q: np.ndarray
    p: np.ndarray
    q_gamma: np.ndarray
    p_gamma: np.ndarray
    metrics: dict
    hamiltonian: np.ndarray | None = None

    def save(self, path: str) -> None:
        np.savez_compressed(path, t=self.t, q=self.q, p=self.p, q_gamma=self.q_gamma,
                            p_gamma=self.p_gamma)


def control(scenario: Scenario, q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray,
            p_gamma: np.ndarray, det: Detections) -> np.ndarray:
    """u (N, 2) of every robot under the scenario's law."""
    name, gains = scenario.controller.law, scenario.controller.gains
    if name == "olfati-saber":
        n = len(q)
        robot = det.obj < n
        return law.olfati_saber(q, p, q_gamma, p_gamma, det.owner[robot], det.obj[robot],
                                det.owner[~robot], det.points[~robot], gains)
    return law.sakai(q, p, q_gamma, p_gamma, det.owner, det.points, gains,
                     projection=name == "sakai-projection")


def perceive(scenario: Scenario, centres: np.ndarray, headings: np.ndarray, q: np.ndarray,
             ranges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lidar sensing: every robot's beta points from its own scan, flat (owner, points).

    Scanners sit at the body centres (N, 2) with headings (N,); the closest
    point of each group is taken to the controlled points q (N, 2). Each
    robot's points come from swarm.perception.beta_points, the very call a
    robot process makes on the scan it receives.
    """
    sensing, r = scenario.sensing, scenario.controller.gains.r
    scanner = sensing.scanner
    per_robot = [beta_points(np.array([centres[i, 0], centres[i, 1], headings[i]]), q[i], scanner.start,
                             scanner.increment,
                             ranges[i], scanner.range_max, sensing.cluster_threshold, r, scanner.full_circle)
                 for i in range(len(q))]
    owner = np.repeat(np.arange(len(q)), [len(p) for p in per_robot])
    return owner, np.concatenate(per_robot).reshape(-1, 2)


def hamiltonian_of(scenario: Scenario, q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray,
                   p_gamma: np.ndarray, det: Detections) -> float:
    robot = det.obj < len(q)
    return hamiltonian(q, p, q_gamma, p_gamma, det.owner[robot], det.points[robot],
                       det.owner[~robot], det.points[~robot], scenario.controller.gains)


def simulate(scenario: Scenario, on_tick: Callable[[int, WorldModel], None] | None = None,
             record_hamiltonian: bool = False, recorder=None) -> RunResult:
    """Run the scenario to its end; on_tick(k, world) is called after each step.

    recorder.tick(k, world, q_gamma, p_gamma, detections, p_next, ranges)
    sees every tick as the world server would publish it (p_next is None at
    the end; ranges is None with ideal sensing).
    """
    world = WorldModel(scenario)
    ticks, dt, n = scenario.world.ticks, scenario.world.dt, len(world.q)
    q_out = np.empty((ticks + 1, n, 2))
    p_out = np.empty((ticks + 1, n, 2))
    qg_out = np.empty((ticks + 1, 2))
    pg_out = np.empty((ticks + 1, 2))
    h_out = np.empty(ticks + 1) if record_hamiltonian else None
    p_robot = world.p.copy()
    for k in range(ticks + 1):
        q_gamma, p_gamma = leader_state(scenario.leader, k * dt)
        q_out[k], p_out[k], qg_out[k], pg_out[k] = world.q, world.p, q_gamma, p_gamma
        det = world.sense()
        world.observe(det)
        ranges = world.scan() if world.lidar is not None else None
        if h_out is not None:
            h_out[k] = hamiltonian_of(scenario, world.q, world.p, q_gamma, p_gamma, det)
        if k == ticks:
            if recorder is not None:
                recorder.tick(k, world, q_gamma, p_gamma, det, None, ranges)
            break
        # Robot half of the semi-implicit Euler step: p <- p + u dt.
        if ranges is not None:
            q_ctrl = world.control_points()
            owner, points = perceive(scenario, world.q, world.headings, q_ctrl, ranges)
            u = law.sakai(q_ctrl, p_robot, q_gamma, p_gamma, owner, points, scenario.controller.gains,
                          projection=scenario.controller.law == "sakai-projection")
        else:
            u = control(scenario, world.q, p_robot, q_gamma, p_gamma, det)
        p_robot = p_robot + u * dt
        command = (wheel_command(p_robot, world.heading, scenario.robots.offset) if world.unicycle
                   else p_robot)
        if recorder is not None:
            recorder.tick(k, world, q_gamma, p_gamma, det, command, ranges)
        world.step(command)
        if on_tick is not None:
            on_tick(k + 1, world)
    metrics = world.summary(qg_out[-1], pg_out[-1])
    if recorder is not None:
        recorder.finished(metrics)
    return RunResult(t=np.arange(ticks + 1) * dt, q=q_out, p=p_out, q_gamma=qg_out,
                     p_gamma=pg_out, metrics=metrics, hamiltonian=h_out)
