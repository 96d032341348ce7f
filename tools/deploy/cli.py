"""`swarm deploy keys | add | revoke | rotate`: credentials, bundles and access control for real hosts.

One subcommand each, with its own required arguments; what they do is
tools/deploy/bundles.py, and deploy/README.md ("Certificates") says how a
deployment's bundles reach their hosts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from swarm.tools.deploy.bundles import DAYS, MAX_ROBOTS, PLAINTEXT_FLAG, DeployError, add, revoke, rotate, write_keys

NAMES = "world, leader, recorder, observer, viewer, robot-I (with --ros-domain: bridge, ros2-peer)"


def _out(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", type=Path, help="the deployment's directory")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")

    keys = actions.add_parser("keys", help="make a deployment: a CA, a key per process, a bundle per host",
                              description="make a deployment in DIR: a private CA, a key and certificate per "
                                          "process, a bundle per host (DIR/hosts/NAME/) and the router's ACL")
    keys.add_argument("--robots", type=int, required=True, metavar="N", help="robot ids 0 … N-1")
    keys.add_argument("--router", required=True, metavar="ENDPOINT",
                      help="the router's endpoint as clients reach it, e.g. tls/192.0.2.10:7447")
    keys.add_argument("--listen", metavar="ENDPOINT",
                      help="where the router binds, if not --router's address (e.g. tls/0.0.0.0:7447); "
                           "clients still check the router's certificate against --router's host")
    _out(keys)
    keys.add_argument("--prefix", default="swarm", help="key expression prefix (default: swarm)")
    keys.add_argument("--days", type=float, default=DAYS, metavar="DAYS",
                      help=f"certificates are valid this long (default {DAYS:g}); add and rotate use it too")
    keys.add_argument("--rate-limit", type=float, metavar="HZ",
                      help="realtime runs: the router lets through at most HZ puts per second on each robot's "
                           "command and sense key, the leader's and the state's (e.g. 4 / dt)")
    keys.add_argument("--ros-domain", type=int, metavar="D",
                      help="a ROS 2 side on ROS domain D: bundles for the bridge (`swarm ros2`) and a ROS 2 "
                           "machine's nodes (ros2-peer), and each robot's ROS 2 topics (docs/ros2.md, Security)")
    keys.add_argument("--ros2-drive", metavar="I,J,...", dest="ros2_drive",
                      help="with --ros-domain: robots (ids, or ranges as 0..7) the bridge drives from ROS 2's "
                           "cmd_vel (`swarm ros2 --ros2-drive`)")
    keys.add_argument(PLAINTEXT_FLAG, dest="plaintext", action="store_true",
                      help="allow a tcp/ router endpoint: user/password authentication, and every payload "
                           "readable and alterable on the network")
    keys.add_argument("--force", action="store_true",
                      help="DIR holds a deployment already: replace its CA and every bundle (files swarm "
                           "deploy did not write stay)")
    keys.set_defaults(command=_keys)

    more = actions.add_parser("add", help="more robots in a deployment; every other bundle stays as it is",
                              description="add K robots (ids N … N+K-1) to the deployment in DIR: their "
                                          "bundles, and the router's config admitting them")
    more.add_argument("--robots", type=int, required=True, metavar="K", help="how many robots to add")
    _out(more)
    more.add_argument("--days", type=float, metavar="DAYS", help="their certificates' validity (default: keys')")
    more.set_defaults(command=_add)

    refuse = actions.add_parser("revoke", help="refuse one process from the router's next restart",
                                description="refuse one process from the router's next restart; nobody "
                                            "else is re-issued")
    refuse.add_argument("name", metavar="NAME", help=f"the process: {NAMES}")
    _out(refuse)
    refuse.set_defaults(command=_revoke)

    renew = actions.add_parser("rotate", help="a new key for one process, or the router",
                               description="a new key for one process (re-admitting it if revoked), or for "
                                           "the router (then every bundle changes)")
    renew.add_argument("name", metavar="NAME", help=f"the process: {NAMES}, or router")
    _out(renew)
    renew.add_argument("--days", type=float, metavar="DAYS", help="the new certificate's validity (default: keys')")
    renew.set_defaults(command=_rotate)


def _say(text: str) -> None:
    print(f"swarm deploy: {text}", file=sys.stderr)


def _driven(args: argparse.Namespace) -> tuple[int, ...]:
    if args.ros2_drive is None or not 0 <= args.robots <= MAX_ROBOTS:   # a bad --robots: keys says so
        return ()
    if args.ros_domain is None:
        raise DeployError("--ros2-drive needs --ros-domain (the ROS 2 side the bridge drives robots from)")
    from swarm.tools.ros2.drive import parse_ranges
    try:
        return tuple(sorted(parse_ranges(args.ros2_drive, args.robots)))
    except ValueError as e:
        raise DeployError(f"--ros2-drive: {e}") from None


def _keys(args: argparse.Namespace) -> None:
    written = write_keys(args.robots, args.router, args.out, args.prefix, args.rate_limit, args.days,
                         args.plaintext, args.listen, args.force, args.ros_domain, _driven(args))
    if args.router.startswith("tcp/"):
        _say(f"warning: {args.router} is plain TCP: every payload crosses the network readable and alterable")
    _say(f"wrote {len(written)} bundles to {args.out / 'hosts'}; the CA stays in {args.out / 'ca'}")


def _add(args: argparse.Namespace) -> None:
    written = add(args.out, args.robots, args.days)
    new = [name for name in written if name != "router"]
    _say(f"added {', '.join(new)}: copy each bundle in {args.out / 'hosts'} to its host and "
         f"{written['router'].parent} to the router host (deploy/README.md), and restart the router")


def _revoke(args: argparse.Namespace) -> None:
    router = revoke(args.out, args.name)
    _say(f"{args.name} revoked; copy {router.parent} to the router host and restart the router")


def _rotate(args: argparse.Namespace) -> None:
    config = rotate(args.out, args.name, args.days)
    if args.name == "router":
        _say(f"new key and issuer for the router; every bundle in {args.out / 'hosts'} changed: copy each to "
             f"its host and restart everything")
    else:
        _say(f"new key for {args.name} in {config.parent}; copy it to its host, copy "
             f"{args.out / 'hosts' / 'router'} to the router host, and restart both")


def run(args: argparse.Namespace) -> int:
    try:
        args.command(args)
    except DeployError as e:
        _say(f"error: {' '.join(str(e).split())}")   # one line, whatever a file's contents put in it
        return 2
    return 0
