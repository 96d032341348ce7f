"""Where the runs of this machine are found: each `swarm up` registers itself in a
per-user runtime directory while it runs, so that `swarm status`, `swarm view`,
`swarm record`, `swarm replay`, `swarm logs`, `swarm echo` and `swarm hz` reach it
without `--connect` when exactly one runs.

The directory is $XDG_RUNTIME_DIR/swarm, or else swarm-UID under the temp dir,
mode 0700 and owned by the user (one that is not is refused: another user could
otherwise point our tools at a router of theirs). One JSON file per run, named by
the launcher's pid, written atomically, removed when the run ends; one whose pid
is gone (a launcher killed by SIGKILL) is ignored and removed.
"""

from __future__ import annotations

import argparse
import json
import os
import stat
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

from swarm.config import ConfigError
from swarm.tools.run.children import pid_alive

# An entry is a few hundred bytes; a larger file is not ours.
MAX_ENTRY_BYTES = 64 * 1024
# Entries read at most: far more runs than one machine holds.
MAX_ENTRIES = 1000
# The zenoh config of each verb's role in a run with credentials (swarm/keys.py ROLES). echo and
# hz take any key of the key table, so they read as the recorder does (every key); the observer
# may not read a robot's cmd or sense.
ROLE_OF = {"status": "observer", "view": "viewer", "record": "recorder", "echo": "recorder", "hz": "recorder"}


@dataclass(frozen=True)
class Entry:
    """One running `swarm up`: where its router listens and where its logs are."""

    pid: int
    endpoint: str
    log_dir: str
    scenario: str
    mode: str
    view: str | None = None
    configs: dict[str, str] = field(default_factory=dict)   # role -> zenoh config (--secure / --credentials)
    started: float = 0.0

    def describe(self) -> str:
        view = f", view {self.view}" if self.view else ""
        return f"{self.endpoint} ({self.scenario}, {self.mode}, pid {self.pid}{view}; logs {self.log_dir})"


def runtime_dir(create: bool = True) -> Path:
    """This user's directory of runs; ConfigError if it is not this user's alone."""
    base = os.environ.get("XDG_RUNTIME_DIR")
    path = Path(base) / "swarm" if base else Path(tempfile.gettempdir()) / f"swarm-{os.getuid()}"
    if create:
        try:
            path.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"{path}: cannot make the directory of runs: {e.strerror or e}") from None
    try:
        info = path.lstat()
    except FileNotFoundError:
        return path
    if not stat.S_ISDIR(info.st_mode) or info.st_uid != os.getuid() or info.st_mode & 0o077:
        raise ConfigError(f"{path}: the directory of runs must be a directory of this user's, mode 0700 "
                          "(remove it, or set XDG_RUNTIME_DIR)")
    return path


def _entry(path: Path) -> Entry | None:
    """The entry of a file, or None if it is not one (bounded, every field checked)."""
    try:
        if path.stat().st_size > MAX_ENTRY_BYTES:
            return None
        raw = json.loads(path.read_text())
        entry = Entry(**raw)
    except (OSError, ValueError, TypeError):
        return None
    texts = (entry.endpoint, entry.log_dir, entry.scenario, entry.mode)
    if (type(entry.pid) is not int or entry.pid <= 0 or not all(isinstance(t, str) for t in texts)
            or not (entry.view is None or isinstance(entry.view, str))
            or not isinstance(entry.configs, dict)
            or not all(isinstance(k, str) and isinstance(v, str) for k, v in entry.configs.items())):
        return None
    return entry


def entries() -> list[Entry]:
    """The runs of this machine that still run, oldest first."""
    directory = runtime_dir(create=False)
    if not directory.exists():
        return []
    found = []
    for path in sorted(directory.glob("*.json"))[:MAX_ENTRIES]:
        entry = _entry(path)
        if entry is None:
            continue
        if not pid_alive(entry.pid):
            path.unlink(missing_ok=True)   # stale: its launcher was killed before it could remove it
            continue
        found.append(entry)
    return sorted(found, key=lambda e: e.started)


@contextmanager
def registered(entry: Entry) -> Iterator[Path]:
    """The run is findable while this is entered."""
    directory = runtime_dir()
    path = directory / f"{entry.pid}.json"
    partial = directory / f".{entry.pid}.json.tmp"
    partial.write_text(json.dumps(asdict(entry)))
    partial.rename(path)   # atomic: a reader never sees half an entry
    try:
        yield path
    finally:
        path.unlink(missing_ok=True)


def given_where(args: argparse.Namespace) -> bool:
    """Whether the command line says where the swarm is."""
    return bool(args.connect or args.listen or args.zenoh_config or getattr(args, "zenoh_mode", None))


def the_run(verb: str) -> Entry | None:
    """The one run of this machine; None if there is none. With several, they are
    listed on stderr and ConfigError asks for one."""
    found = entries()
    if len(found) > 1:
        for entry in found:
            print(f"  {entry.describe()}", file=sys.stderr)
        raise ConfigError(f"{len(found)} runs on this machine (above); give --connect with the endpoint of one")
    return found[0] if found else None


def discover(args: argparse.Namespace, verb: str) -> Entry | None:
    """Point args' zenoh options at the one run of this machine, unless the command
    line says where to go; the run, or None if nothing was found (args unchanged)."""
    role = ROLE_OF.get(verb)
    if given_where(args):
        if args.connect and not args.zenoh_config and role is not None:
            # --connect to a run of this machine: its own credentials for this verb's role, which
            # its router asks for (a plain run has them too, unless --open)
            named = [e for e in entries() if e.endpoint in args.connect and role in e.configs]
            if len(named) == 1:
                args.connect, args.zenoh_config = [], named[0].configs[role]
                return named[0]
        return None
    entry = the_run(verb)
    if entry is None:
        return None
    if entry.configs:
        if role is None or role not in entry.configs:
            raise ConfigError(f"the run at {entry.endpoint} has credentials, none of which is for swarm {verb}; "
                              "give --zenoh-config")
        args.zenoh_config = entry.configs[role]
    else:
        args.connect = [entry.endpoint]
    return entry


def entry_for(*, endpoint: str, log_dir: Path, scenario: str, mode: str, view: str | None,
              configs: dict[str, Path] | None) -> Entry:
    """This launcher's entry."""
    return Entry(pid=os.getpid(), endpoint=endpoint, log_dir=str(log_dir), scenario=scenario, mode=mode, view=view,
                 configs={role: str(p) for role, p in (configs or {}).items() if role in ROLE_OF.values()},
                 started=time.time())
