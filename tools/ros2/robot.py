"""`swarm robot --id I --ros2 [--namespace NS] [--scan TOPIC ...] [--odom TOPIC] [--cmd-vel TOPIC]`.

The robot half-step of swarm/step.py (the same Brain as `swarm robot`) on a
ROS 2 robot: its laser scans (sensor_msgs/LaserScan, one or more topics,
merged) and its odometry (nav_msgs/Odometry) come from ROS 2 topics over
rmw_zenoh, γ from the swarm's leader key, and the unicycle's (v, ω) of eq.
(31-32) go out as a geometry_msgs/Twist on cmd_vel (a point robot's p_i as
linear.x, linear.y). One step per scan of the first --scan topic, with the
odometry of its stamp (or the first that comes after it), the newest scan of
every other topic and the newest γ; in a lockstep run (the world's run
announcement says so) the odometry of the scan's tick and γ of that tick,
as `swarm robot` steps in lockstep.

It says hello and holds the robot's liveliness token as `swarm robot` does
(`swarm status` lists it). When scans, odometry or γ stop arriving for
STALE_TICKS ticks (in lockstep, whose ticks have no wall period, for as long
as `swarm robot` waits for a sense message there) it puts a zero Twist and
says so in one line; it steps again once all three are back.

Every ROS 2 message is hostile, bounded by its type's row of the topic table
(tools/ros2/topics.py, whatever topic it comes on): more than max_hz a second
on a topic, a sample larger than max_bytes or without rmw_zenoh's attachment,
a scan of more beams than a scenario may declare, one whose geometry is not a
scanner's, an odometry that is not finite or lies outside the world's
bounds is dropped and counted. Beams that are not finite or not within
[range_min, range_max] (REP 117's NaN and ±inf among them) read as misses,
and are counted. The drops are printed when it stops (SIGTERM, Ctrl-C).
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
from typing import Any

import numpy as np
import zenoh

from swarm import presence
from swarm.config import ConfigError, load_robot_spec, scenario_digest
from swarm.drive import Unicycle
from swarm.keys import RUN_HZ, Keys
from swarm.limits import leader_problem, within
from swarm.messages import Leader, Run, Scan, Sense
from swarm.robot import SENSE_MISSING_TICKS, Brain
from swarm.tools.ros2 import cdr, topics
from swarm.tools.ros2.bridge import domain_of
from swarm.tools.ros2.graph import Graph, attached
from swarm.transport import RATE_FACTOR, Drops, SlowLane, StopFlag, decoding_callback, open_session, setup_logging
from swarm.world.scenario import load_scenario

log = logging.getLogger("swarm")

# Scans, odometry or γ older than this many ticks stop the robot (a zero Twist).
STALE_TICKS = 5
# No laser of a ground robot sees further (m); the world's range is bounded by the world's size.
MAX_RANGE_M = 1000.0
# A scan's beams may span 2π up to float32 rounding of angle_increment (LaserScan holds float32).
FULL_CIRCLE_SLACK = 1e-5
WATCH_S = 0.1   # how often the main thread looks for silence


@dataclass(frozen=True, kw_only=True)
class RosRobotConfig:
    robot: int
    domain: int
    namespace: str
    scans: tuple[str, ...]
    odom: str
    cmd_vel: str
    dt: float           # the scenario's world.dt (s): the period the law integrates over
    prefix: str


def resolve(namespace: str, topic: str) -> str:
    """A topic name as ROS 2 resolves it: absolute as given, else below the namespace."""
    if topic.startswith("/"):
        return topic
    return f"{namespace.rstrip('/')}/{topic}"


def config_of(args: argparse.Namespace, dt: float) -> RosRobotConfig:
    namespace = args.namespace or f"/robot_{args.robot}"
    if not namespace.startswith("/"):
        namespace = "/" + namespace
    return RosRobotConfig(robot=args.robot, domain=domain_of(args.ros_domain, dict(os.environ)), namespace=namespace,
                          scans=tuple(resolve(namespace, t) for t in (args.scan or [topics.SCAN.name])),
                          odom=resolve(namespace, args.odom or topics.ODOM.name),
                          cmd_vel=resolve(namespace, args.cmd_vel or topics.CMD_VEL.name), dt=dt, prefix=args.prefix)


def run(args: argparse.Namespace) -> int:
    setup_logging(f"robot-{args.robot}")
    scenario = load_scenario(args.scenario)
    config = config_of(args, scenario.world.dt)
    for topic in (*config.scans, config.odom, config.cmd_vel):
        if not 0 < len(topic) <= 200 or "//" in topic or any(c in topic for c in "*$?# %"):
            raise ConfigError(f"not a ROS 2 topic name: {topic[:60]!r}")
    brain = Brain(args.robot, load_robot_spec(args.scenario))
    cdr.typestore()   # without the [ros2] extra: one line now, before any session
    return main(config, brain, scenario_digest(args.scenario), args)


# ---- reading ROS 2 messages: pure, each returns the reason to drop ----

def scan_of(message: Any) -> tuple[Scan | None, str, int]:
    """A sensor_msgs/LaserScan as the swarm's Scan (beam k at start + k × increment from the
    heading, a miss at range_max), or None and why; and how many beams were read as misses."""
    ranges = np.asarray(message.ranges, dtype=np.float32)
    start, increment = float(message.angle_min), float(message.angle_increment)
    low, high = float(message.range_min), float(message.range_max)
    n = len(ranges)
    if not 1 <= n <= topics.beams_bound():
        return None, "beam count", 0
    if not (math.isfinite(start) and math.isfinite(increment) and increment != 0.0 and abs(start) <= 2 * math.pi):
        return None, "scan geometry", 0
    if not (math.isfinite(low) and math.isfinite(high) and 0.0 <= low < high <= MAX_RANGE_M):
        return None, "scan geometry", 0
    if increment < 0:   # a laser mounted upside down sweeps clockwise: the same beams, counter-clockwise
        start, increment, ranges = start + increment * (n - 1), -increment, ranges[::-1]
    span = n * increment
    if span > 2 * math.pi + FULL_CIRCLE_SLACK:
        return None, "scan geometry", 0
    if abs(span - 2 * math.pi) <= FULL_CIRCLE_SLACK:
        increment = 2 * math.pi / n   # a full circle in float32: exactly one, as the world's scans are
    bad = ~((ranges >= low) & (ranges <= high))   # NaN compares false: a miss too
    misses = int(bad.sum())
    if misses:
        ranges = np.where(bad, np.float32(high), ranges)
    return Scan(start=start, increment=increment, range_min=low, range_max=high,
                ranges=np.ascontiguousarray(ranges, dtype=np.float32)), "", misses


def merge(scans: list[Scan]) -> Scan:
    """Several lasers at the body centre as one 360° scan: each beam binned at the finest
    increment, the nearest range per bin, a miss (the longest range_max) where no beam falls."""
    if len(scans) == 1:
        return scans[0]
    increment = min(s.increment for s in scans)
    n = max(1, int(round(2 * math.pi / increment)))
    increment, start = 2 * math.pi / n, scans[0].start
    range_max = max(s.range_max for s in scans)
    merged = np.full(n, np.float32(range_max), dtype=np.float32)
    for s in scans:
        ranges = np.where(s.ranges >= s.range_max, np.float32(range_max), s.ranges)   # a miss stays one
        angles = s.start + s.increment * np.arange(len(ranges))
        bins = np.rint((angles - start) / increment).astype(np.int64) % n
        np.minimum.at(merged, bins, ranges.astype(np.float32))
    return Scan(start=start, increment=increment, range_min=min(s.range_min for s in scans), range_max=range_max,
                ranges=merged)


def pose_of(message: Any) -> tuple[np.ndarray | None, str]:
    """A nav_msgs/Odometry's pose as (x m, y m, heading rad), world frame, or None and why."""
    pose = message.pose.pose
    p, o = pose.position, pose.orientation
    values = (p.x, p.y, o.x, o.y, o.z, o.w)
    if not all(math.isfinite(v) for v in values):
        return None, "not finite"
    if not 0.5 <= math.hypot(math.hypot(o.x, o.y), math.hypot(o.z, o.w)) <= 2.0:
        return None, "not a rotation"
    yaw = math.atan2(2.0 * (o.w * o.z + o.x * o.y), 1.0 - 2.0 * (o.y * o.y + o.z * o.z))
    return np.array([float(p.x), float(p.y), yaw]), ""


