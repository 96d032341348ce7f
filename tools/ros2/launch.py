"""`swarm up SCENARIO --ros2 [--ros-domain D] [--ros2-drive I,J,...]`: the bridge as one more child of the run.

tools/run/up.py calls add_arguments and extend; everything else is here. The
bridge (`swarm ros2`, tools/ros2/bridge.py) gets the run's scenario and its
own zenoh options; ROS_DOMAIN_ID reaches it through the environment, or
--ros-domain as its own flag. A robot driven from ROS 2 gets no robot
process: the bridge holds its token and writes its commands. With --record,
the recorder keeps the ROS 2 topics too (`swarm record --ros2`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from swarm.config import ConfigError
from swarm.tools.ros2.drive import parse_ranges
from swarm.tools.ros2.rmw import MAX_DOMAIN

# the child's name in the run (its log is ros2.log)
CHILD = "ros2"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ros2", action="store_true",
                        help="also run `swarm ros2`: every robot a ROS 2 robot over rmw_zenoh (the [ros2] extra)")
    parser.add_argument("--ros-domain", type=int, metavar="D",
                        help=f"with --ros2: ROS 2 domain id, 0 … {MAX_DOMAIN} (default: $ROS_DOMAIN_ID, else 0)")
    parser.add_argument("--ros2-drive", metavar="I,J,...", dest="ros2_drive",
                        help="with --ros2: robots (ids, or ranges as 0..7) commanded from /robot_<i>/cmd_vel "
                             "(geometry_msgs/Twist); no robot process is started for them")


def runs_open(args: argparse.Namespace) -> bool:
    """Whether a --ros2 run goes without credentials: the bridge puts on <domain>/** and declares
    @ros2_lv/** tokens, which no role's ACL allows yet (docs/ros2.md, Security), so a --ros2 run is
    an --open one, and extend says so; with --secure or --credentials asked for, extend refuses it."""
    return bool(args.ros2 and not (args.open or args.secure or args.credentials))


def extend(argvs: dict[str, list[str]], args: argparse.Namespace, scenario: str, robots: int,
           client: Callable[[str], list[str]]) -> None:
    """Add the bridge to a run's argvs (role_argvs) and remove the robots it drives."""
    if not args.ros2:
        if args.ros_domain is not None or args.ros2_drive is not None:
            raise ConfigError("--ros-domain and --ros2-drive need --ros2")
        return
    if args.secure or args.credentials:
        # the bridge puts on <domain>/** and declares @ros2_lv/** tokens, which no role's ACL allows yet
        raise ConfigError("--ros2 with --secure or --credentials: the bridge has no role of its own yet "
                          "(docs/ros2.md, Security)")
    argv = ["ros2", "--scenario", scenario]
    if args.ros_domain is not None:
        argv += ["--ros-domain", str(args.ros_domain)]
    if args.ros2_drive is not None:
        try:
            driven = parse_ranges(args.ros2_drive, robots)
        except ValueError as e:
            raise ConfigError(f"--ros2-drive: {e}") from None
        argv += ["--ros2-drive", ",".join(map(str, sorted(driven)))]
        for robot in driven:
            del argvs[f"robot-{robot}"]
    argvs[CHILD] = [*argv, *client(CHILD)]
    if runs_open(args):   # said once every flag is known good: an error stays one line
        print("swarm up: --ros2 runs without credentials (the bridge has no role of its own yet; docs/ros2.md)",
              file=sys.stderr, flush=True)
    if "recorder" in argvs:   # --record: the ROS 2 topics too, as they were on the wire
        domain = ["--ros-domain", str(args.ros_domain)] if args.ros_domain is not None else []
        argvs["recorder"][1:1] = ["--ros2", *domain]
