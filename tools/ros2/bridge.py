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

With ``--ros2-drive I,J,...`` (tools/ros2/drive.py) robots I, J take their
commands from ``/robot_<i>/cmd_vel`` (geometry_msgs/Twist): the bridge holds
their liveliness tokens from their first good Twist on (so the world counts
them present once something drives them), subscribes to
cmd_vel with rmw_zenoh's subscription token and puts the first good Twist
after each of the robot's sense messages on the robot's command key, echoing
that sense message's tick. A Twist without rmw_zenoh's attachment, of another
size, not finite, faster than the scenario allows, or beyond cmd_vel's per_tick
(tools/ros2/topics.py) in one tick is dropped and counted. Every topic, its
type and QoS come from that table.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from swarm.config import ConfigError
from swarm.keys import Keys
from swarm.messages import Command, Leader, Sense, WorldState
from swarm.tools.ros2 import cdr, topics
from swarm.tools.ros2.drive import CommandLimits, parse_ranges, read_twist
from swarm.tools.ros2.graph import Graph, attached
from swarm.tools.ros2.rmw import MAX_DOMAIN, Node, Publisher
from swarm.transport import Drops, StopFlag, add_zenoh_arguments, decoder, open_session, qos, setup_logging
from swarm.world.scenario import load_scenario

log = logging.getLogger("swarm")

# How long the publishing thread sleeps without news (s).
IDLE_S = 0.05
BRIDGE_NODE = "swarm_bridge"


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
    drive: frozenset[int] = frozenset()   # robots driven from ROS 2's cmd_vel
    limits: CommandLimits | None = None    # their commands' bounds (from the scenario); set with drive


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", help="the scenario that runs (file or built-in name): bounds the robots "
                                           "to its count")
    parser.add_argument("--ros2-drive", metavar="I,J,...", dest="ros2_drive",
                        help="robots (ids, or ranges as 0..7) that take their commands from /robot_<i>/cmd_vel "
                             "(geometry_msgs/Twist) instead of a robot process; needs --scenario")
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


def run(args: argparse.Namespace) -> int:
    setup_logging("ros2")
    scenario = load_scenario(args.scenario) if args.scenario else None
    robots = scenario.robots.count if scenario else topics.robots_bound()   # without --scenario: the bound
    drive, limits = frozenset[int](), None
    if args.ros2_drive is not None:
        if scenario is None:
            raise ConfigError("--ros2-drive needs --scenario (the robots' model and speed limits)")
        try:
            drive = parse_ranges(args.ros2_drive, scenario.robots.count)
        except ValueError as e:
            raise ConfigError(f"--ros2-drive: {e}") from None
        limits = CommandLimits(model=scenario.robots.model, max_speed=scenario.robots.max_speed,
                               offset=scenario.robots.offset)
    config = BridgeConfig(domain=domain_of(args.ros_domain, dict(os.environ)),
                          max_robots=robots, prefix=args.prefix, drive=drive,
                          limits=limits)
    cdr.typestore()   # without the [ros2] extra: one line now, before any session
    stop = StopFlag()
    session = open_session(args, stop)
    try:
        bridge = Bridge(session, config)
        bridge.subscribe()
        bridge.serve(stop)
    finally:
        session.close()
    log.info("%s", json.dumps({"published": bridge.published, "driven": bridge.driven,
                               "drops": bridge.drops.as_dict()}))
    print(f"swarm ros2: stopped; published {bridge.published}"
          + (f"; commands from cmd_vel {bridge.driven}" if config.drive else "")
          + f"; dropped {bridge.drops.as_dict()}", file=sys.stderr)
    return 0


class _Robot:
    """One simulated robot's ROS 2 node and publishers."""

    def __init__(self, bridge: Bridge, robot: int) -> None:
        self.robot = robot
        self.node = bridge.node(f"robot_{robot}")
        self.odom = bridge.publisher(self.node, topics.ODOM, robot)
        self.scan: Publisher | None = None   # declared with the robot's first scan: not every run has a laser
        self.last: Sense | None = None


class _Driven:
    """A robot driven from ROS 2: the sense message its next command answers, and how many
    Twists came since it (under the bridge's drive lock)."""

    def __init__(self, publisher: zenoh.Publisher) -> None:
        self.publisher = publisher
        self.sense: Sense | None = None
        self.answered = -1     # the tick of the last command put
        self.heard = False     # a good Twist came: its token is due (the serving thread declares it)
        self.token: zenoh.LivelinessToken | None = None
        self.taken = 0         # Twists admitted since the last sense message


