"""The floor of `swarm bench runtime`: the runtime's topology on bare zenoh.

One router, one "world" process that puts every robot's message each tick
and N "robot" processes that answer each with a command, over the same
keys, QoS, lease and reconnection settings, message sizes and router
configuration as a `swarm up` run, with no law, no physics, no leader and
no decoding. What it achieves is what this machine allows the runtime.

    python -m swarm.tools.studies.floor world --robots N --ticks K --dt DT --connect EP --metrics FILE
    python -m swarm.tools.studies.floor robot --id I --connect EP

Payloads are padded to the sizes given: a tick, a stamp and a robot id
(struct) and zeros. The world counts a command late exactly as the world
server does: it is not in when the tick's commands are taken.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import threading
import time
from typing import TYPE_CHECKING

import zenoh

from swarm.keys import Keys
from swarm.transport import StopFlag, client_args, open_session, qos

if TYPE_CHECKING:  # for the checker only: a robot does not import the world server (_counters)
    from swarm.world.server import Counters

HEADER = struct.Struct("<qqi")   # tick, sense stamp (ns), robot
# The world waits this long for every robot's token before it gives up.
START_TIMEOUT_S = 300.0


def payload(size: int, tick: int, stamp_ns: int, robot: int) -> bytes:
    return HEADER.pack(tick, stamp_ns, robot).ljust(size, b"\0")


def robot_main(args: argparse.Namespace) -> int:
    keys, stop = Keys(), StopFlag()
    session = open_session(client_args(args.connect), stop)
    try:
        publisher = session.declare_publisher(keys.cmd(args.id), **qos(args.lockstep))

        def answer(sample: zenoh.Sample) -> None:
            tick, stamp, _ = HEADER.unpack_from(sample.payload.to_bytes())
            publisher.put(payload(args.cmd_bytes, tick, stamp, args.id))

        session.declare_subscriber(keys.sense(args.id), answer)
        token = session.liveliness().declare_token(keys.alive("robot", args.id))
        while not stop.wait(1.0):
            pass
        token.undeclare()
    finally:
        session.close()
    return 0


def _counters() -> Counters:
    from swarm.world.server import Counters  # the world's own counting (a robot does not import it)
    return Counters()


class FloorWorld:
    """Puts the senses, files the commands of the current tick (first one wins)."""

    def __init__(self, session: zenoh.Session, args: argparse.Namespace) -> None:
        keys = Keys()
        self.n, self.args = args.robots, args
        self.lock = threading.Lock()
        self.done = threading.Event()
        self.tick = -1
        self.pending: set[int] = set()
        self.present: set[int] = set()
        self.counters = _counters()
        self.publishers = [session.declare_publisher(keys.sense(i), **qos(args.lockstep)) for i in range(self.n)]
        self.state = session.declare_publisher(keys.state)
        session.declare_subscriber(keys.cmd("*"), self.on_command)
        session.liveliness().declare_subscriber(keys.alive("robot", "*"), self.on_token, history=True)

    def on_token(self, sample: zenoh.Sample) -> None:
        robot = int(str(sample.key_expr).rsplit("/", 1)[1])
        with self.lock:
            (self.present.add if sample.kind == zenoh.SampleKind.PUT else self.present.discard)(robot)

    def on_command(self, sample: zenoh.Sample) -> None:
        tick, stamp, robot = HEADER.unpack_from(sample.payload.to_bytes())
        with self.lock:
            if tick != self.tick or robot in self.pending:
                self.counters.stale += tick != self.tick
                return
            self.pending.add(robot)
            self.counters.latency.add(time.time_ns() - stamp)
            if len(self.pending) == self.n:
                self.done.set()

    def run(self, stop: StopFlag) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while len(self.present) < self.n:
            if stop.wait(0.1) or time.monotonic() > deadline:
                raise SystemExit(f"floor world: {self.n - len(self.present)} robots did not appear")
        args, c = self.args, self.counters
        started = next_tick = time.monotonic()
        for k in range(args.ticks):
            with self.lock:
                self.tick, self.pending = k, set()
                self.done.clear()
            stamp = time.time_ns()
            self.state.put(payload(args.state_bytes, k, stamp, -1))
            for i, publisher in enumerate(self.publishers):
                publisher.put(payload(args.sense_bytes, k, stamp, i))
            if args.lockstep:
                self.done.wait(2.0)
            else:
                next_tick += args.dt
                stop.wait(max(0.0, next_tick - time.monotonic()))
                behind = time.monotonic() - next_tick
                if behind > args.dt:   # as the world server: skip missed ticks
                    c.skipped += int(behind // args.dt)
                    next_tick += int(behind // args.dt) * args.dt
            with self.lock:
                answered, self.tick = len(self.pending), -1
            c.expected += self.n
            c.late += self.n - answered
            if stop:
                break
        c.loop_s, c.ticks = time.monotonic() - started, k


def world_main(args: argparse.Namespace) -> int:
    stop = StopFlag()
    session = open_session(client_args(args.connect), stop)
    try:
        world = FloorWorld(session, args)
        world.run(stop)
        with open(args.metrics, "w") as f:
            json.dump({"runtime": world.counters.as_dict({})}, f)
    finally:
        session.close()
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m swarm.tools.studies.floor")
    sub = p.add_subparsers(dest="role", required=True)
    for name in ("world", "robot"):
        s = sub.add_parser(name)
        s.add_argument("--connect", required=True, metavar="ENDPOINT")
        s.add_argument("--lockstep", action="store_true")
        s.add_argument("--cmd-bytes", type=int, default=64)
    w = sub.choices["world"]
    w.add_argument("--robots", type=int, required=True)
    w.add_argument("--ticks", type=int, required=True)
    w.add_argument("--dt", type=float, default=0.1)
    w.add_argument("--sense-bytes", type=int, default=256)
    w.add_argument("--state-bytes", type=int, default=1024)
    w.add_argument("--metrics", required=True)
    sub.choices["robot"].add_argument("--id", type=int, required=True)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return world_main(args) if args.role == "world" else robot_main(args)


if __name__ == "__main__":
    sys.exit(main())
