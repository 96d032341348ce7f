"""`swarm bench runtime`'s two sides, each a real run of processes: the bare-zenoh floor
(tools/studies/floor.py) and `swarm up`, measured the same way."""

import json
import statistics
import subprocess
import sys

import pytest

from swarm.tools.studies.runtime_bench import median_row, message_sizes, run_floor, run_up

pytestmark = pytest.mark.integration


def test_the_floor_answers_every_sense_in_lockstep_with_the_scenarios_message_sizes():
    row = run_floor("diamond", "lockstep", 3, 3.0)
    assert row["late_fraction"] == 0.0 and row["ticks_per_s"] > 0 and row["p50_ms"] > 0
    assert row["sizes"] == message_sizes("diamond", 3)
    sense = row["sizes"]["sense"]
    assert 150 < sense < 1000 and row["sizes"]["state"] > sense > row["sizes"]["cmd"]


@pytest.mark.parametrize("side", [run_floor, run_up])
def test_a_realtime_run_is_measured_over_a_window_of_its_ticks(side):
    row = side("diamond", "realtime", 3, 9.0)
    # a window of 3 s of 10 Hz ticks, startup left out: never more than the wall clock allows
    # (how many fewer a busy machine runs is the benchmark's to report)
    assert 1 <= row["window_ticks"] <= 35
    assert row["robot_cpu_ms"] > 0 and row["robot_cpu_ms_max"] >= row["robot_cpu_ms"]
    assert row["world_cpu_ms"] > 0 and row["router_cpu_ms"] > 0 and row["robot_rss_mb"] > 10
    assert ("leader_cpu_ms" in row) == (side is run_up)   # the floor has no leader
    assert 0.0 <= row["late_fraction"] <= 1.0


def test_medians_over_repeats():
    runs = [{"system": "floor", "robots": 5, "mode": "realtime", "late_fraction": x, "p50_ms": 10 * x,
             "robot_cpu_ms": None if x == 3 else x} for x in (3, 1, 2)]
    row = median_row(runs)
    assert row["late_fraction"] == 2 and row["p50_ms"] == 20 and row["robot_cpu_ms"] == 1.5
    assert row["late_fractions"] == [3, 1, 2] and row["runs"] == 3


def test_the_robots_bench_measures_both_halves_of_one_run():
    """`swarm bench robots --against HEAD`: this tree's robots beside HEAD's own in one run,
    each half measured (both halves run the same code here, so neither is zero and both are
    a robot's few tenths of a millisecond a tick, not a whole process's start-up)."""
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "bench", "robots", "--against", "HEAD", "--robots", "4",
                           "--seconds", "2", "--repeats", "2", "--json"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    [row] = json.loads(done.stdout)
    assert row["robots"] == 4 and row["against"] == "HEAD" and len(row["runs"]) == len(row["baseline_runs"]) == 2
    for cpu in (*row["runs"], *row["baseline_runs"]):
        assert 0.01 < cpu < 5, row
    assert row["ratio"] == pytest.approx(statistics.median(t / b for t, b in zip(row["runs"], row["baseline_runs"],
                                                                                strict=True)), abs=1e-3)
