"""`swarm sweep`: a sweep file's checks, its plan, and its trials equal to `swarm experiment`'s."""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
from pathlib import Path

import pytest

from swarm.cli import main
from swarm.tools.studies import experiment
from swarm.tools.studies.sweep import finish
from swarm.tools.studies.sweep_plan import load_plan, parse_set
from swarm.tools.studies.sweep_run import run_local
from swarm.tools.studies.sweep_store import TrialLog
from swarm.tools.studies.trial_metrics import METRICS
from swarm.world.scenario import Circle

SMALL = """
[sweep]
base = "diamond"
seeds = 2
batch = 3

[set]
world.duration = 20.0
obstacles.layout = "lattice"

[axes]
obstacles.gap = [1.2, 1.4]
robots.count = [1, 4]
"""


def _file(tmp_path: Path, text: str = SMALL, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _rows(plan, workers: int = 1) -> dict[str, dict]:
    finished: dict[str, dict] = {}
    tasks = [[(t.key, t.scenario) for t in plan.trials[i:i + plan.batch]]
             for i in range(0, len(plan.trials), plan.batch)]
    run_local(tasks, workers, lambda rows: finished.update(rows))
    return finished


def test_the_plan_is_the_product_of_the_axes_times_the_seeds_in_the_files_order(tmp_path):
    plan = load_plan(_file(tmp_path))
    assert plan.columns == ("obstacles.gap", "robots.count") and plan.seeds == (0, 1)
    assert [(t.cells, t.seed) for t in plan.trials] == [
        ((gap, n), seed) for gap in (1.2, 1.4) for n in (1, 4) for seed in (0, 1)]
    assert len({t.key for t in plan.trials}) == 8
    for t in plan.trials:
        assert t.scenario.robots.count == t.cells[1] and t.scenario.world.seed == t.seed
        assert t.scenario.world.duration == 20.0 and len(t.scenario.obstacles) == 15
        assert all(isinstance(o, Circle) for o in t.scenario.obstacles)


def test_a_table_axis_changes_its_keys_together_and_a_missing_key_keeps_the_base(tmp_path):
    plan = load_plan(_file(tmp_path, """
[sweep]
base = "pocket"
[axes]
controller.c1_gamma = [0.1, 0.4]
escape = [{ enabled = false }, { enabled = true, method = "gain" }]
"""))
    assert plan.columns == ("controller.c1_gamma", "escape.enabled", "escape.method")
    cells = [t.cells for t in plan.trials]
    assert cells == [(0.1, False, None), (0.1, True, "gain"), (0.4, False, None), (0.4, True, "gain")]
    by_cells = {t.cells: t.scenario for t in plan.trials}
    assert by_cells[(0.4, True, "gain")].controller.gains.c1_gamma == 0.4
    assert by_cells[(0.4, True, "gain")].escape.method == "gain" and by_cells[(0.4, True, "gain")].escape.enabled
    assert not by_cells[(0.1, False, None)].escape.enabled


def test_set_lines_change_the_sweep_file_as_toml_values():
    assert parse_set("sweep.seeds=2") == (["sweep", "seeds"], 2)
    assert parse_set("axes.robots.count = [1, 10]") == (["axes", "robots", "count"], [1, 10])
    assert parse_set("set.controller.law=olfati-saber") == (["set", "controller", "law"], "olfati-saber")


BAD = [
    ("[axes]\ncontroller.c1_gamma = [0.1, -0.2]", "controller.c1_gamma: must be positive, got -0.2"),
    ("[axes]\ncontroller.c1_gama = [0.1]", "controller.c1_gama: unknown key"),
    ("[axes]\nwarp.speed = [1]", "warp: unknown key"),
    ("[axes]\ncontroller.c1_gamma = 0.1", "axes.controller.c1_gamma: expected a non-empty array"),
    ("[axes]\ncontroller.c1_gamma = []", "axes.controller.c1_gamma: expected a non-empty array"),
    ("[axes]\nrobots.count = [1, 1]", "axes.robots.count: the value 1 is given twice"),
    ("[axes]\ncontroller.c1_gamma = [1, 1.0]", "axes.controller.c1_gamma: the value 1.0 is given twice"),
    ("[axes]\nrobots.count = [1.5]", "robots.count: expected an integer, got 1.5"),
    ("[axes]\nworld.seed = [1, 2]", "world.seed: is the trial's seed"),
    ("[axes]\ncontroller.d = [0.8, 1.2]", "controller.d: must be smaller than r = 1.0, got 1.2"),
    ("[axes]\nobstacles.gap = [-1.0]", "obstacles.gap: must be positive, got -1.0"),
    ("[axes]\nobstacles.layout = [\"grid\"]", "obstacles.layout: must be one of scenario, lattice, random"),
    ("[axes]\nobstacles.center = [[1, 2]]", "obstacles.center: unknown key"),
    ("[axes]\nescape.method = [\"push\"]", "escape.method: must be one of"),
    ("[axes]\nescape = [1, 2]", "axes.escape: a table's values are tables of its keys"),
    ("[set]\nworld.duration = 1e6", "world.duration: 10000000 ticks of 20 robots need"),
    ("[set]\nrobots.count = 2\n[axes]\nrobots.count = [1]", "set.robots.count: is also an axis"),
    ("[[figures]]\nmetric = \"speed\"\nx = \"robots.count\"", "figures[0].metric: must be one of pass_rate"),
    ("[[figures]]\nmetric = \"pass_rate\"\nx = \"robots.radius\"", "figures[0].x: must be an axis of the sweep"),
]


@pytest.mark.parametrize("extra,words", BAD)
def test_a_bad_sweep_file_is_one_line_and_nothing_runs(tmp_path, capsys, extra, words):
    path = _file(tmp_path, "[sweep]\nbase = \"diamond\"\nseeds = 2\n" + extra)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"swarm sweep: error: {path}: "), err
    assert words in err, err
    assert not out.exists()


