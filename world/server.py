"""`swarm world SCENARIO`: the world server, owner of the truth.

Each tick it senses every robot from one snapshot, publishes the world
state and each robot's sense message (with γ, relayed from the leader),
collects the robots' commands and moves every robot with q <- q + p dt
(docs/contract.md, "Time").

* lockstep: waits for the leader's γ of tick k (up to ``--timeout``, not
  while no leader is present), sends the senses with it, then waits for
  tick k's command of every live robot, up to ``--timeout``; deterministic,
  so it reproduces `swarm sim` to the last bit.
* realtime: ticks every dt on the wall clock and uses whatever arrived,
  including a delayed command for one of the last HOLD_TICKS ticks (a slow
  link then moves the robot with a lag instead of stopping it).

A robot whose command does not come is held at its last velocity until that
is more than HOLD_TICKS ticks old, and then stopped. A robot whose process disappears
(its liveliness token goes) stays as a motionless body that the others
sense like any obstacle.
"""

from __future__ import annotations

import argparse
import bisect
import json
import logging
import secrets
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from swarm import presence
from swarm.config import ConfigError, parse_toml, robot_digest
from swarm.keys import HELLO_HZ, RUN_HZ, SCENARIO_HZ, Keys
from swarm.limits import MAX_TICK_JUMP, leader_problem
from swarm.messages import (
    MAX_RUN_TIMEOUT,
    MAX_SCENARIO_BYTES,
    BadMessage,
    Command,
    Event,
    Hello,
    Leader,
    Run,
    RunScenario,
)
from swarm.transport import (
    RATE_FACTOR,
    Drops,
    SlowLane,
    StopFlag,
    add_zenoh_arguments,
    decoding_callback,
    open_session,
    qos,
    setup_logging,
)
from swarm.world.engine import RunResult
from swarm.world.model import Snapshot, WorldModel
from swarm.world.outbound import sense_messages, state_message
from swarm.world.scenario import Scenario, add_scenario_overrides, check_history, load_with_overrides

log = logging.getLogger("swarm")

HOLD_TICKS = 3
# Before closing its session the world gives its last announcement this long
# (s) to leave: zenoh's close does not wait for queued messages.
FLUSH_S = 0.2
# Messages a robot (or the leader) may send per tick before the rest are
# dropped undecoded: one is due, a link that comes back may deliver a few
# late; a flood of thousands per tick costs the world 32 decodings at most.
BUDGET_PER_TICK = 32
# The run is announced at every change of phase and this often (s) in between,
# so a robot or leader started at any time learns the mode within this long.
ANNOUNCE_S = 0.5
# The scenario file is announced this often (s), and when a recorder joins, so
# that a recording started at any time keeps it (swarm/keys.py SCENARIO_HZ).
SCENARIO_S = 5.0
# A robot's hellos beyond this many per second are dropped undecoded and counted:
# it says hello once a second (swarm/keys.py HELLO_HZ), twice when it restarts; a
# router lets through RATE_FACTOR times that, so what a flood gets past it is counted here.
HELLOS_PER_S = 2 * HELLO_HZ


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file or built-in name (`swarm scenarios`)")
    parser.add_argument("--mode", dest="run_mode", choices=("lockstep", "realtime"),
                        default="lockstep", help="lockstep (default: every tick waits for every command; "
                                                 "deterministic) or realtime (ticks on the wall clock)")
    parser.add_argument("--timeout", type=float, default=2.0, metavar="S",
                        help="lockstep: how long to wait for a tick's γ, and then for its commands before "
                             "marking robots late")
    parser.add_argument("--start-timeout", type=float, default=120.0, metavar="S",
                        help="how long to wait for every robot and the leader to appear")
    parser.add_argument("--wait-for-recorder", action="store_true",
                        help="do not start before a recorder's liveliness token is present")
    parser.add_argument("--out", metavar="FILE.npz", help="write t, q, p, q_gamma, p_gamma")
    parser.add_argument("--metrics", metavar="FILE.json", help="write the metrics object and runtime counts")
    add_scenario_overrides(parser)
    add_zenoh_arguments(parser, mode_flag="--zenoh-mode")


