"""Physical limits of a run: the fastest a robot may move and the world's extent. Pure numpy.

Every number that crosses the network is bounded by these before it moves
anything: the world clamps commands to max_speed and keeps every robot
within bounds; robots clamp their own velocity and drop a leader or sense
message that lies outside the world (docs/contract.md, "Limits").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# A tick more than this many ahead of the last one is not believed at once: a
# forged tick of 2^63 would make every real one stale (robots: a sense message's,
# a relayed γ's against its sense; the world: the leader's against its own).
MAX_TICK_JUMP = 100
# A squared speed below max_speed^2 times this is below max_speed whatever the last
# bits of x^2 + y^2 and of hypot (each within a few 1e-16 relative).
WELL_WITHIN = 1.0 - 1e-9
# A velocity with both components within max_speed times this is below max_speed
# (|v| <= sqrt(2) max(|x|, |y|)), with the same margin for the last bits.
COMPONENTS_WITHIN = WELL_WITHIN / math.sqrt(2.0)


@dataclass(frozen=True)
class Limits:
    """max_speed (m/s): of a robot's controlled point; bounds (m): [[xmin, ymin],
    [xmax, ymax]] of the world, world frame."""

    max_speed: float = 1.0
    bounds: tuple[tuple[float, float], tuple[float, float]] = ((-1e4, -1e4), (1e4, 1e4))


def clamp_speed(v: np.ndarray, max_speed: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocities (N, 2) m/s scaled down to max_speed where faster, and which were (N,);
    one that is not finite becomes 0. A velocity within the limit is returned bit for bit."""
    # every robot well within max_speed by its components (two reductions; a NaN is not within):
    # no hypot needed
    bound = max_speed * COMPONENTS_WITHIN
    if v.size == 0 or (v.max() <= bound and v.min() >= -bound):
        return v, np.zeros(len(v), dtype=bool)
    speed = np.hypot(v[:, 0], v[:, 1])
    fast = ~(speed <= max_speed)          # NaN and infinity count as too fast
    if not fast.any():
        return v, fast
    finite = np.isfinite(speed)
    scale = np.where(finite, max_speed / np.where(fast & finite, speed, 1.0), 0.0)
    # a velocity that is not a number has no direction to keep: it becomes rest
    return np.where(fast[:, None], np.where(finite[:, None], v * scale[:, None], 0.0), v), fast


def clip_to_bounds(q: np.ndarray, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 2) m moved onto the world's edge where outside, and which were (N,)."""
    (x0, y0), (x1, y1) = limits.bounds
    # the common case: every coordinate within the box's tightest side (two reductions; a NaN is not)
    if q.size == 0 or (q.min() >= max(x0, y0) and q.max() <= min(x1, y1)) or within(q, limits):
        return q, np.zeros(len(q), dtype=bool)
    low, high = np.array(limits.bounds[0]), np.array(limits.bounds[1])
    outside = np.any((q < low) | (q > high), axis=1)
    if not outside.any():
        return q, outside
    return np.clip(q, low, high), outside


def within(points: np.ndarray, limits: Limits) -> bool:
    """Whether every point (..., 2) m lies within the world's bounds (a NaN does not).
    Four reductions and four float comparisons: a robot checks every message it
    gets, and on a few points numpy's per-call cost is the whole cost. A column's
    min and max, not min(axis=0) of both: ten times faster on (N, 2)."""
    if points.size == 0:
        return True
    (x0, y0), (x1, y1) = limits.bounds
    flat = points.reshape(-1, 2)
    x, y = flat[:, 0], flat[:, 1]
    return bool(x.min() >= x0 and y.min() >= y0 and x.max() <= x1 and y.max() <= y1)


def leader_problem(limits: Limits, q: np.ndarray, p: np.ndarray) -> str | None:
    """Why a gamma agent at q (2,) m with velocity p (2,) m/s must be dropped, or None."""
    if not within(q, limits):
        return "out of bounds"
    if float(np.hypot(p[0], p[1])) > limits.max_speed:
        return "too fast"
    return None


def sense_problem(limits: Limits, pose: np.ndarray, points: np.ndarray) -> str | None:
    """Why a sense message with this pose (3,) and these points (K, 2) must be dropped, or None."""
    return None if within(pose[:2], limits) and within(points, limits) else "out of bounds"
