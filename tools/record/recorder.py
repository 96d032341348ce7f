"""`swarm record --out FILE.mcap`: every message on the swarm's key space, into MCAP.

Samples are written in the zenoh callback under a lock (a hand-off to a
writer thread costs more than the write on this machine, see
swarm/robot.py). SIGTERM or SIGINT finishes the file; after SIGKILL, or
at the first write error (a full disk: it then exits 1 with one line), the
file still reads up to its last complete 64 KiB chunk (tools/record/mcap_file.py).
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time

import zenoh

from swarm import presence
from swarm.config import read_source
from swarm.messages import BadMessage, Event
from swarm.keys import Keys
from swarm.transport import StopFlag, add_zenoh_arguments, open_session, setup_logging
from swarm.keys import message_type
from swarm.tools.record.mcap_file import RecordingWriter, metadata_for, stamp_of

log = logging.getLogger("swarm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="FILE.mcap")
    parser.add_argument("--scenario", help="scenario file to keep in the file's metadata")
    parser.add_argument("--until-finished", action="store_true",
                        help="exit once the world's 'finished' event is recorded")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    setup_logging("recorder")
    text = read_source(args.scenario).text if args.scenario else ""
    return main(args, text)


def main(args: argparse.Namespace, scenario_text: str) -> int:
    keys = Keys(args.prefix)
    stop = StopFlag()
    writer = RecordingWriter(args.out, metadata_for(scenario_text))
    lock = threading.Lock()
    finished = threading.Event()
    failed = threading.Event()

    own_hello = keys.hello_of("recorder")

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if key == own_hello:   # its own hello is for status, not part of the run it records
            return
        payload = sample.payload.to_bytes()
        with lock:
            if writer.error is not None:
                return
            try:
                writer.add(key, payload, time.time_ns(), stamp_of(payload))
            except OSError:
                failed.set()
                return
        if message_type(key) == "event":
            try:
                if Event.unpack(payload).kind == "finished":
                    finished.set()
            except BadMessage:
                pass

    session = open_session(args, stop)
    try:
        session.declare_subscriber(f"{keys.prefix}/**", on_sample)
        token = session.liveliness().declare_token(keys.alive("recorder", 0))
        greet = presence.Greeter(session.declare_publisher(keys.hello_of("recorder")), "recorder")
        log.info("recording %s/** into %s", keys.prefix, args.out)
        while not stop.wait(0.2):
            greet(None, time.monotonic())
            if (args.until_finished and finished.is_set()) or failed.is_set():
                break
        token.undeclare()
    finally:
        session.close()
        with lock:
            try:
                writer.close()
            except OSError:
                pass
    if writer.error is not None:
        # what reached the disk is the chunks completed before the error: the messages
        # of the chunk being filled (mcap_file.CHUNK_SIZE) are lost
        print(f"swarm record: error: {args.out}: {writer.error.strerror or writer.error}; of the {writer.count} "
              f"messages accepted before it, the file keeps those of its complete chunks, not the last chunk's "
              f"(swarm analyze says how many)", file=sys.stderr, flush=True)
        return 1
    log.info("wrote %d messages on %d channels", writer.count, len(writer.channels))
    return 0
