"""`swarm ros2` beside a real `swarm up`: what a ROS 2 machine with rmw_zenoh would see on the router,
read by a plain zenoh session in rmw_zenoh's key format, its attachments parsed and its payloads
decoded by rosbags' own deserialiser (real processes, real zenoh on loopback).

The key expressions and tokens expected here follow rmw_zenoh_cpp/src/detail/liveliness_utils.cpp
and type_support_common.cpp; the type hashes are ROS 2 Jazzy's published RIHS01 hashes."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import pytest

pytest.importorskip("rosbags")

from processes import Started, observer, swarm_up  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import nav_msgs__msg__Odometry as Odometry  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import sensor_msgs__msg__LaserScan as LaserScan  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import tf2_msgs__msg__TFMessage as TFMessage  # noqa: E402

from swarm.keys import Keys  # noqa: E402
from swarm.messages import Sense  # noqa: E402
from swarm.tools.ros2.bridge import domain_of  # noqa: E402
from swarm.tools.ros2.rmw import Attachment  # noqa: E402

if TYPE_CHECKING:
    from rosbags.typesys.store import Msg

pytestmark = pytest.mark.integration
KEYS = Keys()
READER = get_typestore(Stores.ROS2_JAZZY)
M = TypeVar("M", bound="Msg")
DOMAIN = 5
SCAN_KEY = (f"{DOMAIN}/robot_0/scan/sensor_msgs::msg::dds_::LaserScan_/"
            "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828")
ODOM_KEY = (f"{DOMAIN}/robot_1/odom/nav_msgs::msg::dds_::Odometry_/"
            "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0")
TF_KEY = (f"{DOMAIN}/tf/tf2_msgs::msg::dds_::TFMessage_/"
          "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087")
CLOCK_KEY = (f"{DOMAIN}/clock/rosgraph_msgs::msg::dds_::Clock_/"
             "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564")
LEADER_KEY = f"{DOMAIN}/swarm/leader/nav_msgs::msg::dds_::Odometry_/" + ODOM_KEY.rsplit("/", 1)[1]
# @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<qos>]
TOKEN = re.compile(rf"@ros2_lv/{DOMAIN}/[0-9a-f]+/(\d+)/(\d+)/(NN|MP|MS)/%/%/([A-Za-z0-9_]+)"
                   r"(?:/([^/]+)/([a-z0-9_]+::msg::dds_::[A-Za-z0-9]+_)/(RIHS01_[0-9a-f]{64})/([0-9:,]*))?")


class Samples:
    """Samples per key (payload, attachment), collected by zenoh callbacks."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.by_key: dict[str, list[tuple[bytes, bytes | None]]] = {}

    def put(self, sample) -> None:
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
        with self.lock:
            self.by_key.setdefault(str(sample.key_expr), []).append((sample.payload.to_bytes(), attachment))

    def count(self, key: str) -> int:
        with self.lock:
            return len(self.by_key.get(key, []))


def _decode(data: bytes, kind: type[M]) -> M:
    """READER's reading of data as kind (one of rosbags' Jazzy message classes, whose __msgtype__
    names the type): rosbags types the result as object, so it is checked to be that class."""
    msg = READER.deserialize_cdr(data, kind.__msgtype__)
    assert isinstance(msg, kind)
    return msg


def _attached(attachment: bytes | None) -> bytes:
    assert attachment is not None, "a sample without rmw_zenoh's attachment"
    return attachment


def _tokens(session) -> list[str]:
    return [str(r.ok.key_expr) for r in session.liveliness().get(f"@ros2_lv/{DOMAIN}/**", timeout=5.0) if r.ok]


