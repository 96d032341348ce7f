"""Every verb's --mode (a run mode or a zenoh session mode) says what it does and its default."""

from __future__ import annotations

import argparse
import importlib
import re

import pytest

from swarm.cli import VERBS


def _mode_actions(verb: str) -> list[argparse.Action]:
    parser = argparse.ArgumentParser(prog=f"swarm {verb}")
    try:
        module = importlib.import_module(VERBS[verb][0])
    except ModuleNotFoundError as e:   # an extra this install lacks
        pytest.skip(f"swarm {verb} needs {e.name}")
    module.add_arguments(parser)
    return [action for action in parser._actions if set(action.option_strings) & {"--mode", "--zenoh-mode"}]


def test_the_verbs_that_take_a_mode_are_the_known_ones():
    taking = {verb for verb in VERBS if verb != "ros2" and _mode_actions(verb)}   # ros2: an extra
    assert {"up", "world", "faults", "robot", "leader", "router", "status", "echo", "hz", "record", "replay",
            "view"} <= taking


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_every_mode_flag_has_help_that_states_its_default(verb):
    for action in _mode_actions(verb):
        assert action.help, (verb, action.option_strings)
        assert "default" in action.help, (verb, action.help)
        if action.default is not None:   # the default it states is the one it has
            assert re.search(rf"{action.default} \(default|default: {action.default}", action.help), \
                (verb, action.default, action.help)
