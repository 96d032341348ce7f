"""`swarm robot`'s flags for --ros2 (tools/ros2/robot.py), light enough for every robot process.

swarm/cli.py adds them to `swarm robot` and, with --ros2, runs
tools/ros2/robot.py instead of swarm/robot.py; without --ros2 nothing of the
ROS 2 room beyond this module is imported.
"""

from __future__ import annotations

import argparse

from swarm.config import ConfigError
from swarm.tools.ros2.rmw import MAX_DOMAIN

# the module `swarm robot --ros2` runs
ROBOT_MODULE = "swarm.tools.ros2.robot"


def add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    """`swarm robot`'s extra flags for --ros2 (swarm/cli.py hands them over)."""
    parser.add_argument("--ros2", action="store_true",
                        help="a ROS 2 robot: scans and odometry from ROS 2 topics, a Twist on cmd_vel "
                             "(the [ros2] extra; docs/ros2.md)")
    parser.add_argument("--namespace", metavar="NS", help="with --ros2: the robot's ROS 2 namespace "
                                                          "(default /robot_<id>)")
    parser.add_argument("--scan", action="append", metavar="TOPIC",
                        help="with --ros2: a LaserScan topic (repeat for several lasers, merged; default scan)")
    parser.add_argument("--odom", metavar="TOPIC", help="with --ros2: the Odometry topic (default odom)")
    parser.add_argument("--cmd-vel", metavar="TOPIC", dest="cmd_vel",
                        help="with --ros2: the Twist topic it publishes (default cmd_vel)")
    parser.add_argument("--ros-domain", type=int, metavar="D",
                        help=f"with --ros2: ROS 2 domain id, 0 … {MAX_DOMAIN} (default: $ROS_DOMAIN_ID, else 0)")


def check_flags(args: argparse.Namespace) -> None:
    """The ROS 2 flags without --ros2 are a mistake, said in one line."""
    if not args.ros2 and any(getattr(args, a) is not None for a in ("namespace", "scan", "odom", "cmd_vel",
                                                                     "ros_domain")):
        raise ConfigError("--namespace, --scan, --odom, --cmd-vel and --ros-domain need --ros2")
