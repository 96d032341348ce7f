"""The distributed runtime: real processes over real zenoh on loopback."""

import json
import os
import signal
import time

import msgpack
import numpy as np
import pytest
from conftest import SCENARIOS, encode_array
from processes import KEYS, Watch, alive, compare_to_sim, observer, swarm_up

from swarm.messages import Command, Event, Leader, Sense, WorldState
from swarm.world.engine import simulate
from swarm.world.scenario import load_scenario

pytestmark = pytest.mark.integration


def test_lockstep_up_equals_sim_on_every_tick(tmp_path, diamond):
    out = tmp_path / "up.npz"
    # a generous lockstep timeout: a loaded CI machine must not make a robot "late"
    with swarm_up(tmp_path, "diamond", "--mode", "lockstep", "--timeout", "10", "--json",
                  "--out", str(out)) as up:
        code, stdout, stderr = up.wait(timeout=600)
        assert code == 0, stderr
    result = simulate(diamond)
    compare_to_sim(out, result)
    assert json.loads(stdout) == result.metrics


def test_a_killed_robot_stays_as_a_body_and_the_others_avoid_it(tmp_path):
    out = tmp_path / "up.npz"
    with swarm_up(tmp_path, "diamond", "--duration", "60", "--json", "--out", str(out)) as up:
        pids = up.pids()
        with observer(up) as session:
            watch = Watch(session)
            watch.until_tick(100)
            os.kill(pids["robot-7"], signal.SIGKILL)
            code, stdout, stderr = up.wait(timeout=300)
            lost = watch.kinds("lost")
        # the run goes on to its end, and then says it was not the run asked for
        assert code == 1 and "robot-7 left before the world's finish" in stderr, stderr
    metrics = json.loads(stdout)
    assert [e.robot for e in lost] == [7]
    killed_at = lost[0].tick
    data = np.load(out)
    # motionless from the tick it was reported lost
    assert np.all(data["q"][killed_at + 1:, 7] == data["q"][killed_at + 1, 7])
    assert metrics["collisions"] == 0 and metrics["min_distance"] > 0.3
    others = np.delete(data["p"][-1], 7, axis=0)
    assert np.median(np.linalg.norm(others, axis=1)) > 0.05   # still flocking, not stopped
    assert "robot 7 lost" in up.log("world")


def test_bad_input_is_dropped_and_counted_and_nothing_else_is_lost(tmp_path, diamond):
    out = tmp_path / "up.npz"
    metrics_file = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "diamond", "--open", "--duration", "20", "--timeout", "10", "--out", str(out),
                  "--metrics", str(metrics_file)) as up:
        with observer(up) as session:
            watch = Watch(session)
            watch.until_tick(20)
            cmd = msgpack.unpackb(Command(robot=0, tick=5, velocity=np.zeros(2)).pack())
            sense = msgpack.unpackb(Sense(robot=3, tick=5, time=0.5, dt=0.1, pose=np.zeros(3),
                                          velocity=np.zeros(2), points=np.zeros((0, 2))).pack())
            nan = encode_array(np.array([np.nan, 0.0]))
            for message, key in ((cmd, KEYS.cmd(0)), (sense, KEYS.sense(3))):
                session.put(key, b"\xc1\xc1\xc1 definitely not msgpack")
                session.put(key, msgpack.packb({**message, "v": 99}))
                session.put(key, msgpack.packb({**message, "velocity": nan}))
                session.put(key, msgpack.packb({k: v for k, v in message.items() if k != "velocity"}))
                session.put(key, msgpack.packb(message)[:-3])          # truncated
            # well-formed messages whose id does not match the key they came on
            session.put(KEYS.cmd(1), Command(robot=2, tick=watch.tick, velocity=np.ones(2)).pack())
            session.put(KEYS.sense(3), Sense(robot=4, tick=10**6, time=0.5, dt=0.1, pose=np.zeros(3),
                                             velocity=np.zeros(2), points=np.zeros((0, 2))).pack())
            code, _, stderr = up.wait(timeout=300)
        assert code == 0, stderr
    runtime = json.loads(metrics_file.read_text())["runtime"]
    world_drops = runtime["drops"]
    for reason in ("not msgpack", "wrong version", "not finite", "missing field", "id mismatch"):
        assert world_drops.get(reason, 0) >= 1, (reason, world_drops)
    robot_drops = json.loads(up.log("robot-3").strip().splitlines()[-1])["drops"]
    for reason in ("not msgpack", "wrong version", "not finite", "missing field", "id mismatch"):
        assert robot_drops.get(reason, 0) >= 1, (reason, robot_drops)
    assert runtime["late_commands"] == 0
    # nothing that mattered was lost: the run is still the in-process run
    compare_to_sim(out, simulate(diamond.with_duration(20.0)))


