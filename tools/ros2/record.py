"""`swarm record --ros2`: the ROS 2 topics of a `--ros2` run, kept as they were on the wire.

Every sample on ``<domain>/**`` (rmw_zenoh's topic keys, tools/ros2/rmw.py)
goes into the recording on a channel named by its key, message encoding
``cdr``, its payload as it came. Its 33-byte attachment is kept whole as MCAP
keeps a ROS 2 message's (rosbag2's own MCAP storage does the same): the
sequence number as the message's ``sequence``, the source timestamp as its
``publish_time`` and the publisher's GID in the channel's metadata, one
channel per key and publisher. A sample without that attachment is dropped
and counted, as rmw_zenoh's own subscribers drop it. Bounded as the recorder bounds the swarm's keys: a
sample larger than MAX_BYTES, more than RATE_FACTOR × MAX_HZ a second on one
key, or a key beyond MAX_CHANNELS is dropped and counted (the file's
``ros2 drops`` metadata).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import Counter

import zenoh
from mcap.writer import Writer

from swarm.messages import Sense
from swarm.tools.record.mcap_file import RecordingWriter
from swarm.tools.ros2.bridge import domain_of
from swarm.tools.ros2.rmw import ATTACHMENT_SIZE, Attachment, WireError
from swarm.transport import RATE_FACTOR

log = logging.getLogger("swarm")

# A ROS 2 sample is never more than what it is made of: a scan at most a sense message.
MAX_BYTES = Sense.MAX_BYTES
# Samples a second on one key, times RATE_FACTOR: /tf and /clock once a tick, a scan once a tick,
# and lockstep runs on loopback reach a few hundred ticks a second (as the recorder's tick keys).
MAX_HZ = 2500.0
# Channels (key and publisher) at most: a few per robot for the largest run the bridge serves.
MAX_CHANNELS = 10_000


class Ros2Lane:
    """What of the ROS 2 keys goes into a recording; call add under the recorder's lock."""

    def __init__(self, writer: Writer, domain: int) -> None:
        self.writer = writer
        self.domain = domain
        self.channels: dict[tuple[str, str], int] = {}
        self.seen: dict[str, list[int]] = {}   # key -> [this second, samples in it]
        self.drops: Counter[str] = Counter()
        self.count = 0

    def _drop(self, reason: str, key: str) -> None:
        self.drops[reason] += 1
        if self.drops[reason] == 1:
            log.warning("recorder: dropped a ROS 2 sample on %s: %s (further drops of this kind are only counted)",
                        key[:200], reason)

    def admit(self, key: str, size: int, now_s: int) -> bool:
        if size > MAX_BYTES:
            self._drop("too large", key)
            return False
        window = self.seen.get(key)
        if window is None:
            if len(self.seen) >= MAX_CHANNELS:
                self._drop("too many keys", key)
                return False
            window = self.seen[key] = [now_s, 0]
        if window[0] != now_s:
            window[0], window[1] = now_s, 0
        window[1] += 1
        if window[1] > RATE_FACTOR * MAX_HZ:
            self._drop("over budget", key)
            return False
        return True

    def add(self, key: str, payload: bytes, attachment: bytes | None, log_time_ns: int) -> None:
        """One sample; OSError from the file goes to the caller (the recorder's write error)."""
        try:
            if attachment is None or len(attachment) != ATTACHMENT_SIZE:
                raise WireError("no attachment")
            parsed = Attachment.unpack(attachment)
        except WireError:
            self._drop("no attachment", key)
            return
        gid = parsed.gid.hex()
        channel = self.channels.get((key, gid))
        if channel is None:
            if len(self.channels) >= MAX_CHANNELS:
                self._drop("too many keys", key)
                return
            channel = self.writer.register_channel(key, "cdr", 0, {"gid": gid, "attachment": "rmw_zenoh"})
            self.channels[(key, gid)] = channel
        # MCAP's sequence is a uint32 and publish_time a uint64: a hostile int64 is folded, not refused
        sequence = parsed.sequence % 2**32
        stamp = parsed.stamp_ns if parsed.stamp_ns >= 0 else log_time_ns
        self.writer.add_message(channel, log_time=log_time_ns, data=payload, publish_time=stamp, sequence=sequence)
        self.count += 1

    def metadata(self) -> dict[str, str]:
        return {reason: str(count) for reason, count in sorted(self.drops.items())}


def subscribe(session: zenoh.Session, writer: RecordingWriter, domain_flag: int | None, lock: threading.Lock,
              failed: threading.Event) -> Ros2Lane:
    """The recorder's subscriber on ``<domain>/**``: each admitted sample written under the
    recorder's lock; a write error sets failed (the recorder then stops, as for its own keys)."""
    lane = Ros2Lane(writer.writer, domain_of(domain_flag, dict(os.environ)))

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        attachment = sample.attachment
        with lock:
            if writer.closed or not lane.admit(key, len(sample.payload), int(time.monotonic())):
                return
            try:
                lane.add(key, sample.payload.to_bytes(), attachment.to_bytes() if attachment is not None else None,
                         time.time_ns())
            except OSError as e:
                writer.fail(e)
                failed.set()

    session.declare_subscriber(f"{lane.domain}/**", on_sample)
    log.info("recording the ROS 2 topics of domain %d", lane.domain)
    return lane
