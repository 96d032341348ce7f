"""`swarm status`: who is present, from liveliness tokens and what the world and robots announce.

Light on purpose (zenoh, numpy, msgpack only), so it runs on a robot host
too. Without --connect it finds the one `swarm up` of this machine
(tools/run/registry.py). A process that dies leaves the table when its token goes, within the
link lease (about 1 s).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import zenoh

from swarm.connection import ConnectionFailed
from swarm.keys import Keys
from swarm.messages import Hello, Run, WorldState
from swarm.tools.run.registry import discover
from swarm.transport import Drops, StopFlag, add_zenoh_arguments, decoding_callback, open_session

# How long a one-shot status listens before it answers, s: robots say hello
# every second and the world announces its run every half second.
LISTEN_S = 1.5
# A run announcement older than this (s) is from a world that is gone.
RUN_STALE_S = 3.0
# Tokens one status keeps: a peer may declare any number; far beyond any swarm we run.
MAX_TOKENS = 100_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true",
                        help="one JSON object: world, leader, recorder, robots, run, details "
                             "(with --watch: one a line)")
    parser.add_argument("--watch", action="store_true", help="refresh until Ctrl-C")
    parser.add_argument("--interval", type=float, default=1.0, metavar="S", help="--watch: refresh period")
    parser.add_argument("--listen-s", type=float, default=LISTEN_S, metavar="S",
                        help=f"how long to listen before the first answer (default {LISTEN_S})")
    add_zenoh_arguments(parser)


class Census:
    """What one session hears: tokens by (role, id), the newest run, hellos, the newest state."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.keys = keys
        self.lock = threading.Lock()
        self.tokens: set[tuple[str, str]] = set()
        self.run: Run | None = None
        self.run_heard = 0.0
        self.hellos: dict[int, Hello] = {}
        self.others: dict[str, Hello] = {}   # the leader's and the recorder's
        self.state: WorldState | None = None
        drops = Drops("status")
        self._handles = [
            session.liveliness().declare_subscriber(keys.all_alive, self._on_token, history=True),
            session.declare_subscriber(keys.run, decoding_callback(Run, drops, self._on_run)),
            session.declare_subscriber(keys.hello("*"), decoding_callback(Hello, drops, self._on_hello,
                                                                          self._own_id)),
            session.declare_subscriber(keys.state, decoding_callback(WorldState, drops, self._on_state)),
            *(session.declare_subscriber(keys.hello_of(role), decoding_callback(Hello, drops, self._on_other))
              for role in ("leader", "recorder")),
        ]

    def _on_token(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr)[len(self.keys.prefix) + 1:].split("/")
        if len(parts) != 3 or parts[0] != "alive":
            return
        with self.lock:
            if sample.kind != zenoh.SampleKind.PUT:
                self.tokens.discard((parts[1], parts[2]))
            elif len(self.tokens) < MAX_TOKENS:
                self.tokens.add((parts[1], parts[2]))

    def _on_run(self, run: Run, _key: str) -> None:
        with self.lock:
            self.run, self.run_heard = run, time.monotonic()

    def _own_id(self, hello: Hello, key: str) -> str | None:
        return None if self.keys.robot_of(key) == hello.robot else "id mismatch"

    def _on_hello(self, hello: Hello, _key: str) -> None:
        with self.lock:
            self.hellos[hello.robot] = hello

    def _on_other(self, hello: Hello, key: str) -> None:
        if key.endswith(f"{hello.role}/hello"):
            with self.lock:
                self.others[hello.role] = hello

    def _on_state(self, state: WorldState, _key: str) -> None:
        with self.lock:
            self.state = state

    def report(self) -> dict:
        """The status object (docs/contract.md, `swarm status --json`)."""
        with self.lock:
            tokens, run, state = set(self.tokens), self.run, self.state
            hellos, fresh = dict(self.hellos), time.monotonic() - self.run_heard < RUN_STALE_S
            others = dict(self.others)
        # ASCII digits only: "²" and "٣" are str.isdigit() yet not something int() reads as an id
        robots = sorted(int(i) for role, i in tokens if role == "robot" and i.isascii() and i.isdigit())
        world = ("world", "0") in tokens
        details: dict[str, dict] = {}
        summary: dict = {}
        if run is not None and (fresh or world):
            tick = max(run.tick, state.tick) if state is not None and run.phase == "running" else run.tick
            summary = {"id": run.run, "phase": run.phase, "mode": run.mode, "tick": tick, "dt": run.dt,
                       "robots": run.robots, "digest": run.digest}
            details["world"] = {"host": run.host, "pid": run.pid, "version": run.version}
        for role, other in others.items():
            if (role, "0") in tokens:
                details[role] = {"host": other.host, "pid": other.pid, "version": other.version}
        for i in robots:
            info: dict = {}
            hello = hellos.get(i)
            if hello is not None:
                info = {"host": hello.host, "pid": hello.pid, "version": hello.version, "digest": hello.digest,
                        "run": hello.run, "mode": hello.mode}
                if summary:
                    info["digest_matches"] = hello.digest == summary["digest"]
            if state is not None and state.late is not None and i < len(state.late):
                info["late"] = int(state.late[i])
            details[f"robot-{i}"] = info
        return {"world": world, "leader": any(role == "leader" for role, _ in tokens),
                "recorder": any(role == "recorder" for role, _ in tokens), "robots": robots, "run": summary,
                "details": details}


def open_once(args: argparse.Namespace, stop: StopFlag) -> zenoh.Session:
    """A one-shot status answers at once, also when nothing is there: a router that does
    not answer is one line (ConnectionFailed, exit 2), not retried (--watch retries)."""
    try:
        return open_session(args)
    except ConnectionFailed as e:
        if not e.retry:
            raise
        where = ", ".join(args.connect) or "the configured endpoints"
        raise ConnectionFailed(f"no router answers at {where} (is the run up? `swarm status --watch` waits for it)",
                               retry=False) from None


def table(report: dict) -> str:
    run = report["run"]
    head = (f"run {run['id']}: {run['mode']}, {run['phase']}, tick {run['tick']}, dt {run['dt']:g} s, "
            f"{run['robots']} robots, scenario digest {run['digest']}" if run else "no run announced")
    lines = [head, f"{'process':<12}{'present':<9}{'host':<20}{'pid':>8}  {'version':<10}{'late':>6}"]
    rows = [("world", report["world"]), ("leader", report["leader"]), ("recorder", report["recorder"])]
    expected = run.get("robots", 0) if run else 0
    rows += [(f"robot-{i}", i in report["robots"]) for i in sorted(set(range(expected)) | set(report["robots"]))]
    for name, present in rows:
        d = report["details"].get(name, {}) if present else {}
        late = d.get("late", "")
        flag = "" if d.get("digest_matches", True) else "  scenario differs"
        lines.append(f"{name:<12}{'yes' if present else 'no':<9}{d.get('host', ''):<20}{d.get('pid', ''):>8}  "
                     f"{d.get('version', ''):<10}{late:>6}{flag}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    stop = StopFlag()
    discover(args, "status")
    session = open_once(args, stop) if not args.watch else open_session(args, stop)
    try:
        census = Census(session, Keys(args.prefix))
        if stop.wait(args.listen_s):
            return 0
        terminal = sys.stdout.isatty()
        while True:
            report = census.report()
            if args.json:
                print(json.dumps(report), flush=True)
            else:
                print(("\x1b[H\x1b[2J" if args.watch and terminal else "") + table(report) +
                      ("" if terminal or not args.watch else "\n"), flush=True)
            if not args.watch or stop.wait(args.interval):
                return 0
    finally:
        session.close()
