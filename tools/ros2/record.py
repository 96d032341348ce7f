"""`swarm record --ros2`: the ROS 2 topics of a `--ros2` run, kept as they were on the wire.

Every sample on ``<domain>/**`` (rmw_zenoh's topic keys, tools/ros2/rmw.py)
goes into the recording on a channel named by its key, message encoding
``cdr``, its payload as it came. Its 33-byte attachment is kept whole as MCAP
keeps a ROS 2 message's (rosbag2's own MCAP storage does the same): the
sequence number as the message's ``sequence``, the source timestamp as its
``publish_time`` and the publisher's GID in the channel's metadata, one
channel per key and publisher. A sample without that attachment is dropped
and counted, as rmw_zenoh's own subscribers drop it. Bounded as the recorder
bounds the swarm's keys, by the topic table (tools/ros2/topics.py; a key of no
declared topic by its OTHER row): a sample larger than its topic's max_bytes,
more than RATE_FACTOR × its recorder_hz a second on one key, more than
OTHER_KEYS keys of undeclared topics, or a channel beyond the table's
max_channels (or MCAP's channel ids, which the swarm's own keys share) is
dropped and counted (the file's ``ros2 drops`` metadata).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import Counter

import zenoh
from mcap.writer import Writer

from swarm.tools.record.mcap_file import MCAP_CHANNELS, RecordingWriter
from swarm.tools.ros2 import cdr, topics
from swarm.tools.ros2.bridge import domain_of
from swarm.tools.ros2.rmw import ATTACHMENT_SIZE, Attachment, WireError, dds_type_name
from swarm.transport import RATE_FACTOR

log = logging.getLogger("swarm")

# The ROS 2 lane's part of MCAP's channel ids, which it shares with the swarm's own keys: these
# keep the other half, whatever ROS 2 samples arrive first.
MCAP_SHARE = MCAP_CHANNELS // 2


def topic_of_key(key: str, robots: int | None = None) -> topics.Topic:
    """The declared topic of an rmw_zenoh key ``<domain>/<topic>/<DDS type>/<RIHS01 hash>``: the
    topic's name (its '/' kept, as rmw_zenoh's data keys keep them), its type's DDS name and that
    type's own hash (cdr.type_hash); OTHER for any other key."""
    parts = key.split("/")
    if len(parts) < 4:
        return topics.OTHER
    dds, type_hash = parts[-2], parts[-1]
    for row in topics.TOPICS:
        if dds_type_name(row.ros_type) == dds and type_hash == cdr.type_hash(row.ros_type):
            found = topics.topic_of("/" + "/".join(parts[1:-2]), row.ros_type, robots)
            if found is not topics.OTHER:
                return found
    return topics.OTHER


class Ros2Lane:
    """What of the ROS 2 keys goes into a recording; call add under the recorder's lock."""

    def __init__(self, recording: RecordingWriter, domain: int, robots: int | None = None) -> None:
        """robots: the run's (its scenario's), so that a key of a robot id beyond them is not a
        declared topic's; robots.count's bound without one."""
        cdr.typestore()   # the types' hashes: without the [ros2] extra, one line now
        self.recording = recording
        self.writer: Writer = recording.writer
        self.domain = domain
        self.robots = robots
        self.max_channels = min(topics.max_channels(robots), MCAP_SHARE)
        self.other_keys = 0
        self.publishers: Counter[str] = Counter()   # key -> its channels (one per GID)
        self.channels: dict[tuple[str, str], int] = {}
        # key -> [this second, samples in it, its topic's max_bytes, samples a second it may bring]
        self.seen: dict[str, list[int]] = {}
        self.drops: Counter[str] = Counter()
        self.count = 0

    def _drop(self, reason: str, key: str) -> None:
        self.drops[reason] += 1
        if self.drops[reason] == 1:
            log.warning("recorder: dropped a ROS 2 sample on %s: %s (further drops of this kind are only counted)",
                        key[:200], reason)

    def admit(self, key: str, size: int, now_s: int) -> bool:
        window = self.seen.get(key)
        if window is None:
            topic = topic_of_key(key, self.robots)
            if len(self.seen) >= self.max_channels or (topic is topics.OTHER and self.other_keys >= topics.OTHER_KEYS):
                self._drop("too many keys", key)
                return False
            self.other_keys += topic is topics.OTHER
            window = self.seen[key] = [now_s, 0, topic.max_bytes, int(RATE_FACTOR * topic.recorder_hz())]
        if size > window[2]:
            self._drop("too large", key)
            return False
        if window[0] != now_s:
            window[0], window[1] = now_s, 0
        window[1] += 1
        if window[1] > window[3]:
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
            if self.publishers[key] >= topics.PUBLISHERS_PER_KEY:
                self._drop("too many publishers", key)
                return
            new = None if len(self.channels) >= self.max_channels else \
                self.recording.register_channel(key, "cdr", 0, {"gid": gid, "attachment": "rmw_zenoh"})
            if new is None:
                self._drop("too many keys", key)
                return
            channel = new
            self.channels[(key, gid)] = channel
            self.publishers[key] += 1
        # MCAP's sequence is a uint32 and publish_time a uint64: a hostile int64 is folded, not refused
        sequence = parsed.sequence % 2**32
        stamp = parsed.stamp_ns if parsed.stamp_ns >= 0 else log_time_ns
        self.writer.add_message(channel, log_time=log_time_ns, data=payload, publish_time=stamp, sequence=sequence)
        self.count += 1

    def metadata(self) -> dict[str, str]:
        return {reason: str(count) for reason, count in sorted(self.drops.items())}


def subscribe(session: zenoh.Session, writer: RecordingWriter, domain_flag: int | None, lock: threading.Lock,
              failed: threading.Event, robots: int | None = None) -> Ros2Lane:
    """The recorder's subscriber on ``<domain>/**``: each admitted sample written under the
    recorder's lock; a write error sets failed (the recorder then stops, as for its own keys)."""
    lane = Ros2Lane(writer, domain_of(domain_flag, dict(os.environ)), robots)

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
