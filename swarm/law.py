"""The flocking laws, batched over N robots and P detected points.

Pure numpy: no clock, no randomness, no I/O. Equation numbers are those of
Sakai, Fukushima and Matsuno, IEEE TCST 2017 ("the paper"). The pieces here
(sigma-norm, bump, phi, psi, u_gamma) are shared with the baseline law in
swarm/olfati_saber.py; swarm/laws.py is the registry of laws.

Every position and velocity is in the world frame (m, m/s). Detected points
are given as a flat list: ``owner[k]`` is the robot that detected point
``points[k]``, the closest point q_hat_ij of one object to robot ``owner[k]``.
Per-robot sums are accumulated in the order of that list (``np.bincount`` is
sequential), so one robot evaluated alone gives bit-identical results to the
same robot inside a batch: the distributed runtime relies on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def c2_beta_default(c1_beta: float) -> float:
    """The damping of detected points the paper pairs with c1_beta (Sec. VI): 2 sqrt(c1_beta)."""
    return float(2.0 * np.sqrt(c1_beta))


def c2_gamma_default(c1_gamma: float) -> float:
    """The damping towards gamma the paper pairs with c1_gamma (Sec. VI): sqrt(c1_gamma)."""
    return float(np.sqrt(c1_gamma))


@dataclass(frozen=True)
class LawParams:
    """Design parameters of Sec. VI of the paper (m, s)."""

    eps0: float = 0.001
    eps1: float = 0.1
    eps2: float = 0.01
    h: float = 0.2
    d: float = 0.8
    r: float = 1.0
    c1_beta: float = 2.5
    c2_beta: float = c2_beta_default(c1_beta)
    c1_gamma: float = 0.2
    c2_gamma: float = c2_gamma_default(c1_gamma)


def sigma_norm(z: np.ndarray, eps1: float, eps2: float) -> np.ndarray:
    """Eq. (8): ||z||_sigma for z of shape (..., 2); returns shape (...)."""
    return (np.sqrt(eps2 * eps2 + eps1 * np.einsum("...i,...i->...", z, z)) - eps2) / eps1


def sigma_norm_scalar(x: float | np.ndarray, eps1: float, eps2: float) -> np.ndarray:
    """Eq. (8) of a length x >= 0 (m), e.g. ||d||_sigma."""
    x = np.asarray(x, dtype=float)
    return (np.sqrt(eps2 * eps2 + eps1 * x * x) - eps2) / eps1


def sigma_gradient(z: np.ndarray, eps1: float, eps2: float) -> np.ndarray:
    """Gradient of ||z||_sigma with respect to z: z / sqrt(eps2^2 + eps1 ||z||^2)."""
    scale = np.sqrt(eps2 * eps2 + eps1 * np.einsum("...i,...i->...", z, z))
    return z / scale[..., None]


def bump(z: np.ndarray, h: float) -> np.ndarray:
    """Eq. (11): rho_h(z), 1 on [0, h), a cosine ramp on [h, 1], 0 elsewhere."""
    z = np.asarray(z, dtype=float)
    # 1.0 * (z >= 0), ramp * (z >= 0) and 0.0 * (z >= 0) of each branch, as 1.0, ramp and 0.0; the
    # cosine only of the z in the ramp (elementwise: the same numbers as of every z)
    out = np.zeros(z.shape)
    out[(z < h) & (z >= 0.0)] = 1.0
    in_ramp = (z >= h) & (z <= 1.0) & (z >= 0.0)
    out[in_ramp] = 0.5 * (1.0 + np.cos(np.pi * (z[in_ramp] - h) / (1.0 - h)))
    return out if out.ndim else out[()]   # a number of a number, as np.where gives


def phi(z: np.ndarray, params: LawParams) -> np.ndarray:
    """Eq. (20)-(21): phi(z) = rho_h(z / d_sigma) * (-1 / (z + eps0)), z >= 0."""
    d_sigma = sigma_norm_scalar(params.d, params.eps1, params.eps2)
    return bump(z / d_sigma, params.h) * (-1.0 / (z + params.eps0))


# Gauss-Legendre nodes for the smooth part of psi. The integrand
# rho_h(s/d_sigma)/(s + eps0) is analytic on [h d_sigma, d_sigma] and bounded
# away from its pole at -eps0, so 48 nodes reach double precision.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(48)


def psi(z: np.ndarray, params: LawParams) -> np.ndarray:
    """Eq. (19): psi(z) = integral of phi from d_sigma to z, for z >= 0.

    psi is 0 for z >= d_sigma and grows as z -> 0. On [0, h d_sigma) the bump
    is 1 and the integral is a logarithm; the cosine part is integrated by
    Gauss-Legendre quadrature.
    """
    z = np.asarray(z, dtype=float)
    d_sigma = float(sigma_norm_scalar(params.d, params.eps1, params.eps2))
    z_h = params.h * d_sigma
    lower = np.clip(z, z_h, d_sigma)
    half = 0.5 * (d_sigma - lower)
    mid = 0.5 * (d_sigma + lower)
    s = mid[..., None] + half[..., None] * _GL_NODES
    ramp = bump(s / d_sigma, params.h) / (s + params.eps0)
    smooth = half * np.einsum("...k,k->...", ramp, _GL_WEIGHTS)
    flat = np.log((z_h + params.eps0) / (np.minimum(z, z_h) + params.eps0))
    return np.where(z >= d_sigma, 0.0, smooth + flat)


def mu(z: np.ndarray) -> np.ndarray:
    """mu(z) = z / sqrt(1 + ||z||^2) of eq. (14), z of shape (..., 2)."""
    return z / np.sqrt(1.0 + np.einsum("...i,...i->...", z, z))[..., None]


def gamma_term(q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray, p_gamma: np.ndarray,
               params: LawParams) -> np.ndarray:
    """Eq. (14): u_gamma for robots at q (N, 2) with velocity p (N, 2); returns (N, 2)."""
    return -params.c1_gamma * mu(q - q_gamma) - params.c2_gamma * (p - p_gamma)


def unit_away(q_i: np.ndarray, q_hat: np.ndarray) -> np.ndarray:
    """Eq. (16): s_ij, the unit vector from q_hat to q_i, or 0 where they coincide."""
    diff = q_i - q_hat
    # hypot: no underflow to 0 for points 1e-160 m apart, so s stays a unit vector.
    dist = np.hypot(diff[..., 0], diff[..., 1])
    safe = np.where(dist > 0.0, dist, 1.0)
    return np.where((dist > 0.0)[..., None], diff / safe[..., None], 0.0)


def beta_velocity(p_i: np.ndarray, s: np.ndarray, p_gamma: np.ndarray,
                  projection: bool = False) -> np.ndarray:
    """Velocity of the beta agent: eq. (15), or eq. (12) if ``projection``.

    p_i (P, 2) velocity of the detecting robot, s (P, 2) unit vectors s_ij,
    p_gamma (2,). Returns p_hat_ij (P, 2).
    """
    s_p = np.einsum("ki,ki->k", s, p_i)
    p_hat = p_i - s * s_p[:, None]
    if not projection:
        p_hat = p_hat + s * (s @ p_gamma)[:, None]
    return p_hat


def sum_per_robot(owner: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Sum rows of values (P, 2) into (n, 2) by owner, in list order."""
    x = np.bincount(owner, weights=values[:, 0], minlength=n)
    total = np.empty((len(x), 2))   # np.stack's numbers without its cost per call
    total[:, 0] = x
    total[:, 1] = np.bincount(owner, weights=values[:, 1], minlength=n)
    return total


