"""The ROS 2 topics the swarm speaks, written once: name, type, who puts them, how big, how often.

What swarm/keys.py is for the swarm's own keys, this table is for its ROS 2
side (rmw_zenoh's topic keys, tools/ros2/rmw.py). The bridge declares its
publishers and subscriptions from it; every reader bounds what it takes by
it before decoding: the robot brain its scans and odometry (by the row of
their type, whatever topic they come on), the bridge its cmd_vel, and
`swarm record --ros2` every sample (a key of no declared topic by OTHER's
row), including how many channels a recording may hold. A topic added here
is bounded everywhere; tests/test_ros2_topics.py walks the table.

Sizes are upper bounds of the CDR payload (4-byte encapsulation header
included) of the largest message the swarm itself would put, derived from
the declarations that limit it (sensing.beams' and robots.count's bounds in
swarm/scenario_keys.py) and from FRAME_CHARS, the longest frame id or child
frame a reader takes (a robot's own drivers may name their frames; the
swarm's are ``robot_<i>/laser`` at most). No zenoh here, and rosbags only in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

from swarm import scenario_keys
from swarm.keys import MAX_TICK_HZ, TICK
from swarm.tools.ros2 import cdr
from swarm.tools.ros2.rmw import Qos
from swarm.transport import MAX_MESSAGE_BYTES
from swarm.wire import Message

ROBOT = "{robot}"
BRIDGE = "bridge"     # `swarm ros2` / `swarm up --ros2`: the world's truth republished
BRAIN = "brain"       # `swarm robot --ros2`: the law on a ROS 2 robot
DRIVER = "driver"     # a ROS 2 robot's own laser and base drivers, under the brain
CONTROLLER = "controller"   # a ROS 2 node driving a simulated robot (`--ros2-drive`)
RECORDER = "recorder"       # `swarm record --ros2`

STRING_HEAD = 4 + 1 + 3   # a CDR string's length, its NUL, at most 3 bytes of padding after it
FRAME_CHARS = 255         # the longest frame id a reader takes: REP 105 names are a few words
STAMP = 8                 # builtin_interfaces/Time: int32 sec, uint32 nanosec
ENCAPSULATION = 4
# A rate in samples a second, per key, that a reader takes when it cannot count the world's
# ticks (the brain reading a robot's drivers): above any laser's scan rate (an URG-04LX scans
# at 10 Hz, a UTM-30LX at 40) and any base's odometry (a Kobuki's 50 Hz).
SENSOR_HZ = 200.0


def _header(frame_chars: int = FRAME_CHARS) -> int:
    """std_msgs/Header: a stamp and a frame id."""
    return STAMP + STRING_HEAD + frame_chars


def robots_bound() -> int:
    """The most robots the ROS 2 side serves: robots.count's declared bound, or fewer if their
    /tf would not pass the transport (swarm/transport.py MAX_MESSAGE_BYTES). The bridge refuses
    a state of more, so no message makes it declare nodes and topics without end."""
    n = int(scenario_keys.key("robots", "count").maximum or 0)
    while tf_bytes(n) > MAX_MESSAGE_BYTES:
        n = n * MAX_MESSAGE_BYTES // tf_bytes(n)
    return n


def beams_bound() -> int:
    """The most beams a scan may have (sensing.beams' declared bound)."""
    return int(scenario_keys.key("sensing", "beams").maximum or 0)


def scan_bytes(beams: int) -> int:
    """sensor_msgs/LaserScan: a header, seven float32, ranges and intensities of float32."""
    return ENCAPSULATION + _header() + 7 * 4 + 2 * (4 + 4 * beams)


# geometry_msgs: Pose (7 float64), Twist (6 float64), a covariance of 36 float64
_ODOMETRY_BODY = 7 * 8 + 36 * 8 + 6 * 8 + 36 * 8


def odometry_bytes() -> int:
    """nav_msgs/Odometry: a header, a child frame, padding to 8, pose and twist with covariances."""
    return ENCAPSULATION + _header() + STRING_HEAD + FRAME_CHARS + 7 + _ODOMETRY_BODY


TWIST_BYTES = ENCAPSULATION + 6 * 8


def tf_bytes(robots: int) -> int:
    """tf2_msgs/TFMessage as the bridge puts it: two TransformStamped per robot (world -> robot_<i>,
    robot_<i> -> robot_<i>/laser), each a header, a child frame, padding to 8 and 7 float64."""
    frame = len(f"robot_{max(robots - 1, 0)}/laser")
    transform = _header(frame) + STRING_HEAD + frame + 7 + 7 * 8
    return ENCAPSULATION + 4 + 2 * robots * transform


CLOCK_BYTES = ENCAPSULATION + STAMP


@dataclass(frozen=True, kw_only=True)
class Topic:
    """One ROS 2 topic; ``{robot}`` stands for a robot id. pace is how often its writer puts
    it (TICK: once per world tick, or Hz); per_tick is how many a reader that counts ticks
    takes per tick on one key, max_hz how many a second one that cannot (the brain)."""

    name: str
    topic: str
    ros_type: str
    writers: tuple[str, ...]
    readers: tuple[str, ...]
    max_bytes: int
    what: str
    pace: str | float = TICK
    per_tick: int = 1
    max_hz: float = SENSOR_HZ
    qos: Qos = Qos()

    def of(self, robot: int | None = None) -> str:
        """The topic's name, of one robot for a per-robot topic."""
        if ROBOT in self.topic:
            if robot is None:
                raise ValueError(f"{self.name} is a topic of one robot")
            return self.topic.replace(ROBOT, str(robot))
        return self.topic

    @property
    def per_robot(self) -> bool:
        return ROBOT in self.topic

    def recorder_hz(self) -> float:
        """Samples a second on one key the recorder takes (before RATE_FACTOR)."""
        return self.pace * self.per_tick if isinstance(self.pace, float) else MAX_TICK_HZ * self.per_tick


SCAN = Topic(name="scan", topic=f"/robot_{ROBOT}/scan", ros_type=cdr.LASER_SCAN, writers=(BRIDGE, DRIVER),
             readers=(BRAIN, RECORDER), max_bytes=scan_bytes(beams_bound()),
             what="the robot's laser scan (the world's own in a simulated run)")
ODOM = Topic(name="odom", topic=f"/robot_{ROBOT}/odom", ros_type=cdr.ODOMETRY, writers=(BRIDGE, DRIVER),
             readers=(BRAIN, RECORDER), max_bytes=odometry_bytes(), what="the robot's pose and velocity in world")
# Twists a driven robot takes between two of its sense messages (one tick); more are a flood,
# dropped before they are read. A controller at 4 × the tick rate still fits.
CMD_VEL = Topic(name="cmd_vel", topic=f"/robot_{ROBOT}/cmd_vel", ros_type=cdr.TWIST, writers=(BRAIN, CONTROLLER),
                readers=(BRIDGE, DRIVER, RECORDER), max_bytes=TWIST_BYTES, per_tick=8,
                what="the robot's command: (v, ω) of a unicycle, p_i of a point robot")
# /tf carries every robot each tick: a deeper queue, as tf2's own broadcasters use.
TF = Topic(name="tf", topic="/tf", ros_type=cdr.TF_MESSAGE, writers=(BRIDGE,), readers=(RECORDER,),
           max_bytes=tf_bytes(robots_bound()), qos=Qos(depth=100),
           what="world -> robot_<i> -> robot_<i>/laser for every robot alive")
LEADER = Topic(name="leader", topic="/swarm/leader", ros_type=cdr.ODOMETRY, writers=(BRIDGE,), readers=(RECORDER,),
               max_bytes=odometry_bytes(), what="γ: q_γ as the pose, p_γ as the twist")
CLOCK_TOPIC = Topic(name="clock", topic="/clock", ros_type=cdr.CLOCK, writers=(BRIDGE,), readers=(RECORDER,),
                    max_bytes=CLOCK_BYTES, what="the world's time, for ROS 2 nodes on sim time")

TOPICS = (SCAN, ODOM, CMD_VEL, TF, LEADER, CLOCK_TOPIC)

# Any other topic of the domain (a ROS 2 node's own, beside the swarm): the recorder keeps it
# as it keeps a swarm key it does not know, within the wire's default size (swarm/wire.py), at a
# sensor's rate, on at most OTHER_KEYS keys.
OTHER = Topic(name="other", topic="", ros_type="", writers=(), readers=(RECORDER,),
              max_bytes=Message.MAX_BYTES, pace=SENSOR_HZ,
              what="a topic of the domain this table does not declare")
OTHER_KEYS = 1000
# Publishers (rmw_zenoh's GIDs) of one key a recording keeps apart, each its own channel: a topic
# here has one; a sample of a further GID is dropped, so no sender takes channels by inventing GIDs.
PUBLISHERS_PER_KEY = 4


def topic_of(topic: str, ros_type: str, robots: int | None = None) -> Topic:
    """The declared row of a topic name and type (OTHER for one not declared, or of a robot
    id not below robots, robots_bound() by default)."""
    bound = robots_bound() if robots is None else robots
    for row in TOPICS:
        if row.ros_type != ros_type:
            continue
        if not row.per_robot:
            if topic == row.topic:
                return row
            continue
        head, tail = row.topic.split(ROBOT)
        ident = topic[len(head):len(topic) - len(tail)] if topic.startswith(head) and topic.endswith(tail) else ""
        if ident.isascii() and ident.isdigit() and (ident == "0" or not ident.startswith("0")) \
                and len(ident) <= 9 and int(ident) < bound:
            return row
    return OTHER


def max_channels(robots: int | None = None) -> int:
    """Channels (key and publisher) a recording's ROS 2 lane holds at most: every declared topic
    of a run of robots (robots.count's bound by default), and OTHER_KEYS more."""
    n = robots_bound() if robots is None else robots
    return sum(n if t.per_robot else 1 for t in TOPICS) + OTHER_KEYS


def max_bytes() -> int:
    """The largest sample of any topic."""
    return max(t.max_bytes for t in (*TOPICS, OTHER))
