"""Zenoh plumbing shared by every process: options, session, drop counts.

The zenoh flags are defined once here (as zenoh-python's
examples/common/common.py does) and added to every process's parser.
"""

from __future__ import annotations

import argparse
import atexit
import json
import logging
import os
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, Generic, TypeVar

import zenoh

from swarm.connection import ConnectionFailed, open_with_retry
from swarm.keys import Keys
from swarm.messages import BadMessage
from swarm.wire import Message

log = logging.getLogger("swarm")
M = TypeVar("M", bound=Message)
T = TypeVar("T")


# ---- options and session ----

# zenoh's default lease is 10 s; a hung process should be noticed in about a
# second. Keep-alives go out 4 times per lease (zenoh's default ratio).
LEASE_MS = 1000
# A client that lost its router tries again after 0.25 s, then at most every
# 1 s (zenoh's defaults: 1 s, growing to 4 s), so a robot whose link comes
# back rejoins within about a second.
RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2.0}


# zenoh reassembles a message of up to 1 GiB by default; nothing of ours is
# bigger than a state of 100 000 robots (8 MiB), so a larger one is refused
# by the transport before it costs memory.
MAX_MESSAGE_BYTES = 16 * 1024 * 1024


def link_settings(lease_ms: int = LEASE_MS) -> dict[str, Any]:
    """The lease, reconnection and message-size settings, as zenoh configuration paths."""
    return {"transport/link/tx/lease": lease_ms, "transport/link/rx/max_message_size": MAX_MESSAGE_BYTES,
            "connect/retry": RETRY}

# A realtime robot sends one command per tick; a router lets through this many
# times a key's own rate (the tick rate, or a slow key's fixed rate) on each
# key, and drops the rest of a flood before it reaches anyone.
RATE_FACTOR = 4


def rate_limits(keys: Keys, robots: int, per_second: float | None) -> list[dict[str, Any]]:
    """zenoh downsampling rules (for a router's ingress), derived from the key table
    (swarm/keys.py, each channel's pace), so a key added to it is limited too: a key
    of fixed rate at RATE_FACTOR times it, in both modes; a tick key at per_second
    (realtime: RATE_FACTOR times the tick rate). Lockstep (per_second None) has no
    tick rate: a tick lasts as long as its slowest robot, and garbage put back to
    back on a tick key reaches a router in one batch, which any rate would cut; there
    the world's budget of 32 decoded messages per robot per tick bounds a flood. Burst
    keys are not limited here (swarm/keys.py BURST). One rule per key, since zenoh
    counts a rule's messages together whatever key they come on; each connection is
    counted apart, so a flood does not starve the world's own messages."""
    from swarm.keys import CHANNELS, TICK
    rules = []
    for channel in CHANNELS:
        freq = RATE_FACTOR * channel.hz if channel.hz else per_second if channel.pace == TICK else None
        if freq:
            rules += [{"key_expr": key, "freq": freq} for key in keys.concrete(channel, robots)]
    return [{"id": "swarm-rates", "flows": ["ingress"], "messages": ["put"], "rules": rules}]


