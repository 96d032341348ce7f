"""Properties of the law that the paper proves or implies, on random states."""

import dataclasses

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm.escape import EscapeParams, EscapeState, escape_input
from swarm.hamiltonian import hamiltonian
from swarm.law import LawParams, bump, sakai, sigma_norm, sigma_norm_scalar, unit_away
from swarm.law_loop import olfati_saber_one, sakai_one
from swarm.olfati_saber import olfati_saber

P = LawParams()
coord = st.floats(-2.0, 2.0, allow_nan=False)
speed = st.floats(-0.5, 0.5, allow_nan=False)


@st.composite
def states(draw, max_robots=8, max_points=6):
    n = draw(st.integers(1, max_robots))
    q = draw(arrays(float, (n, 2), elements=coord))
    p = draw(arrays(float, (n, 2), elements=speed))
    counts = draw(st.lists(st.integers(0, max_points), min_size=n, max_size=n))
    owner = np.repeat(np.arange(n), counts)
    offsets = draw(arrays(float, (len(owner), 2), elements=st.floats(-1.2, 1.2, allow_nan=False)))
    # eq. (16) is discontinuous where a point coincides with the robot (s
    # jumps to 0), so keep detected points at least 1 um away from it.
    tiny = np.hypot(offsets[:, 0], offsets[:, 1]) < 1e-6
    offsets[tiny] += [0.5, 0.0]
    points = q[owner] + offsets
    q_gamma = draw(arrays(float, (2,), elements=coord))
    p_gamma = draw(arrays(float, (2,), elements=speed))
    return q, p, q_gamma, p_gamma, owner, points


