"""Scenario files (docs/contract.md): TOML into frozen dataclasses.

Every error is a ConfigError whose one-line message names the file and key.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import tomli_w

from swarm.config import (
    ConfigError,
    ControllerParams,
    Table,
    controller_from_table,
    escape_from_table,
    leader_from_table,
    parse_toml,
    read_source,
    spec_fields,
)
from swarm.drive import DRIVES
from swarm.escape import EscapeParams
from swarm.gamma import LeaderParams
from swarm.laws import LAWS
from swarm.limits import Limits, within
from swarm.scenario_keys import (
    MAX_COVERAGE,
    OBSTACLE_KEYS,
    OBSTACLE_TYPE,
    ROBOTS_KEYS,
    SENSING_KEYS,
    WORLD_KEYS,
    default_of,
)
from swarm.step import RobotSpec
from swarm.world.geometry import is_convex_ccw
from swarm.world.raycast import Scanner

MAX_HISTORY_BYTES = 4 * 2**30


@dataclass(frozen=True)
class Circle:
    center: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class Polygon:
    vertices: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Wall:
    start: tuple[float, float]
    end: tuple[float, float]


Obstacle = Circle | Polygon | Wall


@dataclass(frozen=True)
class WorldParams:
    dt: float = default_of("world", "dt")
    duration: float = default_of("world", "duration")
    seed: int = default_of("world", "seed")
    bounds: tuple[tuple[float, float], tuple[float, float]] = default_of("world", "bounds")

    @property
    def open_ended(self) -> bool:
        """duration = inf: a run on real hosts that ends when the operator stops it."""
        return math.isinf(self.duration)

    @property
    def ticks(self) -> int:
        return sys.maxsize if self.open_ended else int(round(self.duration / self.dt))

    def history_bytes(self, robots: int) -> int:
        """Memory of every tick's q, p (N, 2) and gamma (2, 2): what `--out` keeps."""
        return (self.ticks + 1) * (robots * 4 + 4) * 8


def check_history(world: WorldParams, robots: int, path: str) -> None:
    """Refuse, before allocating, a per-tick history this machine could not hold."""
    if world.open_ended:
        raise ConfigError(f"{path}: world.duration: an open-ended run (inf) keeps no per-tick history for --out; "
                          "drop --out (--record or --metrics keep what an open-ended run has)")
    if world.history_bytes(robots) > MAX_HISTORY_BYTES:
        raise ConfigError(f"{path}: world.duration: {world.ticks} ticks of {robots} robots need "
                          f"{world.history_bytes(robots) / 2**30:.1f} GiB of history (at most "
                          f"{MAX_HISTORY_BYTES / 2**30:.0f}); shorten the run, or record it instead of --out")


@dataclass(frozen=True)
class RobotParams:
    count: int
    spawn_box: tuple[tuple[float, float], tuple[float, float]] | None = None
    min_spacing: float = default_of("robots", "min_spacing")
    positions: tuple[tuple[float, float], ...] = default_of("robots", "positions")
    radius: float = default_of("robots", "radius")
    model: str = default_of("robots", "model")
    # unicycle (Kobuki, paper Sec. VII): offset l of the controlled point and wheel limits
    offset: float = default_of("robots", "offset")
    v_max: float = default_of("robots", "v_max")
    omega_max: float = default_of("robots", "omega_max")
    max_speed: float = default_of("robots", "max_speed")


@dataclass(frozen=True)
class SensingParams:
    """ideal: closest points (Sec. VI). lidar: a laser scan (Sec. VII), by default the
    paper's two URG-04LX giving 360 deg at 0.36 deg steps, 0.02-4.0 m."""

    mode: str = default_of("sensing", "mode")
    beams: int = default_of("sensing", "beams")
    fov_deg: float = default_of("sensing", "fov_deg")
    range_min: float = default_of("sensing", "range_min")
    range_max: float = default_of("sensing", "range_max")
    noise_std: float = default_of("sensing", "noise_std")          # m, Gaussian, on beams that hit
    cluster_threshold: float = default_of("sensing", "cluster_threshold")  # m, the paper's grouping distance

    @property
    def scanner(self) -> Scanner:
        fov = np.deg2rad(self.fov_deg)
        return Scanner(beams=self.beams, start=-fov / 2.0, increment=fov / self.beams,
                       range_min=self.range_min, range_max=self.range_max)


