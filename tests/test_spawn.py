"""Spawn placement: the grid gives exactly the layout of checking every placed robot."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.config import ConfigError
from swarm.world.obstacles import ObstacleArrays
from swarm.world.scenario import Overrides, load_scenario
from swarm.world.spawn import spawn_positions
from swarm.world.spawn_loop import spawn_twin


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(["diamond", "free", "faults", "diamond_lidar", "kobuki"]), st.integers(0, 2**32 - 1),
       st.integers(1, 30))
def test_grid_placement_equals_the_all_pairs_twin(name, seed, count):
    count = 1 + count % load_scenario(name).robots.count   # up to the scenario's own density
    scenario = load_scenario(name, Overrides(seed=seed, robots=count))
    obstacles = ObstacleArrays.from_scenario(scenario.obstacles)
    fast = spawn_positions(scenario, obstacles, np.random.default_rng(seed))
    slow = spawn_twin(scenario, obstacles, np.random.default_rng(seed))
    assert np.array_equal(fast, slow)


def test_a_box_too_small_for_its_robots_is_refused_before_placement():
    with pytest.raises(ConfigError, match="robots.spawn_box: 2000 robots 0.6 m apart cover"):
        load_scenario("free", Overrides(robots=2000))


@pytest.mark.parametrize("argv, key", [
    (["sim", "free", "--robots", "0"], "robots.count"),
    (["sim", "free", "--robots", "-3"], "robots.count"),
    (["sim", "free", "--duration", "-1"], "world.duration"),
    (["sim", "free", "--duration", "1e12"], "world.duration"),
    (["sim", "free", "--seed", "-1"], "world.seed"),
    (["sim", "free", "--robots", "1000000"], "robots.count"),
    (["up", "free", "--robots", "0"], "robots.count"),
    (["up", "free", "--robots", "100000"], "robots.spawn_box"),
])
def test_bad_overrides_are_one_line_errors(argv, key):
    done = subprocess.run([sys.executable, "-m", "swarm.cli", *argv], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0], done.stderr


def test_swarm_up_refuses_more_robot_processes_than_one_machine_runs(tmp_path):
    path = tmp_path / "many.toml"
    path.write_text("[robots]\ncount = 1001\nspawn_box = [[0.0, 0.0], [100.0, 100.0]]\n")
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "up", str(path)], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2 and "robots.count: 1001 robot processes" in done.stderr, done.stderr
