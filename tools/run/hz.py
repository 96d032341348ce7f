"""`swarm hz KEY`: how often messages arrive on a swarm key, as `ros2 topic hz` says,
and how many of them its message type's decoder refuses (tools/run/echo.py resolves
the key). The zenoh callback counts and decodes under one lock (a tool's callback:
no tick waits on it); the main thread reports once a window.
"""

from __future__ import annotations

import argparse
import json
import math
import threading
import time

import zenoh

from swarm.config import ConfigError
from swarm.tools.run.echo import add_key_arguments, subscribe
from swarm.transport import Drops, decoder

MAX_WINDOW_S = 3600.0
MAX_WINDOWS = 10**6
# Distinct keys one hz tells apart (robot/*/cmd of a large swarm); more are counted together.
MAX_KEYS = 100_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--window", type=float, default=1.0, metavar="S", help="report every S seconds")
    parser.add_argument("--windows", type=int, default=0, metavar="N", help="exit after N reports (0: until Ctrl-C)")
    parser.add_argument("--json", action="store_true", help="one JSON object a report")
    add_key_arguments(parser)


class Rate:
    """Messages and their decoding outcome in the current window; updated from zenoh's thread."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.messages = self.decoded = 0
        self.keys: set[str] = set()

    def take(self) -> tuple[int, int, int]:
        with self.lock:
            counts = self.messages, self.decoded, len(self.keys)
            self.messages = self.decoded = 0
            self.keys = set()
        return counts


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.window) and 0 < args.window <= MAX_WINDOW_S):
        raise ConfigError(f"--window {args.window}: need a number of seconds in (0, {MAX_WINDOW_S:g}]")
    if not 0 <= args.windows <= MAX_WINDOWS:
        raise ConfigError(f"--windows {args.windows}: need 0 … {MAX_WINDOWS}")
    session, whole, kind, stop = subscribe(args, "hz")
    drops = Drops("hz")
    rate = Rate()

    def decoded(_message: object, key: str) -> None:
        rate.decoded += 1   # under rate.lock: called from on_sample below

    handle = decoder(kind, drops, decoded)

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with rate.lock:
            rate.messages += 1
            if len(rate.keys) < MAX_KEYS:
                rate.keys.add(key)
            handle(key, sample.payload)

    reports = 0
    try:
        session.declare_subscriber(whole, on_sample)
        start = time.monotonic()
        rate.take()
        while not stop.wait(args.window):
            now = time.monotonic()
            messages, good, keys = rate.take()
            span, start = now - start, now
            report = {"key": whole, "hz": messages / span, "messages": messages, "decoded": good, "keys": keys,
                      "window_s": span, "dropped": drops.as_dict()}
            if args.json:
                print(json.dumps(report), flush=True)
            else:
                print(f"{whole}: {report['hz']:.2f} Hz ({messages} messages on {keys} keys in {span:.2f} s; "
                      f"{good} decoded, dropped {report['dropped'] or 'none'})", flush=True)
            reports += 1
            if args.windows and reports >= args.windows:
                break
    finally:
        session.close()
    return 0
