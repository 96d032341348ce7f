"""`swarm leader SCENARIO`: the gamma agent (eq. 5) as its own process.

With ``--clock world`` (default) it publishes gamma for every tick of the
world state it hears, so lockstep runs are deterministic; with ``--clock
wall`` it ticks every dt on its own clock, numbering its ticks as the world
does (it re-anchors on the world's run announcements), as a leader with no
world state to follow would. When the world finishes a run the leader exits
0, or with ``--persist`` waits for the next one.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time

import zenoh

from swarm import presence
from swarm.config import load_leader
from swarm.gamma import LeaderParams, leader_state
from swarm.keys import RUN_HZ, Keys
from swarm.messages import Leader, Run, WorldState
from swarm.presence import world_present
from swarm.transport import (
    RATE_FACTOR,
    Drops,
    SlowLane,
    StopFlag,
    add_zenoh_arguments,
    decoding_callback,
    open_session,
    qos,
    setup_logging,
)

log = logging.getLogger("swarm")

# A wall-clock leader re-anchors its tick numbering when it is more than this
# many ticks off the world's announced tick (the announcement's own latency,
# well under a tick on a LAN, stays within it).
FOLLOW_SLACK = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file or built-in name (its [leader] table and world.dt)")
    parser.add_argument("--clock", choices=("world", "wall"), default="world",
                        help="answer each world state, or tick every dt on this host's clock "
                             "(numbered as the world's ticks)")
    parser.add_argument("--persist", action="store_true",
                        help="when the world finishes a run, wait for the next one instead of exiting")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    setup_logging("leader")
    params, dt = load_leader(args.scenario)
    return main(args, params, dt)


def gamma_message(params: LeaderParams, tick: int, t: float) -> Leader:
    q, p = leader_state(params, t)
    return Leader(tick=tick, time=t, q=q, p=p)


class WallTicks:
    """Tick numbers on this host's monotonic clock, anchored to the world's numbering:
    tick k begins at start + k dt. Pure: the caller passes the time (s)."""

    def __init__(self, dt: float, now: float) -> None:
        self.dt = dt
        self.start = now

    def tick_at(self, now: float) -> int:
        return max(0, math.floor((now - self.start) / self.dt))

    def follow(self, tick: int, now: float) -> bool:
        """The world says tick `tick` began about `now`: re-anchor if we are more
        than FOLLOW_SLACK ticks off (message latency stays within it). True if it moved."""
        if abs(self.tick_at(now) - tick) <= FOLLOW_SLACK:
            return False
        self.start = now - tick * self.dt
        return True


class RunEnd:
    """Whether the world finished a run this leader served: its `Run(phase="finished")`,
    believed only once no world's liveliness token is present (the world leaves on
    finishing; a forged 'finished' while it runs cannot take its token away)."""

    def __init__(self) -> None:
        self.current: Run | None = None
        self.claimed = False   # the current run's 'finished' was announced
        self.world: bool | None = None   # the world's token; None: not watched

    def on_run(self, run: Run, _key: str) -> None:
        if self.world is False and (self.current is None or run.run != self.current.run):
            return   # a run announced while no world is there is no run
        same = self.current is not None and run.run == self.current.run
        self.claimed = run.phase == "finished" and same or (same and self.claimed)
        self.current = run

    def on_world_token(self, sample: zenoh.Sample) -> None:
        self.world = sample.kind == zenoh.SampleKind.PUT

    @property
    def finished(self) -> bool:
        return self.claimed and not self.world


def main(args: argparse.Namespace, params: LeaderParams, dt: float) -> int:
    keys = Keys(args.prefix)
    stop = StopFlag()
    drops = Drops("leader")
    session = open_session(args, stop)
    end = RunEnd()
    try:
        # Following the world's clock is what lockstep needs: never drop a tick.
        publisher = session.declare_publisher(keys.leader, **qos(args.clock == "world"))
        token = session.liveliness().declare_token(keys.alive("leader", 0))
        clock = WallTicks(dt, time.monotonic())

        def on_run(run: Run, key: str) -> None:
            if end.world is False and world_present(session, keys):   # heard before the world's token
                end.world = True
            end.on_run(run, key)
            if args.clock == "wall" and run.phase == "running" and clock.follow(run.tick, time.monotonic()):
                log.info("leader: following the world's tick numbering from tick %d", run.tick)

        session.liveliness().declare_subscriber(keys.alive("world", "*"), end.on_world_token)
        present = world_present(session, keys)
        end.world = present if end.world is None else end.world
        SlowLane(session, keys.run, Run, drops, on_run, RATE_FACTOR * RUN_HZ)
        greet = presence.Greeter(session.declare_publisher(keys.hello_of("leader")), "leader")
        if args.clock == "world":
            # Answer each world state in its callback: a hand-off to the main
            # thread would cost more than the work (see swarm/robot.py).
            def answer(state: WorldState, _key: str) -> None:
                publisher.put(gamma_message(params, state.tick, state.time).pack())

            session.declare_subscriber(keys.state, decoding_callback(WorldState, drops, answer))
        last = -1
        served = None
        while not stop:
            greet(end.current, time.monotonic())
            if end.finished and end.current is not None and served != end.current.run:  # finished has a run
                served = end.current.run
                if not args.persist:
                    log.info("leader: the world finished run %d; exiting", served)
                    break
                log.info("leader: the world finished run %d; waiting for the next", served)
            if args.clock == "world":
                stop.wait(0.1)
                continue
            tick = clock.tick_at(time.monotonic())
            if tick != last:
                publisher.put(gamma_message(params, tick, tick * dt).pack())
                last = tick
            stop.wait(max(0.0, clock.start + (tick + 1) * dt - time.monotonic()))
        token.undeclare()
    finally:
        session.close()
        print(json.dumps({"leader": 0, "drops": drops.as_dict()}), file=sys.stderr, flush=True)
    return 0
