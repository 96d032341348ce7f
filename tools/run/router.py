"""`swarm router`: a zenoh router (a router-mode session) for hosts without zenohd."""

from __future__ import annotations

import argparse
import json
import logging
import math

import zenoh

from swarm.config import ConfigError
from swarm.connection import ConnectionFailed
from swarm.keys import Keys
from swarm.transport import StopFlag, add_zenoh_arguments, rate_limits, setup_logging, zenoh_config

log = logging.getLogger("swarm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rate-limit", type=float, metavar="HZ",
                        help="realtime: let through at most HZ puts per second on each key of a tick "
                             "(each robot's command and sense, the leader's, the state)")
    parser.add_argument("--robots", type=int, default=0,
                        help="limit every key of robot ids 0 … N-1 and of the world, leader and recorder "
                             "(swarm/keys.py): slow keys at their own rate, tick keys at --rate-limit, "
                             "or without it at a rate no lockstep run reaches")
    add_zenoh_arguments(parser, mode_default="router")


# One rule per key: more robots than this on one router is a typo (zenoh would hold the rules anyway).
MAX_ROBOTS = 100_000


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.robots <= MAX_ROBOTS:
        raise ConfigError(f"--robots {args.robots}: need 0 … {MAX_ROBOTS}")
    if args.rate_limit is not None and not 0 < args.rate_limit < math.inf:
        raise ConfigError(f"--rate-limit {args.rate_limit}: need a positive, finite number of puts per second")
    setup_logging("router")
    args.zenoh_mode = args.zenoh_mode or "router"
    stop = StopFlag()
    config = zenoh_config(args)
    if args.rate_limit or args.robots:
        config.insert_json5("downsampling", json.dumps(rate_limits(Keys(args.prefix), args.robots, args.rate_limit)))
    try:
        session = zenoh.open(config)
    except zenoh.ZError as e:   # e.g. the port is taken: one line, not a traceback
        raise ConnectionFailed(f"cannot start a router on {args.listen or 'the configured endpoints'}: "
                               f"{str(e).split(' at /')[0]}", retry=False) from None
    log.info("router %s listening on %s", session.zid(), args.listen or "the configured endpoints")
    try:
        while not stop.wait(1.0):
            pass
    finally:
        session.close()
    return 0
