"""Bad input from the ROS 2 side, put on the router by a plain zenoh session in rmw_zenoh's format, against
real processes: the bridge driving a robot from cmd_vel (`swarm up --ros2 --ros2-drive 0`) and a robot
brain on ROS 2 topics (`swarm robot --ros2`). Each bad message is dropped (or, for a scan's bad beams,
read as a miss) and counted; nothing of it reaches a command, and neither process fails."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

pytest.importorskip("rosbags")

from processes import Started, observer, swarm_up  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import geometry_msgs__msg__Twist as Twist  # noqa: E402

from swarm.keys import Keys  # noqa: E402
from swarm.messages import Command  # noqa: E402
from swarm.tools.ros2.rmw import Attachment  # noqa: E402

pytestmark = pytest.mark.integration
KEYS = Keys()
WRITER = get_typestore(Stores.ROS2_JAZZY)   # rosbags' own serialiser, not the bridge's code
# geometry_msgs/Twist, sensor_msgs/LaserScan, nav_msgs/Odometry of ROS 2 Jazzy (tests/test_ros2_wire.py)
TWIST = "geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
SCAN = "sensor_msgs::msg::dds_::LaserScan_/RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828"
ODOM = "nav_msgs::msg::dds_::Odometry_/RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
FLOOD = 2000
NAN_BEAMS = 100
SCAN_FLOOD = 1000


class Sender:
    """One ROS 2 publisher's samples: rmw_zenoh's attachment, sequence numbers from 1."""

    def __init__(self, session, key: str) -> None:
        self.session, self.key, self.sequence = session, key, 0

    def put(self, payload: bytes, attach: bool = True) -> None:
        self.sequence += 1
        attachment = Attachment(sequence=self.sequence, stamp_ns=time.time_ns(), gid=bytes(16)).pack()
        # BLOCK: a 10 MB sample must reach the router whole, not be dropped by our own queue
        self.session.put(self.key, payload, attachment=attachment if attach else None,
                         congestion_control=zenoh.CongestionControl.BLOCK)


def twist(vx: float, wz: float) -> bytes:
    t = WRITER.types
    vector = t["geometry_msgs/msg/Vector3"]
    return bytes(WRITER.serialize_cdr(t["geometry_msgs/msg/Twist"](linear=vector(x=vx, y=0.0, z=0.0),
                                                                   angular=vector(x=0.0, y=0.0, z=wz)),
                                      "geometry_msgs/msg/Twist"))


def _header(frame: str):
    t = WRITER.types
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id=frame)


def laser(ranges: np.ndarray) -> bytes:
    n = len(ranges)
    message = WRITER.types["sensor_msgs/msg/LaserScan"](
        header=_header("laser"), angle_min=-math.pi, angle_max=-math.pi + 2 * math.pi / n * (n - 1),
        angle_increment=2 * math.pi / n, time_increment=0.0, scan_time=0.0, range_min=0.02, range_max=4.0,
        ranges=ranges.astype(np.float32), intensities=np.zeros(0, dtype=np.float32))
    return bytes(WRITER.serialize_cdr(message, "sensor_msgs/msg/LaserScan"))


def odometry(x: float, y: float) -> bytes:
    t = WRITER.types
    pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                       orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
    vector = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    message = t["nav_msgs/msg/Odometry"](
        header=_header("odom"), child_frame_id="base_link",
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=t["geometry_msgs/msg/Twist"](linear=vector,
                                                                                            angular=vector),
                                                         covariance=np.zeros(36)))
    return bytes(WRITER.serialize_cdr(message, "nav_msgs/msg/Odometry"))


def _wait(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False


def _subscribed(session, topic: str) -> bool:
    """Whether a subscription token of this (mangled) topic is on the router."""
    replies = session.liveliness().get(f"@ros2_lv/0/**/MS/**/{topic}/**", timeout=2.0)
    return any(r.ok is not None for r in replies)


def _read_twist(payload: bytes) -> Twist:
    message = WRITER.deserialize_cdr(payload, Twist.__msgtype__)
    assert isinstance(message, Twist)
    return message


def _moving(payload: bytes) -> bool:
    message = _read_twist(payload)
    return message.linear.x != 0.0 or message.angular.z != 0.0


def _copy(items: list, lock: threading.Lock) -> list:
    with lock:
        return list(items)


def _summary(log: str, field: str) -> dict:
    return json.loads(next(line for line in log.splitlines() if f'"{field}"' in line).split(" INFO ", 1)[-1])


def test_bad_twists_on_cmd_vel_are_dropped_and_counted_by_the_bridge(tmp_path):
    commands: list[Command] = []
    lock = threading.Lock()

    def keep(sample) -> None:
        with lock:
            commands.append(Command.unpack(sample.payload.to_bytes()))

    # --open: the test plays a ROS 2 peer that also reads robot 0's command key (tests/test_ros2_secure.py
    # has the run under credentials)
    with swarm_up(tmp_path, "kobuki", "--open", "--robots", "2", "--mode", "realtime", "--duration", "inf",
                  "--ros2", "--ros2-drive", "0") as up:
        session = observer(up)
        try:
            session.declare_subscriber(KEYS.cmd(0), keep)
            assert _wait(lambda: _subscribed(session, "%robot_0%cmd_vel"), 30.0), "the bridge never subscribed"
            cmd_vel = Sender(session, f"0/robot_0/cmd_vel/{TWIST}")

            def driving() -> bool:
                cmd_vel.put(twist(0.1, 0.0))
                with lock:
                    return len(commands) >= 5
            # robot 0 joins on its first good Twist; then every tick's first one is its command
            assert _wait(driving, 60.0), up.output()
            cmd_vel.put(twist(1e300, 0.0))
            cmd_vel.put(twist(0.1, math.nan))
            cmd_vel.put(twist(0.0, 1e300))
            cmd_vel.put(twist(0.1, 0.0), attach=False)
            cmd_vel.put(b"\x00\x01\x00\x00" + bytes(10_000))
            cmd_vel.put(b"\x00\x00\x00\x00" + bytes(48))   # big-endian CDR: not what rmw_zenoh puts
            for _ in range(FLOOD):
                cmd_vel.put(twist(0.2, 0.5))
            time.sleep(1.0)
        finally:
            session.close()
        up.proc.send_signal(signal.SIGTERM)
        code, _, err = up.wait(timeout=60)
        log = (up.logs / "ros2.log").read_text()
    assert code == 0, err
    assert "Traceback" not in log
    summary = _summary(log, "driven")
    drops = summary["drops"]
    assert drops["too fast"] == 2 and drops["not finite"] == 1, drops
    assert drops["no attachment"] == 1 and drops["bad size"] == 1 and drops["not CDR little-endian"] == 1, drops
    assert drops["over budget"] >= FLOOD // 2, drops   # a tick admits at most 8 of the flood
    assert "commands from cmd_vel" in log and "dropped" in log.splitlines()[-1]
    with lock:
        velocities = np.array([c.velocity for c in commands])
    assert 0 < len(velocities) <= summary["driven"]["commands"]
    assert np.isfinite(velocities).all() and np.abs(velocities).max() <= 0.5
    assert len({c.tick for c in commands}) == len(commands), "two commands for one tick"


def test_bad_scans_and_odometry_are_bounded_by_a_ros2_robot(tmp_path):
    twists: list[bytes] = []
    lock = threading.Lock()

    def keep(sample) -> None:
        with lock:
            twists.append(sample.payload.to_bytes())

    # a run for its router and its leader (γ); the ROS 2 robot is robot 7 of kobuki, which this run lacks
    with swarm_up(tmp_path, "kobuki", "--open", "--robots", "1", "--mode", "realtime", "--duration", "inf") as up, \
            Started(tmp_path / "robot") as started:
        session = observer(up)
        leaders = threading.Event()
        try:
            session.declare_subscriber(f"0/hostile/cmd_vel/{TWIST}", keep)
            session.declare_subscriber(KEYS.leader, lambda _sample: leaders.set())
            robot = started.start("robot", ["robot", "--id", "7", "--ros2", "--namespace", "/hostile",
                                            "--scenario", "kobuki", "--connect", up.endpoint])
            assert _wait(lambda: _subscribed(session, "%hostile%odom"), 30.0), started.log("robot")
            assert leaders.wait(60.0), "the run's leader never spoke"
            status = subprocess.run([sys.executable, "-m", "swarm.cli", "status", "--connect", up.endpoint, "--json"],
                                    capture_output=True, text=True, timeout=60)
            assert 7 in json.loads(status.stdout)["robots"], status.stdout + status.stderr   # it holds its token
            scan, odom = Sender(session, f"0/hostile/scan/{SCAN}"), Sender(session, f"0/hostile/odom/{ODOM}")
            scan.put(b"\x00\x01\x00\x00" + bytes(10 * 1024 * 1024))        # a 10 MB scan
            scan.put(laser(np.full(360, 2.0)), attach=False)
            scan.put(b"\x00\x01\x00\x00" + b"\xff" * 64)                   # not a LaserScan
            for _ in range(SCAN_FLOOD):   # a flood: what a second holds beyond the budget is not even read
                scan.put(b"\x00\x01\x00\x00" + b"\xff" * 64)
            time.sleep(1.1)   # the budget's next second, for the good scan below
            odom.put(odometry(math.nan, 0.0))
            odom.put(odometry(1e9, 0.0))                                   # far outside the world
            ranges = np.full(360, 4.0)
            ranges[:NAN_BEAMS] = np.nan
            ranges[180] = 0.5
            odom.put(odometry(-1.0, 0.0))
            time.sleep(0.2)   # zenoh may hand the two topics over on two threads: the odometry first
            scan.put(laser(ranges))
            assert _wait(lambda: any(_moving(p) for p in _copy(twists, lock)), 10.0)   # γ, odometry, a scan: a step
            time.sleep(1.0)   # the inputs stop: a zero Twist
            robot.send_signal(signal.SIGTERM)
            assert robot.wait(timeout=30) == 0
        finally:
            session.close()
        up.proc.send_signal(signal.SIGTERM)
        up.wait(timeout=60)
    log = started.log("robot")
    assert "Traceback" not in log
    summary = json.loads(log.strip().splitlines()[-1])
    drops = summary["drops"]
    assert drops["too large"] == 1 and drops["no attachment"] == 1, drops
    assert drops["over budget"] >= 1 and drops["not CDR"] + drops["over budget"] == 1 + SCAN_FLOOD, drops
    assert drops["not finite"] == 1 and drops["out of bounds"] == 1, drops
    assert summary["ros2"]["beams read as misses"] == NAN_BEAMS
    assert summary["ros2"]["steps"] >= 1 and summary["ros2"]["zero twists"] >= 1
    assert "zero Twist on /hostile/cmd_vel" in log
    with lock:
        for payload in twists:
            message = _read_twist(payload)
            assert all(math.isfinite(v) for v in (message.linear.x, message.linear.y, message.angular.z))
