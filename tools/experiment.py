"""`swarm experiment lattice|random-layout`: the paper's multi-obstacle study (Sec. VI, Fig. 7-10).

For each obstacle gap delta and swarm size n, K seeded trials of the
in-process engine; reports the rate of robots that pass the obstacle area,
the minimum distance between objects and, for the robots that passed, the
velocity and position error to the leader at the final time. Trials run in
a process pool; the same seeds give the same numbers whatever the pool size.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

from tools.markdown import table
from world.engine import simulate
from world.layouts import OBSTACLE_RADIUS, lattice, random_layout
from world.scenario import Circle, Scenario, load_scenario

# The paper's durations: 300 s for the lattice, 500 s for random layouts.
DURATION = {"lattice": 300.0, "random-layout": 500.0}
BASE = Path(__file__).resolve().parent.parent / "scenarios" / "diamond.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(DURATION))
    parser.add_argument("--delta", type=float, nargs="+", default=None,
                        help="minimum gap(s) between obstacles (m); lattice default 1.0 1.1 … 2.0, "
                             "random-layout default 1.4")
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 10, 20])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--law", choices=("sakai", "sakai-projection", "olfati-saber"), default="sakai")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seed", type=int, default=0, help="first trial seed")
    parser.add_argument("--duration", type=float, help="override the paper's duration (s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--plots", metavar="DIR", help="write Fig. 8-10 style PNGs here")
    parser.add_argument("--scenario", default=str(BASE),
                        help="base scenario: leader, controller, spawn box (obstacles are replaced)")


@dataclasses.dataclass(frozen=True)
class Trial:
    name: str
    delta: float
    robots: int
    seed: int
    law: str
    duration: float
    base: str


def trial_scenario(trial: Trial) -> Scenario:
    base = load_scenario(trial.base)
    if trial.name == "lattice":
        centres = lattice(trial.delta)
    else:
        # the layout is drawn from the trial seed; the spawn from the same seed
        centres = random_layout(np.random.default_rng([trial.seed, 1]), min_gap=trial.delta)
    obstacles = tuple(Circle(center=(float(x), float(y)), radius=OBSTACLE_RADIUS) for x, y in centres)
    return dataclasses.replace(
        base, obstacles=obstacles,
        world=dataclasses.replace(base.world, seed=trial.seed, duration=trial.duration),
        robots=dataclasses.replace(base.robots, count=trial.robots, positions=()),
        controller=dataclasses.replace(base.controller, law=trial.law))


def area_end(scenario: Scenario) -> float:
    """x beyond which a robot has passed the obstacle area (m)."""
    return max(o.center[0] + o.radius for o in scenario.obstacles)


def run_trial(trial: Trial) -> dict:
    scenario = trial_scenario(trial)
    result = simulate(scenario)
    q, p = result.q[-1], result.p[-1]
    passed = q[:, 0] > area_end(scenario)
    velocity = np.linalg.norm(p - result.p_gamma[-1], axis=1)[passed]
    position = np.linalg.norm(q - result.q_gamma[-1], axis=1)[passed]
    return {"delta": trial.delta, "robots": trial.robots, "seed": trial.seed,
            "pass_rate": float(passed.mean()), "min_distance": result.metrics["min_distance"],
            "collisions": result.metrics["collisions"],
            "velocity_error": float(velocity.max()) if len(velocity) else None,
            "position_error": float(position.max()) if len(position) else None}


def summarise(rows: list[dict]) -> dict:
    def stat(values):
        values = [v for v in values if v is not None]
        return values

    pass_rate = [r["pass_rate"] for r in rows]
    min_distance = stat(r["min_distance"] for r in rows)
    velocity = stat(r["velocity_error"] for r in rows)
    position = stat(r["position_error"] for r in rows)
    return {"delta": rows[0]["delta"], "robots": rows[0]["robots"], "trials": len(rows),
            "pass_rate_mean": float(np.mean(pass_rate)), "pass_rate_std": float(np.std(pass_rate, ddof=1)) if len(rows) > 1 else 0.0,
            "min_distance_mean": float(np.mean(min_distance)) if min_distance else None,
            "min_distance_std": float(np.std(min_distance, ddof=1)) if len(min_distance) > 1 else 0.0,
            "min_distance_min": float(np.min(min_distance)) if min_distance else None,
            "collisions": int(sum(r["collisions"] for r in rows)),
            "velocity_error_max": float(np.max(velocity)) if velocity else None,
            "position_error_max": float(np.max(position)) if position else None}


def run_experiment(args: argparse.Namespace) -> dict:
    deltas = args.delta or ([round(1.0 + 0.1 * k, 1) for k in range(11)] if args.name == "lattice" else [1.4])
    duration = args.duration or DURATION[args.name]
    trials = [Trial(args.name, d, n, args.seed + k, args.law, duration, args.scenario)
              for d in deltas for n in args.robots for k in range(args.trials)]
    bar = tqdm(total=len(trials), unit="trial", disable=not sys.stderr.isatty(), desc=args.name)
    rows = []
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            for row in pool.map(run_trial, trials, chunksize=max(1, len(trials) // (args.workers * 16))):
                rows.append(row)
                bar.update(1)
    else:
        for trial in trials:
            rows.append(run_trial(trial))
            bar.update(1)
    bar.close()
    groups: dict[tuple, list] = {}
    for row in rows:
        groups.setdefault((row["delta"], row["robots"]), []).append(row)
    return {"experiment": args.name, "law": args.law, "duration": duration, "seed": args.seed,
            "results": [summarise(groups[key]) for key in sorted(groups)]}


def run(args: argparse.Namespace) -> int:
    report = run_experiment(args)
    if args.plots:
        from tools.plots import experiment_figures
        experiment_figures(report, args, Path(args.plots))
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"{report['experiment']}, law {report['law']}, {report['duration']:.0f} s")
    cells = []
    for r in report["results"]:
        md = f"{r['min_distance_mean']:.3f} ± {r['min_distance_std']:.3f}" if r["min_distance_mean"] is not None else "-"
        ve = f"{r['velocity_error_max']:.2e}" if r["velocity_error_max"] is not None else "-"
        pe = f"{r['position_error_max']:.2f}" if r["position_error_max"] is not None else "-"
        cells.append((r["delta"], r["robots"], r["trials"], f"{r['pass_rate_mean']:.2f} ± {r['pass_rate_std']:.2f}",
                      md, r["collisions"], ve, pe))
    print(table(("delta", "n", "trials", "pass rate", "min distance (m)", "collisions", "max vel. error (m/s)",
                 "max pos. error (m)"), cells, "rrrrrrrr"))
    return 0
