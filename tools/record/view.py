"""`swarm view [--scenario S] [--host H] [--port P]`: a running swarm, live in Foxglove.

A read-only observer (the ``viewer`` role of swarm/keys.py: it subscribes
to the state, the leader, every robot's sense message and the events, and
publishes nothing on the swarm's keys) that serves what it sees over
Foxglove's WebSocket protocol with foxglove-sdk's server; open Foxglove,
connect to ``ws://HOST:PORT`` and load ``deploy/foxglove-layout.json``
(tools/record/view_layout.py; ``--write-layout`` writes one for N robots).
The channels are those of tools/record/view_feed.py. Zenoh's callbacks
only hand messages over; one thread draws, at most once per
MIN_PERIOD_S, and only what a connected client subscribed to.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Callable
from pathlib import Path

import foxglove
import zenoh

from swarm.config import ConfigError
from swarm.tools.record.view_feed import Handle, LiveView
from swarm.tools.record.view_layout import LAYOUT_ROBOTS, layout_text
from swarm.tools.run.registry import discover
from swarm.transport import StopFlag, add_zenoh_arguments, open_session, setup_logging
from swarm.world.scenario import Scenario, load_scenario

log = logging.getLogger("swarm")

# The fastest a view redraws (s): a state flood costs it at most 50 scenes a second.
MIN_PERIOD_S = 0.02
# How long the drawing thread sleeps without news (s): scans that come just after their state wait this long.
IDLE_S = 0.05
DEFAULT_PORT = 8765
# foxglove-sdk logs one line per bad client request (e.g. a subscription to an
# unknown channel): a client may send 50 000 a second. At most SDK_LOG_BURST of its
# lines per SDK_LOG_WINDOW_S are written; the rest are counted in the next one.
SDK_LOG_BURST = 20
SDK_LOG_WINDOW_S = 10.0
SDK_LOGGERS = ("foxglove", "foxglove.websocket", "foxglove.websocket.server",
               "foxglove.websocket.connected_client", "foxglove.websocket.connected_client.poller")


class RateLimit(logging.Filter):
    """Passes at most burst records per window_s seconds; the first record of the next
    window says how many were suppressed. Attached to each SDK logger by name, since
    a logger's filters see only records created at that logger."""

    def __init__(self, burst: int = SDK_LOG_BURST, window_s: float = SDK_LOG_WINDOW_S) -> None:
        super().__init__()
        self.burst, self.window_s = burst, window_s
        self.start, self.passed, self.suppressed = time.monotonic(), 0, 0
        self.total_suppressed = 0

    def filter(self, record: logging.LogRecord) -> bool:
        now = time.monotonic()
        if now - self.start >= self.window_s:
            if self.suppressed:
                record.msg = f"{record.getMessage()} ({self.suppressed} more SDK log lines suppressed)"
                record.args = None
            self.start, self.passed, self.suppressed = now, 0, 0
        if self.passed >= self.burst:
            self.suppressed += 1
            self.total_suppressed += 1
            return False
        self.passed += 1
        return True


SDK_LOG_LIMIT = RateLimit()


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address the WebSocket server binds (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"WebSocket port (default {DEFAULT_PORT}, Foxglove's; 0: any free one)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", help="the scenario that runs (file or built-in name): obstacles, body size, "
                                           "r, and the metrics that need them")
    parser.add_argument("--write-layout", metavar="FILE.json",
                        help="write the Foxglove layout (with a scan for each of the scenario's robots) and exit")
    add_view_arguments(parser)
    add_zenoh_arguments(parser)


def start_server(host: str, port: int, context: foxglove.Context) -> foxglove.WebSocketServer:
    """foxglove-sdk's WebSocket server on host:port, its logging rate-limited; ConfigError
    with one line if it cannot listen."""
    for name in SDK_LOGGERS:
        sdk_log = logging.getLogger(name)
        if SDK_LOG_LIMIT not in sdk_log.filters:
            sdk_log.addFilter(SDK_LOG_LIMIT)
    try:
        server = foxglove.start_server(name="swarm", host=host, port=port, context=context)
    except Exception as e:  # the SDK raises its own error type for a port in use or a bad address
        raise ConfigError(f"--host/--port: cannot serve on {host}:{port}: {e}") from e
    log.info("serving the swarm to Foxglove on ws://%s:%d", host, server.port)
    return server


def serve(view: LiveView, stop: StopFlag) -> None:
    """Draw what arrives until stop."""
    last = 0.0
    while not stop:
        view.wake.wait(IDLE_S)
        view.wake.clear()
        gap = MIN_PERIOD_S - (time.monotonic() - last)
        if gap > 0 and stop.wait(gap):
            break
        last = time.monotonic()
        try:
            view.publish()
        except Exception as e:  # a state that cannot be drawn is dropped; the view goes on
            view.drops.add("unpublishable", view.keys.state, type(e).__name__)


def run(args: argparse.Namespace) -> int:
    setup_logging("view")
    scenario = load_scenario(args.scenario) if args.scenario else None
    if args.write_layout:
        Path(args.write_layout).write_text(layout_text(scenario.robots.count if scenario else LAYOUT_ROBOTS))
        print(f"swarm view: wrote {args.write_layout}; load it in Foxglove (Layouts, Import)", file=sys.stderr)
        return 0
    run_of_here = discover(args, "view")   # without --connect: the one `swarm up` of this machine
    if scenario is None and run_of_here is not None:
        scenario = load_scenario(Path(run_of_here.log_dir) / "scenario.toml")   # the file that run's processes read
    return main(args, scenario)


def _forward(handle: Handle) -> Callable[[zenoh.Sample], None]:
    """A subscriber callback that hands each sample's key and payload to handle."""
    def callback(sample: zenoh.Sample) -> None:
        handle(str(sample.key_expr), sample.payload)
    return callback


def main(args: argparse.Namespace, scenario: Scenario | None) -> int:
    stop = StopFlag()
    context = foxglove.Context()
    server = start_server(args.host, args.port, context)
    view = LiveView(context, scenario, args.prefix)
    session = open_session(args)
    try:
        for key, handle in view.decoders().values():
            session.declare_subscriber(key, _forward(handle))
        serve(view, stop)
    finally:
        session.close()
        server.stop()
    log.info("%s", json.dumps({"published": view.published, "drops": view.drops.as_dict()}))
    print(f"swarm view: stopped; published {view.published}", file=sys.stderr)
    return 0
