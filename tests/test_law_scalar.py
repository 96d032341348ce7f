"""The robot's scalar law (swarm/law_scalar.py) against the vectorized law (swarm/law.py), bit for bit.

The robot process runs the scalar twin; `swarm sim` runs the vectorized law
for every robot; lockstep equals sim only if the two give the same bits.
Every comparison here is on the numbers' bit patterns (so 0.0 and -0.0, or
two NaNs, differ where they would).
"""

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm.escape import EscapeParams, EscapeState
from swarm.law import LawParams, sakai
from swarm.law_scalar import SCALAR_LAWS, integrate_scalar
from swarm.laws import LAWS, Seen
from swarm.limits import Limits, leader_problem, sense_problem
from swarm.limits_scalar import leader_problem_few, sense_problem_few
from swarm.step import RobotSpec, _integrate, escaping_step, half_step, single_step

coord = st.floats(-5.0, 5.0, allow_nan=False)
speed = st.floats(-1.5, 1.5, allow_nan=False)


def bits(a: object) -> bytes:
    return np.asarray(a, dtype=np.float64).tobytes()


@st.composite
def gains(draw):
    h = draw(st.floats(0.01, 0.95))
    d = draw(st.floats(0.2, 2.0))
    c1_beta, c1_gamma = draw(st.floats(0.1, 10.0)), draw(st.floats(0.01, 2.0))
    return LawParams(eps0=draw(st.floats(1e-4, 0.1)), eps1=draw(st.floats(0.01, 1.0)),
                     eps2=draw(st.floats(1e-3, 0.1)), h=h, d=d, r=draw(st.floats(d + 0.05, 3.0)), c1_beta=c1_beta,
                     c2_beta=draw(st.floats(0.0, 5.0)), c1_gamma=c1_gamma, c2_gamma=draw(st.floats(0.0, 2.0)))


@st.composite
def one_robot(draw, max_points=24):
    """q, p, q_gamma, p_gamma (2,) and points (P, 2) around q: inside and outside r, in both
    bumps' ramps, and sometimes exactly on q (where eq. 16's s is 0)."""
    q = draw(arrays(float, (2,), elements=coord))
    count = draw(st.integers(0, max_points))
    offsets = draw(arrays(float, (count, 2), elements=st.floats(-3.0, 3.0, allow_nan=False)))
    on_q = draw(arrays(bool, (count,)))
    offsets[on_q & (np.arange(count) % 5 == 0)] = 0.0
    return (q, draw(arrays(float, (2,), elements=speed)), draw(arrays(float, (2,), elements=coord)),
            draw(arrays(float, (2,), elements=speed)), q + offsets)


@settings(max_examples=800, deadline=None)
@given(one_robot(), gains(), st.booleans())
def test_scalar_law_is_the_vectorized_law_bit_for_bit(state, params, projection):
    q, p, q_gamma, p_gamma, points = state
    owner = np.zeros(len(points), dtype=np.int64)
    want = sakai(q[None], p[None], q_gamma, p_gamma, owner, points, params, projection=projection)[0]
    name = "sakai-projection" if projection else "sakai"
    got = SCALAR_LAWS[name](q.tolist(), p.tolist(), q_gamma.tolist(), p_gamma.tolist(), points, params)
    assert bits(got) == bits(want), (got, want)


@settings(max_examples=300, deadline=None)
@given(one_robot(max_points=12), gains(), st.booleans())
def test_one_robot_inside_a_batch_is_the_scalar_law(state, params, projection):
    """The engine evaluates a robot among others: its row is the scalar twin's numbers too."""
    q, p, q_gamma, p_gamma, points = state
    others = np.array([[q[0] + 0.3, q[1]], [q[0] - 0.2, q[1] + 0.4]])
    owner = np.concatenate([np.ones(2, dtype=np.int64) * 0, np.ones(len(points), dtype=np.int64)])
    batch_points = np.concatenate([others, points])
    want = sakai(np.stack([others[0], q]), np.stack([p, p]), q_gamma, p_gamma, owner, batch_points, params,
                 projection=projection)[1]
    got = SCALAR_LAWS["sakai-projection" if projection else "sakai"](q.tolist(), p.tolist(), q_gamma.tolist(),
                                                                      p_gamma.tolist(), points, params)
    assert bits(got) == bits(want)


