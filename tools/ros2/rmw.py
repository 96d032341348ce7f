"""rmw_zenoh's wire format, as plain strings and bytes (no zenoh, no rosbags here).

ROS 2's Zenoh middleware (ros2/rmw_zenoh, `rmw_zenoh_cpp`) maps a ROS 2 graph
onto plain Zenoh; this module builds what a ROS 2 machine expects to see:

* a topic's data is put on ``<domain>/<topic, leading and trailing '/' stripped>/<DDS type name>/<RIHS01 hash>``
  (rmw_zenoh's ``TopicInfo``, liveliness_utils.cpp), the DDS type name being
  ``pkg::msg::dds_::Name_`` (type_support_common.cpp);
* every sample carries a 33-byte attachment: the publisher's sequence number
  (int64 LE, from 1), its source timestamp (int64 LE, ns since the epoch), then
  the 16-byte GID as a serialised byte array, i.e. one length byte (16) and
  the 16 bytes (rmw_zenoh's ``AttachmentData``); a subscriber of rmw_zenoh
  drops a sample whose attachment it cannot read;
* nodes, publishers and subscriptions are announced by liveliness tokens
  ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<namespace>/<node>``
  and, for a publisher or subscription, ``/<topic>/<type>/<hash>/<qos>`` after it;
  every '/' inside a name becomes '%' (``mangle_name``), so the empty
  namespace "/" is "%".

docs/ros2.md says which rmw_zenoh release this follows.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"
# rmw_zenoh writes a '/' inside one key-expression chunk as this (its SLASH_REPLACEMENT)
SLASH_REPLACEMENT = "%"
GID_SIZE = 16  # RMW_GID_STORAGE_SIZE
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE
_ATTACHMENT = struct.Struct(f"<qqB{GID_SIZE}s")
# ROS_DOMAIN_ID's range in ROS 2 (rcl refuses more than 232 for DDS; rmw_zenoh only needs a number)
MAX_DOMAIN = 232


class WireError(ValueError):
    """Something that is not rmw_zenoh's format."""


def mangle(name: str) -> str:
    """A ROS name as one key-expression chunk: each '/' becomes '%' (rmw_zenoh's mangle_name)."""
    return name.replace("/", SLASH_REPLACEMENT)


def demangle(chunk: str) -> str:
    return chunk.replace(SLASH_REPLACEMENT, "/")


def dds_type_name(ros_type: str) -> str:
    """``sensor_msgs/msg/LaserScan`` -> ``sensor_msgs::msg::dds_::LaserScan_``."""
    parts = ros_type.split("/")
    if len(parts) != 3 or not all(parts):
        raise WireError(f"not a ROS 2 type name (pkg/msg/Name): {ros_type!r}")
    package, kind, name = parts
    return f"{package}::{kind}::dds_::{name}_"


def check_domain(domain: int) -> int:
    if not 0 <= domain <= MAX_DOMAIN:
        raise WireError(f"ROS domain {domain} is not in 0 … {MAX_DOMAIN}")
    return domain


def topic_key(domain: int, topic: str, ros_type: str, type_hash: str) -> str:
    """The key expression a topic's samples are put on."""
    name = topic.strip("/")
    if not name or "//" in name or any(c in name for c in "*$?#"):
        raise WireError(f"not a ROS 2 topic name: {topic!r}")
    return f"{check_domain(domain)}/{name}/{dds_type_name(ros_type)}/{type_hash}"


@dataclass(frozen=True, kw_only=True)
class Qos:
    """The QoS a token announces. reliability 1 reliable, 2 best effort; durability 1 transient
    local, 2 volatile; history 1 keep last, 2 keep all (rmw's enum values)."""

    reliability: int = 1
    durability: int = 2
    history: int = 1
    depth: int = 10


# What rmw_zenoh leaves out of a token's QoS because it is its own default (qos.cpp); a
# subscriber reads an empty field as that default. Volatile, as the tokens of rmw_zenoh's
# Zenoh 1.x releases show it (a default publisher announces ``::,10:,:,:,,``, a latched
# /tf_static ``:1:,1:,:,:,,``); the 2024 sources read had transient local. Deadline, lifespan and liveliness
# are always the defaults here (infinite, infinite, automatic), so their fields stay empty.
RMW_ZENOH_DEFAULT_QOS = Qos(reliability=1, durability=2, history=1, depth=42)


