"""A headless client of Foxglove's WebSocket protocol (subprotocol ``foxglove.sdk.v1``),
for `swarm bench view` and the tests: it subscribes to every channel the
server advertises, counts the messages of each topic and keeps the last
JSON message of each JSON channel.

It needs the ``websockets`` package (the ``test`` extra).
"""

from __future__ import annotations

import asyncio
import json
import struct
import time
from dataclasses import dataclass, field

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01   # binary opcode: subscription id (u32 LE), log time (u64 LE), payload
HEADER = struct.Struct("<BIQ")


@dataclass
class Watched:
    """What a client saw: the schema name of every advertised topic, messages per
    topic within the window, and the last JSON message of each JSON topic."""

    subprotocol: str | None = None
    schemas: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    last_json: dict[str, dict] = field(default_factory=dict)
    window_s: float = 0.0


async def _watch(url: str, seconds: float, connect_timeout: float) -> Watched:
    from websockets.asyncio.client import connect
    from websockets.typing import Subprotocol
    deadline = time.monotonic() + connect_timeout
    while True:
        try:
            ws = await connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)], max_size=None, open_timeout=5)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)
    seen = Watched(subprotocol=ws.subprotocol)
    topics: dict[int, str] = {}       # subscription id -> topic
    json_topics: set[str] = set()
    first = None
    async with ws:
        while first is None or time.monotonic() - first < seconds:
            if first is None and time.monotonic() > deadline + seconds:
                break                  # advertised, but nothing ever came
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "advertise":
                    subscriptions = []
                    for channel in op["channels"]:
                        sub = len(topics) + 1
                        topics[sub] = channel["topic"]
                        seen.schemas[channel["topic"]] = channel["schemaName"]
                        if channel["encoding"] == "json":
                            json_topics.add(channel["topic"])
                        subscriptions.append({"id": sub, "channelId": channel["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
            elif frame and frame[0] == MESSAGE_DATA and len(frame) >= HEADER.size:
                first = time.monotonic() if first is None else first
                _, sub, _ = HEADER.unpack_from(frame)
                topic = topics.get(sub)
                if topic is None:
                    continue
                seen.counts[topic] = seen.counts.get(topic, 0) + 1
                if topic in json_topics:
                    seen.last_json[topic] = json.loads(frame[HEADER.size:])
        seen.window_s = time.monotonic() - first if first is not None else 0.0
    return seen


def watch(url: str, seconds: float, connect_timeout: float = 60.0) -> Watched:
    """Connect (retrying until connect_timeout), subscribe to everything, and count
    for `seconds` from the first message received."""
    return asyncio.run(_watch(url, seconds, connect_timeout))
