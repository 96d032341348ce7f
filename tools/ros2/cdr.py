"""The ROS 2 messages the bridge publishes, built from the swarm's own, serialised as CDR by rosbags.

The type definitions and their RIHS01 hashes are rosbags' copy of ROS 2
Jazzy's interfaces (``Stores.ROS2_JAZZY``); payloads are little-endian CDR
with the 4-byte encapsulation header, as rmw_zenoh puts them on the wire.
Frames: ``world`` is the swarm's world frame (x, y in m, z up); a robot's
body frame is ``robot_<i>`` (x along its heading), its laser ``robot_<i>/laser``
at the body centre with the same axes. Stamps are the world's simulated
time (tick × dt), which the bridge also publishes on ``/clock``.
"""

from __future__ import annotations

import math
from functools import cache, lru_cache
from typing import TYPE_CHECKING

import numpy as np

from swarm.config import ConfigError
from swarm.messages import Leader, Scan
from swarm.tools.ros2.rmw import WireError

if TYPE_CHECKING:
    # Msg: rosbags' type of a message instance, what its message classes take as a nested field
    from rosbags.typesys.store import Msg, Typestore

STRING = "std_msgs/msg/String"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
TWIST = "geometry_msgs/msg/Twist"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
CLOCK = "rosgraph_msgs/msg/Clock"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TYPES = (STRING, LASER_SCAN, TWIST, ODOMETRY, TF_MESSAGE, CLOCK, POSE_STAMPED)
# Robots made ROS 2 robots (bridge) or exported (export): more in one state is refused, so a
# hostile message cannot have either declare topics without end.
MAX_ROS2_ROBOTS = 1000
WORLD_FRAME = "world"
LEADER_FRAME = "swarm/leader"


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """rosbags' ROS 2 Jazzy types, loaded on first use: a ROS 2 verb on an install without the
    `[ros2]` extra says so in one line (swarm/cli.py prints a ConfigError) instead of a traceback."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ModuleNotFoundError as e:
        raise ConfigError(f"needs {e.name}, which this install lacks: pip install 'swarm-flocking[ros2]'") from None
    return get_typestore(Stores.ROS2_JAZZY)


@cache
def type_hash(ros_type: str) -> str:
    """The type's RIHS01 hash, ``RIHS01_<64 hex>``."""
    return str(typestore().hash_rihs01(ros_type))


def message_definition(ros_type: str) -> str:
    """The type's ``ros2msg`` text with its dependencies (what an MCAP schema of a ROS 2 bag holds)."""
    text, _ = typestore().generate_msgdef(ros_type, ros_version=2)
    return text


def serialize(message: object, ros_type: str) -> bytes:
    return bytes(typestore().serialize_cdr(message, ros_type))


def deserialize(data: bytes, ros_type: str) -> object:
    """rosbags' reading of a CDR payload; WireError for one that is not that type."""
    try:
        return typestore().deserialize_cdr(data, ros_type)
    except Exception as e:  # rosbags raises struct, index and its own errors for a malformed buffer
        raise WireError(f"not a CDR {ros_type}: {e}") from e


def robot_frame(robot: int) -> str:
    return f"robot_{robot}"


def laser_frame(robot: int) -> str:
    return f"robot_{robot}/laser"


# builtin_interfaces/Time's sec is an int32: a stamp must fit it.
MAX_STAMP_S = 2.0 ** 31 - 1


def stampable(seconds: float) -> bool:
    """A time (s) a ROS 2 stamp can hold: finite, 0 … MAX_STAMP_S."""
    return math.isfinite(seconds) and 0.0 <= seconds <= MAX_STAMP_S


def _time(seconds: float) -> Msg:
    """builtin_interfaces/Time of a simulated time in s (>= 0)."""
    t = typestore().types["builtin_interfaces/msg/Time"]
    whole = math.floor(seconds)
    nanosec = min(int(round((seconds - whole) * 1e9)), 999_999_999)
    return t(sec=int(whole), nanosec=nanosec)


def _header(seconds: float, frame: str) -> Msg:
    return typestore().types["std_msgs/msg/Header"](stamp=_time(seconds), frame_id=frame)


def _quaternion(yaw: float) -> Msg:
    """A rotation by yaw (rad) about z."""
    return typestore().types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                             w=math.cos(yaw / 2))


def _vector(x: float, y: float) -> Msg:
    return typestore().types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=0.0)


