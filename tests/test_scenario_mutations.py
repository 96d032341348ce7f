"""Mutations of the built-in scenarios: each is a run or a one-line error."""

import copy
import dataclasses
import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from swarm.config import ConfigError, read_source
from swarm.world.engine import simulate
from swarm.world.scenario import scenario_from_data

BAD = [0, 1, -1, 0.5, -0.5, 1e-300, -1e300, 1e300, 1e12, 1e7, float("nan"), float("inf"), -float("inf"), "x", "",
       True, [], [1.0], [1.0, 2.0], [[0.0, 0.0], [1.0, 1.0]], [[1.0, 1.0], [0.0, 0.0]], {}, 2**63, 10**7, 20000]
BASES = {name: read_source(name).data for name in ("diamond", "diamond_lidar", "kobuki", "free", "pocket")}


def _mutate(data: dict, draw: Callable[[st.SearchStrategy], Any]) -> dict:
    """1 to 3 mutations of a scenario's tables, each choice drawn by hypothesis (so a failing
    mutant shrinks to the fewest, simplest changes): drop a key, add an unknown one, or give a
    key one of the BAD values."""
    data = copy.deepcopy(data)
    for _ in range(draw(st.integers(1, 3))):
        obstacles = data.get("obstacles", [])
        tables = [data] + [v for v in data.values() if isinstance(v, dict)] + \
            ([o for o in obstacles if isinstance(o, dict)] if isinstance(obstacles, list) else [])
        table = draw(st.sampled_from(tables))
        key = draw(st.sampled_from(sorted(table) or ["new"]))
        action = draw(st.sampled_from(["drop", "unknown"] + ["bad value"] * 8))
        if action == "drop":
            table.pop(key, None)
        elif action == "unknown":
            table["no_such_key"] = 1
        else:
            table[key] = copy.deepcopy(draw(st.sampled_from(BAD)))
    return data


# as many mutants as the 500 seeds this test had before, the same ones on every run
# (derandomized, no example database), so CI and a laptop run one suite
@settings(max_examples=500, derandomize=True, database=None, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(BASES)), st.data())
def test_a_mutated_scenario_runs_or_fails_in_one_line(name: str, draws: st.DataObject) -> None:
    mutant = _mutate(BASES[name], draws.draw)
    try:
        scenario = scenario_from_data(mutant, "mutant.toml", "")
    except ConfigError as e:
        event("refused when loaded")
        message = str(e)
        assert message.startswith("mutant.toml: ") and "\n" not in message, message
        return
    # a valid mutant runs: 10 ticks, with finite numbers and JSON-safe metrics
    short = dataclasses.replace(scenario, world=dataclasses.replace(scenario.world,
                                                                    duration=10 * scenario.world.dt))
    try:
        result = simulate(short)
    except ConfigError as e:   # e.g. a spawn that cannot be placed: found when placing
        event("refused when placed")
        assert "\n" not in str(e), str(e)
        return
    event("ran")
    assert np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.p))
    json.dumps(result.metrics, allow_nan=False)
    assert all(v is None or math.isfinite(v) for v in result.metrics.values() if isinstance(v, float))
