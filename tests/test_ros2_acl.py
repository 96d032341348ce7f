"""The ROS 2 side's rules (tools/ros2/acl.py) walked against the topic table, and a deployment that has one.

tests/test_ros2_secure.py puts through a real router; here the rules themselves: every topic's
writers and readers get its keys and nobody else does, a robot's never name another's, and a
deployment without a ROS domain grants nothing of any domain.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from swarm.tools.deploy.bundles import DeployError, Deployment, processes, revoke, role_rules, write_keys
from swarm.tools.ros2 import acl, topics
from swarm.tools.ros2.rmw import ADMIN_SPACE

ROBOTS = 4
SIDE = acl.Side(domain=3, robots=ROBOTS, drive=(1, 2))


def _keys(role: str, ident: str = "0") -> tuple[set[str], set[str]]:
    grant = acl.grant(role, ident, SIDE, "swarm")
    return set(grant.writes), set(grant.reads)


def test_every_topic_is_granted_to_its_writers_and_readers_as_the_table_says():
    bridge_writes, bridge_reads = _keys("bridge")
    peer_writes, peer_reads = _keys("ros2-peer")
    for topic in topics.TOPICS:
        every = acl.topic_keys(SIDE, topic, range(ROBOTS))
        driven = acl.topic_keys(SIDE, topic, SIDE.drive)
        assert (set(every) <= bridge_writes) == (topics.BRIDGE in topic.writers), topic.name
        assert set(every) <= peer_reads if topics.BRIDGE in topic.writers else not set(every) & peer_reads
        # commands from ROS 2: only the driven robots', both ends
        assert (set(driven) <= peer_writes) == (topics.CONTROLLER in topic.writers), topic.name
        assert (set(driven) <= bridge_reads) == (topics.BRIDGE in topic.readers), topic.name
        assert not (set(every) - set(driven)) & (peer_writes | bridge_reads) or not topic.per_robot
    host = {topics.BRAIN, topics.DRIVER}
    for i in range(ROBOTS):   # robot I's host: its rows' types below /robot_I, whatever it names the topics
        writes, reads = _keys("robot", str(i))
        space = f"/robot_{i}"
        assert writes == {acl.typed_in(SIDE, space, t) for t in topics.TOPICS if host & set(t.writers) and t.per_robot}
        assert reads == {acl.typed_in(SIDE, space, t) for t in topics.TOPICS if host & set(t.readers) and t.per_robot}
        assert writes and reads
    assert {k.split("/")[0] for k in bridge_writes | bridge_reads | peer_writes | peer_reads} == {"3"}


def test_a_robots_rules_never_name_another_robot():
    for i in range(ROBOTS):
        grant = acl.grant("robot", str(i), SIDE, "swarm")
        for key in grant.writes + grant.reads:
            assert key.split("/")[1] == f"robot_{i}", key
        assert grant.tokens == [f"{ADMIN_SPACE}/3/*/*/*/*/%/%robot_{i}/**"] and not grant.commands
    bridge = acl.grant("bridge", "0", SIDE, "swarm")
    assert bridge.commands == ["swarm/robot/1/cmd", "swarm/robot/2/cmd"]
    assert bridge.tokens == [f"{ADMIN_SPACE}/3/*/*/*/*/%/%/**", "swarm/alive/robot/1", "swarm/alive/robot/2"]
    assert acl.grant("viewer", "0", SIDE, "swarm") == acl.Grant()


def test_a_deployment_without_a_ros_domain_grants_nothing_of_ros2(tmp_path):
    configs = write_keys(2, "tcp/127.0.0.1:7447", tmp_path / "plain", plaintext=True)
    assert "bridge" not in configs and "ros2-peer" not in configs
    rules = json.loads(configs["router"].read_text())["access_control"]["rules"]
    assert not [k for r in rules for k in r["key_exprs"] if not k.startswith("swarm/")]

    configs = write_keys(2, "tcp/127.0.0.1:7447", tmp_path / "ros", plaintext=True, ros_domain=5, ros2_drive=(1,))
    assert {"bridge", "ros2-peer"} <= set(configs)
    deployment = json.loads((tmp_path / "ros" / "deploy.json").read_text())
    assert deployment["ros_domain"] == 5 and deployment["ros2_drive"] == [1]
    acl_ = json.loads(configs["router"].read_text())["access_control"]
    side = acl.Side(5, 2, (1,))
    for name, role, ident in processes(2, ros2=True):
        ids = next(p["rules"] for p in acl_["policies"] if p["subjects"] == [name])
        granted = [{k: v for k, v in r.items() if k not in ("id", "permission")}
                   for r in acl_["rules"] if r["id"] in ids]
        assert granted == role_rules(role, ident, "swarm", side), name
    revoke(tmp_path / "ros", "bridge")   # a process like any other
    assert not (tmp_path / "ros" / "hosts" / "bridge").exists()


@pytest.mark.parametrize("fields, needle", [
    ({"ros_domain": 233}, "--ros-domain 233: a ROS domain id from 0 to 232"),
    ({"ros_domain": True}, "--ros-domain True"),
    ({"ros_domain": 0, "ros2_drive": [2]}, "--ros2-drive: distinct robot ids from 0 to 1"),
    ({"ros_domain": 0, "ros2_drive": [1, 1]}, "--ros2-drive: distinct robot ids"),
    ({"ros_domain": 0, "ros2_drive": "01"}, "--ros2-drive: distinct robot ids"),
    ({"ros2_drive": [0]}, "--ros2-drive needs --ros-domain"),
])
def test_a_bad_ros2_side_in_deploy_json_is_refused_in_one_line(tmp_path, fields, needle):
    path = tmp_path / "deploy.json"
    with pytest.raises(DeployError, match="^" + str(path).replace(".", r"\.")) as e:
        Deployment.from_json(json.dumps({"robots": 2, "router": "tls/127.0.0.1:7447", **fields}).encode(), path)
    assert needle in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("argv, needle", [
    (["--ros2-drive", "0"], "--ros2-drive needs --ros-domain"),
    (["--ros-domain", "0", "--ros2-drive", "0..2"], "--ros2-drive: robot 2 is not one of the run's 2"),
    (["--ros-domain", "999"], "a ROS domain id from 0 to 232"),
])
def test_swarm_deploy_keys_refuses_a_bad_ros2_side_in_one_line(tmp_path, argv, needle):
    result = subprocess.run([sys.executable, "-m", "swarm.cli", "deploy", "keys", "--robots", "2", "--router",
                             "tls/127.0.0.1:7447", "--out", str(tmp_path / "d"), *argv],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and needle in result.stderr and len(result.stderr.splitlines()) == 1, result.stderr
    assert not (tmp_path / "d").exists()
