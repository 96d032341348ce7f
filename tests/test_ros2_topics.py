"""The ROS 2 topic table (tools/ros2/topics.py) is the one the bridge, the robot brain and the
recorder bound by, and its sizes hold the largest message the swarm puts of each type: checked
against rosbags' own serialisation, not against the formulas they are derived with."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest
from processes import free_port

pytest.importorskip("rosbags")

from swarm.messages import Leader, Scan, Sense, WorldState  # noqa: E402
from swarm.tools.contract import ros2_topics_table  # noqa: E402
from swarm.tools.record.mcap_file import RecordingWriter  # noqa: E402
from swarm.tools.ros2 import cdr, record, topics  # noqa: E402
from swarm.tools.ros2.bridge import Bridge, BridgeConfig  # noqa: E402
from swarm.tools.ros2.drive import TWIST_BODY, CommandLimits  # noqa: E402
from swarm.tools.ros2.rmw import qos_chunk, topic_key  # noqa: E402
from swarm.transport import MAX_MESSAGE_BYTES, open_session  # noqa: E402

DOCS = Path(__file__).resolve().parent.parent / "docs"
LONGEST_FRAME = "f" * topics.FRAME_CHARS


def _key(row: topics.Topic, robot: int = 0) -> str:
    return topic_key(0, row.of(robot) if row.per_robot else row.topic, row.ros_type, cdr.type_hash(row.ros_type))


def test_docs_ros2_has_the_topic_table():
    assert ros2_topics_table() in (DOCS / "ros2.md").read_text(), \
        "docs/ros2.md: the topic table is out of date (swarm contract prints it)"


def test_a_scan_of_as_many_beams_as_a_scenario_may_have_fits_its_row():
    types = cdr.typestore().types
    n = topics.beams_bound()
    ranges = np.zeros(n, dtype=np.float32)
    message = types[cdr.LASER_SCAN](
        header=types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=2),
                                            frame_id=LONGEST_FRAME),
        angle_min=0.0, angle_max=1.0, angle_increment=0.1, time_increment=0.0, scan_time=0.0, range_min=0.0,
        range_max=1.0, ranges=ranges, intensities=ranges)
    size = len(cdr.serialize(message, cdr.LASER_SCAN))
    assert size <= topics.SCAN.max_bytes <= size + 16   # the bound, and no looser than padding
    # the bridge's own scans (no intensities, its frame) fit too
    scan = Scan(start=0.0, increment=2 * np.pi / n, range_min=0.02, range_max=4.0, ranges=ranges)
    assert len(cdr.laser_scan(1e6, topics.robots_bound() - 1, scan)) <= topics.SCAN.max_bytes


def test_an_odometry_with_the_longest_frames_fits_its_row():
    size = len(cdr.odometry(1e6, LONGEST_FRAME, LONGEST_FRAME, 1.0, 2.0, 0.3, 0.1, 0.2, 0.5))
    assert size <= topics.ODOM.max_bytes <= size + 16   # at most the padding it may need
    assert topics.LEADER.max_bytes == topics.ODOM.max_bytes


@pytest.mark.parametrize("robots", [1, 10, 1000, 12345])
def test_the_bridges_tf_of_n_robots_fits_its_bound(robots):
    poses = [(i, 1.0, 2.0, 0.5) for i in range(robots)]
    size = len(cdr.tf_message(1e6, poses))
    assert size <= topics.tf_bytes(robots) <= 1.3 * size   # frames counted at their longest


def test_the_robot_bound_is_what_one_tf_can_carry_through_the_transport():
    n = topics.robots_bound()
    assert topics.tf_bytes(n) <= MAX_MESSAGE_BYTES < topics.tf_bytes(n + 1)
    assert topics.TF.max_bytes == topics.tf_bytes(n)


def test_twist_and_clock_rows_are_their_exact_sizes():
    twist = len(cdr.twist(0.1, 0.2))
    assert twist == len(cdr.planar_twist(0.1, 0.2)) == topics.CMD_VEL.max_bytes == 4 + TWIST_BODY.size
    assert len(cdr.clock(12.5)) == topics.CLOCK_TOPIC.max_bytes


def test_every_key_finds_its_row_and_nothing_else_does():
    for row in topics.TOPICS:
        assert record.topic_of_key(_key(row, 7)) is row
    twist = cdr.type_hash(cdr.TWIST)
    for other in (topic_key(0, "/robot_03/cmd_vel", cdr.TWIST, twist),
                  topic_key(0, "/robot_x/cmd_vel", cdr.TWIST, twist), topic_key(0, "/tf", cdr.TWIST, twist),
                  topic_key(0, "/chatter", cdr.STRING, "RIHS01_00"), "0/short",
                  "0/robot_٣/cmd_vel/geometry_msgs::msg::dds_::Twist_/h"):
        assert record.topic_of_key(other) is topics.OTHER, other


def _lane(tmp_path: Path, robots: int | None = 2) -> record.Ros2Lane:
    return record.Ros2Lane(RecordingWriter(tmp_path / "r.mcap", {"scenario": ""}), 0, robots)


def test_the_recorder_takes_each_rows_size_and_rate(tmp_path):
    lane = _lane(tmp_path)
    for row in topics.TOPICS:
        key = _key(row)
        assert lane.admit(key, row.max_bytes, 0)
        assert not lane.admit(key, row.max_bytes + 1, 0)
    assert lane.drops["too large"] == len(topics.TOPICS)
    clock = _key(topics.CLOCK_TOPIC)
    budget = int(4 * topics.CLOCK_TOPIC.recorder_hz())
    taken = sum(lane.admit(clock, 12, 1) for _ in range(budget + 5))
    assert taken == budget and lane.drops["over budget"] == 5
    other = topic_key(0, "/chatter", cdr.STRING, "RIHS01_00")
    assert lane.admit(other, topics.OTHER.max_bytes, 0)
    assert not lane.admit(other, topics.OTHER.max_bytes + 1, 0)


def test_the_recorders_keys_of_undeclared_topics_are_capped(tmp_path):
    lane = _lane(tmp_path)
    taken = sum(lane.admit(f"0/junk_{i}/std_msgs::msg::dds_::String_/RIHS01_00", 10, 0)
                for i in range(topics.OTHER_KEYS + 50))
    assert taken == topics.OTHER_KEYS and lane.drops["too many keys"] == 50
    assert lane.admit(_key(topics.ODOM, 1), 10, 0)   # the declared topics still have their room


def _attachment(gid: int = 0) -> bytes:
    return bytes(8) + bytes(8) + bytes([16]) + gid.to_bytes(16, "little")


def test_the_recorders_ros2_channels_keep_to_their_share_of_mcaps_ids(tmp_path):
    """A sender inventing keys (or GIDs) fills at most the ROS 2 lane's share of MCAP's channel
    ids: the swarm's own keys keep the rest."""
    assert topics.max_channels(2) == 2 * 3 + 3 + topics.OTHER_KEYS
    lane = _lane(tmp_path, robots=None)
    assert lane.max_channels == record.MCAP_SHARE < topics.max_channels()
    for i in range(record.MCAP_SHARE + 10):
        lane.add(f"0/junk_{i}/std_msgs::msg::dds_::String_/RIHS01_00", b"x", _attachment(), 1)
    assert lane.count == record.MCAP_SHARE and lane.drops["too many keys"] == 10
    assert lane.recording.add("swarm/world/events", b"x", 1) is True   # the swarm's lane still has its ids


