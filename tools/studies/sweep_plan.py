"""A sweep file read into a plan: every trial's scenario, validated before anything runs.

The trials are the product of the axes (in the file's order) times the
seeds. Each cell's scenario is the base scenario's tables with [set] and the
cell's axis values written into them, then read by the scenario loader
(world/scenario.py), so a bad value fails with the scenario file's one-line
error, naming the sweep file and the key. A trial is known by its key: its
axis values and seed, not its place in the product, so a sweep that gains
values or seeds keeps the trials it already finished.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm.config import ConfigError, Table, read_source
from swarm.scenario_keys import MAX_SEED
from swarm.tools.studies.sweep_keys import (
    FIGURE_KEYS,
    MAX_AXIS_VALUES,
    MAX_FIGURES,
    MAX_TRIALS,
    OBSTACLE_LAYOUT_KEYS,
    SWEEP_KEYS,
)
from swarm.tools.studies.trial_metrics import METRICS
from swarm.world.layouts import OBSTACLE_RADIUS, lattice, random_layout
from swarm.world.scenario import Circle, Obstacle, Scenario, check_history, scenario_from_data

# Where the built-in sweep files ship (scenarios/sweeps/ in the repository).
SWEEPS = "swarm.scenarios.sweeps"
# The version of a plan's identity (fingerprint): a change to how a trial is
# made from its file bumps it, so an old log is not resumed into a new meaning.
PLAN_VERSION = 1
# A --set line is quoted in an error; past this it is clipped.
MAX_SET_CHARS = 10_000


@dataclasses.dataclass(frozen=True)
class Axis:
    """One axis: a scenario key and its values, or a table whose values are tables
    of keys that change together (columns: one per key)."""

    name: str
    values: tuple[Any, ...]
    columns: tuple[str, ...]

    def cells(self, value: Any) -> tuple[Any, ...]:
        """This value as the row's columns (a table's missing key: None, the base's)."""
        if isinstance(value, dict):
            return tuple(value.get(c.split(".", 1)[1]) for c in self.columns)
        return (value,)


@dataclasses.dataclass(frozen=True)
class Figure:
    metric: str
    x: str
    y: str = ""
    by: str = ""


@dataclasses.dataclass(frozen=True)
class Trial:
    index: int                    # its place in the plan's table
    key: str                      # its identity: axis values and seed, as JSON
    cells: tuple[Any, ...]        # the value of each of the plan's columns
    seed: int
    scenario: Scenario


@dataclasses.dataclass(frozen=True)
class Plan:
    name: str
    source: str                   # the sweep file, as errors name it
    description: str
    axes: tuple[Axis, ...]
    seeds: tuple[int, ...]
    batch: int
    trials: tuple[Trial, ...]
    fingerprint: str              # the sha256 of what makes a trial's result (not its axis values)
    figures: tuple[Figure, ...]

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(c for axis in self.axes for c in axis.columns)


def parse_set(line: str) -> tuple[list[str], Any]:
    """`--set PATH=VALUE`: a dotted path in the sweep file and a TOML value (a bare word is a string)."""
    clipped = line if len(line) <= 200 else line[:200] + "…"
    if len(line) > MAX_SET_CHARS or "=" not in line:
        raise ConfigError(f"--set {clipped}: expected PATH=VALUE, e.g. sweep.seeds=2 or axes.robots.count=[1,10]")
    path, text = (part.strip() for part in line.split("=", 1))
    parts = path.split(".")
    if not all(parts):
        raise ConfigError(f"--set {clipped}: {path!r} is not a dotted path such as set.world.duration")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError, ValueError):
        if not text.replace("-", "").replace("_", "").isalnum():
            raise ConfigError(f"--set {clipped}: {text!r} is not a TOML value (quote a string)") from None
        value = text
    return parts, value


def _apply_sets(data: dict, sets: Sequence[str], name: str) -> dict:
    out = copy.deepcopy(data)
    for line in sets:
        parts, value = parse_set(line)
        table = out
        for i, part in enumerate(parts[:-1]):
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise ConfigError(f"{name}: {'.'.join(parts[:i + 1])}: is not a table; --set cannot go into it")
        table[parts[-1]] = value
    return out