@dataclass(frozen=True)
class Scenario:
    path: str
    world: WorldParams
    leader: LeaderParams
    robots: RobotParams
    controller: ControllerParams
    sensing: SensingParams
    obstacles: tuple[Obstacle, ...] = field(default=())
    text: str = ""
    escape: EscapeParams = EscapeParams()

    @property
    def limits(self) -> Limits:
        return Limits(self.robots.max_speed, self.world.bounds)

    @property
    def robot_spec(self) -> RobotSpec:
        """What each robot knows of itself (the tables a robot process reads)."""
        fields = {**spec_fields("robots", self.robots), **spec_fields("sensing", self.sensing)}
        return RobotSpec(self.controller.law, self.controller.gains, limits=self.limits, escape=self.escape, **fields)

    def with_seed(self, seed: int) -> Scenario:
        return replace(self, world=replace(self.world, seed=seed))

    def with_duration(self, duration: float) -> Scenario:
        return replace(self, world=replace(self.world, duration=duration))


@dataclass(frozen=True)
class Overrides:
    """Command-line changes to a scenario (--seed, --duration, --robots). They are
    applied to the file's tables before validation, so a bad value fails as it
    would in the file, and the recorded text is that of the scenario that ran."""

    seed: int | None = None
    duration: float | None = None
    robots: int | None = None

    def apply(self, data: dict, name: str) -> dict:
        changes = {("world", "seed"): self.seed, ("world", "duration"): self.duration,
                   ("robots", "count"): self.robots}
        out = {key: dict(value) if isinstance(value, dict) else value for key, value in data.items()}
        for (table, key), value in changes.items():
            if value is None:
                continue
            if not isinstance(out.get(table, {}), dict):
                break  # validation names the bad table
            if (table, key) == ("robots", "count") and "positions" in out.get("robots", {}):
                raise ConfigError(f"{name}: robots.positions lists the robots; --robots cannot change that")
            out.setdefault(table, {})[key] = value
        return out

    def __bool__(self) -> bool:
        return any(v is not None for v in (self.seed, self.duration, self.robots))


def _world(t: Table) -> WorldParams:
    world = WorldParams(**t.keys(WORLD_KEYS))
    t.done()
    return world


def _robots(t: Table) -> RobotParams:
    robots = RobotParams(**t.keys(ROBOTS_KEYS))
    if robots.positions and robots.count != len(robots.positions):
        raise t.error("count", f"is {robots.count} but positions lists {len(robots.positions)} robots")
    if not robots.positions and robots.spawn_box is None:
        raise t.error("spawn_box", "missing (give spawn_box or positions)")
    if robots.spawn_box is not None and not robots.positions:
        (x0, y0), (x1, y1) = robots.spawn_box
        count, spacing = robots.count, robots.min_spacing
        covered, area = count * np.pi * (0.5 * spacing) ** 2, (x1 - x0 + spacing) * (y1 - y0 + spacing)
        if covered > MAX_COVERAGE * area:
            raise t.error("spawn_box", f"{count} robots {spacing} m apart cover {covered / area:.0%} of the box "
                                       f"(with half a spacing around it); at most {MAX_COVERAGE:.0%} can be placed")
    t.done()
    return robots


def _sensing(t: Table) -> SensingParams:
    sensing = SensingParams(**t.keys(SENSING_KEYS))
    if not sensing.range_min < sensing.range_max:
        raise t.error("range_max", f"must exceed range_min = {sensing.range_min}")
    t.done()
    return sensing


def _obstacle(t: Table) -> Obstacle:
    kind = t.key(OBSTACLE_TYPE)
    values = t.keys(OBSTACLE_KEYS[kind])
    if kind == "circle":
        obstacle: Obstacle = Circle(center=values["center"], radius=values["radius"])
    elif kind == "polygon":
        vertices = values["vertices"]
        if len(vertices) < 3 or not is_convex_ccw(np.array(vertices)):
            raise t.error("vertices", "must be a convex polygon with at least 3 vertices "
                                      "in counter-clockwise order")
        obstacle = Polygon(vertices=vertices)
    else:
        start, end = values["from"], values["to"]
        if start == end:
            raise t.error("to", "a wall needs two different end points")
        obstacle = Wall(start=start, end=end)
    t.done()
    return obstacle


