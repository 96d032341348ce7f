"""The fault tools themselves: plans, the report's arithmetic, and the proxy on real sockets."""

import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from conftest import ROOT

from swarm.config import ConfigError
from swarm.messages import Event, WorldState
from swarm.tools.faults import hosts
from swarm.tools.faults.plan import load_plan
from swarm.tools.faults.proxy import HANDSHAKE_FRAMES, FaultProxy, LinkFaults
from swarm.tools.faults.report import Injected, Sample, _lost, _recovery, report
from swarm.world.scenario import load_scenario

PARTITION = '[[fault]]\nkind = "partition"\ntarget = "robot-3"\nat = 15.0\nduration = 5.0\n'


def _plan(tmp_path, text):
    path = tmp_path / "plan.toml"
    path.write_text(text)
    return load_plan(path)


def test_every_shipped_plan_loads():
    plans = sorted((ROOT / "scenarios" / "plans").glob("*.toml"))
    assert plans
    for path in plans:
        assert load_plan(path).faults


@pytest.mark.parametrize("text, message", [
    (PARTITION + PARTITION.replace("at = 15.0", "at = 18.0"), "fault[1].at: 18 s is before the previous"),
    (PARTITION.replace("robot-3", "world"), "fault[0].target: a partition fault is on a robot's link"),
    (PARTITION.replace("robot-3", "robot-x"), "fault[0].target: expected robot-<i>"),
    (PARTITION.replace("partition", "meteor"), "fault[0].kind: must be one of"),
    (PARTITION.replace("duration = 5.0", ""), "fault[0].duration: missing"),
    (PARTITION.replace('"partition"', '"degrade"') + "delay_ms = 10\njitter_ms = 20\n",
     "fault[0].jitter_ms: must not exceed delay_ms"),
    (PARTITION.replace('"partition"', '"degrade"') + "loss = 1.5\n", "fault[0].loss: must be at most 1"),
    (PARTITION + "colour = 1\n", "fault[0].colour: unknown key"),
    ("tolerance = 0.02\n", "fault: missing"),
    ('[[fault]]\nkind = "kill"\ntarget = "router"\nat = 1.0\n', "fault[0].restart_after: a run cannot go on"),
])
def test_bad_plans_name_the_key(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        _plan(tmp_path, text)


def test_a_plan_is_checked_against_the_run(tmp_path):
    plan = _plan(tmp_path, PARTITION)
    with pytest.raises(ConfigError, match="the scenario has 3 robots"):
        plan.validate_for(robots=3, duration=60.0, recording=False)
    with pytest.raises(ConfigError, match="after the run"):
        plan.validate_for(robots=8, duration=18.0, recording=False)
    recorder = _plan(tmp_path, '[[fault]]\nkind = "kill"\ntarget = "recorder"\nat = 1.0\n')
    with pytest.raises(ConfigError, match="needs --record"):
        recorder.validate_for(robots=8, duration=60.0, recording=False)


def test_a_bad_plan_fails_the_command_in_one_line(tmp_path):
    path = tmp_path / "plan.toml"
    path.write_text(PARTITION.replace("robot-3", "robot-30"))
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "faults", str(ROOT / "scenarios" / "faults.toml"),
                           "--plan", str(path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"swarm faults: error: {path}: fault[0].target: 'robot-30', but the scenario has 8 robots"]


# ---- the report ----

def _state(tick, p, alive=None, late=None, losses=None):
    n = len(p)
    counts = lambda c: np.zeros(n, np.uint32) if c is None else np.asarray(c, np.uint32)  # noqa: E731
    return WorldState(tick=tick, time=tick * 0.1, q=np.arange(2 * n, dtype=float).reshape(n, 2) * 3.0,
                      p=np.asarray(p, float),
                      alive=np.ones(n, np.uint8) if alive is None else np.asarray(alive, np.uint8),
                      late=counts(late),
                      losses=counts(losses))


def test_recovery_is_when_the_lasting_consensus_began():
    together, apart = [[0.1, 0.0], [0.1, 0.0]], [[0.1, 0.0], [0.0, 0.0]]
    samples = ([Sample(0.1 * k, _state(k, together)) for k in range(10)]
               + [Sample(0.1 * k, _state(k, apart)) for k in range(10, 20)]
               + [Sample(0.1 * k, _state(k, together)) for k in range(20, 50)])
    expected = np.ones(2, bool)
    assert _recovery(samples, expected, 0.02, 1.0) == pytest.approx(2.0)
    assert _recovery(samples, expected, 0.02, 3.0) is None          # it lasted 2.9 s only
    # a robot that should be running but is not alive is no consensus
    gone = [Sample(s.t, _state(s.state.tick, together, alive=[1, 0])) for s in samples]
    assert _recovery(gone, expected, 0.02, 1.0) is None
    # a gap in what the observer saw breaks a streak
    gap = [s for s in samples if not 2.5 <= s.t < 3.2]
    assert _recovery(gap, expected, 0.02, 1.0) == pytest.approx(3.2)


def test_lost_commands_are_the_increments_of_the_late_counts_across_a_world_restart():
    counts = [[0, 0], [1, 0], [3, 2], [0, 1], [2, 1]]   # the world restarted before the 4th
    ticks = [5, 6, 7, 0, 1]
    samples = [Sample(i, _state(t, [[0, 0], [0, 0]], late=c))
               for i, (t, c) in enumerate(zip(ticks, counts, strict=False))]
    assert _lost(samples) == 1 + 4 + 1 + 2


def test_robots_lost_while_the_observer_was_cut_off_are_affected():
    """A router restart: the observer sees no lost / joined events, only the world's loss counts rise."""
    scenario = load_scenario(ROOT / "scenarios" / "faults.toml")
    n = scenario.robots.count
    moving = [[0.1, 0.0]] * n
    before = [Sample(0.1 * k, _state(k, moving)) for k in range(50)]
    after = [Sample(0.1 * k, _state(k, moving, losses=[1] * (n - 1) + [0])) for k in range(70, 100)]
    router = load_plan(ROOT / "scenarios" / "plans" / "router.toml").faults[0]
    rows = report(before + after, [], [Injected(None, 0.0, 0.0), Injected(router, 5.0, 6.0)], 9.95, scenario,
                  tolerance=0.04, hold=1.0)
    assert rows[0]["robots_affected"] == [] and rows[1]["robots_affected"] == list(range(n - 1))


def test_report_rows():
    scenario = load_scenario(ROOT / "scenarios" / "faults.toml")
    n = scenario.robots.count
    moving = [[0.1, 0.0]] * n
    samples = [Sample(0.1 * k, _state(k, moving)) for k in range(100)]
    events = [(5.05, Event(kind="stopped", tick=50, robot=3)), (5.5, Event(kind="lost", tick=55, robot=3)),
              (7.0, Event(kind="joined", tick=70, robot=3)), (7.5, Event(kind="collision", tick=75, robot=3))]
    rows = report(samples, events, [Injected(None, 0.0, 0.0), Injected(load_plan(
        ROOT / "scenarios" / "plans" / "partition.toml").faults[0], 5.0, 6.0, frames_dropped=4)],
        9.95, scenario, tolerance=0.02, hold=1.0)
    assert [r["robots_affected"] for r in rows] == [[], [3]]
    assert [r["collisions"] for r in rows] == [0, 1]
    assert rows[0]["recovery_s"] == 0.0 and rows[1]["recovery_s"] == 0.0
    assert rows[1]["frames_dropped"] == 4 and rows[1]["states_seen"] == 50
    assert rows[1]["speed_end"] == pytest.approx(0.1)
    assert rows[1]["lost_after_s"] == 0.5 and rows[1]["rejoined_after_s"] == 1.0
    assert rows[0]["min_distance"] is None   # robots 4.2 m apart: nothing within r


# ---- the proxy, on real sockets ----

class FramedEcho:
    """A TCP server that sends back every zenoh-framed batch it receives."""

    def __init__(self):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            threading.Thread(target=self._echo, args=(conn,), daemon=True).start()

    @staticmethod
    def _echo(conn):
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)