@settings(max_examples=400, deadline=None)
@given(arrays(float, (2,), elements=speed), arrays(float, (2,), elements=st.floats(allow_nan=True)),
       st.floats(1e-3, 1.0), st.floats(0.05, 2.0))
def test_scalar_integration_is_the_vectorized_one(p, u, dt, max_speed):
    spec = RobotSpec("sakai", LawParams(), limits=Limits(max_speed=max_speed))
    want, _ = _integrate(spec, u[None], np.zeros(1), p[None], dt)
    assert bits(integrate_scalar(p.tolist(), u.tolist(), dt, max_speed)) == bits(want[0])


def test_every_law_a_robot_runs_has_a_scalar_twin():
    """A law added to LAWS for robot processes without a twin here would run on the
    vectorized path (correct, slower): this says it was meant."""
    assert set(SCALAR_LAWS) == {name for name, law in LAWS.items() if law.robot_process}


@settings(max_examples=150, deadline=None)
@given(st.lists(one_robot(max_points=8), min_size=1, max_size=6), gains(),
       st.sampled_from(sorted(name for name, law in LAWS.items() if law.robot_process)),
       st.sampled_from(["point", "unicycle"]), st.sampled_from([None, "gain", "circulate", "both"]),
       st.floats(0.2, 1.5), st.floats(-np.pi, np.pi))
def test_robot_step_is_the_engines_step_bit_for_bit(ticks, params, law, model, escape, max_speed, heading):
    """A robot's whole tick (law, escape layer, integration, drive command) over a few ticks
    in a row, so the escape memory evolves: single_step against half_step / escaping_step."""
    escape_params = EscapeParams(enabled=escape is not None, method=escape or "both", window=0.3, far=0.5,
                                 progress=0.5, ramp=0.2, timeout=0.5, dt=0.1)
    spec = RobotSpec(law, params, model=model, offset=0.1, limits=Limits(max_speed=max_speed), escape=escape_params)
    state = EscapeState.initial(1, escape_params) if escape else None
    reference = state
    p = reference_p = np.zeros((1, 2))
    headings = np.array([heading])
    for q, _p, q_gamma, p_gamma, points in ticks:
        seen = Seen(owner=np.zeros(len(points), dtype=np.int64), points=points)
        p, command, state = single_step(spec, state, q[None], headings, p, q_gamma, p_gamma, seen, 0.1)
        if reference is None:
            reference_p, want = half_step(spec, q[None], headings, reference_p, q_gamma, p_gamma, seen, 0.1)
        else:
            reference_p, want, reference = escaping_step(spec, reference, q[None], headings, reference_p, q_gamma,
                                                         p_gamma, seen, 0.1)
        assert bits(p) == bits(reference_p) and bits(command) == bits(want)
        if reference is not None:
            assert state is not None
            for f in dataclasses.fields(reference):
                assert np.array_equal(getattr(state, f.name), getattr(reference, f.name)), f.name


edge = st.one_of(st.floats(-12.0, 12.0), st.sampled_from([-10.0, 10.0, np.nan, np.inf, -np.inf]))


@settings(max_examples=400, deadline=None)
@given(arrays(float, (3,), elements=edge), st.integers(0, 40).flatmap(
    lambda k: arrays(float, (k, 2), elements=edge)))
def test_the_robots_sense_check_decides_as_the_reference(pose, points):
    limits = Limits(bounds=((-10.0, -10.0), (10.0, 10.0)))
    assert sense_problem_few(limits, pose, points) == sense_problem(limits, pose, points)


@settings(max_examples=400, deadline=None)
@given(arrays(float, (2,), elements=edge), arrays(float, (2,), elements=edge), st.floats(0.1, 2.0))
def test_the_robots_leader_check_decides_as_the_reference(q, p, max_speed):
    limits = Limits(max_speed=max_speed, bounds=((-10.0, -10.0), (10.0, 10.0)))
    assert leader_problem_few(limits, q, p) == leader_problem(limits, q, p)
