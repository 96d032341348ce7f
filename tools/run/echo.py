"""`swarm echo KEY`: every message on a swarm key, decoded, as `ros2 topic echo` shows
a topic; tools/run/hz.py rates them.

KEY is below the prefix (`world/state`, `robot/3/cmd`, `robot/*/hello`) or a whole
key (`swarm/world/run`). Its message type is the key table's (swarm/keys.py) and
each message is decoded by that type's own decoder (swarm/transport.py): what it
refuses is counted by reason and said once, never printed. An array longer than
MAX_SHOWN elements is shown as its shape and first elements. Without --connect it
joins the one `swarm up` of this machine (tools/run/registry.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

import numpy as np
import zenoh

from swarm.config import ConfigError
from swarm.keys import Keys
from swarm.messages import MESSAGES
from swarm.tools.run.registry import discover
from swarm.transport import Drops, StopFlag, add_zenoh_arguments, decoder, open_session
from swarm.wire import Message

# Elements of an array shown whole; a longer one is its shape, dtype and first HEAD elements.
MAX_SHOWN = 16
HEAD = 6
# Messages waiting to be printed; a faster key loses the oldest (counted as "not printed").
QUEUE = 1024
MAX_COUNT = 10**9


def add_key_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("key", help="a key of the key table below the prefix (`swarm contract`), e.g. world/state, "
                                    "robot/3/cmd, robot/*/hello")
    add_zenoh_arguments(parser)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--count", type=int, default=0, metavar="N", help="exit after N messages (0: until Ctrl-C)")
    parser.add_argument("--json", action="store_true", help="one JSON object a line: key and message")
    add_key_arguments(parser)


def resolve(keys: Keys, key: str) -> tuple[str, type[Message]]:
    """The whole key expression and the message type the key table gives it; ConfigError
    for a key outside the table (or one whose matches would carry several types)."""
    whole = key if key.startswith(keys.prefix + "/") else f"{keys.prefix}/{key.strip('/')}"
    try:
        zenoh.KeyExpr(whole)
    except zenoh.ZError as e:
        raise ConfigError(f"{key}: not a key expression: {str(e).split(' at /')[0]}") from None
    # a robot wildcard stands for a robot id: the table's pattern matches a digit there
    channel = keys.channel_of(whole.replace("/*/", "/0/"))
    if channel is None or "**" in whole:
        names = ", ".join(c.key for c in keys.channels.values())
        raise ConfigError(f"{key}: not a key of the key table ({names})")
    return whole, MESSAGES[channel.message]


def shown(value: Any) -> Any:
    """A decoded message's value as JSON shows it, arrays bounded."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: shown(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        if value.size <= MAX_SHOWN:
            return value.tolist()
        return {"shape": list(value.shape), "dtype": str(value.dtype), "head": value.reshape(-1)[:HEAD].tolist()}
    if isinstance(value, dict):
        return {str(k): shown(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [shown(v) for v in value]
    return value


def subscribe(args: argparse.Namespace, verb: str) -> tuple[zenoh.Session, str, type[Message], StopFlag]:
    keys = Keys(args.prefix)
    whole, kind = resolve(keys, args.key)
    discover(args, verb)
    stop = StopFlag()
    return open_session(args, stop), whole, kind, stop


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.count <= MAX_COUNT:
        raise ConfigError(f"--count {args.count}: need 0 … {MAX_COUNT}")
    session, whole, kind, stop = subscribe(args, "echo")
    drops = Drops("echo")
    printed = 0
    try:
        ring: zenoh.handlers.RingChannel[zenoh.Sample] = zenoh.handlers.RingChannel(QUEUE)
        subscriber = session.declare_subscriber(whole, ring)
        pending: list[tuple[Message, str]] = []
        handle = decoder(kind, drops, lambda message, key: pending.append((message, key)))
        while not stop:
            sample = subscriber.try_recv()
            if sample is None:
                stop.wait(0.02)
                continue
            handle(str(sample.key_expr), sample.payload)
            for message, key in pending:
                view = shown(message)
                if args.json:
                    print(json.dumps({"key": key, "message": view}), flush=True)
                else:
                    print(f"--- {key}\n{json.dumps(view, indent=1)}", flush=True)
                printed += 1
            pending.clear()
            if args.count and printed >= args.count:
                break
    finally:
        session.close()
    if drops.as_dict():
        print(f"swarm echo: dropped {drops.as_dict()}", file=sys.stderr)
    return 0
