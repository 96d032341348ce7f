"""The drive models of swarm/drive.py: each class does what the tick, the world,
the messages and scenario validation ask of it, with no caller asking which it is."""

import numpy as np
import pytest
from conftest import SCENARIOS
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm.config import ConfigError
from swarm.drive import DRIVES, MODELS, Point, Unicycle, make_drive
from swarm.law import LawParams
from swarm.messages import Command
from swarm.step import RobotSpec
from swarm.world.model import WorldModel
from swarm.world.scenario import load_scenario, scenario_from_text

# The Kobuki's offset l (m) and a step short enough that the unicycle's control
# point moves at its commanded velocity to within O(dt) (s).
L = 0.1
SHORT_DT = 1e-6

velocities = arrays(float, (6, 2), elements=st.floats(-0.5, 0.5))
headings = arrays(float, (6,), elements=st.floats(-4, 4))


@pytest.mark.parametrize("model", MODELS)
@settings(max_examples=100, deadline=None)
@given(p=velocities, heading=headings)
def test_the_command_moves_the_control_point_with_the_laws_velocity(model, p, heading):
    """What the input map is for: the robot commands `command(p)` and the world's `move`
    then carries the point the law controls at p (eq. 31-32 for the unicycle)."""
    drive = make_drive(model, L)
    centres = np.arange(12.0).reshape(6, 2)
    motion = drive.move(centres, heading, drive.command(p, heading), SHORT_DT, max_speed=1.0)
    rate = (drive.control_points(motion.centres, motion.headings) - drive.control_points(centres, heading)) / SHORT_DT
    np.testing.assert_allclose(rate, p, atol=1e-5)
    assert motion.speed_clamped == 0 and not any(motion.saturated.values())


def test_a_point_is_its_own_control_point_and_command_and_moves_by_euler():
    centres, p, heading = np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([[0.5, 0.0], [3.0, 4.0]]), np.zeros(2)
    drive = Point()
    assert drive.control_points(centres, heading) is centres and drive.command(p, heading) is p
    motion = drive.move(centres, heading, p, 0.1, max_speed=1.0)
    np.testing.assert_allclose(motion.velocities, [[0.5, 0.0], [0.6, 0.8]], rtol=1e-15)   # the second clamped to 1 m/s
    np.testing.assert_array_equal(motion.centres, centres + motion.velocities * 0.1)
    assert motion.speed_clamped == 1 and motion.saturated == {}


def test_a_unicycle_clips_its_wheels_and_counts_each_limit():
    drive = Unicycle(L, v_max=0.7, omega_max=np.pi)
    w = np.array([[0.9, 0.1], [-0.2, -5.0], [0.1, 0.1]])
    motion = drive.move(np.zeros((3, 2)), np.zeros(3), w, 0.1, max_speed=0.01)   # max_speed is for velocities
    assert motion.saturated == {"v": 1, "omega": 1} == drive.clipped(w) and motion.speed_clamped == 0
    np.testing.assert_allclose(np.hypot(*motion.velocities.T), [0.7, 0.2, 0.1])
    np.testing.assert_allclose(motion.headings, [0.01, -0.1 * np.pi, 0.01])


def test_only_a_drive_with_a_heading_draws_from_the_generator():
    rng = np.random.default_rng(3)
    assert not Point().initial_headings(rng, 5).any()
    assert rng.bit_generator.state == np.random.default_rng(3).bit_generator.state
    drawn = Unicycle(L).initial_headings(rng, 1000)
    assert drawn.shape == (1000,) and np.all((-np.pi <= drawn) & (drawn < np.pi))
    np.testing.assert_array_equal(drawn, np.random.default_rng(3).uniform(-np.pi, np.pi, 1000))


def test_the_registry_is_what_commands_and_robots_may_name():
    assert MODELS == tuple(DRIVES) == ("point", "unicycle")
    assert Command.map_schema()["properties"]["model"]["enum"] == list(MODELS)
    assert all(DRIVES[name].name == name for name in DRIVES)
    assert {name: DRIVES[name].heading for name in DRIVES} == {"point": False, "unicycle": True}
    drive = RobotSpec("sakai", LawParams(), model="unicycle", offset=0.2).drive
    assert isinstance(drive, Unicycle) and drive.offset == 0.2


def test_the_world_and_the_robot_build_the_scenarios_drive():
    scenario = load_scenario(SCENARIOS / "kobuki.toml")
    world = WorldModel(scenario)
    assert world.drive == Unicycle(scenario.robots.offset, scenario.robots.v_max, scenario.robots.omega_max)
    assert world.saturated == {"v": 0, "omega": 0}
    assert scenario.robot_spec.drive == Unicycle(scenario.robots.offset)   # a robot never knows the wheel limits
    assert WorldModel(load_scenario(SCENARIOS / "diamond.toml")).drive == Point()


def test_a_lidar_only_drive_with_ideal_sensing_is_refused():
    text = (SCENARIOS / "kobuki.toml").read_text().replace('mode = "lidar"', 'mode = "ideal"')
    with pytest.raises(ConfigError, match="robots.model: the unicycle model runs with lidar sensing"):
        scenario_from_text(text, "kobuki-ideal")
