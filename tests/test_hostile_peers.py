"""Hostile peers on the slow keys and the run's end: real
routers, worlds, robots and recorders on loopback, attacked with a peer's own session."""

from __future__ import annotations

import json
import math
import signal
import time

import pytest
import zenoh
from processes import Started, alive, free_port, observer, session_as, swarm_up

from swarm.connection import ConnectionFailed
from swarm.keys import BURST, CHANNELS, ROLES, TICK, Keys
from swarm.messages import Event, Hello, Run, WorldState
from swarm.tools.record.mcap_file import read_recording
from swarm.tools.run.children import wait_for_port
from swarm.transport import Drops, client_args, decoding_callback, open_session, rate_limits

KEYS = Keys()


def _router(started: Started, *args: str) -> str:
    """A `swarm router` on a free loopback port, once it listens; its endpoint."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    started.start("router", ["router", "--listen", endpoint, *args])
    assert wait_for_port(port, 20.0), started.log("router")
    return endpoint


def _limited(rules: list[dict]) -> dict[str, float]:
    [rule] = rules
    return {r["key_expr"]: r["freq"] for r in rule["rules"]}


@pytest.mark.parametrize("per_second", [40.0, None], ids=["realtime", "lockstep"])
def test_every_key_any_role_may_write_has_a_router_limit(per_second):
    """Walks the key table: every key each role's processes publish, in a run of 3
    robots, has a positive, finite router limit, but a tick key in lockstep (no tick
    rate; the world's per-tick budget) and a burst key, which only the world writes."""
    limits = _limited(rate_limits(KEYS, 3, per_second))
    for channel in CHANNELS:
        assert channel.pace in (TICK, BURST) or (isinstance(channel.pace, float) and channel.pace > 0), channel
        assert channel.pace != BURST or channel.writer == "world", "only the world may write a burst key"
    for role in ROLES:
        for ident in ([0, 1, 2] if role == "robot" else [0]):
            for written in KEYS.writes(role, ident):   # the world writes every robot's sense: "*"
                for key in [written.replace("*", str(i)) for i in range(3)] if "*" in written else [written]:
                    found = KEYS.channel_of(key)
                    assert found is not None, (role, key)   # a key a role writes is a declared channel
                    if found.pace == BURST or (found.pace == TICK and per_second is None):
                        continue
                    assert key in limits and 0 < limits[key] < math.inf, (role, key)
    assert limits[KEYS.hello(2)] < limits.get(KEYS.cmd(2), math.inf), "a hello's limit is its own slow rate"


def _flood(session, key: str, payload: bytes, seconds: float) -> int:
    publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    sent, start = 0, time.monotonic()
    while time.monotonic() - start < seconds:
        publisher.put(payload)
        sent += 1
    return sent


def _hello(robot: int, size: int = 0) -> bytes:
    return Hello(robot=robot, run=0, mode="realtime", digest="x" * size, host="h", pid=1, version="v",
                 role="robot").pack()


@pytest.mark.integration
def test_the_router_drops_a_flood_on_a_robots_own_hello_key_in_lockstep_too(tmp_path):
    """`swarm router --robots N` without --rate-limit (lockstep) still limits robot 2's
    hello key: of a 2 s flood, a subscriber behind the router gets a handful."""
    with Started(tmp_path) as started:
        endpoint = _router(started, "--robots", "3")
        with open_session(client_args(endpoint)) as watcher, open_session(client_args(endpoint)) as attacker:
            got = []
            watcher.declare_subscriber(KEYS.hello(2), lambda sample: got.append(1))
            time.sleep(0.5)
            sent = _flood(attacker, KEYS.hello(2), _hello(2), 2.0)
            time.sleep(0.5)
    assert sent > 1000 and 0 < len(got) < 0.01 * sent, (sent, len(got))


def _announcements(session) -> list[Run]:
    runs: list[Run] = []
    session.declare_subscriber(KEYS.run, decoding_callback(Run, Drops("test"), lambda run, _k: runs.append(run)))
    return runs


def _wait(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


@pytest.mark.integration
def test_a_forged_finish_of_the_current_run_ends_nothing(tmp_path):
    """Unsecured: a `Run(phase="finished")` with the current run's id, from a process
    that is not the world, while the world runs: the leader and every robot stay, the
    run finishes with every command expected, exit 0; the robots count the forged
    announcements nowhere but keep following the world."""
    metrics = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "faults", "--open", "--robots", "4", "--mode", "realtime", "--duration", "6",
                  "--metrics", str(metrics)) as up:
        pids = up.pids()
        with observer(up) as session:
            runs = _announcements(session)
            _wait(lambda: any(r.phase == "running" for r in runs), 60, "the run never started")
            running = next(r for r in runs if r.phase == "running")
            forged = Run(run=running.run, phase="finished", mode=running.mode, tick=running.tick, dt=running.dt,
                         timeout=running.timeout, robots=running.robots, digest=running.digest, host=running.host,
                         pid=running.pid, version=running.version)
            publisher = session.declare_publisher(KEYS.run)
            for _ in range(5):
                publisher.put(forged.pack())
                time.sleep(0.1)
            time.sleep(1.0)
            assert all(alive(pid) for name, pid in pids.items()), "a process left on a forged finish"
            code, _, stderr = up.wait(timeout=120)
    assert code == 0, stderr
    runtime = json.loads(metrics.read_text())["runtime"]
    assert runtime["expected_commands"] == 4 * 60, runtime     # 4 robots, 6 s of 0.1 s ticks
    for i in range(4):
        assert "the world finished run" in up.log(f"robot-{i}")
    assert "the world finished run" in up.log("leader")


@pytest.mark.integration
def test_a_robot_follows_no_run_announced_before_a_world_exists(tmp_path):
    """A forged announcement on a router with no world: the robot does not follow it
    (and counts it as 'no world'); once a real world starts, it follows that one."""
    with Started(tmp_path) as started:
        endpoint = _router(started)
        robot = started.start("robot", ["robot", "--id", "0", "--scenario", "faults", "--connect", endpoint])
        assert started.wait_for("robot", "waiting for the world", 30)
        with open_session(client_args(endpoint)) as forger:
            publisher = forger.declare_publisher(KEYS.run)
            forged = Run(run=12345, phase="running", mode="realtime", tick=0, dt=0.1, timeout=2.0, robots=1,
                         digest="d", host="h", pid=1, version="v")
            for _ in range(10):
                publisher.put(forged.pack())
                time.sleep(0.1)
        time.sleep(0.5)
        assert "following run" not in started.log("robot"), started.log("robot")
        robot.send_signal(signal.SIGTERM)
        robot.wait(timeout=30)
    drops = json.loads(started.log("robot").strip().splitlines()[-1])["drops"]
    assert drops.get("no world", 0) >= 1, drops


@pytest.mark.integration
def test_a_hello_flood_reaching_the_world_is_dropped_and_the_world_ticks_on(tmp_path):
    """A flood of hellos the router does not know the key of (robot 99's, beyond the
    run's robots) reaches the world itself: it keeps ticking through it, the run ends
    with no command late in lockstep, exit 0, and the world counts the flood as dropped."""
    metrics = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "faults", "--open", "--robots", "3", "--duration", "300", "--metrics", str(metrics)) as up:
        up.pids()
        with observer(up) as session:
            ticks: list[int] = []
            session.declare_subscriber(KEYS.state, decoding_callback(
                WorldState, Drops("test"), lambda state, _k: ticks.append(state.tick)))
            _wait(lambda: len(ticks) > 10, 60, "the run never started")
            before = ticks[-1]
            sent = _flood(session, KEYS.hello(99), _hello(99), 3.0)
            during = ticks[-1] - before
        code, _, stderr = up.wait(timeout=300)
    assert code == 0, stderr
    runtime = json.loads(metrics.read_text())["runtime"]
    assert runtime["late_commands"] == 0 and runtime["expected_commands"] == 3 * 3000, runtime
    assert during > 0, "the world stopped ticking during the flood"
    assert sent > 1000 and runtime["drops"].get("unknown robot", 0) + runtime["drops"].get("over budget", 0) >= 1, \
        (sent, runtime["drops"])


