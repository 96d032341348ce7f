"""`swarm bench NAME`: the benchmarks quoted in docs/benchmarks.md.

Each benchmark runs the fast path and its baseline side by side in the same
run and reports medians over repeats and their ratio, since absolute times on
a shared 2-core machine are noisy. Each is a subcommand with only its own
flags (BENCHES: its arguments and its function); the processes of the runs
it measures are started by tools/run/children.py.

While it runs, a bench says each of its runs on stderr as it begins (what it
runs, n of m done, elapsed, time left: tools/progress.py) and again every
BEAT_S while it lasts; its result is
written once, at the end, on stdout: a table, or with --json one JSON
document and nothing else.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarm.keys import Keys
from swarm.tools import markdown
from swarm.tools.progress import BEAT_S, Progress
from swarm.tools.run.children import Children, free_port, read_pids, router_argv, started, swarm_command
from swarm.tools.studies import study_bench
from swarm.tools.studies.flood import put_for
from swarm.tools.studies.procstat import cpu_s, rss_mb
from swarm.tools.studies.runtime_bench import bench_runtime, run_up
from swarm.tools.studies.scaling import scaled
from swarm.world.engine import Engine
from swarm.world.engine_loop import step_loop
from swarm.world.model import WorldModel
from swarm.world.scenario import Scenario, load_scenario

if TYPE_CHECKING:  # the benches import these inside, where they use them; the annotations need them here
    import zenoh

    from swarm.messages import WorldState
    from swarm.transport import Latest
    from swarm.world.lidar import LidarWorld


def add_arguments(parser: argparse.ArgumentParser) -> None:
    benches = parser.add_subparsers(dest="name", required=True, metavar="BENCH")
    for name, (add, run_bench) in BENCHES.items():
        summary = (run_bench.__doc__ or "").split("\n\n")[0].replace("\n", " ")
        sub = benches.add_parser(name, help=summary, description=summary)
        add(sub)
        sub.add_argument("--json", action="store_true",
                         help="print the result as one JSON document instead of a table (progress stays on stderr)")
        sub.set_defaults(bench=run_bench)


def progress(name: str, total: int, unit: str = "run") -> Progress:
    """The progress of `swarm bench NAME` on stderr: total units, each said as it begins (step())
    and again every BEAT_S while it runs."""
    return Progress(total, unit, f"bench {name}", beat=BEAT_S)


def _scenario(p: argparse.ArgumentParser, default: str = "diamond") -> None:
    p.add_argument("--scenario", default=default, help=f"scenario file or built-in name (default: {default})")


def _repeats(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repeats", type=int, default=5, metavar="R", help="runs of each case (default 5)")


def _robot_counts(p: argparse.ArgumentParser, default: list[int]) -> None:
    p.add_argument("--robots", type=int, nargs="+", default=default, metavar="N",
                   help=f"robot counts (default {' '.join(map(str, default))})")


def _robots(p: argparse.ArgumentParser, default: int = 20) -> None:
    p.add_argument("--robots", type=int, default=default, metavar="N", help=f"robots (default {default})")


def _duration(p: argparse.ArgumentParser, default: float = 30.0) -> None:
    p.add_argument("--duration", type=float, default=default, metavar="S",
                   help=f"simulated seconds per run (default {default:g})")


def _rate(fn: Callable[[int], object], min_seconds: float) -> float:
    """Steps per second of fn(steps) -> None, growing steps until it runs min_seconds."""
    steps = 1
    while True:
        start = time.perf_counter()
        fn(steps)
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return steps / elapsed
        steps *= 2 if elapsed < min_seconds / 4 else 1
        steps = max(steps, int(steps * min_seconds / max(elapsed, 1e-9)))


def _engine_steps(sim: Engine, steps: int) -> None:
    for _ in range(steps):
        sim.step()


def _loop_steps(scenario: Scenario, q_loop: list[tuple[float, float]], p_loop: list[tuple[float, float]],
                sim: Engine, steps: int) -> None:
    """steps of the per-robot loop twin from (q_loop, p_loop), at the engine's current time."""
    for _ in range(steps):
        step_loop(scenario, q_loop, p_loop, sim.world.time)


def _scan_steps(lidar: LidarWorld, world: WorldModel, steps: int) -> None:
    for _ in range(steps):
        lidar.scan(world.q, world.headings, 0)


def bench_engine(args: argparse.Namespace) -> list[dict]:
    base = load_scenario(args.scenario)
    rows = []
    bar = progress("engine", len(args.robots) * args.repeats, "repeat")
    for n in args.robots:
        scenario = scaled(base, n)
        sim = Engine(scenario)
        for _ in range(50):  # leave the initial transient out of the timing
            sim.step()
        # (x, y) pairs of the array's own float64 scalars, as the twin's inputs always were
        q_loop, p_loop = [(x[0], x[1]) for x in sim.world.q], [(x[0], x[1]) for x in sim.p]
        engine = partial(_engine_steps, sim)
        loop = partial(_loop_steps, scenario, q_loop, p_loop, sim)
        engine_rates: list[float] = []
        loop_rates: list[float] = []
        for k in range(args.repeats):
            bar.step(f"{n} robots: engine and loop twin, repeat {k + 1} of {args.repeats}")
            engine_rates.append(_rate(engine, 0.5))
            loop_rates.append(_rate(loop, 0.5))
            bar.update()
        e, l = statistics.median(engine_rates), statistics.median(loop_rates)
        rows.append({"robots": n, "engine_steps_per_s": round(e, 1), "loop_steps_per_s": round(l, 2),
                     "speedup": round(e / l, 1)})
    bar.close()
    return rows


