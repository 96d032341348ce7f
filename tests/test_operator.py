"""The operator's view (issue 27), with real processes: a run refuses what would fail it
late, can be found without --connect, is watched (logs, echo, hz) and recorded from anywhere."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

# Every refusal below is before anything starts: well within this, s, on a loaded machine.
AT_ONCE_S = 5.0


def swarm(*args: str, timeout: float = 120.0) -> tuple[subprocess.CompletedProcess, float]:
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "swarm.cli", *args], capture_output=True, text=True,
                          timeout=timeout)
    return done, time.monotonic() - start


def one_error(done: subprocess.CompletedProcess, verb: str = "up") -> str:
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert lines[0].startswith(f"swarm {verb}: error: "), lines[0]
    return lines[0]


@pytest.mark.parametrize("flag", ["--out", "--metrics", "--record"])
def test_an_output_that_cannot_be_written_is_refused_before_the_run(tmp_path, flag):
    (tmp_path / "a-file").write_text("")
    logs = tmp_path / "logs"
    done, took = swarm("up", "faults", flag, str(tmp_path / "a-file" / "out"), "--logs", str(logs))
    assert f"{flag} " in one_error(done) and "Not a directory" in done.stderr
    assert took < AT_ONCE_S and not logs.exists()


def test_sim_refuses_an_output_it_cannot_write_before_simulating(tmp_path):
    done, took = swarm("sim", "diamond", "--out", str(tmp_path))   # 300 s of simulation, were it run
    assert "--out" in one_error(done, "sim") and "is a directory" in done.stderr and took < AT_ONCE_S


def test_a_taken_view_port_fails_swarm_up_at_once(tmp_path):
    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        done, took = swarm("up", "faults", "--view", str(port), "--logs", str(tmp_path / "logs"))
    assert f"127.0.0.1:{port} is taken" in one_error(done) and took < AT_ONCE_S


@pytest.mark.parametrize("args, says", [
    (("--view", "99999"), "--view 99999: a TCP port is 1 … 65535"),
    (("--view", "--view-host", "no-such-host.invalid"), "--view-host no-such-host.invalid"),
    (("--timeout", "0"), "--timeout 0"),
    (("--timeout", "1e9"), "at most 60 s"),
])
def test_a_bad_number_or_address_is_one_line_before_anything_starts(tmp_path, args, says):
    done, took = swarm("up", "faults", *args, "--logs", str(tmp_path / "logs"))
    assert says in one_error(done) and took < AT_ONCE_S and not (tmp_path / "logs").exists()


def test_the_world_alone_refuses_a_timeout_its_robots_would_drop():
    done, _ = swarm("world", "faults", "--timeout", "0", "--connect", "tcp/127.0.0.1:1")
    assert "--timeout 0" in one_error(done, "world")


def test_an_output_is_checked_without_leaving_a_file_behind(tmp_path):
    from swarm.tools.run.preflight import check_outputs
    check_outputs({"--out": str(tmp_path / "run.npz"), "--record": None})
    assert not (tmp_path / "run.npz").exists()
    (tmp_path / "kept").write_text("old")
    check_outputs({"--out": str(tmp_path / "kept")})
    assert (tmp_path / "kept").read_text() == "old"
    from swarm.config import ConfigError
    with pytest.raises(ConfigError, match="the same file as --out"):
        check_outputs({"--out": str(tmp_path / "x"), "--record": str(Path(tmp_path, ".", "x"))})