def qos_chunk(qos: Qos, default: Qos = RMW_ZENOH_DEFAULT_QOS) -> str:
    """rmw_zenoh's qos_to_keyexpr: ``reliability:durability:history,depth:deadline s,ns:lifespan s,ns:
    liveliness,lease s,lease ns``, each field empty where it equals the default."""
    def field(value: int, base: int) -> str:
        return "" if value == base else str(value)
    return (f"{field(qos.reliability, default.reliability)}:{field(qos.durability, default.durability)}:"
            f"{field(qos.history, default.history)},{field(qos.depth, default.depth)}:,:,:,,")


@dataclass(frozen=True, kw_only=True)
class Node:
    """A ROS 2 node as rmw_zenoh announces it: its session's zid, its id in that session."""

    domain: int
    zid: str
    node_id: int
    name: str
    namespace: str = "/"
    enclave: str = "/"

    def _head(self, entity_id: int, kind: str) -> str:
        return (f"{ADMIN_SPACE}/{check_domain(self.domain)}/{self.zid}/{self.node_id}/{entity_id}/{kind}/"
                f"{mangle(self.enclave)}/{mangle(self.namespace)}/{mangle(self.name)}")

    def token(self) -> str:
        """The node's own token (its entity id is its node id, as rmw_zenoh's NodeData makes it)."""
        return self._head(self.node_id, NODE)

    def endpoint_token(self, kind: str, entity_id: int, topic: str, ros_type: str, type_hash: str,
                       qos: Qos = Qos()) -> str:
        """A publisher's (MP) or subscription's (MS) token."""
        if kind not in (PUBLISHER, SUBSCRIPTION):
            raise WireError(f"not a publisher or subscription: {kind!r}")
        return (f"{self._head(entity_id, kind)}/{mangle(topic)}/{dds_type_name(ros_type)}/{type_hash}/"
                f"{qos_chunk(qos)}")


def gid_of(token: str) -> bytes:
    """A 16-byte GID for the entity of this token. rmw_zenoh hashes the token with XXH3-128;
    the GID only has to be unique and stable per entity, so a 16-byte BLAKE2b of the same
    string serves (the standard library has it) and a subscriber treats it as opaque."""
    return hashlib.blake2b(token.encode(), digest_size=GID_SIZE).digest()


@dataclass(frozen=True, kw_only=True)
class Attachment:
    """A sample's attachment: sequence number (from 1), source timestamp (ns), GID."""

    sequence: int
    stamp_ns: int
    gid: bytes

    def pack(self) -> bytes:
        if len(self.gid) != GID_SIZE:
            raise WireError(f"a GID is {GID_SIZE} bytes, not {len(self.gid)}")
        return _ATTACHMENT.pack(self.sequence, self.stamp_ns, GID_SIZE, self.gid)

    @classmethod
    def unpack(cls, data: bytes) -> Attachment:
        if len(data) != ATTACHMENT_SIZE:
            raise WireError(f"an attachment is {ATTACHMENT_SIZE} bytes, not {len(data)}")
        sequence, stamp_ns, size, gid = _ATTACHMENT.unpack(data)
        if size != GID_SIZE:
            raise WireError(f"the GID's length byte is {size}, not {GID_SIZE}")
        return cls(sequence=sequence, stamp_ns=stamp_ns, gid=gid)


class Publisher:
    """One ROS 2 publisher's key, token and attachments (numbering its samples from 1)."""

    def __init__(self, node: Node, entity_id: int, topic: str, ros_type: str, type_hash: str,
                 qos: Qos = Qos()) -> None:
        self.topic = topic
        self.ros_type = ros_type
        self.key = topic_key(node.domain, topic, ros_type, type_hash)
        self.token = node.endpoint_token(PUBLISHER, entity_id, topic, ros_type, type_hash, qos)
        self.gid = gid_of(self.token)
        self.sequence = 0

    def attachment(self, stamp_ns: int) -> bytes:
        self.sequence += 1
        return Attachment(sequence=self.sequence, stamp_ns=stamp_ns, gid=self.gid).pack()
