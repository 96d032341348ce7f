"""`swarm robot --id I`: one robot, one OS process.

It subscribes to its own sense message and to the leader, runs the flocking
law on what it senses (every detected point is an obstacle; it never learns
another robot's velocity), integrates its own velocity p <- p + u dt and
publishes only its own command.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time

import numpy as np

from swarm import law
from swarm.config import (ConfigError, ControllerParams, load_cluster_threshold, load_controller,
                          load_robot_model)
from swarm.kinematics import offset_point, wheel_command
from swarm.messages import Command, Leader, Sense
from swarm.perception import beta_points
from swarm.transport import (Drops, Keys, StopFlag, add_zenoh_arguments, decoding_callback,
                             open_session, qos, setup_logging)

log = logging.getLogger("swarm")

# A leader message more than this many ticks older than the sense message is
# stale: the robot stops tracking gamma and brakes to rest (u_gamma with
# q_gamma = q_i, p_gamma = 0) instead of chasing an old target.
LEADER_STALE_TICKS = 3
# The robot stops itself after hearing no sense message for this many ticks.
SENSE_MISSING_TICKS = 3


class Brain:
    """The robot's own state and law, free of transport: p_i and one step."""

    def __init__(self, robot: int, controller: ControllerParams, cluster_threshold: float = 0.05,
                 model: str = "point", offset: float = 0.1) -> None:
        if controller.law == "olfati-saber":
            raise ConfigError("controller.law: 'olfati-saber' needs the velocity of every neighbouring "
                              "robot, which a robot process cannot sense; it runs only in `swarm sim`")
        self.robot = robot
        self.controller = controller
        self.cluster_threshold = cluster_threshold
        self.model = model
        self.offset = offset
        self.p = np.zeros(2)

    def control_point(self, pose: np.ndarray) -> np.ndarray:
        """q_i (2,): the body centre, or for a unicycle the point l ahead of the axle (eq. 31)."""
        if self.model == "unicycle":
            return offset_point(pose[:2], pose[2], self.offset)
        return pose[:2]

    def beta_points(self, sense: Sense) -> np.ndarray:
        """Closest points (K, 2) of what the robot detects: given (ideal sensing) or
        found in its own laser scan, exactly as the in-process engine does."""
        scan = sense.scan
        if scan is None:
            return sense.points
        return beta_points(sense.pose, self.control_point(sense.pose), scan.start, scan.increment, scan.ranges,
                           scan.range_max, self.cluster_threshold, self.controller.gains.r, scan.full_circle)

    def step(self, sense: Sense, leader: Leader | None) -> np.ndarray:
        """The command (2,) for one sense message: p_i (m/s), or for a unicycle
        the wheel command (v, omega) of eq. (32)."""
        q = self.control_point(sense.pose)[None]
        if leader is None or leader.tick + LEADER_STALE_TICKS < sense.tick:
            q_gamma, p_gamma = q[0], np.zeros(2)
        else:
            q_gamma, p_gamma = leader.q, leader.p
        points = self.beta_points(sense)
        owner = np.zeros(len(points), dtype=np.int64)
        u = law.sakai(q, self.p[None], q_gamma, p_gamma, owner, points, self.controller.gains,
                      projection=self.controller.law == "sakai-projection")
        self.p = self.p + u[0] * sense.dt
        if self.model == "unicycle":
            return wheel_command(self.p, sense.pose[2], self.offset)
        return self.p

    def stop(self) -> np.ndarray:
        self.p = np.zeros(2)
        return self.p


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--id", type=int, required=True, dest="robot", help="robot id, 0 … N-1")
    parser.add_argument("--scenario", required=True, help="scenario file (its [controller] table is used)")
    parser.add_argument("--lockstep", action="store_true",
                        help="wait for the leader message of each sense message's tick")
    parser.add_argument("--sense-timeout", type=float, default=None, metavar="S",
                        help="stop after this long without a sense message "
                             f"(default: {SENSE_MISSING_TICKS} ticks of the last dt)")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    setup_logging(f"robot-{args.robot}")
    model, offset = load_robot_model(args.scenario)
    brain = Brain(args.robot, load_controller(args.scenario), load_cluster_threshold(args.scenario), model, offset)
    return main(args, brain)


