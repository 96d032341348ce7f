"""`--ros2-drive I,J,...`: a geometry_msgs/Twist from ROS 2 read as a robot's command, bounded.

No zenoh and no rosbags here: a Twist is six float64 in little-endian CDR
(after the 4-byte encapsulation header, with no padding: the doubles start
at offset 0 of the body), so it is read with struct, and a sample of any
other size is refused before any decoding. What the numbers mean follows the
drive model (swarm/drive.py) and the export (tools/ros2/export.py): a
unicycle's (v, ω) are linear.x (m/s, along its heading) and angular.z
(rad/s); a point robot's p_i is (linear.x, linear.y) in world axes.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from swarm.drive import Unicycle
from swarm.tools.ros2.topics import CMD_VEL

# rmw_zenoh's payloads are CDR little-endian: encapsulation 0x0001, options 0
CDR_LE = b"\x00\x01\x00\x00"
TWIST_BODY = struct.Struct("<6d")
# A command's speed may exceed what the scenario allows by this fraction (rounding of the
# controller's own arithmetic); beyond it the Twist is not a command of this robot.
SPEED_SLACK = 1e-6


def parse_ranges(text: str, robots: int | None = None) -> frozenset[int]:
    """``0,3,5`` or ``0..7`` (inclusive) or a mix; ValueError names what is wrong."""
    ids: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        first, sep, last = part.partition("..")
        if not first.isdigit() or (sep and not last.isdigit()) or len(part) > 12:
            raise ValueError(f"not a robot id or range: {part[:20]!r}")
        low, high = int(first), int(last) if sep else int(first)
        if high < low:
            raise ValueError(f"an empty range: {part!r}")
        if robots is not None and high >= robots:
            raise ValueError(f"robot {high} is not one of the run's {robots}")
        ids.update(range(low, high + 1))
    return frozenset(ids)


def read_twist(payload: bytes) -> tuple[float, float, float, float, float, float]:
    """linear x, y, z and angular x, y, z of a CDR Twist; ValueError for anything else."""
    if len(payload) != CMD_VEL.max_bytes:   # the header and TWIST_BODY (tests/test_ros2_topics.py)
        raise ValueError("bad size")
    if payload[:4] != CDR_LE:
        raise ValueError("not CDR little-endian")
    values = TWIST_BODY.unpack_from(payload, 4)
    return values[0], values[1], values[2], values[3], values[4], values[5]


@dataclass(frozen=True, kw_only=True)
class CommandLimits:
    """What a driven robot's command may be: the scenario's max_speed (m/s, of the controlled
    point) and, for a unicycle, its offset l (m). A unicycle whose point moves at max_speed
    has |v| <= max_speed and |ω| <= max_speed / l (eq. 32); the world then clips to the
    wheels' v_max, omega_max and counts it, as for any robot."""

    model: str
    max_speed: float
    offset: float

    def command(self, twist: tuple[float, float, float, float, float, float]) -> tuple[np.ndarray | None, str]:
        """The command (2,) for a Twist, or None and why it is dropped."""
        if not all(math.isfinite(v) for v in twist):
            return None, "not finite"
        top = self.max_speed * (1.0 + SPEED_SLACK)
        if self.model == Unicycle.name:
            v, omega = twist[0], twist[5]
            if abs(v) > top or abs(omega) > top / self.offset:
                return None, "too fast"
            return np.array([v, omega]), ""
        vx, vy = twist[0], twist[1]
        if math.hypot(vx, vy) > top:
            return None, "too fast"
        return np.array([vx, vy]), ""
