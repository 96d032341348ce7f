"""The baseline law of Olfati-Saber, IEEE TAC 2006 (the paper's ref. [12]). Pure numpy.

Unlike the paper's law it *distinguishes* robots from obstacles: robot i
must know the position and velocity of every neighbouring robot j, which a
robot process cannot sense, so it runs only in the in-process engine
(swarm/laws.py says so).
"""

from __future__ import annotations

import numpy as np

from swarm.law import (
    LawParams,
    beta_velocity,
    bump,
    gamma_term,
    sigma_gradient,
    sigma_norm,
    sigma_norm_scalar,
    sum_per_robot,
    unit_away,
)

# Olfati-Saber's action function (ref. [12], eq. 15-16 there): a = b = 5 gives
# an even sigmoid with c = |a - b| / sqrt(4ab) = 0.
OS_A = 5.0
OS_B = 5.0
OS_H_ALPHA = 0.2
OS_H_BETA = 0.9


def sigma_1(z: np.ndarray) -> np.ndarray:
    """sigma_1(z) = z / sqrt(1 + z^2) of ref. [12]."""
    return z / np.sqrt(1.0 + z * z)


def os_phi_alpha(z: np.ndarray, params: LawParams) -> np.ndarray:
    """Ref. [12]: phi_alpha(z) = rho_h(z / r_sigma) phi(z - d_sigma), h = 0.2."""
    r_sigma = sigma_norm_scalar(params.r, params.eps1, params.eps2)
    d_sigma = sigma_norm_scalar(params.d, params.eps1, params.eps2)
    c = abs(OS_A - OS_B) / np.sqrt(4.0 * OS_A * OS_B)
    action = 0.5 * ((OS_A + OS_B) * sigma_1(z - d_sigma + c) + (OS_A - OS_B))
    return bump(z / r_sigma, OS_H_ALPHA) * action


def os_phi_beta(z: np.ndarray, params: LawParams) -> np.ndarray:
    """Ref. [12]: phi_beta(z) = rho_h(z / d_beta_sigma)(sigma_1(z - d_beta_sigma) - 1), h = 0.9."""
    d_sigma = sigma_norm_scalar(params.d, params.eps1, params.eps2)
    return bump(z / d_sigma, OS_H_BETA) * (sigma_1(z - d_sigma) - 1.0)


def olfati_saber(q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray, p_gamma: np.ndarray,
                 alpha_i: np.ndarray, alpha_j: np.ndarray,
                 owner: np.ndarray, points: np.ndarray, params: LawParams) -> np.ndarray:
    """Ref. [12] Sec. III: u = u_alpha + u_beta + u_gamma, shape (N, 2).

    This law *distinguishes* robots from obstacles: robot i must know the
    position and velocity of every neighbouring robot j (pairs alpha_i ->
    alpha_j, eq. 7 and 9), while obstacles give beta agents with the velocity
    of eq. (12) (owner, points: closest obstacle points, eq. 13). Gains are
    c1_alpha = c1_beta, c2_alpha = c2_beta; d_alpha = d_beta = d; r_alpha = r.
    """
    n = q.shape[0]
    r_sigma = sigma_norm_scalar(params.r, params.eps1, params.eps2)
    d_sigma = sigma_norm_scalar(params.d, params.eps1, params.eps2)

    # np.take(a, index, axis=0): the rows a[index], an order of magnitude faster on (N, 2) arrays
    diff = np.take(q, alpha_j, axis=0) - np.take(q, alpha_i, axis=0)
    dist = np.hypot(diff[:, 0], diff[:, 1])
    z = sigma_norm(diff, params.eps1, params.eps2)
    gradient = (params.c1_beta * os_phi_alpha(z, params))[:, None] * sigma_gradient(diff, params.eps1, params.eps2)
    relative = np.take(p, alpha_j, axis=0) - np.take(p, alpha_i, axis=0)
    consensus = (params.c2_beta * bump(z / r_sigma, OS_H_ALPHA))[:, None] * relative
    u_alpha = sum_per_robot(alpha_i, np.where((dist < params.r)[:, None], gradient + consensus, 0.0), n)

    q_i = np.take(q, owner, axis=0)
    p_i = np.take(p, owner, axis=0)
    diff = points - q_i
    dist = np.hypot(diff[:, 0], diff[:, 1])
    z = sigma_norm(diff, params.eps1, params.eps2)
    s = unit_away(q_i, points)
    p_hat = beta_velocity(p_i, s, p_gamma, projection=True)
    gradient = (params.c1_beta * os_phi_beta(z, params))[:, None] * sigma_gradient(diff, params.eps1, params.eps2)
    matching = (params.c2_beta * bump(z / d_sigma, OS_H_BETA))[:, None] * (p_hat - p_i)
    u_beta = sum_per_robot(owner, np.where((dist < params.r)[:, None], gradient + matching, 0.0), n)

    return u_alpha + u_beta + gamma_term(q, p, q_gamma, p_gamma, params)