class RobotNode:
    """Wires a Brain to zenoh, event-driven.

    Each step runs in the zenoh callback of the message that completes it
    (the sense message, or in lockstep the leader of the same tick if it
    comes second): on this machine every thread hand-off costs a wake-up of
    0.1-1 ms (docs/benchmarks.md), more than the law itself. A lock keeps
    steps one at a time, so the node behaves as a single thread.
    """

    def __init__(self, brain: Brain, publisher, lockstep: bool, drops: Drops, cmd_key: str) -> None:
        self.brain = brain
        self.publisher = publisher
        self.lockstep = lockstep
        self.drops = drops
        self.cmd_key = cmd_key
        self.lock = threading.Lock()
        self.leader: Leader | None = None
        self.waiting: Sense | None = None   # lockstep: a sense message whose leader is not in yet
        self.last_tick = -1
        self.dt: float | None = None
        self.heard = time.monotonic()
        self.stopped = False

    def on_sense(self, sense: Sense, key: str) -> None:
        with self.lock:
            self.heard = time.monotonic()
            if self.stopped and sense.tick <= self.last_tick:
                # the world went away and came back (restarted): follow its new clock
                log.info("robot %d: the world restarted at tick %d", self.brain.robot, sense.tick)
                self.last_tick = sense.tick - 1
            if sense.tick <= self.last_tick:
                self.drops.add("stale tick", key, f"tick {sense.tick} after {self.last_tick}")
                return
            self.waiting = sense
            self._step()

    def on_leader(self, leader: Leader, _key: str) -> None:
        with self.lock:
            self.leader = leader
            self._step()

    def _step(self) -> None:
        sense = self.waiting
        if sense is None or (self.lockstep and (self.leader is None or self.leader.tick < sense.tick)):
            return
        self.waiting = None
        if self.stopped:
            log.info("robot %d: sense messages are back at tick %d", self.brain.robot, sense.tick)
            self.stopped = False
        command = self.brain.step(sense, self.leader)
        self.publisher.put(Command(self.brain.robot, sense.tick, command, sense_stamp_ns=sense.stamp_ns,
                                   model=self.brain.model).pack())
        self.last_tick, self.dt = sense.tick, sense.dt

    def watchdog(self, timeout: float | None) -> None:
        """Stop the robot if no sense message came for timeout (s), default 3 ticks."""
        with self.lock:
            timeout = timeout or (SENSE_MISSING_TICKS * self.dt if self.dt else None)
            if timeout and not self.stopped and time.monotonic() - self.heard > timeout:
                log.warning("robot %d: no sense message for %.2f s; commanding zero velocity",
                            self.brain.robot, timeout)
                stop = self.brain.stop()
                if self.last_tick >= 0:  # a robot that never sensed has nothing to stop (and no tick)
                    self.publisher.put(Command(self.brain.robot, self.last_tick, stop,
                                               model=self.brain.model).pack())
                self.stopped = True


def main(args: argparse.Namespace, brain: Brain) -> int:
    keys = Keys(args.prefix)
    stop = StopFlag()
    drops = Drops(f"robot {brain.robot}")

    def own_id(message: Sense, key: str) -> str | None:
        return None if message.robot == brain.robot else "id mismatch"

    session = open_session(args)
    try:
        publisher = session.declare_publisher(keys.cmd(brain.robot), **qos(args.lockstep))
        node = RobotNode(brain, publisher, args.lockstep, drops, keys.cmd(brain.robot))
        session.declare_subscriber(keys.leader, decoding_callback(Leader, drops, node.on_leader))
        session.declare_subscriber(keys.sense(brain.robot), decoding_callback(Sense, drops, node.on_sense, own_id))
        token = session.liveliness().declare_token(keys.alive("robot", brain.robot))
        log.info("robot %d up, law %s", brain.robot, brain.controller.law)
        while not stop.wait(node.dt or 0.1):
            node.watchdog(args.sense_timeout)
        token.undeclare()
    finally:
        session.close()
        # The last line of the log: what this robot dropped, for operators and tests.
        print(json.dumps({"robot": brain.robot, "drops": drops.as_dict()}), file=sys.stderr, flush=True)
    return 0