@pytest.mark.parametrize("text,words", [
    ("[sweep]\nseeds = 2", "sweep.base: missing"),
    ("[set]\nworld.duration = 20.0", "[sweep] table missing"),
    ("[sweep]\nbase = \"diamond\"\nseeds = 0", "sweep.seeds: must be at least 1, got 0"),
    ("[sweep]\nbase = \"diamond\"\nbatch = 1e3", "sweep.batch: expected an integer"),
    ("[sweep]\nbase = \"nowhere\"", "nowhere: no such file, and no built-in scenario"),
    ("[sweep]\nbase = \"diamond\"\ncolour = 1", "sweep.colour: unknown key"),
    ("[sweep]\nbase = \"diamond\"\nseeds = 100000\n[axes]\nrobots.count = "
     + str(list(range(1, 12))) + "\n", "axes: 1100000 trials; at most 1000000"),
    ("[sweep\nbase = 1", "not valid TOML"),
    ("[sweep]\nbase = \"free\"", "obstacles: the base scenario has none"),
])
def test_a_bad_sweep_table_is_one_line(tmp_path, capsys, text, words):
    path = _file(tmp_path, text)
    code = main(["sweep", str(path), "--check"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and words in err, err


@pytest.mark.parametrize("args,words", [
    (["--set", "sweep.seeds"], "--set sweep.seeds: expected PATH=VALUE"),
    (["--set", "sweep.seeds=-3"], "sweep.seeds: must be at least 1"),
    (["--set", "set.world.duration.x=1"], "set.world.duration: is not a table"),
    (["--workers", "0"], "--workers: must be 1"),
    (["--batch", "0"], "sweep.batch: must be at least 1"),
    (["--scheduler", "http://localhost:8786"], "expected tcp://HOST:PORT or tls://HOST:PORT"),
    (["--scheduler", "tls://localhost:8786"], "needs --tls-ca, --tls-cert and --tls-key"),
    (["--tls-ca", "ca.pem"], "need --scheduler"),
])
def test_bad_arguments_are_one_line(tmp_path, capsys, args, words):
    assert main(["sweep", str(_file(tmp_path)), "--check", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err


def test_the_built_in_sweeps_are_the_experiments_studies():
    lattice = load_plan("lattice")
    assert lattice.columns == ("obstacles.gap", "robots.count") and len(lattice.trials) == 3300
    assert {t.scenario.world.duration for t in lattice.trials} == {300.0}
    assert len(load_plan("random-layout").trials) == 300
    assert len(load_plan("pocket").trials) == 24 and len(load_plan("box").trials) == 12


def _experiment_row(trial) -> dict:
    return {m: trial[m] for m in METRICS}


@pytest.mark.parametrize("study,sets,trials", [
    ("lattice", ["axes.obstacles.gap=[1.2, 1.4]", "axes.robots.count=[1, 6]"],
     lambda d, n, s: experiment.Trial("lattice", d, n, s, "sakai", 30.0, "diamond")),
    ("random-layout", ["axes.robots.count=[6]"],
     lambda d, n, s: experiment.Trial("random-layout", d, n, s, "sakai", 30.0, "diamond")),
])
def test_a_built_in_sweep_gives_the_experiments_metrics_trial_by_trial(study, sets, trials):
    plan = load_plan(study, ["sweep.seeds=2", "set.world.duration=30.0", *sets])
    finished = _rows(plan)
    for t in plan.trials:
        gap, n = t.cells
        expected = experiment.run_trial(trials(gap, n, t.seed))
        assert finished[t.key] == _experiment_row(expected), t.key
    if study == "random-layout":   # the layout is the trial's own: seeds differ
        assert plan.trials[0].scenario.obstacles != plan.trials[1].scenario.obstacles


def test_the_trap_sweeps_give_the_experiments_metrics_with_and_without_escape():
    plan = load_plan("pocket", ["sweep.seeds=1", "set.world.duration=25.0", "axes.robots.count=[6]"])
    finished = _rows(plan, workers=2)
    for t in plan.trials:
        _, enabled, method = t.cells
        trial = experiment.Trial("pocket", None, 6, t.seed, "sakai", 25.0, "pocket", method if enabled else "off")
        assert finished[t.key] == _experiment_row(experiment.run_trial(trial)), t.key
    assert [finished[t.key]["escaped"] is None for t in plan.trials] == [True, False, False, False]


def test_the_tables_hold_every_trial_once_with_every_axis_seed_and_metric(tmp_path):
    plan = load_plan(_file(tmp_path))
    finished = _rows(plan, workers=2)
    report = finish(plan, finished, tmp_path / "out")
    with open(tmp_path / "out" / "trials.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["trial"] for r in rows] == [str(k) for k in range(8)]
    assert list(rows[0]) == ["trial", "obstacles.gap", "robots.count", "seed", *METRICS]
    for row, t in zip(rows, plan.trials, strict=True):
        assert (float(row["obstacles.gap"]), int(row["robots.count"]), int(row["seed"])) == (*t.cells, t.seed)
        assert float(row["pass_rate"]) == finished[t.key]["pass_rate"]
        md = finished[t.key]["min_distance"]   # None: nothing came within range in a run this short
        assert row["min_distance"] == ("" if md is None else repr(md)) and (md is None or float(repr(md)) == md)
    assert report["trials"] == 8 and len(report["summary"]) == 4
    cell = next(c for c in report["summary"] if (c["obstacles.gap"], c["robots.count"]) == (1.4, 4))
    values = [finished[t.key]["min_distance"] for t in plan.trials if t.cells == (1.4, 4)]
    assert cell["trials"] == 2 and cell["min_distance_min"] == min(values)
    assert sorted(p.name for p in (tmp_path / "out" / "figures").iterdir()) == [
        "min_distance_over_obstacles.gap_robots.count.png", "min_distance_vs_obstacles.gap_by_robots.count.png",
        "pass_rate_over_obstacles.gap_robots.count.png", "pass_rate_vs_obstacles.gap_by_robots.count.png"]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["summary"] == report["summary"]


def test_a_line_cut_short_by_a_kill_is_dropped_and_a_trial_is_never_written_twice(tmp_path):
    plan = load_plan(_file(tmp_path))
    out = tmp_path / "out"
    log = TrialLog(out, plan, resume=False)
    first = plan.trials[0].key
    metrics = dict.fromkeys(METRICS, 0)
    assert log.append([(first, metrics), (first, metrics)]) == 1
    with open(log.path, "ab") as f:   # lines not of ours: counted and skipped
        f.write(json.dumps({"key": plan.trials[2].key, "metrics": {**metrics, "pass_rate": "all"}}).encode() + b"\n")
        f.write(b"[1, 2]\n" + b"x" * 70_000 + b"\n")
        f.write(b'{"key": "[[\\"obstacles.gap\\", 1.2')   # the kill came mid-line
    with pytest.raises(Exception, match="a sweep was begun here"):
        TrialLog(out, plan, resume=False)
    again = TrialLog(out, plan, resume=True)
    assert list(again.rows) == [first] and again.dropped == 3
    assert again.append([(first, metrics), (plan.trials[1].key, metrics)]) == 1
    lines = log.path.read_text().splitlines()
    assert len(lines) == 6 and json.loads(lines[-1])["key"] == plan.trials[1].key
    changed = load_plan(_file(tmp_path), ["set.world.duration=30.0"])
    with pytest.raises(Exception, match="was begun by another sweep"):
        TrialLog(out, changed, resume=True)


def test_more_seeds_resume_into_the_same_log_and_run_only_the_new_ones(tmp_path):
    plan = load_plan(_file(tmp_path), ["sweep.seeds=1"])
    log = TrialLog(tmp_path / "out", plan, resume=False)
    log.append(_rows(plan).items())
    more = load_plan(_file(tmp_path))
    again = TrialLog(tmp_path / "out", more, resume=True)
    assert set(again.rows) == {t.key for t in more.trials if t.seed == 0}


@pytest.mark.integration
def test_swarm_sweep_lattice_equals_swarm_experiment_lattice_cell_by_cell(tmp_path):
    sweep = subprocess.run(
        ["swarm", "sweep", "lattice", "--out", str(tmp_path / "sweep"), "--json", "--no-figures", "--workers", "2",
         "--set", "sweep.seeds=2", "--set", "set.world.duration=40.0",
         "--set", "axes.obstacles.gap=[1.2, 1.4]", "--set", "axes.robots.count=[1, 10]"],
        capture_output=True, text=True, timeout=300)
    assert sweep.returncode == 0, sweep.stderr
    study = subprocess.run(["swarm", "experiment", "lattice", "--delta", "1.2", "1.4", "--robots", "1", "10",
                            "--trials", "2", "--duration", "40", "--json", "--workers", "2"],
                           capture_output=True, text=True, timeout=300)
    assert study.returncode == 0, study.stderr
    cells = {(c["obstacles.gap"], c["robots.count"]): c for c in json.loads(sweep.stdout)["summary"]}
    results = json.loads(study.stdout)["results"]
    assert len(results) == len(cells) == 4
    for r in results:
        c = cells[(r["delta"], r["robots"])]
        assert c["trials"] == r["trials"] == 2
        for ours, theirs in [("pass_rate_mean", "pass_rate_mean"), ("pass_rate_std", "pass_rate_std"),
                             ("min_distance_mean", "min_distance_mean"), ("min_distance_std", "min_distance_std"),
                             ("min_distance_min", "min_distance_min"), ("velocity_error_max", "velocity_error_max"),
                             ("position_error_max", "position_error_max")]:
            if ours.endswith("_std") and c[ours.replace("_std", "_mean")] is None:
                assert c[ours] is None   # no value to spread (the experiment writes 0.0)
                continue
            assert c[ours] == r[theirs], (r["delta"], r["robots"], ours)
        assert c["collisions_max"] == 0 and r["collisions"] == 0


def test_dataclass_scenarios_of_a_plan_are_picklable_for_the_pool_and_the_cluster(tmp_path):
    import pickle
    trial = load_plan(_file(tmp_path)).trials[0]
    assert dataclasses.asdict(pickle.loads(pickle.dumps(trial.scenario))) == dataclasses.asdict(trial.scenario)


def test_the_docs_show_the_sweep_files_keys_as_declared():
    from swarm.tools.studies.sweep_keys import docs_table
    assert docs_table() in (Path(__file__).resolve().parent.parent / "docs" / "experiments.md").read_text()


def test_the_built_in_sweep_files_and_the_tests_own_validate_against_the_schema(tmp_path):
    import tomllib

    import jsonschema

    from swarm.config import builtins
    from swarm.tools.studies.sweep_keys import json_schema
    from swarm.tools.studies.sweep_plan import SWEEPS

    validator = jsonschema.Draft202012Validator(json_schema())
    validator.check_schema(json_schema())
    files = [f.read_text() for f in builtins(SWEEPS).values()] + [SMALL]
    assert len(files) == 5
    for text in files:
        validator.validate(tomllib.loads(text))
    bad = tomllib.loads(SMALL.replace("robots.count = [1, 4]", "robots.count = [0]"))
    assert not validator.is_valid(bad)
    assert not validator.is_valid(tomllib.loads(SMALL.replace("seeds = 2", "seed = 2")))
