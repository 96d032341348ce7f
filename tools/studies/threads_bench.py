"""`swarm bench threads`: where a process's CPU goes, thread by thread, in a run.

A `swarm up` of the scenario scaled to N robots, realtime or lockstep; after its first ticks, each
thread of robot 0, the world, the leader and the router is read twice from /proc
(`schedstat`: CPU ns; `status`: voluntary context switches, i.e. wake-ups), over a
window whose ticks the world's states count. Reported per tick: CPU ms and wake-ups
of every thread that did anything. zenoh names its own threads (rx-0, tx-0, app-0,
net-0, acc-0); a Python thread shows as "main" (the process's first) or by its
creation rank ("python 2": the second thread Python made), which is what tells the
sense callback's thread from a slow lane's or a liveliness callback's.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from swarm.tools.studies.procstat import cpu_s
from swarm.tools.studies.scaling import scaled_file

# The window starts once the run is this many ticks in (every robot has joined).
WARM_TICKS = 30
ROLES = ("robot-0", "world", "leader", "router")


def _threads(pid: int) -> dict[int, tuple[str, int, int]]:
    """tid -> (name, CPU ns, voluntary switches) of each live thread of pid."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            ns = int((task / "schedstat").read_text().split()[0])
            status = (task / "status").read_text()
        except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):   # a thread that just ended
            continue
        switches = next(int(line.split()[1]) for line in status.splitlines()
                        if line.startswith("voluntary_ctxt_switches"))
        out[int(task.name)] = (name, ns, switches)
    return out


def _label(pid: int, tid: int, name: str, python_rank: dict[int, int]) -> str:
    if tid == pid:
        return "main"
    return f"python {python_rank[tid]}" if tid in python_rank else name


def bench_threads(scenario: str, robots: int, seconds: float, mode: str, watched_up: Any,
                  until_tick: Any) -> list[dict[str, Any]]:
    """The rows, and one of every robot's CPU per tick summed, with the window's ticks/s
    (robot 0's threads show where a robot's goes, the sum what N robots cost); watched_up and until_tick are
    swarm bench's own harness (tools/studies/bench.py)."""
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="swarm-threads-") as tmp:
        path = scaled_file(scenario, robots, Path(tmp) / "scenario.toml")
        with watched_up(str(path), robots, seconds + WARM_TICKS / 10 + 10, "swarm-threads-",
                        mode=mode) as (pids, _, latest):
            first = until_tick(latest, WARM_TICKS)
            robot_pids = [pid for name, pid in pids.items() if name.startswith("robot-")]
            before = {role: _threads(pids[role]) for role in ROLES}
            robots_before = sum(cpu_s(pid) for pid in robot_pids)
            time.sleep(seconds)
            last = latest.get()
            after = {role: _threads(pids[role]) for role in ROLES}
            robots_cpu = sum(cpu_s(pid) for pid in robot_pids) - robots_before
    assert last is not None
    ticks = max(1, last.tick - first.tick)
    for role in ROLES:
        pid = pids[role]
        python = sorted(tid for tid, (name, _, _) in after[role].items() if name.startswith("python") and tid != pid)
        rank = {tid: k + 1 for k, tid in enumerate(python)}
        for tid, (name, ns, switches) in after[role].items():
            if tid not in before[role]:
                continue
            cpu = (ns - before[role][tid][1]) / 1e6 / ticks
            wakes = (switches - before[role][tid][2]) / ticks
            if cpu >= 0.005 or wakes >= 0.05:
                rows.append({"process": role, "thread": _label(pid, tid, name, rank), "cpu_ms_per_tick": round(cpu, 3),
                             "wakeups_per_tick": round(wakes, 2)})
    rows.sort(key=lambda r: (ROLES.index(r["process"]), -r["cpu_ms_per_tick"]))
    for role in ROLES:
        total = sum(r["cpu_ms_per_tick"] for r in rows if r["process"] == role)
        rows.append({"process": role, "thread": "total", "cpu_ms_per_tick": round(total, 3), "wakeups_per_tick": None})
    rows.append({"process": "every robot", "thread": f"{len(robot_pids)} processes, {ticks / seconds:.1f} ticks/s",
                 "cpu_ms_per_tick": round(1e3 * robots_cpu / ticks, 3), "wakeups_per_tick": None})
    return rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="diamond", help="scenario file or built-in name (default: diamond)")
    p.add_argument("--robots", type=int, default=20, metavar="N", help="robots (default 20)")
    p.add_argument("--seconds", type=float, default=10.0, metavar="S", help="the window's length (default 10)")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime",
                   help="the run's mode (default realtime)")
