"""Real processes started as plain commands: the world announces its run, robots and
the leader follow it and leave at its end; `swarm status` sees who is there;
connection failures are one line."""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from conftest import ROOT
from processes import Started, free_port, swarm_up

from swarm.messages import Event, Leader, WorldState
from swarm.tools.run.children import wait_for_port
from swarm.transport import client_args, open_session
from swarm.world.engine import simulate
from swarm.world.scenario import load_scenario

pytestmark = pytest.mark.integration


def readme_commands() -> list[str]:
    """The fenced block of README.md's "A swarm assembled by hand"."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## A swarm assembled by hand"):]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block is not None, "README.md's hand-assembled swarm has no ```sh block"
    return [line.strip() for line in block.group(1).splitlines() if line.strip()]


def finished_metrics(log: str) -> dict:
    line = next(line for line in log.splitlines() if " finished: " in line)
    return json.loads(line.split(" finished: ", 1)[1])


def test_a_swarm_started_by_hand_as_the_readme_says_equals_sim_and_ends_by_itself(tmp_path):
    port = free_port()
    commands = [c.replace("tcp/0.0.0.0:7447", f"tcp/127.0.0.1:{port}").replace("ROUTER:7447", f"127.0.0.1:{port}")
                for c in readme_commands()]
    router, world, leader, robot = commands
    scenario = load_scenario("faults")
    assert "--lockstep" not in robot and "--mode" not in robot
    with Started(tmp_path) as procs:
        procs.start("router", router.split())
        assert wait_for_port(port, 20.0)
        procs.start("world", world.split())
        procs.start("leader", leader.split())
        for i in range(scenario.robots.count):
            procs.start(f"robot-{i}", robot.replace("--id 0", f"--id {i}").split())
        assert procs.procs["world"].wait(timeout=240) == 0, procs.log("world")
        # each leaves by itself at the run's end (the wait bounds a hang; it is not a speed)
        for name in ["leader", *(f"robot-{i}" for i in range(scenario.robots.count))]:
            assert procs.procs[name].wait(timeout=60) == 0, procs.log(name)
        log = procs.log("world")
    expected = simulate(scenario).metrics
    got = finished_metrics(log)
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, abs=1e-9, rel=0), key
    assert "lockstep" in log


def _status_lines(options: list[str]):
    return subprocess.Popen([sys.executable, "-m", "swarm.cli", "status", "--json", "--watch", "--interval", "0.2",
                             *options], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            start_new_session=True)


def test_status_lists_a_realtime_swarm_and_forgets_a_killed_robot(tmp_path):
    with swarm_up(tmp_path, "faults", "--mode", "realtime", "--duration", "60") as up:
        pids = up.pids()
        status = _status_lines(up.client_options())
        try:
            deadline = time.monotonic() + 60
            while True:
                report = json.loads(status.stdout.readline())
                if report["robots"] == list(range(8)) and report["run"].get("phase") == "running":
                    break
                assert time.monotonic() < deadline, report
            assert report["world"] and report["leader"] and not report["recorder"]
            assert report["run"]["mode"] == "realtime" and report["run"]["dt"] == 0.1
            assert report["details"]["robot-3"]["pid"] == pids["robot-3"]
            assert report["details"]["leader"]["pid"] == pids["leader"]
            assert report["details"]["robot-3"]["digest_matches"] is True
            os.kill(pids["robot-3"], signal.SIGKILL)
            # forgotten once its liveliness lease (1 s) runs out; the deadline only bounds a hang
            killed = time.monotonic()
            while True:
                report = json.loads(status.stdout.readline())
                if 3 not in report["robots"]:
                    break
                assert time.monotonic() - killed < 60.0, report
            assert report["robots"] == [0, 1, 2, 4, 5, 6, 7], report
        finally:
            status.kill()
            status.wait()


def test_a_wall_clock_leader_follows_the_worlds_ticks_and_a_differing_robot_is_reported(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    other = tmp_path / "other.toml"
    other.write_text((ROOT / "scenarios" / "faults.toml").read_text().replace("c1_gamma = 0.2", "c1_gamma = 0.3"))
    gaps, events, lock = [], [], threading.Lock()
    with Started(tmp_path / "logs") as procs:
        procs.start("router", ["router", "--listen", endpoint])
        assert wait_for_port(port, 20.0)
        with open_session(client_args(endpoint)) as session:
            newest: dict[str, int] = {}

            def on_state(sample):
                state = WorldState.unpack(sample.payload.to_bytes())
                with lock:
                    if "leader" in newest and state.tick > 10:
                        gaps.append(newest["leader"] - state.tick)

            session.declare_subscriber("swarm/leader", lambda s: newest.__setitem__(
                "leader", Leader.unpack(s.payload.to_bytes()).tick))
            session.declare_subscriber("swarm/world/state", on_state)
            session.declare_subscriber("swarm/world/events", lambda s: events.append(
                Event.unpack(s.payload.to_bytes())))
            leader = procs.start("leader", ["leader", "faults", "--clock", "wall", "--connect", endpoint])
            time.sleep(3.0)   # the leader's own count is 30 ticks ahead of the world's start
            world = procs.start("world", ["world", "faults", "--mode", "realtime", "--robots", "2", "--duration", "4",
                                          "--connect", endpoint])
            procs.start("robot-0", ["robot", "--id", "0", "--scenario", "faults", "--connect", endpoint])
            procs.start("robot-1", ["robot", "--id", "1", "--scenario", str(other), "--connect", endpoint])
            assert world.wait(timeout=60) == 0, procs.log("world")
            assert leader.wait(timeout=10) == 0, procs.log("leader")
    # the leader's own count ran 30 ticks ahead: following the world's numbering, it is at most a few
    # ticks off (a loaded machine may delay either process by a tick or two, never by 30)
    with lock:
        assert len(gaps) >= 5 and np.median(np.abs(gaps)) <= 2 and max(abs(g) for g in gaps) < 15, gaps
    assert "following the world's tick numbering" in procs.log("leader")
    assert [e.robot for e in events if e.kind == "mismatch"] == [1]
    assert "differ from the world's" in procs.log("robot-1") and "differ" not in procs.log("robot-0")
    assert "robot 1 (host" in procs.log("world")


def _one_line_error(done: subprocess.CompletedProcess, text: str) -> None:
    assert "Traceback" not in done.stderr, done.stderr
    lines = [line for line in done.stderr.splitlines() if "error" in line.lower()]
    assert len(lines) == 1 and text in lines[0], done.stderr


def test_connection_failures_are_one_line(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with Started(tmp_path / "logs") as procs:
        robot = procs.start("robot", ["robot", "--id", "0", "--scenario", "faults", "--connect", endpoint])
        assert procs.wait_for("robot", "unreachable; retrying every 1 s", 20)
        time.sleep(1.5)
        assert procs.log("robot").count("unreachable") == 1 and robot.poll() is None
        procs.start("router", ["router", "--listen", endpoint])
        assert procs.wait_for("robot", "waiting for the world to announce a run", 20), procs.log("robot")
        assert "Traceback" not in procs.log("robot")
    keys = tmp_path / "keys"
    subprocess.run([sys.executable, "-m", "swarm.cli", "deploy", "keys", "--robots", "1", "--router", endpoint,
                    "--out", str(keys), "--insecure-plaintext"], check=True, capture_output=True)
    wrong = json.loads((keys / "hosts" / "robot-0" / "zenoh.json5").read_text())
    wrong["transport"]["auth"]["usrpwd"]["password"] = "not-the-password"
    (tmp_path / "wrong.json5").write_text(json.dumps(wrong))
    with Started(tmp_path / "logs2") as procs:
        procs.start("router", ["router", "--zenoh-config", str(keys / "hosts" / "router" / "zenoh.json5")])
        assert wait_for_port(port, 20.0)

        def run_robot(*zenoh: str) -> subprocess.CompletedProcess[str]:
            return subprocess.run([sys.executable, "-m", "swarm.cli", "robot", "--id", "0", "--scenario", "faults",
                                   *zenoh], capture_output=True, text=True, timeout=60)
        refused = run_robot("--zenoh-config", str(tmp_path / "wrong.json5"))
        assert refused.returncode == 2
        _one_line_error(refused, "refused user 'robot-0': wrong user or password")
        anonymous = run_robot("--connect", endpoint)
        assert anonymous.returncode == 2
        _one_line_error(anonymous, "refused a session without credentials")
    bad = subprocess.run([sys.executable, "-m", "swarm.cli", "status", "--connect", "tcp/"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2
    _one_line_error(bad, "bad zenoh configuration")