def bench_soak(args: argparse.Namespace) -> dict:
    """An open-ended realtime `swarm up` for --minutes, the RSS of every process sampled
    every --interval s: each role's RSS after the first minute against its last."""
    with tempfile.TemporaryDirectory(prefix="swarm-soak-") as tmp:
        log_dir = Path(tmp)
        robots = args.robots
        up = swarm_command(["up", args.scenario, "--robots", str(robots), "--mode", "realtime", "--duration", "inf",
                            "--logs", str(log_dir), "--metrics", str(log_dir / "m.json")])
        with started(up, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) as proc:
            pids = read_pids(log_dir, proc)
            if not pids:
                raise RuntimeError(f"swarm up failed: {proc.communicate()[1].strip()[-2000:]}")
            samples: list[tuple[float, dict[str, float | None]]] = []
            start = time.monotonic()
            with progress("soak", max(1, math.ceil(args.minutes * 60 / args.interval)), "sample") as bar:
                while time.monotonic() - start < args.minutes * 60 and proc.poll() is None:
                    bar.step(f"{robots} robots, every process's RSS at {time.monotonic() - start:.0f} s")
                    samples.append((time.monotonic() - start, {name: rss_mb(pid) for name, pid in pids.items()}))
                    bar.update()
                    time.sleep(args.interval)
            proc.send_signal(signal.SIGTERM)   # an open-ended run finishes on it, with its metrics
            _, err = proc.communicate(timeout=60)
        if proc.returncode != 0:
            raise RuntimeError(f"swarm up failed: {err.strip()[-2000:]}")
        runtime = json.loads((log_dir / "m.json").read_text())["runtime"]
    settled = next((rss for t, rss in samples if t >= 60.0), samples[0][1])
    last = samples[-1][1]
    growth = {name: round(last_mb - settled_mb, 2) for name in pids
              if (last_mb := last.get(name)) is not None and (settled_mb := settled.get(name)) is not None}
    robots_growth = [g for name, g in growth.items() if name.startswith("robot-")]
    return {"minutes": round(samples[-1][0] / 60, 1), "robots": robots, "samples": len(samples),
            "rss_mb_after_1_min": {k: v for k, v in settled.items() if not k.startswith("robot-")},
            "rss_mb_last": {k: v for k, v in last.items() if not k.startswith("robot-")},
            "growth_mb": {k: v for k, v in growth.items() if not k.startswith("robot-")},
            "robot_growth_mb_max": max(robots_growth) if robots_growth else None,
            "robot_rss_mb_last_max": max(v for k, v in last.items() if k.startswith("robot-") and v),
            "late_fraction": runtime["late_commands"] / max(1, runtime["expected_commands"]),
            "ticks_per_s": round(runtime["ticks_per_s"], 2), "skipped_ticks": runtime["skipped_ticks"]}


@contextmanager
def watched_up(scenario: str, robots: int, seconds: float, prefix: str, *extra: str,
               mode: str = "realtime") -> Iterator[tuple[dict[str, int], zenoh.Session, Latest[WorldState]]]:
    """A `swarm up` (realtime for `seconds` of simulated time; lockstep open-ended, ended
    by SIGTERM on the way out, since its ticks have no wall period) and an observer
    session on its state: yields (pids, session, the latest state); waits for the run
    at the end, and kills it if it hangs."""
    from swarm.messages import WorldState
    from swarm.tools.run.up import observer_args
    from swarm.transport import Drops, Latest, decoding_callback, open_session
    with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
        log_dir = Path(tmp)
        port = free_port()
        duration = str(seconds) if mode == "realtime" else "inf"
        up = swarm_command(["up", scenario, "--robots", str(robots), "--mode", mode, "--duration", duration,
                            "--port", str(port), "--logs", str(log_dir), *extra])
        with started(up, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) as proc:
            pids = read_pids(log_dir, proc)
            if not pids:
                raise RuntimeError(f"swarm up failed: {proc.communicate()[1].strip()[-2000:]}")
            with open_session(observer_args(log_dir, f"tcp/127.0.0.1:{port}")) as session:
                latest: Latest[WorldState] = Latest()
                session.declare_subscriber(Keys().state, decoding_callback(WorldState, Drops("bench"), latest.put))
                yield pids, session, latest
            if mode != "realtime":
                proc.send_signal(signal.SIGTERM)   # an open-ended run finishes on it
            proc.communicate(timeout=120)


def _until_tick(latest: Latest[WorldState], tick: int) -> WorldState:
    """The first state of at least `tick` that latest holds, once it holds one."""
    while (state := latest.get()) is None or state.tick < tick:
        time.sleep(0.05)
    return state


def _newest(latest: Latest[WorldState]) -> WorldState:
    state = latest.get()
    assert state is not None  # read only after _until_tick saw a state, and Latest never goes back to None
    return state