def _frame(i: int, size: int = 20) -> bytes:
    body = i.to_bytes(4, "little") + bytes(size - 4)
    return len(body).to_bytes(2, "little") + body


def _read_frames(sock, count, timeout, done=None):
    """Frames as they come back, until `count` of them (or `done(frames)`), or no byte for `timeout` s."""
    sock.settimeout(timeout)
    out: list[tuple[float, int]] = []
    buf = b""
    try:
        while len(out) < count and not (done and done(out)):
            chunk = sock.recv(65536)
            if not chunk:
                break
            buf += chunk
            while len(buf) >= 2 and len(buf) >= 2 + int.from_bytes(buf[:2], "little"):
                n = int.from_bytes(buf[:2], "little")
                out.append((time.monotonic(), int.from_bytes(buf[2:6], "little")))
                buf = buf[2 + n:]
    except TimeoutError:
        pass
    return out


def test_proxy_forwards_frames_intact_and_in_order():
    echo = FramedEcho()
    with FaultProxy(("127.0.0.1", echo.port)) as proxy, \
            socket.create_connection(("127.0.0.1", proxy.port)) as sock:
        # frames cut across writes must come through whole
        data = b"".join(_frame(i, size=4 + i % 300) for i in range(500))
        for start in range(0, len(data), 777):
            sock.sendall(data[start:start + 777])
        got = _read_frames(sock, 500, 60.0)
    assert [i for _, i in got] == list(range(500))


