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

from swarm.config import (MAX_COORDINATE, MAX_DT, MAX_LENGTH, MAX_SPEED, ConfigError, ControllerParams, Table,
                          bounds_from_table, controller_from_table, drive_from_table, escape_from_table,
                          leader_from_table,
                          max_speed_from_table, parse_toml, read_source)
from swarm.escape import EscapeParams
from swarm.laws import LAWS
from swarm.limits import Limits, within
from swarm.step import RobotSpec
from swarm.gamma import LeaderParams
from swarm.world.geometry import is_convex_ccw
from swarm.world.raycast import Scanner

SENSING_MODES = ("ideal", "lidar")
# A scenario's robots and length of run are capped (docs/contract.md): more
# robots than this, or a longer run, is a typo, not an experiment.
MAX_ROBOTS = 100_000
MAX_DURATION = 1e7        # s, about 116 days; inf is an open-ended run
MAX_HISTORY_BYTES = 4 * 2**30
MAX_BEAMS = 100_000
# Random sequential placement of disks jams at about 54.7% of the plane
# covered; past half (of the spawn box grown by half a spacing on every side,
# where the disks of robots placed in the box lie) placement would take
# forever or fail, so such a box is refused before anything starts.
MAX_COVERAGE = 0.5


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
    dt: float = 0.1
    duration: float = 300.0
    seed: int = 0
    bounds: tuple[tuple[float, float], tuple[float, float]] = Limits().bounds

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
        raise ConfigError(f"{path}: world.duration: an open-ended run (inf) keeps no per-tick history; "
                          "run it with swarm up or swarm world, without --out")
    if world.history_bytes(robots) > MAX_HISTORY_BYTES:
        raise ConfigError(f"{path}: world.duration: {world.ticks} ticks of {robots} robots need "
                          f"{world.history_bytes(robots) / 2**30:.1f} GiB of history (at most "
                          f"{MAX_HISTORY_BYTES / 2**30:.0f}); shorten the run, or record it instead of --out")


@dataclass(frozen=True)
class RobotParams:
    count: int
    spawn_box: tuple[tuple[float, float], tuple[float, float]] | None = None
    min_spacing: float = 0.6
    positions: tuple[tuple[float, float], ...] = ()
    radius: float = 0.0
    model: str = "point"
    # unicycle (Kobuki, paper Sec. VII): offset l of the controlled point and wheel limits
    offset: float = 0.1
    v_max: float = 0.7
    omega_max: float = float(np.pi)
    max_speed: float = Limits().max_speed


@dataclass(frozen=True)
class SensingParams:
    """ideal: closest points (Sec. VI). lidar: a laser scan (Sec. VII), by default the
    paper's two URG-04LX giving 360 deg at 0.36 deg steps, 0.02-4.0 m."""

    mode: str = "ideal"
    beams: int = 1000
    fov_deg: float = 360.0
    range_min: float = 0.02
    range_max: float = 4.0
    noise_std: float = 0.0          # m, Gaussian, on beams that hit
    cluster_threshold: float = 0.05  # m, the paper's grouping distance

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
        return RobotSpec(self.controller.law, self.controller.gains, self.robots.model, self.robots.offset,
                         self.sensing.cluster_threshold, self.limits, self.escape)

    def with_seed(self, seed: int) -> "Scenario":
        return replace(self, world=replace(self.world, seed=seed))

    def with_duration(self, duration: float) -> "Scenario":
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
    # inf (TOML's own, or --duration inf) is an open-ended run
    open_ended = isinstance(t.data.get("duration"), float) and t.data["duration"] == math.inf
    t.used.add("duration")
    w = WorldParams(dt=t.get("dt", float, 0.1, positive=True, maximum=MAX_DT),
                    duration=math.inf if open_ended else
                    t.get("duration", float, 300.0, positive=True, maximum=MAX_DURATION),
                    seed=t.get("seed", int, 0, minimum=0, maximum=2**63 - 1),
                    bounds=bounds_from_table(t))
    t.done()
    return w


