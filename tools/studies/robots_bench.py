"""`swarm bench robots --against COMMIT`: this tree's robot process beside COMMIT's, in one run.

One realtime run of this tree's router, world and leader, whose robots are half this
tree's processes and half COMMIT's (interleaved ids, the halves swapped each repeat): both
halves hear the same world through the same router on the same machine at the same
moment. Run-by-run alternation cannot give that on a machine whose speed drifts between
runs by more than the change being measured (docs/benchmarks.md). Each robot's CPU per
tick comes from /proc over a window after the run's first ticks; a row gives each half's
median, and the median over repeats of their ratio. COMMIT's robot must speak this tree's
wire protocol (a commit since γ is relayed in the sense message).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from swarm.keys import Keys
from swarm.messages import WorldState
from swarm.tools.run.children import free_port, stop, swarm_command, wait_for_port
from swarm.tools.run.children import spawn as spawn_logged
from swarm.tools.studies.procstat import cpu_s
from swarm.tools.studies.scaling import scaled_file
from swarm.transport import Drops, Latest, client_args, decoding_callback, open_session

# The window starts once the run is this many ticks in (every robot has joined).
WARM_TICKS = 30
# How long the run may take to reach WARM_TICKS (s).
START_S = 120.0


def _robot(tree: Path | None, robot: int, scenario: Path, endpoint: str, tree_main: str) -> list[str]:
    argv = ["robot", "--id", str(robot), "--scenario", str(scenario), "--connect", endpoint]
    return swarm_command(argv) if tree is None else [sys.executable, "-c", tree_main, str(tree), *argv]


def spawn(command: list[str], logs: Path, name: str) -> Any:
    """A process of the run, its output in logs/name.log (kept while the bench runs)."""
    return spawn_logged(command, log=logs / f"{name}.log")


def _until_tick(latest: Latest[WorldState], tick: int, timeout: float) -> WorldState:
    deadline = time.monotonic() + timeout
    while (state := latest.get()) is None or state.tick < tick:
        if time.monotonic() > deadline:
            raise RuntimeError(f"the run did not reach tick {tick} within {timeout:.0f} s")
        time.sleep(0.05)
    return state


def one_run(tree: Path, tree_main: str, scenario: Path, robots: int, seconds: float,
            baseline_even: bool, logs: Path) -> tuple[float, float]:
    """(this tree's median robot CPU ms/tick, the baseline's) of one run."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    procs = []
    try:
        procs.append(spawn(swarm_command(["router", "--listen", endpoint]), logs, "router"))
        if not wait_for_port(port, 20.0):
            raise RuntimeError("the router did not listen within 20 s")
        procs.append(spawn(swarm_command(["leader", str(scenario), "--connect", endpoint]), logs, "leader"))
        baseline = {i for i in range(robots) if (i % 2 == 0) == baseline_even}
        pids = {}
        for i in range(robots):
            proc = spawn(_robot(tree if i in baseline else None, i, scenario, endpoint, tree_main), logs, f"robot-{i}")
            procs.append(proc)
            pids[i] = proc.pid
        duration = str(WARM_TICKS / 10 + seconds + START_S)
        procs.append(spawn(swarm_command(["world", str(scenario), "--mode", "realtime", "--duration", duration,
                                          "--connect", endpoint]), logs, "world"))
        with open_session(client_args(endpoint)) as session:
            latest: Latest[WorldState] = Latest()
            session.declare_subscriber(Keys().state, decoding_callback(WorldState, Drops("bench"), latest.put))
            first = _until_tick(latest, WARM_TICKS, START_S)
            before = {i: cpu_s(pid) for i, pid in pids.items()}
            time.sleep(seconds)
            last = latest.get()
            after = {i: cpu_s(pid) for i, pid in pids.items()}
        assert last is not None
        ticks = max(1, last.tick - first.tick)
        ms = {i: 1e3 * (after[i] - before[i]) / ticks for i in pids}
        return (statistics.median(v for i, v in ms.items() if i not in baseline),
                statistics.median(v for i, v in ms.items() if i in baseline))
    finally:
        stop(procs)


def bench_robots(args: argparse.Namespace, tree: Path, tree_main: str, bar: Any) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="swarm-robots-") as tmp:
        for n in args.robots:
            scenario = scaled_file(args.scenario, n, Path(tmp) / f"scenario-{n}.toml")
            this: list[float] = []
            base: list[float] = []
            for k in range(args.repeats):
                bar.step(f"{n} robots, half {args.against}'s, repeat {k + 1} of {args.repeats}")
                t, b = one_run(tree, tree_main, scenario, n, args.seconds, k % 2 == 0, Path(tmp))
                this.append(round(t, 4))
                base.append(round(b, 4))
                bar.update()
            ratio = statistics.median(t / b for t, b in zip(this, base, strict=True))
            rows.append({"robots": n, "against": args.against,
                         "baseline_cpu_ms_per_tick": round(statistics.median(base), 3),
                         "cpu_ms_per_tick": round(statistics.median(this), 3), "ratio": round(ratio, 3),
                         "baseline_runs": base, "runs": this})
    return rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--against", metavar="COMMIT", required=True,
                   help="the commit whose robot process runs beside this tree's (a git worktree of it under "
                        "/tmp, made once)")
    p.add_argument("--robots", type=int, nargs="+", default=[20], metavar="N", help="robot counts (default 20)")
    p.add_argument("--seconds", type=float, default=20.0, metavar="S", help="each run's window (default 20)")
    p.add_argument("--repeats", type=int, default=4, metavar="R",
                   help="runs of each count, the halves swapped each run (default 4)")
    p.add_argument("--scenario", default="diamond", help="scenario file or built-in name (default: diamond)")
