"""The closed loop through ROS 2 only: `swarm up --ros2 --ros2-drive 0..7` with eight `swarm robot --ros2`
processes, each of which hears of the swarm nothing but its own ROS 2 topics (/robot_<i>/scan, /odom),
γ and the run announcement, and answers on /robot_<i>/cmd_vel; beside the same scenario run natively
(eight `swarm robot`).
The ROS 2 run has the run's per-run credentials: each brain its robot's bundle, the bridge its own.

The scenario is kobuki's (eight unicycles, two lasers' worth of beams, the paper's gains) made short
enough for CI: the leader at 0.2 m/s instead of 0.1 and the cylinder at x = 1.5 m instead of 4, for
30 s instead of 120, in which every robot of the native run is past the cylinder. Both run in lockstep:
in realtime on two shared cores a loaded machine's late commands, held by the world, once left a ROS 2
robot 1 m short of the cylinder; lockstep shows the loop, not the machine (docs/ros2.md). In lockstep
the ROS 2 run follows the native one tick by tick, but for LaserScan's float32 ranges: a brain that
took the newest γ instead of its tick's (it follows the world's run announcement to know it is
lockstep), or a second zero Twist at the start, made it differ from run to run and once left a robot
trapped in front of the cylinder."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from processes import Started, swarm_up  # noqa: E402

from swarm.world.scenario import load_scenario  # noqa: E402

pytestmark = pytest.mark.integration
ROBOTS = 8
OBSTACLE_X, OBSTACLE_R = 1.5, 0.3
# Realtime runs differ run to run by their timing (a command a tick late now and then), so the ROS 2
# run is compared with the native one within these (m): the closest two robots came (a robot's radius
# is 0.18 m); how far the flock's centroid ends behind γ (half the flock's spacing, 0.8 m); and the
# run's final_position_error, the farthest robot from γ, which is one straggler's and varies between
# native runs by a spacing or so (1.3 m between a native and a ROS 2 run when this was written).
MIN_DISTANCE_TOL_M = 0.15
CENTROID_TOL_M = 0.5
POSITION_ERROR_TOL_M = 2.0
# Lockstep through ROS 2 against native, every robot on every tick (m): LaserScan's float32 ranges
# move a robot by about 1e-5 m in 300 ticks; a command a tick off moves it by up to 0.07 m.
TRACK_TOL_M = 1e-3
RUN_TIMEOUT_S = 150.0


def short_kobuki(path: Path) -> Path:
    text = load_scenario("kobuki").text
    for old, new in (("duration = 120.0", "duration = 30.0"), ("velocity = [0.1, 0.0]", "velocity = [0.2, 0.0]"),
                     ("center = [4.0, 0.0]", f"center = [{OBSTACLE_X}, 0.0]")):
        assert old in text, old
        text = text.replace(old, new)
    path.write_text(text)
    return path


def _metrics(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def _end(npz: Path) -> tuple[np.ndarray, float]:
    """Each robot's x at the end (m), and how far the flock's centroid is from γ then (m)."""
    run = np.load(npz)
    q, q_gamma = run["q"][-1], run["q_gamma"][-1]
    return q[:, 0], float(np.linalg.norm(q.mean(axis=0) - q_gamma))


def test_eight_ros2_robots_pass_the_obstacle_as_the_native_flock_does(tmp_path):
    scenario = short_kobuki(tmp_path / "short_kobuki.toml")
    run = ["--mode", "lockstep", "--json"]
    with swarm_up(tmp_path / "native", str(scenario), *run, "--out", str(tmp_path / "native.npz")) as up:
        code, out, err = up.wait(timeout=RUN_TIMEOUT_S)
    assert code == 0, err
    native = _metrics(out)

    # under the run's credentials: each brain with its robot's bundle, the bridge with its own
    with swarm_up(tmp_path / "ros", str(scenario), *run, "--out", str(tmp_path / "ros.npz"), "--ros2",
                  "--ros2-drive", f"0..{ROBOTS - 1}") as up, Started(tmp_path / "robots") as robots:
        up.pids()
        assert not any(name.startswith("robot-") for name in up.pids()), "a driven robot got a swarm robot process"
        for i in range(ROBOTS):
            bundle = up.logs / "keys" / "hosts" / f"robot-{i}" / "zenoh.json5"
            robots.start(f"robot-{i}", ["robot", "--id", str(i), "--ros2", "--scenario", str(scenario),
                                        "--zenoh-config", str(bundle)])
        code, out, err = up.wait(timeout=RUN_TIMEOUT_S)
        for proc in robots.procs.values():
            proc.send_signal(signal.SIGTERM)
        exits = [proc.wait(timeout=30) for proc in robots.procs.values()]
        bridge_log = (up.logs / "ros2.log").read_text()
    assert code == 0, err + bridge_log
    ros = _metrics(out)
    print(json.dumps({"native": native, "ros2": ros}), file=sys.stderr)   # the numbers docs/ros2.md quotes

    assert exits == [0] * ROBOTS
    summaries = []
    for i in range(ROBOTS):
        log = robots.log(f"robot-{i}")
        assert "Traceback" not in log, log
        summaries.append(json.loads(log.strip().splitlines()[-1]))
    assert all(s["drops"] == {} for s in summaries), summaries
    assert all(s["ros2"]["steps"] > 200 for s in summaries), summaries   # of the run's 300 ticks
    bridge = json.loads(next(line for line in bridge_log.splitlines() if '"driven"' in line).split(" INFO ", 1)[1])
    assert bridge["driven"]["commands"] > ROBOTS * 200, bridge

    assert native["collisions"] == 0 and ros["collisions"] == 0
    native_q, ros_q = np.load(tmp_path / "native.npz")["q"], np.load(tmp_path / "ros.npz")["q"]
    assert native_q.shape == ros_q.shape
    apart = np.linalg.norm(ros_q - native_q, axis=-1).max(axis=1)   # per tick, the robot farthest off
    assert apart.max() <= TRACK_TOL_M, (int(apart.argmax()), float(apart.max()))
    (native_x, native_lag), (ros_x, ros_lag) = _end(tmp_path / "native.npz"), _end(tmp_path / "ros.npz")
    assert (native_x > OBSTACLE_X + OBSTACLE_R).all() and (ros_x > OBSTACLE_X + OBSTACLE_R).all(), (native_x, ros_x)
    assert abs(ros_lag - native_lag) <= CENTROID_TOL_M, (native_lag, ros_lag)
    assert abs(ros["min_distance"] - native["min_distance"]) <= MIN_DISTANCE_TOL_M, (native, ros)
    assert abs(ros["final_position_error"] - native["final_position_error"]) <= POSITION_ERROR_TOL_M, (native, ros)
