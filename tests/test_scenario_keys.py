"""Every scenario key declared once (swarm/scenario_keys.py): the robot's and the world's
loaders, the docs table and docs/scenario.schema.json all say what the declaration says."""

import copy
import dataclasses
import json
import math
import re
import subprocess
import sys

import jsonschema
import numpy as np
import pytest
from conftest import ROOT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from jsonschema import validators

from swarm.config import (
    LAYOUT_KEYS,
    ROBOT_SIDE_KEYS,
    WORLD_SIDE_TABLES,
    ConfigError,
    Table,
    builtins,
    read_source,
    robot_digest,
    robot_spec_from_tables,
)
from swarm.messages import MODELS
from swarm.scenario_keys import (
    ABSENT,
    DRIVE_MODELS,
    OBSTACLE_KEYS,
    REQUIRED,
    RULES,
    TABLES,
    Derived,
    Key,
    json_schema,
    read_by,
)
from swarm.step import RobotSpec
from swarm.tools.contract import scenario_rules, scenario_schema_text, scenario_table
from swarm.world.engine import simulate
from swarm.world.scenario import Overrides, load_scenario, scenario_from_data

SCHEMA_FILE = ROOT / "docs" / "scenario.schema.json"
BUILTINS = sorted(builtins())
BASES = {name: read_source(name).data for name in BUILTINS}
# The smallest scenario: every other key at its declared default.
MINIMAL = {"robots": {"count": 3, "spawn_box": [[-1.0, -1.0], [1.0, 1.0]]}}

# TOML tells 1 from 1.0 and so do the loaders (an integer key refuses 1.0); JSON
# does not, and JSON Schema's "integer" takes 1.0. Taplo validates TOML's own
# types; this validator does the same, so the two can be compared on TOML data.
_TOML_TYPES = jsonschema.Draft202012Validator.TYPE_CHECKER.redefine(
    "integer", lambda checker, value: isinstance(value, int) and not isinstance(value, bool))
TomlValidator = validators.extend(jsonschema.Draft202012Validator, type_checker=_TOML_TYPES)


def _load(data: dict):
    return scenario_from_data(data, "mutant.toml", "")


def _robot(data: dict) -> RobotSpec:
    return robot_spec_from_tables(Table(data, "", "mutant.toml"))


def _refusal(load, data: dict) -> str:
    with pytest.raises(ConfigError) as e:
        load(data)
    return str(e.value)


def _with(data: dict, table: str, name: str, value) -> dict:
    data = copy.deepcopy(data)
    data.setdefault(table, {})[name] = value
    return data


# ---- generated files ----

def test_docs_contract_has_the_scenario_table_of_the_declaration():
    text = (ROOT / "docs" / "contract.md").read_text()
    assert scenario_table() in text, "docs/contract.md: the scenario table is out of date (swarm contract prints it)"
    assert scenario_rules() in text, "docs/contract.md: the scenario rules are out of date (swarm contract prints them)"


def test_the_checked_in_schema_is_what_swarm_contract_generates():
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "contract", "--scenario-schema"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout == scenario_schema_text()
    assert SCHEMA_FILE.read_text() == done.stdout, \
        "docs/scenario.schema.json is out of date: swarm contract --scenario-schema > docs/scenario.schema.json"
    schema = json.loads(done.stdout)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"


def test_the_schema_has_every_declared_key_and_no_other():
    schema = json_schema()
    assert set(schema["properties"]) == {*TABLES, "obstacles"}
    for name, keys in TABLES.items():
        table = schema["properties"][name]
        assert table["additionalProperties"] is False
        assert list(table["properties"]) == [k.name for k in keys]
        for k in keys:
            assert k.doc in table["properties"][k.name]["description"]
            assert not k.unit or f"({k.unit})" in table["properties"][k.name]["description"]
    kinds = schema["properties"]["obstacles"]["items"]["oneOf"]
    assert [o["properties"]["type"]["const"] for o in kinds] == list(OBSTACLE_KEYS)
    assert all(o["additionalProperties"] is False for o in kinds)


# ---- every built-in scenario ----

@pytest.mark.parametrize("name", BUILTINS)
def test_every_built_in_scenario_validates_loads_and_runs_a_tick(name):
    data = BASES[name]
    jsonschema.validate(data, json.loads(SCHEMA_FILE.read_text()), cls=jsonschema.Draft202012Validator)
    assert TomlValidator(json_schema()).is_valid(data)
    scenario = load_scenario(name)
    one_tick = load_scenario(name, Overrides(duration=scenario.world.dt))
    result = simulate(one_tick)
    assert result.q.shape == (2, scenario.robots.count, 2)
    assert np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.p))
    assert _robot(data) == scenario.robot_spec


