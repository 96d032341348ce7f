"""`swarm replay FILE.mcap [--speed X] [--topics KEYEXPR ...]`: republish a recording into zenoh.

Samples go out in file order on their recorded keys with their recorded
spacing (log times) divided by X; X = 0 sends them as fast as possible.
With ``--view [PORT]`` they are also served to Foxglove as `swarm view`
serves a live run (the same checks and channels, tools/record/view_feed.py),
and the view stays up after the last message until Ctrl-C / SIGTERM.
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time

import zenoh

from swarm.config import ConfigError
from swarm.keys import message_type
from swarm.tools.record.mcap_file import Recording, stream_messages
from swarm.tools.record.recorder import max_keys
from swarm.tools.run.registry import discover
from swarm.transport import StopFlag, add_zenoh_arguments, open_session, setup_logging

log = logging.getLogger("swarm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="FILE.mcap")
    parser.add_argument("--speed", type=float, default=1.0, help="time scale; 0 = as fast as possible")
    parser.add_argument("--topics", nargs="+", metavar="KEYEXPR",
                        help="replay only keys that intersect these key expressions")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                        help="wait up to S seconds for a subscriber before sending")
    parser.add_argument("--view", type=int, nargs="?", const=8765, metavar="PORT",
                        help="also serve the replay to Foxglove on ws://HOST:PORT (default 8765), as `swarm view` does")
    parser.add_argument("--view-host", default="127.0.0.1", metavar="HOST",
                        help="address the view's WebSocket server binds (default 127.0.0.1)")
    add_zenoh_arguments(parser)


# --speed bounds: slower than this, one recorded second would outlast any run
# (and a wait of 1e300 s overflows); faster, spacing is below the clock's resolution.
MIN_SPEED, MAX_SPEED = 1e-6, 1e9


def _key_filter(topics: list[str] | None) -> list[zenoh.KeyExpr]:
    filters = []
    for t in topics or []:
        try:
            filters.append(zenoh.KeyExpr(t))
        except zenoh.ZError as e:
            raise ConfigError(f"--topics: {t!r} is not a zenoh key expression ({str(e).split(' at /')[0]})") from None
    return filters


def _replayable(topic: str, filters: list[zenoh.KeyExpr]) -> bool:
    """Whether a recorded topic is a zenoh key (a Foxglove export's "/tf" is not) that the filters let through."""
    try:
        key = zenoh.KeyExpr(topic)
    except zenoh.ZError:
        return False
    return not filters or any(key.intersects(f) for f in filters)


def run(args: argparse.Namespace) -> int:
    setup_logging("replay")
    if not (args.speed == 0 or MIN_SPEED <= args.speed <= MAX_SPEED):
        raise ConfigError(f"--speed must be 0 (as fast as possible) or between {MIN_SPEED:g} and {MAX_SPEED:g}")
    if not (math.isfinite(args.wait_for_subscribers) and 0 <= args.wait_for_subscribers <= 3600):
        raise ConfigError("--wait-for-subscribers must be between 0 and 3600 s")
    filters = _key_filter(args.topics)
    discover(args, "replay")   # without --connect: into the one `swarm up` of this machine, if one runs
    stop = StopFlag()
    header = Recording()
    for _ in stream_messages(args.recording, header):   # the channels and the scenario, before anything is sent
        if stop:
            return 0
    wanted = {c.topic: _replayable(c.topic, filters) for c in header.channels.values()}
    if not any(wanted.values()):
        raise ConfigError(f"{args.recording}: none of its {len(wanted)} channels is a zenoh key"
                          f"{' matching --topics' if filters else ''} (a Foxglove export is not a swarm recording)")
    if not header.complete:
        log.warning("%s has no footer: replaying the %d messages recovered", args.recording, header.count)
    view = _View(args, header, stop) if args.view is not None else None
    session = open_session(args)
    publishers: dict[str, zenoh.Publisher] = {}
    # one per key, declared when its first message goes out, as many as a recording holds
    # keys (recorder.max_keys, from the key table); beyond, a key's messages go out with session.put
    most = max_keys()
    sent = 0
    try:
        if args.wait_for_subscribers:
            _wait_for_subscribers(session, publishers, wanted, args.wait_for_subscribers, stop)
        start_wall, start_log = time.monotonic(), None
        for m in stream_messages(args.recording, Recording()):
            if stop:
                break
            if not wanted.get(m.topic, False):
                continue
            if start_log is None:
                start_log = m.log_time
            if args.speed > 0:
                wait = start_wall + (m.log_time - start_log) / 1e9 / args.speed - time.monotonic()
                if wait > 0 and stop.wait(min(wait, 3600.0)):
                    break
            publisher = publishers.get(m.topic)
            if publisher is None and len(publishers) < most:
                publisher = publishers[m.topic] = session.declare_publisher(
                    m.topic, congestion_control=zenoh.CongestionControl.BLOCK)
            if publisher is not None:
                publisher.put(m.data)
            else:
                session.put(m.topic, m.data, congestion_control=zenoh.CongestionControl.BLOCK)
            sent += 1
            if view is not None:
                view.feed(m.topic, m.data)
        log.info("replayed %d messages", sent)
        if view is not None and not stop:
            log.info("the view stays up until Ctrl-C / SIGTERM")
            while not stop.wait(1.0):
                pass
    finally:
        session.close()
        if view is not None:
            view.close()
    return 0


def _wait_for_subscribers(session: zenoh.Session, publishers: dict[str, zenoh.Publisher], wanted: dict[str, bool],
                          timeout: float, stop: StopFlag) -> None:
    """Up to timeout s for a subscriber to any of the first keys to be replayed."""
    for topic in [t for t, ok in wanted.items() if ok][:64]:
        if stop:
            return
        publishers[topic] = session.declare_publisher(topic, congestion_control=zenoh.CongestionControl.BLOCK)
    deadline = time.monotonic() + timeout
    # zenoh's stub types matching_status as bool; it is a MatchingStatus (zenoh-python 1.x)
    while time.monotonic() < deadline and not stop and not any(
            p.matching_status.matching for p in publishers.values()):  # type: ignore[attr-defined]
        stop.wait(0.05)


class _View:
    """`swarm view`'s server and drawing thread, fed from the file instead of zenoh."""

    def __init__(self, args: argparse.Namespace, recording: Recording, stop: StopFlag) -> None:
        import foxglove

        from swarm.tools.record.analyze import recorded_scenario
        from swarm.tools.record.view import serve, start_server
        from swarm.tools.record.view_feed import LiveView
        context = foxglove.Context()
        self.server = start_server(args.view_host, args.view, context)
        self.view = LiveView(context, recorded_scenario(recording, args.recording), args.prefix)
        self.handlers = {kind: handle for kind, (_, handle) in self.view.decoders().items()}
        self.thread = threading.Thread(target=serve, args=(self.view, stop), daemon=True)
        self.thread.start()

    def feed(self, key: str, payload: bytes) -> None:
        kind = message_type(key)
        handle = self.handlers.get(kind) if kind is not None else None
        if handle is not None:
            handle(key, payload)

    def close(self) -> None:
        self.thread.join(timeout=2.0)
        self.server.stop()
