"""The swarm's key space, written once: every channel, who writes it, who reads it.

The runtime builds its keys here (``Keys``), the recorder finds a key's
message type here (``message_type``), and `swarm deploy keys` derives every
role's access rules from the same table. Keys are below a prefix (default
``swarm``); robot ids are 0 … N-1 in scenario order. **contract**
"""

from __future__ import annotations

from dataclasses import dataclass

ROBOT = "{robot}"
# The fixed rates (messages per second on one key) of the keys that are not
# once per tick: a process says hello every presence.HELLO_S = 1 s, the world
# announces the run every 0.5 s (world/server.py ANNOUNCE_S) and spaces a
# change of phase from the announcement before by at least 1 / RUN_HZ.
HELLO_HZ = 1.0
RUN_HZ = 20.0
# The world announces its scenario file every world/server.py SCENARIO_S = 5 s and
# when a recorder joins, never twice within 1 / SCENARIO_HZ.
SCENARIO_HZ = 1.0
# How often a key carries messages, declared with every channel (no default, so a
# key added to the table says it): once per tick, a fixed rate in Hz, or in
# bursts. A router's limit is a minimum interval between two messages on a key,
# and messages put back to back reach it in one batch, so a burst key (the
# world's events: every robot late in the same tick) cannot be limited there
# without losing part of each burst; only the world may write it (the ACL), and
# its readers (recorder, view) budget what they take.
TICK = "tick"
BURST = "burst"
# A tick or burst key's messages a second that a reader budgets for (times RATE_FACTOR,
# swarm/transport.py): lockstep runs on loopback reach a few hundred ticks a second
# (docs/benchmarks.md) and a tick's events are a few per robot, so no run reaches it.
MAX_TICK_HZ = 2500.0


@dataclass(frozen=True)
class Channel:
    """One key (below the prefix) and its message type; ``{robot}`` stands for a robot id.
    A robot reads and writes only the keys of its own id."""

    name: str
    key: str
    message: str          # swarm.messages.MESSAGES key
    writer: str           # the role that publishes it
    readers: tuple[str, ...]
    what: str
    pace: str | float     # TICK, BURST or a fixed rate in Hz (both modes)

    @property
    def hz(self) -> float | None:
        """The fixed rate, or None for a tick or burst key."""
        return self.pace if isinstance(self.pace, float) else None


CHANNELS = (
    Channel("sense", f"robot/{ROBOT}/sense", "sense", "world", ("robot", "viewer", "bridge"),
            "tick, time, own odometry pose and velocity, laser scan or ideal closest points", TICK),
    Channel("cmd", f"robot/{ROBOT}/cmd", "cmd", "robot", ("world",), "tick echoed, velocity command", TICK),
    Channel("leader", "leader", "leader", "leader", ("robot", "world", "viewer", "bridge"), "time, q_gamma, p_gamma",
            TICK),
    Channel("state", "world/state", "state", "world", ("leader", "observer", "viewer", "bridge"),
            "tick, time, every robot's pose and velocity, run counters", TICK),
    Channel("events", "world/events", "event", "world", ("observer", "viewer"),
            "collisions, robots joined / lost / late / stopped, start and finish", BURST),
    Channel("run", "world/run", "run", "world", ("robot", "leader", "observer", "viewer"),
            "the run: id, phase, mode, tick, dt, robot-side scenario digest, the world's host", RUN_HZ),
    Channel("scenario", "world/scenario", "scenario", "world", ("observer", "viewer"),
            "the scenario file that runs (overrides applied), so a recording stands alone", SCENARIO_HZ),
    Channel("hello", f"robot/{ROBOT}/hello", "hello", "robot", ("world", "observer", "viewer"),
            "a robot's host, pid, version, scenario digest and the run it follows", HELLO_HZ),
    Channel("leader_hello", "leader/hello", "hello", "leader", ("observer", "viewer"),
            "the leader's host, pid, version and the run it follows", HELLO_HZ),
    Channel("recorder_hello", "recorder/hello", "hello", "recorder", ("observer", "viewer"),
            "the recorder's host, pid, version", HELLO_HZ),
)


@dataclass(frozen=True)
class Role:
    """A kind of process: whether it holds a liveliness token and whether it
    watches everyone's (``alive/{role}/{id}``), and whether it reads every key.
    A ros2 role exists only in a deployment with a ROS 2 side (a ROS domain):
    its rights there are tools/ros2/acl.py's, from the ROS 2 topic table."""

    name: str
    token: bool
    watches: bool = False
    reads_all: bool = False
    ros2: bool = False


ROLES = {r.name: r for r in (
    Role("world", token=True, watches=True),
    Role("leader", token=True, watches=True),   # believes a run's end only once the world's token is gone
    Role("recorder", token=True, reads_all=True),
    Role("observer", token=False, watches=True),
    Role("robot", token=True, watches=True),    # the same, and follows a run only while a world is there
    Role("viewer", token=False, watches=True),  # a live view: subscribes only, holds no token
    # `swarm ros2`: reads as a view does, holds no token of its own (a driven robot's, granted per run)
    Role("bridge", token=False, ros2=True),
    # the ROS 2 nodes of a ROS 2 machine (rmw_zenoh): no swarm key, only the ROS 2 side's topics
    Role("ros2-peer", token=False, ros2=True),
)}


