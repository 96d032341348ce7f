"""`swarm bench runtime`: `swarm up` beside its floor, in the same run.

The floor (tools/studies/floor.py) is the runtime's topology on bare
zenoh: the same router (and its rate limits), keys, QoS, lease and message
sizes, with nothing of ours in the loop. Each row is measured the same way
for both: late commands and sense->command latency as the world counts
them, and from /proc, over a window of the run that leaves startup out,
CPU ms per tick of every process and their memory.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from swarm.keys import Keys
from swarm.messages import Command, Leader, now_ns
from swarm.tools.progress import BEAT_S, Progress
from swarm.tools.run.children import Children, free_port, read_pids, router_argv, started, swarm_command
from swarm.tools.run.up import observer_args
from swarm.tools.studies.procstat import cpu_s, pss_mb, rss_mb
from swarm.tools.studies.scaling import scaled, scaled_file
from swarm.transport import client_args, open_session
from swarm.world.model import WorldModel
from swarm.world.outbound import sense_messages, state_message
from swarm.world.scenario import load_scenario

FLOOR = "swarm.tools.studies.floor"
# Realtime CPU is counted from this long after the first tick to this long before the last.
WARMUP_S = 3.0
MARGIN_S = 3.0


def message_sizes(scenario: str, n: int) -> dict[str, int]:
    """Bytes of the scenario's own sense (median over robots), command and state at its first tick."""
    scaled_scenario = scaled(load_scenario(scenario), n)
    world = WorldModel(scaled_scenario)
    snapshot = world.snapshot()
    gamma = Leader(tick=0, time=0.0, q=np.zeros(2), p=np.zeros(2), stamp_ns=now_ns())   # relayed in each
    senses = sorted(len(m.pack()) for m in sense_messages(world, snapshot.detections, snapshot.ranges, leader=gamma))
    alive, zeros = np.ones(n, dtype=bool), np.zeros(n, dtype=np.uint32)
    return {"sense": senses[len(senses) // 2],
            "cmd": len(Command(robot=0, tick=0, velocity=np.zeros(2), sense_stamp_ns=now_ns(),
                               model=scaled_scenario.robots.model).pack()),
            "state": len(state_message(world, alive, late=zeros, losses=zeros).pack())}


def watch(options: argparse.Namespace, pids: dict[str, int], world: subprocess.Popen, window_s: float | None) -> dict:
    """Count the world's state messages (one per tick) from an observer session; from
    WARMUP_S after the first, for window_s: CPU ms per tick of every process, and
    their memory at the end. Empty if window_s is None or the run ends first."""
    arrivals: list[float] = []
    with open_session(options) as session:   # open_session's options of an observer of the run
        session.declare_subscriber(Keys().state, lambda _sample: arrivals.append(time.monotonic()))
        while not arrivals and world.poll() is None:
            time.sleep(0.05)
        if window_s is None or world.poll() is not None:
            return {}
        time.sleep(max(0.0, arrivals[0] + WARMUP_S - time.monotonic()))
        ticks0, cpu0 = len(arrivals), {name: cpu_s(pid) for name, pid in pids.items()}
        time.sleep(window_s)
        if world.poll() is not None:
            return {}
        ticks, cpu1 = len(arrivals) - ticks0, {name: cpu_s(pid) for name, pid in pids.items()}
    per_tick = {name: 1000 * (cpu1[name] - cpu0[name]) / max(ticks, 1) for name in pids}
    robots = [name for name in pids if name.startswith("robot-")]
    robot_cpu = [per_tick[name] for name in robots]
    robot_rss = [rss_mb(pids[name]) or 0.0 for name in robots]
    row = {"window_ticks": ticks,
           "robot_cpu_ms": round(statistics.median(robot_cpu), 3), "robot_cpu_ms_max": round(max(robot_cpu), 3),
           "robot_rss_mb": round(statistics.median(robot_rss), 1),
           "robot_pss_mb": round(statistics.median(pss_mb(pids[name]) or 0.0 for name in robots), 1)}
    for name in ("world", "router", "leader"):
        if name in pids:
            row[f"{name}_cpu_ms"] = round(per_tick[name], 3)
            row[f"{name}_rss_mb"] = round(rss_mb(pids[name]) or 0.0, 1)
    return row


def _runtime_row(report: dict) -> dict:
    runtime = report["runtime"]
    latency = runtime["sense_to_command"]
    return {"ticks_per_s": round(runtime["ticks_per_s"], 1),
            "late_fraction": runtime["late_commands"] / max(1, runtime["expected_commands"]),
            "p50_ms": round(latency.get("p50_ms", float("nan")), 2),
            "p99_ms": round(latency.get("p99_ms", float("nan")), 2)}


def _window(mode: str, duration: float) -> float | None:
    return duration - WARMUP_S - MARGIN_S if mode == "realtime" and duration > WARMUP_S + MARGIN_S + 1 else None


def run_up(scenario: str, mode: str, robots: int, duration: float, *extra: str) -> dict:
    """One `swarm up` run (extra: more of its arguments), measured as above."""
    with tempfile.TemporaryDirectory(prefix="swarm-bench-") as tmp:
        log_dir = Path(tmp)
        path = scaled_file(scenario, robots, log_dir / "scenario.toml")
        port = free_port()
        up = swarm_command(["up", str(path), "--mode", mode, "--duration", str(duration), "--port", str(port), *extra,
                            "--logs", str(log_dir), "--metrics", str(log_dir / "m.json")])
        with started(up, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) as proc:
            pids = read_pids(log_dir, proc, timeout=duration * 4 + 300)
            endpoint = f"{'tls' if '--secure' in extra else 'tcp'}/127.0.0.1:{port}"
            measured = watch(observer_args(log_dir, endpoint), pids, proc, _window(mode, duration)) if pids else {}
            _, err = proc.communicate(timeout=duration * 4 + 300)
        if proc.returncode != 0:
            raise RuntimeError(f"swarm up failed with {robots} robots: {err.strip()[-2000:]}")
        report = json.loads((log_dir / "m.json").read_text())
    return {"system": "swarm", "robots": robots, "mode": mode, **_runtime_row(report),
            "collisions": report["metrics"]["collisions"], **measured}


def run_floor(scenario: str, mode: str, robots: int, duration: float) -> dict:
    """The same run on bare zenoh (floor.py): router, floor world and robot processes."""
    sizes = message_sizes(scenario, robots)
    dt = load_scenario(scenario).world.dt
    with tempfile.TemporaryDirectory(prefix="swarm-floor-") as tmp:
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        lockstep = ["--lockstep"] if mode == "lockstep" else []
        # the router swarm up starts, with the same rules
        router = router_argv(listen=endpoint, realtime=mode == "realtime", dt=dt, robots=robots)
        with Children(Path(tmp)) as children:
            children.start_router(router, port)
            metrics = Path(tmp) / "m.json"
            world = children.start("world", ["world", "--robots", str(robots), "--ticks", str(round(duration / dt) + 1),
                                             "--dt", str(dt), "--connect", endpoint, "--metrics", str(metrics),
                                             "--sense-bytes", str(sizes["sense"]), "--cmd-bytes", str(sizes["cmd"]),
                                             "--state-bytes", str(sizes["state"]), *lockstep], module=FLOOR)
            for i in range(robots):
                children.start(f"robot-{i}", ["robot", "--id", str(i), "--connect", endpoint,
                                              "--cmd-bytes", str(sizes["cmd"]), *lockstep], module=FLOOR)
            pids = {name: proc.pid for name, proc in children.procs.items()}
            measured = watch(client_args(endpoint), pids, world, _window(mode, duration))
            world.wait(timeout=duration * 4 + 300)
            if world.returncode != 0:
                raise RuntimeError(f"the floor's world failed with {robots} robots: {children.tail('world')}")
            report = json.loads(metrics.read_text())
    return {"system": "floor", "robots": robots, "mode": mode, **_runtime_row(report), **measured, "sizes": sizes}


MEDIAN_KEYS = ("ticks_per_s", "late_fraction", "p50_ms", "p99_ms", "robot_cpu_ms", "robot_cpu_ms_max", "world_cpu_ms",
               "router_cpu_ms", "leader_cpu_ms", "robot_rss_mb", "robot_pss_mb", "world_rss_mb", "router_rss_mb")


def median_row(runs: list[dict]) -> dict:
    """Medians over repeats of every measured quantity, and each run's late fraction."""
    row = {k: runs[0][k] for k in ("system", "robots", "mode")}
    for key in MEDIAN_KEYS:
        values = [r[key] for r in runs if r.get(key) is not None]
        if values:
            row[key] = statistics.median(values)
    row["late_fractions"] = [r["late_fraction"] for r in runs]
    row["runs"] = len(runs)
    return row


def bench_runtime(args: argparse.Namespace) -> list[dict]:
    """Lockstep at the scenario's own N, then realtime at each N: `swarm up` and its
    floor alternated, --repeats times, so the machine's drift hits both alike."""
    n0 = load_scenario(args.scenario).robots.count
    cases = [("lockstep", n0, args.lockstep_duration)] + [("realtime", n, args.duration)
                                                          for n in args.robots or [20, 50, 100, 150, 200]]
    rows = []
    bar = Progress(len(cases) * args.repeats * 2, "run", "bench runtime", beat=BEAT_S)
    for mode, n, duration in cases:
        runs: dict[str, list[dict]] = {"swarm": [], "floor": []}
        for k in range(args.repeats):
            for system, run in (("floor", run_floor), ("swarm", run_up)):
                bar.step(f"{n} robots, {mode}, {duration:g} s, {system}, repeat {k + 1} of {args.repeats}")
                runs[system].append(run(args.scenario, mode, n, duration))
                bar.update()
        rows += [median_row(runs["floor"]), median_row(runs["swarm"])]
        if args.raw:
            with open(args.raw, "a") as f:
                for r in runs["floor"] + runs["swarm"]:
                    f.write(json.dumps(r) + "\n")
    bar.close()
    return rows
