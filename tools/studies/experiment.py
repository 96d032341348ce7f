"""`swarm experiment lattice|random-layout|pocket|box`: the paper's multi-obstacle study
(Sec. VI, Fig. 7-10), and the two traps of the escape layer (swarm/escape.py).

For each obstacle gap delta and swarm size n, K seeded trials of the
in-process engine; reports the rate of robots that pass the obstacle area,
the minimum distance between objects and, for the robots that passed, the
velocity and position error to the leader at the final time. Trials run in
a process pool, each task a batch of up to ``--batch`` trials stepped
together (world/batch.py); the same seeds give the same numbers whatever the
pool size and the batch size.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from swarm.config import ConfigError, Table
from swarm.escape import METHODS as ESCAPE_METHODS
from swarm.laws import LAWS
from swarm.scenario_keys import key
from swarm.tools.markdown import table
from swarm.tools.progress import Progress
from swarm.tools.studies.sweep_keys import OBSTACLE_LAYOUT_KEYS, SWEEP_KEYS
from swarm.tools.studies.sweep_run import pooled
from swarm.tools.studies.trial_metrics import trial_metrics
from swarm.world.batch import simulate_batch
from swarm.world.engine import RunResult, simulate
from swarm.world.layouts import OBSTACLE_RADIUS, lattice, random_layout
from swarm.world.scenario import Circle, Overrides, Scenario, load_scenario

# The paper's durations: 300 s for the lattice, 500 s for random layouts; the
# traps keep their scenario's own (pocket.toml 400 s, kobuki_box.toml 200 s).
DURATION = {"lattice": 300.0, "random-layout": 500.0, "pocket": 400.0, "box": 200.0}
# The base scenario (leader, controller, spawn box): the built-in diamond run;
# a trap is its own scenario, obstacles included, with only count and seed changed.
BASE = "diamond"
TRAPS = {"pocket": "pocket", "box": "kobuki_box"}
# `swarm experiment`'s exit code when Ctrl-C cut it short (128 + SIGINT, as a shell reports it).
INTERRUPTED_EXIT = 130
# Trials per batch: numpy's per-call cost is shared by more trials up to a few
# hundred (docs/benchmarks.md, "Experiments"); a batch of 256 trials of 20
# robots without paths (world/batch.py) holds a few MB.
BATCH = 256


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(DURATION))
    parser.add_argument("--delta", type=float, nargs="+", default=None,
                        help="minimum gap(s) between obstacles (m); lattice default 1.0 1.1 … 2.0, "
                             "random-layout default 1.4")
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 10, 20])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--law", choices=tuple(LAWS), default="sakai")
    parser.add_argument("--workers", type=_positive, default=os.cpu_count() or 1)
    parser.add_argument("--seed", type=int, default=0, help="first trial seed")
    parser.add_argument("--batch", type=_positive, default=BATCH, metavar="T",
                        help=f"trials stepped together in one engine, per pool task (default {BATCH}; fewer "
                             "when the study is too small to keep every worker busy); 1: one trial per task, "
                             "each its own engine")
    parser.add_argument("--duration", type=float, help="override the paper's duration (s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--plots", metavar="DIR", help="write Fig. 8-10 style PNGs here")
    parser.add_argument("--escape", nargs="?", const="scenario", choices=("scenario", "off", *ESCAPE_METHODS),
                        default=None, metavar="METHOD",
                        help="turn on the escape layer (swarm/escape.py) with the base scenario's [escape] "
                             f"parameters, or with this method ({', '.join(ESCAPE_METHODS)}); off: turn it off "
                             "(the traps' scenarios have it on)")
    parser.add_argument("--baseline", metavar="JSON",
                        help="with --plots and --escape: the JSON of the same study without escape, drawn "
                             "beside it (<name>_escape_comparison.png)")
    parser.add_argument("--scenario", default=BASE,
                        help="base scenario file or built-in name: leader, controller, spawn box "
                             "(obstacles are replaced; default: diamond; for a trap, the trap's scenario)")


@dataclasses.dataclass(frozen=True)
class Trial:
    name: str
    delta: float | None   # m; None: a trap, which has no gap to vary
    robots: int
    seed: int
    law: str
    duration: float
    base: str
    # None: the base scenario's [escape]; "off": off; "scenario" or a method: on
    escape: str | None = None


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def trial_scenario(trial: Trial) -> Scenario:
    base = load_scenario(trial.base)
    if trial.name in TRAPS:
        obstacles = base.obstacles
    else:
        assert trial.delta is not None  # every study but a trap has its gaps (run_experiment)
        if trial.name == "lattice":
            centres = lattice(trial.delta)
        else:
            # the layout is drawn from the trial seed; the spawn from the same seed
            centres = random_layout(np.random.default_rng([trial.seed, 1]), min_gap=trial.delta)
        obstacles = tuple(Circle(center=(float(x), float(y)), radius=OBSTACLE_RADIUS) for x, y in centres)
    if trial.escape is None:
        escape = base.escape
    elif trial.escape == "off":
        escape = dataclasses.replace(base.escape, enabled=False)
    else:
        escape = dataclasses.replace(base.escape, enabled=True,
                                     method=base.escape.method if trial.escape == "scenario" else trial.escape)
    return dataclasses.replace(
        base, obstacles=obstacles, escape=escape,
        world=dataclasses.replace(base.world, seed=trial.seed, duration=trial.duration),
        robots=dataclasses.replace(base.robots, count=trial.robots, positions=()),
        controller=dataclasses.replace(base.controller, law=trial.law))


def _row(trial: Trial, scenario: Scenario, result: RunResult) -> dict:
    return {"delta": trial.delta, "robots": trial.robots, "seed": trial.seed, **trial_metrics(scenario, result)}


def run_trial(trial: Trial) -> dict:
    scenario = trial_scenario(trial)
    return _row(trial, scenario, simulate(scenario))


def run_batch(trials: Sequence[Trial]) -> list[dict]:
    """The rows of run_trial for every trial, the trials stepped together (world/batch.py)."""
    scenarios = [trial_scenario(trial) for trial in trials]
    results = simulate_batch(scenarios, paths=False)
    return [_row(trial, scenario, result) for trial, scenario, result in zip(trials, scenarios, results, strict=True)]


def summarise(rows: list[dict]) -> dict:
    def stat(values: Iterable[float | None]) -> list[float]:
        return [v for v in values if v is not None]

    pass_rate = [r["pass_rate"] for r in rows]
    min_distance = stat(r["min_distance"] for r in rows)
    velocity = stat(r["velocity_error"] for r in rows)
    position = stat(r["position_error"] for r in rows)
    return {"delta": rows[0]["delta"], "robots": rows[0]["robots"], "trials": len(rows),
            "pass_rate_mean": float(np.mean(pass_rate)),
            "pass_rate_std": float(np.std(pass_rate, ddof=1)) if len(rows) > 1 else 0.0,
            "min_distance_mean": float(np.mean(min_distance)) if min_distance else None,
            "min_distance_std": float(np.std(min_distance, ddof=1)) if len(min_distance) > 1 else 0.0,
            "min_distance_min": float(np.min(min_distance)) if min_distance else None,
            "collisions": int(sum(r["collisions"] for r in rows)),
            "escaped_mean": float(np.mean([r["escaped"] for r in rows])) if rows[0].get("escaped") is not None
            else None,
            "velocity_error_max": float(np.max(velocity)) if velocity else None,
            "position_error_max": float(np.max(position)) if position else None}


@dataclasses.dataclass(frozen=True)
class Study:
    """One `swarm experiment`: every (delta, n) cell gets ``trials`` seeded trials."""

    name: str
    robots: tuple[int, ...] = (1, 10, 20)
    trials: int = 100
    deltas: tuple[float, ...] | None = None   # None: the paper's
    law: str = "sakai"
    workers: int = 1
    seed: int = 0
    duration: float | None = None             # None: the paper's
    base: str = BASE
    escape: str | None = None                 # see Trial.escape
    batch: int = BATCH                        # trials per pool task, stepped together; 1: run_trial each

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> Study:
        base = TRAPS[args.name] if args.name in TRAPS and args.scenario == BASE else args.scenario
        return cls(args.name, tuple(args.robots), args.trials, tuple(args.delta) if args.delta else None,
                   args.law, args.workers, args.seed, args.duration, base, args.escape, args.batch)


def _declared(flag: str, value: object, table: str, name: str) -> None:
    """value checked against the declaration of table.name, the key flag stands for: one line."""
    declared = next((k for k in (*SWEEP_KEYS, *OBSTACLE_LAYOUT_KEYS) if (k.table, k.name) == (table, name)), None)
    Table({name: value}, table, flag).key(declared or key(table, name))


def check_study(study: Study, deltas: Sequence[float | None], duration: float) -> None:
    """Every number of the study against the key it stands for (swarm/scenario_keys.py,
    tools/studies/sweep_keys.py), before any trial runs: a bad one is one line (ConfigError)."""
    _declared("--trials", study.trials, "sweep", "seeds")       # a sweep's seeds are a study's trials
    for n in study.robots:
        _declared("--robots", n, "robots", "count")
    for delta in deltas:
        if delta is not None:
            _declared("--delta", delta, "obstacles", "gap")
    # the base scenario with the study's duration and its first and last seed: bounds, and a whole number of dt
    for seed in (study.seed, study.seed + study.trials - 1):
        scenario = load_scenario(study.base, Overrides(seed=seed, duration=duration))
    if scenario.world.open_ended:
        raise ConfigError(f"{scenario.path}: world.duration: swarm experiment runs every trial to its end; an "
                          "open-ended run (inf) is for swarm up or swarm world, ended by Ctrl-C")
    if study.name == "random-layout":   # every trial's layout, as trial_scenario draws it: a gap too wide fails here
        for delta in deltas:
            for seed in range(study.seed, study.seed + study.trials):
                try:
                    random_layout(np.random.default_rng([seed, 1]), min_gap=float(delta or 0.0))
                except ValueError as e:
                    raise ConfigError(f"--delta {delta}: seed {seed}: {e}") from None


def run_experiment(study: Study) -> dict:
    deltas: Sequence[float | None]
    if study.name in TRAPS:
        deltas = [None]   # a trap has no gap to vary
    else:
        deltas = study.deltas or ([round(1.0 + 0.1 * k, 1) for k in range(11)] if study.name == "lattice" else [1.4])
    duration = DURATION[study.name] if study.duration is None else study.duration
    check_study(study, deltas, duration)
    trials = [Trial(study.name, d, n, study.seed + k, study.law, duration, study.base, study.escape)
              for d in deltas for n in study.robots for k in range(study.trials)]
    partial = None
    try:
        rows = run_trials(trials, study.workers, study.batch, study.name)
    except Interrupted as cut:
        rows, partial = cut.rows, {"trials": len(cut.rows), "of": len(trials)}
    groups: dict[tuple, list] = {}
    for row in rows:
        groups.setdefault((row["delta"], row["robots"]), []).append(row)
    escape = trial_scenario(trials[0]).escape
    report = {"experiment": study.name, "law": study.law, "duration": duration, "seed": study.seed,
              "escape": dataclasses.asdict(escape) if escape.enabled else None,
              "results": [summarise(groups[key]) for key in sorted(groups)]}
    return report if partial is None else {**report, "partial": partial}


class Interrupted(Exception):
    """Ctrl-C during a study: the rows of the trials that finished before it, in trial order."""

    def __init__(self, rows: list[dict], total: int) -> None:
        super().__init__(f"interrupted: {len(rows)} of {total} trials finished")
        self.rows, self.total = rows, total


def batches(trials: Sequence[Trial], size: int, workers: int) -> list[list[int]]:
    """The indices of trials in batches of at most size, each of one swarm size (trials of
    different sizes cannot step together, world.batch.batch_key), and small enough that
    every worker gets some."""
    size = max(1, min(size, -(-len(trials) // max(1, workers))))
    by_robots: dict[int, list[int]] = {}
    for i, trial in enumerate(trials):
        by_robots.setdefault(trial.robots, []).append(i)
    return [members[k:k + size] for members in by_robots.values() for k in range(0, len(members), size)]


def run_trials(trials: Sequence[Trial], workers: int, batch: int, name: str = "", *,
               batched: bool | None = None) -> list[dict]:
    """Every trial's row, in the order of trials: one trial per pool task (batch 1), or
    batches of up to ``batch`` trials stepped together; the rows are the same either way.
    batched=True steps even batches of one through world/batch.py (`swarm bench study`)."""
    batched = batch > 1 if batched is None else batched
    groups = batches(trials, batch, workers) if batched else [[i] for i in range(len(trials))]
    chunks = max(1, len(groups) // (max(1, workers) * 16))
    rows_of: dict[int, list[dict]] = {}
    bar = Progress(len(trials), "trial", name)

    def done(result: tuple[int, list[dict]]) -> None:
        rows_of[result[0]] = result[1]
        bar.update(len(result[1]))

    try:
        bar.begin()
        # fork, as the study always ran: `swarm bench study` counts its workers' CPU and memory
        pooled(_run_part, ((k, batched, [trials[i] for i in group]) for k, group in enumerate(groups)), workers,
               done, chunks, start="fork")
    except KeyboardInterrupt:   # the pool is gone; what finished is kept, in trial order
        bar.close()
        finished = sorted(((i, row) for k, rows in rows_of.items() for i, row in zip(groups[k], rows, strict=True)),
                          key=lambda pair: pair[0])
        raise Interrupted([row for _, row in finished], len(trials)) from None
    bar.close()
    ordered: list[dict] = [{}] * len(trials)
    for k, rows in rows_of.items():
        for i, row in zip(groups[k], rows, strict=True):
            ordered[i] = row
    return ordered


def _run_part(part: tuple[int, bool, list[Trial]]) -> tuple[int, list[dict]]:
    """A pool task: (its index, batched, its trials) -> (its index, their rows)."""
    index, batched, trials = part
    return index, run_batch(trials) if batched else _one(trials)


def _one(trials: Sequence[Trial]) -> list[dict]:
    """run_trial as a pool task of one trial (today's path, `--batch 1`)."""
    return [run_trial(trial) for trial in trials]


def example_paths(report: dict, base: str) -> tuple[Trial, Scenario, RunResult]:
    """The run that Fig. 10 shows: delta 1.4 m (or the first delta studied), the
    largest swarm, the first seed. (scenario, RunResult)."""
    rows = report["results"]
    delta = 1.4 if any(r["delta"] is not None and abs(r["delta"] - 1.4) < 1e-9 for r in rows) else rows[0]["delta"]
    escape = report.get("escape")
    trial = Trial(report["experiment"], delta, max(r["robots"] for r in rows), report["seed"], report["law"],
                  report["duration"], base, "off" if escape is None else escape["method"])
    scenario = trial_scenario(trial)
    return trial, scenario, simulate(scenario)


def run(args: argparse.Namespace) -> int:
    study = Study.from_args(args)
    report = run_experiment(study)
    partial = report.get("partial")
    if partial is not None:   # Ctrl-C: the table of what finished, said to be partial; no figures
        print(f"swarm experiment: interrupted: {partial['trials']} of {partial['of']} trials finished; the table "
              "has those" + (", no figures" if args.plots else ""), file=sys.stderr)
    elif args.plots:
        from swarm.tools.figures import experiment_figures
        experiment_figures(report, example_paths(report, study.base), Path(args.plots))
        if args.baseline and report.get("escape"):
            from swarm.tools.figures import escape_comparison
            escape_comparison(json.loads(Path(args.baseline).read_text()), report, Path(args.plots))
    code = 0 if partial is None else INTERRUPTED_EXIT
    if args.json:
        print(json.dumps(report))
        return code
    escape = f", escape {report['escape']['method']}" if report.get("escape") else ""
    print(f"{report['experiment']}, law {report['law']}{escape}, {report['duration']:.0f} s")
    if partial is not None:
        print(f"partial: {partial['trials']} of {partial['of']} trials finished (interrupted)")
    cells = []
    for r in report["results"]:
        md = (f"{r['min_distance_mean']:.3f} ± {r['min_distance_std']:.3f}" if r["min_distance_mean"] is not None
              else "-")
        ve = f"{r['velocity_error_max']:.2e}" if r["velocity_error_max"] is not None else "-"
        pe = f"{r['position_error_max']:.2f}" if r["position_error_max"] is not None else "-"
        pass_rate = f"{r['pass_rate_mean']:.2f} ± {r['pass_rate_std']:.2f}"
        cells.append(("-" if r["delta"] is None else r["delta"], r["robots"], r["trials"], pass_rate,
                      md, r["collisions"], ve, pe))
    print(table(("delta", "n", "trials", "pass rate", "min distance (m)", "collisions", "max vel. error (m/s)",
                 "max pos. error (m)"), cells, "rrrrrrrr"))
    return code