def _wait(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_a_laser_run_is_three_ros2_robots_on_its_router(tmp_path, mode):
    with swarm_up(tmp_path, "kobuki", "--open", "--robots", "3", "--mode", mode, "--duration", "inf") as up, \
            Started(tmp_path / "bridge") as started:
        session = observer(up)
        try:
            ros, world = Samples(), {}
            world_lock = threading.Lock()

            def keep_sense(sample) -> None:
                sense = Sense.unpack(sample.payload.to_bytes())
                with world_lock:
                    world[sense.time] = sense

            for key in (SCAN_KEY, ODOM_KEY, TF_KEY, CLOCK_KEY, LEADER_KEY):
                session.declare_subscriber(key, ros.put)
            session.declare_subscriber(KEYS.sense(0), keep_sense)
            env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN)}
            bridge = started.command("ros2", [sys.executable, "-m", "swarm.cli", "ros2", "--connect", up.endpoint,
                                              "--scenario", "kobuki"], env=env)
            assert _wait(lambda: ros.count(SCAN_KEY) >= 15 and ros.count(TF_KEY) >= 5, 60.0), \
                (ros.by_key.keys(), started.log("ros2"))
            tokens = _tokens(session)
            # hostile senses on a robot the run does not have: bounded, counted, never published
            session.put(KEYS.sense(99), sample_sense(world, world_lock))
            session.put(KEYS.sense(99), b"\x93not a sense")
            time.sleep(0.5)
            bridge.send_signal(signal.SIGTERM)
            assert bridge.wait(timeout=30) == 0, started.log("ros2")
            gone = _wait(lambda: not _tokens(session), 10.0)
        finally:
            session.close()
        up.proc.send_signal(signal.SIGTERM)
        up.wait(timeout=60)
    log = started.log("ros2")
    assert "Traceback" not in log
    summary = json.loads(next(line for line in log.splitlines() if '"drops"' in line).split(" INFO ", 1)[1])
    assert summary["drops"].get("unknown robot") == 1 and sum(summary["drops"].values()) == 2, summary
    assert summary["published"]["scan"] >= 15   # at least the robot-0 scans the test saw

    # the graph: a node per robot and the bridge's, a publisher per topic, in rmw_zenoh's format
    unparsed = [t for t in tokens if TOKEN.fullmatch(t) is None]
    assert not unparsed, unparsed
    parsed = [m for t in tokens if (m := TOKEN.fullmatch(t)) is not None]
    nodes = {m[4] for m in parsed if m[3] == "NN"}
    assert nodes == {"robot_0", "robot_1", "robot_2", "swarm_bridge"}
    publishers = {(m[4], m[5], m[6]) for m in parsed if m[3] == "MP"}
    for i in range(3):
        assert (f"robot_{i}", f"%robot_{i}%scan", "sensor_msgs::msg::dds_::LaserScan_") in publishers
        assert (f"robot_{i}", f"%robot_{i}%odom", "nav_msgs::msg::dds_::Odometry_") in publishers
    assert {("swarm_bridge", "%tf", "tf2_msgs::msg::dds_::TFMessage_"),
            ("swarm_bridge", "%clock", "rosgraph_msgs::msg::dds_::Clock_"),
            ("swarm_bridge", "%swarm%leader", "nav_msgs::msg::dds_::Odometry_")} <= publishers
    assert all(m[8] == "::,10:,:,:,," or m[8] == "::,100:,:,:,," for m in parsed if m[3] == "MP")
    # a publisher's node id is its node's own
    node_ids = {m[4]: m[1] for m in parsed if m[3] == "NN"}
    assert all(m[1] == node_ids[m[4]] for m in parsed if m[3] == "MP")
    assert gone, "the bridge's tokens outlived it"

    # scans: a valid 33-byte attachment, sequence numbers from 1 up, one GID; the world's scan inside
    scans = ros.by_key[SCAN_KEY]
    attachments = [Attachment.unpack(_attached(a)) for _, a in scans]
    sequences = [a.sequence for a in attachments]
    assert sequences == sorted(set(sequences)) and sequences[0] >= 1
    assert len({a.gid for a in attachments}) == 1
    assert all(abs(a.stamp_ns - time.time_ns()) < 600e9 for a in attachments)
    matched = 0
    for payload, _ in scans:
        msg = _decode(payload, LaserScan)
        assert msg.header.frame_id == "robot_0/laser"
        seconds = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with world_lock:
            sense = next((s for t, s in world.items() if abs(t - seconds) < 1e-6), None)
        if sense is None:
            continue
        matched += 1
        scan = sense.scan
        assert scan is not None   # the bridge publishes a /scan only from a sense that has one
        np.testing.assert_array_equal(msg.ranges, scan.ranges)
        assert msg.angle_min == pytest.approx(scan.start, abs=1e-6)
        assert msg.angle_increment == pytest.approx(scan.increment, rel=1e-6)
        assert msg.angle_max == pytest.approx(scan.start + scan.increment * (len(scan.ranges) - 1), abs=1e-5)
        assert msg.range_min == pytest.approx(scan.range_min)
        assert msg.range_max == pytest.approx(scan.range_max)
    assert matched >= 5

    for key, ros_type in ((ODOM_KEY, "nav_msgs/msg/Odometry"), (TF_KEY, "tf2_msgs/msg/TFMessage"),
                          (CLOCK_KEY, "rosgraph_msgs/msg/Clock"), (LEADER_KEY, "nav_msgs/msg/Odometry")):
        assert ros.by_key.get(key), key
        for payload, attachment in ros.by_key[key]:
            assert len(_attached(attachment)) == 33
            READER.deserialize_cdr(payload, ros_type)
    odom = _decode(ros.by_key[ODOM_KEY][-1][0], Odometry)
    assert (odom.header.frame_id, odom.child_frame_id) == ("world", "robot_1")
    tf = _decode(ros.by_key[TF_KEY][-1][0], TFMessage)
    assert {t.child_frame_id for t in tf.transforms} == {"robot_0", "robot_1", "robot_2", "robot_0/laser",
                                                         "robot_1/laser", "robot_2/laser"}


def sample_sense(world: dict, lock: threading.Lock) -> bytes:
    """A real sense of robot 0, renumbered as robot 99 (which the run does not have)."""
    with lock:
        sense = next(iter(world.values()))
    return Sense(robot=99, tick=sense.tick, time=sense.time, dt=sense.dt, pose=sense.pose,
                 velocity=sense.velocity, points=sense.points, scan=sense.scan).pack()


def test_the_domain_comes_from_the_flag_then_ros_domain_id():
    assert domain_of(None, {}) == 0
    assert domain_of(None, {"ROS_DOMAIN_ID": "7"}) == 7
    assert domain_of(3, {"ROS_DOMAIN_ID": "7"}) == 3


@pytest.mark.parametrize("argv, env, needle", [
    (["--ros-domain", "300"], {}, "--ros-domain: 300 is not in 0"),
    ([], {"ROS_DOMAIN_ID": "seven"}, "ROS_DOMAIN_ID: not a number"),
])
def test_a_bad_domain_is_one_line_and_exit_2(argv, env, needle):
    result = subprocess.run([sys.executable, "-m", "swarm.cli", "ros2", "--connect", "tcp/127.0.0.1:9", *argv],
                            capture_output=True, text=True, timeout=60, env={**os.environ, **env})
    assert result.returncode == 2
    assert needle in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
