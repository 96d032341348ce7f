"""`swarm up --ros2 --record` (the recorder with --ros2): the ROS 2 topics kept as they were on the wire, beside
the swarm's own keys in the same file, read back with the mcap package and decoded with rosbags."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rosbags")

from mcap.reader import make_reader  # noqa: E402
from processes import swarm_up  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import sensor_msgs__msg__LaserScan as LaserScan  # noqa: E402

from swarm.keys import Keys  # noqa: E402
from swarm.messages import Sense  # noqa: E402

pytestmark = pytest.mark.integration
READER = get_typestore(Stores.ROS2_JAZZY)
KEYS = Keys()
# <domain>/<topic>/<pkg>::msg::dds_::<Name>_/<hash>, as rmw_zenoh names a topic's samples
TOPIC_KEY = re.compile(r"0/(.+)/([a-z0-9_]+)::msg::dds_::([A-Za-z0-9]+)_/RIHS01_[0-9a-f]{64}")


def test_the_ros2_topics_of_a_run_are_recorded_as_on_the_wire(tmp_path):
    recording = tmp_path / "run.mcap"
    with swarm_up(tmp_path, "kobuki", "--robots", "2", "--mode", "realtime", "--duration", "3", "--ros2",
                  "--record", str(recording)) as up:
        code, _, err = up.wait(timeout=120)
    assert code == 0, err
    assert "recording the ROS 2 topics of domain 0" in (up.logs / "recorder.log").read_text()

    senses: dict[tuple[int, float], Sense] = {}
    scans: list[tuple[int, LaserScan]] = []
    ros_topics: set[str] = set()
    with open(recording, "rb") as f:
        reader = make_reader(f)
        sequences: dict[int, list[int]] = {}
        for _, channel, message in reader.iter_messages():
            if channel.message_encoding != "cdr":
                if channel.topic.startswith(KEYS.prefix + "/robot/") and channel.topic.endswith("/sense"):
                    sense = Sense.unpack(message.data)
                    senses[(sense.robot, sense.time)] = sense
                continue
            match = TOPIC_KEY.fullmatch(channel.topic)
            assert match, channel.topic
            topic, package, name = match.groups()
            ros_topics.add(f"/{topic}")
            assert re.fullmatch(r"[0-9a-f]{32}", channel.metadata["gid"]), channel.metadata
            sequences.setdefault(channel.id, []).append(message.sequence)
            # the source timestamp of the attachment: the bridge's wall clock, not the log time
            assert abs(message.publish_time - message.log_time) < 5e9
            decoded = READER.deserialize_cdr(message.data, f"{package}/msg/{name}")
            if isinstance(decoded, LaserScan):
                scans.append((int(topic.split("/")[0].removeprefix("robot_")), decoded))
    assert {"/robot_0/scan", "/robot_1/scan", "/robot_0/odom", "/tf", "/clock", "/swarm/leader"} <= ros_topics
    for numbers in sequences.values():   # each publisher's, from 1, none lost on loopback
        assert numbers == list(range(1, len(numbers) + 1))
    matched = 0
    for robot, scan in scans:
        seconds = scan.header.stamp.sec + scan.header.stamp.nanosec * 1e-9
        found = next((s for (r, t), s in senses.items() if r == robot and abs(t - seconds) < 1e-6), None)
        assert found is not None and found.scan is not None
        np.testing.assert_array_equal(scan.ranges, found.scan.ranges)
        matched += 1
    assert matched >= 40   # two robots' scans of most of the run's 30 ticks

    # the file is still a swarm recording: the ROS 2 bag export reads it
    bag = tmp_path / "run.ros2.mcap"
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "export", "ros2", str(recording), str(bag)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
