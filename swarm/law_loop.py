"""Per-robot loop twin of swarm.law: scalar math, one point at a time.

Slow and obviously correct; the oracle the batched law is tested against.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from swarm.law import LawParams
from swarm.olfati_saber import OS_A, OS_B, OS_H_ALPHA, OS_H_BETA

Vec = tuple[float, float]


def _sigma(x: float, eps1: float, eps2: float) -> float:
    return (math.sqrt(eps2 * eps2 + eps1 * x * x) - eps2) / eps1


def _bump(z: float, h: float) -> float:
    if 0.0 <= z < h:
        return 1.0
    if h <= z <= 1.0:
        return 0.5 * (1.0 + math.cos(math.pi * (z - h) / (1.0 - h)))
    return 0.0


def _gamma(q: Vec, p: Vec, q_gamma: Vec, p_gamma: Vec, prm: LawParams) -> Vec:
    ex, ey = q[0] - q_gamma[0], q[1] - q_gamma[1]
    k = 1.0 / math.sqrt(1.0 + ex * ex + ey * ey)
    return (-prm.c1_gamma * ex * k - prm.c2_gamma * (p[0] - p_gamma[0]),
            -prm.c1_gamma * ey * k - prm.c2_gamma * (p[1] - p_gamma[1]))


def _within_r(q: Vec, point: Vec, prm: LawParams) -> tuple[float, float, float, float, float] | None:
    """Offset (dx, dy), distance, sigma-norm z and sqrt(eps2^2 + eps1 dist^2) of a
    point closer than r to q, or None if it is not."""
    dx, dy = point[0] - q[0], point[1] - q[1]
    dist = math.hypot(dx, dy)
    if not dist < prm.r:
        return None
    return dx, dy, dist, _sigma(dist, prm.eps1, prm.eps2), math.sqrt(prm.eps2 ** 2 + prm.eps1 * dist * dist)


def sakai_one(q: Vec, p: Vec, q_gamma: Vec, p_gamma: Vec, points: Sequence[Vec],
              prm: LawParams, projection: bool = False) -> Vec:
    """u_i of eq. (17)-(18) for one robot at q with velocity p."""
    d_sigma = _sigma(prm.d, prm.eps1, prm.eps2)
    r_sigma = _sigma(prm.r, prm.eps1, prm.eps2)
    ux, uy = 0.0, 0.0
    for qx, qy in points:
        near = _within_r(q, (qx, qy), prm)
        if near is None:
            continue
        dx, dy, dist, z, scale = near
        phi = _bump(z / d_sigma, prm.h) * (-1.0 / (z + prm.eps0))
        ux += prm.c1_beta * phi * dx / scale
        uy += prm.c1_beta * phi * dy / scale
        sx, sy = (-dx / dist, -dy / dist) if dist > 0.0 else (0.0, 0.0)
        sp = sx * p[0] + sy * p[1]
        hx, hy = p[0] - sx * sp, p[1] - sy * sp
        if not projection:
            sg = sx * p_gamma[0] + sy * p_gamma[1]
            hx, hy = hx + sx * sg, hy + sy * sg
        a = _bump(z / r_sigma, prm.h)
        ux += prm.c2_beta * a * (hx - p[0])
        uy += prm.c2_beta * a * (hy - p[1])
    gx, gy = _gamma(q, p, q_gamma, p_gamma, prm)
    return ux + gx, uy + gy


def olfati_saber_one(q: Vec, p: Vec, q_gamma: Vec, p_gamma: Vec,
                     neighbours: Sequence[tuple[Vec, Vec]], obstacle_points: Sequence[Vec],
                     prm: LawParams) -> Vec:
    """u_i of ref. [12] Sec. III for one robot; neighbours are (q_j, p_j) pairs."""
    d_sigma = _sigma(prm.d, prm.eps1, prm.eps2)
    r_sigma = _sigma(prm.r, prm.eps1, prm.eps2)
    c = abs(OS_A - OS_B) / math.sqrt(4.0 * OS_A * OS_B)
    ux, uy = 0.0, 0.0
    for (qx, qy), (px, py) in neighbours:
        near = _within_r(q, (qx, qy), prm)
        if near is None:
            continue
        dx, dy, dist, z, scale = near
        x = z - d_sigma + c
        action = 0.5 * ((OS_A + OS_B) * x / math.sqrt(1.0 + x * x) + (OS_A - OS_B))
        phi = _bump(z / r_sigma, OS_H_ALPHA) * action
        a = _bump(z / r_sigma, OS_H_ALPHA)
        ux += prm.c1_beta * phi * dx / scale + prm.c2_beta * a * (px - p[0])
        uy += prm.c1_beta * phi * dy / scale + prm.c2_beta * a * (py - p[1])
    for qx, qy in obstacle_points:
        near = _within_r(q, (qx, qy), prm)
        if near is None:
            continue
        dx, dy, dist, z, scale = near
        x = z - d_sigma
        phi = _bump(z / d_sigma, OS_H_BETA) * (x / math.sqrt(1.0 + x * x) - 1.0)
        sx, sy = (-dx / dist, -dy / dist) if dist > 0.0 else (0.0, 0.0)
        sp = sx * p[0] + sy * p[1]
        b = _bump(z / d_sigma, OS_H_BETA)
        ux += prm.c1_beta * phi * dx / scale + prm.c2_beta * b * (-sx * sp)
        uy += prm.c1_beta * phi * dy / scale + prm.c2_beta * b * (-sy * sp)
    gx, gy = _gamma(q, p, q_gamma, p_gamma, prm)
    return ux + gx, uy + gy
