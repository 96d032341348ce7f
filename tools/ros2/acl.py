"""What each process may do on a deployment's ROS 2 side, from the ROS 2 topic table (the router's ACL).

A deployment with a ROS domain (`swarm up --ros2`; tools/deploy/bundles.py
writes its ACL) has two more processes, `bridge` and `ros2-peer`
(swarm/keys.py's ros2 roles), and grants ROS 2 keys in rmw_zenoh's format
(tools/ros2/rmw.py: ``<domain>/<topic>/<DDS type>/<hash>`` for data,
``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/...``
for liveliness tokens). Who writes and reads which topic is the table's
(tools/ros2/topics.py), mapped onto processes:

* ``bridge`` (`swarm ros2`): publishes the topics the table's BRIDGE writes,
  of every robot; subscribes to the ones it reads (cmd_vel) of the driven
  robots only, whose command keys it writes and whose swarm tokens it
  holds; its tokens are its nodes' in the root namespace.
* ``robot-I``: its host runs the table's BRAIN (`swarm robot --ros2`) and
  DRIVER (the robot's own laser and base drivers, on the same bundle): the
  types of their per-robot rows, on any topic below robot I's namespace
  ``/robot_I`` (the brain's --scan, --odom and --cmd-vel may rename them
  there), and tokens of nodes in that namespace only.
* ``ros2-peer`` (the ROS 2 nodes of a ROS 2 machine, rmw_zenoh): subscribes to
  every topic the bridge publishes, publishes the table's CONTROLLER topics
  (cmd_vel) of the driven robots only, and declares and watches any token
  of the domain (a ROS 2 graph's nodes are whatever that machine runs).
* ``recorder`` (`swarm record --ros2`): every key of the domain.

The type hash chunk is a wildcard: it is the type's (cdr.type_hash), which
needs the [ros2] extra, and the DDS type name before it already fixes the type.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from swarm.keys import Keys
from swarm.tools.ros2 import topics
from swarm.tools.ros2.rmw import ADMIN_SPACE, dds_type_name, mangle

# rmw_zenoh's enclave and the root namespace, as a token's chunks hold them
ROOT = mangle("/")


@dataclass(frozen=True)
class Side:
    """A deployment's ROS 2 side: its domain, its robots (0 … robots-1) and the ones driven
    from ROS 2's cmd_vel through the bridge."""

    domain: int
    robots: int
    drive: tuple[int, ...] = ()


@dataclass
class Grant:
    """Key expressions a process publishes on (ROS 2 keys; commands: the swarm's), subscribes
    to, holds liveliness tokens on and watches (tokens: liveliness subscribers and queries)."""

    writes: list[str] = field(default_factory=list)
    commands: list[str] = field(default_factory=list)
    reads: list[str] = field(default_factory=list)
    tokens: list[str] = field(default_factory=list)
    watches: list[str] = field(default_factory=list)


def topic_keys(side: Side, topic: topics.Topic, robots: Iterable[int]) -> list[str]:
    """A topic's data keys: one per robot of robots for a per-robot topic, else one."""
    names = [topic.of(i) for i in robots] if topic.per_robot else [topic.of()]
    return [f"{side.domain}/{name.strip('/')}/{dds_type_name(topic.ros_type)}/*" for name in names]


def namespace(robot: int) -> str:
    """Robot I's ROS 2 namespace: its per-robot topics' (``/robot_I``; `swarm robot --ros2`'s default)."""
    [space] = {row.of(robot).rsplit("/", 1)[0] for row in topics.TOPICS if row.per_robot}
    return space


def typed_in(side: Side, space: str, topic: topics.Topic) -> str:
    """Every topic of a row's type below a namespace: a robot's drivers and brain may name theirs
    (`--scan scan_front`, a Kobuki's `commands/velocity`), as the brain reads them by type."""
    return f"{side.domain}/{space.strip('/')}/**/{dds_type_name(topic.ros_type)}/*"


def tokens_in(side: Side, space: str) -> str:
    """Every token of the nodes of one namespace, in the default enclave."""
    return f"{ADMIN_SPACE}/{side.domain}/*/*/*/*/{ROOT}/{mangle(space)}/**"


def _rows(role: str, *, writes: bool) -> list[topics.Topic]:
    return [t for t in topics.TOPICS if role in (t.writers if writes else t.readers)]


def grant(role: str, ident: str, side: Side, prefix: str) -> Grant:
    """What a process of this role (robot: of id ident) may do on the ROS 2 side, and, for
    the bridge, on the swarm's keys beyond its role's reads: the driven robots' commands
    and tokens. Empty for a role with no part there."""
    keys, everyone, driven = Keys(prefix), range(side.robots), list(side.drive)
    got = Grant()
    if role == "bridge":
        for row in _rows(topics.BRIDGE, writes=True):
            got.writes += topic_keys(side, row, everyone)
        for row in _rows(topics.BRIDGE, writes=False):
            got.reads += topic_keys(side, row, driven)
        got.tokens.append(tokens_in(side, "/"))
        got.commands += [keys.cmd(i) for i in driven]
        got.tokens += [keys.alive("robot", i) for i in driven]
    elif role == "robot":
        space = namespace(int(ident))
        for host in (topics.BRAIN, topics.DRIVER):
            got.writes += [typed_in(side, space, row) for row in _rows(host, writes=True) if row.per_robot]
            got.reads += [typed_in(side, space, row) for row in _rows(host, writes=False) if row.per_robot]
        got.tokens.append(tokens_in(side, space))
    elif role == "ros2-peer":
        for row in _rows(topics.BRIDGE, writes=True):
            got.reads += topic_keys(side, row, everyone)
        for row in _rows(topics.CONTROLLER, writes=True):
            got.writes += topic_keys(side, row, driven)
        got.tokens.append(f"{ADMIN_SPACE}/{side.domain}/**")
        got.watches.append(f"{ADMIN_SPACE}/{side.domain}/**")
    elif role == "recorder":
        got.reads.append(f"{side.domain}/**")
    got.writes, got.reads = list(dict.fromkeys(got.writes)), list(dict.fromkeys(got.reads))
    return got
