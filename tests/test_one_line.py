"""Inputs that used to end in a traceback (docs/reliability.md, "Bad files"): each now gets one
line and exit 2, from the real `swarm` process, before anything is started."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import free_port

from swarm.transport import open_session

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
PLAN_HEAD = 'tolerance = 0.04\nhold = 1.0\n\n[[fault]]\nkind = "degrade"\nat = 5.0\nduration = 2.0\n'


def _swarm(*argv: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarm.cli", *argv], capture_output=True, text=True,
                          timeout=timeout)


def _one_line(done: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 2, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    return lines[0]


@pytest.mark.parametrize("value, words", [
    ("[" * 3000 + "]" * 3000, "nested too deep"),
    ("{a = " * 3000 + "1" + "}" * 3000, "nested too deep"),
    ("9" * 5000, "digits"),
])
def test_a_scenario_nested_3000_deep_or_with_a_5000_digit_integer_is_one_line(tmp_path, value, words):
    path = tmp_path / "bad.toml"
    path.write_text((SCENARIOS / "diamond.toml").read_text() + f"\n[bad]\nx = {value}\n")
    assert words in _one_line(_swarm("sim", str(path)))


@pytest.mark.parametrize("key", ["duration", "dt", "seed"])
def test_a_scenario_with_a_400_digit_float_is_one_line(tmp_path, key):
    lines = (SCENARIOS / "diamond.toml").read_text().splitlines()
    lines = [f"{key} = {'9' * 400}.0" if line.split("=")[0].strip() == key else line for line in lines]
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(lines) + "\n")
    _one_line(_swarm("sim", str(path)))


@pytest.mark.parametrize("fault, words", [
    ('target = "robot-٣"\n', "target"),
    ('target = "robot-²"\n', "target"),
    ('target = "robot-1"\ndelay_ms = 1e300\n', "delay_ms"),
    ('target = "robot-1"\nloss = ' + "[" * 3000 + "]" * 3000 + "\n", "nested too deep"),
])
def test_a_fault_plan_that_used_to_crash_is_one_line(tmp_path, fault, words):
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN_HEAD + fault)
    assert words in _one_line(_swarm("faults", "diamond", "--plan", str(plan)))


def _peer(port: int):
    return open_session(argparse.Namespace(zenoh_mode="peer", connect=[], listen=[f"tcp/127.0.0.1:{port}"],
                                           zenoh_config=None, multicast_scouting=False))


def test_a_robot_token_with_a_superscript_id_does_not_crash_status_and_a_closed_pipe_is_silent():
    port = free_port()
    with _peer(port) as session:
        tokens = [session.liveliness().declare_token(f"swarm/alive/robot/{i}") for i in ("²", "٣", "7")]
        time.sleep(0.5)
        done = _swarm("status", "--json", "--connect", f"tcp/127.0.0.1:{port}")
        assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
        assert json.loads(done.stdout)["robots"] == [7]
        # `swarm status | head`: the reader is gone before status writes
        status = subprocess.Popen([sys.executable, "-m", "swarm.cli", "status", "--connect", f"tcp/127.0.0.1:{port}"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert status.stdout is not None and status.stderr is not None   # both are pipes
        status.stdout.close()
        stderr = status.stderr.read()
        status.wait(timeout=60)
        del tokens
    assert "Broken pipe" not in stderr and "Traceback" not in stderr, stderr
    assert status.returncode == 0