def _seconds(message: Any) -> float:
    """A message's header stamp (s); -inf for one that is not finite."""
    stamp = message.header.stamp
    seconds = float(stamp.sec) + float(stamp.nanosec) * 1e-9
    return seconds if math.isfinite(seconds) else -math.inf


class RosRobot:
    """The Brain between ROS 2 topics and cmd_vel; zenoh's callbacks step it under one lock."""

    def __init__(self, config: RosRobotConfig, brain: Brain, graph: Graph, drops: Drops) -> None:
        self.config, self.brain, self.graph, self.drops = config, brain, graph, drops
        self.lock = threading.Lock()
        self.stale_s = STALE_TICKS * config.dt
        self.lockstep = False   # the world's announced run's mode (realtime until one is heard)
        self.node = graph.node(f"swarm_robot_{config.robot}", config.namespace)
        self.twist_pub = graph.publisher(self.node, config.cmd_vel, topics.CMD_VEL.ros_type, topics.CMD_VEL.qos)
        self.scans: dict[str, tuple[float, Scan]] = {}
        self.pose: tuple[float, np.ndarray] | None = None
        self.pose_stamp = -math.inf   # the newest odometry's header stamp (s)
        self.waiting = -math.inf      # the stamp of a first-topic scan not stepped on yet, or -inf
        self.leader: tuple[float, Leader] | None = None
        self.stopped = True      # nothing sent yet: the robot stands
        self.missing = ""        # what is missing, said once
        self.counts = {"steps": 0, "twists": 0, "zero twists": 0, "beams read as misses": 0}
        self._rate_lock = threading.Lock()
        self._windows: dict[str, list[int]] = {}   # key -> [this second, samples in it]
        for topic in config.scans:
            graph.subscription(self.node, topic, topics.SCAN.ros_type, self._scan_callback(topic), topics.SCAN.qos)
        graph.subscription(self.node, config.odom, topics.ODOM.ros_type, self.on_odom, topics.ODOM.qos)

    def _scan_callback(self, topic: str) -> Callable[[zenoh.Sample], None]:
        def on_scan(sample: zenoh.Sample) -> None:
            self.on_scan(topic, sample)
        return on_scan

    def _over_budget(self, key: str, max_hz: float) -> bool:
        second = int(time.monotonic())
        with self._rate_lock:
            window = self._windows.setdefault(key, [second, 0])   # keys: only the few subscribed to
            if window[0] != second:
                window[0], window[1] = second, 0
            window[1] += 1
            return window[1] > max_hz

    def _payload(self, sample: zenoh.Sample, topic: topics.Topic) -> bytes | None:
        key = str(sample.key_expr)
        if self._over_budget(key, topic.max_hz):
            self.drops.add("over budget", key)
            return None
        if len(sample.payload) > topic.max_bytes:
            self.drops.add("too large", key)
            return None
        if not attached(sample):
            self.drops.add("no attachment", key)
            return None
        return sample.payload.to_bytes()

    def on_scan(self, topic: str, sample: zenoh.Sample) -> None:
        payload = self._payload(sample, topics.SCAN)
        if payload is None:
            return
        try:
            message = cdr.deserialize(payload, topics.SCAN.ros_type)
            scan, why, misses = scan_of(message)
        except cdr.WireError:
            self.drops.add("not CDR", str(sample.key_expr))
            return
        if scan is None:
            self.drops.add(why, str(sample.key_expr))
            return
        with self.lock:
            self.counts["beams read as misses"] += misses
            self.scans[topic] = (time.monotonic(), scan)
            if topic == self.config.scans[0]:
                # the pose of the scan's own instant: now if that odometry is in, else with the next
                # one (zenoh hands two topics over on two threads, in either order)
                self.waiting = _seconds(message)
                if self.pose_stamp >= self.waiting and self._gamma_in():
                    self._step()

    def on_odom(self, sample: zenoh.Sample) -> None:
        payload = self._payload(sample, topics.ODOM)
        if payload is None:
            return
        try:
            message = cdr.deserialize(payload, topics.ODOM.ros_type)
            pose, why = pose_of(message)
        except cdr.WireError:
            self.drops.add("not CDR", str(sample.key_expr))
            return
        if pose is not None and not within(pose[:2], self.brain.spec.limits):
            pose, why = None, "out of bounds"
        if pose is None:
            self.drops.add(why, str(sample.key_expr))
            return
        with self.lock:
            self.pose, self.pose_stamp = (time.monotonic(), pose), _seconds(message)
            if self.waiting > -math.inf and (self.pose_stamp >= self.waiting or not self.lockstep) \
                    and self._gamma_in():
                self._step()

    def on_leader(self, leader: Leader, key: str) -> None:
        problem = leader_problem(self.brain.spec.limits, leader.q, leader.p)
        if problem:
            self.drops.add(problem, key)
            return
        with self.lock:
            self.leader = (time.monotonic(), leader)
            if self.lockstep and self.waiting > -math.inf and self.pose_stamp >= self.waiting and self._gamma_in():
                self._step()

    def on_run(self, run: Run, _key: str) -> None:
        """The world's run: in lockstep a step waits for γ of its scan's tick, and the inputs
        are stale only after as long as `swarm robot` waits for a sense message there."""
        with self.lock:
            self.lockstep = run.mode == "lockstep"
            self.stale_s = SENSE_MISSING_TICKS * run.timeout if self.lockstep else STALE_TICKS * self.config.dt

    def _gamma_in(self) -> bool:
        """Under the lock: γ for the waiting scan. In lockstep the bridge stamps a scan with its
        tick's time, and the leader answers that tick's state: γ of that tick (or a later one),
        whichever of scan, odometry and γ comes last (zenoh hands them over on their own
        threads); taking the newest made a lockstep run differ from run to run. In realtime
        whatever γ there is (its staleness is the watchdog's)."""
        if not self.lockstep:
            return True
        return self.leader is not None and self.leader[1].time >= self.waiting - self.config.dt / 2

    def _missing(self, now: float) -> str:
        """Under the lock: what has not arrived within stale_s ('' if all has)."""
        fresh = now - self.stale_s
        gone = [topic for topic in self.config.scans if topic not in self.scans or self.scans[topic][0] < fresh]
        if self.pose is None or self.pose[0] < fresh:
            gone.append(self.config.odom)
        if self.leader is None or self.leader[0] < fresh:
            gone.append("γ (the swarm's leader)")
        return ", ".join(gone)

    def _step(self) -> None:
        """Under the lock: one half-step on the newest scan(s), odometry and γ, its Twist out."""
        if self._missing(time.monotonic()):
            return   # the watchdog says it, and stops the robot
        self.waiting = -math.inf
        assert self.pose is not None and self.leader is not None
        leader = self.leader[1]
        if self.stopped:
            log.info("robot %d: scans, odometry and γ are in; driving", self.config.robot)
            self.stopped, self.missing = False, ""
        scan = merge([self.scans[t][1] for t in self.config.scans])
        # the Brain's γ staleness is by tick; here it is by wall clock (_missing), so the tick is γ's
        sense = Sense(robot=self.config.robot, tick=leader.tick, time=leader.time, dt=self.config.dt,
                      pose=self.pose[1], velocity=np.zeros(2), points=np.zeros((0, 2)), scan=scan)
        command = self.brain.step(sense, leader)
        self._put(float(command[0]), float(command[1]))
        self.counts["steps"] += 1

    def _put(self, a: float, b: float) -> None:
        unicycle = self.brain.model == Unicycle.name
        self.graph.put(self.twist_pub, cdr.twist(a, b) if unicycle else cdr.planar_twist(a, b))
        self.counts["twists"] += 1

    def watchdog(self) -> None:
        """A zero Twist when scans, odometry or γ stopped arriving, and one at the start
        (the bridge drives the robot, holding its token, from its first Twist on); said once.
        A stopped robot puts no more: a second zero Twist while the inputs came in one by
        one at a run's start answered its first tick in the bridge in place of the step's."""
        with self.lock:
            missing = self._missing(time.monotonic())
            if not missing or (self.stopped and missing == self.missing):
                return
            if not self.stopped or self.counts["twists"]:
                log.warning("robot %d: no %s for %.2f s; %s", self.config.robot, missing, self.stale_s,
                            "stopped" if self.stopped else f"zero Twist on {self.config.cmd_vel}")
            if not self.stopped or not self.counts["twists"]:
                self.brain.stop()
                self._put(0.0, 0.0)
                self.counts["zero twists"] += 1
            self.stopped, self.missing = True, missing


