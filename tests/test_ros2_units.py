"""The ROS 2 room's pure parts: robot id lists, a Twist read from CDR and bounded, a LaserScan and an
Odometry read as the swarm's scan and pose, several scans merged; and the flags' one-line errors.
Twists and scans are serialised by rosbags, not by the code under test."""

from __future__ import annotations

import argparse
import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.typesys import Stores, get_typestore  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import geometry_msgs__msg__Point as Point  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import geometry_msgs__msg__Pose as Pose  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import geometry_msgs__msg__Quaternion as Quaternion  # noqa: E402

from swarm.messages import Scan  # noqa: E402
from swarm.tools.ros2.drive import CommandLimits, parse_ranges, read_twist  # noqa: E402
from swarm.tools.ros2.launch import extend, side_of  # noqa: E402
from swarm.tools.ros2.robot import merge, pose_of, scan_of  # noqa: E402

WRITER = get_typestore(Stores.ROS2_JAZZY)
T = WRITER.types
KOBUKI = CommandLimits(model="unicycle", max_speed=0.7, offset=0.1)


def twist(*values: float) -> bytes:
    v = T["geometry_msgs/msg/Vector3"]
    return bytes(WRITER.serialize_cdr(T["geometry_msgs/msg/Twist"](linear=v(x=values[0], y=values[1], z=values[2]),
                                                                   angular=v(x=values[3], y=values[4], z=values[5])),
                                      "geometry_msgs/msg/Twist"))


def laser(start: float, increment: float, ranges: list[float], low: float = 0.02, high: float = 4.0):
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="l")
    return T["sensor_msgs/msg/LaserScan"](header=header, angle_min=start,
                                          angle_max=start + increment * (len(ranges) - 1), angle_increment=increment,
                                          time_increment=0.0, scan_time=0.0, range_min=low, range_max=high,
                                          ranges=np.array(ranges, dtype=np.float32),
                                          intensities=np.zeros(0, dtype=np.float32))


def test_robot_ids_and_ranges():
    assert parse_ranges("0..3,7") == frozenset({0, 1, 2, 3, 7})
    assert parse_ranges("5") == frozenset({5})
    for bad in ("", "a", "3..1", "-1", "1..", "0..99999999999999"):
        with pytest.raises(ValueError):
            parse_ranges(bad)
    with pytest.raises(ValueError, match="not one of the run's 8"):
        parse_ranges("0..8", robots=8)


def test_a_twist_is_read_from_rosbags_cdr_and_bounded_by_the_scenario():
    assert read_twist(twist(0.3, 0, 0, 0, 0, -1.5)) == (0.3, 0.0, 0.0, 0.0, 0.0, -1.5)
    command, why = KOBUKI.command(read_twist(twist(0.3, 0, 0, 0, 0, -1.5)))
    assert why == "" and command is not None and command.tolist() == [0.3, -1.5]
    assert KOBUKI.command(read_twist(twist(1e300, 0, 0, 0, 0, 0))) == (None, "too fast")
    assert KOBUKI.command(read_twist(twist(0.1, 0, 0, 0, 0, 7.5))) == (None, "too fast")   # > 0.7 / 0.1
    assert KOBUKI.command(read_twist(twist(0.1, 0, 0, 0, math.nan, 0))) == (None, "not finite")
    point = CommandLimits(model="point", max_speed=1.0, offset=0.1)
    command, _ = point.command(read_twist(twist(0.6, 0.8, 0, 0, 0, 0)))
    assert command is not None and command.tolist() == [0.6, 0.8]
    assert point.command(read_twist(twist(0.8, 0.8, 0, 0, 0, 0)))[1] == "too fast"
    with pytest.raises(ValueError, match="bad size"):
        read_twist(twist(0, 0, 0, 0, 0, 0) + b"\x00")
    with pytest.raises(ValueError, match="little-endian"):
        read_twist(b"\x00\x00\x00\x00" + bytes(48))


def test_a_laser_scan_becomes_the_worlds_scan_with_bad_beams_read_as_misses():
    n = 360
    ranges = [1.0] * n
    ranges[0], ranges[1], ranges[2], ranges[3] = math.nan, math.inf, 0.001, 9.0
    scan, why, misses = scan_of(laser(-math.pi, 2 * math.pi / n, ranges))
    assert why == "" and scan is not None and misses == 4
    assert scan.full_circle   # float32's angle_increment snapped to one full circle, as the world's is
    assert scan.ranges[:4].tolist() == [4.0] * 4 and scan.ranges[4] == np.float32(1.0)
    # a laser that sweeps clockwise: the same beams, counter-clockwise
    flipped, _, _ = scan_of(laser(0.5, -0.25, [1.0, 2.0, 3.0]))
    assert flipped is not None and flipped.ranges.tolist() == [3.0, 2.0, 1.0]
    assert flipped.start == pytest.approx(0.0) and flipped.increment == pytest.approx(0.25)
    for bad in (laser(0.0, 0.0, [1.0]), laser(0.0, math.nan, [1.0]), laser(0.0, 0.1, [1.0] * 100),
                laser(0.0, 0.01, [1.0], high=math.inf), laser(0.0, 0.01, [1.0], low=5.0)):
        assert scan_of(bad)[0] is None
    assert scan_of(laser(0.0, 0.01, []))[1] == "beam count"


