"""What a process has cost so far, read from /proc (Linux)."""

from __future__ import annotations

import os
from pathlib import Path


def cpu_s(pid: int) -> float:
    """CPU seconds of a process's live threads so far, to the nanosecond
    (/proc/PID/task/*/schedstat); where the kernel keeps no schedstat, user +
    system time from /proc/PID/stat, in clock ticks (10 ms)."""
    total = 0
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            try:
                total += int((task / "schedstat").read_text().split()[0])
            except FileNotFoundError:   # a thread that just ended
                pass
        return total / 1e9
    except (FileNotFoundError, IndexError, ValueError):
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _mb(path: str, field: str) -> float | None:
    """A `Field:  N kB` line of a /proc file, in MB, or None if the process is gone."""
    try:
        text = Path(path).read_text()
    except (FileNotFoundError, ProcessLookupError):   # gone (ESRCH while the kernel tears it down)
        return None
    line = next((line for line in text.splitlines() if line.startswith(field)), None)
    return None if line is None else int(line.split()[1]) / 1024   # None: a zombie has no memory lines


def rss_mb(pid: int) -> float | None:
    """Resident memory (MB) of a process, or None if it is gone."""
    return _mb(f"/proc/{pid}/status", "VmRSS:")


def pss_mb(pid: int) -> float | None:
    """Proportional set size (MB): shared library pages split between the processes that map them."""
    return _mb(f"/proc/{pid}/smaps_rollup", "Pss:")