class Bridge:
    """Swarm messages in (zenoh callbacks), ROS 2 samples out (its own thread); see the module's docstring."""

    def __init__(self, session: zenoh.Session, config: BridgeConfig) -> None:
        self.session = session
        self.config = config
        self.keys = Keys(config.prefix)
        self.drops = Drops("ros2")
        self.graph = Graph(session, config.domain)
        self.wake = threading.Event()
        self._lock = threading.Lock()
        self._state: WorldState | None = None
        self._leader: Leader | None = None
        self._senses: dict[int, Sense] = {}
        self.robots: dict[int, _Robot] = {}
        self.published = {t.name: 0 for t in topics.TOPICS if topics.BRIDGE in t.writers}
        self._names: dict[str, str] = {}   # a publisher's key -> its topic's name
        self._shown_state: WorldState | None = None
        self._shown_leader: Leader | None = None
        self.main = self.node(BRIDGE_NODE)
        self.tf = self.publisher(self.main, topics.TF)
        self.leader = self.publisher(self.main, topics.LEADER)
        self.clock = self.publisher(self.main, topics.CLOCK_TOPIC)
        self._drive_lock = threading.Lock()
        self._driven: dict[int, _Driven] = {}
        self.driven: dict[str, int] = {"commands": 0}

    # ---- the ROS 2 graph ----

    def node(self, name: str) -> Node:
        return self.graph.node(name)

    def publisher(self, node: Node, topic: topics.Topic, robot: int | None = None) -> Publisher:
        pub = self.graph.publisher(node, topic.of(robot), topic.ros_type, topic.qos)
        self._names[pub.key] = topic.name
        return pub

    def put(self, pub: Publisher, payload: bytes) -> None:
        self.graph.put(pub, payload)
        self.published[self._names[pub.key]] += 1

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
        driven = self._driven.get(sense.robot)
        if driven is not None:
            with self._drive_lock:
                if driven.sense is None or sense.tick > driven.sense.tick:
                    driven.sense, driven.taken = sense, 0
        self.wake.set()

    def on_cmd_vel(self, robot: int, sample: zenoh.Sample) -> None:
        """A Twist for a driven robot (zenoh's thread): bounded, then its command for the
        tick of the robot's newest sense message, the first of each tick only."""
        key, driven, limits = str(sample.key_expr), self._driven[robot], self.config.limits
        assert limits is not None   # set whenever robots are driven
        with self._drive_lock:
            driven.taken += 1
            if driven.taken > topics.CMD_VEL.per_tick:
                self.drops.add("over budget", key)
                return
        if not attached(sample):
            self.drops.add("no attachment", key)   # as rmw_zenoh's own subscribers drop it
            return
        try:
            twist = read_twist(sample.payload.to_bytes())
        except ValueError as e:
            self.drops.add(str(e), key)
            return
        velocity, why = limits.command(twist)
        if velocity is None:
            self.drops.add(why, key)
            return
        with self._drive_lock:
            if not driven.heard:
                driven.heard = True
                self.wake.set()
            sense = driven.sense
            if sense is None or sense.tick <= driven.answered:
                self.drops.add("no tick to answer" if sense is None else "tick answered", key)
                return
            driven.answered = sense.tick
            driven.publisher.put(Command(robot=robot, tick=sense.tick, velocity=velocity,
                                         sense_stamp_ns=sense.stamp_ns, model=limits.model).pack())
            self.driven["commands"] += 1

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
        for robot in sorted(self.config.drive):
            self.drive(robot)

    def drive(self, robot: int) -> None:
        """Take robot's commands from /robot_<robot>/cmd_vel: its command publisher, its
        subscription. Its liveliness token (the world moves only robots that are present, and
        waits for them to start) is declared once its first good Twist came (`join`)."""
        # a flood of commands must not block the bridge: a newer one supersedes a queued one
        self._driven[robot] = _Driven(self.session.declare_publisher(self.keys.cmd(robot), **qos(False)))

        def on_cmd_vel(sample: zenoh.Sample) -> None:
            self.on_cmd_vel(robot, sample)
        self.graph.subscription(self._robot(robot).node, topics.CMD_VEL.of(robot), topics.CMD_VEL.ros_type,
                                on_cmd_vel, topics.CMD_VEL.qos)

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

    def join(self) -> None:
        """Declare the token of each driven robot whose first good Twist came: it is present."""
        for robot, driven in self._driven.items():
            if driven.heard and driven.token is None:
                driven.token = self.session.liveliness().declare_token(self.keys.alive("robot", robot))
                self.graph.hold(driven.token)
                log.info("robot %d: driven from ROS 2 (its first Twist came); present", robot)

    def publish(self) -> None:
        """Publish what arrived since the last call."""
        self.join()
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
                robot.scan = self.publisher(robot.node, topics.SCAN, sense.robot)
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

