"""`swarm export ros2 IN.mcap OUT.mcap`: a recording as a ROS 2 bag in MCAP storage.

The file has the ``ros2`` profile: one ``ros2msg`` schema per type (the
type's definition with its dependencies, as rosbags generates it), channels
of ``cdr`` messages named as the bridge names its topics (tools/ros2/bridge.py):
``/robot_<i>/scan``, ``/robot_<i>/odom``, ``/robot_<i>/cmd_vel``
(geometry_msgs/Twist), ``/tf``, ``/swarm/leader`` and ``/clock``. Each
recorded swarm message becomes its ROS 2 message(s) at the time it was
recorded; stamps inside are the world's simulated time.

A ``cmd_vel`` is the robot's command as it went out: for a unicycle
linear.x = v (m/s) and angular.z = ω (rad/s) in its body frame (ROS 2's
convention); a point robot has no body frame, so its p_i (m/s) is given in
world axes as linear.x, linear.y.

A recorded message is hostile: one that does not decode, whose robot is not
its key's or beyond MAX_ROS2_ROBOTS, or whose time no stamp can hold, is
left out and counted.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from dataclasses import dataclass, field

from mcap.writer import CompressionType, Writer

from swarm.keys import Keys, message_type
from swarm.messages import BadMessage, Command, Leader, Sense, WorldState
from swarm.tools.record.mcap_file import read_recording
from swarm.tools.ros2 import cdr, topics
from swarm.tools.run.preflight import export_targets

# What rosbag2's MCAP writer records of a publisher's QoS: one profile, reliable and volatile,
# keep last (rmw's enum values; durations infinite), as a ROS 2 `ros2 bag play` re-offers it.
OFFERED_QOS = """- history: 1
  depth: 10
  reliability: 1
  durability: 2
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: 1
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false
"""


@dataclass
class Exported:
    """What was written, per topic, and what was left out, per reason."""

    written: Counter[str] = field(default_factory=Counter)
    skipped: Counter[str] = field(default_factory=Counter)


class _Bag:
    """An MCAP file of ROS 2 topics: a schema per type, a channel per topic, each numbered from 1."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.sequence: Counter[int] = Counter()
        self.written: Counter[str] = Counter()

    def add(self, row: topics.Topic, robot: int | None, payload: bytes, log_time: int) -> None:
        """A sample of a topic of the table (tools/ros2/topics.py), of one robot for a per-robot one."""
        topic, ros_type = row.of(robot), row.ros_type
        channel = self.channels.get(topic)
        if channel is None:
            if ros_type not in self.schemas:
                self.schemas[ros_type] = self.writer.register_schema(
                    ros_type, "ros2msg", cdr.message_definition(ros_type).encode())
            channel = self.writer.register_channel(topic, "cdr", self.schemas[ros_type],
                                                   {"offered_qos_profiles": OFFERED_QOS,
                                                    "topic_type_hash": cdr.type_hash(ros_type)})
            self.channels[topic] = channel
        self.sequence[channel] += 1
        self.writer.add_message(channel, log_time=log_time, data=payload, publish_time=log_time,
                                sequence=self.sequence[channel])
        self.written[topic] += 1


def export(source: str, target: str) -> Exported:
    recording = read_recording(source)
    keys = Keys(recording.messages[0].topic.split("/", 1)[0]) if recording.messages else Keys()
    result = Exported()
    decoded: list[tuple[WorldState | Leader | Sense | Command, int]] = []
    headings: dict[tuple[int, int], float] = {}   # (robot, tick) -> heading, for that tick's /tf
    kinds: dict[str, type[WorldState] | type[Leader] | type[Sense] | type[Command]] = {
        "state": WorldState, "leader": Leader, "sense": Sense, "cmd": Command}
    for m in recording.messages:
        name = message_type(m.topic)
        kind = kinds.get(name) if name else None
        if kind is None:
            continue
        reason = None
        message: WorldState | Leader | Sense | Command
        try:
            message = kind.unpack(m.data)
        except BadMessage as e:
            result.skipped[e.reason] += 1
            continue
        if isinstance(message, (Sense, Command)) and keys.robot_of(m.topic) != message.robot:
            reason = "id mismatch"
        elif isinstance(message, (Sense, Command)) and not 0 <= message.robot < cdr.MAX_ROS2_ROBOTS:
            reason = "unknown robot"
        elif isinstance(message, WorldState) and len(message.q) > cdr.MAX_ROS2_ROBOTS:
            reason = "too many robots"
        elif not isinstance(message, Command) and not cdr.stampable(message.time):
            reason = "time out of range"
        if reason:
            result.skipped[reason] += 1
            continue
        if isinstance(message, Sense):
            headings[message.robot, message.tick] = float(message.pose[2])
        decoded.append((message, m.log_time))
    with open(target, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="swarm export ros2")
        bag = _Bag(writer)
        for message, log_time in decoded:
            if isinstance(message, WorldState):
                poses = [(i, float(message.q[i, 0]), float(message.q[i, 1]), headings.get((i, message.tick), 0.0))
                         for i in range(len(message.q)) if message.alive[i]]
                bag.add(topics.TF, None, cdr.tf_message(message.time, poses), log_time)
                bag.add(topics.CLOCK_TOPIC, None, cdr.clock(message.time), log_time)
            elif isinstance(message, Leader):
                bag.add(topics.LEADER, None, cdr.leader_odometry(message.time, message), log_time)
            elif isinstance(message, Sense):
                bag.add(topics.ODOM, message.robot,
                        cdr.robot_odometry(message.time, message.robot, message.pose, message.velocity), log_time)
                if message.scan is not None:
                    bag.add(topics.SCAN, message.robot, cdr.laser_scan(message.time, message.robot, message.scan),
                            log_time)
            else:
                v = message.velocity
                payload = (cdr.twist(float(v[0]), float(v[1])) if message.model == "unicycle"
                           else cdr.planar_twist(float(v[0]), float(v[1])))
                bag.add(topics.CMD_VEL, message.robot, payload, log_time)
        writer.finish()
    result.written = bag.written
    return result


def run(args: argparse.Namespace) -> int:
    """`swarm export ros2 IN OUT` or `IN ... DIR` (tools/record/foxglove_export.py parses the arguments)."""
    cdr.typestore()   # without the [ros2] extra: one line before any file is read or written
    for source, target in export_targets(args.sources, args.target):
        result = export(source, target)
        skipped = f"; left out {dict(result.skipped)}" if result.skipped else ""
        print(f"swarm export: wrote {sum(result.written.values())} ROS 2 messages on {len(result.written)} topics "
              f"to {target}{skipped}", file=sys.stderr)
    return 0
