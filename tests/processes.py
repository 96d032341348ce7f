"""Helpers for tests that start real processes over real zenoh on loopback.

Every process group started here is killed when the test ends, pass or fail,
and the test fails if any child outlived it.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import zenoh

from swarm.keys import Keys
from swarm.messages import Command, Event, WorldState
from swarm.tools.run.children import (
    free_port,  # noqa: F401  (tests import it from here)
    read_pids,
    spawn,
    stop,
    swarm_command,
)
from swarm.tools.run.children import pid_alive as alive
from swarm.tools.run.up import observer_args, observer_config
from swarm.transport import Drops, decoding_callback, open_session
from swarm.world.engine import RunResult


def session_as(config, connect: str | None = None):
    """A zenoh session with a process's own config file (its certificate and rights);
    with connect, the same credentials through another endpoint (a relay)."""
    return open_session(argparse.Namespace(zenoh_mode=None, connect=[connect] if connect else [], listen=[],
                                           zenoh_config=str(config), multicast_scouting=False))


class SwarmUp:
    """A running `swarm up` with its port, log directory and children's pids."""

    def __init__(self, proc: subprocess.Popen, port: int, logs: Path) -> None:
        self.proc, self.port, self.logs = proc, port, logs

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def pids(self, timeout: float = 60.0) -> dict[str, int]:
        pids = read_pids(self.logs, self.proc, timeout)
        assert self.proc.poll() is None or pids, f"swarm up exited early: {self.output()}"
        assert pids, "swarm up never wrote pids.json"
        return pids

    def wait(self, timeout: float) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, out, err

    def output(self) -> str:
        return (self.logs / "world.log").read_text() if (self.logs / "world.log").exists() else ""

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text()

    def client_options(self) -> list[str]:
        """A `swarm` verb's zenoh options to join this run as its observer: the run's own
        observer credentials (`swarm up`'s default), or the bare endpoint of an `--open` run."""
        self.pids()   # keys/ is written before any process starts
        config = observer_config(self.logs)
        return ["--zenoh-config", str(config)] if config is not None else ["--connect", self.endpoint]


@contextmanager
def swarm_up(tmp_path: Path, *args: str):
    port = free_port()
    with swarm_verb(tmp_path, "up", *args, "--port", str(port)) as (proc, logs):
        yield SwarmUp(proc, port, logs)


@contextmanager
def swarm_verb(tmp_path: Path, verb: str, *args: str):
    """`swarm VERB ARGS --logs DIR` in its own session; afterwards none of
    its children (pids.json in DIR) may be left, whatever happened."""
    logs = tmp_path / "logs"
    proc = spawn(swarm_command([verb, *args, "--logs", str(logs)]), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                 text=True)
    try:
        yield proc, logs
    finally:
        if proc.poll() is None:   # killed hard: its children must still go by themselves (PR_SET_PDEATHSIG)
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
        pids = json.loads((logs / "pids.json").read_text()) if (logs / "pids.json").exists() else {}
        # they go by themselves (PR_SET_PDEATHSIG, then their own clean exit): the deadline bounds a hang,
        # it is no measure of how fast; a loaded machine took more than 5 s once (CI at load 15)
        deadline = time.monotonic() + 30.0
        while any(alive(p) for p in pids.values()) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = [name for name, p in pids.items() if alive(p)]
        for p in pids.values():
            if alive(p):
                os.kill(p, signal.SIGKILL)
        assert not left, f"orphaned processes: {left}"


def descendants(pid: int) -> set[int]:
    """The pids of pid's children, theirs, and so on, as /proc has them now (a pool's forkserver
    and its workers under a study)."""
    parents: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):   # gone while we looked
            continue
        parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def observer(up: SwarmUp):
    """A client session on the run's router (once it is up), multicast scouting off, with
    the run's observer credentials unless it is `--open`: it reads what an observer may,
    and writes nothing but under `--open`."""
    up.pids()
    return open_session(observer_args(up.logs, up.endpoint))