def _flatten(t: Table, what: str) -> list[tuple[str, Any]]:
    """[set] or [axes] as (table.key or table, value), in the file's order."""
    out: list[tuple[str, Any]] = []
    for table, value in t.data.items():
        t.used.add(table)
        if isinstance(value, dict):
            out.extend((f"{table}.{name}", v) for name, v in value.items())
        elif what == "axes" and isinstance(value, list):
            out.append((table, value))
        else:
            raise t.error(table, f"expected table.key = {'[values]' if what == 'axes' else 'value'}, "
                                 f"got {table} = {value!r}")
    return out


def _axis(t: Table, name: str, values: Any) -> Axis:
    if not isinstance(values, list) or not values:
        raise t.error(name, f"expected a non-empty array of values, got {values!r}")
    if len(values) > MAX_AXIS_VALUES:
        raise t.error(name, f"{len(values)} values; at most {MAX_AXIS_VALUES}")
    if "." in name:
        columns: tuple[str, ...] = (name,)
    else:   # a table of keys that change together
        if not all(isinstance(v, dict) and v for v in values):
            raise t.error(name, "a table's values are tables of its keys, e.g. "
                                f"{name} = [{{key = value}}, …], got {values!r}")
        keys = list(dict.fromkeys(k for v in values for k in v))
        columns = tuple(f"{name}.{k}" for k in keys)
    seen: set[str] = set()
    for v in values:
        text = json.dumps(_same(v), sort_keys=True)
        if text in seen:
            raise t.error(name, f"the value {v!r} is given twice")
        seen.add(text)
    return Axis(name, tuple(values), columns)


