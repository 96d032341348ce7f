"""Access control over real processes: a robot cannot speak for another."""

import argparse
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import zenoh

from processes import free_port, swarm_up
from swarm.tools.run.children import wait_for_port
from swarm.messages import Command
from swarm.transport import client_args, open_session
from test_runtime import Watch, _compare
from swarm.tools.deploy.keys import write_keys
from swarm.world.engine import simulate

pytestmark = pytest.mark.integration


def _with_config(path) -> argparse.Namespace:
    return argparse.Namespace(zenoh_mode=None, connect=[], listen=[], zenoh_config=str(path),
                              multicast_scouting=False)


def test_robot_2_cannot_command_or_spy_on_robot_1(tmp_path, diamond):
    out = tmp_path / "up.npz"
    metrics_file = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "scenarios/diamond.toml", "--secure", "--duration", "20", "--timeout", "10",
                  "--out", str(out), "--metrics", str(metrics_file)) as up:
        up.pids()
        keys = up.logs / "keys"
        with open_session(_with_config(keys / "observer.json5")) as watcher:
            watch = Watch(watcher)
            with open_session(_with_config(keys / "robot-2.json5")) as intruder:
                spied = []
                intruder.declare_subscriber("swarm/robot/1/sense", lambda s: spied.append(1))
                watch.until_tick(20)
                for tick in range(watch.tick, watch.tick + 40):
                    # well-formed commands for robot 1, as robot 1 and as robot 2
                    intruder.put("swarm/robot/1/cmd", Command(robot=1, tick=tick, velocity=np.array([5.0, 5.0])).pack())
                    intruder.put("swarm/robot/1/cmd", Command(robot=2, tick=tick, velocity=np.array([5.0, 5.0])).pack())
                    time.sleep(0.01)
                code, _, stderr = up.wait(timeout=300)
        assert code == 0, stderr
    runtime = json.loads(metrics_file.read_text())["runtime"]
    assert runtime["drops"] == {} and runtime["stale_commands"] == 0 and runtime["late_commands"] == 0
    assert spied == []
    _compare(out, simulate(diamond.with_duration(20.0)))   # robot 1 was never moved by robot 2


def test_wrong_password_and_no_credentials_are_refused(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    configs = write_keys(2, endpoint, tmp_path / "keys")
    router = subprocess.Popen([sys.executable, "-m", "swarm.cli", "router", "--zenoh-config", str(configs["router"])],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        assert wait_for_port(port, 20.0)
        with open_session(_with_config(configs["robot-0"])):
            pass                                                   # the right password works
        wrong = json.loads(configs["robot-0"].read_text())
        wrong["transport"]["auth"]["usrpwd"]["password"] = "not-the-password"
        (tmp_path / "wrong.json5").write_text(json.dumps(wrong))
        with pytest.raises(zenoh.ZError):
            open_session(_with_config(tmp_path / "wrong.json5"))
        with pytest.raises(zenoh.ZError):
            open_session(client_args(endpoint))                    # no credentials at all
    finally:
        os.killpg(router.pid, signal.SIGKILL)
        router.wait()
