"""`swarm bench ros2`: what the bridge (`swarm up --ros2`) costs the world per tick, beside the same run without it.

A realtime `swarm up` of N laser robots, with and without the bridge, in
turn, `--repeats` times; from tick 50, for `--duration` s: the world's and
the bridge's CPU per tick (/proc/PID/stat) and every robot's late commands
(the world's own counts). docs/benchmarks.md ("ROS 2 bridge") quotes it.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm.tools import markdown
from swarm.tools.studies.procstat import cpu_s

if TYPE_CHECKING:
    from swarm.messages import WorldState
    from swarm.transport import Latest

CASES = ("none", "bridge")
# tools/studies/bench.py's watched_up (passed in: that module registers this one, not the other way round)
WatchedUp = Callable[..., AbstractContextManager[tuple[dict[str, int], Any, "Latest[WorldState]"]]]


def _at_least(latest: Latest[WorldState], tick: int) -> WorldState:
    """The first state of at least `tick` that latest holds, once it holds one."""
    while (state := latest.get()) is None or state.tick < tick:
        time.sleep(0.05)
    return state


def ros2_run(watched_up: WatchedUp, scenario: str, robots: int, case: str, seconds: float) -> dict:
    """One realtime run, with the bridge (case "bridge") or without ("none")."""
    extra = ["--ros2"] if case == "bridge" else []
    with watched_up(scenario, robots, seconds + 20, "swarm-ros2-", *extra) as (pids, _, latest):
        first, start = _at_least(latest, 50), time.monotonic()
        cpu0 = {name: cpu_s(pids[name]) for name in ("world", "ros2") if name in pids}
        time.sleep(seconds)
        last, elapsed = _at_least(latest, first.tick), time.monotonic() - start
        cpu1 = {name: cpu_s(pids[name]) for name in cpu0}
    ticks = max(last.tick - first.tick, 1)
    bridge = round(1000 * (cpu1["ros2"] - cpu0["ros2"]) / ticks, 2) if "ros2" in cpu0 else None
    assert last.late is not None and first.late is not None  # WorldState.__post_init__ fills absent counts
    late = int((last.late.astype(np.int64) - first.late).sum())
    return {"case": case, "robots": robots, "seconds": round(elapsed, 1), "ticks": ticks,
            "world_cpu_ms_per_tick": round(1000 * (cpu1["world"] - cpu0["world"]) / ticks, 2),
            "bridge_cpu_ms_per_tick": bridge,
            "late_fraction": late / (ticks * robots)}


def bench_ros2(args: argparse.Namespace, watched_up: WatchedUp) -> list[dict]:
    """The bridge's cost: the same laser run without and with `--ros2`, alternated."""
    return [ros2_run(watched_up, args.scenario, args.robots, case, args.duration)
            for _ in range(args.repeats) for case in CASES]


def table(rows: list[dict]) -> str:
    return markdown.table(("robots", "bridge", "ticks", "world CPU ms/tick", "bridge CPU ms/tick", "late commands"),
                          ((r["robots"], r["case"], r["ticks"], r["world_cpu_ms_per_tick"],
                            "" if r["bridge_cpu_ms_per_tick"] is None else r["bridge_cpu_ms_per_tick"],
                            f"{100 * r['late_fraction']:.2f}%") for r in rows), "rlrrrr")
