"""An interrupted `swarm sweep` (SIGINT, then SIGKILL) resumes to the table of an uninterrupted one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from processes import spawn, stop, swarm_command

from swarm.tools.studies.sweep_store import LOG

TRIALS = 24
SWEEP = """
[sweep]
base = "diamond"
seeds = 6
batch = 1

[set]
world.duration = 30.0
obstacles.layout = "lattice"

[axes]
obstacles.gap = [1.2, 1.4]
robots.count = [4, 8]
"""


def _keys(out: Path) -> list[str]:
    path = out / LOG
    if not path.exists():
        return []
    lines = path.read_bytes().split(b"\n")[1:]
    return [json.loads(line)["key"] for line in lines if line.endswith(b"}")]


def _wait_for_trials(out: Path, count: int, proc: subprocess.Popen, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while len(_keys(out)) < count:
        assert proc.poll() is None, f"the sweep ended early: {proc.returncode}"
        assert time.monotonic() < deadline, f"fewer than {count} trials after {timeout} s"
        time.sleep(0.05)


@pytest.mark.integration
def test_sigint_then_sigkill_mid_sweep_then_resume_gives_the_uninterrupted_table(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SWEEP)
    out = tmp_path / "out"
    command = swarm_command(["sweep", str(path), "--out", str(out), "--workers", "2", "--no-figures"])
    procs: list[subprocess.Popen] = []
    try:
        first = spawn(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(first)
        _wait_for_trials(out, 2, first)
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=60)
        assert first.returncode == 130, err
        assert "interrupted" in err and "--resume" in err and "Traceback" not in err, err
        after_sigint = _keys(out)
        assert 2 <= len(after_sigint) < TRIALS

        again = spawn(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(again)
        _, err = again.communicate(timeout=60)
        assert again.returncode == 2 and "--resume" in err, err   # a begun sweep is not overwritten

        second = spawn([*command, "--resume"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(second)
        _wait_for_trials(out, len(after_sigint) + 2, second)
        os.killpg(second.pid, signal.SIGKILL)   # the sweep and its pool, mid-write or not
        second.wait(timeout=30)
        after_sigkill = _keys(out)
        assert after_sigkill[:len(after_sigint)] == after_sigint and len(after_sigkill) < TRIALS

        third = subprocess.run([*command, "--resume"], capture_output=True, text=True, timeout=300)
        assert third.returncode == 0, third.stderr
        assert f"resuming: {len(after_sigkill)} of {TRIALS} trials done" in third.stderr
    finally:
        stop(procs)
    keys = _keys(out)
    assert len(keys) == len(set(keys)) == TRIALS   # every trial once: none lost, none run twice

    whole = tmp_path / "whole"
    uninterrupted = subprocess.run(swarm_command(["sweep", str(path), "--out", str(whole), "--workers", "2",
                                                  "--no-figures"]), capture_output=True, text=True, timeout=300)
    assert uninterrupted.returncode == 0, uninterrupted.stderr
    assert (out / "trials.csv").read_text() == (whole / "trials.csv").read_text()
    assert (out / "summary.csv").read_text() == (whole / "summary.csv").read_text()
    assert len((whole / "trials.csv").read_text().splitlines()) == TRIALS + 1