def flood_run(scenario: str, robots: int, flood: bool, seconds: float) -> dict:
    """One realtime `swarm up`; after 5 s, for `seconds`: the world's CPU per tick and the
    late fraction of every robot but 2, with or without robot 2's key flooded."""
    import zenoh

    from swarm.messages import Command
    with watched_up(scenario, robots, seconds + 15, "swarm-flood-") as (pids, session, latest):
        _until_tick(latest, 50)
        publisher = session.declare_publisher(Keys().cmd(2), congestion_control=zenoh.CongestionControl.BLOCK)
        payload = Command(robot=2, tick=0, velocity=np.zeros(2)).pack()
        first, cpu0, start = _until_tick(latest, 50), cpu_s(pids["world"]), time.monotonic()
        sent = put_for(publisher, payload, seconds, flood)
        last, cpu1, elapsed = _newest(latest), cpu_s(pids["world"]), time.monotonic() - start
    others = np.arange(robots) != 2
    ticks = last.tick - first.tick
    assert last.late is not None and first.late is not None  # WorldState.__post_init__ fills absent counts
    late = int((last.late.astype(np.int64) - first.late)[others].sum())
    return {"flood": flood, "robots": robots, "seconds": round(elapsed, 1), "sent_per_s": round(sent / elapsed),
            "ticks": ticks, "world_cpu_ms_per_tick": round(1000 * (cpu1 - cpu0) / max(ticks, 1), 2),
            "others_late_fraction": late / max(1, ticks * int(others.sum()))}


def bench_flood(args: argparse.Namespace) -> list[dict]:
    """The cost of a flood from one robot: the same run without and with it, alternated."""
    n = args.robots
    rows = []
    with progress("flood", 2 * args.repeats) as bar:
        for k in range(args.repeats):
            for flood in (False, True):
                bar.step(f"{n} robots, {'a' if flood else 'no'} flood on robot 2's key, repeat {k + 1} of "
                         f"{args.repeats}")
                rows.append(flood_run(args.scenario, n, flood, args.duration))
                bar.update()
    return rows


VIEW_CASES = ("none", "idle", "watched")


def view_run(scenario: str, robots: int, case: str, seconds: float) -> dict:
    """One realtime `swarm up`; from tick 50, for `seconds`: the world's and the view's CPU
    per tick and every robot's late fraction. case: "none" (no view), "idle" (`--view`,
    no client), "watched" (`--view` and a Foxglove WebSocket client subscribed to every channel)."""
    import threading
    watched: dict = {}
    view_port = free_port()
    view = ["--view", str(view_port)] if case != "none" else []
    with watched_up(scenario, robots, seconds + 20, "swarm-view-", *view) as (pids, _, latest):
        _until_tick(latest, 30)
        if case == "watched":
            from swarm.tools.studies.foxglove_client import watch

            def client() -> None:
                watched["seen"] = watch(f"ws://127.0.0.1:{view_port}", seconds + 5.0)
            thread = threading.Thread(target=client, daemon=True)
            thread.start()
        first, start = _until_tick(latest, 50), time.monotonic()
        cpu0 = {name: cpu_s(pids[name]) for name in ("world", "viewer") if name in pids}
        time.sleep(seconds)
        last, elapsed = _newest(latest), time.monotonic() - start
        cpu1 = {name: cpu_s(pids[name]) for name in cpu0}
        if case == "watched":
            thread.join(timeout=30)
    ticks = max(last.tick - first.tick, 1)
    assert last.late is not None and first.late is not None  # WorldState.__post_init__ fills absent counts
    late = int((last.late.astype(np.int64) - first.late).sum())
    seen = watched.get("seen")
    return {"case": case, "robots": robots, "seconds": round(elapsed, 1), "ticks": ticks,
            "world_cpu_ms_per_tick": round(1000 * (cpu1["world"] - cpu0["world"]) / ticks, 2),
            "view_cpu_ms_per_tick": round(1000 * (cpu1["viewer"] - cpu0["viewer"]) / ticks, 2)
            if "viewer" in cpu0 else None,
            "late_fraction": late / (ticks * robots),
            "scenes_per_s": round(seen.counts.get("/swarm/scene", 0) / seen.window_s, 1) if seen else None,
            "scans_per_s": round(sum(c for t, c in seen.counts.items() if t.endswith("/scan")) / seen.window_s, 1)
            if seen else None}


def bench_view(args: argparse.Namespace) -> list[dict]:
    """The cost of a live view: the same run without a view, with an idle one and with a
    connected client, in turn, `--repeats` times."""
    n = args.robots
    rows = []
    with progress("view", len(VIEW_CASES) * args.repeats) as bar:
        for k in range(args.repeats):
            for case in VIEW_CASES:
                bar.step(f"{n} robots, view: {case}, repeat {k + 1} of {args.repeats}")
                rows.append(view_run(args.scenario, n, case, args.duration))
                bar.update()
    return rows


def bench_spawn(args: argparse.Namespace) -> list[dict]:
    """Placement time of N robots (grid) against the all-pairs twin (up to N = 4000, it is
    quadratic), and the engine's steps/s once placed, at the density of the scenario's box."""
    from swarm.world.obstacles import ObstacleArrays
    from swarm.world.spawn import spawn_positions
    from swarm.world.spawn_loop import spawn_twin
    base = load_scenario(args.scenario)
    rows = []
    bar = progress("spawn", len(args.robots), "size")
    for n in args.robots:
        bar.step(f"placing {n} robots, the twin's too" if n <= 4000 else f"placing {n} robots")
        scenario = scaled(base, n)
        obstacles = ObstacleArrays.from_scenario(scenario.obstacles)
        start = time.perf_counter()
        spawn_positions(scenario, obstacles, np.random.default_rng(0))
        grid_s = time.perf_counter() - start
        twin_s: float | None = None
        if n <= 4000:
            start = time.perf_counter()
            spawn_twin(scenario, obstacles, np.random.default_rng(0))
            twin_s = time.perf_counter() - start
        steps = _rate(partial(_engine_steps, Engine(scenario)), 1.0)
        rows.append({"robots": n, "placement_s": round(grid_s, 3),
                     "twin_placement_s": round(twin_s, 3) if twin_s is not None else None,
                     "steps_per_s": round(steps, 1)})
        bar.update()
    bar.close()
    return rows


