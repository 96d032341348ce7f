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
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import lz4.frame  # type: ignore[import-untyped]  # lz4 ships neither stubs nor py.typed, nor does typeshed
import msgpack
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from swarm.config import ConfigError
from swarm.keys import message_type
from swarm.messages import MESSAGES

CHUNK_SIZE = 64 * 1024
MCAP_MAGIC = b"\x89MCAP0\r\n"
PROFILE = "swarm"
VERSION = "0.1.0"

# Reading a file from outside: a chunk may claim (or decompress to) any size, so a
# few kilobytes of zstd could ask for gigabytes. Ours are CHUNK_SIZE plus at most
# one message, and no message of ours exceeds the largest type's MAX_BYTES (a
# WorldState of 100 000 robots), so anything beyond these is not a recording of ours.
MAX_MESSAGE_BYTES = max(cls.MAX_BYTES for cls in MESSAGES.values())
MAX_CHUNK_BYTES = 2 * MAX_MESSAGE_BYTES
# A record outside a chunk (a compressed chunk, metadata, an attachment) is read whole.
MAX_RECORD_BYTES = MAX_CHUNK_BYTES + 4096

# MCAP's channel ids are 16-bit: no file holds more channels than this, whatever lane made them.
MCAP_CHANNELS = 65_535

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
        self.channel_count = 0   # every lane's (the swarm's keys, a ROS 2 lane's)
        self.sequence: dict[int, int] = {}
        self.count = 0
        self.closed = False
        self.error: OSError | None = None

    def add(self, key: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> bool:
        """Write one message; False if it has no channel (MCAP's ids all taken) or the file is closed."""
        if self.closed:
            return False
        channel = self.channels.get(key)
        if channel is None:
            kind = message_type(key)
            new = self.register_channel(key, "msgpack", self.schemas[kind] if kind else 0, {})
            if new is None:
                return False
            channel = self.channels[key] = new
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
        return True

    def register_channel(self, topic: str, encoding: str, schema: int, metadata: dict[str, str]) -> int | None:
        """A new channel's id, or None once MCAP's ids are all taken (the caller counts the drop;
        the recorder's caps keep a run well below it)."""
        if self.channel_count >= MCAP_CHANNELS:
            return None
        self.channel_count += 1
        return self.writer.register_channel(topic, encoding, schema, metadata)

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
    """What reading a file found besides its messages (and, from read_recording,
    the messages too, in file order)."""

    messages: list[RecordedMessage] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    complete: bool = False          # the footer was reached
    error: str = ""                 # why reading stopped early, if it did
    count: int = 0                  # messages read (kept or streamed)
    skipped: Counter = field(default_factory=Counter)   # messages left out, by reason


def _decompressed(chunk: Chunk) -> bytes:
    """A chunk's records, never more than MAX_CHUNK_BYTES whatever the chunk or its
    compressed frame claims (mcap's own reader trusts both)."""
    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        raise McapError(f"a chunk declares {chunk.uncompressed_size} bytes uncompressed, "
                        f"more than the {MAX_CHUNK_BYTES} a recording's chunk may hold")
    if chunk.compression == "zstd":
        reader = zstandard.ZstdDecompressor().stream_reader(chunk.data, read_across_frames=True)
        data = reader.read(MAX_CHUNK_BYTES + 1)
    elif chunk.compression == "lz4":
        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=MAX_CHUNK_BYTES + 1)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise McapError(f"unknown chunk compression {chunk.compression[:40]!r}")
    if len(data) != chunk.uncompressed_size:
        raise McapError(f"a chunk decompresses to {'more than ' if len(data) > MAX_CHUNK_BYTES else ''}"
                        f"{len(data)} bytes, not the {chunk.uncompressed_size} it declares")
    return data


def _chunk_records(chunk: Chunk) -> Iterator[Schema | Channel | Message]:
    """The records of one chunk, one at a time (mcap's breakup_chunk lists them all)."""
    data = _decompressed(chunk)
    stream = ReadDataStream(BytesIO(data))
    while stream.count < len(data):
        opcode, length = stream.read1(), stream.read8()
        if length > len(data) - stream.count:
            raise McapError(f"a record in a chunk claims {length} bytes, more than the chunk holds")
        if opcode == Opcode.CHANNEL:
            yield Channel.read(stream)
        elif opcode == Opcode.MESSAGE:
            yield Message.read(stream, length)
        elif opcode == Opcode.SCHEMA:
            yield Schema.read(stream)
        else:
            stream.read(length)


def stream_messages(path: str | Path, rec: Recording) -> Iterator[RecordedMessage]:
    """The messages of a file in file order, one at a time, filling rec with the
    rest as it goes. Sequential (no seeking), so a file cut short by a crash still
    yields every message up to its last complete chunk; memory stays within about
    one chunk whatever the file holds. A message over MAX_MESSAGE_BYTES or on an
    undeclared channel is skipped and counted. A file that does not start as MCAP
    does is a ConfigError."""
    with open(path, "rb") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise ConfigError(f"{path}: not an MCAP file")
        f.seek(0)
        try:
            for top in StreamReader(f, emit_chunks=True, record_size_limit=MAX_RECORD_BYTES).records:
                for record in _chunk_records(top) if isinstance(top, Chunk) else (top,):
                    if isinstance(record, Schema):
                        rec.schemas[record.id] = record
                    elif isinstance(record, Channel):
                        rec.channels[record.id] = record
                    elif isinstance(record, Message):
                        channel = rec.channels.get(record.channel_id)
                        if channel is None:
                            rec.skipped["unknown channel"] += 1
                        elif len(record.data) > MAX_MESSAGE_BYTES:
                            rec.skipped["too large"] += 1
                        else:
                            rec.count += 1
                            yield RecordedMessage(channel.topic, record.log_time, record.publish_time,
                                                  record.sequence, record.data)
                    elif isinstance(record, Metadata):
                        rec.metadata[record.name] = dict(record.metadata)
                    elif isinstance(record, Footer):
                        rec.complete = True
        except (McapError, EOFError, ValueError, KeyError, OSError, MemoryError) as e:
            rec.error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
        except Exception as e:  # a cut inside a compressed chunk surfaces as zstd's or lz4's own error
            rec.error = f"{type(e).__name__}: {e}"


def read_header(path: str | Path) -> Recording:
    """Everything but the messages (a streaming pass that keeps none of them)."""
    rec = Recording()
    for _ in stream_messages(path, rec):
        pass
    return rec


def read_recording(path: str | Path) -> Recording:
    """Every message of a file in memory, in file order (for small files and tests:
    the tools stream them with stream_messages)."""
    rec = Recording()
    rec.messages = list(stream_messages(path, rec))
    return rec
