"""`swarm bench NAME`: each bench its own subcommand with only its own flags."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

# Each bench's flags as docs/benchmarks.md and README.md use them (besides -h and --json).
FLAGS = {
    "engine": {"--robots", "--repeats", "--scenario", "--against"},
    "study": {"--sizes", "--robots", "--delta", "--duration", "--workers", "--min-trials"},
    "ros2": {"--robots", "--duration", "--repeats", "--scenario"},
    "runtime": {"--robots", "--duration", "--lockstep-duration", "--raw", "--repeats", "--scenario"},
    "recorder": {"--repeats"},
    "raycast": {"--robots", "--repeats", "--irsim-python"},
    "flood": {"--robots", "--duration", "--repeats", "--scenario", "--secure"},
    "spawn": {"--robots", "--scenario"},
    "tls": {"--robots", "--duration", "--repeats", "--scenario"},
    "view": {"--robots", "--duration", "--repeats", "--scenario"},
    "soak": {"--robots", "--minutes", "--interval", "--scenario"},
    "footprint": set(),
}


def _swarm(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarm.cli", *argv], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("bench", sorted(FLAGS))
def test_each_bench_help_shows_only_its_own_flags(bench):
    done = _swarm("bench", bench, "--help")
    assert done.returncode == 0, done.stderr
    options = done.stdout.split("options:", 1)[1]
    shown = set(re.findall(r"^\s+(--[a-z-]+)", options, re.MULTILINE)) - {"--help", "--json"}
    assert shown == FLAGS[bench]


@pytest.mark.parametrize("bench, flag", [("recorder", "--minutes"), ("footprint", "--robots"),
                                         ("engine", "--irsim-python"), ("soak", "--repeats"),
                                         ("spawn", "--lockstep-duration")])
def test_another_benchs_flag_is_a_usage_error(bench, flag):
    done = _swarm("bench", bench, flag, "1")
    assert done.returncode == 2 and "unrecognized arguments" in done.stderr


def test_bench_without_a_name_is_one_line_and_exit_2():
    done = _swarm("bench")
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "swarm bench" in done.stderr and "BENCH" in done.stderr


def test_the_documented_runtime_command_line_parses():
    """What docs/benchmarks.md runs, taken apart as the bench would take it (no run)."""
    import argparse
    import importlib

    from swarm.cli import VERBS
    parser = argparse.ArgumentParser()
    importlib.import_module(VERBS["bench"][0]).add_arguments(parser)
    args = parser.parse_args(["runtime", "--robots", "20", "100", "--repeats", "3", "--duration", "20",
                              "--lockstep-duration", "60", "--raw", "runs.jsonl"])
    assert (args.name, args.robots, args.repeats, args.duration, args.lockstep_duration, args.raw) == \
        ("runtime", [20, 100], 3, 20.0, 60.0, "runs.jsonl")
    assert args.bench.__name__ == "run_runtime"
    flood = parser.parse_args(["flood", "--scenario", "free", "--robots", "20", "--duration", "10", "--repeats", "2"])
    assert (flood.robots, flood.scenario, flood.bench.__name__) == (20, "free", "run_flood")