def bench_tls(args: argparse.Namespace) -> list[dict]:
    """The cost of encryption: `swarm up --secure` (mutual TLS, per-process ACL) against
    plain TCP, runs interleaved so that the machine's drift hits both alike."""
    rows = []
    bar = progress("tls", len(args.robots) * 2 * args.repeats * 2)
    for n in args.robots:
        for mode in ("lockstep", "realtime"):
            runs: dict[str, list[dict]] = {"tcp": [], "tls": []}
            for k in range(args.repeats):
                for link, extra in (("tcp", ()), ("tls", ("--secure",))):
                    bar.step(f"{n} robots, {mode}, {link}, repeat {k + 1} of {args.repeats}")
                    runs[link].append(run_up(args.scenario, mode, n, args.duration, *extra))
                    bar.update()
            for link, done in runs.items():
                rows.append({"robots": n, "mode": mode, "link": link,
                             "ticks_per_s": statistics.median(r["ticks_per_s"] for r in done),
                             "late_fraction": statistics.median(r["late_fraction"] for r in done),
                             "p50_ms": statistics.median(r["p50_ms"] for r in done),
                             "p99_ms": statistics.median(r["p99_ms"] for r in done),
                             "runs": len(done)})
    bar.close()
    return rows


# What 100 robots at 10 Hz with 1000-beam scans need the recorder to keep up
# with: a sense (1000 float32 ranges, ~4 KB) and a command per robot per tick.
NEED_MESSAGES_PER_S = 100 * 10 * 2
SCAN_BYTES = 1000 * 4


def bench_recorder(args: argparse.Namespace) -> list[dict]:
    """Messages/s that `swarm record` writes without loss, against the bare MCAP writer."""
    import msgpack

    from swarm.tools.record.mcap_file import RecordingWriter, read_recording
    from swarm.transport import client_args, open_session

    count = 20000
    payloads = [msgpack.packb({"v": 1, "type": "sense", "stamp_ns": time.time_ns(), "robot": k % 100,
                               "seq": k, "ranges": bytes(SCAN_BYTES)}) for k in range(count)]
    names = Keys()
    keys = [names.sense(k % 100) for k in range(count)]
    rows = []
    bar = progress("recorder", 1 + args.repeats)
    with tempfile.TemporaryDirectory(prefix="swarm-bench-") as tmp:
        # baseline: the MCAP writer alone, in this process
        bar.step(f"{count} messages into the MCAP writer alone")
        start = time.perf_counter()
        writer = RecordingWriter(Path(tmp) / "direct.mcap", {"scenario": ""})
        for key, payload in zip(keys, payloads, strict=False):
            writer.add(key, payload, time.time_ns())
        writer.close()
        rows.append({"path": "MCAP writer alone", "messages_per_s": round(count / (time.perf_counter() - start))})
        bar.update()
        for attempt in range(args.repeats):
            bar.step(f"{count} messages through a router into swarm record, repeat {attempt + 1} of {args.repeats}")
            port = free_port()
            endpoint = f"tcp/127.0.0.1:{port}"
            out = Path(tmp) / f"rec{attempt}.mcap"
            with Children(Path(tmp)) as children:
                children.start_router(router_argv(listen=endpoint), port)
                children.start("recorder", ["record", "--out", str(out), "--connect", endpoint])
                with open_session(client_args(endpoint)) as session:
                    import zenoh
                    deadline = time.monotonic() + 30
                    while not list(session.liveliness().get(names.alive("recorder", "*"))) \
                            and time.monotonic() < deadline:
                        time.sleep(0.1)
                    pubs = {key: session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                            for key in dict.fromkeys(keys)}
                    start = time.perf_counter()
                    for key, payload in zip(keys, payloads, strict=False):
                        pubs[key].put(payload)
                    sent_s = time.perf_counter() - start
                    time.sleep(2.0)
            messages = read_recording(out).messages
            span = (messages[-1].log_time - messages[0].log_time) / 1e9 if len(messages) > 1 else float("nan")
            rows.append({"path": "publisher -> router -> swarm record", "sent": count, "recorded": len(messages),
                         "lost": count - len(messages), "messages_per_s": round(len(messages) / max(span, sent_s)),
                         "need_per_s": NEED_MESSAGES_PER_S})
            bar.update()
    bar.close()
    return rows


