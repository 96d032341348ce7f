"""`swarm bench flood --secure`: a flood on robot 2's own hello key, with robot 2's own
certificate, under `swarm up --secure`, beside the same run without it (docs/reliability.md's
"Hostile peers"): in realtime the other robots' late commands, in lockstep the ticks/s,
both over the flood's window, and how `swarm up` ended with what it counted. A third case
keeps the attacker's process busy for as long without sending anything (a loop on one
core, as the flood's own is): on one machine a flood takes CPU from the swarm whatever
the swarm does with its messages, and this case measures that part alone."""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zenoh

from swarm.keys import Keys
from swarm.messages import Hello, WorldState
from swarm.tools.progress import BEAT_S, Progress
from swarm.tools.run.children import free_port
from swarm.tools.studies.procstat import cpu_s
from swarm.transport import Drops, Latest, decoding_callback, open_session

# The flood starts once the run is this many ticks in (every robot has joined).
WARM_TICKS = 20
# How long (s) `swarm up` may take to start, and to finish once told to.
START_S = 120.0
FINISH_S = 120.0


def _session(config: Path) -> zenoh.Session:
    return open_session(argparse.Namespace(zenoh_mode=None, connect=[], listen=[], zenoh_config=str(config),
                                           multicast_scouting=False))


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"swarm up did not start: {proc.stderr.read() if proc.stderr else ''}"[-2000:])
        time.sleep(0.1)


# What the attacker's process does in the window: nothing, the flood, or a busy loop that sends nothing.
LOADS = ("none", "flood", "busy")


def hello_flood_run(scenario: str, robots: int, mode: str, load: str, seconds: float) -> dict:
    """One open-ended `swarm up --secure`; after WARM_TICKS, for `seconds`, robot 2's own
    credentials put hellos on robot 2's hello key as fast as a BLOCK publisher goes (load
    "flood"), or the same process only spins ("busy"), or idles ("none"); then SIGTERM,
    which finishes the run. What the other robots and the world saw."""
    flood = load == "flood"
    keys = Keys()
    with tempfile.TemporaryDirectory(prefix="swarm-hello-flood-") as tmp:
        logs = Path(tmp)
        proc = subprocess.Popen([sys.executable, "-m", "swarm.cli", "up", scenario, "--secure", "--mode", mode,
                                 "--robots", str(robots), "--duration", "inf", "--port", str(free_port()),
                                 "--logs", str(logs), "--metrics", str(logs / "m.json")],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            _wait_for(logs / "pids.json", proc, START_S)
            hosts = logs / "keys" / "hosts"
            with _session(hosts / "observer" / "zenoh.json5") as watcher, \
                    _session(hosts / "robot-2" / "zenoh.json5") as attacker:
                latest: Latest[WorldState] = Latest()
                watcher.declare_subscriber(keys.state, decoding_callback(WorldState, Drops("bench"), latest.put))
                deadline = time.monotonic() + START_S
                while (state := latest.get()) is None or state.tick < WARM_TICKS:
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise RuntimeError("the run never reached its first ticks")
                    time.sleep(0.05)
                publisher = attacker.declare_publisher(keys.hello(2),
                                                       congestion_control=zenoh.CongestionControl.BLOCK)
                payload = Hello(robot=2, run=0, mode=mode, digest="", host="flood", pid=1, version="x",
                                role="robot").pack()
                pids = json.loads((logs / "pids.json").read_text())
                first, start = latest.get(), time.monotonic()
                mine0, router0 = time.process_time(), cpu_s(pids["router"])
                sent = busy_for(seconds) if load == "busy" else put_for(publisher, payload, seconds, flood)
                last, elapsed = latest.get(), time.monotonic() - start
                mine, router = time.process_time() - mine0, cpu_s(pids["router"]) - router0
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=FINISH_S)
            runtime = json.loads((logs / "m.json").read_text())["runtime"] if (logs / "m.json").exists() else {}
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    # the wait above saw a state, and Latest never goes back to None; a state's absent counts are zeros
    assert first is not None and last is not None and first.late is not None and last.late is not None
    others = np.arange(robots) != 2
    ticks = last.tick - first.tick
    late = int((last.late.astype(np.int64) - first.late)[others].sum())
    return {"mode": mode, "flood": flood, "load": load, "robots": robots, "seconds": round(elapsed, 1),
            "sent_per_s": round(sent / elapsed), "ticks_per_s": round(ticks / elapsed, 1),
            "others_late_fraction": late / max(1, ticks * int(others.sum())), "exit": proc.returncode,
            "attacker_cpu": round(mine / elapsed, 2), "router_cpu": round(router / elapsed, 2),
            "world_drops": runtime.get("drops", {}), "error": "" if proc.returncode == 0 else err.strip()[-300:]}


def bench_hello_flood(scenario: str, robots: int, seconds: float, repeats: int) -> list[dict]:
    """Realtime and lockstep, each without the flood, with it and beside a busy loop, alternated,
    `repeats` times."""
    rows = []
    with Progress(repeats * 2 * len(LOADS), "run", "bench flood --secure", beat=BEAT_S) as bar:
        for k in range(repeats):
            for mode in ("realtime", "lockstep"):
                for load in LOADS:
                    bar.step(f"{robots} robots, {mode}, {LOAD_NAMES[load]}, repeat {k + 1} of {repeats}")
                    rows.append(hello_flood_run(scenario, robots, mode, load, seconds))
                    bar.update()
    return rows


LOAD_NAMES = {"none": "no hello flood", "flood": "a hello flood", "busy": "a busy loop, no flood"}
HEAD = ("mode", "robots", "robot 2's attacker", "messages/s", "ticks/s", "others' late commands",
        "swarm up exit", "world drops", "attacker CPU", "router CPU")


def cells(r: dict) -> tuple:
    load = r.get("load", "flood" if r["flood"] else "none")
    return (r["mode"], r["robots"], LOAD_NAMES[load], r["sent_per_s"], r["ticks_per_s"],
            f"{100 * r['others_late_fraction']:.2f}%", r["exit"], json.dumps(r["world_drops"]),
            f"{100 * r['attacker_cpu']:.0f}%", f"{100 * r['router_cpu']:.0f}%")


def put_for(publisher: zenoh.Publisher, payload: bytes, seconds: float, flood: bool) -> int:
    """Put payload back to back for seconds (or, without a flood, idle as long); how many were put."""
    start, sent = time.monotonic(), 0
    while time.monotonic() - start < seconds:
        if flood:
            publisher.put(payload)
            sent += 1
        else:
            time.sleep(0.01)
    return sent


def busy_for(seconds: float) -> int:
    """Spin for seconds without sending anything (the flood's CPU without its messages); 0 sent."""
    start, spins = time.monotonic(), 0
    while time.monotonic() - start < seconds:
        spins += 1
    return 0