def test_the_recorder_keeps_a_few_publishers_of_one_key_apart_and_no_more(tmp_path):
    lane = _lane(tmp_path)
    key = _key(topics.CMD_VEL)
    for gid in range(10):
        lane.add(key, b"x", _attachment(gid), 1)
    assert lane.count == topics.PUBLISHERS_PER_KEY and lane.drops["too many publishers"] == 10 - lane.count
    lane.add(key, b"x", _attachment(0), 2)   # a publisher it keeps goes on being recorded
    assert lane.count == topics.PUBLISHERS_PER_KEY + 1


def test_a_key_is_a_declared_topics_only_with_its_types_hash_a_real_name_and_a_robot_of_the_run():
    scan = topics.SCAN
    assert record.topic_of_key(_key(scan, 1), robots=2) is scan
    assert record.topic_of_key(_key(scan, 2), robots=2) is topics.OTHER     # not a robot of the run
    assert record.topic_of_key(topic_key(0, "/robot_1/scan", scan.ros_type, "RIHS01_" + "0" * 64)) is topics.OTHER
    mangled = _key(scan, 1).replace("robot_1/scan", "robot_1%scan")
    assert record.topic_of_key(mangled) is topics.OTHER                       # rmw_zenoh's data keys keep '/'
    assert record.topic_of_key(_key(scan, 10 ** 9)) is topics.OTHER


