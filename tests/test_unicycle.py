"""The Kobuki model of Sec. VII: eq. (30)-(32), saturation, and the experiment scenario."""

import numpy as np
import pytest
from conftest import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm.kinematics import integrate_unicycle, offset_point, offset_velocity, saturate, wheel_command
from swarm.world.engine import simulate
from swarm.world.scenario import load_scenario

L = 0.1


@settings(max_examples=200, deadline=None)
@given(arrays(float, (5, 2), elements=st.floats(-1, 1)), arrays(float, (5,), elements=st.floats(-4, 4)))
def test_eq32_inverts_eq31(p, heading):
    np.testing.assert_allclose(offset_velocity(wheel_command(p, heading, L), heading, L), p, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(arrays(float, (4, 2), elements=st.floats(-0.7, 0.7)).map(lambda w: w * [1.0, 4.0]),
       arrays(float, (4,), elements=st.floats(-4, 4)))
def test_exact_arc_matches_fine_integration_of_eq30(w, heading):
    centre = np.zeros((4, 2))
    exact, turned = integrate_unicycle(centre, heading, w, 0.1)
    steps = 20000
    h = 0.1 / steps
    # midpoint rule on eq. (30): the heading at the middle of each of the steps, summed
    mid = heading[:, None] + w[:, 1:] * h * (np.arange(steps) + 0.5)
    c = centre + h * w[:, :1] * np.stack([np.cos(mid).sum(axis=1), np.sin(mid).sum(axis=1)], axis=1)
    np.testing.assert_allclose(exact, c, atol=1e-9)
    np.testing.assert_allclose(turned, heading + w[:, 1] * 0.1, atol=1e-12)


def test_the_offset_point_moves_with_eq31_for_a_short_step():
    centre, heading, w = np.array([[1.0, 2.0]]), np.array([0.7]), np.array([[0.3, 0.9]])
    dt = 1e-6
    moved, turned = integrate_unicycle(centre, heading, w, dt)
    rate = (offset_point(moved, turned, L) - offset_point(centre, heading, L)) / dt
    np.testing.assert_allclose(rate, offset_velocity(w, heading, L), atol=1e-5)


def test_saturation_clips_and_counts():
    w, v_hit, omega_hit = saturate(np.array([[0.9, 0.1], [-0.2, -5.0], [0.1, 0.1]]), 0.7, np.pi)
    np.testing.assert_allclose(w, [[0.7, 0.1], [-0.2, -np.pi], [0.1, 0.1]])
    assert v_hit.tolist() == [True, False, False] and omega_hit.tolist() == [False, True, False]


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_kobuki_experiment_runs_without_collision_and_reports_saturation(seed):
    metrics = simulate(load_scenario(SCENARIOS / "kobuki.toml").with_seed(seed)).metrics
    assert metrics["collisions"] == 0
    assert metrics["min_distance"] > 0.18
    assert set(metrics["saturation"]) == {"v", "omega"}
    assert metrics["final_velocity_error"] < 0.06
