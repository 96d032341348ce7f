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
from collections import Counter

import zenoh

from swarm import presence, scenario_keys
from swarm.config import read_source
from swarm.keys import HELLO_HZ, MAX_TICK_HZ, Keys, run_key_count
from swarm.messages import MESSAGES, BadMessage, Event, RunScenario
from swarm.tools.record.mcap_file import MCAP_CHANNELS, RecordingWriter, metadata_for, stamp_of
from swarm.tools.run.registry import discover
from swarm.transport import RATE_FACTOR, StopFlag, add_zenoh_arguments, open_session, setup_logging
from swarm.wire import Message

log = logging.getLogger("swarm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="FILE.mcap")
    parser.add_argument("--scenario", help="scenario file to keep in the file's metadata")
    parser.add_argument("--until-finished", action="store_true",
                        help="exit once the world's 'finished' event is recorded")
    parser.add_argument("--ros2", action="store_true",
                        help="also keep the ROS 2 topics of a --ros2 run (<domain>/**) as they were on the wire "
                             "(tools/ros2/record.py)")
    parser.add_argument("--ros-domain", type=int, metavar="D",
                        help="with --ros2: ROS 2 domain id (default: $ROS_DOMAIN_ID, else 0)")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    setup_logging("recorder")
    discover(args, "record")   # without --connect: the one `swarm up` of this machine, if one runs
    text = read_source(args.scenario).text if args.scenario else ""
    return main(args, text)




def max_keys() -> int:
    """Distinct keys a recording holds at most (one MCAP channel each): every key of the
    table (swarm/keys.py) in a run of as many robots as robots.count may declare
    (swarm/scenario_keys.py), within MCAP's channel ids. Derived, so that a channel added
    to the table or a larger bound on robots moves it."""
    return min(run_key_count(int(scenario_keys.key("robots", "count").maximum or 0)), MCAP_CHANNELS)


class Budget:
    """What the recorder lets into the file, per key: a message no larger than its
    type's MAX_BYTES (swarm/messages.py; an unknown key: the wire's default) and at
    most RATE_FACTOR times the key's rate a second (swarm/keys.py; a key of a tick
    or of bursts: swarm/keys.py MAX_TICK_HZ, which no run reaches), so a peer with a writer's
    rights cannot fill the disk. What it refuses is counted by reason, for the file's metadata."""

    def __init__(self, keys: Keys) -> None:
        self.keys = keys
        self.max_keys = max_keys()
        self.seen: dict[str, list[int]] = {}   # key -> [this second, messages in it]
        self.drops: Counter[str] = Counter()

    def admit(self, key: str, size: int, now_s: int) -> bool:
        channel = self.keys.channel_of(key) if key.startswith(self.keys.prefix + "/") else None
        limit = MESSAGES[channel.message].MAX_BYTES if channel else Message.MAX_BYTES
        hz = channel.hz if channel and channel.hz else HELLO_HZ if channel is None else MAX_TICK_HZ
        per_s = RATE_FACTOR * hz
        reason = "too large" if size > limit else None
        window = self.seen.get(key)
        if reason is None and window is None and len(self.seen) >= self.max_keys:
            reason = "too many keys"
        if reason is None:
            if window is None:
                window = self.seen[key] = [now_s, 0]
            if window[0] != now_s:
                window[0], window[1] = now_s, 0
            window[1] += 1
            reason = "over budget" if window[1] > per_s else None
        if reason:
            self.drop(reason, key)
        return reason is None

    def drop(self, reason: str, key: str) -> None:
        self.drops[reason] += 1
        if self.drops[reason] == 1:
            log.warning("recorder: dropped a message on %s: %s (further drops of this kind are only counted)",
                        key[:200], reason)

    def metadata(self) -> dict[str, str]:
        return {reason: str(count) for reason, count in sorted(self.drops.items())}


def main(args: argparse.Namespace, scenario_text: str) -> int:
    keys = Keys(args.prefix)
    stop = StopFlag()
    writer = RecordingWriter(args.out, metadata_for(scenario_text))
    lock = threading.Lock()
    finished = threading.Event()
    failed = threading.Event()
    budget = Budget(keys)

    own_hello = keys.hello_of("recorder")
    # Without --scenario, the world's own announcement of it goes into the metadata (a
    # later "swarm" record wins on reading), that of the first run heard: the recording
    # stands alone. Further runs' announcements are only recorded as messages.
    kept_scenario_of: list[int] = []

    def keep_scenario(payload: bytes) -> None:
        try:
            announced = RunScenario.unpack(payload)
        except BadMessage:
            return
        if kept_scenario_of:
            return
        kept_scenario_of.append(announced.run)
        writer.writer.add_metadata("swarm", metadata_for(announced.text))
        log.info("keeping the scenario of run %d (announced by the world) in the metadata", announced.run)

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if key == own_hello:   # its own hello is for status, not part of the run it records
            return
        with lock:
            if writer.error is not None or not budget.admit(key, len(sample.payload), int(time.monotonic())):
                return
            payload = sample.payload.to_bytes()
            try:
                if not writer.add(key, payload, time.time_ns(), stamp_of(payload)):
                    if not writer.closed:
                        budget.drop("too many keys", key)   # MCAP's channel ids, shared with a ROS 2 lane
                    return
                if key == keys.scenario and not scenario_text:
                    keep_scenario(payload)
            except OSError:
                failed.set()
                return
        if key == keys.events:   # exactly the world's events key, no key that merely ends like it
            try:
                if Event.unpack(payload).kind == "finished":
                    finished.set()
            except BadMessage:
                pass

    session = open_session(args, stop)
    ros2 = None
    try:
        session.declare_subscriber(f"{keys.prefix}/**", on_sample)
        if args.ros2:   # the ROS 2 room only when asked for (tests/test_layering.py)
            from swarm.tools.ros2.record import subscribe
            from swarm.world.scenario import load_scenario
            robots = load_scenario(args.scenario).robots.count if args.scenario else None
            ros2 = subscribe(session, writer, args.ros_domain, lock, failed, robots)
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
                if not writer.closed:   # what the budget refused, in the recording itself
                    writer.writer.add_metadata("drops", budget.metadata())
                    if ros2 is not None:
                        writer.writer.add_metadata("ros2 drops", ros2.metadata())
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
    log.info("wrote %d messages on %d channels; dropped %s", writer.count, len(writer.channels),
             dict(budget.drops) or "none")
    return 0
