"""The operator's view, with real processes: a run refuses what would fail it
late, can be found without --connect, is watched (logs, echo, hz) and recorded from anywhere."""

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
from processes import Started, alive, free_port, swarm_up

from swarm.tools.record.mcap_file import read_header
from swarm.tools.run.children import started, swarm_command

pytestmark = pytest.mark.integration

# Every refusal below is before anything starts: within this (s) beyond the time the
# command takes to start at all (the startup_s fixture).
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
def test_an_output_that_cannot_be_written_is_refused_before_the_run(tmp_path, flag, startup_s):
    (tmp_path / "a-file").write_text("")
    logs = tmp_path / "logs"
    done, took = swarm("up", "faults", flag, str(tmp_path / "a-file" / "out"), "--logs", str(logs))
    assert f"{flag} " in one_error(done) and "Not a directory" in done.stderr
    assert took < startup_s + AT_ONCE_S and not logs.exists()


def test_sim_refuses_an_output_it_cannot_write_before_simulating(tmp_path, startup_s):
    done, took = swarm("sim", "diamond", "--out", str(tmp_path))   # 300 s of simulation, were it run
    assert "--out" in one_error(done, "sim") and "is a directory" in done.stderr and took < startup_s + AT_ONCE_S


def test_a_taken_view_port_fails_swarm_up_at_once(tmp_path, startup_s):
    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        done, took = swarm("up", "faults", "--view", str(port), "--logs", str(tmp_path / "logs"))
    assert f"127.0.0.1:{port} is taken" in one_error(done) and took < startup_s + AT_ONCE_S


@pytest.mark.parametrize("args, says", [
    (("--view", "99999"), "--view 99999: a TCP port is 1 … 65535"),
    (("--view", "--view-host", "no-such-host.invalid"), "--view-host no-such-host.invalid"),
    (("--timeout", "0"), "--timeout 0"),
    (("--timeout", "1e9"), "at most 60 s"),
])
def test_a_bad_number_or_address_is_one_line_before_anything_starts(tmp_path, args, says, startup_s):
    done, took = swarm("up", "faults", *args, "--logs", str(tmp_path / "logs"))
    assert says in one_error(done) and took < startup_s + AT_ONCE_S and not (tmp_path / "logs").exists()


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


def status(*args: str) -> tuple[subprocess.CompletedProcess, float]:
    return swarm("status", "--json", *args, timeout=60)


def test_swarm_up_says_its_endpoint_and_status_finds_it_without_connect(tmp_path):
    with swarm_up(tmp_path, "faults", "--robots", "2", "--duration", "inf") as up:
        first = up.proc.stderr.readline()
        assert first.startswith(f"swarm up: router {up.endpoint}; logs in {up.logs}"), first
        up.pids()
        deadline = time.monotonic() + 60
        while True:   # the world announces its run every 0.5 s once its session is open
            done, _ = status()
            assert done.returncode == 0, done.stderr
            report = json.loads(done.stdout)
            if report["run"] or time.monotonic() > deadline:
                break
        assert report["world"] and report["run"]["robots"] == 2, report
        assert report["details"]["world"]["pid"] == up.pids()["world"]
        entries = list((Path(os.environ["XDG_RUNTIME_DIR"]) / "swarm").glob("*.json"))
        assert [json.loads(e.read_text())["endpoint"] for e in entries] == [up.endpoint]
        up.proc.send_signal(signal.SIGTERM)
        code, _, stderr = up.wait(timeout=60)
    assert code == 0, stderr
    assert not list((Path(os.environ["XDG_RUNTIME_DIR"]) / "swarm").glob("*.json")), "the entry outlived its run"


