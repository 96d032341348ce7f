"""`swarm ros2 --connect EP [--scenario S] [--ros-domain D]`: every robot of a running swarm, a ROS 2 robot.

A read-only observer (like `swarm view`: it subscribes to the world's state,
the leader and every robot's sense message, and puts nothing on the swarm's
keys) that republishes what it sees on the same zenoh router in rmw_zenoh's
format (tools/ros2/rmw.py), so a ROS 2 machine with ``RMW_IMPLEMENTATION=rmw_zenoh_cpp``
connected to that router sees, per robot ``robot_<i>`` (a node of that name):

* ``/robot_<i>/scan`` sensor_msgs/LaserScan (laser runs: the world's own scan),
* ``/robot_<i>/odom`` nav_msgs/Odometry,

and, from a node ``swarm_bridge``: ``/tf`` (world -> robot_<i> -> robot_<i>/laser),
``/swarm/leader`` (γ as nav_msgs/Odometry: docs/ros2.md says why) and ``/clock``
(the world's time). Each sample carries rmw_zenoh's attachment; each node and
publisher holds its liveliness token. Zenoh's callbacks only hand messages
over; one thread converts and publishes the newest of each.

Every message from the swarm is hostile, checked as the view checks it: a
state of more robots than a run may have (robots.count's bound; or more than --scenario's),
and a sense whose robot is not its key's or not one of the latest state's, are
dropped and counted.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from swarm import scenario_keys
from swarm.config import ConfigError
from swarm.keys import Keys
from swarm.messages import Leader, Sense, WorldState
from swarm.tools.ros2 import cdr
from swarm.tools.ros2.rmw import MAX_DOMAIN, Node, Publisher, Qos
from swarm.transport import Drops, StopFlag, add_zenoh_arguments, decoder, open_session, setup_logging
from swarm.world.scenario import load_scenario

log = logging.getLogger("swarm")

# How long the publishing thread sleeps without news (s).
IDLE_S = 0.05
BRIDGE_NODE = "swarm_bridge"
# /tf carries every robot each tick: a deeper queue, as tf2's own broadcasters use.
TF_QOS = Qos(depth=100)
# rmw's default QoS, one instance (Qos is frozen) rather than a call in a parameter default
DEFAULT_QOS = Qos()


def _on_sample(handle: Callable[[str, bytes | zenoh.ZBytes], None]) -> Callable[[zenoh.Sample], None]:
    """A subscriber's callback: zenoh hands a Sample, the decoder takes its key and payload."""
    def on_sample(sample: zenoh.Sample) -> None:
        handle(str(sample.key_expr), sample.payload)
    return on_sample


@dataclass(frozen=True, kw_only=True)
class BridgeConfig:
    domain: int
    max_robots: int
    prefix: str


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", help="the scenario that runs (file or built-in name): bounds the robots "
                                           "to its count")
    parser.add_argument("--ros-domain", type=int, metavar="D",
                        help=f"ROS 2 domain id, 0 … {MAX_DOMAIN} (default: $ROS_DOMAIN_ID, else 0)")
    add_zenoh_arguments(parser)


def domain_of(flag: int | None, environ: dict[str, str]) -> int:
    """--ros-domain, else ROS_DOMAIN_ID, else 0; ConfigError for one out of range or not a number."""
    if flag is not None:
        value, name = flag, "--ros-domain"
    else:
        text = environ.get("ROS_DOMAIN_ID", "").strip()
        if not text:
            return 0
        name = "ROS_DOMAIN_ID"
        try:
            value = int(text)
        except ValueError:
            raise ConfigError(f"{name}: not a number: {text[:40]!r}") from None
    if not 0 <= value <= MAX_DOMAIN:
        raise ConfigError(f"{name}: {value} is not in 0 … {MAX_DOMAIN}")
    return value


