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
import queue
import sys
import time

import numpy as np

from swarm import law
from swarm.config import ConfigError, ControllerParams, load_controller
from swarm.messages import Command, Leader, Sense
from swarm.transport import (Drops, Keys, Latest, StopFlag, add_zenoh_arguments, decoding_callback,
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

    def __init__(self, robot: int, controller: ControllerParams) -> None:
        if controller.law == "olfati-saber":
            raise ConfigError("controller.law: 'olfati-saber' needs the velocity of every neighbouring "
                              "robot, which a robot process cannot sense; it runs only in `swarm sim`")
        self.robot = robot
        self.controller = controller
        self.p = np.zeros(2)

    def step(self, sense: Sense, leader: Leader | None) -> np.ndarray:
        """New velocity command p_i (2,) m/s from one sense message."""
        q = sense.pose[None, :2]
        if leader is None or leader.tick + LEADER_STALE_TICKS < sense.tick:
            q_gamma, p_gamma = sense.pose[:2], np.zeros(2)
        else:
            q_gamma, p_gamma = leader.q, leader.p
        owner = np.zeros(len(sense.points), dtype=np.int64)
        u = law.sakai(q, self.p[None], q_gamma, p_gamma, owner, sense.points, self.controller.gains,
                      projection=self.controller.law == "sakai-projection")
        self.p = self.p + u[0] * sense.dt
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
    parser.add_argument("--leader-timeout", type=float, default=5.0, metavar="S",
                        help="in --lockstep, how long to wait for the leader of a tick")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    setup_logging(f"robot-{args.robot}")
    brain = Brain(args.robot, load_controller(args.scenario))
    return main(args, brain)


def main(args: argparse.Namespace, brain: Brain) -> int:
    keys = Keys(args.prefix)
    stop = StopFlag()
    drops = Drops(f"robot {brain.robot}")
    senses: queue.Queue = queue.Queue()
    leader = Latest()

    def own_id(message: Sense, key: str) -> str | None:
        return None if message.robot == brain.robot else "id mismatch"

    session = open_session(args)
    try:
        publisher = session.declare_publisher(keys.cmd(brain.robot), **qos(args.lockstep))
        session.declare_subscriber(keys.sense(brain.robot),
                                   decoding_callback(Sense, drops, lambda m, k: senses.put(m), own_id))
        session.declare_subscriber(keys.leader, decoding_callback(Leader, drops, leader.put))
        token = session.liveliness().declare_token(keys.alive("robot", brain.robot))
        log.info("robot %d up, law %s", brain.robot, brain.controller.law)
        last_tick, dt, stopped = -1, None, False
        heard = time.monotonic()
        while not stop:
            try:
                # Short waits, so SIGTERM is noticed within 0.1 s.
                sense = senses.get(timeout=0.1)
            except queue.Empty:
                timeout = args.sense_timeout or (SENSE_MISSING_TICKS * dt if dt else None)
                if timeout and not stopped and time.monotonic() - heard > timeout:
                    log.warning("robot %d: no sense message for %.2f s; commanding zero velocity",
                                brain.robot, timeout)
                    publisher.put(Command(brain.robot, last_tick, brain.stop()).pack())
                    stopped = True
                continue
            heard = time.monotonic()
            while not senses.empty():  # act on the newest
                sense = senses.get_nowait()
            if sense.tick <= last_tick:
                drops.add("stale tick", keys.sense(brain.robot), f"tick {sense.tick} after {last_tick}")
                continue
            if stopped:
                log.info("robot %d: sense messages are back at tick %d", brain.robot, sense.tick)
                stopped = False
            if args.lockstep:
                gamma = leader.wait_for(lambda m: m.tick >= sense.tick, args.leader_timeout)
            else:
                gamma = leader.get()
            velocity = brain.step(sense, gamma)
            publisher.put(Command(brain.robot, sense.tick, velocity, sense_stamp_ns=sense.stamp_ns).pack())
            last_tick, dt = sense.tick, sense.dt
        token.undeclare()
    finally:
        session.close()
        # The last line of the log: what this robot dropped, for operators and tests.
        print(json.dumps({"robot": brain.robot, "drops": drops.as_dict()}), file=sys.stderr, flush=True)
    return 0