def test_with_two_runs_status_lists_both_and_asks_for_one(tmp_path, startup_s):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    with swarm_up(tmp_path / "a", "faults", "--robots", "1", "--duration", "inf") as a, \
            swarm_up(tmp_path / "b", "faults", "--robots", "1", "--duration", "inf") as b:
        a.pids()
        b.pids()
        done, took = status()
        assert done.returncode == 2 and took < startup_s + AT_ONCE_S, done.stderr
        *listed, error = done.stderr.strip().splitlines()
        assert error == "swarm status: error: 2 runs on this machine (above); give --connect with the endpoint of one"
        assert sorted(line.split()[0] for line in listed) == sorted([a.endpoint, b.endpoint])
        chosen, _ = status("--connect", b.endpoint)
        assert chosen.returncode == 0 and json.loads(chosen.stdout)["details"]["world"]["pid"] == b.pids()["world"]
        for up in (a, b):
            up.proc.send_signal(signal.SIGTERM)
            assert up.wait(timeout=60)[0] == 0


def test_the_entry_of_a_killed_launcher_is_ignored(tmp_path):
    with swarm_up(tmp_path, "faults", "--robots", "1", "--duration", "inf") as up:
        pids = up.pids()
        os.kill(up.proc.pid, signal.SIGKILL)   # no chance to remove its entry; its children go (PDEATHSIG)
        up.proc.wait()
        deadline = time.monotonic() + 10
        while any(alive(p) for p in pids.values()) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = list((Path(os.environ["XDG_RUNTIME_DIR"]) / "swarm").glob("*.json"))
        assert len(left) == 1
        done, _ = status("--listen-s", "0.2")
        assert done.returncode == 0 and json.loads(done.stdout)["run"] == {}, done.stderr
        assert not left[0].exists(), "a stale entry is removed once seen"


def test_status_to_a_closed_port_is_one_line_and_exit_2_at_once(startup_s):
    port = free_port()
    done, took = status("--connect", f"tcp/127.0.0.1:{port}")
    assert f"no router answers at tcp/127.0.0.1:{port}" in one_error(done, "status") and took < startup_s + AT_ONCE_S


def test_status_watch_waits_for_a_router_that_comes_later(tmp_path):
    port = free_port()
    with started(swarm_command(["status", "--json", "--watch", "--connect", f"tcp/127.0.0.1:{port}"]),
                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True) as watch:
        time.sleep(1.5)   # no event to wait on: that it is still there, retrying, is the point
        assert watch.poll() is None, "--watch must keep retrying an absent router"
        with started(swarm_command(["router", "--listen", f"tcp/127.0.0.1:{port}"]), log=tmp_path / "r.log"):
            assert watch.stdout is not None
            report = json.loads(watch.stdout.readline())   # its first answer, once the router is there
    assert report["run"] == {} and report["robots"] == []


def test_a_recording_made_without_scenario_analyses_to_the_runs_own_metrics(tmp_path):
    """The world announces its scenario file; `swarm record` without --scenario keeps it
    in the metadata, and analyze of that file is the run's own metrics object."""
    shown = subprocess.run([sys.executable, "-m", "swarm.cli", "scenarios", "--show", "faults", "--robots", "3",
                            "--duration", "2"], capture_output=True, text=True, timeout=60, check=True)
    scenario = tmp_path / "three.toml"
    scenario.write_text(shown.stdout)
    port = free_port()
    endpoint = ["--connect", f"tcp/127.0.0.1:{port}"]
    recording, metrics = tmp_path / "r.mcap", tmp_path / "metrics.json"
    with Started(tmp_path / "logs") as procs:
        procs.start("router", ["router", "--listen", f"tcp/127.0.0.1:{port}"])
        procs.start("recorder", ["record", "--out", str(recording), "--until-finished", *endpoint])
        world = procs.start("world", ["world", str(scenario), "--wait-for-recorder", "--metrics", str(metrics),
                                      *endpoint])
        procs.start("leader", ["leader", str(scenario), *endpoint])
        for i in range(3):
            procs.start(f"robot-{i}", ["robot", "--id", str(i), "--scenario", str(scenario), *endpoint])
        assert world.wait(timeout=120) == 0, procs.log("world")
        assert procs.procs["recorder"].wait(timeout=30) == 0, procs.log("recorder")
    analysed = subprocess.run([sys.executable, "-m", "swarm.cli", "analyze", str(recording), "--json"],
                              capture_output=True, text=True, timeout=120)
    assert analysed.returncode == 0, analysed.stderr
    assert json.loads(analysed.stdout)["metrics"] == json.loads(metrics.read_text())["metrics"]
    header = read_header(recording)
    assert header.metadata["swarm"]["scenario"] == scenario.read_text()