def robots_bound() -> int:
    """The most robots a run may have, robots.count's declared bound (swarm/scenario_keys.py):
    without --scenario, a state of more is refused, so no message makes the bridge declare
    nodes and topics without end."""
    return int(scenario_keys.key("robots", "count").maximum or 0)


def run(args: argparse.Namespace) -> int:
    setup_logging("ros2")
    scenario = load_scenario(args.scenario) if args.scenario else None
    config = BridgeConfig(domain=domain_of(args.ros_domain, dict(os.environ)),
                          max_robots=scenario.robots.count if scenario else robots_bound(), prefix=args.prefix)
    cdr.typestore()   # without the [ros2] extra: one line now, before any session
    stop = StopFlag()
    session = open_session(args, stop)
    try:
        bridge = Bridge(session, config)
        bridge.subscribe()
        bridge.serve(stop)
    finally:
        session.close()
    log.info("%s", json.dumps({"published": bridge.published, "drops": bridge.drops.as_dict()}))
    print(f"swarm ros2: stopped; published {bridge.published}", file=sys.stderr)
    return 0


class _Robot:
    """One simulated robot's ROS 2 node and publishers."""

    def __init__(self, bridge: Bridge, robot: int) -> None:
        self.robot = robot
        self.node = bridge.node(f"robot_{robot}")
        self.odom = bridge.publisher(self.node, f"/robot_{robot}/odom", cdr.ODOMETRY)
        self.scan: Publisher | None = None   # declared with the robot's first scan: not every run has a laser
        self.last: Sense | None = None


