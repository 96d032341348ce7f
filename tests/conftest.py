import dataclasses
from pathlib import Path

import pytest

from swarm.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


def with_law(scenario, law):
    return dataclasses.replace(scenario, controller=dataclasses.replace(scenario.controller, law=law))


@pytest.fixture(scope="session")
def diamond():
    return load_scenario(SCENARIOS / "diamond.toml")


@pytest.fixture(scope="session")
def free():
    return load_scenario(SCENARIOS / "free.toml")
