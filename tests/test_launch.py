"""The launcher (tools/run/children.py) and `swarm up`'s verdict on a run, with real processes."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import alive, observer, swarm_command, swarm_up

from swarm.keys import Keys
from swarm.messages import WorldState
from swarm.tools.run.children import Children, LaunchFailed, free_port, listens_on, read_pids, router_argv
from swarm.transport import Drops, Latest, decoding_callback

pytestmark = pytest.mark.integration

# A child that ignores SIGTERM and starts a grandchild in its own group, printing both pids.
STUBBORN = ("import os, signal, subprocess, sys, time\n"
            "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
            "g = subprocess.Popen([sys.executable, '-c', 'import signal, time; "
            "signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(600)'])\n"
            "print(os.getpid(), g.pid, flush=True)\n"
            "time.sleep(600)\n")


def _pids_in_log(path: Path, timeout: float = 20.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        words = path.read_text().split() if path.exists() else []
        if len(words) == 2:
            return [int(w) for w in words]
        time.sleep(0.05)
    raise AssertionError(f"no pids in {path}")


def test_children_stops_a_stubborn_child_and_its_group_even_on_an_exception(tmp_path):
    with pytest.raises(RuntimeError):
        with Children(tmp_path) as children:
            children.command("stubborn", [sys.executable, "-c", STUBBORN])
            pids = _pids_in_log(tmp_path / "stubborn.log")
            assert all(alive(p) for p in pids)
            raise RuntimeError("the run failed")
    deadline = time.monotonic() + 5.0   # SIGKILL of the group is delivered, not awaited, for the grandchild
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(alive(p) for p in pids), "a child or grandchild outlived its launcher"


def test_children_stops_a_paused_child(tmp_path):
    with Children(tmp_path) as children:
        proc = children.command("paused", [sys.executable, "-c", "import time; time.sleep(600)"])
        os.kill(proc.pid, signal.SIGSTOP)
    assert proc.returncode is not None and not alive(proc.pid)


def test_pids_json_is_written_and_read_back(tmp_path):
    with Children(tmp_path) as children:
        children.command("a", [sys.executable, "-c", "import time; time.sleep(600)"])
        children.command("b", [sys.executable, "-c", "pass"])
        children.write_pids()
        assert read_pids(tmp_path) == {name: proc.pid for name, proc in children.procs.items()}
        children.procs["b"].wait()
        assert children.exited() == ("b", 0)
        assert children.exited(lambda name: name == "a") is None


def test_a_router_on_a_taken_port_is_refused_before_it_starts(tmp_path):
    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        with Children(tmp_path) as children:
            with pytest.raises(LaunchFailed, match=f"127.0.0.1:{port} is taken"):
                children.start_router(router_argv(listen=f"tcp/127.0.0.1:{port}"), port)
            assert "router" not in children.procs


def test_a_router_that_exits_at_start_fails_at_once_with_its_last_line(tmp_path):
    port = free_port()
    with Children(tmp_path) as children:
        with pytest.raises(LaunchFailed, match="the router exited"):
            children.start_router(["router", "--listen", "nonsense/127.0.0.1:1"], port)


def test_the_router_argv_carries_the_rate_limit_in_realtime_only():
    assert router_argv(listen="tcp/127.0.0.1:1") == ["router", "--listen", "tcp/127.0.0.1:1"]
    realtime = router_argv(zenoh_config=Path("r.json5"), realtime=True, dt=0.1, robots=5)
    assert realtime[:3] == ["router", "--zenoh-config", "r.json5"]
    assert realtime[realtime.index("--robots") + 1] == "5" and float(realtime[realtime.index("--rate-limit") + 1]) > 10


def test_swarm_up_fails_naming_a_robot_killed_mid_run(tmp_path):
    with swarm_up(tmp_path, "diamond", "--duration", "20", "--json") as up:
        pids = up.pids()
        with observer(up) as session:
            latest: Latest[WorldState] = Latest()
            session.declare_subscriber(Keys().state, decoding_callback(WorldState, Drops("test"), latest.put))
            deadline = time.monotonic() + 60
            while ((state := latest.get()) is None or state.tick < 20) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert latest.get() is not None, "the run never started"
            os.kill(pids["robot-2"], signal.SIGKILL)
            code, stdout, stderr = up.wait(timeout=300)
    assert code == 1
    assert "swarm up: error: robot-2 left before the world's finish (killed by signal 9)" in stderr
    assert json.loads(stdout)["ticks"] == 200   # the run went on to its end: what it measured is kept
    assert not any(alive(p) for p in pids.values())


def test_swarm_up_refuses_a_recording_it_cannot_write_before_anything_starts(tmp_path, startup_s):
    (tmp_path / "a-file").write_text("")
    start = time.monotonic()
    with swarm_up(tmp_path, "diamond", "--record", str(tmp_path / "a-file" / "run.mcap")) as up:
        code, _, stderr = up.wait(timeout=120)
    assert code == 2 and time.monotonic() - start < startup_s + 5.0, stderr
    error = stderr.strip().splitlines()
    assert len(error) == 1 and error[0].startswith("swarm up: error: --record ") and "Not a directory" in error[0]
    assert not (up.logs / "pids.json").exists(), "nothing may start"


def test_swarm_up_says_where_it_runs_and_a_normal_run_exits_0(tmp_path):
    with swarm_up(tmp_path, "diamond", "--duration", "2") as up:
        code, _, stderr = up.wait(timeout=120)
    assert code == 0, stderr
    lines = stderr.splitlines()
    assert lines[0] == f"swarm up: router tcp/127.0.0.1:{up.port}; logs in {up.logs}"
    run = next(line for line in lines if line.startswith("swarm up: run "))
    assert run.endswith("(lockstep, 20 robots)") and int(run.split()[3]) >= 0
    assert "error" not in stderr


def test_a_run_that_went_well_leaves_nothing_in_the_temp_dir(tmp_path):
    """Without --logs, the logs and the per-run credentials (keys/) of a run that exits 0 are
    removed; they used to pile up in /tmp, one directory a run."""
    temp = tmp_path / "tmp"
    temp.mkdir()
    done = subprocess.run(swarm_command(["up", "diamond", "--duration", "1", "--robots", "3",
                                         "--port", str(free_port())]),
                          env={**os.environ, "TMPDIR": str(temp)}, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "logs removed (--logs DIR keeps them)" in done.stderr
    assert not [p.name for p in temp.iterdir() if p.name.startswith("swarm-up-")]


def test_swarm_up_on_a_taken_port_fails_in_one_line_at_once(tmp_path, startup_s):
    import subprocess
    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        start = time.monotonic()
        done = subprocess.run([sys.executable, "-m", "swarm.cli", "up", "diamond", "--port", str(port),
                               "--logs", str(tmp_path / "logs")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and time.monotonic() - start < startup_s + 5.0
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"127.0.0.1:{port} is taken" in lines[0]
    assert not (tmp_path / "logs" / "pids.json").exists()


def test_a_second_run_on_the_first_runs_port_leaves_it_unaffected(tmp_path, startup_s):
    import subprocess
    (tmp_path / "first").mkdir()
    with swarm_up(tmp_path / "first", "diamond", "--duration", "5", "--timeout", "10", "--json") as first:
        first.pids()
        start = time.monotonic()
        second = subprocess.run([sys.executable, "-m", "swarm.cli", "up", "diamond", "--duration", "5",
                                 "--port", str(first.port), "--logs", str(tmp_path / "second")],
                                capture_output=True, text=True, timeout=60)
        took = time.monotonic() - start
        code, stdout, stderr = first.wait(timeout=300)
    assert second.returncode == 2 and f"127.0.0.1:{first.port} is taken" in second.stderr
    assert took < startup_s + 5.0, f"the second run took {took:.1f} s to refuse the port ({startup_s:.1f} s to start)"
    assert code == 0, stderr
    alone = subprocess.run([sys.executable, "-m", "swarm.cli", "sim", "diamond", "--duration", "5", "--json"],
                           capture_output=True, text=True, timeout=120)
    assert json.loads(stdout) == json.loads(alone.stdout)   # lockstep: bit for bit the lone in-process run


def test_a_port_answered_by_another_router_is_told_from_our_own(tmp_path):
    """What start_router checks once the port answers: that the listener is its own
    router's, not that of another run which took the port in between."""
    port = free_port()
    with Children(tmp_path) as children:
        router = children.start_router(router_argv(listen=f"tcp/127.0.0.1:{port}"), port)
        assert listens_on(router.pid, port) is True
        assert listens_on(os.getpid(), port) is False
        (tmp_path / "second").mkdir()
        with Children(tmp_path / "second") as other:   # a second router told to listen there, as in a race
            late = other.start("router", ["router", "--listen", f"tcp/127.0.0.1:{port}"])
            with pytest.raises(LaunchFailed, match=f"127.0.0.1:{port} is held by another process"):
                other.check_owner(late, port, "127.0.0.1")
        assert router.poll() is None, "the first run's router must be unaffected"
