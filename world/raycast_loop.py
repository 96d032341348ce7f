"""Per-ray loop twin of world.raycast: every beam against every shape, scalar math.

Slow and obviously correct: the oracle of the vectorised raycaster.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.world.raycast import MIN_HIT, Scanner, Shapes


def ray_disk(ox: float, oy: float, dx: float, dy: float, cx: float, cy: float, r: float) -> float:
    fx, fy = cx - ox, cy - oy
    b = dx * fx + dy * fy
    disc = b * b - (fx * fx + fy * fy - r * r)
    if disc < 0.0:
        return math.inf
    root = math.sqrt(disc)
    for t in (b - root, b + root):
        if t > MIN_HIT:
            return t
    return math.inf


def ray_segment(ox: float, oy: float, dx: float, dy: float, a: tuple[float, float], b: tuple[float, float]) -> float:
    ax, ay = a[0] - ox, a[1] - oy
    ex, ey = b[0] - a[0], b[1] - a[1]
    denom = dx * ey - dy * ex
    if denom == 0.0:
        if ax * dy - ay * dx != 0.0:
            return math.inf                     # parallel, beside the beam
        # along the beam: the segment's nearer end, if the whole segment is ahead
        ends = [ax * dx + ay * dy, (ax + ex) * dx + (ay + ey) * dy]
        return min(ends) if min(ends) > MIN_HIT else math.inf
    t = (ax * ey - ay * ex) / denom
    s = (ax * dy - ay * dx) / denom
    return t if 0.0 <= s <= 1.0 and t > MIN_HIT else math.inf


def cast_loop(origins: np.ndarray, headings: np.ndarray, scanner: Scanner, shapes: Shapes,
              own_disk: list[int | None]) -> np.ndarray:
    """Ranges (N, beams); own_disk[i] is the index of robot i's own disk (never hit)."""
    out = np.empty((len(origins), scanner.beams))
    for i, ((ox, oy), heading) in enumerate(zip(origins.tolist(), headings.tolist(), strict=True)):
        for k in range(scanner.beams):
            angle = heading + scanner.start + k * scanner.increment
            dx, dy = math.cos(angle), math.sin(angle)
            best = math.inf
            disks = zip(shapes.disk_center.tolist(), shapes.disk_radius.tolist(), strict=True)
            for j, ((cx, cy), r) in enumerate(disks):
                if j != own_disk[i]:
                    best = min(best, ray_disk(ox, oy, dx, dy, cx, cy, r))
            for a, b in zip(shapes.seg_a.tolist(), shapes.seg_b.tolist(), strict=True):
                best = min(best, ray_segment(ox, oy, dx, dy, a, b))
            out[i, k] = scanner.range_max if best == math.inf else min(max(best, scanner.range_min), scanner.range_max)
    return out