def _same(value: Any) -> Any:
    """A value as equality sees it: 1 and 1.0 are one value (and one cell of the summary)."""
    if isinstance(value, dict):
        return {k: _same(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_same(v) for v in value]
    return float(value) if isinstance(value, int) and not isinstance(value, bool) else value


def _assignments(name: str, value: Any) -> list[tuple[str, Any]]:
    if isinstance(value, dict):
        return [(f"{name}.{k}", v) for k, v in value.items()]
    return [(name, value)]


def _layout(layout: dict[str, Any], seed: int, file: str) -> tuple[Obstacle, ...] | None:
    """The obstacles of a layout family, or None: the base scenario's."""
    values = Table(layout, "obstacles", file).keys(OBSTACLE_LAYOUT_KEYS)
    if values["layout"] == "scenario":
        if "gap" in layout:
            raise ConfigError(f"{file}: obstacles.gap: needs obstacles.layout = \"lattice\" or \"random\"")
        return None
    if values["layout"] == "lattice":
        centres = lattice(values["gap"])
    else:
        try:   # the layout is drawn from the trial's seed, as `swarm experiment random-layout` draws it
            centres = random_layout(np.random.default_rng([seed, 1]), min_gap=values["gap"])
        except ValueError as e:
            raise ConfigError(f"{file}: obstacles.gap: {e}") from None
    return tuple(Circle(center=(float(x), float(y)), radius=OBSTACLE_RADIUS) for x, y in centres)


def _cell_scenario(base: dict, assignments: list[tuple[str, Any]], seed: int,
                   file: str) -> tuple[Scenario, dict[str, Any]]:
    """The scenario of one cell at this seed, validated; and its layout keys."""
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    layout: dict[str, Any] = {}
    for path, value in assignments:
        table, key = path.split(".", 1)
        if (table, key) == ("world", "seed"):
            raise ConfigError(f"{file}: world.seed: is the trial's seed; set sweep.seeds and sweep.first_seed")
        if table == "obstacles":
            if key not in {k.name for k in OBSTACLE_LAYOUT_KEYS}:
                raise ConfigError(f"{file}: obstacles.{key}: unknown key (a sweep sets obstacles.layout and "
                                  "obstacles.gap; other obstacles come from the base scenario)")
            layout[key] = value
            continue
        if not isinstance(data.get(table, {}), dict):
            raise ConfigError(f"{file}: {table}: must be a table")
        data.setdefault(table, {})[key] = value
    data.setdefault("world", {})["seed"] = seed
    obstacles = _layout(layout, seed, file)
    if obstacles is not None:
        data["obstacles"] = []   # placed below, without a round trip through TOML's tables
    scenario = scenario_from_data(data, file, "")
    check_history(scenario.world, scenario.robots.count, file)
    if obstacles is not None:
        scenario = dataclasses.replace(scenario, obstacles=obstacles)
    if not scenario.obstacles:
        # tools/studies/trial_metrics.py: "passed" is beyond the far edge of the obstacles
        raise ConfigError(f"{file}: obstacles: the base scenario has none, and a trial's pass rate is measured "
                          "past them; set obstacles.layout = \"lattice\" or \"random\", or another base")
    return scenario, layout


def _figures(top: Table, columns: tuple[str, ...], file: str) -> tuple[Figure, ...]:
    top.used.add("figures")
    raw = top.data.get("figures", [])
    if not isinstance(raw, list) or len(raw) > MAX_FIGURES:
        raise ConfigError(f"{file}: figures: expected at most {MAX_FIGURES} tables ([[figures]])")
    figures = []
    for i, item in enumerate(raw):
        t = Table(item, f"figures[{i}]", file)
        values = t.keys(FIGURE_KEYS)
        t.done()
        if values["metric"] not in METRICS:
            raise t.error("metric", f"must be one of {', '.join(METRICS)}; got {values['metric']!r}")
        for name in ("x", "y", "by"):
            if values[name] and values[name] not in columns:
                raise t.error(name, f"must be an axis of the sweep ({', '.join(columns)}); got {values[name]!r}")
        if values["y"] and values["by"]:
            raise t.error("by", "a heat map (y) has no lines to split by")
        figures.append(Figure(**values))
    return tuple(figures)


def _base_spec(base: str, sweep_file: str) -> str:
    beside = Path(sweep_file).parent / base
    return str(beside) if Path(sweep_file).exists() and not Path(base).is_absolute() and beside.exists() else base


def load_plan(spec: str | Path, sets: Sequence[str] = ()) -> Plan:
    """Read, check and expand a sweep file (path or built-in name); ConfigError with one line."""
    source = read_source(spec, SWEEPS, "sweep file")
    file = source.name
    data = _apply_sets(source.data, sets, file)
    top = Table(data, "", file)
    sweep_table = top.table("sweep")
    if "sweep" not in data:
        raise ConfigError(f"{file}: [sweep] table missing (it names the base scenario)")
    options = sweep_table.keys(SWEEP_KEYS)
    sweep_table.done()
    fixed = _flatten(top.table("set"), "set")
    axes_table = top.table("axes")
    axes = tuple(_axis(axes_table, name, values) for name, values in _flatten(axes_table, "axes"))
    columns = tuple(c for axis in axes for c in axis.columns)
    if len(set(columns)) != len(columns):
        raise ConfigError(f"{file}: axes: a key is swept twice ({', '.join(columns)})")
    for name, _ in fixed:
        if name in columns:
            raise ConfigError(f"{file}: set.{name}: is also an axis")
    figures = _figures(top, columns, file)
    top.done()
    seeds = tuple(range(options["first_seed"], options["first_seed"] + options["seeds"]))
    if seeds[-1] > MAX_SEED:
        raise ConfigError(f"{file}: sweep.seeds: the last seed {seeds[-1]} is past world.seed's maximum {MAX_SEED}")
    count = math.prod(len(a.values) for a in axes) * len(seeds)
    if count > MAX_TRIALS:
        raise ConfigError(f"{file}: axes: {count} trials; at most {MAX_TRIALS}")
    base = read_source(_base_spec(options["base"], file))
    trials: list[Trial] = []
    for combination in itertools.product(*(a.values for a in axes)):
        assignments = fixed + [pair for a, v in zip(axes, combination, strict=True) for pair in _assignments(a.name, v)]
        cell, layout = _cell_scenario(base.data, assignments, seeds[0], file)
        cells = tuple(c for a, v in zip(axes, combination, strict=True) for c in a.cells(v))
        random = layout.get("layout") == "random"
        for seed in seeds:
            scenario = cell.with_seed(seed)
            if random and seed != seeds[0]:
                obstacles = _layout(layout, seed, file)
                assert obstacles is not None  # a random layout has obstacles of its own
                scenario = dataclasses.replace(scenario, obstacles=obstacles)
            key = json.dumps([*zip(columns, cells, strict=True), ("seed", seed)])
            trials.append(Trial(len(trials), key, cells, seed, scenario))
    fingerprint = hashlib.sha256(json.dumps(
        {"version": PLAN_VERSION, "base": base.text, "set": fixed, "columns": columns},
        sort_keys=True, default=str).encode()).hexdigest()
    name = options["name"] or Path(file).stem
    return Plan(name, file, options["description"], axes, seeds, options["batch"], tuple(trials), fingerprint,
                figures)