def main(config: RosRobotConfig, brain: Brain, digest: str, zenoh_args: argparse.Namespace) -> int:
    keys = Keys(config.prefix)
    stop = StopFlag()
    drops = Drops(f"robot {config.robot}")
    session = open_session(zenoh_args, stop)
    robot: RosRobot | None = None
    try:
        graph = Graph(session, config.domain)
        robot = RosRobot(config, brain, graph, drops)
        session.declare_subscriber(keys.leader, decoding_callback(Leader, drops, robot.on_leader))
        SlowLane(session, keys.run, Run, drops, robot.on_run, RATE_FACTOR * RUN_HZ)
        graph.hold(session.liveliness().declare_token(keys.alive("robot", config.robot)))
        greet = presence.Greeter(session.declare_publisher(keys.hello(config.robot)), "robot", config.robot,
                                 digest)
        log.info("robot %d up on ROS 2 (domain %d): scans %s, odometry %s, Twist on %s", config.robot,
                 config.domain, ", ".join(config.scans), config.odom, config.cmd_vel)
        while not stop:
            greet(None, time.monotonic())
            robot.watchdog()
            stop.wait(WATCH_S)
    finally:
        session.close()
        counts = robot.counts if robot is not None else {}
        print(json.dumps({"robot": config.robot, "ros2": counts, "drops": drops.as_dict()}), file=sys.stderr,
              flush=True)
    return 0
