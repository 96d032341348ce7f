"""How the world moves robots within one tick. Pure numpy.

Point robots: q <- q + p dt (docs/contract.md, "Time"). Unicycles (eq. 30): the
wheel command (v, omega) is clipped to the robot's limits and held for the
tick, and the axle centre follows the exact arc it draws.
"""

from __future__ import annotations

import numpy as np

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
