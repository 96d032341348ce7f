"""A scenario with N robots at the density of its own spawn box, for benchmarks."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

from swarm.config import ConfigError, read_source
from swarm.world.scenario import Scenario, load_scenario

Box = tuple[tuple[float, float], tuple[float, float]]


def _scaled_box(scenario: Scenario, n: int) -> Box:
    """A spawn box for n robots at the density of the scenario's own: its right edge kept, centred on y = 0."""
    if scenario.robots.spawn_box is None:
        raise ConfigError(f"{scenario.path}: robots.spawn_box: missing; scaling a swarm needs the box to scale "
                          "(this scenario lists positions)")
    (x0, y0), (x1, y1) = scenario.robots.spawn_box
    per_robot = (x1 - x0) * (y1 - y0) / scenario.robots.count
    side = math.sqrt(per_robot * n)
    return (x1 - side, -side / 2), (x1, side / 2)


def scaled(scenario: Scenario, n: int) -> Scenario:
    """The scenario with n robots at the density of its spawn box for its own count."""
    return dataclasses.replace(scenario, robots=dataclasses.replace(scenario.robots, count=n,
                                                                      spawn_box=_scaled_box(scenario, n)))


def scaled_file(path: str, n: int, out: Path) -> Path:
    """A copy of the scenario file with n robots in a spawn box scaled as ``scaled`` does."""
    (x0, y0), (x1, y1) = _scaled_box(load_scenario(path), n)
    text = re.sub(r"(?m)^count\s*=.*$", f"count = {n}", read_source(path).text)
    text = re.sub(r"(?m)^spawn_box\s*=.*$", f"spawn_box = [[{x0}, {y0}], [{x1}, {y1}]]", text)
    out.write_text(text)
    return out
