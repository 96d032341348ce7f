"""MCAP files of the swarm's key space: writing, and reading even without a footer.

One channel per key, message_encoding "msgpack", one registered schema per
message type whose data is the JSON schema of the message's JSON view
(swarm/wire.py). log_time is
when the message was received (or, from `swarm sim`, its simulated stamp),
publish_time is the message's own stamp_ns, and every channel counts its
own sequence. Chunks are small (64 KiB, zstd) so a crash loses at most one.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from swarm.config import ConfigError
from swarm.keys import message_type
from swarm.messages import MESSAGES

CHUNK_SIZE = 64 * 1024
MCAP_MAGIC = b"\x89MCAP0\r\n"
PROFILE = "swarm"
VERSION = "0.1.0"

# One schema per message type, derived from its declaration (swarm/messages.py).
SCHEMAS = {kind: cls.json_schema() for kind, cls in MESSAGES.items()}


def stamp_of(payload: bytes) -> int | None:
    try:
        obj = msgpack.unpackb(payload, raw=False)
    except Exception:  # not ours to judge: recorded as it came
        return None
    stamp = obj.get("stamp_ns") if isinstance(obj, dict) else None
    return stamp if isinstance(stamp, int) and stamp >= 0 else None


class RecordingWriter:
    """Writes samples of the key space into one MCAP file."""

    def __init__(self, path: str | Path, metadata: dict[str, str]) -> None:
        self.file = open(path, "wb")
        self.writer = Writer(self.file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self.writer.start(profile=PROFILE, library=f"swarm {VERSION}")
        self.schemas = {kind: self.writer.register_schema(SCHEMAS[kind]["title"], "jsonschema",
                                                          json.dumps(SCHEMAS[kind]).encode())
                        for kind in SCHEMAS}
        self.writer.add_metadata("swarm", metadata)
        self.channels: dict[str, int] = {}
        self.sequence: dict[int, int] = {}
        self.count = 0
        self.closed = False
        self.error: OSError | None = None

    def add(self, key: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        if self.closed:
            return
        channel = self.channels.get(key)
        if channel is None:
            kind = message_type(key)
            channel = self.writer.register_channel(key, "msgpack", self.schemas[kind] if kind else 0)
            self.channels[key] = channel
            self.sequence[channel] = 0
        try:
            self.writer.add_message(channel, log_time=log_time_ns, data=payload,
                                    publish_time=publish_time_ns if publish_time_ns is not None else log_time_ns,
                                    sequence=self.sequence[channel])
        except OSError as e:
            self.fail(e)
            raise
        self.sequence[channel] += 1
        self.count += 1

    def fail(self, error: OSError) -> None:
        """Stop at the first write error: write nothing more (a full disk would only
        fail again), so the file keeps every chunk that was complete before it."""
        self.error, self.closed = error, True
        try:
            self.file.close()
        except OSError:
            pass

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.writer.finish()
            except OSError as e:
                self.fail(e)
                raise
            self.file.close()


def metadata_for(scenario_text: str) -> dict[str, str]:
    return {"scenario": scenario_text, "version": VERSION, "command": " ".join(sys.argv)}


@dataclass
class RecordedMessage:
    topic: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


@dataclass
class Recording:
    """Everything read from a file, in file order."""

    messages: list[RecordedMessage] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    complete: bool = False          # the footer was reached
    error: str = ""                 # why reading stopped early, if it did


def read_recording(path: str | Path) -> Recording:
    """Read a file sequentially (no seeking), so a file cut short by a crash
    still yields every message up to its last complete chunk. A file that does
    not start as MCAP does is a ConfigError."""
    rec = Recording()
    with open(path, "rb") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise ConfigError(f"{path}: not an MCAP file")
        f.seek(0)
        try:
            for record in StreamReader(f, record_size_limit=1 << 30).records:
                if isinstance(record, Schema):
                    rec.schemas[record.id] = record
                elif isinstance(record, Channel):
                    rec.channels[record.id] = record
                elif isinstance(record, Message):
                    rec.messages.append(RecordedMessage(rec.channels[record.channel_id].topic, record.log_time,
                                                        record.publish_time, record.sequence, record.data))
                elif isinstance(record, Metadata):
                    rec.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    rec.complete = True
        except (McapError, EOFError, ValueError, KeyError, OSError) as e:
            rec.error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
        except Exception as e:  # a cut inside a compressed chunk surfaces as zstd's own error
            rec.error = f"{type(e).__name__}: {e}"
    return rec
