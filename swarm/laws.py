"""The law registry: one line per control law a scenario's [controller].law can name.

Pure numpy. Every law has the same signature, ``control(q, p, q_gamma,
p_gamma, seen, gains) -> u (N, 2)``, and says what it needs: scenario
validation, the robot process, the engine, `swarm up` and `swarm
experiment --law` all read this table and nothing else. Adding a law is its
module and one line in LAWS.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm.law import LawParams, sakai
from swarm.olfati_saber import olfati_saber


@dataclass(frozen=True)
class Seen:
    """What every robot detected, as a flat list.

    owner (P,) int: the robot that detected the point; points (P, 2): the
    closest point q_hat of one object, world frame (m); robot (P,) int: the
    robot the point lies on, -1 for an obstacle. ``robot`` is the truth, so
    only the in-process engine with ideal sensing has it; robot processes
    and laser scans give None.
    """

    owner: np.ndarray
    points: np.ndarray
    robot: np.ndarray | None = None


Control = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Seen, LawParams], np.ndarray]


@dataclass(frozen=True)
class Law:
    name: str
    control: Control
    # Needs to know which detected points are robots, and their velocities.
    neighbour_velocities: bool
    # Can run in a robot process, on its own sense message only.
    robot_process: bool
    # Works with laser sensing (clusters of a scan, which carry no identity).
    lidar: bool
    summary: str


def _sakai(q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray, p_gamma: np.ndarray, seen: Seen,
           gains: LawParams) -> np.ndarray:
    return sakai(q, p, q_gamma, p_gamma, seen.owner, seen.points, gains)


def _sakai_projection(q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray, p_gamma: np.ndarray, seen: Seen,
                      gains: LawParams) -> np.ndarray:
    return sakai(q, p, q_gamma, p_gamma, seen.owner, seen.points, gains, projection=True)


def _olfati_saber(q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray, p_gamma: np.ndarray, seen: Seen,
                  gains: LawParams) -> np.ndarray:
    if seen.robot is None:
        raise ValueError("olfati-saber needs to know which detected points are robots")
    robot = seen.robot >= 0
    return olfati_saber(q, p, q_gamma, p_gamma, seen.owner[robot], seen.robot[robot],
                        seen.owner[~robot], seen.points[~robot], gains)


# **contract**: the names are those of the scenario format.
LAWS: dict[str, Law] = {law.name: law for law in (
    Law("sakai", _sakai, neighbour_velocities=False, robot_process=True, lidar=True,
        summary="the paper's law, eq. (14)-(18): every detected point is an obstacle, beta velocity eq. (15)"),
    Law("sakai-projection", _sakai_projection, neighbour_velocities=False, robot_process=True, lidar=True,
        summary="ablation: the paper's law with the beta velocity of eq. (12), which drops p_gamma"),
    Law("olfati-saber", _olfati_saber, neighbour_velocities=True, robot_process=False, lidar=False,
        summary="baseline, ref. [12]: tells robots from obstacles and uses neighbours' velocities"),
)}