def test_a_topic_added_to_the_table_is_bounded_by_its_row(tmp_path, monkeypatch):
    row = topics.Topic(name="imu", topic="/robot_{robot}/imu", ros_type=cdr.STRING, writers=(topics.DRIVER,),
                       readers=(topics.RECORDER,), max_bytes=100, what="a new topic")
    monkeypatch.setattr(topics, "TOPICS", (*topics.TOPICS, row))
    assert topics.max_channels(2) == 2 * 4 + 3 + topics.OTHER_KEYS
    lane = _lane(tmp_path)
    key = topic_key(0, "/robot_1/imu", cdr.STRING, cdr.type_hash(cdr.STRING))
    assert record.topic_of_key(key) is row
    assert lane.admit(key, 100, 0) and not lane.admit(key, 101, 0)


def test_the_bridge_declares_and_counts_every_row_it_writes():
    """A real Bridge on a real zenoh session, given a state, γ and a laser robot's sense message:
    it puts exactly the table's bridge rows, on the keys and QoS the table gives, and counts
    them by row."""
    config = BridgeConfig(domain=3, max_robots=2, prefix="swarm", drive=frozenset({1}),
                          limits=CommandLimits(model="point", max_speed=1.0, offset=0.1))
    options = argparse.Namespace(zenoh_mode="peer", connect=[], listen=[f"tcp/127.0.0.1:{free_port()}"],
                                 zenoh_config=None, multicast_scouting=False)
    with open_session(options) as session:
        ros2 = Bridge(session, config)
        ros2.subscribe()
        scan = Scan(start=0.0, increment=np.pi / 2, range_min=0.02, range_max=4.0, ranges=np.ones(4, np.float32))
        ros2.put_state(WorldState(tick=1, time=0.1, q=np.zeros((2, 2)), p=np.zeros((2, 2)), alive=np.ones(2, np.uint8)))
        ros2.put_leader(Leader(tick=1, time=0.1, q=np.zeros(2), p=np.zeros(2)))
        ros2.put_sense(Sense(robot=0, tick=1, time=0.1, dt=0.1, pose=np.zeros(3), velocity=np.zeros(2),
                             points=np.zeros((0, 2)), scan=scan), "swarm/robot/0/sense")
        ros2.publish()
        written = [row for row in topics.TOPICS if topics.BRIDGE in row.writers]
        assert ros2.published == {row.name: 1 for row in written}
        keys = {topic_key(3, row.of(0) if row.per_robot else row.topic, row.ros_type, cdr.type_hash(row.ros_type))
                for row in written}
        keys.add(topic_key(3, topics.ODOM.of(1), topics.ODOM.ros_type, cdr.type_hash(topics.ODOM.ros_type)))
        assert set(ros2.graph._publishers) == keys
        assert ros2.tf.token.endswith(f"/{qos_chunk(topics.TF.qos)}") and topics.TF.qos.depth == 100
