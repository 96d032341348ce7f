"""`swarm bench NAME`: each bench its own subcommand with only its own flags; progress on
stderr, the result once on stdout (a table, or one JSON document with --json)."""

from __future__ import annotations

import json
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
    "tick": {"--scenario", "--ticks", "--robot"},
    "threads": {"--scenario", "--robots", "--seconds", "--mode"},
    "robots": {"--against", "--robots", "--seconds", "--repeats", "--scenario"},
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


def _progress_lines(err: str, bench: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith(f"bench {bench}: ")]


def test_a_bench_with_json_prints_one_json_document_and_its_progress_on_stderr():
    done = _swarm("bench", "engine", "--robots", "5", "8", "--repeats", "1", "--json")
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)   # the whole of stdout: nothing else mixed in
    assert [r["robots"] for r in rows] == [5, 8] and all(r["engine_steps_per_s"] > 0 for r in rows)
    lines = _progress_lines(done.stderr, "engine")
    assert lines[0].startswith("bench engine: 0/2 repeats (0%) after ") and "5 robots" in lines[0], done.stderr
    assert lines[1].startswith("bench engine: 1/2 repeats (50%) after ") and "8 robots" in lines[1], done.stderr
    assert lines[-1].startswith("bench engine: 2/2 repeats (100%) after "), done.stderr
    assert len(lines) == 3


def test_a_bench_without_json_prints_its_table_alone_on_stdout():
    done = _swarm("bench", "spawn", "--robots", "50", "100")
    assert done.returncode == 0, done.stderr
    table = done.stdout.splitlines()
    assert table[0].startswith("| robots | placement (grid) |") and len(table) == 2 + 2
    assert all(line.startswith("|") for line in table), done.stdout
    assert [line.split("|")[1].strip() for line in table[2:]] == ["50", "100"]
    lines = _progress_lines(done.stderr, "spawn")
    assert [line.split(" after ")[0] for line in lines] == [
        "bench spawn: 0/2 sizes (0%)", "bench spawn: 1/2 sizes (50%)", "bench spawn: 2/2 sizes (100%)"], done.stderr


@pytest.mark.integration
def test_the_recorder_bench_is_a_table_or_one_json_document():
    """A bench of processes (a router and `swarm record`): was JSON lines without --json."""
    done = _swarm("bench", "recorder", "--repeats", "1", "--json")
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)
    assert [r["path"] for r in rows] == ["MCAP writer alone", "publisher -> router -> swarm record"]
    assert rows[1]["sent"] == 20000 and rows[1]["recorded"] + rows[1]["lost"] == 20000
    lines = _progress_lines(done.stderr, "recorder")
    assert "through a router into swarm record" in lines[1] and lines[-1].startswith("bench recorder: 2/2 runs")
    table = _swarm("bench", "recorder", "--repeats", "1")
    assert table.returncode == 0, table.stderr
    assert table.stdout.startswith("| path |") and "{" not in table.stdout


def test_the_study_bench_counts_its_pool_workers():
    """A case of `swarm bench study` in its own interpreter: its pool's workers are its children,
    so their memory and CPU are in getrusage(RUSAGE_CHILDREN) (a forkserver's workers were not)."""
    case = {"delta": 1.4, "robots": 3, "duration": 5.0, "trials": 4, "workers": 2, "batch": 1, "batched": False}
    done = subprocess.run([sys.executable, "-m", "swarm.tools.studies.study_bench", json.dumps(case)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    measured = json.loads(done.stdout.splitlines()[-1])
    assert measured["worker_rss_mb"] > 10.0, measured   # a Python with numpy is tens of MB
