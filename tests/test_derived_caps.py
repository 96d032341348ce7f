"""The tools' caps follow the declarations they guard: robots.count's bound
(swarm/scenario_keys.py) and the key table (swarm/keys.py). A declaration changed
in place moves each cap; a remembered number would not."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import pytest
from processes import free_port

from swarm import scenario_keys
from swarm.keys import CHANNELS, ROBOT, Channel, Keys, run_key_count
from swarm.messages import WorldState
from swarm.tools.record import recorder
from swarm.tools.record.recorder import MCAP_CHANNELS, Budget, max_keys
from swarm.tools.ros2 import bridge, topics
from swarm.transport import open_session


def _declare_robots(monkeypatch: pytest.MonkeyPatch, maximum: int) -> None:
    """robots.count declared with another bound, as an edit of scenario_keys.py would."""
    table = tuple(dataclasses.replace(k, maximum=maximum) if k.name == "count" else k
                  for k in scenario_keys.TABLES["robots"])
    monkeypatch.setitem(scenario_keys.TABLES, "robots", table)


def test_the_key_count_walks_the_table():
    per_robot = sum(ROBOT in c.key for c in CHANNELS)
    assert per_robot >= 3   # sense, cmd, hello
    assert run_key_count(10) == 10 * per_robot + len(CHANNELS) - per_robot
    keys = Keys()
    assert run_key_count(7) == sum(len(keys.concrete(c, 7)) for c in CHANNELS)


@pytest.mark.parametrize("maximum", [10, 1000, 5000])
def test_the_recorders_and_replays_key_cap_follows_robots_count(monkeypatch, maximum):
    _declare_robots(monkeypatch, maximum)
    assert max_keys() == run_key_count(maximum)
    assert Budget(Keys()).max_keys == run_key_count(maximum)


def test_the_key_cap_is_within_mcaps_channel_ids(monkeypatch):
    assert max_keys() == min(run_key_count(scenario_keys.MAX_ROBOTS), MCAP_CHANNELS)
    _declare_robots(monkeypatch, 10**7)
    assert max_keys() == MCAP_CHANNELS


def test_a_channel_added_to_the_table_moves_the_key_cap(monkeypatch):
    _declare_robots(monkeypatch, 100)
    before = max_keys()
    extra = Channel("odom", f"robot/{ROBOT}/odom", "sense", "world", ("observer",), "a new per-robot key", 10.0)
    monkeypatch.setattr("swarm.keys.CHANNELS", (*CHANNELS, extra))
    assert max_keys() == before + 100


def test_the_recorder_refuses_keys_beyond_the_derived_cap(monkeypatch):
    """A recorder Budget of a 2-robot declaration takes every key a 2-robot run has, and
    refuses one key more as 'too many keys' (the real admit path, no recorder stubbed)."""
    _declare_robots(monkeypatch, 2)
    budget, keys = Budget(Keys()), Keys()
    run = [k for c in CHANNELS for k in keys.concrete(c, 2)]
    assert len(run) == budget.max_keys
    assert all(budget.admit(k, 10, 0) for k in run)
    assert not budget.admit("swarm/robot/7/cmd", 10, 0)
    assert budget.drops["too many keys"] == 1
    assert recorder.max_keys() == len(run)


@pytest.mark.parametrize("maximum", [3, 50])
def test_the_ros2_bridges_robot_cap_is_robots_counts_bound(monkeypatch, maximum):
    """A real Bridge on a real zenoh session, configured as `swarm ros2` without --scenario:
    a state of the declared bound's robots passes, one robot more is refused."""
    _declare_robots(monkeypatch, maximum)
    assert topics.robots_bound() == maximum
    config = bridge.BridgeConfig(domain=0, max_robots=topics.robots_bound(), prefix="swarm")
    options = argparse.Namespace(zenoh_mode="peer", connect=[], listen=[f"tcp/127.0.0.1:{free_port()}"],
                                 zenoh_config=None, multicast_scouting=False)
    with open_session(options) as session:
        ros2 = bridge.Bridge(session, config)

        def state(n: int) -> WorldState:
            return WorldState(tick=0, time=0.0, q=np.zeros((n, 2)), p=np.zeros((n, 2)), alive=np.ones(n, np.uint8))
        assert ros2._check_state(state(maximum), "swarm/world/state") is None
        assert ros2._check_state(state(maximum + 1), "swarm/world/state") == "too many robots"