@pytest.mark.integration
def test_the_recorder_bounds_sizes_and_rates_and_ends_only_on_the_worlds_events_key(tmp_path):
    """`swarm record --until-finished` beside a router: 1 MiB hellos, a flood of small
    ones and a 'finished' event on a key that only ends like the world's events key.
    The file grows by none of the big ones and a bounded number of the small ones, the
    recorder does not stop on the forged event, and its drops are in the file."""
    out = tmp_path / "run.mcap"
    with Started(tmp_path) as started:
        endpoint = _router(started)
        recorder = started.start("recorder", ["record", "--out", str(out), "--until-finished", "--connect", endpoint])
        with open_session(client_args(endpoint)) as attacker:
            _wait(lambda: "recording" in started.log("recorder"), 30, "the recorder never started")
            time.sleep(0.5)
            # blocking, so that zenoh's own queues drop none of them on the way (it drops by default)
            big = attacker.declare_publisher(KEYS.hello(99), congestion_control=zenoh.CongestionControl.BLOCK)
            for _ in range(20):
                big.put(_hello(99, 1024 * 1024))
            sent = _flood(attacker, KEYS.hello(98), _hello(98), 2.0)
            attacker.put("swarm/robot/0/x/world/events",
                         Event(kind="finished", tick=0, robot=-1, detail={}).pack())
            time.sleep(1.0)
            assert recorder.poll() is None, "the recorder stopped on a forged 'finished' event"
        recorder.send_signal(signal.SIGTERM)
        assert recorder.wait(timeout=30) == 0, started.log("recorder")
    recording = read_recording(out)
    topics = [m.topic for m in recording.messages]
    assert KEYS.hello(99) not in topics
    small = topics.count(KEYS.hello(98))
    assert 0 < small < 0.05 * sent, (small, sent)
    drops = {reason: int(n) for reason, n in recording.metadata["drops"].items()}
    # what reached the recorder of the 20 big ones was refused (none is in the file, above)
    assert 1 <= drops["too large"] <= 20 and drops["over budget"] >= 1, drops


