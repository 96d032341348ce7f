"""`swarm robot --id I`: one robot, one OS process.

It subscribes to its own sense message (which carries γ, relayed by the
world from the leader), runs the flocking law on what it senses (every
detected point is an obstacle; it never learns another robot's velocity),
integrates its own velocity p <- p + u dt and publishes only its own command.

It follows the run the world announces (swarm/messages.py `Run`): the mode
(in lockstep the world sends each tick's sense messages with γ of that
tick), and the end: when the world finishes, the robot exits 0, or with
``--persist`` waits for the next run.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
import zenoh
from zenoh.handlers import RingChannel

from swarm import presence
from swarm.config import ConfigError, load_robot_spec, scenario_digest
from swarm.drive import Point
from swarm.escape import EscapeState
from swarm.keys import RUN_HZ, Keys
from swarm.law_scalar import SCALAR_LAWS, Pair
from swarm.laws import LAWS, Seen
from swarm.limits import MAX_TICK_JUMP
from swarm.limits_scalar import leader_problem_few, sense_problem_few
from swarm.messages import Command, Leader, Run, Sense
from swarm.presence import world_present
from swarm.step import RobotSpec, control_points, scalar_velocity, seen_in_scans, single_step
from swarm.transport import (
    RATE_FACTOR,
    SLOW_RING,
    Drops,
    SlowLane,
    StopFlag,
    add_zenoh_arguments,
    decoding_callback,
    drain,
    open_session,
    qos,
    setup_logging,
)

log = logging.getLogger("swarm")

# A leader message more than this many ticks older than the sense message is
# stale: the robot stops tracking gamma and brakes to rest (u_gamma with
# q_gamma = q_i, p_gamma = 0) instead of chasing an old target.
LEADER_STALE_TICKS = 3
# The robot stops itself after hearing no (acceptable) sense message for this many ticks.
SENSE_MISSING_TICKS = 3
# A sense message more than MAX_TICK_JUMP ticks ahead of the last one is not
# believed at once (swarm/limits.py); after RESYNC_AFTER of them in a row the
# robot follows them (a world that ran on while this robot was cut off for
# longer than that).
RESYNC_AFTER = 3
# The main loop takes the run announcements and looks at the run (its end, a change
# of mode) at least this often (s).
IDLE_CHECK_S = 0.5
# Point counts whose Seen.owner a robot keeps made (a robot sees a handful of objects;
# a hostile sender's counts must not grow the cache).
OWNER_CACHE = 64


class Brain:
    """The robot's own state and law, free of transport: p_i and one step."""

    def __init__(self, robot: int, spec: RobotSpec) -> None:
        if not LAWS[spec.law].robot_process:
            raise ConfigError(f"controller.law: {spec.law!r} needs the velocity of every neighbouring "
                              "robot, which a robot process cannot sense; it runs only in `swarm sim`")
        self.robot = robot
        self.spec = spec
        self.p = np.zeros(2)
        self.escape: EscapeState | None = None   # its own escape memory (one row of what the engine keeps for N robots)
        self.owners: dict[int, np.ndarray] = {}
        # a point robot whose law has a scalar twin and which does not escape steps on floats alone
        self.direct = spec.law in SCALAR_LAWS and isinstance(spec.drive, Point) and not spec.escape.enabled
        self.reset()

    @property
    def model(self) -> str:
        return self.spec.model

    def seen(self, sense: Sense, q: np.ndarray) -> Seen:
        """Closest points of what the robot detects: given (ideal sensing) or found
        in its own laser scan, by the code the in-process engine runs."""
        scan = sense.scan
        if scan is None:
            return Seen(owner=self._owner(len(sense.points)), points=sense.points)
        return seen_in_scans(self.spec, sense.pose[None, :2], sense.pose[None, 2], q, scan.start, scan.increment,
                             scan.range_max, scan.full_circle, scan.ranges[None])

    def _owner(self, count: int) -> np.ndarray:
        """Seen.owner of count points of this one robot: zeros, made once per count (read only)."""
        owner = self.owners.get(count)
        if owner is None:
            owner = np.zeros(count, dtype=np.int64)
            owner.flags.writeable = False
            if len(self.owners) < OWNER_CACHE:
                self.owners[count] = owner
        return owner

    def step(self, sense: Sense, leader: Leader | None) -> np.ndarray:
        """The command (2,) for one sense message: p_i (m/s), or for a unicycle
        the wheel command (v, omega) of eq. (32)."""
        if self.direct and sense.scan is None:
            # the point's control point is its centre and its command its velocity: the law's
            # scalar twin on the message's own numbers (swarm/step.py's scalar_velocity)
            x, y, _ = sense.pose.tolist()
            fresh = leader is not None and leader.tick + LEADER_STALE_TICKS >= sense.tick
            q_g: Pair = leader.q.tolist() if fresh and leader is not None else (x, y)
            p_g: Pair = leader.p.tolist() if fresh and leader is not None else (0.0, 0.0)
            self.p = np.array(scalar_velocity(self.spec, (x, y), self.p.tolist(), q_g, p_g, sense.points, sense.dt))
            return self.p
        centre, heading = sense.pose[None, :2], sense.pose[None, 2]
        q = control_points(self.spec, centre, heading)
        if leader is None or leader.tick + LEADER_STALE_TICKS < sense.tick:
            q_gamma, p_gamma = q[0], np.zeros(2)
        else:
            q_gamma, p_gamma = leader.q, leader.p
        p, command, self.escape = single_step(self.spec, self.escape, q, heading, self.p[None], q_gamma, p_gamma,
                                              self.seen(sense, q), sense.dt)
        self.p = p[0]
        return command[0]

    def stop(self) -> np.ndarray:
        self.p = np.zeros(2)
        return self.p

    def reset(self) -> None:
        """A new run: rest, and no escape memory of the last one."""
        self.stop()
        self.escape = EscapeState.initial(1, self.spec.escape) if self.spec.escape.enabled else None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--id", type=int, required=True, dest="robot", help="robot id, 0 … N-1")
    parser.add_argument("--scenario", required=True,
                        help="scenario file or built-in name (its [controller], [escape], robots.model/offset/"
                             "max_speed, world.bounds/dt and sensing.cluster_threshold are used)")
    parser.add_argument("--sense-timeout", type=float, default=None, metavar="S",
                        help="command zero velocity after this long without a sense message "
                             f"(default: {SENSE_MISSING_TICKS} ticks of the last dt; in lockstep "
                             f"{SENSE_MISSING_TICKS} times the world's tick timeout)")
    parser.add_argument("--persist", action="store_true",
                        help="when the world finishes a run, wait for the next one instead of exiting")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    setup_logging(f"robot-{args.robot}")
    return main(args, Brain(args.robot, load_robot_spec(args.scenario)), scenario_digest(args.scenario))


