"""Synthetic laser scans from one snapshot of the world. Pure numpy.

Every robot's scanner sits at its body centre, world frame. Beam k of a
scanner with heading phi points at phi + start + k * increment (rad). A beam
returns the distance (m) to the first disk or segment it meets, clipped to
[range_min, range_max]; a beam that meets nothing returns range_max.

Cost grows with what a robot can see: only objects within range_max are
considered (KD-tree for robots, bounding circles for obstacles), and of each
only the beams inside the angle it subtends are cast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# A beam leaving from inside a body would hit it at t <= 0; those are ignored,
# so a robot does not see itself and a scanner inside an obstacle sees out.
MIN_HIT = 1e-12


@dataclass(frozen=True)
class Scanner:
    """start, increment in rad (robot frame); ranges in m."""

    beams: int
    start: float
    increment: float
    range_min: float
    range_max: float

    @property
    def full_circle(self) -> bool:
        return abs(self.beams * self.increment - 2.0 * np.pi) < 1e-9


@dataclass(frozen=True)
class Shapes:
    """Everything a beam can hit: disks (C, 2) + radii (C,) and segments a (S, 2) -> b (S, 2).

    A scanner's own body is left out when the pairs are built, not here.
    """

    disk_center: np.ndarray
    disk_radius: np.ndarray
    seg_a: np.ndarray
    seg_b: np.ndarray


def _wrap_pi(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _beam_candidates(pair_angle: np.ndarray, half_width: np.ndarray, heading: np.ndarray,
                     scanner: Scanner) -> tuple[np.ndarray, np.ndarray]:
    """(pair index, beam index) of every beam that may hit each pair's shape.

    pair_angle (P,) direction of the shape's centre of view, half_width (P,)
    half the angle it subtends, heading (P,) of the scanning robot, all rad.
    """
    centre = heading + scanner.start + 0.5 * (scanner.beams - 1) * scanner.increment
    rel = _wrap_pi(pair_angle - centre)
    half = np.ceil(half_width / scanner.increment).astype(np.int64) + 1
    if scanner.full_circle:  # more than half the beams on each side would only repeat beams
        half = np.minimum(half, scanner.beams // 2 + 1)
        turns: tuple[float, ...] = (0.0,)
    else:  # a window near the back may reach the field of view from either side
        turns = (-2.0 * np.pi, 0.0, 2.0 * np.pi)
    pairs, beams = [], []
    for turn in turns:
        k_mid = np.round((rel + turn) / scanner.increment + 0.5 * (scanner.beams - 1)).astype(np.int64)
        counts = 2 * half + 1
        pair = np.repeat(np.arange(len(pair_angle)), counts)
        offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts) - np.repeat(half, counts)
        beam = np.repeat(k_mid, counts) + offsets
        if scanner.full_circle:
            beam %= scanner.beams   # a beam listed twice for one shape is harmless: the minimum is kept
        else:
            keep = (beam >= 0) & (beam < scanner.beams)
            pair, beam = pair[keep], beam[keep]
        pairs.append(pair)
        beams.append(beam)
    pair, beam = np.concatenate(pairs), np.concatenate(beams)
    return pair, beam


def cast(origins: np.ndarray, headings: np.ndarray, scanner: Scanner, shapes: Shapes,
         disk_pairs: tuple[np.ndarray, np.ndarray], seg_pairs: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Ranges (N, beams) in m for scanners at origins (N, 2) with headings (N,).

    disk_pairs / seg_pairs: (scanner index, shape index) of the shapes each
    scanner may see (culled by range beforehand).
    """
    n = len(origins)
    best = np.full(n * scanner.beams, np.inf)

    robot, disk = disk_pairs
    if len(robot):
        offset = shapes.disk_center[disk] - origins[robot]
        dist = np.hypot(offset[:, 0], offset[:, 1])
        radius = shapes.disk_radius[disk]
        half = np.arcsin(np.clip(radius / np.maximum(dist, 1e-300), 0.0, 1.0))
        half = np.where(dist <= radius, np.pi, half)   # inside: every direction
        p, k = _beam_candidates(np.arctan2(offset[:, 1], offset[:, 0]), half, headings[robot], scanner)
        angle = headings[robot[p]] + scanner.start + k * scanner.increment
        dx, dy = np.cos(angle), np.sin(angle)
        ox, oy = offset[p, 0], offset[p, 1]
        b = dx * ox + dy * oy                       # projection of the centre on the beam
        c = ox * ox + oy * oy - radius[p] ** 2
        disc = b * b - c
        root = np.sqrt(np.maximum(disc, 0.0))
        t = np.where(b - root > MIN_HIT, b - root, b + root)
        t = np.where((disc >= 0.0) & (t > MIN_HIT), t, np.inf)
        np.minimum.at(best, robot[p] * scanner.beams + k, t)

    robot, seg = seg_pairs
    if len(robot):
        a = shapes.seg_a[seg] - origins[robot]
        e = shapes.seg_b[seg] - shapes.seg_a[seg]
        end = a + e
        ang_a, ang_b = np.arctan2(a[:, 1], a[:, 0]), np.arctan2(end[:, 1], end[:, 0])
        span = _wrap_pi(ang_b - ang_a)
        p, k = _beam_candidates(ang_a + 0.5 * span, 0.5 * np.abs(span), headings[robot], scanner)
        angle = headings[robot[p]] + scanner.start + k * scanner.increment
        dx, dy = np.cos(angle), np.sin(angle)
        ax, ay, ex, ey = a[p, 0], a[p, 1], e[p, 0], e[p, 1]
        denom = dx * ey - dy * ex
        safe = np.where(denom != 0.0, denom, 1.0)
        t = (ax * ey - ay * ex) / safe              # along the beam
        s = (ax * dy - ay * dx) / safe              # along the segment
        t = np.where((denom != 0.0) & (s >= 0.0) & (s <= 1.0) & (t > MIN_HIT), t, np.inf)
        # A segment along the beam itself is hit at its nearer end (when all of it is ahead):
        # the formula above divides by zero there.
        along = (denom == 0.0) & (ax * dy - ay * dx == 0.0)
        if along.any():
            near = np.minimum(ax * dx + ay * dy, (ax + ex) * dx + (ay + ey) * dy)
            t = np.where(along & (near > MIN_HIT), near, t)
        np.minimum.at(best, robot[p] * scanner.beams + k, t)

    ranges = best.reshape(n, scanner.beams)
    return np.where(np.isfinite(ranges), np.clip(ranges, scanner.range_min, scanner.range_max),
                    scanner.range_max)