def bench_raycast(args: argparse.Namespace) -> list[dict]:
    """Rays/s of the world's raycaster (culling included) against the per-ray loop twin."""
    from swarm.world.raycast import Shapes
    from swarm.world.raycast_loop import cast_loop

    base = load_scenario("diamond_lidar")
    rows = []
    bar = progress("raycast", len(args.robots), "size")
    for n in args.robots:
        bar.step(f"{n} robots: raycaster and per-ray loop twin" + (", ir-sim" if args.irsim_python else ""))
        scenario = scaled(base, n)
        world = WorldModel(scenario)
        lidar = world.lidar
        assert lidar is not None  # diamond_lidar senses with a lidar, so its world model has one
        beams = scenario.sensing.beams
        rate = statistics.median(_rate(partial(_scan_steps, lidar, world), 0.5) for _ in range(args.repeats))
        # the twin casts every beam against every shape: time it on 2 robots only
        shapes = Shapes(disk_center=np.concatenate([world.q, lidar.circle_center]),
                        disk_radius=np.concatenate([np.full(n, scenario.robots.radius), lidar.circle_radius]),
                        seg_a=lidar.seg_a, seg_b=lidar.seg_b)
        start = time.perf_counter()
        cast_loop(world.q[:2], world.headings[:2], lidar.scanner, shapes, [0, 1])
        loop_rays = 2 * beams / (time.perf_counter() - start)
        row = {"robots": n, "beams": beams, "rays_per_s": round(rate * n * beams),
               "loop_rays_per_s": round(loop_rays), "speedup": round(rate * n * beams / loop_rays, 1),
               "tick_ms": round(1000 / rate, 2)}
        if args.irsim_python:
            script = Path(__file__).with_name("irsim_lidar.py")
            done = subprocess.run([args.irsim_python, str(script), str(n), "3" if n <= 20 else "1"],
                                  capture_output=True, text=True, timeout=1800)
            if done.returncode == 0:
                irsim = json.loads(done.stdout.strip().splitlines()[-1])["lidar_rays_per_s"]
                row["irsim_rays_per_s"] = round(irsim) if irsim else None
            else:
                row["irsim_rays_per_s"] = f"failed: {done.stderr.strip().splitlines()[-1:]}"
        rows.append(row)
        bar.update()
    bar.close()
    return rows


def _report(args: argparse.Namespace, rows: list[dict], head: tuple[str, ...], align: str,
            cells: Callable[[dict], tuple]) -> int:
    """Rows as JSON (--json) or as the markdown table docs/benchmarks.md quotes."""
    print(json.dumps(rows) if args.json else markdown.table(head, (cells(r) for r in rows), align))
    return 0


RUNTIME_HEAD = ("robots", "mode", "system", "ticks/s", "late commands (median)", "sense->cmd p50", "p99",
                "robot CPU ms/tick", "world", "router", "leader", "robot RSS", "runs: late")


def runtime_cells(r: dict) -> tuple:
    def ms(key: str) -> str:
        return "" if r.get(key) is None else f"{r[key]:.2f}"
    return (r["robots"], r["mode"], r["system"], f"{r['ticks_per_s']:.1f}", f"{100 * r['late_fraction']:.2f}%",
            f"{r['p50_ms']:.2f} ms", f"{r['p99_ms']:.2f} ms", ms("robot_cpu_ms"), ms("world_cpu_ms"),
            ms("router_cpu_ms"), ms("leader_cpu_ms"),
            "" if r.get("robot_rss_mb") is None else f"{r['robot_rss_mb']:.1f} MB",
            ", ".join(f"{100 * x:.1f}%" for x in r["late_fractions"]))


def run(args: argparse.Namespace) -> int:
    return args.bench(args)


# Run a tree's `swarm` from its sources whatever its layout: this one maps swarm.world to world/ and
# swarm.tools to tools/ ([tool.setuptools.package-dir]); an older one has world and tools beside swarm.
_TREE_MAIN = """import importlib.util, runpy, sys, tomllib
tree = sys.argv.pop(1)
sys.path.insert(0, tree)
dirs = tomllib.load(open(tree + '/pyproject.toml', 'rb'))['tool']['setuptools'].get('package-dir', {})
for name, folder in sorted(dirs.items()):
    if '.' in name:
        spec = importlib.util.spec_from_file_location(name, f'{tree}/{folder}/__init__.py',
                                                      submodule_search_locations=[f'{tree}/{folder}'])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
sys.argv[0] = 'swarm'
runpy.run_module('swarm.cli', run_name='__main__')
"""


def baseline_tree(commit: str) -> Path:
    """A git worktree of commit under /tmp (made once, reused), to run its engine beside this one's."""
    repo = Path(__file__).resolve().parents[2]
    sha = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", "--end-of-options",
                          f"{commit}^{{commit}}"],
                         capture_output=True, text=True, check=True).stdout.strip()
    tree = Path(tempfile.gettempdir()) / f"swarm-bench-{sha[:12]}"
    if not (tree / "pyproject.toml").exists():
        subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", str(tree), sha],
                       capture_output=True, text=True, check=True)
    return tree


def _engine_rate(tree: Path | None, n: int, scenario: str) -> float:
    """One `swarm bench engine --robots n --repeats 1` in a fresh interpreter: this tree's
    (tree None) or a baseline worktree's; its engine steps/s."""
    argv = ["bench", "engine", "--robots", str(n), "--repeats", "1", "--json"]
    if scenario != "diamond":
        argv += ["--scenario", str(Path(scenario).resolve()) if Path(scenario).exists() else scenario]
    command = ([sys.executable, "-c", _TREE_MAIN, str(tree), *argv] if tree is not None
               else [sys.executable, "-m", "swarm.cli", *argv])
    out = subprocess.run(command, cwd=tree or tempfile.gettempdir(), capture_output=True, text=True, check=True)
    return float(json.loads(out.stdout.splitlines()[-1])[0]["engine_steps_per_s"])


