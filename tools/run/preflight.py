"""What `swarm up` (and `swarm sim`) check before anything starts, so that a long
run is never lost to a bad output path and no helper fails only once the run goes:
output files writable, the view's address free, every announced number valid."""

from __future__ import annotations

import os
import socket
from pathlib import Path

from swarm.config import ConfigError
from swarm.tools.run.children import port_taken

MAX_PORT = 65535


def check_writable(flag: str, path: str) -> None:
    """ConfigError (one line, naming the flag) unless `path` can be created or
    overwritten. It is opened for appending, which is what the check is worth: a
    directory, a missing or read-only parent, a full quota all fail here, and a file
    that was not there before is removed again."""
    target = Path(path)
    if target.is_dir():
        raise ConfigError(f"{flag} {path}: is a directory")
    existed = target.exists()
    try:
        with open(target, "ab"):
            pass
    except OSError as e:
        raise ConfigError(f"{flag} {path}: cannot write it: {e.strerror or e}") from None
    if not existed:
        target.unlink(missing_ok=True)


def check_outputs(outputs: dict[str, str | None]) -> None:
    """Every output file given, by its flag: writable, and no two the same file."""
    seen: dict[str, str] = {}
    for flag, path in outputs.items():
        if path is None:
            continue
        check_writable(flag, path)
        real = os.path.realpath(path)
        if real in seen:
            raise ConfigError(f"{flag} {path}: the same file as {seen[real]}")
        seen[real] = flag


def check_view(host: str, port: int) -> None:
    """The live view's WebSocket address: a real port, and free (so that `--view`
    fails here, not silently beside a run that goes on)."""
    if not 1 <= port <= MAX_PORT:
        raise ConfigError(f"--view {port}: a TCP port is 1 … {MAX_PORT}")
    try:
        socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_STREAM)
    except (OSError, UnicodeError) as e:   # a host name that does not resolve
        raise ConfigError(f"--view-host {host}: not an address of this machine: {e}") from None
    if port_taken(port, host):
        raise ConfigError(f"--view {port}: {host}:{port} is taken by another process; choose another port")


def export_targets(sources: list[str], target: str) -> list[tuple[str, str]]:
    """(recording, export) pairs: one file into `target`, several into the directory
    `target` under their own names. Every export is checked writable before any is written."""
    if len(sources) == 1:
        pairs = [(sources[0], target)]
    else:
        if not Path(target).is_dir():
            raise ConfigError(f"{target}: with {len(sources)} recordings the target must be a directory")
        pairs = [(source, str(Path(target) / Path(source).name)) for source in sources]
        names = [t for _, t in pairs]
        twice = next((t for t in names if names.count(t) > 1), None)
        if twice is not None:
            raise ConfigError(f"{twice}: two recordings of that name; export them into different directories")
    for source, out in pairs:
        if same_file(source, out):
            raise ConfigError(f"{out}: is the recording being read ({source}); write the export elsewhere")
        check_writable("target", out)
    return pairs


def same_file(source: str, target: str) -> bool:
    """Whether target names source's file (by another path, a link, or itself)."""
    try:
        return Path(source).samefile(target)
    except OSError:   # target does not exist yet (or source cannot be read: export says so itself)
        return False
