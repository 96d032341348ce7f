"""Who a process is, for the run announcement, robots' hellos and `swarm status`."""

from __future__ import annotations

import functools
import os
import socket
from importlib import metadata

import zenoh

from swarm.keys import Keys
from swarm.messages import Hello, Run

# Label fields on the wire hold at most this many characters.
MAX_LABEL = 64


@functools.cache   # reading the installed metadata parses a file: once per process
def version() -> str:
    try:
        return metadata.version("swarm-flocking")
    except metadata.PackageNotFoundError:   # run from a source tree that was never installed
        return "unknown"


def host() -> str:
    return socket.gethostname()[:MAX_LABEL]


def pid() -> int:
    return os.getpid()


# A process tells who it is (swarm/messages.py `Hello`) this often, s.
HELLO_S = 1.0
# A loop that wakes anyway may say it this much sooner rather than wake for it alone:
# hellos stay at least 0.7 s apart, at most two in any second (the world's budget).
HELLO_EARLY_S = 0.3 * HELLO_S


class Greeter:
    """Puts this process's Hello on a publisher, at most every HELLO_S (call it from the process's loop)."""

    def __init__(self, publisher: zenoh.Publisher, role: str, robot: int = 0, digest: str = "") -> None:
        self.publisher, self.role, self.robot, self.digest = publisher, role, robot, digest
        self.told = -HELLO_S

    def due(self, now: float) -> float:
        """Seconds until the next Hello is due."""
        return max(0.0, self.told + HELLO_S - now)

    def __call__(self, run: Run | None, now: float, early: float = 0.0) -> None:
        """Say hello if one is due, or due within early (at most HELLO_EARLY_S) s."""
        if now - self.told < HELLO_S - min(early, HELLO_EARLY_S):
            return
        self.told = now
        self.publisher.put(Hello(robot=self.robot, run=run.run if run else 0, mode=run.mode if run else "realtime",
                                 digest=self.digest, host=host(), pid=pid(), version=version(),
                                 role=self.role).pack())


# How long a process asks the router whether the world's liveliness token is there (s).
WORLD_QUERY_S = 2.0


def world_present(session: zenoh.Session, keys: Keys) -> bool:
    """Whether a world's liveliness token is present now (a liveliness query: the
    router answers from the tokens it knows, at once)."""
    replies = session.liveliness().get(keys.alive("world", "*"), timeout=WORLD_QUERY_S)
    return any(reply.ok is not None for reply in replies)
