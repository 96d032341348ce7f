"""`swarm view` on real runs: a Foxglove WebSocket client sees the swarm live, a
recording replays to it the same way, and under --secure the viewer's
credentials publish nothing on the swarm's keys (real processes, real zenoh
and a real WebSocket client on loopback)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from processes import alive, free_port, session_as, swarm_up

from swarm.keys import Keys
from swarm.messages import Command, Event, Leader, Sense, WorldState
from swarm.tools.studies.foxglove_client import SUBPROTOCOL, watch

pytestmark = pytest.mark.integration
KEYS = Keys()
DATA = Path(__file__).resolve().parent / "data"


def _stop(up, left: str | None = None) -> None:
    """SIGTERM ends an open-ended run as its end would; every child must go with it.
    left: the process the test killed, which fails the run by name."""
    pids = up.pids()
    up.proc.send_signal(signal.SIGTERM)
    code, _, stderr = up.wait(timeout=60)
    if left:
        assert code == 1 and left in stderr, stderr
    else:
        assert code == 0, stderr
    assert not any(alive(pid) for pid in pids.values())
    assert "Traceback" not in up.log("viewer")


def test_a_foxglove_client_sees_a_realtime_laser_run_of_4_robots_live(tmp_path):
    """... and when a robot's process dies, the view goes on and counts it out."""
    port = free_port()
    with swarm_up(tmp_path, "kobuki", "--robots", "4", "--mode", "realtime", "--duration", "inf",
                  "--view", str(port)) as up:
        seen = watch(f"ws://127.0.0.1:{port}", seconds=8.0)
        os.kill(up.pids()["robot-3"], signal.SIGKILL)
        # its liveliness lease (1 s) runs out; on a busy machine that is noticed later, so look until it is
        deadline = time.monotonic() + 60
        after = watch(f"ws://127.0.0.1:{port}", seconds=2.0)
        while after.last_json["/swarm/metrics"]["robots"] != 3 and time.monotonic() < deadline:
            after = watch(f"ws://127.0.0.1:{port}", seconds=1.0)
        _stop(up, left="robot-3 left before the world's finish")
    # live: the view kept updating after the death (message rates are `swarm bench view`'s, not this test's)
    assert after.last_json["/swarm/metrics"]["robots"] == 3 and after.counts["/swarm/scene"] >= 2
    assert after.last_json["/swarm/metrics"]["tick"] > seen.last_json["/swarm/metrics"]["tick"]
    assert after.counts["/robot_0/scan"] >= 2
    assert seen.subprotocol == SUBPROTOCOL
    assert seen.schemas["/swarm/scene"] == "foxglove.SceneUpdate"
    assert seen.schemas["/tf"] == "foxglove.FrameTransforms"
    assert seen.schemas["/swarm/events"] == "foxglove.Log"
    assert {t for t, s in seen.schemas.items() if s == "foxglove.LaserScan"} == {f"/robot_{i}/scan" for i in range(4)}
    assert seen.counts["/swarm/scene"] >= 2
    assert all(seen.counts.get(f"/robot_{i}/scan", 0) >= 2 for i in range(4)), seen.counts
    metrics = seen.last_json["/swarm/metrics"]
    assert metrics["robots"] == 4 and metrics["tick"] > 0
    assert 0.0 < metrics["nearest"] < 4.0 and np.isfinite(metrics["hamiltonian"])


def test_a_recording_replays_to_foxglove_as_a_live_run_does(tmp_path):
    port = free_port()
    replay = subprocess.Popen([sys.executable, "-m", "swarm.cli", "replay", str(DATA / "golden.mcap"),
                               "--view", str(port), "--speed", "1"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        seen = watch(f"ws://127.0.0.1:{port}", seconds=2.0)
        replay.send_signal(signal.SIGTERM)
        _, stderr = replay.communicate(timeout=30)
        assert replay.returncode == 0, stderr
    finally:
        if replay.poll() is None:
            replay.kill()
            replay.communicate()
    assert seen.schemas["/swarm/scene"] == "foxglove.SceneUpdate"
    assert seen.counts["/swarm/scene"] >= 2                    # replayed, not one still frame
    assert seen.last_json["/swarm/metrics"]["hamiltonian"] is not None


def test_the_viewers_credentials_cannot_publish_on_the_swarms_keys(tmp_path):
    """--secure: the viewer's own credentials serve the view, yet every put it makes
    on the swarm's keys, and every liveliness token it declares, is refused: a
    witness that reads everything (the recorder's credentials) sees the swarm's
    own traffic on those keys and none of the viewer's, and the observer sees
    none of its tokens."""
    port = free_port()
    metrics = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "free", "--robots", "4", "--mode", "realtime", "--duration", "inf", "--secure",
                  "--metrics", str(metrics), "--view", str(port)) as up:
        up.pids()
        keys = up.logs / "keys"
        seen = watch(f"ws://127.0.0.1:{port}", seconds=2.0)      # the viewer's rights suffice to view
        with session_as(keys / "hosts/recorder/zenoh.json5") as witness, \
                session_as(keys / "hosts/observer/zenoh.json5") as watcher, \
                session_as(keys / "hosts/viewer/zenoh.json5") as viewer:
            got: dict[str, list[bytes]] = {}
            witness.declare_subscriber(KEYS.everything, lambda s: got.setdefault(str(s.key_expr), []).append(
                s.payload.to_bytes()))
            time.sleep(1.0)
            mark = 4242  # stamp_ns of every forged message, so none can be mistaken for the swarm's
            forged = {
                KEYS.cmd(0): Command(robot=0, tick=0, velocity=np.array([0.5, 0.5]), stamp_ns=mark),
                KEYS.sense(0): Sense(robot=0, tick=0, time=0.0, dt=0.1, pose=np.zeros(3), velocity=np.zeros(2),
                                     points=np.zeros((0, 2)), stamp_ns=mark),
                KEYS.leader: Leader(tick=0, time=0.0, q=np.array([50.0, 50.0]), p=np.zeros(2), stamp_ns=mark),
                KEYS.state: WorldState(tick=0, time=0.0, q=np.zeros((1, 2)), p=np.zeros((1, 2)),
                                       alive=np.ones(1, np.uint8), stamp_ns=mark),
                KEYS.events: Event(kind="collision", tick=0, stamp_ns=mark),
            }
            tokens = [viewer.liveliness().declare_token(KEYS.alive(role, i)) for role, i in
                      (("viewer", 0), ("robot", 9), ("world", 1))]
            for _ in range(30):
                for key, message in forged.items():
                    viewer.put(key, message.pack())
                time.sleep(0.03)
            time.sleep(1.0)
            present = {str(r.ok.key_expr) for r in watcher.liveliness().get(KEYS.all_alive) if r.ok is not None}
            for token in tokens:
                token.undeclare()
        _stop(up)
    assert seen.counts.get("/swarm/scene", 0) >= 2
    for key in (KEYS.cmd(0), KEYS.sense(0), KEYS.leader, KEYS.state):  # events are rare in a quiet run
        assert got.get(key), f"the witness saw none of the swarm's own messages on {key}"
    ours = {message.pack() for message in forged.values()}
    assert not any(payload in ours for payloads in got.values() for payload in payloads)
    assert KEYS.alive("world", 0) in present and KEYS.alive("robot", 0) in present
    assert not present & {KEYS.alive("viewer", 0), KEYS.alive("robot", 9), KEYS.alive("world", 1)}
    runtime = json.loads(metrics.read_text())["runtime"]
    assert runtime["drops"] == {}                              # nothing forged reached the world either
