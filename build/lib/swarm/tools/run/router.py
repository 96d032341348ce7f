"""`swarm router`: a zenoh router (a router-mode session) for hosts without zenohd."""

from __future__ import annotations

import argparse
import logging

from swarm.transport import StopFlag, add_zenoh_arguments, open_session, setup_logging

log = logging.getLogger("swarm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    setup_logging("router")
    args.zenoh_mode = args.zenoh_mode or "router"
    stop = StopFlag()
    session = open_session(args)
    log.info("router %s listening on %s", session.zid(), args.listen or "the configured endpoints")
    try:
        while not stop.wait(1.0):
            pass
    finally:
        session.close()
    return 0