def _sigma_lengths(params: LawParams) -> tuple[float, float]:
    """||d||_sigma and ||r||_sigma of these gains: sigma_norm_scalar's numbers in Python
    floats (the same correctly rounded operations), without numpy's cost per call."""
    eps1, eps2 = params.eps1, params.eps2
    return ((math.sqrt(eps2 * eps2 + eps1 * params.d * params.d) - eps2) / eps1,
            (math.sqrt(eps2 * eps2 + eps1 * params.r * params.r) - eps2) / eps1)


def sakai(q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray, p_gamma: np.ndarray,
          owner: np.ndarray, points: np.ndarray, params: LawParams,
          projection: bool = False) -> np.ndarray:
    """Eq. (17)-(18): control input u_i of every robot, shape (N, 2).

    q, p: (N, 2) positions (m) and velocities (m/s) of the robots.
    q_gamma, p_gamma: (2,) the gamma agent.
    owner: (P,) int, points: (P, 2): detected closest points; only those
    closer than r count (eq. 2). ``projection`` uses eq. (12) for the beta
    velocity instead of eq. (15).
    """
    n = q.shape[0]
    # np.take(a, owner, axis=0): the rows a[owner], an order of magnitude faster on (N, 2) arrays
    p_i = np.take(p, owner, axis=0)
    diff = points - np.take(q, owner, axis=0)
    dist = np.hypot(diff[:, 0], diff[:, 1])
    # sqrt(eps2^2 + eps1 |q_hat - q_i|^2) appears in eq. (8) and in its gradient.
    root = np.sqrt(params.eps2 * params.eps2 + params.eps1 * dist * dist)
    z = (root - params.eps2) / params.eps1
    d_sigma, r_sigma = _sigma_lengths(params)
    # only points closer than r count; with ideal sensing every one is (the where()s are then skipped)
    seen = dist < params.r
    every_seen = bool(seen.all())
    # eq. (16), with s = 0 where q_hat = q_i
    apart = dist > 0.0
    s = -diff / dist[:, None] if apart.all() else np.where(apart[:, None], -diff / np.where(apart, dist, 1.0)[:, None],
                                                            0.0)
    # rho_h(z / d_sigma) and rho_h(z / r_sigma) in one call (elementwise: the same numbers)
    scaled = np.empty((2, len(z)))
    np.divide(z, d_sigma, out=scaled[0])
    np.divide(z, r_sigma, out=scaled[1])
    rho_d, rho_r = bump(scaled, params.h)
    # -c1 grad_{q_i} psi(||q_hat - q_i||_sigma) = c1 phi(z) (q_hat - q_i) / root
    push = params.c1_beta * rho_d * (-1.0 / (z + params.eps0)) / root
    # eq. (15) gives p_hat - p_i = s s^T (p_gamma - p_i); eq. (12) gives -s s^T p_i.
    towards = -p_i if projection else p_gamma - p_i
    along = params.c2_beta * rho_r * (s[:, 0] * towards[:, 0] + s[:, 1] * towards[:, 1])
    if not every_seen:
        push, along = np.where(seen, push, 0.0), np.where(seen, along, 0.0)
    terms = push[:, None] * diff + along[:, None] * s
    return sum_per_robot(owner, terms, n) + gamma_term(q, p, q_gamma, p_gamma, params)
