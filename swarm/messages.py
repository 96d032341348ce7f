"""The wire messages, each declared once (swarm/wire.py derives the rest).

Each is a frozen dataclass with ``pack() -> bytes`` and ``unpack(bytes)``;
``unpack`` validates everything a receiver relies on and raises
``BadMessage`` with a short reason that receivers use as the drop counter's
name. docs/contract.md lists every field (it is checked against these
declarations by a test).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from swarm.drive import DRIVES, MODELS, Point
from swarm.wire import (
    MAX_ELEMENTS,
    Array,
    BadMessage,
    Counts,
    Int,
    Label,
    Map,
    Message,
    Nested,
    Real,
    Struct,
    Text,
    now_ns,
    wire,
)

__all__ = ["MAX_ELEMENTS", "BadMessage", "Scan", "Sense", "Command", "Leader", "WorldState", "Event", "Run",
           "Hello", "RunScenario", "EVENT_KINDS", "RUN_MODES", "RUN_PHASES", "MESSAGES", "MODELS", "now_ns"]

EVENT_KINDS = ("joined", "lost", "late", "stopped", "collision", "started", "finished", "mismatch")
RUN_MODES = ("lockstep", "realtime")
HELLO_ROLES = ("robot", "leader", "recorder")
# waiting: the world is up and waits for every robot and the leader; running:
# tick 0 has been sent; finished: the run is over (ended, or stopped early).
RUN_PHASES = ("waiting", "running", "finished")
# Bounds of an announced run's timing, s (a scenario's dt is at most 10 s).
MAX_RUN_DT = 10.0
MAX_RUN_TIMEOUT = 60.0
# The largest scenario file the world announces and a recording keeps, bytes: a
# scenario is a few KiB (the largest built-in one 1.3 KiB); this is half a chunk.
MAX_SCENARIO_BYTES = 32 * 1024


@dataclass(frozen=True, kw_only=True)
class Scan(Struct):
    """A laser scan in the robot frame: beam k points at heading + start + k * increment;
    a beam that hit nothing reads range_max."""

    start: float = wire(Real(unit="rad"), "angle of beam 0 from the heading")
    increment: float = wire(Real(unit="rad", positive=True), "angle between beams")
    range_min: float = wire(Real(unit="m"), "shortest range the scanner reports")
    range_max: float = wire(Real(unit="m", positive=True), "longest range; a miss reads this")
    ranges: np.ndarray = wire(Array("<f4", (None,), unit="m"), "range of each beam")

    @property
    def full_circle(self) -> bool:
        return abs(len(self.ranges) * self.increment - 2.0 * np.pi) < 1e-9

    def problem(self) -> str | None:
        return None if 0.0 <= self.range_min < self.range_max else "scan geometry"


@dataclass(frozen=True, kw_only=True)
class Leader(Message):
    """Leader -> all: the gamma agent at a tick, world frame."""

    TYPE: ClassVar[str] = "leader"
    TITLE: ClassVar[str] = "swarm.Leader"
    MAX_BYTES: ClassVar[int] = 512
    tick: int = wire(Int(), "the tick gamma is for")
    time: float = wire(Real(unit="s"), "tick × dt")
    q: np.ndarray = wire(Array("<f8", (2,), unit="m"), "q_gamma")
    p: np.ndarray = wire(Array("<f8", (2,), unit="m/s"), "p_gamma")
    stamp_ns: int = wire(Int(), "sender's wall clock, ns since the epoch", default_factory=now_ns)


@dataclass(frozen=True, kw_only=True)
class Sense(Message):
    """World -> robot: one tick's odometry and what the robot senses.

    points: closest points of detected objects, world frame (ideal sensing),
    in the world's detection order; empty with lidar sensing, which sends
    ``scan`` instead.
    """

    TYPE: ClassVar[str] = "sense"
    TITLE: ClassVar[str] = "swarm.Sense"
    MAX_BYTES: ClassVar[int] = 2 * 1024 * 1024   # a 100 000-beam scan, or 100 000 points
    robot: int = wire(Int(), "robot id, as in the key")
    tick: int = wire(Int(), "the world's tick")
    time: float = wire(Real(unit="s"), "tick × dt")
    dt: float = wire(Real(unit="s", positive=True), "tick period")
    pose: np.ndarray = wire(Array("<f8", (3,)), "x (m), y (m), heading (rad) of the body centre, world frame")
    velocity: np.ndarray = wire(Array("<f8", (2,), unit="m/s"), "body centre's velocity, world frame")
    points: np.ndarray = wire(Array("<f8", (None, 2), unit="m"), "closest point of each detected object, world frame")
    stamp_ns: int = wire(Int(), "sender's wall clock, ns since the epoch", default_factory=now_ns)
    scan: Scan | None = wire(Nested(Scan), "the laser scan (lidar sensing), else nil; absent in recordings "
                             "older than laser sensing", default=None, absent=None)
    leader: Leader | None = wire(Nested(Leader), "γ as the world has it from the leader, relayed (in lockstep "
                                 "γ of this tick): a robot reads no leader message; nil before the leader's "
                                 "first, and absent in recordings older than the relay", default=None, absent=None)


@dataclass(frozen=True, kw_only=True)
class Command(Message):
    """Robot -> world: the command for the tick it echoes.

    What velocity means is the drive model's (swarm/drive.py): p_i (m/s,
    world frame) for a point robot, the wheel command (v m/s, omega rad/s)
    of eq. (32) for a unicycle.
    """

    TYPE: ClassVar[str] = "cmd"
    TITLE: ClassVar[str] = "swarm.Cmd"
    MAX_BYTES: ClassVar[int] = 512
    robot: int = wire(Int(), "robot id, as in the key")
    tick: int = wire(Int(), "tick of the sense message answered")
    velocity: np.ndarray = wire(Array("<f8", (2,)),
                                ", or ".join(f"{d.carries} ({d.name})" for d in DRIVES.values()))
    stamp_ns: int = wire(Int(), "sender's wall clock, ns since the epoch", default_factory=now_ns)
    sense_stamp_ns: int = wire(Int(), "stamp_ns of the sense message answered (0: none)", default=0)
    model: str = wire(Text(MODELS), "what velocity means; absent in recordings older than the unicycle",
                      default=Point.name, absent=Point.name)


def _zeros_per_robot(dims: dict[str, int]) -> np.ndarray:
    return np.zeros(dims.get("N", 0), np.uint32)


@dataclass(frozen=True, kw_only=True)
class WorldState(Message):
    """World -> observers: the truth at a tick.

    late and losses count per robot, so that an observer cut off with the
    robots (whose events are then lost) still learns what happened;
    recordings made before they existed read as zeros.
    """

    TYPE: ClassVar[str] = "state"
    TITLE: ClassVar[str] = "swarm.State"
    MAX_BYTES: ClassVar[int] = 8 * 1024 * 1024   # 100 000 robots
    tick: int = wire(Int(), "the world's tick")
    time: float = wire(Real(unit="s"), "tick × dt")
    q: np.ndarray = wire(Array("<f8", ("N", 2), unit="m"), "body centres, world frame")
    p: np.ndarray = wire(Array("<f8", ("N", 2), unit="m/s"), "body centres' velocities, world frame")
    alive: np.ndarray = wire(Array("|u1", ("N",)), "1 where the robot's process is present")
    min_distance: float = wire(Real(unit="m"), "the run's min_distance so far, -1 before there is one", default=-1.0)
    drops: dict = wire(Counts(), "messages the world dropped so far, by reason", default_factory=dict)
    stamp_ns: int = wire(Int(), "sender's wall clock, ns since the epoch", default_factory=now_ns)
    late: np.ndarray | None = wire(Array("<u4", ("N",)), "robot-ticks so far in which the robot was alive "
                                   "and its command did not arrive in time", default=None, absent=_zeros_per_robot)
    losses: np.ndarray | None = wire(Array("<u4", ("N",)), "times the world lost the robot's liveliness token",
                                     default=None, absent=_zeros_per_robot)

    def __post_init__(self) -> None:
        for name in ("late", "losses"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.zeros(len(self.q), np.uint32))


@dataclass(frozen=True, kw_only=True)
class Event(Message):
    """World -> observers: something happened at a tick."""

    TYPE: ClassVar[str] = "event"
    TITLE: ClassVar[str] = "swarm.Event"
    kind: str = wire(Text(EVENT_KINDS), "what happened")
    tick: int = wire(Int(), "the world's tick")
    robot: int = wire(Int(minimum=-1), "the robot concerned, -1 if none", default=-1)
    detail: dict = wire(Map(), "a small map; for finished: metrics and runtime counts", default_factory=dict)
    stamp_ns: int = wire(Int(), "sender's wall clock, ns since the epoch", default_factory=now_ns)


@dataclass(frozen=True, kw_only=True)
class Run(Message):
    """World -> all: the run this world is serving, announced at each change of
    phase and every half second, so a process started at any time learns it."""

    TYPE: ClassVar[str] = "run"
    TITLE: ClassVar[str] = "swarm.Run"
    MAX_BYTES: ClassVar[int] = 1024
    run: int = wire(Int(), "the run's id, drawn by the world at its start")
    phase: str = wire(Text(RUN_PHASES), "waiting for processes, running, or finished")
    mode: str = wire(Text(RUN_MODES), "lockstep (each tick waits for its γ and every command) or realtime")
    tick: int = wire(Int(), "the world's tick at this announcement (0 before the run starts)")
    dt: float = wire(Real(unit="s", positive=True), "tick period")
    timeout: float = wire(Real(unit="s", positive=True),
                          "lockstep: how long the world waits for a tick's γ, and then for its commands")
    robots: int = wire(Int(), "robots in the run, ids 0 … robots-1")
    digest: str = wire(Label(), "digest of the scenario's robot-side tables (swarm.config.robot_digest)")
    host: str = wire(Label(), "the world's host name")
    pid: int = wire(Int(), "the world's process id")
    version: str = wire(Label(), "the world's swarm version")
    stamp_ns: int = wire(Int(), "sender's wall clock, ns since the epoch", default_factory=now_ns)

    def problem(self) -> str | None:
        # A robot waits 3 timeouts before it stops itself: an hour-long timeout would be no watchdog.
        return None if self.dt <= MAX_RUN_DT and self.timeout <= MAX_RUN_TIMEOUT else "run timing"


@dataclass(frozen=True, kw_only=True)
class Hello(Message):
    """Robot (leader, recorder) -> world, observers: who this process is and what it
    follows; sent when it joins and every second after."""

    TYPE: ClassVar[str] = "hello"
    TITLE: ClassVar[str] = "swarm.Hello"
    MAX_BYTES: ClassVar[int] = 1024
    robot: int = wire(Int(), "robot id, as in the key (0 for the leader and the recorder)")
    run: int = wire(Int(), "id of the run it follows (0: none heard yet)")
    mode: str = wire(Text(RUN_MODES), "the run mode it follows")
    digest: str = wire(Label(), "digest of its own scenario's robot-side tables")
    host: str = wire(Label(), "its host name")
    pid: int = wire(Int(), "its process id")
    version: str = wire(Label(), "its swarm version")
    stamp_ns: int = wire(Int(), "sender's wall clock, ns since the epoch", default_factory=now_ns)
    role: str = wire(Text(HELLO_ROLES), "the sender's role", default="robot", absent="robot")


# Every message type, by its TYPE. **contract**
@dataclass(frozen=True, kw_only=True)
class RunScenario(Message):
    """World -> recorder, observers: the scenario file that runs (overrides applied), so
    that any recording of the run stands alone (swarm analyze, swarm export)."""

    TYPE: ClassVar[str] = "scenario"
    TITLE: ClassVar[str] = "swarm.Scenario"
    MAX_BYTES: ClassVar[int] = MAX_SCENARIO_BYTES + 1024
    run: int = wire(Int(), "the run's id, as the world announces it")
    digest: str = wire(Label(), "digest of the scenario's robot-side tables, as the world announces it")
    toml: np.ndarray = wire(Array("|u1", (None,)), "the scenario file, UTF-8 TOML")
    stamp_ns: int = wire(Int(), "sender's wall clock, ns since the epoch", default_factory=now_ns)

    @property
    def text(self) -> str:
        return self.toml.tobytes().decode("utf-8")

    def problem(self) -> str | None:
        if len(self.toml) > MAX_SCENARIO_BYTES:
            return "scenario too large"
        try:
            self.toml.tobytes().decode("utf-8")
        except UnicodeDecodeError:
            return "scenario not UTF-8"
        return None


MESSAGES: dict[str, type[Message]] = {cls.TYPE: cls for cls in (Sense, Command, Leader, WorldState, Event, Run,
                                                                 Hello, RunScenario)}
