"""The Kobuki's offset point (paper eq. 30-32). Pure numpy.

The robot controls q_i, a point l ahead of the centre of its axle:
q_i = (X + l cos phi, Y + l sin phi), q_i' = B(phi) (v, omega) (eq. 31),
so the velocity p_i the flocking law integrates maps to wheel commands by
(v, omega) = B(phi)^-1 p_i (eq. 32).
"""

from __future__ import annotations

import numpy as np


def offset_point(centre: np.ndarray, heading: np.ndarray, l: float) -> np.ndarray:
    """q_i (..., 2) m of axle centres (..., 2) m with headings (...) rad."""
    return centre + l * np.stack([np.cos(heading), np.sin(heading)], axis=-1)


def wheel_command(p: np.ndarray, heading: np.ndarray, l: float) -> np.ndarray:
    """Eq. (32): (v m/s, omega rad/s) (..., 2) that move q_i with velocity p (..., 2) m/s."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([c * p[..., 0] + s * p[..., 1], (c * p[..., 1] - s * p[..., 0]) / l], axis=-1)


def offset_velocity(w: np.ndarray, heading: np.ndarray, l: float) -> np.ndarray:
    """Eq. (31): q_i' = B(phi) (v, omega), (..., 2) m/s."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([c * w[..., 0] - l * s * w[..., 1], s * w[..., 0] + l * c * w[..., 1]], axis=-1)