# ---- one default, one bound, on both sides ----

def _plain_defaults() -> list[Key]:
    return [k for keys in TABLES.values() for k in keys
            if not isinstance(k.default, (Derived, type(REQUIRED), type(ABSENT)))]


@pytest.mark.parametrize("key", _plain_defaults(), ids=lambda k: k.path)
def test_a_key_left_out_is_its_declared_default_on_every_side(key):
    scenario = _load(copy.deepcopy(MINIMAL))
    params = {"world": scenario.world, "leader": scenario.leader, "robots": scenario.robots,
              "controller": scenario.controller.gains, "sensing": scenario.sensing, "escape": scenario.escape}
    value = scenario.controller.law if key.path == "controller.law" else getattr(params[key.table], key.name)
    assert value == key.default
    spec = _robot(copy.deepcopy(MINIMAL))
    assert spec == scenario.robot_spec
    # the dataclasses' own defaults say the same (a dataclass built without the loader)
    assert RobotSpec(law="sakai", gains=scenario.controller.gains) == dataclasses.replace(
        spec, limits=RobotSpec.limits, escape=RobotSpec.escape)


def test_derived_defaults_follow_the_key_they_derive_from():
    gains = _load(_with(MINIMAL, "controller", "c1_beta", 4.0)).controller.gains
    assert gains.c2_beta == 4.0 and _robot(_with(MINIMAL, "controller", "c1_beta", 4.0)).gains == gains
    gains = _load(_with(MINIMAL, "controller", "c1_gamma", 0.25)).controller.gains
    assert gains.c2_gamma == 0.5
    assert _load({"robots": {"positions": [[0.0, 0.0], [1.0, 0.0]]}}).robots.count == 2


def _out_of_bounds(k: Key) -> list[object]:
    """Values the declaration refuses by a bound of its own (not a rule between keys)."""
    values: list[object] = []
    if k.maximum is not None and not k.open_ended:
        values.append(k.maximum * 10 + 1)
    if k.below is not None:
        values.append(k.below)
    if k.positive:
        values.append(0.0)
    if k.minimum is not None:
        values.append(k.minimum - 1)
    if k.choices is not None:
        values.append("no such choice")
    return values


ROBOT_BOUNDED = [(k, v) for table in TABLES for k in read_by(table, "robot") for v in _out_of_bounds(k)]


@pytest.mark.parametrize("key, value", ROBOT_BOUNDED, ids=[f"{k.path}={v}" for k, v in ROBOT_BOUNDED])
def test_the_robot_and_the_world_refuse_a_key_alike(key, value):
    data = _with(MINIMAL, key.table, key.name, value)
    robot, world = _refusal(_robot, data), _refusal(_load, data)
    assert robot == world and robot.startswith(f"mutant.toml: {key.path}: "), (robot, world)


def test_cluster_threshold_is_bounded_on_the_robot_as_on_the_world():
    """The drift that made this declaration: 1e6 was taken by a robot and refused by the world."""
    data = _with(MINIMAL, "sensing", "cluster_threshold", 1e6)
    assert _refusal(_robot, data) == _refusal(_load, data) == \
        "mutant.toml: sensing.cluster_threshold: must be at most 10000, got 1000000.0"
    assert _robot(_with(MINIMAL, "sensing", "cluster_threshold", 1e4)).cluster_threshold == 1e4


def test_an_obstacle_radius_is_a_length_as_the_contract_says():
    """docs/contract.md caps radii at 1e4 m; the loader capped an obstacle's at 1e7."""
    data = {**MINIMAL, "obstacles": [{"type": "circle", "center": [5.0, 5.0], "radius": 1e5}]}
    assert _refusal(_load, data).startswith("mutant.toml: obstacles[0].radius: must be at most 10000")


def test_a_denormal_tick_is_refused_in_one_line():
    """hypothesis found world.dt = 2.2e-309: duration / dt overflowed to inf and int() of it raised
    OverflowError from the loader; the tick now has a declared minimum."""
    message = _refusal(_load, _with(MINIMAL, "world", "dt", 2.2e-309))
    assert message.startswith("mutant.toml: world.dt: must be at least 1e-06"), message


def test_d_is_a_bounded_length_and_fov_a_bounded_angle():
    """controller.d had no bound of its own (only d < r) and sensing.fov_deg was capped by a
    separate check; both are bounds of the declaration now, which the schema states."""
    schema = json_schema()["properties"]
    assert schema["controller"]["properties"]["d"]["maximum"] == 1e4
    assert schema["sensing"]["properties"]["fov_deg"]["maximum"] == 360.0
    assert _refusal(_load, _with(MINIMAL, "sensing", "fov_deg", 400.0)) == \
        "mutant.toml: sensing.fov_deg: must be at most 360, got 400.0"


