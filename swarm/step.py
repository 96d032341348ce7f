"""The robot's half of a tick, batched over robots. Pure numpy.

The in-process engine calls these once for every robot; a robot process
calls `single_step` on its own sense message, which runs the law's scalar
twin (swarm/law_scalar.py: the same operations in the same order, so the
same bits) where the law has one and these with N = 1 where not. That is
why a lockstep run of robot processes equals `swarm sim` to the last bit
(per-robot sums keep their order, see swarm/law.py).

One tick of a robot: find its closest points (given, or from its own laser
scan), run its law, integrate its own velocity p <- p + u dt, and turn p into
the command its drive takes (p itself, or the unicycle's wheels, eq. 32).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm.drive import Drive, Point, make_drive
from swarm.escape import EscapeParams, EscapeState, escape_input
from swarm.law import LawParams
from swarm.law_scalar import SCALAR_LAWS, Pair, integrate_scalar
from swarm.laws import LAWS, Seen
from swarm.limits import Limits, clamp_speed
from swarm.perception import beta_points


@dataclass(frozen=True)
class RobotSpec:
    """What a robot knows of itself, from its scenario: its law and gains
    ([controller]), its drive (robots.model, robots.offset in m) and how it
    groups a scan (sensing.cluster_threshold, m); the run's physical limits
    (robots.max_speed, world.bounds). ``drive`` is the model's class
    (swarm/drive.py), built from model and offset."""

    law: str
    gains: LawParams
    model: str = Point.name
    offset: float = 0.1
    cluster_threshold: float = 0.05
    limits: Limits = Limits()
    escape: EscapeParams = EscapeParams()
    drive: Drive = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # built once: a robot process asks it for its control point and command every tick
        object.__setattr__(self, "drive", make_drive(self.model, self.offset))


def control_points(spec: RobotSpec, centres: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """q_i (N, 2) m: the point each robot's law controls, of body centres (N, 2) m with
    headings (N,) rad (the centre itself, or the unicycle's offset point, eq. 31)."""
    return spec.drive.control_points(centres, headings)


def seen_in_scans(spec: RobotSpec, centres: np.ndarray, headings: np.ndarray, q: np.ndarray, start: float,
                  increment: float, range_max: float, full_circle: bool, ranges: np.ndarray) -> Seen:
    """Each robot's beta points from its own scan (N, beams) float32 m, taken by a
    scanner at its body centre (N, 2) with heading (N,) rad; closest to q (N, 2)."""
    per_robot = [beta_points(np.array([centres[i, 0], centres[i, 1], headings[i]]), q[i], start, increment,
                             ranges[i], range_max, spec.cluster_threshold, spec.gains.r, full_circle)
                 for i in range(len(q))]
    owner = np.repeat(np.arange(len(q)), [len(points) for points in per_robot])
    return Seen(owner=owner, points=np.concatenate(per_robot).reshape(-1, 2))


def half_step(spec: RobotSpec, q: np.ndarray, headings: np.ndarray, p: np.ndarray, q_gamma: np.ndarray,
              p_gamma: np.ndarray, seen: Seen, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The robots' new velocities p + u dt (N, 2) m/s and the commands (N, 2) they send.

    q (N, 2) m: control points; headings (N,) rad; p (N, 2) m/s: each
    robot's own velocity; q_gamma, p_gamma (2,) or (N, 2): the gamma agent.
    """
    return _integrate(spec, LAWS[spec.law].control(q, p, q_gamma, p_gamma, seen, spec.gains), headings, p, dt)


def escaping_step(spec: RobotSpec, state: EscapeState, q: np.ndarray, headings: np.ndarray, p: np.ndarray,
                  q_gamma: np.ndarray, p_gamma: np.ndarray, seen: Seen,
                  dt: float) -> tuple[np.ndarray, np.ndarray, EscapeState]:
    """half_step with the escape layer (swarm/escape.py) added to the law's u:
    the new velocities, the commands and the robots' next escape state."""
    u = LAWS[spec.law].control(q, p, q_gamma, p_gamma, seen, spec.gains)
    extra, state = escape_input(spec.escape, spec.gains, state, q, q_gamma, p_gamma, seen.owner, seen.points)
    p_next, command = _integrate(spec, u + extra, headings, p, dt)
    return p_next, command, state


def _integrate(spec: RobotSpec, u: np.ndarray, headings: np.ndarray, p: np.ndarray,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
    # never integrate what is not a number; never go faster than the run allows
    if not np.isfinite(u).all():
        u = np.where(np.isfinite(u), u, 0.0)
    p_next, _ = clamp_speed(p + u * dt, spec.limits.max_speed)
    return p_next, spec.drive.command(p_next, headings)


def single_step(spec: RobotSpec, state: EscapeState | None, q: np.ndarray, headings: np.ndarray, p: np.ndarray,
                q_gamma: np.ndarray, p_gamma: np.ndarray, seen: Seen,
                dt: float) -> tuple[np.ndarray, np.ndarray, EscapeState | None]:
    """half_step (state None) or escaping_step for one robot (N = 1): its new velocity (1, 2) m/s,
    its command (1, 2) and its next escape state, bit for bit those functions' numbers.

    A law with a scalar twin runs as Python floats: for one robot with a few
    detected points numpy's per-call cost is most of the tick. The escape
    layer and the drive's command stay on the vectorized code, which adds
    nothing to the law's u but one sum per axis (the same sum as u + extra).
    """
    if spec.law not in SCALAR_LAWS:
        if state is None:
            return *half_step(spec, q, headings, p, q_gamma, p_gamma, seen, dt), None
        return escaping_step(spec, state, q, headings, p, q_gamma, p_gamma, seen, dt)
    extra = None
    if state is not None:
        escape, state = escape_input(spec.escape, spec.gains, state, q, q_gamma, p_gamma, seen.owner, seen.points)
        extra = escape[0].tolist()
    p_next = np.array([scalar_velocity(spec, q.tolist()[0], p.tolist()[0], q_gamma.tolist(), p_gamma.tolist(),
                                       seen.points, dt, extra)])
    return p_next, spec.drive.command(p_next, headings), state


def scalar_velocity(spec: RobotSpec, q: Pair, p: Pair, q_gamma: Pair, p_gamma: Pair, points: np.ndarray, dt: float,
                    extra: Pair | None = None) -> tuple[float, float]:
    """One robot's new velocity p + u dt (m/s) as Python floats, u its law's scalar twin
    (the law must have one) plus extra (the escape input) if given: single_step's
    arithmetic, which a robot on a point drive without escape calls directly
    (swarm/robot.py: no array is made for its control point, its detections or its
    command)."""
    ux, uy = SCALAR_LAWS[spec.law](q, p, q_gamma, p_gamma, points, spec.gains)
    if extra is not None:
        ux, uy = ux + extra[0], uy + extra[1]
    return integrate_scalar(p, (ux, uy), dt, spec.limits.max_speed)
