"""The ROS 2 side under credentials: the bridge's, a ROS 2 peer's and a robot brain's rights on a real router.

A deployment with a ROS 2 side (domain 0, robot 0 driven from ROS 2) gives `bridge`, `ros2-peer`
and each `robot-I` the rules tools/ros2/acl.py derives from the ROS 2 topic table; here each
process's own bundle puts, over mutual TLS, what it may and what it may not, and a witness that
may read every key of the swarm and of the domain (the recorder's bundle) says what the router let
through. The put it may is the control: it reaches the witness, so a refused one not reaching it
is the router's doing.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from processes import Started, free_port, session_as, swarm_up

from swarm.keys import Keys
from swarm.tools.deploy.bundles import write_keys
from swarm.tools.ros2 import acl, topics
from swarm.tools.ros2.rmw import Attachment, dds_type_name
from swarm.tools.run.children import wait_for_port

pytestmark = pytest.mark.integration
KEYS = Keys()
DOMAIN, OTHER_DOMAIN = 0, 1
HASH = "RIHS01_" + "0" * 64   # any type hash: the ACL fixes the DDS type name, not the hash


def ros_key(topic: topics.Topic, robot: int | None = None, domain: int = DOMAIN) -> str:
    return f"{domain}/{topic.of(robot).strip('/')}/{dds_type_name(topic.ros_type)}/{HASH}"


def token(namespace: str, node: str, domain: int = DOMAIN) -> str:
    """A node's rmw_zenoh liveliness token (tools/ros2/rmw.py's layout), of any zid."""
    return f"@ros2_lv/{domain}/0123456789abcdef/1/1/NN/%/{namespace.replace('/', '%')}/{node}"


class Witness:
    """Every sample and every token the witness's session hears, by key."""

    def __init__(self, session: zenoh.Session, keys: list[str], tokens: list[str]) -> None:
        self.lock = threading.Lock()
        self.heard: set[str] = set()
        for key in keys:
            session.declare_subscriber(key, self._keep)
        for key in tokens:
            session.liveliness().declare_subscriber(key, self._keep, history=True)

    def _keep(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            with self.lock:
                self.heard.add(str(sample.key_expr))

    def got(self) -> set[str]:
        with self.lock:
            return set(self.heard)


def _put_until(witness: Witness, wanted: set[str], put_round, timeout: float = 30.0) -> None:
    """Put rounds every 20 ms until the witness heard every wanted key (the first rounds may
    go before the router propagated a subscription), then a few more."""
    deadline = time.monotonic() + timeout
    while not wanted <= witness.got() and time.monotonic() < deadline:
        put_round()
        time.sleep(0.02)
    for _ in range(10):
        put_round()
        time.sleep(0.02)
    time.sleep(0.3)


def _attached() -> bytes:
    return Attachment(sequence=1, stamp_ns=time.time_ns(), gid=bytes(16)).pack()


def _deployment(tmp_path: Path) -> tuple[dict[str, Path], Started]:
    port = free_port()
    configs = write_keys(2, f"tls/127.0.0.1:{port}", tmp_path / "keys", ros_domain=DOMAIN, ros2_drive=(0,))
    # the witness also hears another domain, so that a put there not reaching it is the router's doing:
    # the recorder's rules on the domain are widened to it here, and the ROS 2 peer may put there
    router = json.loads(configs["router"].read_text())
    for rule in router["access_control"]["rules"]:
        if rule["key_exprs"] == [f"{DOMAIN}/**"]:
            rule["key_exprs"].append(f"{OTHER_DOMAIN}/**")
    other = [{"id": "test-other-put", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
              "key_exprs": [f"{OTHER_DOMAIN}/**"]},
             {"id": "test-other-heard", "permission": "allow", "flows": ["egress"], "messages": ["declare_subscriber"],
              "key_exprs": [f"{OTHER_DOMAIN}/**"]}]
    router["access_control"]["rules"] += other
    peer = next(p for p in router["access_control"]["policies"] if p["subjects"] == ["ros2-peer"])
    peer["rules"] += [rule["id"] for rule in other]
    configs["router"].write_text(json.dumps(router))
    started = Started(tmp_path / "logs")
    started.start("router", ["router", "--zenoh-config", str(configs["router"])])
    assert wait_for_port(port, 20.0), started.log("router")
    return configs, started


def _witness(session: zenoh.Session) -> Witness:
    return Witness(session, [KEYS.everything, f"{DOMAIN}/**", f"{OTHER_DOMAIN}/**"], [])


def test_the_bridges_credentials_write_only_its_topics_and_the_driven_robots_command(tmp_path):
    configs, started = _deployment(tmp_path)
    with started, session_as(configs["recorder"]) as recorder, session_as(configs["observer"]) as observer, \
            session_as(configs["bridge"]) as bridge:
        witness = _witness(recorder)
        alive = Witness(observer, [], [KEYS.all_alive])
        allowed = {KEYS.cmd(0), ros_key(topics.TF), ros_key(topics.SCAN, 1)}
        refused = {KEYS.cmd(1),                                  # robot 1 is not driven from ROS 2
                   KEYS.state, KEYS.run, KEYS.leader, KEYS.sense(1),   # the world's and the leader's
                   ros_key(topics.CMD_VEL, 0),                   # a driven robot's cmd_vel: it reads it only
                   ros_key(topics.TF, domain=OTHER_DOMAIN), ros_key(topics.SCAN, 1, OTHER_DOMAIN)}
        held = [bridge.liveliness().declare_token(KEYS.alive("robot", i)) for i in (0, 1)]
        held.append(bridge.liveliness().declare_token(KEYS.alive("world")))

        def put_round() -> None:
            for key in allowed | refused:
                bridge.put(key, b"bridge", attachment=_attached())
        _put_until(witness, allowed, put_round)
        assert witness.got() == allowed
        time.sleep(0.5)
        assert alive.got() == {KEYS.alive("robot", 0)}, "the bridge holds robot 0's token only"
        del held


def test_a_ros2_peer_commands_only_the_driven_robots_and_forges_no_topic(tmp_path):
    configs, started = _deployment(tmp_path)
    with started, session_as(configs["recorder"]) as recorder, session_as(configs["ros2-peer"]) as peer:
        witness = _witness(recorder)
        allowed = {ros_key(topics.CMD_VEL, 0), ros_key(topics.TF, domain=OTHER_DOMAIN)}   # the latter: control
        refused = {ros_key(topics.CMD_VEL, 1),                  # robot 1 is not driven
                   ros_key(topics.SCAN, 0), ros_key(topics.ODOM, 1), ros_key(topics.TF),   # the bridge's topics
                   KEYS.cmd(0), KEYS.state, KEYS.run}

        def put_round() -> None:
            for key in allowed | refused:
                peer.put(key, b"peer", attachment=_attached())
        _put_until(witness, allowed, put_round)
        assert witness.got() == allowed


def test_a_robot_brains_credentials_reach_only_its_own_ros2_topics(tmp_path):
    configs, started = _deployment(tmp_path)
    with started, session_as(configs["recorder"]) as recorder, session_as(configs["ros2-peer"]) as peer, \
            session_as(configs["robot-1"]) as brain:
        witness = _witness(recorder)
        graph = Witness(peer, [], [f"@ros2_lv/{DOMAIN}/**"])
        twist = dds_type_name(topics.CMD_VEL.ros_type)
        renamed = f"{DOMAIN}/robot_1/commands/velocity/{twist}/{HASH}"   # a Kobuki's, `--cmd-vel commands/velocity`
        allowed = {ros_key(topics.CMD_VEL, 1), ros_key(topics.SCAN, 1), renamed}   # its brain's and its drivers'
        refused = {ros_key(topics.CMD_VEL, 0), ros_key(topics.SCAN, 0), ros_key(topics.TF),
                   renamed.replace("robot_1", "robot_0"), renamed.replace("robot_1", "robot_10"),
                   f"{DOMAIN}/robot_1/chatter/std_msgs::msg::dds_::String_/{HASH}",   # no row's type
                   f"{DOMAIN}/cmd_vel/{twist}/{HASH}",   # outside its namespace
                   ros_key(topics.CMD_VEL, 1, OTHER_DOMAIN), KEYS.cmd(0)}
        own, other = token(acl.namespace(1), "swarm_robot_1"), token(acl.namespace(0), "swarm_robot_0")
        held = [brain.liveliness().declare_token(key) for key in (own, other, token("/", "robot_1"))]

        def put_round() -> None:
            for key in allowed | refused:
                brain.put(key, b"brain", attachment=_attached())
        _put_until(witness, allowed, put_round)
        assert witness.got() == allowed
        assert graph.got() == {own}, "robot 1's nodes only in its own namespace"
        del held


@pytest.mark.parametrize("controller", ["brain", "peer"])
@pytest.mark.parametrize("secure", [[], ["--secure"]], ids=["passwords", "tls"])
def test_swarm_up_ros2_runs_under_credentials_and_a_ros2_controller_drives_robot_0(tmp_path, secure, controller):
    """`swarm up --ros2 --ros2-drive 0` with per-run credentials (the default, no --open) and with
    --secure: robot 0 is driven through the bridge's bundle by a `swarm robot --ros2` process with
    robot 0's bundle (brain), or by Twists put with the run's ros2-peer bundle (peer: what a ROS 2
    machine's controller would connect with)."""
    from test_ros2_hostile import TWIST, Sender, twist  # rosbags' Twists with rmw_zenoh's attachment

    npz = tmp_path / "run.npz"
    with swarm_up(tmp_path, "kobuki", "--robots", "2", "--duration", "8", "--json", "--out", str(npz), "--ros2",
                  "--ros2-drive", "0", *secure) as up, Started(tmp_path / "brain") as brain:
        pids = up.pids()
        assert "robot-0" not in pids and "robot-1" in pids and "ros2" in pids
        keys = up.logs / "keys"
        deployment = json.loads((keys / "deploy.json").read_text())
        assert deployment["ros_domain"] == 0 and deployment["ros2_drive"] == [0]
        assert deployment["router"].startswith("tls/" if secure else "tcp/")
        if controller == "brain":
            brain.start("brain", ["robot", "--id", "0", "--ros2", "--scenario", str(up.logs / "scenario.toml"),
                                  "--zenoh-config", str(keys / "hosts/robot-0/zenoh.json5")])
            code, out, err = up.wait(timeout=120)
        else:
            with session_as(keys / "hosts/ros2-peer/zenoh.json5") as peer:
                cmd_vel = Sender(peer, f"{DOMAIN}/robot_0/cmd_vel/{TWIST}")
                deadline = time.monotonic() + 120
                while up.proc.poll() is None and time.monotonic() < deadline:
                    cmd_vel.put(twist(0.1, 0.0))
                    time.sleep(0.02)
                code, out, err = up.wait(timeout=30)
        bridge_log = up.log("ros2")
    assert code == 0, err + bridge_log + (brain.log("brain") if controller == "brain" else "")
    assert "runs without credentials" not in err
    driven = json.loads(next(line for line in bridge_log.splitlines() if '"driven"' in line).split(" INFO ", 1)[1])
    assert driven["driven"]["commands"] > 20, driven
    q = np.load(npz)["q"]
    assert np.linalg.norm(q[-1, 0] - q[0, 0]) > 0.05, "robot 0 never moved"
