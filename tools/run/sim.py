"""`swarm sim SCENARIO [--out FILE.npz] [--json]`: the in-process engine."""

from __future__ import annotations

import argparse
import json

from swarm.config import ConfigError
from swarm.tools.progress import Progress
from swarm.tools.run.preflight import check_outputs
from swarm.world.engine import simulate
from swarm.world.model import WorldModel
from swarm.world.scenario import add_scenario_overrides, load_with_overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file or built-in name (`swarm scenarios`)")
    parser.add_argument("--out", metavar="FILE.npz", help="write t, q, p, q_gamma, p_gamma")
    parser.add_argument("--json", action="store_true", help="print the metrics object on stdout")
    parser.add_argument("--record", metavar="FILE.mcap",
                        help="write the same channels and schemas as a recorded `swarm up` run")
    add_scenario_overrides(parser)


def run(args: argparse.Namespace) -> int:
    scenario = load_with_overrides(args)
    if scenario.world.open_ended and not args.out:   # with --out, the history's own error says it
        raise ConfigError(f"{scenario.path}: world.duration: swarm sim runs a scenario to its end; an open-ended "
                          "run (inf) is for swarm up or swarm world, ended by Ctrl-C")
    check_outputs({"--out": args.out, "--record": args.record})   # before the run, not after it is lost
    bar = Progress(scenario.world.ticks, "tick", "sim")

    def on_tick(k: int, world: WorldModel) -> None:
        bar.update(1)

    recorder = None
    if args.record:
        from swarm.tools.record.sim_record import SimRecorder
        recorder = SimRecorder(args.record, scenario)
    try:
        result = simulate(scenario, on_tick=on_tick, recorder=recorder)
    finally:
        if recorder is not None:
            recorder.close()
    bar.close()
    if args.out:
        result.save(args.out)
    if args.json:
        print(json.dumps(result.metrics))
    else:
        for key, value in result.metrics.items():
            print(f"{key:>22}: {value}")
    return 0