def _robots(t: Table) -> RobotParams:
    positions = t.points("positions", ())
    count = t.get("count", int, len(positions) if positions else ..., minimum=1, maximum=MAX_ROBOTS)
    if positions and count != len(positions):
        raise t.error("count", f"is {count} but positions lists {len(positions)} robots")
    box = t.points("spawn_box", None) if "spawn_box" in t.data else None
    if box is not None:
        if len(box) != 2 or not (box[0][0] < box[1][0] and box[0][1] < box[1][1]):
            raise t.error("spawn_box", f"expected [[xmin, ymin], [xmax, ymax]] with min < max, got {t.data['spawn_box']!r}")
    if not positions and box is None:
        raise t.error("spawn_box", "missing (give spawn_box or positions)")
    spacing = t.get("min_spacing", float, 0.6, minimum=0.0, maximum=MAX_LENGTH)
    if box is not None and not positions:
        (x0, y0), (x1, y1) = box
        covered, area = count * np.pi * (0.5 * spacing) ** 2, (x1 - x0 + spacing) * (y1 - y0 + spacing)
        if covered > MAX_COVERAGE * area:
            raise t.error("spawn_box", f"{count} robots {spacing} m apart cover {covered / area:.0%} of the box "
                                       f"(with half a spacing around it); at most {MAX_COVERAGE:.0%} can be placed")
    model, offset = drive_from_table(t)
    robots = RobotParams(count=count, spawn_box=box, positions=positions,
                         min_spacing=spacing,
                         radius=t.get("radius", float, 0.0, minimum=0.0, maximum=MAX_LENGTH),
                         model=model, offset=offset,
                         v_max=t.get("v_max", float, 0.7, positive=True, maximum=MAX_SPEED),
                         omega_max=t.get("omega_max", float, float(np.pi), positive=True, maximum=MAX_SPEED),
                         max_speed=max_speed_from_table(t))
    t.done()
    return robots


def _sensing(t: Table) -> SensingParams:
    sensing = SensingParams(mode=t.get("mode", str, "ideal", choices=SENSING_MODES),
                            beams=t.get("beams", int, 1000, minimum=1, maximum=MAX_BEAMS),
                            fov_deg=t.get("fov_deg", float, 360.0, positive=True),
                            range_min=t.get("range_min", float, 0.02, minimum=0.0, maximum=MAX_LENGTH),
                            range_max=t.get("range_max", float, 4.0, positive=True, maximum=MAX_LENGTH),
                            noise_std=t.get("noise_std", float, 0.0, minimum=0.0, maximum=MAX_LENGTH),
                            cluster_threshold=t.get("cluster_threshold", float, 0.05, positive=True,
                                                    maximum=MAX_LENGTH))
    if sensing.fov_deg > 360.0:
        raise t.error("fov_deg", f"must be at most 360, got {sensing.fov_deg!r}")
    if not sensing.range_min < sensing.range_max:
        raise t.error("range_max", f"must exceed range_min = {sensing.range_min}")
    t.done()
    return sensing


def _obstacle(t: Table) -> Obstacle:
    kind = t.get("type", str, choices=("circle", "polygon", "wall"))
    if kind == "circle":
        obstacle: Obstacle = Circle(center=t.point("center"),
                                    radius=t.get("radius", float, positive=True, maximum=MAX_COORDINATE))
    elif kind == "polygon":
        vertices = t.points("vertices")
        if len(vertices) < 3 or not is_convex_ccw(np.array(vertices)):
            raise t.error("vertices", "must be a convex polygon with at least 3 vertices "
                                      "in counter-clockwise order")
        obstacle = Polygon(vertices=vertices)
    else:
        start, end = t.point("from"), t.point("to")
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
    if robots.model == "unicycle" and sensing.mode != "lidar":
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