def _pose(x: float, y: float, yaw: float) -> Msg:
    types = typestore().types
    return types["geometry_msgs/msg/Pose"](position=types["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                                           orientation=_quaternion(yaw))


def string(text: str) -> bytes:
    return serialize(typestore().types[STRING](data=text), STRING)


def laser_scan(seconds: float, robot: int, scan: Scan) -> bytes:
    """The world's scan of robot i as sensor_msgs/LaserScan in frame robot_<i>/laser: beam k at
    angle_min + k × angle_increment from the heading, a miss at range_max (as the world reads it)."""
    ranges = np.asarray(scan.ranges, dtype=np.float32)
    message = typestore().types[LASER_SCAN](
        header=_header(seconds, laser_frame(robot)), angle_min=float(scan.start),
        angle_max=float(scan.start + scan.increment * max(len(ranges) - 1, 0)),
        angle_increment=float(scan.increment), time_increment=0.0, scan_time=0.0,
        range_min=float(scan.range_min), range_max=float(scan.range_max), ranges=ranges,
        intensities=np.zeros(0, dtype=np.float32))
    return serialize(message, LASER_SCAN)


def _covariance() -> np.ndarray:
    # the world's pose is its truth: no uncertainty to report
    return np.zeros(36, dtype=np.float64)


def odometry(seconds: float, frame: str, child: str, x: float, y: float, yaw: float,
             vx: float, vy: float, omega: float = 0.0) -> bytes:
    """nav_msgs/Odometry: the pose of child in frame, its velocity (vx, vy: world frame, m/s)
    given in the child's own axes as ROS's convention (REP 105) has it."""
    types = typestore().types
    forward = math.cos(yaw) * vx + math.sin(yaw) * vy
    left = -math.sin(yaw) * vx + math.cos(yaw) * vy
    twist = types[TWIST](linear=_vector(forward, left), angular=types["geometry_msgs/msg/Vector3"](
        x=0.0, y=0.0, z=float(omega)))
    message = types[ODOMETRY](
        header=_header(seconds, frame), child_frame_id=child,
        pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(x, y, yaw), covariance=_covariance()),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=_covariance()))
    return serialize(message, ODOMETRY)


def robot_odometry(seconds: float, robot: int, pose: np.ndarray, velocity: np.ndarray) -> bytes:
    """Robot i's odometry in the world frame from its sense message's pose (x, y, heading) and velocity."""
    return odometry(seconds, WORLD_FRAME, robot_frame(robot), float(pose[0]), float(pose[1]), float(pose[2]),
                    float(velocity[0]), float(velocity[1]))


def leader_odometry(seconds: float, leader: Leader) -> bytes:
    """γ as nav_msgs/Odometry of frame swarm/leader in world: q_γ its position, p_γ its velocity.
    γ has no heading; the frame is given world's axes (yaw 0) so its twist is p_γ as it is."""
    return odometry(seconds, WORLD_FRAME, LEADER_FRAME, float(leader.q[0]), float(leader.q[1]), 0.0,
                    float(leader.p[0]), float(leader.p[1]))


def tf_message(seconds: float, poses: list[tuple[int, float, float, float]]) -> bytes:
    """tf2_msgs/TFMessage: world -> robot_<i> for each (i, x, y, heading), and robot_<i> ->
    robot_<i>/laser (the laser sits at the body centre), so a scan can be drawn in world."""
    types = typestore().types
    transforms = []
    for robot, x, y, yaw in poses:
        transforms.append(types["geometry_msgs/msg/TransformStamped"](
            header=_header(seconds, WORLD_FRAME), child_frame_id=robot_frame(robot),
            transform=types["geometry_msgs/msg/Transform"](translation=_vector(x, y), rotation=_quaternion(yaw))))
        transforms.append(types["geometry_msgs/msg/TransformStamped"](
            header=_header(seconds, robot_frame(robot)), child_frame_id=laser_frame(robot),
            transform=types["geometry_msgs/msg/Transform"](translation=_vector(0.0, 0.0), rotation=_quaternion(0.0))))
    return serialize(types[TF_MESSAGE](transforms=transforms), TF_MESSAGE)


def clock(seconds: float) -> bytes:
    return serialize(typestore().types[CLOCK](clock=_time(seconds)), CLOCK)


def twist(v: float, omega: float) -> bytes:
    types = typestore().types
    return serialize(types[TWIST](linear=_vector(v, 0.0), angular=types["geometry_msgs/msg/Vector3"](
        x=0.0, y=0.0, z=float(omega))), TWIST)


def planar_twist(vx: float, vy: float) -> bytes:
    """A point robot's velocity (m/s) as a Twist in world axes: it has no body frame."""
    types = typestore().types
    return serialize(types[TWIST](linear=_vector(vx, vy), angular=_vector(0.0, 0.0)), TWIST)


def pose_stamped(seconds: float, frame: str, x: float, y: float, yaw: float) -> bytes:
    return serialize(typestore().types[POSE_STAMPED](header=_header(seconds, frame), pose=_pose(x, y, yaw)),
                     POSE_STAMPED)
