"""`swarm replay FILE.mcap [--speed X] [--topics KEYEXPR ...]`: republish a recording into zenoh.

Samples go out in file order on their recorded keys with their recorded
spacing (log times) divided by X; X = 0 sends them as fast as possible.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

import zenoh

from swarm.transport import StopFlag, add_zenoh_arguments, open_session, setup_logging
from swarm.tools.record.mcap_file import read_recording

log = logging.getLogger("swarm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="FILE.mcap")
    parser.add_argument("--speed", type=float, default=1.0, help="time scale; 0 = as fast as possible")
    parser.add_argument("--topics", nargs="+", metavar="KEYEXPR",
                        help="replay only keys that intersect these key expressions")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                        help="wait up to S seconds for a subscriber before sending")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    setup_logging("replay")
    if args.speed < 0:
        print("swarm replay: error: --speed must be >= 0", file=sys.stderr)
        return 2
    recording = read_recording(args.recording)
    if not recording.complete:
        log.warning("%s has no footer: replaying the %d messages recovered", args.recording, len(recording.messages))
    filters = [zenoh.KeyExpr(t) for t in args.topics or []]
    messages = [m for m in recording.messages
                if not filters or any(zenoh.KeyExpr(m.topic).intersects(f) for f in filters)]
    stop = StopFlag()
    session = open_session(args)
    try:
        publishers = {topic: session.declare_publisher(topic, congestion_control=zenoh.CongestionControl.BLOCK)
                      for topic in dict.fromkeys(m.topic for m in messages)}
        deadline = time.monotonic() + args.wait_for_subscribers
        while args.wait_for_subscribers and time.monotonic() < deadline and not any(
                p.matching_status.matching for p in publishers.values()):
            stop.wait(0.05)
        start_wall, start_log = time.monotonic(), messages[0].log_time if messages else 0
        for m in messages:
            if stop:
                break
            if args.speed > 0:
                wait = start_wall + (m.log_time - start_log) / 1e9 / args.speed - time.monotonic()
                if wait > 0:
                    stop.wait(wait)
            publishers[m.topic].put(m.data)
        log.info("replayed %d messages", len(messages))
    finally:
        session.close()
    return 0
