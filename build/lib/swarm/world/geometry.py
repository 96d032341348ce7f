"""Closest points from robots to objects. Pure numpy, world frame, metres.

Objects are convex: disks (other robots' bodies, circle obstacles; radius 0
is a point), wall segments and convex polygons. The closest point returned is
always on the object's boundary, so a robot inside an obstacle still gets a
finite point (and ``inside`` tells that it is there) instead of NaN.
"""

from __future__ import annotations

import numpy as np


def closest_on_disk(q: np.ndarray, center: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Closest boundary point of a disk to q, elementwise and broadcasting.

    q (..., 2), center (..., 2), radius (...) -> (..., 2). A point at the
    centre gets the boundary point in +x, so the result is never NaN.
    """
    offset = q - center
    length = np.sqrt(np.einsum("...i,...i->...", offset, offset))
    direction = np.where((length > 0.0)[..., None],
                         offset / np.where(length > 0.0, length, 1.0)[..., None],
                         np.array([1.0, 0.0]))
    return center + np.asarray(radius)[..., None] * direction


def closest_on_disks(q: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Closest boundary points of M disks to N points: q (N, 2), centers (M, 2), radii (M,) -> (N, M, 2)."""
    return closest_on_disk(q[:, None, :], centers[None, :, :], radii[None, :])


def closest_on_segments(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Closest points of M segments a -> b (M, 2) to N points q (N, 2) -> (N, M, 2)."""
    edge = b - a
    length2 = np.einsum("mi,mi->m", edge, edge)
    rel = q[:, None, :] - a[None, :, :]
    t = np.einsum("nmi,mi->nm", rel, edge) / np.where(length2 > 0.0, length2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    return a[None, :, :] + t[..., None] * edge[None, :, :]


def pad_polygons(polygons: list[np.ndarray]) -> np.ndarray:
    """Stack convex polygons (V_k, 2) into (M, V, 2), repeating each last vertex.

    A repeated vertex adds a zero-length edge, which changes no closest point.
    """
    if not polygons:
        return np.zeros((0, 3, 2))
    v = max(len(poly) for poly in polygons)
    return np.stack([np.concatenate([poly, np.repeat(poly[-1:], v - len(poly), axis=0)])
                     for poly in polygons])


def closest_on_polygons(q: np.ndarray, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest boundary points of M convex polygons to N points.

    vertices (M, V, 2), counter-clockwise, padded by ``pad_polygons``.
    Returns points (N, M, 2) and inside (N, M) bool.
    """
    n, (m, v, _) = q.shape[0], vertices.shape
    a = vertices.reshape(m * v, 2)
    b = np.roll(vertices, -1, axis=1).reshape(m * v, 2)
    candidates = closest_on_segments(q, a, b).reshape(n, m, v, 2)
    gap = candidates - q[:, None, None, :]
    best = np.argmin(np.einsum("nmvi,nmvi->nmv", gap, gap), axis=2)
    points = np.take_along_axis(candidates, best[:, :, None, None], axis=2)[:, :, 0, :]
    edge = (b - a).reshape(m, v, 2)
    rel = q[:, None, None, :] - vertices[None, :, :, :]
    cross = edge[None, :, :, 0] * rel[..., 1] - edge[None, :, :, 1] * rel[..., 0]
    inside = np.all(cross >= 0.0, axis=2)
    return points, inside


def is_convex_ccw(vertices: np.ndarray) -> bool:
    """True if vertices (V, 2), V >= 3, form a strictly convex counter-clockwise polygon."""
    edge = np.roll(vertices, -1, axis=0) - vertices
    nxt = np.roll(edge, -1, axis=0)
    cross = edge[:, 0] * nxt[:, 1] - edge[:, 1] * nxt[:, 0]
    dot = np.einsum("vi,vi->v", edge, nxt)
    # All left turns is not enough (a pentagram has them): they must also add
    # up to exactly one full turn.
    turning = float(np.sum(np.arctan2(cross, dot)))
    return len(vertices) >= 3 and bool(np.all(cross > 0.0)) and abs(turning - 2.0 * np.pi) < 1e-6
