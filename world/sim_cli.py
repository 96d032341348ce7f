"""`swarm sim SCENARIO [--out FILE.npz] [--json]`: the in-process engine."""

from __future__ import annotations

import argparse
import json
import sys

from tqdm import tqdm

from world.engine import simulate
from world.scenario import load_scenario


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario TOML file")
    parser.add_argument("--out", metavar="FILE.npz", help="write t, q, p, q_gamma, p_gamma")
    parser.add_argument("--json", action="store_true", help="print the metrics object on stdout")
    add_scenario_overrides(parser)


def add_scenario_overrides(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, help="override world.seed")
    parser.add_argument("--duration", type=float, help="override world.duration (s)")
    parser.add_argument("--robots", type=int, help="override robots.count")


def load_with_overrides(args: argparse.Namespace):
    scenario = load_scenario(args.scenario)
    if args.seed is not None:
        scenario = scenario.with_seed(args.seed)
    if args.duration is not None:
        scenario = scenario.with_duration(args.duration)
    if args.robots is not None:
        scenario = scenario.with_count(args.robots)
    return scenario


def run(args: argparse.Namespace) -> int:
    scenario = load_with_overrides(args)
    bar = tqdm(total=scenario.world.ticks, unit="tick", disable=not sys.stderr.isatty(),
               desc="sim", leave=False)

    def on_tick(k, world):
        bar.update(1)

    result = simulate(scenario, on_tick=on_tick)
    bar.close()
    if args.out:
        result.save(args.out)
    if args.json:
        print(json.dumps(result.metrics))
    else:
        for key, value in result.metrics.items():
            print(f"{key:>22}: {value}")
    return 0
