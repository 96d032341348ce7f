"""The one launcher of a run's processes: router, world, leader, robots,
recorder and view (`swarm up`, `swarm faults`, `swarm bench` and the tests).

Every child is its own process group with its log file, and gets
PR_SET_PDEATHSIG, so none outlives a launcher that is itself killed. There is
one stop idiom, `stop`: SIGTERM to each group, the grace period, then SIGKILL
of every group still there. `Children` is a context manager that stops all it
started on the way out, whether by the run's end, an exception or Ctrl-C.

It also writes and reads pids.json (who is who, for operators and fault
tests), builds the router's argv, refuses a router port something else
already listens on, waits for the router and says which child left early.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from swarm.config import ConfigError
from swarm.transport import RATE_FACTOR

# Every child must be gone this long after the run ends.
GRACE_S = 3.0
PR_SET_PDEATHSIG = 1
# How long a router may take to open its port on a loaded machine, s.
ROUTER_START_S = 20.0
POLL_S = 0.05


class LaunchFailed(ConfigError):
    """A process of the run could not be started or left early; the message is one line.
    A ConfigError, so `swarm VERB` prints it as one line with exit 2."""


def taken(port: int, address: str = "127.0.0.1") -> str:
    """What a run says of a router port that another process listens on."""
    return (f"the router's port {address}:{port} is taken by another process; "
            "choose another --port, or none for a free one")


def pid_alive(pid: int) -> bool:
    """Whether a process of this pid runs: another user's counts (kill answers EPERM), a zombie
    does not (it has exited; kill(0) still answers for it)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except (FileNotFoundError, IndexError):
        return False


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_taken(port: int, host: str = "127.0.0.1") -> bool:
    """Whether something already listens on host:port. SO_REUSEADDR, as zenoh's own
    listener has it: a port with only TIME_WAIT connections left (a restarted router)
    is free, one with a listening socket is not."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return True
    return False


def _listening_inodes(port: int) -> set[str]:
    """The socket inodes that listen on TCP port `port` (any address, IPv4 or IPv6),
    from /proc/net; empty where there is no /proc."""
    inodes = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            # local_address is HEXIP:HEXPORT; state 0A is LISTEN
            if len(fields) > 9 and fields[3] == "0A" and int(fields[1].rsplit(":", 1)[1], 16) == port:
                inodes.add(fields[9])
    return inodes


def listens_on(pid: int, port: int) -> bool | None:
    """Whether process `pid` holds a socket that listens on TCP `port`; None where
    this cannot be told (no /proc: not Linux)."""
    if not Path("/proc/net/tcp").exists():
        return None
    inodes = _listening_inodes(port)
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return False
    for fd in fds:
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue   # closed since the listing
        if target.startswith("socket:[") and target[8:-1] in inodes:
            return True
    return False


def _die_with_parent() -> None:
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def wait_for_port(port: int, timeout: float, host: str = "127.0.0.1") -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex((host, port)) == 0:
                return True
        time.sleep(POLL_S)
    return False


def spawn(command: Sequence[str], log: Path | None = None, env: dict[str, str] | None = None,
          stdout: int | IO[Any] | None = None, stderr: int | IO[Any] | None = None,
          text: bool = False) -> subprocess.Popen:
    """Any command as its own process group (so that `stop` reaches its children too),
    stdin closed; its output appended to `log`, or to stdout/stderr as given."""
    handle = open(log, "ab") if log is not None else None
    try:
        return subprocess.Popen(list(command), stdin=subprocess.DEVNULL,
                                stdout=handle if handle is not None else stdout,
                                stderr=subprocess.STDOUT if handle is not None else stderr,
                                env=env, text=text, start_new_session=True,
                                preexec_fn=_die_with_parent if sys.platform == "linux" else None)
    finally:
        if handle is not None:
            handle.close()


def swarm_command(argv: Sequence[str], host: Sequence[str] = (), module: str = "swarm.cli") -> list[str]:
    """`swarm ARGV` (or `python -m MODULE ARGV`) with this interpreter, under an optional
    command prefix that runs it elsewhere, e.g. ["ip", "netns", "exec", NS]."""
    return [*host, sys.executable, "-m", module, *argv]


def _signal_group(proc: subprocess.Popen, signum: int) -> None:
    try:
        os.killpg(proc.pid, signum)
    except (ProcessLookupError, PermissionError):
        pass   # the group is gone (PermissionError: macOS says so for a reaped leader)


def stop(procs: Iterable[subprocess.Popen], grace: float = GRACE_S) -> None:
    """The one stop idiom: SIGTERM (and SIGCONT, for a paused one) to each process's group,
    up to `grace` s for all to leave, then SIGKILL of every group; each one is reaped."""
    procs = list(procs)
    for proc in procs:
        if proc.poll() is None:
            _signal_group(proc, signal.SIGTERM)
            _signal_group(proc, signal.SIGCONT)
    deadline = time.monotonic() + grace
    for proc in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for proc in procs:
        _signal_group(proc, signal.SIGKILL)   # a leader gone early may have left its own children
        proc.wait()


@contextmanager
def started(command: Sequence[str], **popen: Any) -> Iterator[subprocess.Popen]:
    """One command (spawn's arguments) that is stopped on the way out, whatever happened."""
    proc = spawn(command, **popen)
    try:
        yield proc
    finally:
        stop([proc])


def read_pids(log_dir: Path, proc: subprocess.Popen | None = None, timeout: float = 60.0) -> dict[str, int]:
    """The pids.json a launcher writes into log_dir, once it is there; empty if `proc`
    (the launcher) exits first or timeout s pass."""
    path = log_dir / "pids.json"
    deadline = time.monotonic() + timeout
    while not path.exists():
        if (proc is not None and proc.poll() is not None) or time.monotonic() > deadline:
            return {}
        time.sleep(POLL_S)
    return json.loads(path.read_text())


def router_argv(*, listen: str | None = None, zenoh_config: Path | None = None, realtime: bool = False,
                dt: float = 0.1, robots: int = 0) -> list[str]:
    """`swarm router`'s argv: listening on an endpoint, or by a config file (--secure);
    every key of the key table limited to its pace (`--robots`), and in realtime the
    tick keys to the tick rate, so a flood is dropped before it reaches anyone."""
    argv = ["router", "--zenoh-config", str(zenoh_config)] if zenoh_config is not None else \
        ["router", "--listen", str(listen)]
    if robots:
        argv += ["--robots", str(robots)]
    if realtime:
        argv += ["--rate-limit", str(RATE_FACTOR / dt)]
    return argv


def describe_exit(code: int) -> str:
    return f"killed by signal {-code}" if code < 0 else f"exit {code}"


class Children:
    """The processes of one run, each by name with its log in log_dir.
    As a context manager, stops every one of them on the way out."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}

    def __enter__(self) -> Children:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()

    def start(self, name: str, argv: Sequence[str], host: Sequence[str] = (),
              module: str = "swarm.cli") -> subprocess.Popen:
        """Start `swarm ARGV` (or `python -m MODULE ARGV`) as `name` (again, if it was started
        before: its log goes on). host: a command prefix that runs it elsewhere, e.g.
        ["ip", "netns", "exec", NS]."""
        return self.command(name, swarm_command(argv, host, module))

    def command(self, name: str, command: Sequence[str], env: dict[str, str] | None = None) -> subprocess.Popen:
        """Any command as `name`, its output in name.log."""
        proc = spawn(command, self.log_dir / f"{name}.log", env)
        self.procs[name] = proc
        return proc

    def start_router(self, argv: Sequence[str], port: int, address: str = "127.0.0.1",
                     prefix: Sequence[str] = (), check_free: bool = True) -> subprocess.Popen:
        """Start the router as "router" (prefix: as `start`'s host) and wait until it listens
        on address:port. Raises LaunchFailed at once if something else listens there already
        (a run owns its port; its robots must not join another's router) or if the router
        exits first, and, where it can be told, if what answers on the port is not the
        router started here (another run's router that took the port in between: its
        robots would join that run). check_free=False where this process cannot see the
        router's port (it listens in another network namespace)."""
        if check_free and port_taken(port, address):
            raise LaunchFailed(taken(port, address))
        proc = self.start("router", argv, prefix)
        deadline = time.monotonic() + ROUTER_START_S
        while not wait_for_port(port, POLL_S, address):
            if proc.poll() is not None:
                raise LaunchFailed(f"the router exited ({describe_exit(proc.returncode)}): "
                                   f"{self.tail('router', 1)}")
            if time.monotonic() > deadline:
                raise LaunchFailed(f"the router did not open {address}:{port} in {ROUTER_START_S:.0f} s; "
                                   f"see {self.log_dir / 'router.log'}")
        if check_free:
            self.check_owner(proc, port, address)
        return proc

    def check_owner(self, proc: subprocess.Popen, port: int, address: str) -> None:
        """The port answers: refuse if it is not our router that listens there. A router
        that could not bind exits soon after, so its exit is waited for briefly too."""
        deadline = time.monotonic() + ROUTER_START_S
        while (owner := listens_on(proc.pid, port)) is False and proc.poll() is None:
            if time.monotonic() > deadline:
                break
            time.sleep(POLL_S)
        if proc.poll() is not None or owner is False:
            raise LaunchFailed(f"the router's port {address}:{port} is held by another process (another run's "
                               f"router?), not by the router of this run: {self.tail('router', 1) or 'no log'}; "
                               "choose another --port, or none for a free one")

    def write_pids(self) -> None:
        """pids.json in the log directory: who is who, for operators and fault tests."""
        pids = self.log_dir / "pids.json.tmp"
        pids.write_text(json.dumps({name: proc.pid for name, proc in self.procs.items()}))
        pids.rename(self.log_dir / "pids.json")  # atomic: a reader never sees half a file

    def exited(self, names: Callable[[str], bool] = lambda _name: True) -> tuple[str, int] | None:
        """The first child (in start order) among those `names` selects that has exited,
        with its exit code (negative: the signal that killed it); None if all still run."""
        for name, proc in self.procs.items():
            if names(name) and proc.poll() is not None:
                return name, proc.returncode
        return None

    def stop_all(self) -> None:
        stop(self.procs.values())

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            text = (self.log_dir / f"{name}.log").read_text(errors="replace").splitlines()
        except FileNotFoundError:
            return ""
        return "\n".join(text[-lines:])