def test_an_integer_past_float_range_is_one_line_not_a_traceback():
    """tomllib reads integers of any size; float() of one past 1.8e308 raised OverflowError."""
    huge = 10**400
    assert "robots.radius: must be finite" in _refusal(_load, _with(MINIMAL, "robots", "radius", huge))
    assert "sensing.cluster_threshold: must be finite" in _refusal(
        _robot, _with(MINIMAL, "sensing", "cluster_threshold", huge))
    assert "leader.position: must lie within" in _refusal(_load, _with(MINIMAL, "leader", "position", [huge, 0]))


def test_the_drive_models_are_those_of_the_wire():
    assert DRIVE_MODELS == MODELS


def test_the_digest_covers_every_key_a_robot_reads_but_world_dt():
    """A robot whose tables differ from the world's says so by its digest. world.dt, which
    a robot reads for its escape durations, is outside it: covering it would change the
    digest of every built-in scenario (lockstep runs compare them), so it stays a known gap."""
    base = BASES["diamond"]
    uncovered = set()
    for table in TABLES:
        for k in read_by(table, "robot"):
            covered = ((table not in WORLD_SIDE_TABLES and k.name not in LAYOUT_KEYS.get(table, ()))
                       or k.name in ROBOT_SIDE_KEYS.get(table, ()))
            changed = robot_digest(_with(base, table, k.name, "changed")) != robot_digest(base)
            assert covered == changed, k.path
            if not covered:
                uncovered.add(k.path)
    assert uncovered == {"world.dt"}


# ---- the schema and the loader agree ----

# Where a refusal may come from a rule only the loaders check: the schema cannot say it.
CODE_ONLY = {where for rule in RULES if rule.schema is None for where in rule.where}
# JSON has no NaN; every other value a TOML file can hold is fair.
VALUES = st.one_of(
    st.sampled_from([0, 1, -1, 0.5, -0.5, 1e-300, -1e300, 1e300, 1e12, 1e7, math.inf, -math.inf, "x", "", True,
                     [], [1.0], [1.0, 2.0], [[0.0, 0.0], [1.0, 1.0]], [[1.0, 1.0], [0.0, 0.0]], {}, 2**63, 10**7,
                     20000, [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0]], "lidar", "unicycle", "olfati-saber",
                     "circle", "wall"]),
    st.floats(allow_nan=False), st.integers(min_value=-2**64, max_value=2**64), st.booleans(), st.text(max_size=4),
    st.lists(st.floats(allow_nan=False, min_value=-30, max_value=30), min_size=2, max_size=2),
    st.lists(st.lists(st.floats(allow_nan=False, min_value=-30, max_value=30), min_size=2, max_size=2), max_size=4))


def _where(message: str) -> str:
    """The key an error names, without array indices: obstacles[1].to -> obstacles.to."""
    assert message.startswith("mutant.toml: ") and "\n" not in message, message
    return re.sub(r"\[\d+\]", "", message[len("mutant.toml: "):].split(": ")[0])


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_the_schema_and_the_loader_agree_on_single_key_mutations(data):
    name = data.draw(st.sampled_from(BUILTINS), label="scenario")
    mutant = copy.deepcopy(BASES[name])
    obstacles = mutant.get("obstacles", [])
    where = data.draw(st.sampled_from(["", *TABLES, *(f"obstacles[{i}]" for i in range(len(obstacles)))]),
                      label="table")
    if where == "":
        table, names = mutant, {*TABLES, "obstacles"}
    elif where.startswith("obstacles"):
        table = obstacles[int(where[len("obstacles["):-1])]
        names = {"type", *(k.name for keys in OBSTACLE_KEYS.values() for k in keys)}
    else:
        table, names = mutant.setdefault(where, {}), {k.name for k in TABLES[where]}
    key = data.draw(st.sampled_from(sorted({*table, *names, "no_such_key"})), label="key")
    if data.draw(st.booleans(), label="delete"):
        table.pop(key, None)
    else:
        table[key] = data.draw(VALUES, label="value")
    schema_ok = TomlValidator(json_schema()).is_valid(mutant)
    try:
        _load(mutant)
    except ConfigError as e:
        # a file the schema takes but the loader refuses: only by a rule the schema cannot say
        assert not schema_ok or _where(str(e)) in CODE_ONLY, str(e)
        return
    # a file the loader takes, an editor must not flag
    assert schema_ok, [error.message for error in TomlValidator(json_schema()).iter_errors(mutant)]