def bench_engine_against(args: argparse.Namespace) -> list[dict]:
    """This engine's steps/s beside a pinned commit's, alternating run by run, medians of --repeats."""
    tree = baseline_tree(args.against)
    rows = []
    bar = progress("engine", len(args.robots) * args.repeats * 2)
    for n in args.robots:
        base: list[float] = []
        this: list[float] = []
        for k in range(args.repeats):
            # ABBA: whichever runs second in a pair is not always the same one
            for which in ((tree, None) if k % 2 == 0 else (None, tree)):
                bar.step(f"{n} robots, {args.against if which is tree else 'this tree'}'s engine, "
                         f"repeat {k + 1} of {args.repeats}")
                (base if which is tree else this).append(_engine_rate(which, n, args.scenario))
                bar.update()
        b, t = statistics.median(base), statistics.median(this)
        rows.append({"robots": n, "against": args.against, "baseline_steps_per_s": round(b, 1),
                     "steps_per_s": round(t, 1), "ratio": round(t / b, 2), "baseline_runs": base, "runs": this})
    bar.close()
    return rows


def _engine_args(p: argparse.ArgumentParser) -> None:
    _robot_counts(p, [20, 100, 1000])
    _repeats(p)
    _scenario(p)
    p.add_argument("--against", metavar="COMMIT",
                   help="time this engine beside COMMIT's instead (a git worktree of it under /tmp, made "
                        "once), alternating, each run in its own interpreter; e.g. 762d4fd")


def run_engine(args: argparse.Namespace) -> int:
    """Engine steps/s against the per-robot loop twin, or against a pinned commit's engine (--against)."""
    if args.against:
        against = bench_engine_against(args)
        return _report(args, against, ("robots", f"{args.against} steps/s", "this steps/s", "this / baseline",
                                       f"{args.against} runs", "this runs"), "rrrrll",
                       lambda r: (r["robots"], r["baseline_steps_per_s"], r["steps_per_s"], f"{r['ratio']}x",
                                  ", ".join(f"{x:.0f}" for x in r["baseline_runs"]),
                                  ", ".join(f"{x:.0f}" for x in r["runs"])))
    rows = bench_engine(args)
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"engine vs per-robot loop twin, {args.scenario}, median of {args.repeats}")
    print(markdown.table(("robots", "engine steps/s", "loop twin steps/s", "speed-up"),
                ((r["robots"], r["engine_steps_per_s"], r["loop_steps_per_s"], f"{r['speedup']}x") for r in rows),
                "rrrr"))
    return 0


def _runtime_args(p: argparse.ArgumentParser) -> None:
    _robot_counts(p, [20, 50, 100, 150, 200])
    p.add_argument("--duration", type=float, default=30.0, metavar="S",
                   help="simulated seconds of each realtime run (default 30)")
    p.add_argument("--lockstep-duration", type=float, default=120.0, metavar="S",
                   help="simulated seconds of the lockstep runs (default 120)")
    p.add_argument("--raw", metavar="FILE.jsonl", help="append every run's row to this file")
    _repeats(p)
    _scenario(p)


def run_runtime(args: argparse.Namespace) -> int:
    """`swarm up` beside a bare-zenoh floor of the same topology, alternated: lockstep at the
    scenario's N, realtime at each --robots N."""
    return _report(args, bench_runtime(args), RUNTIME_HEAD, "rllrrrrrrrrrl", runtime_cells)


def run_recorder(args: argparse.Namespace) -> int:
    """Messages/s that `swarm record` writes without loss, against the bare MCAP writer."""
    return _report(args, bench_recorder(args), ("path", "sent", "recorded", "lost", "messages/s", "needed/s"),
                   "lrrrrr", lambda r: (r["path"], r.get("sent", ""), r.get("recorded", ""), r.get("lost", ""),
                                        f"{r['messages_per_s']:,}", f"{r['need_per_s']:,}" if "need_per_s" in r
                                        else ""))


def _raycast_args(p: argparse.ArgumentParser) -> None:
    _robot_counts(p, [20, 100, 500])
    _repeats(p)
    p.add_argument("--irsim-python", metavar="PY",
                   help="also time ir-sim's Lidar2D on the same scene with this Python "
                        "(one that has `pip install ir-sim`)")


def run_raycast(args: argparse.Namespace) -> int:
    """Rays/s of the world's raycaster against the per-ray loop twin (and ir-sim's Lidar2D)."""
    return _report(args, bench_raycast(args), ("robots", "beams", "raycaster rays/s", "per-ray loop rays/s",
                                               "speed-up", "one scan of every robot", "ir-sim Lidar2D rays/s"),
                   "rrrrrrr", lambda r: (r["robots"], r["beams"], f"{r['rays_per_s']:,}", f"{r['loop_rays_per_s']:,}",
                                         f"{r['speedup']}x", f"{r['tick_ms']} ms",
                                         r.get("irsim_rays_per_s", "not run")))


def _run_args(p: argparse.ArgumentParser) -> None:
    """A bench of realtime `swarm up` runs of one size."""
    _robots(p)
    _duration(p)
    _repeats(p)
    _scenario(p)


def _flood_args(p: argparse.ArgumentParser) -> None:
    _run_args(p)
    p.add_argument("--secure", action="store_true",
                   help="robot 2's own certificate floods its hello key under `swarm up --secure`")