class Started:
    """Plain `swarm ...` commands started one by one, each in its own process group with a
    log file; all are SIGKILLed at the end, pass or fail (use as a context manager)."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        logs.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str], prefix: Sequence[str] = ()) -> subprocess.Popen:
        """`swarm ARGV` (argv[0] == "swarm" is allowed), optionally under a prefix such as `ip netns exec NS`."""
        argv = argv[1:] if argv and argv[0] == "swarm" else argv
        return self.command(name, [*prefix, sys.executable, "-m", "swarm.cli", *argv])

    def command(self, name: str, command: list[str], env: dict | None = None) -> subprocess.Popen:
        """Any command, as `name` (its log goes on if the name was used before)."""
        proc = spawn(command, self.logs / f"{name}.log", env)
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")

    def wait_for(self, name: str, text: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log(name):
                return True
            time.sleep(0.05)
        return False

    def __enter__(self) -> Started:
        return self

    def __exit__(self, *exc) -> None:
        stop(self.procs.values(), grace=0.0)


KEYS = Keys()


# ---- shared by the tests that watch a run, start plain commands or stand in for a publisher ----

def compare_to_sim(npz_path: Path, result: RunResult) -> None:
    """A run's saved history (`--out`) equals an in-process `simulate` result on every tick."""
    data = np.load(npz_path)
    for key in ("t", "q", "p", "q_gamma", "p_gamma"):
        np.testing.assert_allclose(data[key], getattr(result, key), rtol=0, atol=1e-12, err_msg=key)


class Watch:
    """Everything a run publishes on its state and event keys, as it arrives: each world
    state's arrival time, tick, fastest robot (m/s) and late counts; each event; and the
    commands of the robots asked for, with their arrival times."""

    def __init__(self, session: zenoh.Session, commands_of: tuple[int, ...] = ()) -> None:
        self.rows: list[tuple[float, int, float]] = []
        self.late: list[np.ndarray] = []
        self.events: list[Event] = []
        self.commands: dict[int, list[tuple[float, int]]] = {robot: [] for robot in commands_of}
        self.lock = threading.Lock()
        drops = Drops("watch")
        session.declare_subscriber(KEYS.state, decoding_callback(WorldState, drops, self._state))
        session.declare_subscriber(KEYS.events, decoding_callback(Event, drops, self._event))
        for robot in commands_of:
            session.declare_subscriber(KEYS.cmd(robot), decoding_callback(Command, drops, self._command))

    def _state(self, state: WorldState, _key: str) -> None:
        assert state.late is not None   # WorldState.__post_init__ fills a missing one with zeros
        with self.lock:
            self.rows.append((time.monotonic(), state.tick, float(np.hypot(*state.p.T).max())))
            self.late.append(state.late.copy())

    def _event(self, event: Event, _key: str) -> None:
        with self.lock:
            self.events.append(event)

    def _command(self, command: Command, _key: str) -> None:
        with self.lock:
            self.commands[command.robot].append((time.monotonic(), command.tick))

    @property
    def tick(self) -> int:
        with self.lock:
            return max((tick for _, tick, _ in self.rows), default=-1)

    def until_tick(self, tick: int, timeout: float = 600.0) -> None:
        # the bound only ends a hang: 20 robot processes starting beside four busy loops took over 120 s
        deadline = time.monotonic() + timeout
        while self.tick < tick:
            assert time.monotonic() < deadline, f"world stuck at tick {self.tick}"
            time.sleep(0.02)

    def kinds(self, kind: str) -> list[Event]:
        with self.lock:
            return [e for e in self.events if e.kind == kind]

    def seconds_per_tick(self, start: float = 0.0, end: float = float("inf")) -> float:
        """The run's own measured tick period (s) between two arrival times, for tests whose
        timing margins must follow how fast this machine runs it today."""
        with self.lock:
            window = [(t, tick) for t, tick, _ in self.rows if start <= t <= end]
        assert len(window) >= 2 and window[-1][1] > window[0][1], "too few states to measure the tick rate"
        return (window[-1][0] - window[0][0]) / (window[-1][1] - window[0][1])


class Outbox:
    """Stands in for a node's zenoh command publisher only: keeps the commands it would send."""

    def __init__(self) -> None:
        self.sent: list[Command] = []

    def put(self, payload: bytes) -> None:
        self.sent.append(Command.unpack(payload))
