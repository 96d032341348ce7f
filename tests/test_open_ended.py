"""An open-ended run (duration = inf) ends when the operator stops it, as any run ends; a finite
run stopped early finishes the same way, with the ticks it ran."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from processes import Watch, observer, swarm_up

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
            watch = Watch(session)
            watch.until_tick(30)
            os.kill(pids["world"], signal.SIGSTOP)
            stopped = time.monotonic()
            time.sleep(2.0)
            resumed = time.monotonic()
            os.kill(pids["world"], signal.SIGCONT)
            time.sleep(1.0)
            code, _, stderr = up.wait(timeout=120)
    assert code == 0, stderr
    runtime = json.loads(metrics.read_text())["runtime"]
    assert runtime["skipped_ticks"] >= 15, runtime
    # had it run the 20 missed ticks back to back, about 20 states more than its own pace gives would
    # arrive in the first second after the stall; the pace is this run's, measured before the stall
    period = watch.seconds_per_tick(end=stopped)
    burst = [t for t, _, _ in watch.rows if resumed <= t <= resumed + 1.0]
    assert len(burst) <= 1.0 / period + 10, \
        f"{len(burst)} states in the first 1 s after the stall ({period:.3f} s a tick)"


def test_an_interrupted_finite_run_keeps_the_metrics_of_the_ticks_it_ran(tmp_path):
    """Ctrl-C on a finite `swarm up`: the world finishes the run at the tick it was at, so its
    metrics, its --metrics file and its --out history are those of the ticks run, and the exit
    code still says it was interrupted."""
    metrics, out = tmp_path / "metrics.json", tmp_path / "up.npz"
    with swarm_up(tmp_path, "faults", "--mode", "realtime", "--duration", "300", "--json",
                  "--metrics", str(metrics), "--out", str(out)) as up:
        up.pids()
        with observer(up) as session:
            Watch(session).until_tick(30)
            os.kill(up.proc.pid, signal.SIGINT)
            code, stdout, stderr = up.wait(timeout=120)
    assert code == 128 + signal.SIGINT, stderr
    report = json.loads(metrics.read_text())
    assert json.loads(stdout) == report["metrics"] and report["metrics"]["robots"] == 8
    ticks = report["metrics"]["ticks"]
    assert report["runtime"]["interrupted"] is True and 30 <= ticks < 3000
    assert f"after {ticks} of 3000 ticks" in stderr
    history = np.load(out)
    assert history["q"].shape == (ticks + 1, 8, 2)   # the ticks it ran, no unwritten rows
    # the metrics are of the last tick it kept, not of one step beyond it
    final = np.max(np.linalg.norm(history["q"][-1] - history["q_gamma"][-1], axis=1))
    assert report["metrics"]["final_position_error"] == pytest.approx(final, abs=1e-12)


@pytest.mark.parametrize("verb", ["sim", "up", "world"])
def test_an_open_ended_run_with_out_says_to_drop_out_at_once(tmp_path, verb):
    """The same line from every verb that takes --out (`swarm world` says it before waiting for robots)."""
    done = subprocess.run([sys.executable, "-m", "swarm.cli", verb, "faults", "--duration", "inf", "--out",
                           str(tmp_path / "x.npz")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "open-ended" in done.stderr and "drop --out" in done.stderr and "swarm up or" not in done.stderr
    assert not (tmp_path / "x.npz").exists()


def test_an_open_ended_fault_run_is_refused_at_once():
    """It ran on with a progress line of n/9223372036854775807 ticks, and reported nothing when stopped."""
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "faults", "faults", "--plan", "partition", "--duration",
                           "inf"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "open-ended" in done.stderr and "--out" not in done.stderr


def test_an_open_ended_sim_without_out_does_not_mention_out():
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "sim", "faults", "--duration", "inf"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "--out" not in done.stderr and "swarm up or swarm world" in done.stderr
