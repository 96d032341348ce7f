"""Reading TOML tables into frozen dataclasses with errors that name the key.

Shared by the world's scenario loader and by the robot and leader
processes, which read only their own tables of the same scenario. A file is
given by path or, for the built-in scenarios and fault plans that ship in
the package, by name.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import re
import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from swarm.escape import EscapeParams
from swarm.gamma import LeaderParams
from swarm.law import LawParams
from swarm.limits import Limits
from swarm.scenario_keys import (
    ABSENT,
    CONTROLLER_KEYS,
    ESCAPE_KEYS,
    LEADER_KEYS,
    MAX_COORDINATE,
    REQUIRED,
    Derived,
    Key,
    read_by,
)
from swarm.step import RobotSpec

_LARGEST_FLOAT = int(sys.float_info.max)


class ConfigError(ValueError):
    """A bad configuration file; the message is one line naming file and key."""


_TYPE_NAMES = {float: "a number", int: "an integer", str: "a string", bool: "true or false",
               list: "an array", dict: "a table"}


class Table:
    """One TOML table being read: typed access, and unknown keys are an error."""

    def __init__(self, data: Any, where: str, file: str) -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{file}: [{where}] must be a table")
        self.data = data
        self.where = where
        self.file = file
        self.used: set[str] = set()

    def error(self, key: str, message: str) -> ConfigError:
        name = f"{self.where}.{key}" if self.where else key
        return ConfigError(f"{self.file}: {name}: {message}")

    def get(self, key: str, kind: type[Any], default: Any = ..., *, minimum: float | None = None,
            maximum: float | None = None, positive: bool = False,
            choices: tuple[str, ...] | None = None) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise self.error(key, "missing")
            return default
        value: Any = self.data[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            # TOML integers have no size limit in tomllib; one past float's range is no number we run
            if abs(value) > _LARGEST_FLOAT:
                raise self.error(key, f"must be finite, got an integer of {len(str(abs(value)))} digits")
            value = float(value)
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise self.error(key, f"expected {_TYPE_NAMES[kind]}, got {value!r}")
        if kind is float and not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value!r}")
        if positive and not value > 0:
            raise self.error(key, f"must be positive, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(key, f"must be at least {minimum}, got {value!r}")
        if maximum is not None and value > maximum:
            raise self.error(key, f"must be at most {maximum:g}, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def key(self, declared: Key, default: Any = REQUIRED, dt: float | None = None) -> Any:
        """The value of a declared key (swarm/scenario_keys.py), checked against its
        declaration; default stands in for a Derived one, dt (s) is world.dt for a
        maximum counted in ticks."""
        name = declared.name
        self.used.add(name)
        if name not in self.data:
            if default is REQUIRED and not isinstance(declared.default, Derived):
                default = declared.default
            if default is REQUIRED:
                raise self.error(name, "missing")
            return None if default is ABSENT else default
        value = self.data[name]
        if declared.kind in ("point", "points", "box"):
            return self._points(declared, value)
        kind = {"number": float, "integer": int, "string": str, "boolean": bool}[declared.kind]
        if kind is float and declared.open_ended and value == math.inf:
            return math.inf
        maximum = declared.maximum
        if declared.max_ticks is not None:
            assert dt is not None, f"{declared.path} is counted in ticks of world.dt"
            maximum = declared.max_ticks * dt
        if declared.positive and declared.below is not None:
            value = self.get(name, kind, maximum=maximum, choices=declared.choices)
            if not 0.0 < value < declared.below:
                raise self.error(name, f"must be in (0, {declared.below:g}), got {value!r}")
            return value
        return self.get(name, kind, minimum=declared.minimum, maximum=maximum, positive=declared.positive,
                        choices=declared.choices)

    def _points(self, declared: Key, value: Any) -> Any:
        name = declared.name
        if declared.kind == "point":
            return self.point(name)
        points = self.points(name)
        if declared.kind == "box" and (len(points) != 2 or not (points[0][0] < points[1][0]
                                                                and points[0][1] < points[1][1])):
            raise self.error(name, f"expected [[xmin, ymin], [xmax, ymax]] with min < max, got {value!r}")
        return points

    def keys(self, declared: tuple[Key, ...], dt: float | None = None) -> dict[str, Any]:
        """Every declared key of this table, by name, in declaration order (a Derived
        default is computed from the key it names, read before it)."""
        values: dict[str, Any] = {}
        for k in declared:
            default = k.default.compute(values[k.default.source]) if isinstance(k.default, Derived) else REQUIRED
            values[k.name] = self.key(k, default, dt)
        return values

    def point(self, key: str, default: Any = ...) -> tuple[float, float]:
        value = self.get(key, list, default)
        if value is default:
            return value
        return as_point(value, lambda message: self.error(key, message))

    def points(self, key: str, default: Any = ...) -> tuple[tuple[float, float], ...]:
        value = self.get(key, list, default)
        if value is default:
            return value
        return tuple(as_point(v, functools.partial(self.error, f"{key}[{i}]")) for i, v in enumerate(value))

    def table(self, key: str) -> Table:
        self.used.add(key)
        return Table(self.data.get(key, {}), key if self.where == "" else f"{self.where}.{key}",
                     self.file)

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.error(unknown[0], "unknown key")


def as_point(value: Any, error: Callable[[str], Exception]) -> tuple[float, float]:
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise error(f"expected [x, y], got {value!r}")
    if any(isinstance(v, int) and abs(v) > _LARGEST_FLOAT for v in value):
        raise error(f"must lie within ±{MAX_COORDINATE:g} m, got an integer past float's range")
    x, y = float(value[0]), float(value[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise error(f"must be finite, got {value!r}")
    if max(abs(x), abs(y)) > MAX_COORDINATE:
        raise error(f"must lie within ±{MAX_COORDINATE:g} m, got {value!r}")
    return x, y


def parse_toml(text: str, name: str) -> dict:
    """TOML text that came from somewhere other than a file (e.g. a recording's metadata)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{name}: not valid TOML: {e}") from None
    except RecursionError:  # tomllib recurses once per nested array or inline table
        raise ConfigError(f"{name}: not valid TOML: nested too deep") from None
    except ValueError as e:  # an integer of more digits than Python converts (sys.int_info)
        raise ConfigError(f"{name}: not valid TOML: {str(e)[:120]}") from None


# Where the built-in scenario files and fault plans ship (scenarios/ in the repository).
SCENARIOS = "swarm.scenarios"
PLANS = "swarm.scenarios.plans"


@dataclass(frozen=True)
class Source:
    """A TOML file as read: its name (for error messages), its text and its tables."""

    name: str
    text: str
    data: dict


def builtins(package: str = SCENARIOS) -> dict[str, Traversable]:
    """The built-in files of a package, by name (file name without .toml)."""
    return {f.name[:-len(".toml")]: f for f in sorted(resources.files(package).iterdir(), key=lambda f: f.name)
            if f.name.endswith(".toml")}


# A full stop that ends a sentence: not that of an abbreviation such as "Fig. 4".
_SENTENCE_END = re.compile(r"(?<!\bFig)(?<!\bSec)(?<!\beq)(?<!\bref)(?<!\be\.g)\.(\s|$)")


def describe(text: str) -> str:
    """The first sentence of a file's leading comment: its one-line description."""
    lines = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    words = " ".join(lines)
    end = _SENTENCE_END.search(words)
    return words if end is None else words[:end.start() + 1]


def read_source(spec: str | Path, package: str = SCENARIOS, what: str = "scenario") -> Source:
    """A file given by path, or else a built-in one by name (e.g. "diamond")."""
    path: Path | Traversable = Path(spec)
    if not Path(spec).exists():
        found = builtins(package)
        if str(spec) not in found:
            raise ConfigError(f"{spec}: no such file, and no built-in {what} of that name "
                              f"(built-in: {', '.join(found)})")
        path = found[str(spec)]
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: {getattr(e, 'strerror', None) or e}") from None
    return Source(str(path), text, parse_toml(text, str(path)))


@dataclass(frozen=True)
class ControllerParams:
    law: str
    gains: LawParams


def controller_from_table(t: Table) -> ControllerParams:
    values = t.keys(CONTROLLER_KEYS)
    if not values["d"] < values["r"]:
        raise t.error("d", f"must be smaller than r = {values['r']}, got {values['d']!r}")
    t.done()
    law = values.pop("law")
    return ControllerParams(law, LawParams(**values))


def escape_from_table(t: Table, dt: float) -> EscapeParams:
    """The [escape] table, its durations counted in ticks of the scenario's
    world.dt (s); off by default, which is the paper's law to the bit."""
    escape = EscapeParams(**t.keys(ESCAPE_KEYS, dt), dt=dt)
    t.done()
    return escape


# The tables whose robot-read keys are RobotSpec's own fields (swarm/step.py);
# robots.max_speed and world.bounds are its Limits, [controller] and [escape] its law and escape.
SPEC_TABLES = ("robots", "sensing")
LIMITS_KEYS = ("max_speed",)


def spec_fields(table: str, values: Any) -> dict[str, Any]:
    """RobotSpec's fields of a SPEC_TABLES table, from its read values (a dict) or its params (a dataclass)."""
    get = values.get if isinstance(values, dict) else lambda name: getattr(values, name)
    return {k.name: get(k.name) for k in read_by(table, "robot") if k.name not in LIMITS_KEYS}


def robot_spec_from_tables(top: Table) -> RobotSpec:
    """What a robot reads of its scenario: [controller], [escape], and of the
    other tables the keys swarm/scenario_keys.py declares it a reader of
    (robots.model/offset/max_speed, world.bounds/dt, sensing.cluster_threshold)."""
    controller = controller_from_table(top.table("controller"))
    read = {name: top.table(name).keys(read_by(name, "robot")) for name in SPEC_TABLES}
    world = top.table("world").keys(read_by("world", "robot"))
    fields = {name: value for table in SPEC_TABLES for name, value in spec_fields(table, read[table]).items()}
    return RobotSpec(controller.law, controller.gains, limits=Limits(read["robots"]["max_speed"], world["bounds"]),
                     escape=escape_from_table(top.table("escape"), world["dt"]), **fields)


def load_robot_spec(spec: str | Path) -> RobotSpec:
    """A robot process's view of a scenario file (or built-in scenario)."""
    source = read_source(spec)
    return robot_spec_from_tables(Table(source.data, "", source.name))


def leader_from_table(t: Table) -> LeaderParams:
    leader = LeaderParams(**t.keys(LEADER_KEYS))
    if leader.waypoints and "velocity" in t.data:
        raise t.error("velocity", "give either velocity or waypoints, not both")
    t.done()
    return leader


def load_leader(spec: str | Path) -> tuple[LeaderParams, float]:
    """The [leader] table and world.dt of a scenario, as the leader process needs them."""
    source = read_source(spec)
    top = Table(source.data, "", source.name)
    dt = top.table("world").keys(read_by("world", "leader"))["dt"]
    return leader_from_table(top.table("leader")), dt


# Tables only the world and the leader read; every other table of a scenario
# (controller, robots, sensing, and any robot-side table added later) shapes
# what a robot does, so its digest covers them.
WORLD_SIDE_TABLES = ("world", "leader", "obstacles")
# Where the world places the robots, and how many, changes no robot's behaviour:
# `swarm world --robots N` runs with robots that read the file without it.
LAYOUT_KEYS = {"robots": ("count", "spawn_box", "positions", "min_spacing")}
# world.bounds is a robot-side key of a world-side table (swarm.limits).
ROBOT_SIDE_KEYS = {"world": ("bounds",)}


def _canonical(value: Any) -> Any:
    """TOML data with 1 and 1.0 alike (both read as the same float), for hashing."""
    if isinstance(value, dict):
        return {k: _canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, list):
        return [_canonical(v) for v in value]
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def robot_digest(data: dict) -> str:
    """16 hex digits of SHA-256 over the robot-side part of a scenario's parsed TOML:
    equal tables give an equal digest, whatever their order, comments or number spelling."""
    side = {}
    for name, table in data.items():
        if name in WORLD_SIDE_TABLES:
            kept = ROBOT_SIDE_KEYS.get(name, ())
            if isinstance(table, dict) and any(k in table for k in kept):
                side[name] = {k: table[k] for k in kept if k in table}
            continue
        if isinstance(table, dict) and name in LAYOUT_KEYS:
            table = {k: v for k, v in table.items() if k not in LAYOUT_KEYS[name]}
        side[name] = table
    text = json.dumps(_canonical(side), sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def scenario_digest(spec: str | Path) -> str:
    """robot_digest of a scenario file or built-in scenario."""
    return robot_digest(read_source(spec).data)