def run(args: argparse.Namespace) -> int:
    setup_logging("world")
    scenario = load_with_overrides(args)
    if args.out:   # before waiting for anyone, not when the run begins
        check_history(scenario.world, scenario.robots.count, scenario.path)
    check_announcement(scenario, args.run_mode, args.timeout)
    return main(args, scenario)


def check_announcement(scenario: Scenario, mode: str, timeout: float) -> None:
    """Every number the run will announce, decoded as a robot decodes it: a value the
    robots would drop (`--timeout 0`) would leave them waiting for a run that never
    reaches them, so it is one line (ConfigError) before anything starts."""
    sample = Run(run=0, phase="waiting", mode=mode, tick=0, dt=scenario.world.dt, timeout=timeout,
                 robots=scenario.robots.count, digest="0" * 16, host=presence.host(), pid=presence.pid(),
                 version=presence.version())
    try:
        Run.unpack(sample.pack())
    except BadMessage as e:
        raise ConfigError(f"--timeout {timeout:g} (world.dt {scenario.world.dt:g}): robots would refuse the run's "
                          f"announcement ({e}); the timeout must be > 0 and at most {MAX_RUN_TIMEOUT:g} s") from None


class LatencyHistogram:
    """Sense-to-command latencies in log-spaced bins (0.7% wide, 1 us to 100 s):
    constant memory however long the run, percentiles to within a bin."""

    EDGES_MS = np.geomspace(1e-3, 1e5, 2801)
    _EDGES = EDGES_MS.tolist()   # bisect on a list: a scalar search without numpy's call overhead

    def __init__(self) -> None:
        self.counts = np.zeros(len(self.EDGES_MS) + 1, dtype=np.int64)

    def add(self, latency_ns: int) -> None:
        self.counts[bisect.bisect_left(self._EDGES, latency_ns / 1e6)] += 1

    def percentiles(self) -> dict[str, float]:
        total = int(self.counts.sum())
        if not total:
            return {}
        cumulative = np.cumsum(self.counts)
        centres = np.concatenate([[self.EDGES_MS[0]], np.sqrt(self.EDGES_MS[1:] * self.EDGES_MS[:-1]),
                                  [self.EDGES_MS[-1]]])
        return {f"p{q}_ms": float(centres[np.searchsorted(cumulative, q / 100 * total)]) for q in (50, 99)}


@dataclass
class Counters:
    """What the run cost: commands that were late or never came, by robot-tick."""

    loop_s: float = 0.0
    ticks: int = 0
    expected: int = 0
    late: int = 0
    delayed: int = 0
    stale: int = 0
    skipped: int = 0
    late_gamma: int = 0   # lockstep ticks whose senses went out without γ of their tick (the leader late or gone)
    interrupted: bool = False   # a finite run the operator ended before its last tick
    latency: LatencyHistogram = field(default_factory=lambda: LatencyHistogram())

    def as_dict(self, drops: dict) -> dict:
        percentiles = self.latency.percentiles()
        return {"loop_s": self.loop_s, "ticks_per_s": self.ticks / self.loop_s if self.loop_s else 0.0,
                "expected_commands": self.expected, "late_commands": self.late,
                "delayed_commands": self.delayed, "stale_commands": self.stale, "skipped_ticks": self.skipped,
                "late_gamma_ticks": self.late_gamma, "interrupted": self.interrupted, "drops": drops,
                "sense_to_command": percentiles}


