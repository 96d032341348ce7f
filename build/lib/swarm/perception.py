"""From a laser scan to beta agents (paper Sec. VII). Pure numpy.

scan (robot frame) -> points in the world frame via odometry -> groups of
consecutive returns closer than a threshold (0.05 m in the paper) -> the
closest point of each group within r. Every group is an object, robot or
obstacle alike: the robot never tells them apart.
"""

from __future__ import annotations

import numpy as np


def scan_points(pose: np.ndarray, start: float, increment: float, ranges: np.ndarray,
                range_max: float) -> np.ndarray:
    """World-frame points (K, 2) of the beams that hit (range < range_max), in beam order.

    pose (3,): scanner x, y (m) and heading (rad), world frame.
    """
    ranges = np.asarray(ranges, dtype=np.float64)
    k = np.nonzero(ranges < range_max)[0]
    angle = pose[2] + start + k * increment
    return np.stack([pose[0] + ranges[k] * np.cos(angle), pose[1] + ranges[k] * np.sin(angle)], axis=1)


def group_labels(points: np.ndarray, threshold: float, wrap: bool) -> np.ndarray:
    """Group id (K,) of each point: consecutive points closer than threshold (m) share one.

    wrap: the scan is a full circle, so the last and first points are neighbours too.
    """
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    step = np.hypot(*np.diff(points, axis=0).T)
    labels = np.concatenate([[0], np.cumsum(step >= threshold)])
    if wrap and labels[-1] > 0 and np.hypot(*(points[0] - points[-1])) < threshold:
        labels[labels == labels[-1]] = 0
    return labels


def closest_per_group(points: np.ndarray, labels: np.ndarray, q: np.ndarray, r: float) -> np.ndarray:
    """The closest point (G, 2) of each group to q (2,) if it is closer than r, in group order."""
    if len(points) == 0:
        return np.zeros((0, 2))
    dist = np.hypot(*(points - q).T)
    order = np.lexsort((dist, labels))               # by group, then by distance
    first = order[np.concatenate([[True], labels[order][1:] != labels[order][:-1]])]
    first = first[dist[first] < r]
    return points[first]


def beta_points(pose: np.ndarray, q: np.ndarray, start: float, increment: float, ranges: np.ndarray,
                range_max: float, threshold: float, r: float, full_circle: bool) -> np.ndarray:
    """The closest points q_hat_ij (G, 2), world frame, that the law uses for a robot at q."""
    points = scan_points(pose, start, increment, ranges, range_max)
    return closest_per_group(points, group_labels(points, threshold, full_circle), q, r)
