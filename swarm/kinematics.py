"""The unicycle's kernels (paper eq. 30-32). Pure numpy.

The Kobuki is a unicycle: its axle centre (X, Y) with heading phi moves by
eq. (30), (X', Y', phi') = (v cos phi, v sin phi, omega). The robot controls
q_i, a point l ahead of the centre of its axle:
q_i = (X + l cos phi, Y + l sin phi), q_i' = B(phi) (v, omega) (eq. 31),
so the velocity p_i the flocking law integrates maps to wheel commands by
(v, omega) = B(phi)^-1 p_i (eq. 32). swarm/drive.py's `Unicycle` calls these.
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


def saturate(w: np.ndarray, v_max: float, omega_max: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clipped (v, omega) (N, 2) and which robots hit the v (N,) and omega (N,) limits."""
    v_hit = np.abs(w[:, 0]) > v_max
    omega_hit = np.abs(w[:, 1]) > omega_max
    clipped = np.stack([np.clip(w[:, 0], -v_max, v_max), np.clip(w[:, 1], -omega_max, omega_max)], axis=1)
    return clipped, v_hit, omega_hit


def integrate_unicycle(centre: np.ndarray, heading: np.ndarray, w: np.ndarray,
                       dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (30) integrated exactly for dt (s) with (v, omega) (N, 2) held: new centre (N, 2), heading (N,).

    The arc's chord has length v dt sin(a)/a with a = omega dt / 2 and points
    along heading + a; written with sinc it stays exact as omega -> 0, where
    the textbook (v/omega)(sin - sin) form loses every digit.
    """
    v, omega = w[:, 0], w[:, 1]
    half = 0.5 * omega * dt
    chord = v * dt * np.sinc(half / np.pi)          # np.sinc(x) = sin(pi x) / (pi x)
    direction = heading + half
    return centre + chord[:, None] * np.stack([np.cos(direction), np.sin(direction)], axis=1), heading + omega * dt
