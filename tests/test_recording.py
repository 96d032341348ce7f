"""MCAP recording, analysis, crash safety and replay, with real processes."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import check_against_recorded_schemas
from processes import Watch, free_port, observer, swarm_up

from swarm.messages import Command, Sense
from swarm.tools.record.analyze import analyze
from swarm.tools.record.mcap_file import read_recording

pytestmark = pytest.mark.integration
DATA = Path(__file__).parent / "data"


def _sim_record(path, *extra):
    subprocess.run([sys.executable, "-m", "swarm.cli", "sim", "diamond", "--record", str(path),
                    *extra], check=True, capture_output=True, timeout=300)


def test_recorded_lockstep_run_has_every_message_and_analyses_like_up_and_sim(tmp_path):
    mcap = tmp_path / "up.mcap"
    with swarm_up(tmp_path, "diamond", "--duration", "20", "--timeout", "10", "--json",
                  "--record", str(mcap)) as up:
        code, stdout, stderr = up.wait(timeout=300)
        assert code == 0, stderr
    up_metrics = json.loads(stdout)
    recording = read_recording(mcap)
    assert recording.complete
    checked = check_against_recorded_schemas(mcap)   # real processes' messages, events included
    assert checked["swarm.Event"] >= 20 + 2 and checked["swarm.Cmd"] >= 20 * 200
    seen: dict[tuple[str, int], set[int]] = {(kind, i): set() for kind in ("sense", "cmd") for i in range(20)}
    for m in recording.messages:
        if m.topic.endswith("/sense"):
            s = Sense.unpack(m.data)
            seen["sense", s.robot].add(s.tick)
        elif m.topic.endswith("/cmd"):
            c = Command.unpack(m.data)
            seen["cmd", c.robot].add(c.tick)
    for (kind, robot), ticks in seen.items():
        assert set(range(201 if kind == "sense" else 200)) <= ticks, (kind, robot)
    # per channel: sequence numbers count up from 0 without a hole
    by_topic: dict[str, list[int]] = {}
    for m in recording.messages:
        by_topic.setdefault(m.topic, []).append(m.sequence)
    assert all(seq == list(range(len(seq))) for seq in by_topic.values())
    report = analyze(mcap)
    assert report["metrics"] == up_metrics
    assert report["missing_ticks"] == {"sense": {}, "cmd": {}}
    assert report["sense_to_command_ms"]["count"] >= 20 * 200
    sim_mcap = tmp_path / "sim.mcap"
    _sim_record(sim_mcap, "--duration", "20")
    assert analyze(sim_mcap)["metrics"] == up_metrics
    schema_names = {s.name for s in read_recording(sim_mcap).schemas.values()}
    assert schema_names == {s.name for s in recording.schemas.values()} >= {"swarm.Sense", "swarm.Cmd"}


def test_a_recorder_killed_mid_run_leaves_a_readable_file(tmp_path):
    mcap = tmp_path / "cut.mcap"
    with swarm_up(tmp_path, "diamond", "--duration", "60", "--record", str(mcap)) as up:
        pids = up.pids()
        with observer(up) as session:
            Watch(session).until_tick(150)
        os.kill(pids["recorder"], signal.SIGKILL)
        code, stdout, stderr = up.wait(timeout=300)
        # the run itself finished and printed its metrics, but the recording asked for is cut short
        assert code == 1 and "min_distance" in stdout, stderr
        assert "the recorder failed (exit -9)" in stderr, stderr
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "analyze", str(mcap), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert not report["complete"]
    assert report["recovered"]["messages"] > 1000
    assert "recovered" in done.stderr and str(report["recovered"]["messages"]) in done.stderr
    assert report["metrics"]["ticks"] >= 100


def test_replay_delivers_the_same_payloads_in_the_same_order(tmp_path):
    mcap = DATA / "golden.mcap"
    expected = [(m.topic, m.data) for m in read_recording(mcap).messages]
    port = free_port()
    router = subprocess.Popen([sys.executable, "-m", "swarm.cli", "router", "--listen", f"tcp/127.0.0.1:{port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        from swarm.tools.run.children import wait_for_port
        from swarm.transport import client_args, open_session
        got, lock = [], threading.Lock()
        assert wait_for_port(port, 20.0)
        with open_session(client_args(f"tcp/127.0.0.1:{port}")) as session:
            def on(sample):
                with lock:
                    got.append((str(sample.key_expr), sample.payload.to_bytes()))
            session.declare_subscriber("swarm/**", on)
            subprocess.run([sys.executable, "-m", "swarm.cli", "replay", str(mcap), "--speed", "0",
                            "--wait-for-subscribers", "10", "--connect", f"tcp/127.0.0.1:{port}"],
                           check=True, timeout=120, capture_output=True)
            deadline = time.monotonic() + 120
            while len(got) < len(expected) and time.monotonic() < deadline:
                time.sleep(0.05)
        assert got == expected
    finally:
        os.killpg(router.pid, signal.SIGKILL)
        router.wait()


def test_foxglove_export_writes_well_known_schemas(tmp_path):
    out = tmp_path / "fox.mcap"
    subprocess.run([sys.executable, "-m", "swarm.cli", "export", "foxglove", str(DATA / "golden.mcap"), str(out)],
                   check=True, capture_output=True, timeout=120)
    recording = read_recording(out)
    assert recording.complete
    kinds = {c.topic: recording.schemas[c.schema_id].name for c in recording.channels.values()}
    assert kinds == {"/swarm/scene": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms"}
    per_topic = {t: sum(m.topic == t for m in recording.messages) for t in kinds}
    assert per_topic == {"/swarm/scene": 31, "/tf": 31}   # one per tick of the 3 s golden run
    log_times = [m.log_time for m in recording.messages if m.topic == "/tf"]
    assert log_times == sorted(log_times) and log_times[-1] - log_times[0] == 3 * 10**9


def test_sigterm_finishes_the_file(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "term.mcap"
    router = subprocess.Popen([sys.executable, "-m", "swarm.cli", "router", "--listen", endpoint],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    from swarm.tools.run.children import wait_for_port
    assert wait_for_port(port, 20.0)   # a client cannot start before its router listens
    recorder = subprocess.Popen([sys.executable, "-m", "swarm.cli", "record", "--out", str(out),
                                 "--connect", endpoint], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)
    try:
        from swarm.transport import client_args, open_session
        with open_session(client_args(endpoint)) as session:
            deadline = time.monotonic() + 30
            while not list(session.liveliness().get("swarm/alive/recorder/*")):
                assert time.monotonic() < deadline, "recorder never came up"
                time.sleep(0.1)
            for k in range(500):
                session.put("swarm/robot/3/cmd", Command(robot=3, tick=k, velocity=np.zeros(2)).pack())
            time.sleep(1.0)
        recorder.send_signal(signal.SIGTERM)
        assert recorder.wait(timeout=10) == 0
        recording = read_recording(out)
        assert recording.complete and len(recording.messages) == 500
        assert [Command.unpack(m.data).tick for m in recording.messages] == list(range(500))
    finally:
        for proc in (recorder, router):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_foxglove_export_of_a_laser_run_has_a_laser_scan_per_robot(tmp_path):
    mcap, out = tmp_path / "kobuki.mcap", tmp_path / "fox.mcap"
    subprocess.run([sys.executable, "-m", "swarm.cli", "sim", "kobuki", "--duration", "2",
                    "--record", str(mcap)], check=True, capture_output=True, timeout=300)
    subprocess.run([sys.executable, "-m", "swarm.cli", "export", "foxglove", str(mcap), str(out)],
                   check=True, capture_output=True, timeout=120)
    recording = read_recording(out)
    scans = {c.topic for c in recording.channels.values()
             if recording.schemas[c.schema_id].name == "foxglove.LaserScan"}
    assert scans == {f"/robot_{i}/scan" for i in range(8)}
    assert sum(m.topic == "/robot_0/scan" for m in recording.messages) == 21


def test_a_recording_that_ends_on_a_state_without_its_leader_still_has_final_errors(tmp_path):
    """A recorder killed between a state and the leader's answer: the final
    errors come from the last state that has its leader, H from every tick that has one."""
    from swarm.tools.record.mcap_file import RecordingWriter, read_recording
    golden = read_recording(DATA / "golden.mcap")
    last_leader = max(i for i, m in enumerate(golden.messages) if m.topic.endswith("/leader"))
    cut = tmp_path / "cut.mcap"
    writer = RecordingWriter(cut, golden.metadata["swarm"])
    for i, m in enumerate(golden.messages):
        if i != last_leader:
            writer.add(m.topic, m.data, m.log_time, m.publish_time)
    writer.close()
    report = analyze(cut)
    full = analyze(DATA / "golden.mcap")
    assert report["metrics"]["ticks"] == full["metrics"]["ticks"]
    assert np.isfinite(report["metrics"]["final_velocity_error"]), report["metrics"]
    assert report["hamiltonian"]["last"] is not None and np.isfinite(report["hamiltonian"]["last"])
