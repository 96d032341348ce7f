"""Child processes of a run: start `swarm VERB` with a log file, stop them all,
and the socket helpers a launcher needs (a free port, waiting for one).

Children get PR_SET_PDEATHSIG, so none outlives a launcher that is itself
killed; stop_all gives SIGTERM, then SIGKILL after the grace period.
"""

from __future__ import annotations

import ctypes
import json
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

# Every child must be gone this long after the run ends.
GRACE_S = 3.0
PR_SET_PDEATHSIG = 1


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _die_with_parent() -> None:
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def wait_for_port(port: int, timeout: float, host: str = "127.0.0.1") -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex((host, port)) == 0:
                return True
        time.sleep(0.05)
    return False


class Children:
    """The processes of one run, with their logs."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str], host: Sequence[str] = (),
              module: str = "swarm.cli") -> subprocess.Popen:
        """Start `swarm ARGV` (or `python -m MODULE ARGV`) as `name` (again, if it was started
        before: its log goes on). host: a command prefix that runs it elsewhere, e.g.
        ["ip", "netns", "exec", NS]."""
        log = open(self.log_dir / f"{name}.log", "ab")
        proc = subprocess.Popen([*host, sys.executable, "-m", module, *argv], stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                preexec_fn=_die_with_parent if sys.platform == "linux" else None)
        log.close()
        self.procs[name] = proc
        return proc

    def write_pids(self) -> None:
        """pids.json in the log directory: who is who, for operators and fault tests."""
        pids = self.log_dir / "pids.json.tmp"
        pids.write_text(json.dumps({name: proc.pid for name, proc in self.procs.items()}))
        pids.rename(self.log_dir / "pids.json")  # atomic: a reader never sees half a file

    def stop_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + GRACE_S
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def tail(self, name: str, lines: int = 15) -> str:
        text = (self.log_dir / f"{name}.log").read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])