def run_flood(args: argparse.Namespace) -> int:
    """World CPU per tick and the others' late commands without and with a flood on robot 2's key."""
    if args.secure:
        from swarm.tools.studies import flood
        rows = flood.bench_hello_flood(args.scenario, args.robots, args.duration, args.repeats)
        return _report(args, rows, flood.HEAD, "lrlrrrrlrr", flood.cells)
    return _report(args, bench_flood(args), ("robots", "flood on robot 2's key", "messages/s", "ticks",
                                             "world CPU ms/tick", "others' late commands"), "rlrrrr",
                   lambda r: (r["robots"], "yes" if r["flood"] else "no", r["sent_per_s"], r["ticks"],
                              r["world_cpu_ms_per_tick"], f"{100 * r['others_late_fraction']:.2f}%"))


def _spawn_args(p: argparse.ArgumentParser) -> None:
    _robot_counts(p, [1000, 4000, 16000])
    _scenario(p)


def run_spawn(args: argparse.Namespace) -> int:
    """Spawn placement time against the all-pairs twin, and the engine's steps/s once placed."""
    return _report(args, bench_spawn(args), ("robots", "placement (grid)", "all-pairs twin", "engine steps/s"),
                   "rrrr", lambda r: (r["robots"], f"{r['placement_s']} s", "not run" if r["twin_placement_s"]
                                      is None else f"{r['twin_placement_s']} s", r["steps_per_s"]))


def _tls_args(p: argparse.ArgumentParser) -> None:
    _robot_counts(p, [20])
    _duration(p)
    _repeats(p)
    _scenario(p)


def run_tls(args: argparse.Namespace) -> int:
    """Lockstep ticks/s and realtime late commands over mutual TLS against plain TCP, interleaved."""
    return _report(args, bench_tls(args), ("robots", "mode", "link", "ticks/s", "late commands",
                                           "sense->cmd p50", "p99", "runs"), "rllrrrrr",
                   lambda r: (r["robots"], r["mode"], r["link"], f"{r['ticks_per_s']:.1f}",
                              f"{100 * r['late_fraction']:.2f}%", f"{r['p50_ms']:.2f} ms", f"{r['p99_ms']:.2f} ms",
                              r["runs"]))


def run_view(args: argparse.Namespace) -> int:
    """World CPU per tick and late commands with no view, an idle view and a watched one."""
    return _report(args, bench_view(args), ("robots", "view", "ticks", "world CPU ms/tick", "view CPU ms/tick",
                                            "late commands", "scenes/s received", "scans/s received"), "rlrrrrrr",
                   lambda r: (r["robots"], r["case"], r["ticks"], r["world_cpu_ms_per_tick"],
                              "" if r["view_cpu_ms_per_tick"] is None else r["view_cpu_ms_per_tick"],
                              f"{100 * r['late_fraction']:.2f}%", r["scenes_per_s"] or "", r["scans_per_s"] or ""))


def run_ros2(args: argparse.Namespace) -> int:
    """World CPU per tick and late commands without and with the ROS 2 bridge (`swarm up --ros2`)."""
    from swarm.tools.ros2.bench import CASES, bench_ros2, table  # the [ros2] extra, only for this bench
    bar = progress("ros2", len(CASES) * args.repeats)

    @contextmanager
    def said(scenario: str, robots: int, seconds: float, prefix: str,
             *extra: str) -> Iterator[tuple[dict[str, int], zenoh.Session, Latest[WorldState]]]:
        """watched_up, each run said as it begins: bench_ros2 makes len(CASES) per repeat."""
        bar.step(f"{robots} robots, {'with' if extra else 'without'} the bridge")
        with watched_up(scenario, robots, seconds, prefix, *extra) as run:
            yield run
        bar.update()

    with bar:
        rows = bench_ros2(args, said)
    print(json.dumps(rows) if args.json else table(rows))
    return 0


def _soak_args(p: argparse.ArgumentParser) -> None:
    _robots(p)
    p.add_argument("--minutes", type=float, default=60.0, help="how long to run (default 60)")
    p.add_argument("--interval", type=float, default=60.0, metavar="S",
                   help="seconds between RSS samples (default 60)")
    _scenario(p)


def run_soak(args: argparse.Namespace) -> int:
    """An open-ended realtime run; every process's RSS over time."""
    r = bench_soak(args)
    if args.json:
        print(json.dumps(r))
        return 0
    print(f"{r['robots']} robots, realtime, {r['minutes']} min, {r['samples']} samples: "
          f"{100 * r['late_fraction']:.2f}% late commands, {r['ticks_per_s']} ticks/s, {r['skipped_ticks']} skipped")

    def mb(value: float | None) -> str:
        return "" if value is None else f"{value:.1f} MB"
    roles = [(name, mb(after), mb(r["rss_mb_last"].get(name)), mb(r["growth_mb"].get(name)))
             for name, after in r["rss_mb_after_1_min"].items()]
    print(markdown.table(("process", "RSS after 1 min", "RSS last", "growth"),
                         [*roles, ("robots (largest)", "", mb(r["robot_rss_mb_last_max"]),
                                   mb(r["robot_growth_mb_max"]))], "lrrr"))
    return 0