class WorldServer:
    """The world's loop. zenoh callbacks file commands, the leader and
    liveliness changes under a lock and signal when a lockstep tick is
    complete; the main thread wakes once per tick (wake-ups are expensive
    here, see swarm/robot.py)."""

    def __init__(self, scenario: Scenario, session: zenoh.Session, keys: Keys, mode: str,
                 timeout: float) -> None:
        self.scenario = scenario
        self.session = session
        self.keys = keys
        self.mode = mode
        self.timeout = timeout
        self.model = WorldModel(scenario)
        self.n = len(self.model.q)
        self.drops = Drops("world")
        self.counters = Counters()
        self.lock = threading.Lock()
        self.tick_done = threading.Event()
        self.gamma_in = threading.Event()   # lockstep: γ of the current tick is in (the senses wait for it)
        self.sensed = False   # the current tick's senses are out: it waits for commands only
        self.current_tick = -1
        self.pending: dict[int, Command] = {}   # this tick's commands, in time
        self.delayed: dict[int, Command] = {}   # realtime: the newest of an earlier tick's, late
        self.alive = np.zeros(self.n, dtype=bool)
        self.leader_alive = False
        self.recorder_alive = False  # before the subscribers: their history callbacks set these
        self.phase = "waiting"       # read by those callbacks
        self.leader: Leader | None = None
        self.last_velocity = np.zeros((self.n, 2))
        self.applied_tick = np.full(self.n, -1, dtype=np.int64)  # tick of the command each robot moves with
        self.age = np.zeros(self.n, dtype=np.int64)  # ticks since then
        self.late = np.zeros(self.n, dtype=np.uint32)  # robot-ticks without a command, by robot
        self.losses = np.zeros(self.n, dtype=np.uint32)  # times each robot's token went
        # this tick's messages by robot, and the leader's: Python ints (a numpy element costs more per command)
        self.received = [0] * (self.n + 1)
        self.live: list[int] = []   # the robots whose token is present, in id order (lockstep's completeness test)
        self.cmd_ids = {keys.cmd(i): i for i in range(self.n)}
        self.publishers = [session.declare_publisher(keys.sense(i), **qos(mode == "lockstep"))
                           for i in range(self.n)]
        self.state_pub = session.declare_publisher(keys.state)
        self.event_pub = session.declare_publisher(keys.events)
        self._subscribers = [
            session.declare_subscriber(keys.cmd("*"), decoding_callback(
                Command, self.drops, self._on_command, self._check_command, self._admit_command)),
            session.declare_subscriber(keys.leader, decoding_callback(Leader, self.drops, self._on_leader,
                                                                      admit=self._admit_leader)),
            session.liveliness().declare_subscriber(keys.alive("robot", "*"), self._on_robot_token,
                                                    history=True),
            session.liveliness().declare_subscriber(keys.alive("leader", "*"), self._on_leader_token,
                                                    history=True),
            session.liveliness().declare_subscriber(keys.alive("recorder", "*"), self._on_recorder_token,
                                                    history=True),
        ]
        self.run_id = secrets.randbelow(2**31)
        self.digest = robot_digest(parse_toml(scenario.text, scenario.path))
        self.announced_at = -1.0
        self.mismatched: set[int] = set()
        self.hellos = np.zeros(self.n, dtype=np.int64)   # this second's, by robot
        self.hello_second = 0
        # Lockstep must not lose the finish (robots and the leader exit on it).
        self.run_pub = session.declare_publisher(keys.run, **qos(True))
        self.scenario_pub = session.declare_publisher(keys.scenario, **qos(True))
        self.scenario_payload = self._scenario_payload()
        self.scenario_at = -SCENARIO_S
        self.recorder_joined = True   # one at the start, whether or not a recorder is there yet
        # Hellos are slow traffic: their own ring and thread, never the commands' callback thread.
        self.hello_lane = SlowLane(session, keys.hello("*"), Hello, self.drops, self._on_hello,
                                   RATE_FACTOR * HELLO_HZ * max(self.n, 1), self._check_hello, self._admit_hello)
        self.token = session.liveliness().declare_token(keys.alive("world", 0))

    # -- callbacks: file the message, signal a complete tick --

    def _robot_of(self, key: str) -> int | None:
        """keys.robot_of(key), looked up for the keys our robots use (the world asks it
        twice of every command it takes)."""
        robot = self.cmd_ids.get(key)
        return robot if robot is not None else self.keys.robot_of(key)

    def _admit_command(self, key: str) -> str | None:
        """Before decoding: a command on a key of no robot of ours, or beyond its
        sender's budget for this tick, costs no more than this."""
        robot = self._robot_of(key)
        if robot is None or robot >= self.n:
            return "unknown robot"
        self.received[robot] += 1
        return "over budget" if self.received[robot] > BUDGET_PER_TICK else None

    def _admit_leader(self, _key: str) -> str | None:
        self.received[self.n] += 1
        return "over budget" if self.received[self.n] > BUDGET_PER_TICK else None

    def _check_command(self, command: Command, key: str) -> str | None:
        robot = self._robot_of(key)
        if robot is None or robot != command.robot:
            return "id mismatch"
        if robot >= self.n:
            return "unknown robot"
        if command.model != self.scenario.robots.model:
            return "wrong model"
        return None

    def _on_command(self, command: Command, _key: str) -> None:
        with self.lock:
            k = self.current_tick
            if command.tick == k:
                if command.robot in self.pending:  # the first command of a tick wins
                    return
                self.pending[command.robot] = command
            elif self.mode == "realtime" and k - HOLD_TICKS <= command.tick < k:
                older = self.delayed.get(command.robot)
                if older is None or command.tick > older.tick:
                    self.delayed[command.robot] = command
            else:
                self.counters.stale += 1
                return
            if command.sense_stamp_ns:
                self.counters.latency.add(time.time_ns() - command.sense_stamp_ns)
            self._signal_if_complete()

    def _admit_hello(self, key: str) -> str | None:
        robot = self.keys.robot_of(key)
        if robot is None or robot >= self.n:
            return "unknown robot"
        second = int(time.monotonic())
        if second != self.hello_second:
            self.hello_second, self.hellos[:] = second, 0
        self.hellos[robot] += 1
        return "over budget" if self.hellos[robot] > HELLOS_PER_S else None

    def _check_hello(self, hello: Hello, key: str) -> str | None:
        return None if self.keys.robot_of(key) == hello.robot else "id mismatch"

    def _on_hello(self, hello: Hello, _key: str) -> None:
        """A robot whose scenario's robot-side tables differ from ours: one event and one line per run."""
        if hello.digest == self.digest or hello.robot in self.mismatched:
            return
        self.mismatched.add(hello.robot)
        self.event("mismatch", hello.robot, digest=hello.digest, expected=self.digest, host=hello.host)
        log.warning("robot %d (host %s) runs a scenario whose robot-side tables differ from this one "
                    "(digest %s, here %s)", hello.robot, hello.host, hello.digest, self.digest)

    def _on_leader(self, leader: Leader, key: str) -> None:
        problem = leader_problem(self.model.limits, leader.q, leader.p)
        if problem:
            self.drops.add(problem, key)
            return
        with self.lock:
            now = max(self.current_tick, self.model.tick)
            if leader.tick > now + MAX_TICK_JUMP:
                problem = "tick jump"   # a forged tick must not stand for every tick to come
            elif self.mode == "lockstep" and self.leader is not None and leader.tick < self.leader.tick:
                problem = "older tick"  # γ relayed for a tick is never replaced by an earlier one
            else:
                self.leader = leader
                if leader.tick >= self.current_tick >= 0:
                    self.gamma_in.set()
                return
        self.drops.add(problem, key)

    def _on_robot_token(self, sample: zenoh.Sample) -> None:
        robot = self.keys.alive_robot(str(sample.key_expr))
        present = sample.kind == zenoh.SampleKind.PUT
        if robot is None or robot >= self.n or self.phase == "finished":   # after the end robots leave
            return
        with self.lock:
            if present == self.alive[robot]:
                return
            self.alive[robot] = present
            self.live = np.nonzero(self.alive)[0].tolist()
            if not present:  # a lost robot is stopped; on its return it moves with its first command
                self.last_velocity[robot] = 0.0
                self.age[robot] = max(self.age[robot], HOLD_TICKS + 1)
                self.losses[robot] += 1
            self._signal_if_complete()
        self.event("joined" if present else "lost", robot)
        log.info("robot %d %s", robot, "joined" if present else "lost: it stays as a motionless body")

    def _on_leader_token(self, sample: zenoh.Sample) -> None:
        if self.phase == "finished":
            return
        self.leader_alive = sample.kind == zenoh.SampleKind.PUT
        log.info("leader %s", "present" if self.leader_alive else "lost")

    def _on_recorder_token(self, sample: zenoh.Sample) -> None:
        self.recorder_alive = sample.kind == zenoh.SampleKind.PUT
        self.recorder_joined = self.recorder_joined or self.recorder_alive

    def _signal_if_complete(self) -> None:
        """Under the lock: lockstep tick complete = its senses are out (with γ of the tick, or
        after waiting for it) and every live robot's command is in. (A realtime tick ends on
        the clock; the test over every robot runs only once enough are in.)"""
        if (self.mode == "lockstep" and self.sensed
                and len(self.pending) >= len(self.live) and all(i in self.pending for i in self.live)):
            self.tick_done.set()

    # -- main loop --

    def event(self, kind: str, robot: int = -1, **detail: Any) -> None:
        self.event_pub.put(Event(kind=kind, tick=self.model.tick, robot=robot, detail=detail).pack())

    def announce(self, phase: str | None = None, every: float = 0.0) -> None:
        """Publish the run (at a change of phase, or when `every` seconds have passed since the last)."""
        now = time.monotonic()
        self._announce_scenario(now)
        if phase is None and now - self.announced_at < every:
            return
        if phase is not None and now - self.announced_at < 1.0 / RUN_HZ:
            # a router lets through a few announcements per 1 / RUN_HZ (swarm/keys.py):
            # a change of phase right after the last must not be the one it drops
            time.sleep(1.0 / RUN_HZ - (now - self.announced_at))
            now = time.monotonic()
        self.phase = phase or self.phase
        self.announced_at = now
        self.run_pub.put(Run(run=self.run_id, phase=self.phase, mode=self.mode, tick=self.model.tick,
                             dt=self.model.dt, timeout=self.timeout, robots=self.n, digest=self.digest,
                             host=presence.host(), pid=presence.pid(), version=presence.version()).pack())

    def _scenario_payload(self) -> bytes | None:
        text = self.scenario.text.encode("utf-8")
        if len(text) > MAX_SCENARIO_BYTES:
            log.warning("the scenario file is %d bytes, more than the %d announced: recordings of this run need "
                        "`swarm record --scenario`", len(text), MAX_SCENARIO_BYTES)
            return None
        return RunScenario(run=self.run_id, digest=self.digest, toml=np.frombuffer(text, np.uint8)).pack()

    def _announce_scenario(self, now: float, flush: bool = False) -> None:
        """The scenario file, every SCENARIO_S and soon after a recorder joins (at most SCENARIO_HZ).
        flush: one that is due but held by the rate goes out now, after the wait the rate asks
        (a recorder that joined within a second of the last announcement, and a run shorter than
        that second, would otherwise never hear it)."""
        since = now - self.scenario_at
        if self.scenario_payload is None or (since < SCENARIO_S and not self.recorder_joined):
            return
        if since < 1.0 / SCENARIO_HZ:
            if not flush:
                return
            time.sleep(1.0 / SCENARIO_HZ - since)
            now = time.monotonic()
        self.recorder_joined = False
        self.scenario_at = now
        self.scenario_pub.put(self.scenario_payload)

    def wait_for_everyone(self, start_timeout: float, stop: StopFlag, recorder: bool = False) -> bool:
        deadline = time.monotonic() + start_timeout
        while time.monotonic() < deadline:
            self.announce(every=ANNOUNCE_S)
            if self.alive.all() and self.leader_alive and (self.recorder_alive or not recorder):
                return True
            if stop.wait(0.1):
                return False
        missing = [f"{self.n - int(self.alive.sum())} of {self.n} robots"] if not self.alive.all() else []
        missing += [] if self.leader_alive else ["the leader"]
        missing += ["the recorder"] if recorder and not self.recorder_alive else []
        log.error("%s did not appear within %.0f s", " and ".join(missing), start_timeout)
        return False

    def publish_state(self) -> None:
        self.state_pub.put(state_message(self.model, self.alive, self.drops.as_dict(), late=self.late,
                                         losses=self.losses).pack())

    def publish_senses(self, snapshot: Snapshot, leader: Leader | None) -> None:
        """Every robot's sense message, with γ relayed: a robot hears one message a tick."""
        senses = sense_messages(self.model, snapshot.detections, snapshot.ranges, leader=leader)
        for publisher, sense in zip(self.publishers, senses, strict=False):
            publisher.put(sense.pack())

    def velocities(self, tick: int, pending: dict[int, Command], delayed: dict[int, Command],
                   alive: np.ndarray) -> np.ndarray:
        """The command each robot moves with this tick (N, 2): p, or (v, omega) for unicycles."""
        # Python ints and lists in the loop, the arrays written back once: per robot, numpy's
        # element access would cost more than the loop's own work (docs/benchmarks.md).
        applied, ages = self.applied_tick.tolist(), self.age.tolist()
        moved: list[int] = []
        moved_with: list[np.ndarray] = []
        late: list[int] = []
        for i in np.nonzero(alive)[0].tolist():
            self.counters.expected += 1
            newest = pending.get(i) or delayed.get(i)
            if newest is not None and newest.tick > applied[i]:
                applied[i] = newest.tick
                moved.append(i)
                moved_with.append(newest.velocity)
            if i not in pending:
                self.counters.late += 1
                late.append(i)
                self.counters.delayed += i in delayed
            age = ages[i]
            ages[i] = tick - applied[i]
            if ages[i] and not age:
                self.event("late", i)
            if ages[i] > HOLD_TICKS >= age:
                self.event("stopped", i)
                log.warning("robot %d: no command for %d ticks; stopped", i, ages[i])
        if moved:
            self.last_velocity[moved] = moved_with
        self.late[late] += 1
        self.applied_tick[:], self.age[:] = applied, ages
        return np.where((alive & (self.age <= HOLD_TICKS))[:, None], self.last_velocity, 0.0)

    def run(self, stop: StopFlag, history: bool = True) -> RunResult | None:
        """The run to its end. history: keep every tick's state for `--out`;
        without it the arrays hold the last tick only, so memory does not grow
        with the run (trajectories belong in a recording)."""
        m, ticks, open_ended = self.model, self.scenario.world.ticks, self.scenario.world.open_ended
        if history:
            check_history(self.scenario.world, self.n, self.scenario.path)
        rows = ticks + 1 if history else 1
        q_out = np.empty((rows, self.n, 2))
        p_out = np.empty((rows, self.n, 2))
        g_out = np.full((rows, 2, 2), np.nan)
        self._announce_scenario(time.monotonic(), flush=True)   # to a recorder that has just joined
        self.event("started", mode=self.mode)
        self.announce("running")
        started = next_tick = time.monotonic()
        last = -1
        for k in range(ticks + 1):
            if stop and last < 0:
                log.warning("stopped before the first tick")
                return None
            last = k
            snapshot = m.snapshot()
            for robot, obj in m.metrics.new_contacts if k > 0 else ():
                self.event("collision", robot, object=obj)
                log.warning("collision at tick %d: robot %d and object %d", k, robot, obj)
            row = k if history else 0
            q_out[row], p_out[row], g_out[row] = m.q, m.p, np.nan
            with self.lock:
                self.current_tick, self.pending, self.delayed = k, {}, {}
                self.received = [0] * (self.n + 1)
                self.tick_done.clear()
                self.gamma_in.clear()
                self.sensed = False
                if self.leader is not None and self.leader.tick >= k:   # a wall-clock leader ahead of us
                    self.gamma_in.set()
            # The leader answers the state with γ of its tick, which the senses carry: in lockstep
            # they wait for it (the robots step on it, as `swarm sim` does; not while no leader is
            # present), in realtime they take the newest the world has.
            self.publish_state()
            if self.mode == "lockstep" and self.leader_alive:
                self.gamma_in.wait(self.timeout)
            with self.lock:
                relayed, self.sensed = self.leader, True
            if self.mode == "lockstep" and (relayed is None or relayed.tick < k):
                self.counters.late_gamma += 1
                if self.counters.late_gamma == 1:
                    log.warning("tick %d: no γ of it from the leader within --timeout (%.1f s); the senses carry "
                                "%s (counted as late_gamma_ticks)", k, self.timeout,
                                "none" if relayed is None else f"γ of tick {relayed.tick}")
            self.publish_senses(snapshot, relayed)
            self.announce(every=ANNOUNCE_S)
            if self.mode == "lockstep":
                self.tick_done.wait(self.timeout)
            else:
                next_tick += m.dt
                stop.wait(max(0.0, next_tick - time.monotonic()))
                behind = time.monotonic() - next_tick
                if behind > m.dt:  # a stall (SIGSTOP, swap): skip the missed ticks, do not run them back to back
                    missed = int(behind // m.dt)
                    self.counters.skipped += missed
                    next_tick += missed * m.dt
                    log.warning("the world fell %.2f s behind the wall clock; skipped %d ticks", behind, missed)
            with self.lock:
                pending, delayed, alive, leader = self.pending, self.delayed, self.alive.copy(), self.leader
                self.current_tick = -1  # later commands for tick k are stale
            if leader is not None:   # γ at the tick's end: the tick's own when the leader was late (late_gamma_ticks)
                g_out[row] = leader.q, leader.p
            if stop:   # the operator ends the run: it finishes at this tick, as any run does at its last
                self.counters.interrupted = not open_ended
                log.info("stopped at tick %d%s: finishing", k, "" if open_ended else f" of {ticks}")
                break
            if k == ticks:
                break
            m.step(self.velocities(k, pending, delayed, alive))
        self.counters.loop_s, self.counters.ticks = time.monotonic() - started, last
        self._announce_scenario(time.monotonic(), flush=True)   # to one that joined in the run's last second
        if history and last < ticks:   # interrupted: the ticks it ran
            rows, q_out, p_out, g_out = last + 1, q_out[:last + 1], p_out[:last + 1], g_out[:last + 1]
        metrics = m.summary(g_out[-1, 0], g_out[-1, 1])
        return RunResult(t=np.arange(last + 1 - rows, last + 1) * m.dt, q=q_out, p=p_out, q_gamma=g_out[:, 0],
                         p_gamma=g_out[:, 1], metrics=metrics)


def main(args: argparse.Namespace, scenario: Scenario) -> int:
    stop = StopFlag()
    session = open_session(args, stop)
    server = None
    try:
        server = WorldServer(scenario, session, Keys(args.prefix), args.run_mode, args.timeout)
        log.info("world up: %d robots, %s, %s", server.n, "open-ended" if scenario.world.open_ended
                 else f"{scenario.world.ticks} ticks", args.run_mode)
        if not server.wait_for_everyone(args.start_timeout, stop, args.wait_for_recorder):
            return 1
        result = server.run(stop, history=bool(args.out))
        if result is None:
            return 1
        runtime = {**server.counters.as_dict(server.drops.as_dict()), "clamped": dict(server.model.clamped)}
        if args.out:
            result.save(args.out)
        if args.metrics:
            with open(args.metrics, "w") as f:
                json.dump({"metrics": result.metrics, "runtime": runtime}, f)
        server.event("finished", metrics=result.metrics, runtime=runtime)
        log.info("finished: %s", json.dumps(result.metrics))
        server.token.undeclare()
    finally:
        if server is not None and server.phase == "running":
            server.announce("finished")   # robots and the leader leave on it, even after a failure
            time.sleep(FLUSH_S)
        session.close()
    return 0