def test_analyze_and_export_take_several_recordings(tmp_path):
    runs = {}
    for seed in (1, 2):
        path = tmp_path / f"run-{seed}.mcap"
        done, _ = swarm("sim", "faults", "--duration", "1", "--seed", str(seed), "--record", str(path), "--json")
        runs[path] = json.loads(done.stdout)
    (tmp_path / "broken.mcap").write_bytes(b"not a recording")
    files = [*map(str, runs), str(tmp_path / "broken.mcap")]
    done, _ = swarm("analyze", *files)
    assert done.returncode == 1 and done.stderr.strip().splitlines() == [
        "swarm analyze: error: 1 of 3 recordings have no metrics (the table says why)"]
    table = done.stdout.splitlines()[-4:]
    assert table[0].split()[0] == "file" and table[3].split()[:2] == [files[2], "error:"], done.stdout
    assert "not an MCAP file" in table[3]
    for path, line in zip(runs, table[1:3], strict=True):
        assert line.split()[0] == str(path) and line.split()[2] == str(runs[path]["ticks"])
    lines, _ = swarm("analyze", *files[:2], "--json")
    assert [json.loads(line)["metrics"] for line in lines.stdout.splitlines()] == list(runs.values())
    out = tmp_path / "exports"
    out.mkdir()
    exported, _ = swarm("export", "foxglove", *files[:2], str(out))
    assert exported.returncode == 0, exported.stderr
    assert sorted(p.name for p in out.iterdir()) == ["run-1.mcap", "run-2.mcap"]
    assert "must be a directory" in one_error(swarm("export", "foxglove", *files[:2], str(tmp_path / "x"))[0],
                                              "export")


