"""The in-process engine (`swarm sim`): every robot's law in one process, vectorised.

It is the oracle for the distributed runtime and the engine for experiments.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from swarm.escape import EscapeState
from swarm.gamma import leader_state
from swarm.hamiltonian import hamiltonian
from swarm.laws import LAWS, Seen
from swarm.step import control_points, escaping_step, half_step, seen_in_scans
from swarm.world.model import Snapshot, WorldModel
from swarm.world.scenario import Scenario, check_history
from swarm.world.sensing import Detections


@dataclass
class RunResult:
    """The arrays of `--out` (docs/contract.md; row 0 = the initial state) and the metrics."""

    t: np.ndarray
    q: np.ndarray
    p: np.ndarray
    q_gamma: np.ndarray
    p_gamma: np.ndarray
    metrics: dict
    hamiltonian: np.ndarray | None = None
    escape_ticks: np.ndarray | None = None    # (N,) ticks each robot spent escaping, if [escape] is on

    def save(self, path: str) -> None:
        np.savez_compressed(path, t=self.t, q=self.q, p=self.p, q_gamma=self.q_gamma,
                            p_gamma=self.p_gamma)


class Engine:
    """One in-process run, a tick at a time: the world's half (swarm.world.model)
    and every robot's half (swarm.step, the code each robot process runs)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.world = WorldModel(scenario)
        self.spec = scenario.robot_spec
        self.p = self.world.p.copy()  # each robot's own velocity p_i, which it integrates
        self.identifies = LAWS[self.spec.law].neighbour_velocities
        # every robot's own escape memory, the rows each robot process keeps for itself
        self.escape = (EscapeState.initial(len(self.p), self.spec.escape)
                       if self.spec.escape.enabled else None)

    def gamma(self) -> tuple[np.ndarray, np.ndarray]:
        return leader_state(self.scenario.leader, self.world.time)

    def seen(self, snapshot: Snapshot, q: np.ndarray) -> Seen:
        """What every robot detects: the true closest points (ideal sensing, with
        which points are robots), or the beta points of its own scan (lidar)."""
        if snapshot.ranges is None:
            det = snapshot.detections
            # which points are robots: the truth, given only to a law that needs it
            robot = np.where(det.obj < len(q), det.obj, -1) if self.identifies else None
            return Seen(det.owner, det.points, robot=robot)
        scanner = self.scenario.sensing.scanner
        return seen_in_scans(self.spec, self.world.q, self.world.headings, q, scanner.start, scanner.increment,
                             scanner.range_max, scanner.full_circle, snapshot.ranges)

    def act(self, snapshot: Snapshot, q_gamma: np.ndarray, p_gamma: np.ndarray) -> np.ndarray:
        """Every robot's half-step: their commands (N, 2) for this snapshot."""
        q = control_points(self.spec, self.world.q, self.world.headings)
        seen = self.seen(snapshot, q)
        if self.escape is None:
            self.p, command = half_step(self.spec, q, self.world.headings, self.p, q_gamma, p_gamma, seen,
                                        self.world.dt)
        else:
            self.p, command, self.escape = escaping_step(self.spec, self.escape, q, self.world.headings, self.p,
                                                         q_gamma, p_gamma, seen, self.world.dt)
        return command

    def step(self) -> None:
        """One whole tick: snapshot, every robot acts, the world moves."""
        q_gamma, p_gamma = self.gamma()
        self.world.step(self.act(self.world.snapshot(), q_gamma, p_gamma))


def hamiltonian_of(scenario: Scenario, q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray,
                   p_gamma: np.ndarray, det: Detections) -> float:
    robot = det.obj < len(q)
    return hamiltonian(q, p, q_gamma, p_gamma, det.owner[robot], det.points[robot],
                       det.owner[~robot], det.points[~robot], scenario.controller.gains)


class TickRecorder(Protocol):
    """What simulate() shows every tick and the end to (`swarm sim --record`'s SimRecorder)."""

    def tick(self, k: int, world: WorldModel, q_gamma: np.ndarray, p_gamma: np.ndarray, snapshot: Snapshot,
             command: np.ndarray | None) -> None: ...

    def finished(self, metrics: dict[str, Any]) -> None: ...


def simulate(scenario: Scenario, on_tick: Callable[[int, WorldModel], None] | None = None,
             record_hamiltonian: bool = False, recorder: TickRecorder | None = None) -> RunResult:
    """Run the scenario to its end; on_tick(k, world) is called after each step.

    recorder.tick(k, world, q_gamma, p_gamma, snapshot, command) sees every
    tick as the world server would publish it (command is None at the end).
    """
    check_history(scenario.world, scenario.robots.count, scenario.path)
    engine = Engine(scenario)
    world = engine.world
    ticks, dt, n = scenario.world.ticks, scenario.world.dt, len(world.q)
    q_out = np.empty((ticks + 1, n, 2))
    p_out = np.empty((ticks + 1, n, 2))
    qg_out = np.empty((ticks + 1, 2))
    pg_out = np.empty((ticks + 1, 2))
    h_out = np.empty(ticks + 1) if record_hamiltonian else None
    escaping = np.zeros(n, dtype=np.int64) if engine.escape is not None else None
    for k in range(ticks + 1):
        q_gamma, p_gamma = engine.gamma()
        q_out[k], p_out[k], qg_out[k], pg_out[k] = world.q, world.p, q_gamma, p_gamma
        snapshot = world.snapshot()
        if h_out is not None:
            h_out[k] = hamiltonian_of(scenario, world.q, world.p, q_gamma, p_gamma, snapshot.detections)
        command = engine.act(snapshot, q_gamma, p_gamma) if k < ticks else None
        if recorder is not None:
            recorder.tick(k, world, q_gamma, p_gamma, snapshot, command)
        if command is None:
            break
        world.step(command)
        if escaping is not None and engine.escape is not None:   # both or neither
            escaping += engine.escape.active
        if on_tick is not None:
            on_tick(k + 1, world)
    metrics = world.summary(qg_out[-1], pg_out[-1])
    if recorder is not None:
        recorder.finished(metrics)
    return RunResult(t=np.arange(ticks + 1) * dt, q=q_out, p=p_out, q_gamma=qg_out,
                     p_gamma=pg_out, metrics=metrics, hamiltonian=h_out, escape_ticks=escaping)
