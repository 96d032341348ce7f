"""Real processes: robots and a leader with --persist follow one world run after another."""

import time

import pytest
from conftest import ROOT
from processes import Started, compare_to_sim, free_port

from swarm.tools.run.children import wait_for_port
from swarm.world.engine import simulate
from swarm.world.scenario import load_scenario

pytestmark = pytest.mark.integration
SCENARIO = str(ROOT / "tests" / "data" / "golden.toml")   # 4 robots, 3 s


def test_persisting_robots_follow_a_second_lockstep_run_from_its_first_tick(tmp_path):
    """The second world finds every robot's token at once and ticks before a robot's main
    thread has looked at the run key: its first sense messages must still meet a robot
    reset for the new run (a robot reset after them would restart its velocity mid-run,
    and the run would not equal `swarm sim`)."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    connect = ["--connect", endpoint]
    result = simulate(load_scenario(SCENARIO))
    with Started(tmp_path / "logs") as started:
        started.start("router", ["router", "--listen", endpoint])
        assert wait_for_port(port, 20.0)
        started.start("leader", ["leader", SCENARIO, "--persist", *connect])
        robots = [started.start(f"robot-{i}", ["robot", "--id", str(i), "--scenario", SCENARIO, "--persist",
                                               *connect]) for i in range(4)]
        for run in (1, 2):
            out = tmp_path / f"run{run}.npz"
            world = started.start(f"world-{run}", ["world", SCENARIO, "--mode", "lockstep", "--timeout", "10",
                                                   "--out", str(out), *connect])
            assert world.wait(timeout=120) == 0, started.log(f"world-{run}")
            for i in range(4):   # each robot has seen this run end before the next world starts
                name = f"robot-{i}"
                assert until(lambda name=name, run=run: ends(started.log(name)) == run, 20), started.log(name)
            compare_to_sim(out, result)
        assert all(robot.poll() is None for robot in robots)
        for i in range(4):
            log = started.log(f"robot-{i}")
            assert ends(log) == 2 and "Traceback" not in log, log


def until(predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def ends(log: str) -> int:
    return log.count("the world finished run")