def load_scenario(spec: str | Path, overrides: Overrides = Overrides()) -> Scenario:
    """Read and validate a scenario file or built-in scenario; raises ConfigError with one line."""
    source = read_source(spec)
    if not overrides:
        return scenario_from_data(source.data, source.name, source.text)
    data = overrides.apply(source.data, source.name)
    scenario = scenario_from_data(data, source.name, "")
    return replace(scenario, text=tomli_w.dumps(data))


def scenario_from_text(text: str, name: str) -> Scenario:
    """A scenario from TOML text, e.g. the copy a recording keeps; name stands in for the file."""
    return scenario_from_data(parse_toml(text, name), name, text)


def scenario_from_data(data: dict, path: str, text: str) -> Scenario:
    top = Table(data, "", str(path))
    world = _world(top.table("world"))
    leader = leader_from_table(top.table("leader"))
    if "robots" not in data:
        raise ConfigError(f"{path}: [robots] table missing")
    robots = _robots(top.table("robots"))
    controller = controller_from_table(top.table("controller"))
    sensing = _sensing(top.table("sensing"))
    escape = escape_from_table(top.table("escape"), world.dt)
    top.used.add("obstacles")
    raw = data.get("obstacles", [])
    if not isinstance(raw, list):
        raise ConfigError(f"{path}: obstacles must be an array of tables ([[obstacles]])")
    obstacles = tuple(_obstacle(Table(o, f"obstacles[{i}]", str(path))) for i, o in enumerate(raw))
    top.done()
    if DRIVES[robots.model].lidar_only and sensing.mode != "lidar":
        raise ConfigError(f"{path}: robots.model: the unicycle model runs with lidar sensing "
                          "(sensing.mode = \"lidar\"), as the paper's Kobuki experiment does")
    if sensing.mode == "lidar" and not LAWS[controller.law].lidar:
        raise ConfigError(f"{path}: controller.law: {controller.law!r} tells robots from obstacles, "
                          "which a laser scan cannot; use it with ideal sensing")
    if sensing.mode == "lidar" and robots.radius <= 0.0:
        raise ConfigError(f"{path}: robots.radius: a laser cannot see particles; lidar sensing needs radius > 0")
    limits = Limits(robots.max_speed, world.bounds)
    for where, point in [("leader.position", leader.position), *(("leader.waypoints", w) for w in leader.waypoints),
                         *(("robots.positions", q) for q in robots.positions),
                         *(("robots.spawn_box", c) for c in (robots.spawn_box or ()))]:
        if not within(np.array(point), limits):
            raise ConfigError(f"{path}: {where}: {point} lies outside world.bounds {world.bounds}")
    speed = leader.speed if leader.waypoints else float(np.hypot(*leader.velocity))
    if speed > robots.max_speed:
        raise ConfigError(f"{path}: leader: its speed {speed:g} m/s exceeds robots.max_speed = {robots.max_speed:g}")
    if not world.open_ended and not math.isclose(world.ticks * world.dt, world.duration, rel_tol=1e-9):
        raise ConfigError(f"{path}: world.duration: {world.duration} is not a whole number of dt = {world.dt}")
    return Scenario(path=str(path), world=world, leader=leader, robots=robots,
                    controller=controller, sensing=sensing, obstacles=obstacles, text=text,
                    escape=escape)


def add_scenario_overrides(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, help="override world.seed")
    parser.add_argument("--duration", type=float, help="override world.duration (s)")
    parser.add_argument("--robots", type=int, help="override robots.count")


def overrides_of(args: argparse.Namespace) -> Overrides:
    return Overrides(seed=args.seed, duration=args.duration, robots=args.robots)


def load_with_overrides(args: argparse.Namespace) -> Scenario:
    return load_scenario(args.scenario, overrides_of(args))