def run_footprint(args: argparse.Namespace) -> int:
    """Install size of a robot host (base package) against the full install, and robot RSS from each."""
    from swarm.tools.studies.footprint import bench_footprint
    r = bench_footprint()
    if args.json:
        print(json.dumps(r))
        return 0
    print(markdown.table(("install", "adds to a fresh venv", "robot RSS (median of 5)", "packages"),
                         ((name, f"{r['install_mb'][name]} MB", f"{r['robot_rss_mb'][name]} MB",
                           ", ".join(r["packages"][name])) for name in ("light", "full")), "lrrl"))
    print(f"full / light install: {r['install_ratio']}x")
    return 0


def threads_bench_args(p: argparse.ArgumentParser) -> None:
    from swarm.tools.studies.threads_bench import add_arguments
    add_arguments(p)


def run_threads(args: argparse.Namespace) -> int:
    """CPU and wake-ups per tick of every thread of robot 0, the world, the leader and the router."""
    from swarm.tools.studies.threads_bench import bench_threads
    if args.robots < 1 or not 0 < args.seconds <= 3600:
        print("swarm bench threads: --robots must be >= 1 and --seconds within (0, 3600]", file=sys.stderr)
        return 2
    with progress("threads", 1) as bar:
        bar.step(f"{args.robots} robots, {args.mode}, a {args.seconds:g} s window")
        rows = bench_threads(args.scenario, args.robots, args.seconds, args.mode, watched_up, _until_tick)
        bar.update()
    return _report(args, rows, ("process", "thread", "CPU ms/tick", "wake-ups/tick"), "llrr",
                   lambda r: (r["process"], r["thread"], f"{r['cpu_ms_per_tick']:.3f}",
                              "" if r["wakeups_per_tick"] is None else r["wakeups_per_tick"]))


def robots_bench_args(p: argparse.ArgumentParser) -> None:
    from swarm.tools.studies.robots_bench import add_arguments
    add_arguments(p)


def run_robots(args: argparse.Namespace) -> int:
    """This tree's robot process beside a pinned commit's, half the robots each, in one run."""
    from swarm.tools.studies.robots_bench import bench_robots
    if min(args.robots) < 2 or args.repeats < 1 or not 0 < args.seconds <= 3600:
        print("swarm bench robots: every --robots must be >= 2, --repeats >= 1 and --seconds within (0, 3600]",
              file=sys.stderr)
        return 2
    try:
        tree = baseline_tree(args.against)
    except subprocess.CalledProcessError:
        print(f"swarm bench robots: --against {args.against!r} is not a commit of this repository", file=sys.stderr)
        return 2
    with progress("robots", len(args.robots) * args.repeats) as bar:
        rows = bench_robots(args, tree, _TREE_MAIN, bar)
    return _report(args, rows, ("robots", f"{args.against} robot CPU ms/tick", "this robot CPU ms/tick",
                                "this / baseline", f"{args.against} runs", "this runs"), "rrrrll",
                   lambda r: (r["robots"], r["baseline_cpu_ms_per_tick"], r["cpu_ms_per_tick"], f"{r['ratio']}x",
                              ", ".join(f"{x:.3f}" for x in r["baseline_runs"]),
                              ", ".join(f"{x:.3f}" for x in r["runs"])))


def tick_bench_args(p: argparse.ArgumentParser) -> None:
    from swarm.tools.studies.tick_bench import add_arguments
    add_arguments(p)


def run_tick(args: argparse.Namespace) -> int:
    """A robot's Python work per tick, stage by stage, cold (caches flushed before each tick) and warm."""
    from swarm.tools.studies import tick_bench
    scenario = load_scenario(args.scenario)
    most = min(scenario.world.ticks, tick_bench.MAX_TICKS)
    if not 1 <= args.ticks <= most or not 0 <= args.robot < scenario.robots.count:
        print(f"swarm bench tick: --ticks must be within 1 … {most} and --robot "
              f"within 0 … {scenario.robots.count - 1}", file=sys.stderr)
        return 2
    rows = []
    with progress("tick", 2) as bar:
        for flush in (True, False):
            bar.step(f"{args.ticks} ticks of robot {args.robot}, {'cold' if flush else 'warm'}")
            rows.append({"caches": "cold" if flush else "warm",
                         **tick_bench.time_ticks(args.scenario, args.robot, args.ticks, flush)})
            bar.update()
    stages = (*tick_bench.STAGES, "total")
    return _report(args, rows, ("caches", *(f"{s} µs" for s in stages)), "l" + "r" * len(stages),
                   lambda r: (r["caches"], *(r[s] for s in stages)))


def _no_args(_p: argparse.ArgumentParser) -> None:
    pass


# name -> (its own arguments, the bench); `swarm bench NAME --help` shows only that bench's flags.
BENCHES: dict[str, tuple[Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]] = {
    "engine": (_engine_args, run_engine),
    "runtime": (_runtime_args, run_runtime),
    "recorder": (_repeats, run_recorder),
    "raycast": (_raycast_args, run_raycast),
    "flood": (_flood_args, run_flood),
    "spawn": (_spawn_args, run_spawn),
    "tls": (_tls_args, run_tls),
    "view": (_run_args, run_view),
    "ros2": (_run_args, run_ros2),
    "soak": (_soak_args, run_soak),
    "footprint": (_no_args, run_footprint),
    "study": (study_bench.add_arguments, study_bench.run),
    "tick": (tick_bench_args, run_tick),
    "threads": (threads_bench_args, run_threads),
    "robots": (robots_bench_args, run_robots),
}