class Outbox(Protocol):
    """Where a node's commands go: its zenoh publisher (None until the world announces the run's mode)."""

    def put(self, payload: bytes) -> None: ...


class RobotNode:
    """Wires a Brain to zenoh, event-driven.

    Each step runs in the zenoh callback of the sense message: a hand-off to
    another thread would cost a wake-up, more than the law itself
    (docs/benchmarks.md). The sense message carries γ, which the world relays
    from the leader (in lockstep γ of the message's own tick), so a robot
    hears one message a tick; γ is checked as it comes (a bad one counted,
    the last good one kept). A lock keeps steps one at a time, so the node
    behaves as a single thread.
    """

    def __init__(self, brain: Brain, publisher: Outbox | None, lockstep: bool, drops: Drops, cmd_key: str) -> None:
        self.brain = brain
        self.publisher = publisher
        self.lockstep = lockstep
        self.drops = drops
        self.cmd_key = cmd_key
        self.lock = threading.Lock()
        self.leader: Leader | None = None   # the last good γ the world relayed
        self.last_tick = -1
        self.dt: float | None = None
        self.heard = time.monotonic()
        self.stopped = False
        self.jumps = 0  # sense messages in a row too far ahead of the last tick
        self.run: Run | None = None   # the run the world announced, once heard
        self.finished = False         # the world announced the end of that run
        # Whether the world's liveliness token is present; None: not watched (the node
        # then takes announcements at their word). A token is the one thing no other
        # process can fake away: a run is followed only while a world is there, and
        # its end is believed only once that world is gone (it leaves on finishing).
        self.world: bool | None = None
        self.ending: int | None = None   # a run whose 'finished' came while the world was still there
        self.world_left = False          # the world's token went away since this run began
        # Takes the world token's changes, then the run announcements, waiting in their rings
        # (main's; neither has a thread of its own)
        self.take_slow: Callable[[], None] = lambda: None

    def on_world_token(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.world = sample.kind == zenoh.SampleKind.PUT
            if not self.world:
                self.world_left = True
                if self.run is not None and self.ending == self.run.run:
                    self._finish()

    def _finish(self) -> None:
        """Under the lock: the world ended the run this robot follows."""
        if not self.finished:
            self.finished = self.stopped = True   # no zero-velocity warning after the end
            self.brain.stop()

    def on_run(self, run: Run, _key: str) -> None:
        """Follow the world's announcement: its mode, and a new run from a clean start."""
        with self.lock:
            new = self.run is None or run.run != self.run.run
            if new and run.phase == "finished":
                return   # the end of a run this robot never took part in
            if new and self.world is False:
                self.drops.add("no world", _key, f"run {run.run} announced while no world is present")
                return
            if run.phase == "finished" and self.world and not self.world_left:
                # believed when the world's token goes; until then nothing changes. A token that went
                # and came back since the run began counts as gone: the rings are taken a few times a
                # second, and a next world may be there before this run's end is taken out
                self.ending = run.run
                return
            if new and self.run is not None and self.run.phase == "running" and not (self.finished or self.stopped):
                # A world that restarts is heard only after its predecessor's sense messages
                # stopped; another run's announcement while they still come is forged or a
                # second world, and must not reset this robot mid-run.
                self.drops.add("another run", _key, f"run {run.run} while {self.run.run} runs")
                return
            if new:
                if self.run is not None:
                    log.info("robot %d: the world announced a new run (%d, %s)", self.brain.robot, run.run, run.mode)
                self.leader, self.last_tick, self.dt = None, -1, None
                self.stopped, self.jumps, self.finished, self.world_left = False, 0, False, False
                self.brain.reset()
                self.heard = time.monotonic()
            self.run = run
            self.lockstep = run.mode == "lockstep"
            if run.phase == "finished":
                self._finish()

    def on_sense(self, sense: Sense, key: str) -> None:
        if self.finished or self.stopped or sense.tick <= self.last_tick:
            # Between runs, with its world gone, or on a clock that went back (a next world's):
            # the first sense messages of a next run must meet a robot reset for it, so the slow
            # rings are read first. A robot in a run never reads them here: their traffic stays
            # off the thread of the tick.
            self.take_slow()
        with self.lock:
            problem = sense_problem_few(self.brain.spec.limits, sense.pose, sense.points)
            if problem:
                self.drops.add(problem, key)
                return
            if self.last_tick >= 0 and sense.tick > self.last_tick + MAX_TICK_JUMP:
                self.jumps += 1
                if self.jumps < RESYNC_AFTER:
                    self.drops.add("tick jump", key, f"tick {sense.tick} after {self.last_tick}")
                    return
                log.info("robot %d: following the world's ticks from %d", self.brain.robot, sense.tick)
            self.jumps = 0
            self.heard = time.monotonic()   # the watchdog counts accepted messages only
            if self.stopped and sense.tick <= self.last_tick:
                # the world went away and came back (restarted): follow its new clock
                log.info("robot %d: the world restarted at tick %d", self.brain.robot, sense.tick)
                self.last_tick = sense.tick - 1
            if sense.tick <= self.last_tick:
                self.drops.add("stale tick", key, f"tick {sense.tick} after {self.last_tick}")
                return
            if sense.leader is not None:
                self._file_leader(sense.leader, sense.tick, key)
            self._step(sense)

    def _file_leader(self, leader: Leader, tick: int, key: str) -> None:
        """Under the lock: keep the γ relayed in the sense message of `tick` if it passes the
        checks (a bad one is counted, and the last good one stays)."""
        problem = leader_problem_few(self.brain.spec.limits, leader.q, leader.p)
        if problem is None and leader.tick > tick + MAX_TICK_JUMP:
            problem = "tick jump"
        if problem:
            self.drops.add(f"leader {problem}", key)
            return
        self.leader = leader

    def _step(self, sense: Sense) -> None:
        if self.publisher is None:
            return
        if self.stopped:
            log.info("robot %d: sense messages are back at tick %d", self.brain.robot, sense.tick)
            self.stopped = False
        command = self.brain.step(sense, self.leader)
        self.publisher.put(Command(robot=self.brain.robot, tick=sense.tick, velocity=command,
                                   sense_stamp_ns=sense.stamp_ns, model=self.brain.model).pack())
        self.last_tick, self.dt = sense.tick, sense.dt

    def watchdog(self, timeout: float | None) -> float:
        """Stop the robot if no sense message came for timeout (s), default 3 ticks.
        Returns how long (s) until it needs to look again: the main loop sleeps
        that long, so a healthy robot's main thread wakes a few times a second,
        not every tick."""
        with self.lock:
            if self.lockstep and self.run is not None:   # lockstep ticks have no wall period
                timeout = timeout or SENSE_MISSING_TICKS * self.run.timeout
            timeout = timeout or (SENSE_MISSING_TICKS * self.dt if self.dt else None)
            if not timeout or self.stopped:
                return IDLE_CHECK_S
            left = self.heard + timeout - time.monotonic()
            if left > 0:
                return min(left, IDLE_CHECK_S)
            log.warning("robot %d: no sense message for %.2f s; commanding zero velocity", self.brain.robot, timeout)
            stop = self.brain.stop()
            # a robot that never sensed has nothing to stop (and no tick)
            if self.last_tick >= 0 and self.publisher is not None:
                self.publisher.put(Command(robot=self.brain.robot, tick=self.last_tick, velocity=stop,
                                           model=self.brain.model).pack())
            self.stopped = True
            return IDLE_CHECK_S


def main(args: argparse.Namespace, brain: Brain, digest: str = "") -> int:
    keys = Keys(args.prefix)
    stop = StopFlag()
    drops = Drops(f"robot {brain.robot}")
    robot = brain.robot

    def own_id(message: Sense, key: str) -> str | None:
        return None if message.robot == robot else "id mismatch"

    session = open_session(args, stop)
    token = None
    try:
        node = RobotNode(brain, None, False, drops, keys.cmd(robot))
        # The world's token comes and goes a few times a run: its changes wait in a ring that
        # take_slow (below) takes out (a callback's thread would wake every second).
        tokens = session.liveliness().declare_subscriber(keys.alive("world", "*"), RingChannel(SLOW_RING))
        present = world_present(session, keys)
        with node.lock:
            node.world = present   # a change heard meanwhile is newer than the answer: take_slow takes it after

        def on_run(run: Run, key: str) -> None:
            # an announcement heard before the token: ask the router, which knows every token, first
            if node.world is False and world_present(session, keys):
                with node.lock:
                    node.world = True
            node.on_run(run, key)

        lane = SlowLane(session, keys.run, Run, drops, on_run, RATE_FACTOR * RUN_HZ, thread=False)
        slow = threading.Lock()

        def take_slow() -> None:
            # one thread at a time, the token's changes first: a run's end is judged on them
            with slow:
                drain(tokens.handler, node.on_world_token)
                lane.poll()

        node.take_slow = take_slow
        log.info("robot %d: waiting for the world to announce a run on %s", robot, keys.run)
        take_slow()
        while node.run is None and not stop.wait(0.05):
            take_slow()
        mode, warned, ended = None, None, None
        cmd_pub: zenoh.Publisher | None = None
        greet = presence.Greeter(session.declare_publisher(keys.hello(robot)), "robot", robot, digest)
        while not stop:
            take_slow()
            run = node.run
            assert run is not None   # the wait above ends with a run, or with stop
            if run.mode != mode:   # the first run, or a later one in the other mode
                lockstep = run.mode == "lockstep"
                publisher = session.declare_publisher(keys.cmd(robot), **qos(lockstep))
                old, cmd_pub = cmd_pub, publisher
                with node.lock:
                    node.publisher = publisher
                if old is not None:
                    old.undeclare()
                if old is None:
                    session.declare_subscriber(keys.sense(robot),
                                               decoding_callback(Sense, drops, node.on_sense, own_id))
                    token = session.liveliness().declare_token(keys.alive("robot", robot))
                mode = run.mode
                log.info("robot %d up, law %s, following run %d (%s)", robot, brain.spec.law, run.run, mode)
            if digest and run.digest != digest and warned != run.run:
                warned = run.run
                log.warning("robot %d: this scenario's robot-side tables (digest %s) differ from the world's "
                            "(digest %s): the run will not be the one the world expects", robot, digest, run.digest)
            if node.finished and ended != run.run:
                ended = run.run
                if not args.persist:
                    log.info("robot %d: the world finished run %d; exiting", robot, run.run)
                    break
                log.info("robot %d: the world finished run %d; waiting for the next", robot, run.run)
            wait = node.watchdog(args.sense_timeout)
            now = time.monotonic()
            greet(node.run, now, early=wait)   # a hello due before the next look goes now
            stop.wait(min(wait, greet.due(now)))
        if token is not None:
            token.undeclare()
    finally:
        session.close()
        # The last line of the log: what this robot dropped, for operators and tests.
        print(json.dumps({"robot": robot, "drops": drops.as_dict()}), file=sys.stderr, flush=True)
    return 0
