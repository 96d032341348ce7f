"""`swarm bench [NAME]`: the benchmarks quoted in docs/benchmarks.md.

Each benchmark runs the fast path and its baseline side by side in the same
run and reports medians over repeats and their ratio, since absolute times on
a shared 2-core machine are noisy.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import time

import numpy as np

from world.engine import control
from world.engine_loop import step_loop
from world.model import WorldModel
from world.scenario import load_scenario
from swarm.gamma import leader_state

BENCHES = ("engine",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", nargs="?", choices=BENCHES, default="engine")
    parser.add_argument("--robots", type=int, nargs="+", default=[20, 100, 1000])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--scenario", default="scenarios/diamond.toml")
    parser.add_argument("--json", action="store_true")


def scaled(scenario, n: int):
    """The scenario with n robots at the density of its spawn box for its own count."""
    (x0, y0), (x1, y1) = scenario.robots.spawn_box
    per_robot = (x1 - x0) * (y1 - y0) / scenario.robots.count
    side = math.sqrt(per_robot * n)
    box = ((x1 - side, -side / 2), (x1, side / 2))
    return dataclasses.replace(scenario, robots=dataclasses.replace(scenario.robots, count=n,
                                                                      spawn_box=box))


def _engine_steps(world: WorldModel, p: np.ndarray, steps: int) -> np.ndarray:
    scenario = world.scenario
    for _ in range(steps):
        qg, pg = leader_state(scenario.leader, world.time)
        det = world.sense()
        world.observe(det)
        p = p + control(scenario, world.q, p, qg, pg, det) * world.dt
        world.step(p)
    return p


def _rate(fn, min_seconds: float) -> float:
    """Steps per second of fn(steps) -> None, growing steps until it runs min_seconds."""
    steps = 1
    while True:
        start = time.perf_counter()
        fn(steps)
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return steps / elapsed
        steps *= 2 if elapsed < min_seconds / 4 else 1
        steps = max(steps, int(steps * min_seconds / max(elapsed, 1e-9)))


def bench_engine(args) -> list[dict]:
    base = load_scenario(args.scenario)
    rows = []
    for n in args.robots:
        scenario = scaled(base, n)
        world = WorldModel(scenario)
        p = np.zeros_like(world.q)
        p = _engine_steps(world, p, 50)  # leave the initial transient out of the timing
        q_loop, p_loop = [tuple(x) for x in world.q], [tuple(x) for x in p]

        def engine(steps):
            _engine_steps(world, p.copy(), steps)

        def loop(steps):
            for _ in range(steps):
                step_loop(scenario, q_loop, p_loop, world.time)

        engine_rates, loop_rates = [], []
        for _ in range(args.repeats):
            engine_rates.append(_rate(engine, 0.5))
            loop_rates.append(_rate(loop, 0.5))
        e, l = statistics.median(engine_rates), statistics.median(loop_rates)
        rows.append({"robots": n, "engine_steps_per_s": round(e, 1), "loop_steps_per_s": round(l, 2),
                     "speedup": round(e / l, 1)})
    return rows


def run(args: argparse.Namespace) -> int:
    rows = bench_engine(args)
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"engine vs per-robot loop twin, {args.scenario}, median of {args.repeats}")
    print("| robots | engine steps/s | loop twin steps/s | speed-up |")
    print("|---:|---:|---:|---:|")
    for row in rows:
        print(f"| {row['robots']} | {row['engine_steps_per_s']} | {row['loop_steps_per_s']} | {row['speedup']}x |")
    return 0