class Keys:
    """Key expressions under one prefix."""

    def __init__(self, prefix: str = "swarm") -> None:
        self.prefix = prefix.rstrip("/")
        self.channels = {c.name: c for c in CHANNELS}

    def of(self, channel: str, robot: int | str = "*") -> str:
        """The key of a channel; for per-robot channels, of one robot or "*" (all)."""
        return f"{self.prefix}/{self.channels[channel].key.replace(ROBOT, str(robot))}"

    def sense(self, robot: int | str) -> str:
        return self.of("sense", robot)

    def cmd(self, robot: int | str) -> str:
        return self.of("cmd", robot)

    @property
    def leader(self) -> str:
        return self.of("leader")

    @property
    def state(self) -> str:
        return self.of("state")

    @property
    def events(self) -> str:
        return self.of("events")

    @property
    def run(self) -> str:
        return self.of("run")

    @property
    def scenario(self) -> str:
        return self.of("scenario")

    def hello(self, robot: int | str) -> str:
        return self.of("hello", robot)

    def hello_of(self, role: str) -> str:
        """The hello key of the leader or the recorder."""
        return self.of(f"{role}_hello")

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"

    def alive(self, role: str, ident: int | str = 0) -> str:
        """A process's liveliness token; ident "*" matches every process of the role."""
        return f"{self.prefix}/alive/{role}/{ident}"

    @property
    def all_alive(self) -> str:
        return f"{self.prefix}/alive/**"

    def robot_of(self, key: str) -> int | None:
        """The id in .../robot/{id}/..., or None if the key has none."""
        parts = key[len(self.prefix) + 1:].split("/")
        return robot_id(parts[1]) if len(parts) >= 2 and parts[0] == "robot" else None

    def alive_robot(self, key: str) -> int | None:
        """The id of a robot's liveliness token key, or None."""
        parts = key[len(self.prefix) + 1:].split("/")
        return robot_id(parts[2]) if len(parts) == 3 and parts[:2] == ["alive", "robot"] else None

    def channel_of(self, key: str) -> Channel | None:
        """The channel a key belongs to (any prefix), or None."""
        parts = key.split("/")
        for channel in CHANNELS:
            pattern = channel.key.split("/")
            tail = parts[len(parts) - len(pattern):] if len(parts) >= len(pattern) else None
            if tail is not None and all(p == t or (p == ROBOT and robot_id(t) is not None)
                                        for p, t in zip(pattern, tail, strict=True)):
                return channel
        return None

    def concrete(self, channel: Channel, robots: int) -> list[str]:
        """Every key of a channel in a run of robots 0 … robots-1 (one, if it is not per robot)."""
        if ROBOT not in channel.key:
            return [self.of(channel.name)]
        return [self.of(channel.name, i) for i in range(robots)]

    def writes(self, role: str, ident: int | str) -> list[str]:
        """The keys a process of this role publishes (a robot: its own)."""
        robot = ident if role == "robot" else "*"
        return [self.of(c.name, robot) for c in CHANNELS if c.writer == role]

    def reads(self, role: str, ident: int | str) -> list[str]:
        """The keys a process of this role subscribes to (a robot: its own, and the leader)."""
        if ROLES[role].reads_all:
            return [self.everything]
        robot = ident if role == "robot" else "*"
        return [self.of(c.name, robot) for c in CHANNELS if role in c.readers]


_ANY_PREFIX = Keys("")


def message_type(key: str) -> str | None:
    """The message type carried on a key of the swarm's key space, whatever its prefix."""
    channel = _ANY_PREFIX.channel_of(key)
    return channel.message if channel else None


# Digits of a robot id in a key: ids are below robots.count's bound (swarm/scenario_keys.py,
# 100 000), so more is no robot, and int() is never handed thousands of digits.
MAX_ID_DIGITS = 9


def robot_id(text: str) -> int | None:
    """A robot id as the runtime writes it into a key (ASCII digits, no leading zero), or None.
    str.isdigit() is not enough: "³" passes it and int() refuses it, "٣" passes both and
    would alias robot 3, as would "03"."""
    if not (0 < len(text) <= MAX_ID_DIGITS and text.isascii() and text.isdigit()):
        return None
    return int(text) if text == "0" or text[0] != "0" else None


def run_key_count(robots: int) -> int:
    """How many keys of the table a run of `robots` robots publishes on: one per channel,
    one per robot on a robot's channels. The caps of the tools that keep something per
    key (recorder, replay) are derived from it, so a channel added to the table moves them."""
    return sum(robots if ROBOT in c.key else 1 for c in CHANNELS)