def test_proxy_delays_with_jitter_and_keeps_order():
    echo = FramedEcho()
    with FaultProxy(("127.0.0.1", echo.port)) as proxy, \
            socket.create_connection(("127.0.0.1", proxy.port)) as sock:
        proxy.set_faults(LinkFaults(delay_s=0.1, jitter_s=0.02))
        sent = {}
        for i in range(20):
            sent[i] = time.monotonic()
            sock.sendall(_frame(i))
            time.sleep(0.01)
        got = _read_frames(sock, 20, 60.0)
    assert [i for _, i in got] == list(range(20))
    # both directions are delayed: 2 x (100 ms - 20 ms) at the least
    assert min(t - sent[i] for t, i in got) >= 0.16


def test_proxy_loses_the_given_fraction_but_never_the_handshake():
    echo = FramedEcho()
    with FaultProxy(("127.0.0.1", echo.port), seed=1) as proxy, \
            socket.create_connection(("127.0.0.1", proxy.port)) as sock:
        proxy.set_faults(LinkFaults(loss=0.2))
        for i in range(1000):
            sock.sendall(_frame(i))
        # every frame is lost once (there or back) or comes back: read until all 1000 are accounted
        # for, not until a quiet spell, which a busy machine can make mid-stream
        got = [i for _, i in _read_frames(sock, 1000, 60.0, done=lambda out: len(out) + proxy.stats["dropped"] >= 1000)]
        stats = dict(proxy.stats)
    assert got[:HANDSHAKE_FRAMES] == list(range(HANDSHAKE_FRAMES))
    assert got == sorted(got)
    # each direction loses 20%: about 64% come back
    assert 0.55 < len(got) / 1000 < 0.73
    assert stats["dropped"] == 1000 - len(got)   # lost on the way there or back


def test_a_cut_holds_traffic_and_releases_it_in_order():
    echo = FramedEcho()
    with FaultProxy(("127.0.0.1", echo.port)) as proxy, \
            socket.create_connection(("127.0.0.1", proxy.port)) as sock:
        sock.sendall(_frame(0))
        assert [i for _, i in _read_frames(sock, 1, 60.0)] == [0]
        proxy.set_faults(LinkFaults(cut=True))
        for i in range(1, 6):
            sock.sendall(_frame(i))
        assert _read_frames(sock, 5, 0.5) == []       # nothing crosses a cut
        proxy.set_faults(LinkFaults())
        assert [i for _, i in _read_frames(sock, 5, 60.0)] == [1, 2, 3, 4, 5]


# ---- namespace hosts ----

NO_HOSTS = hosts.unavailable()


def _connects(host_argv, address, port):
    probe = f"import socket; socket.create_connection(({address!r}, {port}), timeout=2).close()"
    return subprocess.run([*host_argv, sys.executable, "-c", probe], capture_output=True).returncode == 0


def _namespaces():
    return subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout


@pytest.mark.skipif(NO_HOSTS is not None, reason=f"no network namespaces: {NO_HOSTS}")
def test_namespace_hosts_reach_the_hub_until_their_cable_is_pulled():
    with hosts.Hosts(2) as h:
        server = subprocess.Popen([*h.run_in_hub(), sys.executable, "-c",
                                   "import socket, time; s = socket.create_server(('0.0.0.0', 7447)); "
                                   "[s.accept() for _ in range(3)]; time.sleep(5)"])
        try:
            deadline = time.monotonic() + 10
            while not _connects([], h.hub_ip, 7447):      # from this namespace, over the bridge
                assert time.monotonic() < deadline
                time.sleep(0.05)
            assert _connects(h.run_in_robot(0), h.hub_ip, 7447)
            h.set_link(1, up=False)
            assert not _connects(h.run_in_robot(1), h.hub_ip, 7447)
            h.set_link(1, up=True)
            assert _connects(h.run_in_robot(1), h.hub_ip, 7447)
            assert h.robot_ns(0) in _namespaces()
        finally:
            server.kill()
            server.wait()
    assert h.hub not in _namespaces() and h.robot_ns(0) not in _namespaces()
