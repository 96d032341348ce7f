"""An open-ended run (duration = inf) ends when the operator stops it, as any run ends."""

import json
import os
import signal
import time

import pytest

from processes import observer, swarm_up
from test_runtime import Watch

pytestmark = pytest.mark.integration


def test_an_open_ended_run_finishes_on_sigterm_with_its_metrics(tmp_path):
    with swarm_up(tmp_path, "faults", "--mode", "realtime", "--duration", "inf", "--json") as up:
        up.pids()
        with observer(up) as session:
            watch = Watch(session)
            watch.until_tick(30)
            os.kill(up.proc.pid, signal.SIGTERM)
            code, stdout, stderr = up.wait(timeout=60)
            finished = watch.kinds("finished")
    assert code == 0, stderr
    metrics = json.loads(stdout)
    assert metrics["robots"] == 8 and metrics["ticks"] >= 30 and metrics["collisions"] == 0
    assert finished and finished[0].detail["metrics"] == metrics


def test_an_open_ended_run_cannot_keep_a_history(tmp_path):
    import subprocess
    import sys
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "sim", "faults", "--duration", "inf"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "open-ended" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "up", "faults", "--duration", "inf", "--out",
                           str(tmp_path / "x.npz")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "open-ended" in done.stderr


def test_a_stalled_realtime_world_skips_the_ticks_it_missed(tmp_path):
    """SIGSTOP the world for 2 s: on SIGCONT it re-anchors its clock instead of running
    the 20 missed ticks back to back."""
    metrics = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "faults", "--mode", "realtime", "--duration", "12", "--metrics", str(metrics)) as up:
        pids = up.pids()
        with observer(up) as session:
            arrivals = []
            from swarm.messages import WorldState
            from swarm.transport import Drops, decoding_callback
            from test_runtime import KEYS
            session.declare_subscriber(KEYS.state, decoding_callback(
                WorldState, Drops("test"), lambda s, _k: arrivals.append(time.monotonic())))
            watch = Watch(session)
            watch.until_tick(30)
            os.kill(pids["world"], signal.SIGSTOP)
            time.sleep(2.0)
            resumed = time.monotonic()
            os.kill(pids["world"], signal.SIGCONT)
            time.sleep(1.0)
            code, _, stderr = up.wait(timeout=120)
    assert code == 0, stderr
    runtime = json.loads(metrics.read_text())["runtime"]
    assert runtime["skipped_ticks"] >= 15, runtime
    burst = [t for t in arrivals if resumed <= t <= resumed + 0.5]
    assert len(burst) <= 8, f"{len(burst)} states in the first 0.5 s after the stall"