@pytest.mark.integration
def test_by_default_a_local_process_not_of_the_run_cannot_join_or_end_it(tmp_path):
    """`swarm up`, by default (a password per process, made for the run): a local session
    without the run's passwords is refused by the router; robot 2's own password may not announce the run's end; the run
    finishes whole, exit 0."""
    metrics = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "faults", "--robots", "3", "--mode", "realtime", "--duration", "5",
                  "--metrics", str(metrics)) as up:
        pids = up.pids()
        with pytest.raises(ConnectionFailed):
            open_session(client_args(up.endpoint)).close()
        hosts = up.logs / "keys" / "hosts"
        with session_as(hosts / "observer" / "zenoh.json5") as watcher, \
                session_as(hosts / "robot-2" / "zenoh.json5") as robot_2:
            runs = _announcements(watcher)
            _wait(lambda: any(r.phase == "running" for r in runs), 60, "the run never started")
            running = next(r for r in runs if r.phase == "running")
            for _ in range(5):
                robot_2.put(KEYS.run, Run(run=running.run, phase="finished", mode=running.mode, tick=0,
                                          dt=running.dt, timeout=running.timeout, robots=running.robots,
                                          digest=running.digest, host="h", pid=1, version="v").pack())
                time.sleep(0.1)
            time.sleep(0.5)
            assert all(alive(pid) for pid in pids.values()), "a process left on a forged finish"
        code, _, stderr = up.wait(timeout=120)
    assert code == 0, stderr
    assert json.loads(metrics.read_text())["runtime"]["expected_commands"] == 3 * 50
