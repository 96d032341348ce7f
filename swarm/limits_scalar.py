"""The robot's checks of swarm/limits.py on a few numbers, in Python floats. Pure numpy.

A robot checks every sense and leader message it takes against the run's
limits; on a pose, a gamma agent and a handful of detected points numpy's
per-call cost is the whole cost (docs/benchmarks.md, "Runtime"). These
give the decisions of `sense_problem` and `leader_problem` (the same
comparisons, numpy's hypot for the speed), which stay the reference for
many points and are what tests/test_law_scalar.py compares these with.
"""

from __future__ import annotations

import numpy as np

from swarm.limits import WELL_WITHIN, Limits, leader_problem, sense_problem

# Beyond this many points a Python loop costs more than numpy's two reductions.
FEW_POINTS = 32


def _inside(points: list[tuple[float, float]] | list[list[float]], limits: Limits) -> bool:
    (x0, y0), (x1, y1) = limits.bounds
    for x, y in points:
        # written so that a NaN is outside, as in swarm/limits.py's `within`
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            return False
    return True


def sense_problem_few(limits: Limits, pose: np.ndarray, points: np.ndarray) -> str | None:
    """sense_problem for a pose (3,) and points (K, 2) m: why the message must be dropped, or None."""
    if len(points) > FEW_POINTS:
        return sense_problem(limits, pose, points)
    x, y, _ = pose.tolist()
    return None if _inside([(x, y), *points.tolist()], limits) else "out of bounds"


def leader_problem_few(limits: Limits, q: np.ndarray, p: np.ndarray) -> str | None:
    """leader_problem for a gamma agent at q (2,) m with velocity p (2,) m/s."""
    if q.shape != (2,) or p.shape != (2,):
        return leader_problem(limits, q, p)
    x, y = q.tolist()
    if not _inside([(x, y)], limits):
        return "out of bounds"
    px, py = p.tolist()
    if px * px + py * py <= limits.max_speed * limits.max_speed * WELL_WITHIN:
        return None   # far from the limit: no need of hypot's last bit
    return "too fast" if float(np.hypot(px, py)) > limits.max_speed else None
