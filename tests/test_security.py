"""Access control over real processes: a robot cannot speak for another."""

import datetime
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import zenoh
from processes import Watch, compare_to_sim, free_port, session_as, swarm_up
from relay import Relay

from swarm.messages import Command
from swarm.tools.deploy.bundles import revoke, rotate, write_keys
from swarm.tools.deploy.certs import utcnow
from swarm.tools.run.children import wait_for_port
from swarm.transport import client_args, open_session
from swarm.world.engine import simulate

pytestmark = pytest.mark.integration


def test_robot_2_cannot_command_or_spy_on_robot_1(tmp_path, diamond):
    out = tmp_path / "up.npz"
    metrics_file = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "diamond", "--secure", "--duration", "20", "--timeout", "10",
                  "--out", str(out), "--metrics", str(metrics_file)) as up:
        up.pids()
        keys = up.logs / "keys"
        assert json.loads((keys / "deploy.json").read_text())["router"].startswith("tls/")   # mutual TLS
        with session_as(keys / "hosts/observer/zenoh.json5") as watcher:
            watch = Watch(watcher)
            with session_as(keys / "hosts/robot-2/zenoh.json5") as intruder:
                spied = []
                intruder.declare_subscriber("swarm/robot/1/sense", lambda s: spied.append(1))
                watch.until_tick(20)
                for tick in range(watch.tick, watch.tick + 40):
                    # well-formed commands for robot 1, as robot 1 and as robot 2
                    intruder.put("swarm/robot/1/cmd", Command(robot=1, tick=tick, velocity=np.array([5.0, 5.0])).pack())
                    intruder.put("swarm/robot/1/cmd", Command(robot=2, tick=tick, velocity=np.array([5.0, 5.0])).pack())
                    time.sleep(0.01)
                code, _, stderr = up.wait(timeout=300)
        assert code == 0, stderr
    runtime = json.loads(metrics_file.read_text())["runtime"]
    assert runtime["drops"] == {} and runtime["stale_commands"] == 0 and runtime["late_commands"] == 0
    assert spied == []
    compare_to_sim(out, simulate(diamond.with_duration(20.0)))   # robot 1 was never moved by robot 2


