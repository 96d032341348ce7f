"""`swarm leader SCENARIO`: the gamma agent (eq. 5) as its own process.

With ``--clock world`` (default) it publishes gamma for every tick of the
world state it hears, so lockstep runs are deterministic; with ``--clock
wall`` it ticks on its own wall clock, as on real robots with no world server.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

from swarm.config import load_leader
from swarm.gamma import LeaderParams, leader_state
from swarm.messages import Leader, WorldState
from swarm.keys import Keys
from swarm.transport import (Drops, StopFlag, add_zenoh_arguments, decoding_callback, open_session, qos,
                             setup_logging)

log = logging.getLogger("swarm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file or built-in name (its [leader] table and world.dt)")
    parser.add_argument("--clock", choices=("world", "wall"), default="world",
                        help="follow the world's ticks, or tick on the wall clock every dt")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    setup_logging("leader")
    params, dt = load_leader(args.scenario)
    return main(args, params, dt)


def gamma_message(params: LeaderParams, tick: int, t: float) -> Leader:
    q, p = leader_state(params, t)
    return Leader(tick=tick, time=t, q=q, p=p)


def main(args: argparse.Namespace, params: LeaderParams, dt: float) -> int:
    keys = Keys(args.prefix)
    stop = StopFlag()
    drops = Drops("leader")
    session = open_session(args)
    try:
        # Following the world's clock is what lockstep needs: never drop a tick.
        publisher = session.declare_publisher(keys.leader, **qos(args.clock == "world"))
        token = session.liveliness().declare_token(keys.alive("leader", 0))
        if args.clock == "world":
            # Answer each world state in its callback: a hand-off to the main
            # thread would cost more than the work (see swarm/robot.py).
            def answer(state: WorldState, _key: str) -> None:
                publisher.put(gamma_message(params, state.tick, state.time).pack())

            session.declare_subscriber(keys.state, decoding_callback(WorldState, drops, answer))
            while not stop.wait(1.0):
                pass
        else:
            start, tick = time.monotonic(), 0
            while not stop:
                publisher.put(gamma_message(params, tick, tick * dt).pack())
                tick += 1
                stop.wait(max(0.0, start + tick * dt - time.monotonic()))
        token.undeclare()
    finally:
        session.close()
        print(json.dumps({"leader": 0, "drops": drops.as_dict()}), file=sys.stderr, flush=True)
    return 0