def test_logs_echo_and_hz_find_the_run_and_decode_its_keys(tmp_path):
    with swarm_up(tmp_path, "faults", "--robots", "2", "--duration", "inf", "--mode", "realtime") as up:
        pids = up.pids()
        with started(swarm_command(["logs"]), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as logs:
            echoed, _ = swarm("echo", "world/run", "--count", "1", "--json", timeout=60)
            assert echoed.returncode == 0, echoed.stderr
            announced = json.loads(echoed.stdout)
            assert announced["key"] == "swarm/world/run" and announced["message"]["pid"] == pids["world"]
            state, _ = swarm("echo", "world/state", "--count", "1", "--json", timeout=60)
            q = json.loads(state.stdout)["message"]["q"]
            assert len(q) == 2 and all(len(row) == 2 for row in q)   # 4 elements: shown whole
            rated, _ = swarm("hz", "robot/*/cmd", "--windows", "2", "--json", timeout=60)
            reports = [json.loads(line) for line in rated.stdout.splitlines()]
            assert len(reports) == 2 and reports[-1]["keys"] == 2, reports   # both robots' commands
            assert all(r["decoded"] == r["messages"] and r["dropped"] == {} for r in reports)
            assert "not a key of the key table" in one_error(swarm("hz", "no/such/key")[0], "hz")
            up.proc.send_signal(signal.SIGTERM)
            assert up.wait(timeout=60)[0] == 0
            out, _ = logs.communicate(timeout=30)   # it ends with the run
    assert logs.returncode == 0
    prefixes = {line.split("]")[0].strip("[ ") for line in out.splitlines()}
    assert {"router", "world", "leader", "robot-0", "robot-1"} <= prefixes, out
    assert any(line.startswith("[world") and "finished" in line for line in out.splitlines()), out


def test_logs_of_one_process_from_a_log_directory(tmp_path):
    (tmp_path / "world.log").write_text("one\ntwo\nthree\n")
    (tmp_path / "robot-0.log").write_text("r\n")
    done, _ = swarm("logs", "world", "--logs", str(tmp_path), "--lines", "2", "--no-follow")
    assert done.returncode == 0 and done.stdout.splitlines() == ["[world] two", "[world] three"]
    assert "no log of leader" in one_error(swarm("logs", "leader", "--logs", str(tmp_path))[0], "logs")
    assert "no `swarm up` runs" in one_error(swarm("logs")[0], "logs")


def test_a_router_that_answers_before_it_takes_sessions_is_retried_not_called_a_refusal(tmp_path):
    """The port answers but nothing there speaks zenoh yet (a router starting: the
    misdiagnosis was "refused a session without credentials"); then the router comes."""
    import threading

    from swarm.transport import StopFlag, client_args, open_session
    port = free_port()
    listener = socket.socket()
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    listener.bind(("127.0.0.1", port))
    listener.listen()
    opened: dict = {}
    stop = StopFlag()

    def open_it() -> None:
        try:
            opened["session"] = open_session(client_args(f"tcp/127.0.0.1:{port}"), stop)
        except Exception as e:   # the test reports whatever it is
            opened["error"] = e

    thread = threading.Thread(target=open_it)
    thread.start()
    try:
        while True:   # zenoh's attempts reach something that is not a router yet, until the probe
            conn, _ = listener.accept()
            conn.settimeout(5.0)
            with conn:
                try:
                    probe = conn.recv(1) == b""   # the diagnosis's TCP probe says nothing and leaves
                except OSError:
                    probe = False
                if probe:
                    break
        listener.close()
        with started(swarm_command(["router", "--listen", f"tcp/127.0.0.1:{port}"]), log=tmp_path / "router.log"):
            thread.join(timeout=120)
            assert "error" not in opened, opened.get("error")
            assert not thread.is_alive(), "no session within 120 s"
            opened["session"].close()
    finally:
        stop.event.set()
        thread.join()


def test_a_process_revoked_while_it_runs_says_so_and_exits_2_when_the_router_restarts(tmp_path):
    port = free_port()
    keys = tmp_path / "keys"
    made, _ = swarm("deploy", "keys", "--robots", "1", "--router", f"tcp/127.0.0.1:{port}", "--insecure-plaintext",
                    "--out", str(keys))
    assert made.returncode == 0, made.stderr
    shown = subprocess.run([sys.executable, "-m", "swarm.cli", "scenarios", "--show", "faults", "--robots", "1"],
                           capture_output=True, text=True, timeout=60, check=True)
    (tmp_path / "one.toml").write_text(shown.stdout)
    router = ["router", "--zenoh-config", str(keys / "hosts" / "router" / "zenoh.json5")]
    with Started(tmp_path / "logs") as procs:
        procs.start("router", router)
        robot = procs.start("robot", ["robot", "--id", "0", "--scenario", str(tmp_path / "one.toml"),
                                      "--zenoh-config", str(keys / "hosts" / "robot-0" / "zenoh.json5")])
        assert procs.wait_for("robot", "waiting for the world", 60), procs.log("robot")
        revoked, _ = swarm("deploy", "revoke", "robot-0", "--out", str(keys))
        assert revoked.returncode == 0, revoked.stderr
        procs.procs["router"].terminate()
        procs.procs["router"].wait(timeout=30)
        procs.start("router", router)   # the router's new config: robot-0's password is no longer there
        assert robot.wait(timeout=60) == 2, procs.log("robot")
    said = [line for line in procs.log("robot").splitlines() if "no longer admits" in line]
    assert len(said) == 1 and "refused user 'robot-0'" in said[0], procs.log("robot")
