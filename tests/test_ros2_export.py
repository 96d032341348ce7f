"""`swarm export ros2` of a real kobuki recording, read back with an independent ROS 2 MCAP reader
(mcap-ros2-support: its own ros2msg parser and CDR decoder), every payload also decoded by rosbags."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("mcap_ros2")

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from swarm.keys import message_type  # noqa: E402
from swarm.messages import Command, Sense  # noqa: E402
from swarm.tools.record.mcap_file import RecordingWriter, read_recording  # noqa: E402

ROBOTS = 3
READER = get_typestore(Stores.ROS2_JAZZY)


def _swarm(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarm.cli", *argv], capture_output=True, text=True, timeout=300)


def _decoded(path):
    """(schema, channel, message, decoded message) of every message, by mcap-ros2-support."""
    with open(path, "rb") as f:
        yield from make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()


@pytest.fixture(scope="module")
def kobuki(tmp_path_factory):
    folder = tmp_path_factory.mktemp("kobuki")
    recording = folder / "run.mcap"
    done = _swarm("sim", "kobuki", "--robots", str(ROBOTS), "--duration", "1", "--record", str(recording))
    assert done.returncode == 0, done.stderr
    bag = folder / "run.ros2.mcap"
    done = _swarm("export", "ros2", str(recording), str(bag))
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    return recording, bag


def test_every_message_decodes_with_an_independent_reader_and_scans_are_the_worlds(kobuki):
    recording, bag = kobuki
    with open(bag, "rb") as f:
        header = make_reader(f).get_header()
    assert header.profile == "ros2"
    senses = {}
    commands: dict[int, list[Command]] = {}
    for m in read_recording(recording).messages:
        if message_type(m.topic) == "sense":
            s = Sense.unpack(m.data)
            senses[s.robot, s.time] = s
        elif message_type(m.topic) == "cmd":
            c = Command.unpack(m.data)
            commands.setdefault(c.robot, []).append(c)
    counts: Counter[str] = Counter()
    scans = 0
    twists: dict[int, list] = {}
    for schema, channel, message, msg in _decoded(bag):
        topic = channel.topic
        assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
        counts[topic] += 1
        READER.deserialize_cdr(message.data, schema.name)   # and rosbags too
        if topic.endswith("/scan"):
            robot = int(topic.split("/")[1].removeprefix("robot_"))
            seconds = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            sense = next(s for (r, t), s in senses.items() if r == robot and abs(t - seconds) < 1e-6)
            assert msg.header.frame_id == f"robot_{robot}/laser"
            scan = sense.scan
            assert scan is not None   # a /scan is exported only from a sense that has one
            np.testing.assert_array_equal(np.asarray(msg.ranges, dtype=np.float32), scan.ranges)
            assert msg.angle_min == pytest.approx(scan.start, abs=1e-6)
            assert msg.angle_increment == pytest.approx(scan.increment, rel=1e-6)
            assert msg.range_max == pytest.approx(scan.range_max)
            scans += 1
        elif topic.endswith("/cmd_vel"):
            twists.setdefault(int(topic.split("/")[1].removeprefix("robot_")), []).append(msg)
    expected = {"/tf", "/clock", "/swarm/leader"} | {f"/robot_{i}/{t}" for i in range(ROBOTS)
                                                      for t in ("scan", "odom", "cmd_vel")}
    assert set(counts) == expected
    assert scans == sum(1 for s in senses.values() if s.scan is not None) and scans >= ROBOTS * 10
    for robot, sent in commands.items():   # every command as it went out: (v, omega) of the unicycle
        got = [(t.linear.x, t.angular.z) for t in twists[robot]]
        assert got == [(float(c.velocity[0]), float(c.velocity[1])) for c in sent]


def test_a_hostile_recording_is_exported_without_what_is_bad(tmp_path):
    source = tmp_path / "bad.mcap"
    writer = RecordingWriter(source, {"scenario": ""})
    sense = Sense(robot=1, tick=0, time=0.0, dt=0.1, pose=np.zeros(3), velocity=np.zeros(2), points=np.zeros((0, 2)))
    writer.add("swarm/robot/1/sense", sense.pack(), 10)
    writer.add("swarm/robot/2/sense", sense.pack(), 11)           # robot 1's sense on robot 2's key
    writer.add("swarm/robot/3/sense", b"\x93junk", 12)
    writer.add("swarm/robot/4/cmd", b"\xc1", 13)
    writer.close()
    target = tmp_path / "out.mcap"
    done = _swarm("export", "ros2", str(source), str(target))
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    assert "left out" in done.stderr and "id mismatch" in done.stderr
    topics = Counter(channel.topic for _, channel, _, _ in _decoded(target))
    assert topics == {"/robot_1/odom": 1}


def test_a_file_that_is_not_mcap_is_one_line_and_exit_2(tmp_path):
    source = tmp_path / "not.mcap"
    source.write_bytes(b"hello")
    done = _swarm("export", "ros2", str(source), str(tmp_path / "out.mcap"))
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


BLOCK_ROSBAGS = ("import sys; sys.modules['rosbags'] = None; from swarm.cli import main; "
                 "sys.exit(main(sys.argv[1:]))")


@pytest.mark.parametrize("argv", [["ros2", "--connect", "tcp/127.0.0.1:9"], ["export", "ros2", "IN", "OUT"]])
def test_without_the_ros2_extra_a_ros2_verb_says_so_in_one_line(tmp_path, argv):
    """An install without rosbags (here: its import refused) runs every other verb and says what a ROS 2 one needs."""
    if argv[0] == "export":
        source = tmp_path / "in.mcap"
        RecordingWriter(source, {"scenario": ""}).close()
        argv = ["export", "ros2", str(source), str(tmp_path / "out.mcap")]
    done = subprocess.run([sys.executable, "-c", BLOCK_ROSBAGS, *argv], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert "swarm-flocking[ros2]" in done.stderr and len(done.stderr.strip().splitlines()) == 1
