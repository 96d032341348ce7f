"""Fault tests with real processes: `swarm faults` runs a plan and each row
of its report must show no collision, no crash of a survivor, and the
velocity consensus back (scenarios/faults.toml: 8 robots, realtime 10 Hz)."""

import json

import pytest
from conftest import SCENARIOS
from processes import swarm_verb

from swarm.tools.faults import hosts

pytestmark = pytest.mark.integration
SCENARIO = str(SCENARIOS / "faults.toml")
NO_HOSTS = hosts.unavailable()


def run_plan(tmp_path, plan, *extra, duration=29):
    with swarm_verb(tmp_path, "faults", SCENARIO, "--plan", str(SCENARIOS / "plans" / f"{plan}.toml"), "--json",
                    "--duration", str(duration), *extra) as (proc, logs):
        out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    result = json.loads(out)
    assert result["crashed"] == [] and result["world_exit"] == 0
    for row in result["rows"]:
        assert row["collisions"] == 0, row
        assert row["recovery_s"] is not None, row
    baseline, fault = result["rows"]
    assert baseline["robots_affected"] == [], baseline
    return fault, logs


def test_a_partitioned_robot_stops_the_others_carry_on_and_it_rejoins(tmp_path):
    fault, logs = run_plan(tmp_path, "partition")
    assert 3 in fault["robots_affected"], fault   # (a stall of this VM may stop another for a tick or two)
    world = (logs / "world.log").read_text()
    assert "robot 3 lost" in world and world.count("robot 3 joined") == 2   # at the start, and back
    robot = (logs / "robot-3.log").read_text()
    assert "commanding zero velocity" in robot and "sense messages are back" in robot
    assert fault["recovery_s"] < 12.0


def test_loss_and_delay_on_one_robots_link(tmp_path):
    fault, logs = run_plan(tmp_path, "degrade")
    assert 5 in fault["robots_affected"], fault
    assert fault["frames_dropped"] > 0 and fault["commands_lost"] > 0, fault
    runtime = json.loads((logs / "metrics.json").read_text())["runtime"]
    assert runtime["delayed_commands"] > 0    # late commands still moved the robot


def test_everyone_reconnects_after_a_router_restart(tmp_path):
    fault, logs = run_plan(tmp_path, "router")
    assert fault["robots_affected"] == list(range(8)), fault
    assert "leader lost" in (logs / "world.log").read_text()


@pytest.mark.skipif(NO_HOSTS is not None, reason=f"no network namespaces: {NO_HOSTS}")
def test_a_robot_host_whose_cable_is_pulled_rejoins(tmp_path):
    """Every robot on its own namespace host; the partition is `ip link set eth0 down` on robot 3's."""
    fault, logs = run_plan(tmp_path, "partition", "--hosts")
    assert 3 in fault["robots_affected"], fault
    assert (logs / "world.log").read_text().count("robot 3 joined") == 2