def _garbage(message: dict, seed: int) -> list[bytes]:
    """Bad payloads built from one valid message: random bytes, truncations,
    wrong versions and types, NaN / Inf, a huge array, wrong containers."""
    rng = np.random.default_rng(seed)
    packed = msgpack.packb(message)
    variants = [{**message, "v": 99}, {**message, "type": "nonsense"}, {**message, "tick": "five"},
                {**message, "tick": -3}, [1, 2, 3], None, {}]
    array = next((k for k, v in message.items() if isinstance(v, dict) and "shape" in v), None)
    if array is not None:
        shape = message[array]["shape"]
        variants += [{**message, array: encode_array(np.full(shape, np.nan))},
                     {**message, array: encode_array(np.full(shape, np.inf))},
                     {**message, array: {"dtype": "<f8", "shape": [2_000_000_000, 2], "data": b""}}]
    return ([rng.bytes(n) for n in (0, 1, 7, 300)] + [msgpack.packb(x) for x in variants]
            + [packed[:len(packed) // 2], packed[:-1]])


def test_every_subscriber_drops_and_counts_garbage_and_the_run_is_unchanged(tmp_path, diamond):
    """Garbage on every key of the contract while a recorded lockstep run goes on:
    world (cmd, leader), robot 3 (sense, which carries γ: a robot reads no leader key), leader (state), swarm up and
    the recorder (state, events). Each drop is counted once per subscriber."""
    out, metrics_file, mcap = tmp_path / "up.npz", tmp_path / "metrics.json", tmp_path / "run.mcap"
    with swarm_up(tmp_path, "diamond", "--open", "--duration", "20", "--timeout", "10", "--out", str(out),
                  "--metrics", str(metrics_file), "--record", str(mcap)) as up:
        pids = up.pids()
        with observer(up) as session:
            watch = Watch(session)
            watch.until_tick(20)
            valid = {
                KEYS.cmd(0): Command(robot=0, tick=5, velocity=np.zeros(2)),
                KEYS.sense(3): Sense(robot=3, tick=5, time=0.5, dt=0.1, pose=np.zeros(3), velocity=np.zeros(2),
                                     points=np.zeros((1, 2))),
                KEYS.leader: Leader(tick=5, time=0.5, q=np.zeros(2), p=np.zeros(2)),
                KEYS.state: WorldState(tick=5, time=0.5, q=np.zeros((20, 2)), p=np.zeros((20, 2)),
                                       alive=np.ones(20, np.uint8)),
                KEYS.events: Event(kind="late", tick=5, robot=1),
            }
            sent = {}
            for seed, (key, message) in enumerate(valid.items()):
                garbage = _garbage(msgpack.unpackb(message.pack()), seed)
                for payload in garbage:
                    session.put(key, payload)
                sent[key] = len(garbage)
            # well-formed, but on another robot's key
            session.put(KEYS.cmd(1), Command(robot=2, tick=watch.tick, velocity=np.ones(2)).pack())
            session.put(KEYS.sense(3), Sense(robot=4, tick=10**6, time=0.5, dt=0.1, pose=np.zeros(3),
                                             velocity=np.zeros(2), points=np.zeros((0, 2))).pack())
            time.sleep(1.0)
            assert all(alive(pid) for pid in pids.values()), "a subscriber died of garbage"
            code, _, stderr = up.wait(timeout=300)
        assert code == 0, stderr
    world = json.loads(metrics_file.read_text())["runtime"]["drops"]
    assert sum(world.values()) == sent[KEYS.cmd(0)] + sent[KEYS.leader] + 1, world
    assert world["id mismatch"] == 1 and world["not finite"] == 4 and world["wrong version"] == 4
    robot = json.loads(up.log("robot-3").strip().splitlines()[-1])["drops"]
    assert sum(robot.values()) == sent[KEYS.sense(3)] + 1, robot
    leader = json.loads(up.log("leader").strip().splitlines()[-1])["drops"]
    assert sum(leader.values()) == sent[KEYS.state], leader
    # the recorder keeps what was on the wire; analyze says what would not decode
    from swarm.tools.record.analyze import analyze
    report = analyze(mcap)
    bad = {kind: sum(reasons.values()) for kind, reasons in report["undecodable"].items()}
    assert bad == {"cmd": sent[KEYS.cmd(0)], "sense": sent[KEYS.sense(3)], "leader": sent[KEYS.leader],
                   "state": sent[KEYS.state], "event": sent[KEYS.events]}
    assert report["metrics"] == simulate(diamond.with_duration(20.0)).metrics
    compare_to_sim(out, simulate(diamond.with_duration(20.0)))


def test_sigterm_stops_every_child(tmp_path):
    """swarm up exits 128 + SIGTERM and leaves no child behind (how fast is benchmarked, not tested)."""
    with swarm_up(tmp_path, "diamond", "--duration", "300") as up:
        pids = up.pids()
        with observer(up) as session:
            Watch(session).until_tick(5)
        up.proc.send_signal(signal.SIGTERM)
        code, _, _ = up.wait(timeout=120)
        assert code == 128 + signal.SIGTERM
        # swarm up waits for its children before it exits; a short grace for the kernel to reap them
        deadline = time.monotonic() + 30
        while any(alive(p) for p in pids.values()):
            assert time.monotonic() < deadline, [n for n, p in pids.items() if alive(p)]
            time.sleep(0.05)


def test_lockstep_up_with_noisy_laser_scans_equals_sim(tmp_path):
    """Range noise is seeded per robot and tick, so the world server and the engine draw the same."""
    text = (SCENARIOS / "diamond_lidar.toml").read_text().replace("noise_std = 0.0", "noise_std = 0.01")
    scenario_file = tmp_path / "noisy_lidar.toml"
    scenario_file.write_text(text)
    out = tmp_path / "up.npz"
    with swarm_up(tmp_path, str(scenario_file), "--duration", "40", "--timeout", "10", "--json",
                  "--out", str(out)) as up:
        code, stdout, stderr = up.wait(timeout=600)
        assert code == 0, stderr
    result = simulate(load_scenario(scenario_file).with_duration(40.0))
    compare_to_sim(out, result)
    assert json.loads(stdout) == result.metrics


def test_lockstep_up_with_kobuki_unicycles_equals_sim(tmp_path):
    out = tmp_path / "up.npz"
    with swarm_up(tmp_path, "kobuki", "--duration", "40", "--seed", "3", "--timeout", "10",
                  "--json", "--out", str(out)) as up:
        code, stdout, stderr = up.wait(timeout=600)
        assert code == 0, stderr
    result = simulate(load_scenario("kobuki").with_duration(40.0).with_seed(3))
    compare_to_sim(out, result)
    assert json.loads(stdout) == result.metrics


def test_when_the_leader_dies_the_robots_come_to_rest(tmp_path):
    out = tmp_path / "up.npz"
    with swarm_up(tmp_path, "free", "--mode", "realtime", "--duration", "28", "--out", str(out)) as up:
        pids = up.pids()
        with observer(up) as session:
            watch = Watch(session)
            watch.until_tick(80)
            os.kill(pids["leader"], signal.SIGKILL)
            killed_at = watch.tick
            watch.until_tick(killed_at + 100)
            assert all(alive(pid) for name, pid in pids.items() if name != "leader")   # no survivor crashed
            code, _, stderr = up.wait(timeout=300)
            assert not watch.kinds("collision")
        assert code == 1 and "leader left before the world's finish" in stderr, stderr
    p = np.load(out)["p"]
    speed = np.linalg.norm(p, axis=2)
    assert np.median(speed[killed_at - 5]) > 0.05          # flocking with the leader before
    assert np.max(speed[-1]) < 0.01                        # at rest 20 s later, not drifting on


def test_in_lockstep_without_a_leader_the_ticks_go_on_counted_and_the_robots_come_to_rest(tmp_path):
    """The leader SIGKILLed in lockstep: the world waits for γ at most --timeout a tick, and
    not at all once the leader's token is gone; it counts the ticks whose senses went out
    without their γ, and the robots brake on the stale one they have."""
    out, metrics = tmp_path / "up.npz", tmp_path / "metrics.json"
    with swarm_up(tmp_path, "free", "--mode", "lockstep", "--duration", "30", "--timeout", "0.5",
                  "--out", str(out), "--metrics", str(metrics)) as up:
        pids = up.pids()
        with observer(up) as session:
            watch = Watch(session)
            watch.until_tick(50)
            os.kill(pids["leader"], signal.SIGKILL)
            code, _, stderr = up.wait(timeout=300)
    assert code == 1 and "leader left before the world's finish" in stderr, stderr
    runtime = json.loads(metrics.read_text())["runtime"]
    assert runtime["late_gamma_ticks"] >= 1 and runtime["late_commands"] == 0, runtime
    p = np.load(out)["p"]
    assert len(p) == 301                                   # every tick ran
    assert np.max(np.linalg.norm(p[-1], axis=1)) < 0.01    # at rest, not drifting on


def test_a_hung_robot_is_reported_lost_and_no_other(tmp_path):
    """SIGSTOP robot 5: its liveliness lease runs out and the world reports it lost. How soon
    (about the 1 s lease) is a latency: the "lost after" column of `swarm faults` measures it."""
    with swarm_up(tmp_path, "diamond", "--mode", "realtime", "--duration", "inf") as up:
        pids = up.pids()
        with observer(up) as session:
            watch = Watch(session)
            watch.until_tick(30)
            os.kill(pids["robot-5"], signal.SIGSTOP)
            stopped = time.monotonic()
            deadline = stopped + 60
            while not watch.kinds("lost") and time.monotonic() < deadline:
                time.sleep(0.02)
            noticed = time.monotonic() - stopped
            os.kill(pids["robot-5"], signal.SIGCONT)
            seen = watch.tick
            watch.until_tick(seen + 20)   # the others, and robot 5 back, run on; then the run is ended
            os.kill(up.proc.pid, signal.SIGTERM)
            code, _, stderr = up.wait(timeout=300)
            lost = watch.kinds("lost")
        assert code == 0, stderr
    assert [e.robot for e in lost][:1] == [5]
    print(f"hung robot noticed after {noticed:.2f} s")
