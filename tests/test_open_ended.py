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
