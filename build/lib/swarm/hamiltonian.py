"""The Hamiltonian of eq. (22)-(25), a metric of the closed loop. Pure numpy."""

from __future__ import annotations

import numpy as np

from swarm.law import LawParams, psi, sigma_norm


def psi_gamma(z: np.ndarray) -> np.ndarray:
    """Eq. (25): psi_gamma(z) = sqrt(1 + z^2) - 1."""
    return np.sqrt(1.0 + z * z) - 1.0


def hamiltonian(q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray, p_gamma: np.ndarray,
                robot_owner: np.ndarray, robot_points: np.ndarray,
                obstacle_owner: np.ndarray, obstacle_points: np.ndarray,
                params: LawParams) -> float:
    """Eq. (22): H(q, p) = 1/2 sum_i [U_i(q) + |p_i - p_gamma|^2].

    q, p: (N, 2) robot positions (m) and velocities (m/s), world frame.
    robot_owner/robot_points: closest points q_hat_ij on other robots (for
    particles q_j), each seen from robot robot_owner[k] (V^alpha, eq. 24).
    obstacle_owner/obstacle_points: closest points on obstacles (V^beta, eq. 25).
    Objects further than d need not be listed: psi vanishes there.
    """
    z_alpha = sigma_norm(robot_points - q[robot_owner], params.eps1, params.eps2)
    z_beta = sigma_norm(obstacle_points - q[obstacle_owner], params.eps1, params.eps2)
    v_alpha = float(np.sum(psi(z_alpha, params)))
    v_beta = float(np.sum(psi(z_beta, params)))
    distance = np.sqrt(np.sum((q - q_gamma) ** 2, axis=1))
    velocity_error = p - p_gamma
    return 0.5 * (params.c1_beta * (v_alpha + 2.0 * v_beta)
                  + 2.0 * params.c1_gamma * float(np.sum(psi_gamma(distance)))
                  + float(np.sum(velocity_error * velocity_error)))
