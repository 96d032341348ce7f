"""The in-process engine: the paper's results and the loop-twin oracle."""

import numpy as np
import pytest
from conftest import with_law

from swarm.world.engine import simulate
from swarm.world.engine_loop import simulate_loop
from swarm.world.scenario import load_scenario


def _velocity_error(result):
    return np.linalg.norm(result.p - result.p_gamma[:, None, :], axis=2).max(axis=1)


def _settling_time(result, tolerance=0.01):
    """First time after which every robot stays within tolerance (m/s) of p_gamma."""
    above = np.nonzero(_velocity_error(result) > tolerance)[0]
    return float(result.t[above[-1] + 1]) if len(above) else 0.0


@pytest.fixture(scope="module")
def free_runs(free):
    return {law: simulate(with_law(free, law), record_hamiltonian=True)
            for law in ("sakai", "sakai-projection")}


def test_theorem1_hamiltonian_never_increases_in_free_space(free_runs):
    h = free_runs["sakai"].hamiltonian
    # Discrete steps may round: allow increases of a few ulps of H0.
    assert np.max(np.diff(h)) <= 1e-12 * h[0]
    assert h[-1] < 0.5 * h[0]


def test_velocities_converge_to_p_gamma_in_free_space(free_runs):
    result = free_runs["sakai"]
    assert _velocity_error(result)[-1] < 1e-5
    assert result.metrics["collisions"] == 0


def test_projection_variant_eq12_does_not_match_velocity(free_runs):
    """Without the p_gamma term of eq. (15) the swarm trails the leader and settles slowly."""
    sakai, projection = free_runs["sakai"], free_runs["sakai-projection"]
    trail = {law: float(r.q_gamma[-1, 0] - r.q[-1, :, 0].mean()) for law, r in free_runs.items()}
    # Measured on free.toml (seed 0): sakai trails 1.4e-4 m and settles to
    # 0.01 m/s in 46.5 s; sakai-projection trails 2.40 m and needs 180.2 s.
    assert trail["sakai-projection"] > 1.0 > 100 * abs(trail["sakai"])
    assert _settling_time(projection) > 3 * _settling_time(sakai)
    assert _velocity_error(projection)[-1] > 100 * _velocity_error(sakai)[-1]


# The paper's Fig. 4-6 run (diamond.toml) as this engine computes it, per seed:
# (min_distance m, final_velocity_error m/s, final_position_error m). Measured
# once; another law or other gains give other numbers (olfati-saber, seed 0:
# 0.645 m, 1.6e-14 m/s, 1.92 m; c1_beta halved: 0.475 m, 3.5e-5 m/s, 1.58 m).
DIAMOND = {0: (0.5619522874474171, 2.567861923766981e-05, 1.9416827333921833),
           1: (0.5693339911836295, 1.870069271446129e-05, 1.814128011926905),
           2: (0.575378224484461, 1.7932216666739597e-05, 1.889582957792383)}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_diamond_reproduces_the_paper(diamond, seed):
    metrics = simulate(diamond.with_seed(seed)).metrics
    # What the paper reports for Fig. 4-6: no collision, robots keep well clear
    # of each other and the diamond, and reach the leader's velocity.
    assert metrics["collisions"] == 0
    assert metrics["min_distance"] > 0.44
    assert metrics["final_velocity_error"] < 4.0e-2
    assert metrics["ticks"] == 3000 and metrics["robots"] == 20
    # And exactly this law with these gains: the run's own numbers (a different
    # numpy build may differ in the last bits, not in the sixth digit).
    min_distance, velocity_error, position_error = DIAMOND[seed]
    assert metrics["min_distance"] == pytest.approx(min_distance, rel=1e-6)
    assert metrics["final_velocity_error"] == pytest.approx(velocity_error, rel=1e-3)
    assert metrics["final_position_error"] == pytest.approx(position_error, rel=1e-6)


MIXED = """
[world]
dt = 0.1
duration = 8.0
seed = 3
[leader]
velocity = [0.2, 0.05]
[robots]
count = 12
spawn_box = [[-3.0, -1.5], [0.0, 1.5]]
min_spacing = 0.5
radius = {radius}
[controller]
law = "{law}"
[[obstacles]]
type = "circle"
center = [1.0, 0.6]
radius = 0.3
[[obstacles]]
type = "wall"
from = [-4.0, 1.9]
to = [4.0, 1.9]
[[obstacles]]
type = "polygon"
vertices = [[1.0, -1.2], [1.8, -0.8], [1.2, -0.3]]
"""


@pytest.mark.parametrize("law", ["sakai", "sakai-projection", "olfati-saber"])
@pytest.mark.parametrize("radius", [0.0, 0.15])
def test_engine_equals_per_robot_loop_twin(tmp_path, law, radius):
    path = tmp_path / "mixed.toml"
    path.write_text(MIXED.format(radius=radius, law=law))
    scenario = load_scenario(path)
    result = simulate(scenario)
    q, p = simulate_loop(scenario, scenario.world.ticks)
    np.testing.assert_allclose(result.q, q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.p, p, rtol=0, atol=1e-12)


def test_npz_layout(tmp_path, diamond):
    result = simulate(diamond.with_duration(1.0))
    result.save(tmp_path / "run.npz")
    data = np.load(tmp_path / "run.npz")
    assert data["t"].shape == (11,) and data["t"][0] == 0.0
    assert data["q"].shape == (11, 20, 2) and data["p"].shape == (11, 20, 2)
    assert data["q_gamma"].shape == (11, 2) and data["p_gamma"].shape == (11, 2)
    assert np.all(data["p"][0] == 0.0)
    np.testing.assert_allclose(data["q_gamma"][10], [0.1, 0.0])


def test_a_robot_inside_an_obstacle_is_one_collision_and_no_nan(tmp_path):
    path = tmp_path / "inside.toml"
    path.write_text("""
[world]
duration = 2.0
[robots]
positions = [[0.0, 0.0], [-3.0, 0.0]]
[[obstacles]]
type = "circle"
center = [0.1, 0.0]
radius = 0.5
""")
    result = simulate(load_scenario(path))
    assert np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.p))
    assert result.metrics["collisions"] == 1


@pytest.fixture(scope="module")
def diamond_lidar():
    from conftest import SCENARIOS
    return load_scenario(SCENARIOS / "diamond_lidar.toml")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_diamond_with_laser_sensing(diamond_lidar, seed):
    """Sec. VII sensing: robots of radius 0.18 m find each other and the diamond in their scans."""
    metrics = simulate(diamond_lidar.with_seed(seed)).metrics
    assert metrics["collisions"] == 0          # no two bodies overlap, no body enters the diamond
    assert metrics["min_distance"] > diamond_lidar.robots.radius
    assert metrics["final_velocity_error"] < 5e-2


def test_each_sense_message_holds_exactly_its_robots_detections(diamond):
    """sense_messages cuts the sorted detection list at once; the twin filters it robot by robot."""
    from swarm.world.model import WorldModel
    from swarm.world.outbound import sense_messages
    world = WorldModel(diamond)
    for _ in range(40):   # robots close enough to see each other and the obstacles
        world.step(np.tile([0.5, 0.0], (len(world.q), 1)))
    snapshot = world.snapshot()
    detections = snapshot.detections
    assert len(detections.owner) > len(world.q)
    for sense in sense_messages(world, detections, None):
        np.testing.assert_array_equal(sense.points, detections.points[detections.owner == sense.robot])
