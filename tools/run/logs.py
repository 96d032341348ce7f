"""`swarm logs [PROCESS ...]`: the logs of a run's processes as one stream, each line
prefixed with its process's name, as `ros2 launch` shows them.

The run is the one `swarm up` of this machine (tools/run/registry.py), or the log
directory given with --logs. Each log's last --lines lines come first, then what is
appended, until the run ends (its launcher is gone) or Ctrl-C; --no-follow stops
after the first part. A log that appears later (a process restarted by a fault
plan, the recorder) joins the stream. Reading is bounded: a line is cut at
MAX_LINE_CHARS, and at most READ_BYTES of a log are read per pass.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections import deque
from pathlib import Path

from swarm.config import ConfigError
from swarm.tools.run.registry import the_run
from swarm.transport import StopFlag

# How often the logs are looked at for news, s.
POLL_S = 0.2
# A log line longer than this is cut (a process that writes a megabyte without a newline).
MAX_LINE_CHARS = 4096
# What one pass reads of one log at most, bytes: a log growing faster is caught up over passes.
READ_BYTES = 1 << 20
MAX_LINES = 100_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("processes", nargs="*", metavar="PROCESS",
                        help="only these (world, leader, router, recorder, viewer, robot-3, ...); default: all")
    parser.add_argument("--logs", metavar="DIR", help="a run's log directory (default: the one `swarm up` running "
                                                      "on this machine)")
    parser.add_argument("--lines", type=int, default=10, metavar="N", help="of each log, the last N lines first")
    parser.add_argument("--no-follow", action="store_true", help="print the last lines and exit")


class Log:
    """One process's log file, read from an offset on; the partial last line is kept."""

    def __init__(self, path: Path, offset: int) -> None:
        self.path, self.name, self.offset, self.partial = path, path.stem, offset, b""

    def read(self) -> list[str]:
        try:
            with open(self.path, "rb") as f:
                size = os.fstat(f.fileno()).st_size
                if size < self.offset:   # truncated, or a new file of that name
                    self.offset, self.partial = 0, b""
                f.seek(self.offset)
                data = f.read(READ_BYTES)
        except OSError:
            return []
        self.offset += len(data)
        *lines, rest = (self.partial + data).split(b"\n")
        self.partial = rest[:MAX_LINE_CHARS]
        return [line.decode("utf-8", "replace")[:MAX_LINE_CHARS] for line in lines]


def last_lines(path: Path, count: int) -> tuple[list[str], int]:
    """The last `count` complete lines of a log (from at most its last READ_BYTES), and the
    offset after them."""
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            start = max(0, size - READ_BYTES)
            f.seek(start)
            data = f.read(size - start)
    except OSError:
        return [], 0
    end = data.rfind(b"\n") + 1
    lines = data[:end].split(b"\n")[:-1]
    if start > 0:
        lines = lines[1:]   # the first one is cut
    return [line.decode("utf-8", "replace")[:MAX_LINE_CHARS] for line in deque(lines, maxlen=count)], start + end


def log_dir_of(args: argparse.Namespace) -> tuple[Path, int | None]:
    """The log directory, and the pid of the launcher whose run it is (None: --logs)."""
    if args.logs:
        path = Path(args.logs)
        if not path.is_dir():
            raise ConfigError(f"--logs {args.logs}: not a directory")
        return path, None
    entry = the_run("logs")
    if entry is None:
        raise ConfigError("no `swarm up` runs on this machine; give --logs DIR (swarm up prints its log directory)")
    return Path(entry.log_dir), entry.pid


def _gone(pid: int | None) -> bool:
    if pid is None:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.lines <= MAX_LINES:
        raise ConfigError(f"--lines {args.lines}: need 0 … {MAX_LINES}")
    directory, launcher = log_dir_of(args)
    wanted = set(args.processes)
    stop = StopFlag()
    logs: dict[Path, Log] = {}
    width = 0

    def emit(log: Log, lines: list[str]) -> None:
        for line in lines:
            sys.stdout.write(f"[{log.name:<{width}}] {line}\n")

    def discover(first: bool) -> None:
        nonlocal width
        for path in sorted(directory.glob("*.log")):
            if path in logs or (wanted and path.stem not in wanted):
                continue
            lines, offset = last_lines(path, args.lines) if first else ([], 0)
            logs[path] = Log(path, offset)
            width = max(width, len(path.stem))
            emit(logs[path], lines)

    discover(first=True)
    if wanted and not logs:
        found = ", ".join(sorted(p.stem for p in directory.glob("*.log"))) or "none"
        raise ConfigError(f"no log of {', '.join(sorted(wanted))} in {directory} (there: {found})")
    sys.stdout.flush()
    while not args.no_follow:
        ended = _gone(launcher)   # read once more after the end: its last lines
        discover(first=False)
        for log in logs.values():
            emit(log, log.read())
        sys.stdout.flush()
        if ended or stop.wait(POLL_S):
            break
    return 0