@settings(max_examples=200, deadline=None)
@given(states(), st.booleans())
def test_batched_sakai_equals_per_robot_loop(state, projection):
    q, p, qg, pg, owner, points = state
    u = sakai(q, p, qg, pg, owner, points, P, projection=projection)
    for i in range(len(q)):
        mine = [tuple(x) for x in points[owner == i]]
        expected = sakai_one(tuple(q[i]), tuple(p[i]), tuple(qg), tuple(pg), mine, P, projection)
        np.testing.assert_allclose(u[i], expected, rtol=0, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(states(max_points=4))
def test_batched_olfati_saber_equals_per_robot_loop(state):
    q, p, qg, pg, owner, points = state
    n = len(q)
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    u = olfati_saber(q, p, qg, pg, i, j, owner, points, P)
    for k in range(n):
        neighbours = [(tuple(q[m]), tuple(p[m])) for m in range(n) if m != k]
        mine = [tuple(x) for x in points[owner == k]]
        expected = olfati_saber_one(tuple(q[k]), tuple(p[k]), tuple(qg), tuple(pg), neighbours, mine, P)
        np.testing.assert_allclose(u[k], expected, rtol=0, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(states(), st.randoms(use_true_random=False))
def test_law_does_not_depend_on_order_of_detected_points(state, rnd):
    q, p, qg, pg, owner, points = state
    order = list(range(len(owner)))
    rnd.shuffle(order)
    u = sakai(q, p, qg, pg, owner, points, P)
    shuffled = sakai(q, p, qg, pg, owner[order], points[order], P)
    np.testing.assert_allclose(shuffled, u, rtol=0, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(states(), st.floats(0, 2 * np.pi), arrays(float, (2,), elements=st.floats(-50, 50)))
def test_law_is_equivariant_under_rotation_and_translation(state, angle, shift):
    q, p, qg, pg, owner, points = state
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    u = sakai(q, p, qg, pg, owner, points, P)
    moved = sakai(q @ rot.T + shift, p @ rot.T, rot @ qg + shift,
                  rot @ pg, owner, points @ rot.T + shift, P)
    # Shifting by up to 50 m rounds an offset of 1e-4 m by ~1e-11 relative,
    # and the steep potential near a point amplifies that: compare relatively.
    np.testing.assert_allclose(moved, u @ rot.T, rtol=1e-7, atol=1e-9)


def _free_space_pairs(q):
    n = len(q)
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    keep = np.linalg.norm(q[i] - q[j], axis=1) < P.r
    return i[keep], j[keep]


def _h(q, p, qg, pg):
    i, j = _free_space_pairs(q)
    return hamiltonian(q, p, qg, pg, i, q[j], np.zeros(0, int), np.zeros((0, 2)), P)


@st.composite
def free_space(draw):
    """Particles in free space, kept apart so psi stays finite and smooth."""
    n = draw(st.integers(2, 8))
    q = draw(arrays(float, (n, 2), elements=st.floats(-1.5, 1.5)))
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    assume(np.min(np.linalg.norm(q[i] - q[j], axis=1)) > 0.05)
    p = draw(arrays(float, (n, 2), elements=speed))
    return q, p, draw(arrays(float, (2,), elements=coord)), draw(arrays(float, (2,), elements=speed))


@settings(max_examples=200, deadline=None)
@given(free_space())
def test_theorem1_hamiltonian_never_increases_along_the_flow(state):
    """dH/dt along q' = p, p' = u, q_gamma' = p_gamma (constant) equals eq. (42) <= 0."""
    q, p, qg, pg = state
    i, j = _free_space_pairs(q)
    u = sakai(q, p, qg, pg, i, q[j], P)
    step = 1e-6
    rate = (_h(q + p * step, p + u * step, qg + pg * step, pg)
            - _h(q - p * step, p - u * step, qg - pg * step, pg)) / (2 * step)
    # eq. (42)-(43): -c2_beta sum a_ij (s_ij^T p~_i)^2 - c2_gamma sum |p~_i|^2
    p_tilde = p - pg
    z = sigma_norm(q[j] - q[i], P.eps1, P.eps2)
    a = bump(z / sigma_norm_scalar(P.r, P.eps1, P.eps2), P.h)
    s = unit_away(q[i], q[j])
    eq42 = (-P.c2_beta * np.sum(a * np.einsum("ki,ki->k", s, p_tilde[i]) ** 2)
            - P.c2_gamma * np.sum(p_tilde ** 2))
    scale = 1.0 + abs(eq42) + float(np.sum(np.abs(u)))
    # The rate measured on H itself (not the formula, which is <= 0 by its form) never rises...
    assert rate <= 1e-5 * scale
    # ...and it is the paper's eq. (42): a wrong gain or sign in the law breaks this.
    assert abs(rate - eq42) <= 1e-5 * scale


@settings(max_examples=150, deadline=None)
@given(free_space(), arrays(float, (2,), elements=st.floats(-6.0, 6.0)),
       arrays(float, (2,), elements=st.floats(-1.0, 1.0)))
def test_theorem1_holds_with_escape_enabled_wherever_it_stays_inactive(state, q_gamma, drift):
    """With the escape layer on, in free space (other robots are all there is to
    detect): where it stays inactive it adds exactly nothing, so H still never rises."""
    q, p, _, pg = state
    params = EscapeParams(enabled=True)
    escape = EscapeState.initial(len(q), params)
    # a full window in which every robot drifted by `drift`
    escape = dataclasses.replace(escape, positions=np.repeat((q - drift)[:, None, :], escape.window, axis=1),
                                 steps=np.full(len(q), escape.window))
    i, j = _free_space_pairs(q)
    extra, after = escape_input(params, P, escape, q, q_gamma, pg, i, q[j])
    assume(not after.active.any())
    assert np.array_equal(extra, np.zeros_like(extra))
    u = sakai(q, p, q_gamma, pg, i, q[j], P) + extra
    step = 1e-6
    rate = (_h(q + p * step, p + u * step, q_gamma + pg * step, pg)
            - _h(q - p * step, p - u * step, q_gamma - pg * step, pg)) / (2 * step)
    assert rate <= 1e-5 * (1.0 + float(np.sum(np.abs(u))))
