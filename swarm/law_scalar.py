"""The paper's law for ONE robot in Python floats: the scalar twin of swarm/law.py's `sakai`. Pure numpy.

(swarm/law_loop.py is another per-robot twin: the obviously-correct oracle, equal
to the batched law within a tolerance; this one is the fast path, equal to
it bit for bit.)

A robot process evaluates the law for itself alone, on a handful of
detected points; there numpy's cost per call (a few µs, cold) times the
few dozen array operations of `sakai` is the whole cost of its tick
(docs/benchmarks.md, "Runtime"). This module computes the same numbers
with Python floats, operation by operation in the order swarm/law.py
writes them, so that it gives the same bits:

* ``+ - * / sqrt`` are correctly rounded in IEEE 754 double, in Python as
  in numpy, so the same expression in the same order is the same number;
* the functions that are not (``hypot``, ``cos``) are numpy's own ufuncs on
  both paths: one call per tick over every value needed, elementwise, so
  each value is what the vectorized law computes for it;
* the per-robot sum runs in detection order from 0.0, as ``np.bincount`` does.

swarm/law.py stays the reference (the engine runs it for every robot);
tests/test_law_scalar.py checks this twin against it bit for bit over
random inputs. Shapes: q, p, q_gamma, p_gamma are (x, y) pairs, world
frame, m and m/s; points (P, 2) m, world frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence

import numpy as np

from swarm.law import LawParams
from swarm.limits_scalar import WELL_WITHIN

# (x, y): a position (m) or a velocity (m/s), world frame
Pair = Sequence[float]


def _sigma(x: float, eps1: float, eps2: float) -> float:
    """Eq. (8) of a length x (m), as swarm/law.py's sigma_norm_scalar writes it."""
    return (math.sqrt(eps2 * eps2 + eps1 * x * x) - eps2) / eps1


def sakai_scalar(q: Pair, p: Pair, q_gamma: Pair, p_gamma: Pair, points: np.ndarray, params: LawParams,
              projection: bool = False) -> tuple[float, float]:
    """Eq. (17)-(18): u_i (m/s²) of one robot at q with velocity p that detects points (P, 2),
    the same bits as ``sakai(q[None], p[None], q_gamma, p_gamma, zeros(P), points, params, projection)[0]``."""
    qx, qy = q
    px, py = p
    ux = uy = 0.0
    if len(points):
        eps1, eps2, h = params.eps1, params.eps2, params.h
        # points - q[owner] and its np.hypot, as law.py computes them (one numpy call)
        pairs = points.tolist()
        dxs = [x - qx for x, _ in pairs]
        dys = [y - qy for _, y in pairs]
        dists = np.hypot(dxs, dys).tolist()
        d_sigma = _sigma(params.d, eps1, eps2)
        r_sigma = _sigma(params.r, eps1, eps2)
        tx, ty = (-px, -py) if projection else (p_gamma[0] - px, p_gamma[1] - py)
        rows = []
        ramps: list[float] = []   # cos arguments of the bumps in their ramp, evaluated in one call
        for dx, dy, dist in zip(dxs, dys, dists, strict=True):
            root = math.sqrt(eps2 * eps2 + eps1 * dist * dist)
            z = (root - eps2) / eps1
            bumps = (z / d_sigma, z / r_sigma)
            for x in bumps:
                if h <= x <= 1.0:
                    ramps.append(math.pi * (x - h) / (1.0 - h))
            rows.append((dx, dy, dist, root, z, bumps))
        cosines: Iterator[float] = iter(np.cos(ramps).tolist() if ramps else ())
        c1, c2, eps0, r = params.c1_beta, params.c2_beta, params.eps0, params.r
        for dx, dy, dist, root, z, (x_d, x_r) in rows:
            rho_d = _bump(x_d, h, cosines)
            rho_r = _bump(x_r, h, cosines)
            if dist > 0.0:
                sx, sy = -dx / dist, -dy / dist
            else:
                sx = sy = 0.0
            if dist < r:
                push = c1 * rho_d * (-1.0 / (z + eps0)) / root
                along = c2 * rho_r * (sx * tx + sy * ty)
            else:
                push = along = 0.0
            ux += push * dx + along * sx
            uy += push * dy + along * sy
    # eq. (14), u_gamma, as law.py's gamma_term and mu write it
    zx, zy = qx - q_gamma[0], qy - q_gamma[1]
    scale = math.sqrt(1.0 + (zx * zx + zy * zy))
    gx = -params.c1_gamma * (zx / scale) - params.c2_gamma * (px - p_gamma[0])
    gy = -params.c1_gamma * (zy / scale) - params.c2_gamma * (py - p_gamma[1])
    return ux + gx, uy + gy


def _bump(x: float, h: float, cosines: Iterator[float]) -> float:
    """Eq. (11): rho_h(x), taking the next cosine of the ramp from the iterator when x is in it."""
    if x < h:
        value = 1.0
    elif x <= 1.0:
        value = 0.5 * (1.0 + next(cosines))
    else:
        value = 0.0
    return value if x >= 0.0 else 0.0


def integrate_scalar(p: Pair, u: Pair, dt: float, max_speed: float) -> tuple[float, float]:
    """p + u dt (m/s), a u that is not finite taken as 0, scaled down to max_speed where
    faster (one not finite becomes rest): swarm/step.py's _integrate with
    swarm/limits.py's clamp_speed, for one robot, bit for bit."""
    ux, uy = (c if math.isfinite(c) else 0.0 for c in u)
    vx, vy = p[0] + ux * dt, p[1] + uy * dt
    # Well within max_speed by the squared norm (its rounding and hypot's are far below
    # this margin), |v| <= max_speed without numpy's call: the velocity is kept as is.
    if vx * vx + vy * vy <= max_speed * max_speed * WELL_WITHIN:
        return vx, vy
    speed = float(np.hypot(vx, vy))
    if speed <= max_speed:
        return vx, vy
    if not math.isfinite(speed):
        return 0.0, 0.0
    scale = max_speed / speed
    return vx * scale, vy * scale


def sakai_projection_scalar(q: Pair, p: Pair, q_gamma: Pair, p_gamma: Pair, points: np.ndarray,
                         params: LawParams) -> tuple[float, float]:
    """sakai_scalar with the beta velocity of eq. (12)."""
    return sakai_scalar(q, p, q_gamma, p_gamma, points, params, projection=True)


ScalarControl = Callable[[Pair, Pair, Pair, Pair, np.ndarray, LawParams], tuple[float, float]]

# The scalar twin of each law of swarm/laws.py's LAWS that has one, by the same name; a
# robot runs a law without one on the vectorized path (swarm/step.py's single_step).
SCALAR_LAWS: dict[str, ScalarControl] = {
    "sakai": sakai_scalar,
    "sakai-projection": sakai_projection_scalar,
}