def add_zenoh_arguments(parser: argparse.ArgumentParser, mode_flag: str = "--mode",
                        mode_default: str = "client if --connect is given, else peer") -> None:
    """The zenoh options. Processes whose --mode is their run mode (world, up)
    pass mode_flag="--zenoh-mode"; one whose session mode defaults otherwise (the
    router) says its default in mode_default."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(mode_flag, dest="zenoh_mode", choices=("peer", "client", "router"),
                       help=f"zenoh session mode (default: {mode_default})")
    group.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                       help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                       help="endpoint to listen on (repeatable)")
    group.add_argument("--zenoh-config", metavar="FILE", help="a zenoh JSON5 configuration file")
    group.add_argument("--prefix", default="swarm", help="key expression prefix (default: swarm)")
    group.add_argument("--multicast-scouting", action="store_true",
                       help="enable multicast scouting (off by default)")
    group.add_argument("--lease-ms", type=int, default=LEASE_MS, metavar="MS",
                       help=f"link lease: a peer silent this long is dropped, with its liveliness tokens "
                            f"(default {LEASE_MS}; a --zenoh-config file's own value wins)")


def zenoh_config(args: argparse.Namespace) -> zenoh.Config:
    config = zenoh.Config.from_file(args.zenoh_config) if args.zenoh_config else zenoh.Config()
    mode = args.zenoh_mode or ("client" if args.connect else None)
    if mode:
        config.insert_json5("mode", json.dumps(mode))
    if args.connect:
        config.insert_json5("connect/endpoints", json.dumps(args.connect))
    if args.listen:
        config.insert_json5("listen/endpoints", json.dumps(args.listen))
    if not args.multicast_scouting:
        config.insert_json5("scouting/multicast/enabled", "false")
    if not args.zenoh_config:  # a configuration file's own settings win
        for path, value in link_settings(getattr(args, "lease_ms", LEASE_MS)).items():
            config.insert_json5(path, json.dumps(value))
    return config


def open_session(args: argparse.Namespace, stop: StopFlag | None = None) -> zenoh.Session:
    """A session, or ConnectionFailed with one line; with stop, an unreachable
    router is retried until it answers or stop is set (swarm/connection.py)."""
    try:
        config = zenoh_config(args)
    except zenoh.ZError as e:   # a malformed endpoint or configuration file
        raise ConnectionFailed(f"bad zenoh configuration: {str(e).split(' at /')[0]}", retry=False) from None
    return open_with_retry(config, stop.event if stop is not None else None,
                           tls_section(args.zenoh_config) if args.zenoh_config else None)


def tls_section(path: str) -> dict[str, Any] | None:
    """transport/link/tls of a config file, secrets included (a zenoh.Config hides
    them), for telling a refused certificate apart; None if the file is not plain
    JSON (a hand-written JSON5 file: then only what zenoh shows is used)."""
    try:
        return json.loads(Path(path).read_text())["transport"]["link"]["tls"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def client_args(endpoint: str) -> argparse.Namespace:
    """Options of a client session on one router, multicast scouting off."""
    return argparse.Namespace(zenoh_mode="client", connect=[endpoint], listen=[], zenoh_config=None,
                              multicast_scouting=False, lease_ms=LEASE_MS)


def qos(lockstep: bool) -> dict[str, Any]:
    """Publisher options for sense, command and leader messages.

    Lockstep must lose nothing, so a full queue blocks the publisher; in
    realtime a newer message supersedes a queued one, so it is dropped
    instead of delaying everything behind it. Both are reliable.
    """
    control = zenoh.CongestionControl.BLOCK if lockstep else zenoh.CongestionControl.DROP
    return {"congestion_control": control, "reliability": zenoh.Reliability.RELIABLE}


# ---- receiving ----

class Drops:
    """Counts dropped messages by reason and logs each reason once."""

    def __init__(self, who: str) -> None:
        self.who = who
        self.counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def add(self, reason: str, key: str, detail: str = "") -> None:
        with self._lock:
            self.counts[reason] += 1
            first = self.counts[reason] == 1
        if first:
            log.warning("%s: dropped a message on %s: %s%s (further drops of this kind are only counted)",
                        self.who, key, reason, f" ({detail})" if detail else "")

    def as_dict(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)


def decoding_callback(kind: type[M], drops: Drops, deliver: Callable[[M, str], object],
                      check: Callable[[M, str], str | None] | None = None,
                      admit: Callable[[str], str | None] | None = None) -> Callable[[zenoh.Sample], None]:
    """A zenoh callback that decodes with kind.unpack and hands the message on
    (``decoder``: the same checks, whether a payload comes from zenoh or a file)."""
    handle = decoder(kind, drops, deliver, check, admit)

    def callback(sample: zenoh.Sample) -> None:
        handle(str(sample.key_expr), sample.payload)
    return callback


def decoder(kind: type[M], drops: Drops, deliver: Callable[[M, str], object],
            check: Callable[[M, str], str | None] | None = None,
            admit: Callable[[str], str | None] | None = None) -> Callable[[str, bytes | zenoh.ZBytes], None]:
    """handle(key, payload): decode with kind.unpack and hand the message on.

    Before anything is decoded, a payload larger than kind.MAX_BYTES is
    dropped, and admit(key) may return a drop reason (a sender over its
    budget); after, check(message, key) may (e.g. an id that does not match
    the key). It does no other work.
    """
    def handle(key: str, payload: bytes | zenoh.ZBytes) -> None:
        reason = "too large" if len(payload) > kind.MAX_BYTES else admit(key) if admit else None
        if reason:
            drops.add(reason, key)
            return
        try:
            message = kind.unpack(payload if isinstance(payload, bytes) else payload.to_bytes())
        except BadMessage as e:
            drops.add(e.reason, key, str(e))
            return
        reason = check(message, key) if check else None
        if reason:
            drops.add(reason, key)
            return
        try:
            deliver(message, key)
        except Exception as e:  # a valid message the process could not use must not kill it
            log.exception("handling a message on %s failed", key)
            drops.add("handler error", key, type(e).__name__)
    return handle


# A slow key's messages wait in a zenoh ring this deep (zenoh drops the oldest
# beyond it, in Rust, without Python); its own thread, or the process's poll(),
# takes them out.
SLOW_RING = 16
# Beyond its budget that thread sleeps this long per message it drops, so a
# flood costs the process at most 1 / SLOW_PAUSE_S wake-ups per second.
SLOW_PAUSE_S = 0.01


class SlowLane(Generic[M]):
    """A subscriber for slow, non-tick traffic (hellos, run announcements): a zenoh
    ring, which decodes at most per_s messages a second and counts the rest it sees
    as "over budget", so a flood on such a key never runs Python on the thread that
    delivers sense messages and commands during a run (a robot's sense callback reads
    its run key's ring only between runs). By default its own thread drains the ring;
    with thread=False nothing does until the process calls poll() (a robot's main
    loop, which wakes a few times a second anyway: zenoh-python's recv() would wake
    a thread ten times a second). The thread ends when the session closes, or at the
    latest before the interpreter finalizes: a daemon thread still blocked in zenoh's
    recv then would be unwound through Rust frames by CPython and abort the process
    ("FATAL: exception not rethrown")."""

    def __init__(self, session: zenoh.Session, key: str, kind: type[M], drops: Drops,
                 deliver: Callable[[M, str], None], per_s: float,
                 check: Callable[[M, str], str | None] | None = None,
                 admit: Callable[[str], str | None] | None = None, thread: bool = True) -> None:
        self.subscriber = session.declare_subscriber(key, zenoh.handlers.RingChannel(SLOW_RING))
        self.per_s = per_s
        self.drops = drops
        self._handle = decoder(kind, drops, deliver, check, admit)
        self._second, self._taken = -1, 0
        self._polling = threading.Lock()   # one poll at a time
        self._thread: threading.Thread | None = None
        if thread:
            self._thread = threading.Thread(target=self._drain, args=(self.subscriber.handler,), daemon=True,
                                            name=f"slow {key}")
            self._thread.start()
            atexit.register(self.close)

    def close(self) -> None:
        """Undeclare the subscriber, which ends the thread's recv, and wait for it."""
        try:
            self.subscriber.undeclare()
        except Exception:  # noqa: BLE001 - the session may be closed already; the thread then ends by itself
            pass
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def poll(self) -> None:
        """Take what the ring holds now (at most SLOW_RING messages), without waiting for
        more; a second caller waits for the first, so messages are delivered in order."""
        with self._polling:
            drain(self.subscriber.handler, self._take)

    def _take(self, sample: zenoh.Sample) -> bool:
        """Decode and deliver one sample within the budget; False if it was over it (counted)."""
        now = int(time.monotonic())
        if now != self._second:
            self._second, self._taken = now, 0
        self._taken += 1
        key = str(sample.key_expr)
        if self._taken > self.per_s:
            self.drops.add("over budget", key)
            return False
        self._handle(key, sample.payload)
        return True

    def _drain(self, ring: zenoh.handlers.Handler[zenoh.Sample]) -> None:
        while True:
            try:
                sample = ring.recv()
            except zenoh.ZError:   # the session closed
                return
            if not self._take(sample):
                time.sleep(SLOW_PAUSE_S)


def drain(ring: zenoh.handlers.Handler[zenoh.Sample], take: Callable[[zenoh.Sample], object]) -> None:
    """Hand what a zenoh ring holds now to take, at most SLOW_RING samples, without waiting."""
    for _ in range(SLOW_RING):
        try:
            sample = ring.try_recv()
        except zenoh.ZError:   # the session closed
            return
        if sample is None:
            return
        take(sample)


class Latest(Generic[T]):
    """The newest value handed over by a callback (a ring of depth 1)."""

    def __init__(self) -> None:
        self._value: T | None = None

    def put(self, value: T, _key: str = "") -> None:
        self._value = value  # one reference assignment: atomic under the GIL

    def get(self) -> T | None:
        return self._value


# ---- process life ----

class StopFlag:
    """Set by SIGTERM / SIGINT so a process loop can finish and close its session.

    The signal handler takes no lock. Python runs a handler between any two
    bytecodes of the main thread, so also inside an earlier handler's
    `Event.set`, whose lock is not reentrant: a second SIGTERM there (`swarm
    up`'s stop, then a parent's death signal) hung a world on its way out. The
    handler marks the flag and wakes this process's relay thread through a
    pipe; the relay sets the event. The newest StopFlag is the one signals set."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signalled = False   # set in the handler itself, before the relay runs
        SignalRelay.of_this_process().route_to(self)

    def __bool__(self) -> bool:
        return self.signalled or self.event.is_set()

    def wait(self, timeout: float) -> bool:
        return self.event.wait(timeout)


class SignalRelay:
    """SIGTERM and SIGINT, handed from the handler to a thread that sets the
    target's event. One per process: a forked child gets its signals' default
    back and makes its own if it makes a StopFlag (the parent's thread is not in
    the child, and its pipe would stop the parent)."""

    _mine: SignalRelay | None = None

    @classmethod
    def of_this_process(cls) -> SignalRelay:
        if cls._mine is None:
            cls._mine = cls()
        return cls._mine

    @classmethod
    def _forget_in_child(cls) -> None:
        relay, cls._mine = cls._mine, None
        if relay is not None:
            for sig in (signal.SIGTERM, signal.SIGINT):
                if signal.getsignal(sig) == relay._handle:
                    signal.signal(sig, signal.SIG_DFL if sig == signal.SIGTERM else signal.default_int_handler)
            os.close(relay.read)
            os.close(relay.wake)

    def __init__(self) -> None:
        self.target: StopFlag | None = None
        self.read, self.wake = os.pipe()
        os.set_blocking(self.wake, False)
        threading.Thread(target=self._relay, args=(self.read,), name="stop-signal", daemon=True).start()

    def route_to(self, flag: StopFlag) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):   # raises off the main thread: then nothing changes
            signal.signal(sig, self._handle)
        self.target = flag

    def _handle(self, *_: object) -> None:
        target = self.target
        if target is not None:
            target.signalled = True
        try:
            os.write(self.wake, b"\0")
        except BlockingIOError:   # the pipe is full: the relay has a byte to read already
            pass

    def _relay(self, read: int) -> None:
        while os.read(read, 64):
            target = self.target
            if target is not None:
                target.event.set()


os.register_at_fork(after_in_child=SignalRelay._forget_in_child)


def setup_logging(name: str) -> None:
    logging.basicConfig(level=os.environ.get("SWARM_LOG", "INFO"),
                        format=f"%(asctime)s {name} %(levelname)s %(message)s")
