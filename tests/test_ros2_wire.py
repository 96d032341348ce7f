"""rmw_zenoh's wire format (tools/ros2/rmw.py) and the CDR the bridge publishes (tools/ros2/cdr.py),
checked against the published values, not against our own encoder.

Sources of the expected values written in below:
* the topic key expression: rmw_zenoh_cpp/src/detail/liveliness_utils.cpp (TopicInfo: domain, the
  topic with its slashes stripped, the type, the type hash) and type_support_common.cpp
  (``<namespace>::dds_::<Name>_``);
* the liveliness tokens: liveliness_utils.cpp (``@ros2_lv``, the chunk order of Entity's constructor,
  NN/MP/MS, '/' mangled to '%', qos_to_keyexpr's fields);
* the attachment: rmw_zenoh's AttachmentData of its Zenoh 1.x releases (attachment_helpers.hpp as the
  Jazzy API docs give it: sequence number, source timestamp, 16-byte GID), serialised field by field:
  int64 LE, int64 LE, a length byte, the bytes (older releases sent named text fields instead);
* the RIHS01 hashes: those ROS 2 Jazzy's rosidl generates for its interfaces, as they appear in the
  rmw_zenoh key expressions of ROS 2 systems (String's on /chatter: `ros2 topic pub /chatter`), here
  written out, not computed, so that rosbags' own hashing is what is tested.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, TypeVar

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.typesys import Stores, get_typestore  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import geometry_msgs__msg__PoseStamped as PoseStamped  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import geometry_msgs__msg__Twist as Twist  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import nav_msgs__msg__Odometry as Odometry  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import rosgraph_msgs__msg__Clock as Clock  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import sensor_msgs__msg__LaserScan as LaserScan  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__String as String  # noqa: E402
from rosbags.typesys.stores.ros2_jazzy import tf2_msgs__msg__TFMessage as TFMessage  # noqa: E402

from swarm.messages import Leader, Scan  # noqa: E402
from swarm.tools.ros2 import cdr  # noqa: E402
from swarm.tools.ros2.rmw import (  # noqa: E402
    ATTACHMENT_SIZE,
    Attachment,
    Node,
    Publisher,
    Qos,
    WireError,
    dds_type_name,
    mangle,
    topic_key,
)

if TYPE_CHECKING:
    from rosbags.typesys.store import Msg

PUBLISHED_RIHS01 = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "sensor_msgs/msg/LaserScan": "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
    "geometry_msgs/msg/Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "tf2_msgs/msg/TFMessage": "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    "rosgraph_msgs/msg/Clock": "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
    "geometry_msgs/msg/PoseStamped": "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
}
# An independent reader: rosbags' own deserialiser, its own store (not cdr.py's cache).
READER = get_typestore(Stores.ROS2_JAZZY)
M = TypeVar("M", bound="Msg")


def _decode(data: bytes, kind: type[M]) -> M:
    """READER's reading of data as kind (one of rosbags' Jazzy message classes, whose __msgtype__
    names the type): rosbags types the result as object, so it is checked to be that class."""
    msg = READER.deserialize_cdr(data, kind.__msgtype__)
    assert isinstance(msg, kind)
    return msg


@pytest.mark.parametrize("ros_type", sorted(PUBLISHED_RIHS01))
def test_type_hashes_are_the_published_ones(ros_type):
    assert cdr.type_hash(ros_type) == PUBLISHED_RIHS01[ros_type]


def test_every_type_the_bridge_speaks_has_a_published_hash():
    assert set(cdr.TYPES) == set(PUBLISHED_RIHS01)


def test_the_topic_key_expression_is_rmw_zenohs():
    assert dds_type_name("sensor_msgs/msg/LaserScan") == "sensor_msgs::msg::dds_::LaserScan_"
    assert (topic_key(0, "/chatter", "std_msgs/msg/String", PUBLISHED_RIHS01["std_msgs/msg/String"])
            == "0/chatter/std_msgs::msg::dds_::String_/"
               "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")
    # inner slashes stay: a namespaced topic is a deeper key
    assert (topic_key(7, "/robot_3/scan", "sensor_msgs/msg/LaserScan", "RIHS01_x")
            == "7/robot_3/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_x")


@pytest.mark.parametrize("topic", ["", "/", "a//b", "/robot_*/scan", "/a/$b"])
def test_a_topic_that_is_no_key_is_refused(topic):
    with pytest.raises(WireError):
        topic_key(0, topic, "std_msgs/msg/String", "RIHS01_x")


def test_a_domain_out_of_range_is_refused():
    with pytest.raises(WireError):
        topic_key(233, "/chatter", "std_msgs/msg/String", "RIHS01_x")
    with pytest.raises(WireError):
        topic_key(-1, "/chatter", "std_msgs/msg/String", "RIHS01_x")


def test_the_liveliness_tokens_are_rmw_zenohs():
    node = Node(domain=0, zid="a1b2c3", node_id=4, name="robot_0")
    assert mangle("/robot_0/scan") == "%robot_0%scan"
    assert node.token() == "@ros2_lv/0/a1b2c3/4/4/NN/%/%/robot_0"
    hash_ = PUBLISHED_RIHS01["sensor_msgs/msg/LaserScan"]
    # reliable, volatile, keep last 10: only the depth differs from rmw_zenoh's defaults
    assert (node.endpoint_token("MP", 5, "/robot_0/scan", "sensor_msgs/msg/LaserScan", hash_)
            == f"@ros2_lv/0/a1b2c3/4/5/MP/%/%/robot_0/%robot_0%scan/sensor_msgs::msg::dds_::LaserScan_/{hash_}/"
               "::,10:,:,:,,")
    best_effort = Qos(reliability=2, durability=1, history=2, depth=42)
    assert (node.endpoint_token("MS", 6, "/tf", "tf2_msgs/msg/TFMessage", "RIHS01_x", best_effort)
            == "@ros2_lv/0/a1b2c3/4/6/MS/%/%/robot_0/%tf/tf2_msgs::msg::dds_::TFMessage_/RIHS01_x/2:1:2,:,:,:,,")
    namespaced = Node(domain=3, zid="ff", node_id=1, name="bridge", namespace="/swarm")
    assert namespaced.token() == "@ros2_lv/3/ff/1/1/NN/%/%swarm/bridge"
    with pytest.raises(WireError):
        node.endpoint_token("NN", 5, "/x", "std_msgs/msg/String", "RIHS01_x")


def test_the_attachment_is_33_bytes_in_rmw_zenohs_layout():
    gid = bytes(range(16))
    packed = Attachment(sequence=1, stamp_ns=1_700_000_000_123_456_789, gid=gid).pack()
    assert ATTACHMENT_SIZE == 33 and len(packed) == 33
    assert packed == (b"\x01\x00\x00\x00\x00\x00\x00\x00"                     # sequence number 1, int64 LE
                      + (1_700_000_000_123_456_789).to_bytes(8, "little")      # source timestamp, ns, int64 LE
                      + b"\x10"                                                # the GID's length, 16
                      + gid)
    assert Attachment.unpack(packed) == Attachment(sequence=1, stamp_ns=1_700_000_000_123_456_789, gid=gid)


@pytest.mark.parametrize("data", [b"", b"\x00" * 32, b"\x00" * 34, b"\x01" * 16 + b"\x0f" + b"\x00" * 16])
def test_a_malformed_attachment_is_refused(data):
    with pytest.raises(WireError):
        Attachment.unpack(data)


def test_a_publisher_numbers_its_samples_from_one_under_one_gid():
    node = Node(domain=0, zid="a1", node_id=1, name="robot_0")
    pub = Publisher(node, 2, "/robot_0/scan", cdr.LASER_SCAN, cdr.type_hash(cdr.LASER_SCAN))
    first, second = Attachment.unpack(pub.attachment(10)), Attachment.unpack(pub.attachment(20))
    assert (first.sequence, second.sequence) == (1, 2)
    assert first.gid == second.gid and len(first.gid) == 16
    other = Publisher(node, 3, "/robot_0/odom", cdr.ODOMETRY, cdr.type_hash(cdr.ODOMETRY))
    assert Attachment.unpack(other.attachment(10)).gid != first.gid


def _cdr_header(data: bytes) -> None:
    # CDR_LE encapsulation: 0x00 0x01, then two option bytes
    assert data[:4] == b"\x00\x01\x00\x00"


def test_a_scan_decodes_with_rosbags_to_the_worlds_scan():
    ranges = np.array([0.5, 1.25, 4.0, np.float32(2.2)], dtype=np.float32)
    scan = Scan(start=-2.0943951, increment=0.0061359, range_min=0.02, range_max=4.0, ranges=ranges)
    data = cdr.laser_scan(12.34, 3, scan)
    _cdr_header(data)
    msg = _decode(data, LaserScan)
    assert msg.header.frame_id == "robot_3/laser"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 340_000_000)
    assert msg.angle_min == pytest.approx(-2.0943951, abs=1e-6)
    assert msg.angle_increment == pytest.approx(0.0061359, abs=1e-7)
    assert msg.angle_max == pytest.approx(-2.0943951 + 3 * 0.0061359, abs=1e-6)
    assert msg.range_min == pytest.approx(0.02)
    assert msg.range_max == pytest.approx(4.0)
    np.testing.assert_array_equal(msg.ranges, ranges)


def test_odometry_decodes_with_its_twist_in_the_body_frame():
    data = cdr.robot_odometry(1.5, 2, np.array([1.0, -2.0, np.pi / 2]), np.array([0.0, 0.3]))
    _cdr_header(data)
    msg = _decode(data, Odometry)
    assert (msg.header.frame_id, msg.child_frame_id) == ("world", "robot_2")
    assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == (1.0, -2.0)
    q = msg.pose.pose.orientation
    assert 2 * np.arctan2(q.z, q.w) == pytest.approx(np.pi / 2)
    # heading +y and moving +y: all forward
    assert msg.twist.twist.linear.x == pytest.approx(0.3)
    assert msg.twist.twist.linear.y == pytest.approx(0.0, abs=1e-12)


def test_the_leader_decodes_as_odometry_of_q_and_p_gamma():
    leader = Leader(tick=5, time=0.5, q=np.array([3.0, 4.0]), p=np.array([0.2, -0.1]))
    msg = _decode(cdr.leader_odometry(0.5, leader), Odometry)
    assert (msg.header.frame_id, msg.child_frame_id) == ("world", "swarm/leader")
    assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == (3.0, 4.0)
    assert msg.twist.twist.linear.x == pytest.approx(0.2)
    assert msg.twist.twist.linear.y == pytest.approx(-0.1)


def test_tf_decodes_to_world_robot_and_laser_frames():
    msg = _decode(cdr.tf_message(2.0, [(0, 1.0, 2.0, 0.5), (7, -1.0, 0.0, -3.0)]), TFMessage)
    pairs = [(t.header.frame_id, t.child_frame_id) for t in msg.transforms]
    assert pairs == [("world", "robot_0"), ("robot_0", "robot_0/laser"), ("world", "robot_7"),
                     ("robot_7", "robot_7/laser")]
    assert msg.transforms[2].transform.translation.x == -1.0
    q = msg.transforms[2].transform.rotation
    assert 2 * np.arctan2(q.z, q.w) == pytest.approx(-3.0)


def test_clock_twist_string_and_pose_decode():
    clock = _decode(cdr.clock(3.000000001), Clock)
    assert (clock.clock.sec, clock.clock.nanosec) == (3, 1)
    twist = _decode(cdr.twist(0.25, -0.5), Twist)
    assert (twist.linear.x, twist.angular.z) == (0.25, -0.5)
    assert _decode(cdr.string("hello"), String).data == "hello"
    pose = _decode(cdr.pose_stamped(1.0, "world", 1.0, 2.0, 0.0), PoseStamped)
    assert (pose.header.frame_id, pose.pose.position.y, pose.pose.orientation.w) == ("world", 2.0, 1.0)


def test_a_payload_of_another_type_is_refused():
    with pytest.raises(WireError):
        cdr.deserialize(b"\x00\x01\x00\x00\x05", cdr.ODOMETRY)