class Bridge:
    """Swarm messages in (zenoh callbacks), ROS 2 samples out (its own thread); see the module's docstring."""

    def __init__(self, session: zenoh.Session, config: BridgeConfig) -> None:
        self.session = session
        self.config = config
        self.keys = Keys(config.prefix)
        self.drops = Drops("ros2")
        self.zid = str(session.info.zid())
        self.wake = threading.Event()
        self._lock = threading.Lock()
        self._state: WorldState | None = None
        self._leader: Leader | None = None
        self._senses: dict[int, Sense] = {}
        self._next_id = 0
        self._tokens: list[zenoh.LivelinessToken] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self.robots: dict[int, _Robot] = {}
        self.published: dict[str, int] = {"scan": 0, "odom": 0, "tf": 0, "leader": 0, "clock": 0}
        self._shown_state: WorldState | None = None
        self._shown_leader: Leader | None = None
        self.main = self.node(BRIDGE_NODE)
        self.tf = self.publisher(self.main, "/tf", cdr.TF_MESSAGE, TF_QOS)
        self.leader = self.publisher(self.main, "/swarm/leader", cdr.ODOMETRY)
        self.clock = self.publisher(self.main, "/clock", cdr.CLOCK)

    # ---- the ROS 2 graph ----

    def _entity_id(self) -> int:
        # rmw_zenoh numbers nodes and their endpoints from one counter per session
        self._next_id += 1
        return self._next_id

    def node(self, name: str) -> Node:
        node = Node(domain=self.config.domain, zid=self.zid, node_id=self._entity_id(), name=name)
        self._tokens.append(self.session.liveliness().declare_token(node.token()))
        return node

    def publisher(self, node: Node, topic: str, ros_type: str, qos: Qos = DEFAULT_QOS) -> Publisher:
        pub = Publisher(node, self._entity_id(), topic, ros_type, cdr.type_hash(ros_type), qos)
        self._publishers[pub.key] = self.session.declare_publisher(
            pub.key, congestion_control=zenoh.CongestionControl.DROP, reliability=zenoh.Reliability.RELIABLE)
        self._tokens.append(self.session.liveliness().declare_token(pub.token))
        return pub

    def put(self, pub: Publisher, payload: bytes) -> None:
        self._publishers[pub.key].put(payload, attachment=pub.attachment(time.time_ns()))
        self.published[pub.topic.rsplit("/", 1)[-1]] += 1

    # ---- hand-over: zenoh's threads, no work ----

    def put_state(self, state: WorldState, _key: str = "") -> None:
        self._state = state
        self.wake.set()

    def put_leader(self, leader: Leader, _key: str = "") -> None:
        self._leader = leader
        self.wake.set()

    def put_sense(self, sense: Sense, _key: str = "") -> None:
        with self._lock:
            self._senses[sense.robot] = sense
        self.wake.set()

    def _check_state(self, state: WorldState, _key: str) -> str | None:
        if len(state.q) > self.config.max_robots:
            return "too many robots"
        return None if cdr.stampable(state.time) else "time out of range"

    @staticmethod
    def _check_leader(leader: Leader, _key: str) -> str | None:
        return None if cdr.stampable(leader.time) else "time out of range"

    def _check_sense(self, sense: Sense, key: str) -> str | None:
        if self.keys.robot_of(key) != sense.robot:
            return "id mismatch"
        state = self._state
        known = self.config.max_robots if state is None else len(state.q)
        if not 0 <= sense.robot < known:
            return "unknown robot"
        return None if cdr.stampable(sense.time) else "time out of range"

    def subscribe(self) -> None:
        keys = self.keys
        for key, handle in ((keys.state, decoder(WorldState, self.drops, self.put_state, self._check_state)),
                            (keys.leader, decoder(Leader, self.drops, self.put_leader, self._check_leader)),
                            (keys.sense("*"), decoder(Sense, self.drops, self.put_sense, self._check_sense))):
            self.session.declare_subscriber(key, _on_sample(handle))

    # ---- publishing: the bridge's own thread ----

    def serve(self, stop: StopFlag) -> None:
        while not stop:
            self.wake.wait(IDLE_S)
            self.wake.clear()
            self.publish()

    def _robot(self, robot: int) -> _Robot:
        if robot not in self.robots:
            self.robots[robot] = _Robot(self, robot)
        return self.robots[robot]

    def publish(self) -> None:
        """Publish what arrived since the last call."""
        with self._lock:
            senses = self._senses
            self._senses = {}
        for robot, sense in sorted(senses.items()):
            self._publish_sense(self._robot(robot), sense)
        state = self._state
        if state is not None and state is not self._shown_state:
            self._shown_state = state
            self._publish_state(state)
        leader = self._leader
        if leader is not None and leader is not self._shown_leader:
            self._shown_leader = leader
            self.put(self.leader, cdr.leader_odometry(leader.time, leader))

    def _publish_sense(self, robot: _Robot, sense: Sense) -> None:
        omega = 0.0
        last = robot.last
        if last is not None and sense.time > last.time:
            turn = math.remainder(float(sense.pose[2]) - float(last.pose[2]), math.tau)
            omega = turn / (sense.time - last.time)
        robot.last = sense
        self.put(robot.odom, cdr.odometry(sense.time, cdr.WORLD_FRAME, cdr.robot_frame(sense.robot),
                                          float(sense.pose[0]), float(sense.pose[1]), float(sense.pose[2]),
                                          float(sense.velocity[0]), float(sense.velocity[1]), omega))
        if sense.scan is not None:
            if robot.scan is None:
                robot.scan = self.publisher(robot.node, f"/robot_{sense.robot}/scan", cdr.LASER_SCAN)
            self.put(robot.scan, cdr.laser_scan(sense.time, sense.robot, sense.scan))

    def _publish_state(self, state: WorldState) -> None:
        poses = []
        for i in range(len(state.q)):
            robot = self._robot(i)   # every robot of the run is a node, even before its first sense
            heading = float(robot.last.pose[2]) if robot.last is not None else 0.0
            if state.alive[i]:
                poses.append((i, float(state.q[i, 0]), float(state.q[i, 1]), heading))
        self.put(self.tf, cdr.tf_message(state.time, poses))
        self.put(self.clock, cdr.clock(state.time))

