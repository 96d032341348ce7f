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
import tomllib
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any, Callable

from swarm.escape import METHODS as ESCAPE_METHODS, EscapeParams
from swarm.gamma import LeaderParams
from swarm.law import LawParams
from swarm.laws import LAWS
from swarm.messages import MODELS
from swarm.limits import Limits
from swarm.step import RobotSpec


# Sane limits of a scenario's numbers (docs/contract.md): far beyond any robot
# or arena, and small enough that nothing overflows on the way (a KD-tree of
# 1e300 m, a run of 1e12 s).
MAX_COORDINATE = 1e7      # m, any position in the file
MAX_LENGTH = 1e4          # m, ranges, radii, spacings, d and r
MAX_GAIN = 1e6            # the law's gains and epsilons
MAX_SPEED = 1e3           # m/s or rad/s
MAX_DT = 10.0             # s
# The escape layer keeps window / dt distances per robot (80 kB at this cap);
# a window of 10 s at dt = 0.1 s is 100.
MAX_WINDOW_TICKS = 10_000
MAX_ESCAPE_GAIN = 100.0   # multiples of c1_gamma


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

    def table(self, key: str) -> "Table":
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
    law = t.get("law", str, "sakai", choices=tuple(LAWS))
    eps0 = t.get("eps0", float, 0.001, positive=True, maximum=MAX_GAIN)
    eps1 = t.get("eps1", float, 0.1, positive=True, maximum=MAX_GAIN)
    eps2 = t.get("eps2", float, 0.01, positive=True, maximum=MAX_GAIN)
    h = t.get("h", float, 0.2, positive=True)
    if not h < 1.0:
        raise t.error("h", f"must be in (0, 1), got {h!r}")
    r = t.get("r", float, 1.0, positive=True, maximum=MAX_LENGTH)
    d = t.get("d", float, 0.8, positive=True)
    if not d < r:
        raise t.error("d", f"must be smaller than r = {r}, got {d!r}")
    c1_beta = t.get("c1_beta", float, 2.5, positive=True, maximum=MAX_GAIN)
    c1_gamma = t.get("c1_gamma", float, 0.2, positive=True, maximum=MAX_GAIN)
    c2_beta = t.get("c2_beta", float, 2.0 * math.sqrt(c1_beta), positive=True, maximum=MAX_GAIN)
    c2_gamma = t.get("c2_gamma", float, math.sqrt(c1_gamma), positive=True, maximum=MAX_GAIN)
    t.done()
    return ControllerParams(law, LawParams(eps0=eps0, eps1=eps1, eps2=eps2, h=h, d=d, r=r,
                                           c1_beta=c1_beta, c2_beta=c2_beta,
                                           c1_gamma=c1_gamma, c2_gamma=c2_gamma))


def escape_from_table(t: Table, dt: float) -> EscapeParams:
    """The [escape] table, its durations counted in ticks of the scenario's
    world.dt (s); off by default, which is the paper's law to the bit."""
    default = EscapeParams()
    longest = MAX_WINDOW_TICKS * dt
    escape = EscapeParams(
        enabled=t.get("enabled", bool, default.enabled),
        method=t.get("method", str, default.method, choices=ESCAPE_METHODS),
        window=t.get("window", float, default.window, positive=True, maximum=longest),
        far=t.get("far", float, default.far, minimum=0.0, maximum=MAX_LENGTH),
        progress=t.get("progress", float, default.progress, minimum=0.0, maximum=MAX_LENGTH),
        gain=t.get("gain", float, default.gain, minimum=1.0, maximum=MAX_ESCAPE_GAIN),
        ramp=t.get("ramp", float, default.ramp, positive=True, maximum=longest),
        circulation=t.get("circulation", float, default.circulation, minimum=0.0, maximum=MAX_GAIN),
        release=t.get("release", float, default.release, minimum=0.0, maximum=MAX_LENGTH),
        detour=t.get("detour", float, default.detour, positive=True, maximum=MAX_LENGTH),
        timeout=t.get("timeout", float, default.timeout, positive=True, maximum=1e7),
        dt=dt)
    t.done()
    return escape


def drive_from_table(t: Table) -> tuple[str, float]:
    """robots.model and robots.offset (m): what a robot drives."""
    return t.get("model", str, "point", choices=MODELS), t.get("offset", float, 0.1, positive=True, maximum=MAX_LENGTH)


def max_speed_from_table(robots: Table) -> float:
    return robots.get("max_speed", float, Limits().max_speed, positive=True, maximum=MAX_SPEED)


def bounds_from_table(world: Table) -> tuple[tuple[float, float], tuple[float, float]]:
    bounds = world.points("bounds", Limits().bounds)
    if len(bounds) != 2 or not (bounds[0][0] < bounds[1][0] and bounds[0][1] < bounds[1][1]):
        raise world.error("bounds", f"expected [[xmin, ymin], [xmax, ymax]] with min < max, got {bounds!r}")
    return bounds[0], bounds[1]


def robot_spec_from_tables(top: Table) -> RobotSpec:
    """What a robot reads of its scenario: [controller], [escape], robots.model/offset/max_speed,
    world.bounds/dt and sensing.cluster_threshold (the world's tables say the rest)."""
    controller = controller_from_table(top.table("controller"))
    robots = top.table("robots")
    model, offset = drive_from_table(robots)
    threshold = top.table("sensing").get("cluster_threshold", float, 0.05, positive=True)
    world = top.table("world")
    limits = Limits(max_speed_from_table(robots), bounds_from_table(world))
    dt = world.get("dt", float, 0.1, positive=True, maximum=MAX_DT)
    return RobotSpec(controller.law, controller.gains, model, offset, threshold, limits,
                     escape_from_table(top.table("escape"), dt))


def load_robot_spec(spec: str | Path) -> RobotSpec:
    """A robot process's view of a scenario file (or built-in scenario)."""
    source = read_source(spec)
    return robot_spec_from_tables(Table(source.data, "", source.name))


def leader_from_table(t: Table) -> LeaderParams:
    leader = LeaderParams(position=t.point("position", (0.0, 0.0)),
                          velocity=t.point("velocity", (0.1, 0.0)),
                          waypoints=t.points("waypoints", ()),
                          speed=t.get("speed", float, 0.1, positive=True, maximum=MAX_SPEED))
    if leader.waypoints and "velocity" in t.data:
        raise t.error("velocity", "give either velocity or waypoints, not both")
    t.done()
    return leader


def load_leader(spec: str | Path) -> tuple[LeaderParams, float]:
    """The [leader] table and world.dt of a scenario, as the leader process needs them."""
    source = read_source(spec)
    top = Table(source.data, "", source.name)
    dt = top.table("world").get("dt", float, 0.1, positive=True, maximum=MAX_DT)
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
