"""`swarm up SCENARIO --ros2 [--ros-domain D] [--ros2-drive I,J,...]`: the bridge as one more child of the run.

tools/run/up.py calls add_arguments, side_of (before the run's credentials are
made: they grant the ROS 2 side's keys, tools/ros2/acl.py) and
extend; everything else is here. The bridge (`swarm ros2`,
tools/ros2/bridge.py) gets the run's scenario, its domain (--ros-domain, else
ROS_DOMAIN_ID, else 0) and the bridge role's credentials. A robot driven from
ROS 2 gets no robot process: the bridge holds its token and writes its
commands. With --record, the recorder keeps the ROS 2 topics too (`swarm
record --ros2`).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable

from swarm.config import ConfigError
from swarm.tools.ros2.acl import Side
from swarm.tools.ros2.bridge import domain_of
from swarm.tools.ros2.drive import parse_ranges
from swarm.tools.ros2.rmw import MAX_DOMAIN

# the child's name in the run (its log is ros2.log); its credentials are the bridge role's
CHILD = "ros2"
ROLE = "bridge"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ros2", action="store_true",
                        help="also run `swarm ros2`: every robot a ROS 2 robot over rmw_zenoh (the [ros2] extra)")
    parser.add_argument("--ros-domain", type=int, metavar="D",
                        help=f"with --ros2: ROS 2 domain id, 0 … {MAX_DOMAIN} (default: $ROS_DOMAIN_ID, else 0)")
    parser.add_argument("--ros2-drive", metavar="I,J,...", dest="ros2_drive",
                        help="with --ros2: robots (ids, or ranges as 0..7) commanded from /robot_<i>/cmd_vel "
                             "(geometry_msgs/Twist); no robot process is started for them")


def side_of(args: argparse.Namespace, robots: int) -> Side | None:
    """The run's ROS 2 side (its domain: --ros-domain, else $ROS_DOMAIN_ID, else 0; the robots
    --ros2-drive names), or None without --ros2; ConfigError in one line for a bad flag. Known
    before the run's credentials are made: the bridge's and the ROS 2 peers' rights depend on it."""
    if not args.ros2:
        if args.ros_domain is not None or args.ros2_drive is not None:
            raise ConfigError("--ros-domain and --ros2-drive need --ros2")
        return None
    driven: frozenset[int] = frozenset()
    if args.ros2_drive is not None:
        try:
            driven = parse_ranges(args.ros2_drive, robots)
        except ValueError as e:
            raise ConfigError(f"--ros2-drive: {e}") from None
    return Side(domain_of(args.ros_domain, dict(os.environ)), robots, tuple(sorted(driven)))


def extend(argvs: dict[str, list[str]], side: Side | None, scenario: str,
           client: Callable[[str], list[str]]) -> None:
    """Add the bridge to a run's argvs (role_argvs) and remove the robots it drives. Its domain
    is said to it (and to the recorder) as a flag: the run's ACL grants that domain's keys."""
    if side is None:
        return
    domain = ["--ros-domain", str(side.domain)]
    argv = ["ros2", "--scenario", scenario, *domain]
    if side.drive:
        argv += ["--ros2-drive", ",".join(map(str, side.drive))]
        for robot in side.drive:
            del argvs[f"robot-{robot}"]
    argvs[CHILD] = [*argv, *client(ROLE)]
    if "recorder" in argvs:   # --record: the ROS 2 topics too, as they were on the wire
        argvs["recorder"][1:1] = ["--ros2", *domain]
