"""The paper's equations, one by one (Sakai et al. 2017, eq. 8-21)."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from swarm.law import (
    LawParams,
    beta_velocity,
    bump,
    gamma_term,
    mu,
    phi,
    psi,
    sakai,
    sigma_gradient,
    sigma_norm,
    sigma_norm_scalar,
    unit_away,
)

P = LawParams()


def test_sigma_norm_eq8():
    z = np.array([[3.0, 4.0], [0.0, 0.0]])
    expected = (math.sqrt(P.eps2 ** 2 + P.eps1 * 25.0) - P.eps2) / P.eps1
    assert sigma_norm(z, P.eps1, P.eps2) == pytest.approx([expected, 0.0], abs=1e-15)
    assert sigma_norm_scalar(5.0, P.eps1, P.eps2) == pytest.approx(expected, abs=1e-15)


def test_sigma_gradient_is_derivative_of_sigma_norm():
    z = np.array([0.37, -0.52])
    step = 1e-6
    numeric = [(sigma_norm(z + e, P.eps1, P.eps2) - sigma_norm(z - e, P.eps1, P.eps2)) / (2 * step)
               for e in np.eye(2) * step]
    assert sigma_gradient(z, P.eps1, P.eps2) == pytest.approx(numeric, rel=1e-8)


def test_bump_eq11():
    h = 0.2
    assert bump(np.array([0.0, 0.1, 0.1999]), h).tolist() == [1.0, 1.0, 1.0]
    assert bump(np.array([1.0, 1.5, -0.1]), h).tolist() == pytest.approx([0.0, 0.0, 0.0], abs=1e-16)
    mid = h + 0.5 * (1 - h)
    assert bump(np.array(mid), h) == pytest.approx(0.5)
    # continuous at both ends of the ramp
    assert bump(np.array(h + 1e-9), h) == pytest.approx(1.0, abs=1e-12)
    assert bump(np.array(1.0 - 1e-9), h) == pytest.approx(0.0, abs=1e-12)


def test_phi_eq20_21():
    d_sigma = float(sigma_norm_scalar(P.d, P.eps1, P.eps2))
    z = np.array([0.0, 0.1 * d_sigma, 0.5 * d_sigma, d_sigma, 2 * d_sigma])
    expected = [-1 / P.eps0, -1 / (0.1 * d_sigma + P.eps0),
                -float(bump(np.array(0.5), P.h)) / (0.5 * d_sigma + P.eps0), 0.0, 0.0]
    assert phi(z, P) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_psi_eq19_is_integral_of_phi():
    d_sigma = float(sigma_norm_scalar(P.d, P.eps1, P.eps2))
    for z in [0.0, 1e-4, 0.05, 0.2 * d_sigma, 0.3, 0.7 * d_sigma, 0.999 * d_sigma]:
        reference = quad(lambda s: float(phi(np.array(s), P)), d_sigma, z, limit=200,
                         points=[P.h * d_sigma], epsabs=1e-13, epsrel=1e-13)[0]
        assert psi(np.array(z), P) == pytest.approx(reference, rel=1e-10, abs=1e-12)
    assert psi(np.array([d_sigma, 2 * d_sigma]), P).tolist() == [0.0, 0.0]


def test_psi_derivative_is_phi_and_psi_decreases():
    z = np.linspace(0.01, 2.5, 400)
    step = 1e-6
    numeric = (psi(z + step, P) - psi(z - step, P)) / (2 * step)
    assert numeric == pytest.approx(phi(z, P), rel=1e-5, abs=1e-6)
    assert np.all(np.diff(psi(z, P)) <= 0.0)


def test_mu_and_u_gamma_eq14():
    q, p = np.array([[3.0, 4.0]]), np.array([[0.5, -0.1]])
    qg, pg = np.array([0.0, 0.0]), np.array([0.1, 0.0])
    assert mu(np.array([3.0, 4.0])) == pytest.approx(np.array([3.0, 4.0]) / math.sqrt(26.0))
    expected = -P.c1_gamma * np.array([3.0, 4.0]) / math.sqrt(26.0) - P.c2_gamma * np.array([0.4, -0.1])
    assert gamma_term(q, p, qg, pg, P)[0] == pytest.approx(expected, rel=1e-14)


def test_beta_velocity_eq15_16():
    q_i, q_hat = np.array([[1.0, 1.0]]), np.array([[1.0, 0.0]])
    s = unit_away(q_i, q_hat)
    assert s.tolist() == [[0.0, 1.0]]
    p_i, p_gamma = np.array([[0.3, -0.4]]), np.array([0.1, 0.2])
    # eq. (15): tangential part of p_i plus normal part of p_gamma
    assert beta_velocity(p_i, s, p_gamma)[0] == pytest.approx([0.3, 0.2])
    # eq. (12): the projection of p_i onto the boundary
    assert beta_velocity(p_i, s, p_gamma, projection=True)[0] == pytest.approx([0.3, 0.0])
    # eq. (16): s = 0 where the point coincides with the robot
    assert unit_away(q_i, q_i).tolist() == [[0.0, 0.0]]


def test_law_eq17_18_single_point_by_hand():
    """One robot, one detected point at 0.5 m straight ahead (+x)."""
    q, p = np.array([[0.0, 0.0]]), np.array([[0.2, 0.1]])
    qg, pg = np.array([0.0, 0.0]), np.array([0.1, 0.0])
    point = np.array([[0.5, 0.0]])
    u = sakai(q, p, qg, pg, np.array([0]), point, P)[0]
    z = (math.sqrt(P.eps2 ** 2 + P.eps1 * 0.25) - P.eps2) / P.eps1
    d_sigma = (math.sqrt(P.eps2 ** 2 + P.eps1 * P.d ** 2) - P.eps2) / P.eps1
    r_sigma = (math.sqrt(P.eps2 ** 2 + P.eps1 * P.r ** 2) - P.eps2) / P.eps1
    phi_z = float(bump(np.array(z / d_sigma), P.h)) * -1.0 / (z + P.eps0)
    grad = P.c1_beta * phi_z * 0.5 / math.sqrt(P.eps2 ** 2 + P.eps1 * 0.25)
    # s = (-1, 0): p_hat - p_i = s s^T (p_gamma - p_i) = (pg_x - p_x, 0)
    match = P.c2_beta * float(bump(np.array(z / r_sigma), P.h)) * (0.1 - 0.2)
    expected = np.array([grad + match, 0.0]) - P.c2_gamma * np.array([0.1, 0.1])
    assert u == pytest.approx(expected, rel=1e-13)
    assert grad < 0.0  # the point pushes the robot away from it


def test_points_beyond_r_are_ignored():
    q, p = np.zeros((1, 2)), np.array([[0.3, 0.0]])
    qg, pg = np.zeros(2), np.array([0.1, 0.0])
    far = sakai(q, p, qg, pg, np.array([0]), np.array([[P.r, 0.0]]), P)
    none = sakai(q, p, qg, pg, np.zeros(0, dtype=int), np.zeros((0, 2)), P)
    assert far.tolist() == none.tolist()