@contextmanager
def _router(config: Path, port: int):
    """A `swarm router` process with a deployment's router config; killed on exit."""
    proc = subprocess.Popen([sys.executable, "-m", "swarm.cli", "router", "--zenoh-config", str(config)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        assert wait_for_port(port, 20.0), "the router did not open its port"
        yield proc
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _received(session: zenoh.Session, key: str) -> list[tuple[str, bytes]]:
    got: list[tuple[str, bytes]] = []
    session.declare_subscriber(key, lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
    return got


def _put_until(condition, put_round, timeout: float = 60.0) -> bool:
    """Put a round of messages every 20 ms until the condition holds: however long this machine
    takes to propagate a new subscription, the first rounds may be lost, never all of them."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        put_round()
        time.sleep(0.02)
    return condition()


@pytest.mark.parametrize("scheme", ["tls", "tcp"])
def test_a_relay_on_robot_2s_link_reads_no_payload_over_tls(tmp_path, scheme):
    """The leader's marker reaches robot 2 and robot 2's own command reaches the world,
    both across a relay that keeps every byte; over TLS neither marker is in them
    (over plain TCP, the control, both are)."""
    port = free_port()
    configs = write_keys(3, f"{scheme}/127.0.0.1:{port}", tmp_path / "keys", plaintext=scheme == "tcp")
    down = b"MARKER-FROM-THE-LEADER-" + os.urandom(8).hex().encode()
    up = b"MARKER-OF-ROBOT-2-" + os.urandom(8).hex().encode()
    with _router(configs["router"], port), Relay(port) as relay, \
            session_as(configs["leader"]) as leader, session_as(configs["world"]) as world, \
            session_as(configs["robot-2"], f"{scheme}/127.0.0.1:{relay.port}") as robot:
        at_robot, at_world = _received(robot, "swarm/leader"), _received(world, "swarm/robot/*/cmd")
        def put_round():
            leader.put("swarm/leader", down)
            robot.put("swarm/robot/2/cmd", up)
        assert _put_until(lambda: len(at_robot) >= 20 and len(at_world) >= 20, put_round), \
            (len(at_robot), len(at_world))
        captured = bytes(relay.captured)
    assert relay.connections == 1 and len(captured) > 20 * len(down)
    assert (down in captured, up in captured) == ((False, False) if scheme == "tls" else (True, True))


def _flip_once_per_link_at(offset: int):
    """A byte past the TLS handshake, once per connection: the link must then fail."""
    def flip(chunk: bytes, seen: int) -> int | None:
        return offset - seen if seen <= offset < seen + len(chunk) else None
    return flip


def _flip_the_marker(chunk: bytes, seen: int) -> int | None:
    """Plain TCP: change a digit of every message in flight, framing left intact."""
    at = chunk.find(b"TAMPER-")
    return at + len(b"TAMPER-") if at >= 0 else None


def _tampered(n: int) -> bytes:
    return b"TAMPER-%06d" % n + b"." * 200


# Robot 2's side: its certificate, through the relay, a command every 5 ms for the
# given seconds; prints how many it sent.
# It leaves without closing its session (os._exit): once, beside four busy loops, zenoh 1.10's
# teardown of a session whose TLS link had failed and reconnected aborted the process ("free():
# double free detected in tcache 2", exit -6) after every command was sent. What this test
# checks is what reached the world, not the sender's teardown.
_ROBOT_2 = """
import argparse, os, sys, time
from swarm.transport import open_session
def _tampered(n):
    return b"TAMPER-%06d" % n + b"." * 200
args = argparse.Namespace(zenoh_mode=None, connect=[sys.argv[2]], listen=[], zenoh_config=sys.argv[1],
                          multicast_scouting=False)
session = open_session(args)
time.sleep(0.5)
start, n = time.monotonic(), 0
while time.monotonic() - start < float(sys.argv[3]):
    session.put("swarm/robot/2/cmd", _tampered(n))
    n += 1
    time.sleep(0.005)
time.sleep(0.5)   # the last puts on their way before the process goes
print(n, flush=True)
os._exit(0)
"""


@pytest.mark.parametrize("scheme", ["tls", "tcp"])
def test_a_relay_that_flips_bytes_delivers_no_altered_command(tmp_path, scheme):
    """Robot 2's commands cross a relay that flips bits. Over TLS the link fails and
    reconnects and every command that arrives is one robot 2 sent; over plain TCP
    (the control) altered commands arrive."""
    port = free_port()
    configs = write_keys(3, f"{scheme}/127.0.0.1:{port}", tmp_path / "keys", plaintext=scheme == "tcp")
    flip = _flip_once_per_link_at(6000) if scheme == "tls" else _flip_the_marker
    with _router(configs["router"], port), Relay(port, flip) as relay, session_as(configs["world"]) as world:
        arrived = _received(world, "swarm/robot/2/cmd")
        # Robot 2 is its own process: the one whose link fails and reconnects.
        robot = subprocess.run([sys.executable, "-c", _ROBOT_2, str(configs["robot-2"]),
                                f"{scheme}/127.0.0.1:{relay.port}", "5.0"], capture_output=True, text=True, timeout=60)
        assert robot.returncode == 0, robot.stderr
        time.sleep(0.5)
        payloads = [payload for _, payload in arrived]
    sent = {_tampered(n) for n in range(int(robot.stdout.split()[-1]))}
    altered = [p for p in payloads if p not in sent]
    print(f"{scheme}: sent {len(sent)}, arrived {len(payloads)}, altered {len(altered)}, "
          f"flips {relay.flipped}, connections {relay.connections}")
    assert relay.flipped >= 1 and payloads
    if scheme == "tls":
        assert altered == []
        assert relay.connections >= 2, "the link should have failed on the flipped byte and reconnected"
    else:
        assert altered, "the control: plain TCP lets an altered command through"


def test_certificates_grant_exactly_a_role_and_refuse_strangers_expired_and_revoked(tmp_path):
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    keys = tmp_path / "keys"
    configs = write_keys(3, endpoint, keys)
    stranger = write_keys(3, endpoint, tmp_path / "another-ca")["robot-2"]
    robot_2 = configs["robot-2"].read_bytes()
    with _router(configs["router"], port):
        with session_as(configs["world"]) as world, session_as(configs["robot-2"]) as robot:
            commands, scans = _received(world, "swarm/robot/*/cmd"), _received(robot, "swarm/robot/2/sense")
            spied = _received(robot, "swarm/robot/1/sense")
            def put_round():
                robot.put("swarm/robot/1/cmd", b"as robot 1")
                robot.put("swarm/robot/2/cmd", b"its own")
                world.put("swarm/robot/1/sense", b"robot 1's scan")
                world.put("swarm/robot/2/sense", b"robot 2's scan")
            assert _put_until(lambda: len(commands) >= 10 and len(scans) >= 10, put_round)
            time.sleep(0.3)
            assert {k for k, _ in commands} == {"swarm/robot/2/cmd"}
            assert {k for k, _ in scans} == {"swarm/robot/2/sense"} and spied == []
        with pytest.raises(zenoh.ZError):
            session_as(stranger).close()                         # a certificate from another CA
        with pytest.raises(zenoh.ZError):
            open_session(client_args(f"tcp/127.0.0.1:{port}")).close()   # plain TCP, no certificate
    month_ago = utcnow() - datetime.timedelta(days=30)
    rotate(keys, "robot-0", days=1, now=month_ago)            # expired two weeks before today
    revoke(keys, "robot-1")
    assert configs["robot-2"].read_bytes() == robot_2         # nobody else was re-issued
    assert not (keys / "hosts" / "robot-1").exists()
    with _router(configs["router"], port):                    # the router's next start
        with pytest.raises(zenoh.ZError):
            session_as(configs["robot-0"]).close()                # expired
        session_as(configs["robot-2"]).close()                   # everyone else still gets in
    rotated = rotate(keys, "robot-0")
    assert rotated == configs["robot-0"]
    with _router(configs["router"], port):
        session_as(rotated).close()                              # a fresh key for robot 0 works


def test_a_revoked_robot_is_refused_from_the_next_start(tmp_path):
    port = free_port()
    keys = tmp_path / "keys"
    configs = write_keys(2, f"tls/127.0.0.1:{port}", keys)
    kept = tmp_path / "robot-1.json5"
    kept.write_bytes(configs["robot-1"].read_bytes())         # the robot host's copy of its bundle
    with _router(configs["router"], port):
        session_as(kept).close()
    revoke(keys, "robot-1")
    with _router(configs["router"], port):
        with pytest.raises(zenoh.ZError):
            session_as(kept).close()
        session_as(configs["robot-0"]).close()


def test_after_rotating_the_router_its_old_key_impersonates_no_one(tmp_path):
    """An attacker who kept the router's old key and certificate runs a router with
    them: robots holding the rotated bundles do not connect to it."""
    port = free_port()
    keys = tmp_path / "keys"
    configs = write_keys(1, f"tls/127.0.0.1:{port}", keys)
    old_router = tmp_path / "old-router.json5"
    old_router.write_bytes(configs["router"].read_bytes())
    rotate(keys, "router")
    with _router(old_router, port):
        with pytest.raises(zenoh.ZError):
            session_as(configs["robot-0"]).close()
    with _router(configs["router"], port):
        session_as(configs["robot-0"]).close()


def _refused_in_one_line(config: Path, *why: str) -> None:
    """`swarm robot` with this config exits 2 with one line that says why."""
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "robot", "--id", "0", "--scenario", "faults",
                           "--zenoh-config", str(config)], capture_output=True, text=True, timeout=60)
    lines = [line for line in done.stderr.splitlines() if line.strip() and not line.startswith("{")]
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert len(lines) == 1 and all(w in lines[0] for w in why), done.stderr


def test_a_refused_certificate_says_which_in_one_line(tmp_path):
    port = free_port()
    keys = tmp_path / "keys"
    configs = write_keys(1, f"tls/127.0.0.1:{port}", keys)
    stranger = write_keys(1, f"tls/127.0.0.1:{port}", tmp_path / "another-ca")["robot-0"]
    old_router = tmp_path / "old-router.json5"
    old_router.write_bytes(configs["router"].read_bytes())
    rotate(keys, "router")                                    # the old router's key no longer names the router
    kept = tmp_path / "robot-0-before.json5"                  # robot 0's host keeps its bundle
    kept.write_bytes(configs["robot-0"].read_bytes())
    with _router(old_router, port):
        _refused_in_one_line(configs["robot-0"], "certificate is not one this process trusts")
    with _router(configs["router"], port):
        _refused_in_one_line(stranger, "certificate is not one this process trusts")   # another CA's router
        rotate(keys, "robot-0", days=1, now=utcnow() - datetime.timedelta(days=30))
    with _router(configs["router"], port):
        _refused_in_one_line(configs["robot-0"], "refused this process's certificate", "expired")
    revoke(keys, "robot-0")
    with _router(configs["router"], port):
        _refused_in_one_line(kept, "refused this process's certificate", "revoked")


def test_a_robot_added_later_logs_in_and_speaks_only_for_itself(tmp_path):
    """`swarm deploy add` after the fact: the new robot's bundle gets it in with its
    own rights, and the bundles already on their hosts still work unchanged."""
    port = free_port()
    keys = tmp_path / "keys"
    configs = write_keys(2, f"tls/127.0.0.1:{port}", keys)
    shipped = {name: configs[name].read_bytes() for name in ("world", "robot-0")}
    added = subprocess.run([sys.executable, "-m", "swarm.cli", "deploy", "add", "--robots", "1", "--out", str(keys)],
                           capture_output=True, text=True, timeout=60)
    assert added.returncode == 0, added.stderr
    assert {name: configs[name].read_bytes() for name in shipped} == shipped
    with _router(configs["router"], port):
        with session_as(configs["world"]) as world, session_as(keys / "hosts/robot-2/zenoh.json5") as robot, \
                session_as(configs["robot-0"]) as robot_0:
            commands = _received(world, "swarm/robot/*/cmd")

            def put_round() -> None:
                robot.put("swarm/robot/2/cmd", b"its own")
                robot.put("swarm/robot/0/cmd", b"as robot 0")
                robot_0.put("swarm/robot/0/cmd", b"robot 0's own")
            assert _put_until(lambda: sum(payload == b"its own" for _, payload in commands) >= 10
                              and sum(payload == b"robot 0's own" for _, payload in commands) >= 10,
                              put_round), commands
            time.sleep(0.3)
            assert b"as robot 0" not in {payload for _, payload in commands}
            assert {k for k, _ in commands} == {"swarm/robot/2/cmd", "swarm/robot/0/cmd"}