def test_two_half_lasers_merge_into_one_circle_the_nearest_range_per_bin():
    n = 8
    inc = 2 * math.pi / n
    front = Scan(start=-math.pi / 2, increment=inc, range_min=0.02, range_max=4.0,
                 ranges=np.array([4.0, 1.0, 2.0, 4.0], dtype=np.float32))      # beams at -90°, -45°, 0°, 45°
    rear = Scan(start=0.0, increment=inc, range_min=0.02, range_max=5.0,
                ranges=np.array([1.5, 5.0, 3.0, 4.0, 5.0], dtype=np.float32))  # beams at 0°, 45°, ..., 180°
    merged = merge([front, rear])
    assert merged.full_circle and merged.range_max == 5.0
    # bins from -90°: -90 (front miss -> 5), -45 (1), 0 (min 2, 1.5), 45 (front miss, rear miss), 90 (3),
    # 135 (4), 180 (rear miss), -135 (no beam: a miss)
    assert merged.ranges.tolist() == [5.0, 1.0, 1.5, 5.0, 3.0, 4.0, 5.0, 5.0]
    assert merge([front]) is front


def test_an_odometry_pose_is_read_with_its_yaw():
    pose = Pose(position=Point(x=1.0, y=-2.0, z=0.0),
                orientation=Quaternion(x=0.0, y=0.0, z=math.sin(0.4), w=math.cos(0.4)))
    message = argparse.Namespace(pose=argparse.Namespace(pose=pose))
    got, why = pose_of(message)
    assert why == "" and got is not None and got.tolist() == pytest.approx([1.0, -2.0, 0.8])
    pose.orientation.w, pose.orientation.z = 0.0, 0.0
    assert pose_of(message) == (None, "not a rotation")
    pose.position.x = math.nan
    assert pose_of(message) == (None, "not finite")


def test_swarm_up_gets_the_bridge_and_loses_the_driven_robots_processes(monkeypatch):
    argvs = {"world": ["world"], "robot-0": ["robot"], "robot-1": ["robot"], "robot-2": ["robot"],
             "recorder": ["record", "--out", "x.mcap"]}
    args = argparse.Namespace(ros2=True, ros_domain=4, ros2_drive="0,2")
    side = side_of(args, 3)
    assert side is not None and (side.domain, side.robots, side.drive) == (4, 3, (0, 2))
    extend(argvs, side, "s.toml", lambda name: ["--connect", f"tcp/{name}"])
    assert set(argvs) == {"world", "robot-1", "recorder", "ros2"}
    # the bridge's log is ros2.log, its credentials the bridge role's
    assert argvs["ros2"] == ["ros2", "--scenario", "s.toml", "--ros-domain", "4", "--ros2-drive", "0,2",
                             "--connect", "tcp/bridge"]
    assert argvs["recorder"] == ["record", "--ros2", "--ros-domain", "4", "--out", "x.mcap"]
    # without --ros-domain, $ROS_DOMAIN_ID, said to the bridge as a flag: the run's ACL grants that domain
    monkeypatch.setenv("ROS_DOMAIN_ID", "7")
    side = side_of(argparse.Namespace(ros2=True, ros_domain=None, ros2_drive=None), 3)
    assert side is not None and (side.domain, side.drive) == (7, ())
    assert side_of(argparse.Namespace(ros2=False, ros_domain=None, ros2_drive=None), 3) is None


@pytest.mark.parametrize("argv, needle", [
    (["up", "kobuki", "--ros2-drive", "0"], "--ros-domain and --ros2-drive need --ros2"),
    (["up", "kobuki", "--ros2", "--ros2-drive", "0..8"], "robot 8 is not one of the run's 8"),
    (["up", "kobuki", "--ros2", "--ros-domain", "233"], "--ros-domain: 233 is not in 0 … 232"),
    (["robot", "--id", "0", "--scenario", "kobuki", "--scan", "front"], "need --ros2"),
    (["robot", "--id", "0", "--scenario", "kobuki", "--ros2", "--scan", "a b"], "not a ROS 2 topic name"),
    (["ros2", "--connect", "tcp/127.0.0.1:9", "--ros2-drive", "0"], "--ros2-drive needs --scenario"),
])
def test_a_bad_ros2_flag_is_one_line_and_exit_2(argv, needle):
    done = subprocess.run([sys.executable, "-m", "swarm.cli", *argv], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert needle in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
