"""One zenoh session's part of a ROS 2 graph, as rmw_zenoh announces it (tools/ros2/rmw.py).

Nodes, publishers and subscriptions each hold their liveliness token for as
long as the session lives; node and entity ids come from one counter per
session, as rmw_zenoh numbers them. The bridge (a node per simulated robot)
and `swarm robot --ros2` (one node) both build their graph here.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import zenoh

from swarm.tools.ros2 import cdr
from swarm.tools.ros2.rmw import ATTACHMENT_SIZE, SUBSCRIPTION, Attachment, Node, Publisher, Qos, WireError, topic_key

# rmw's default QoS, one instance (Qos is frozen) rather than a call in a parameter default
DEFAULT_QOS = Qos()


class Graph:
    """Declares ROS 2 entities on a session and puts samples with rmw_zenoh's attachment."""

    def __init__(self, session: zenoh.Session, domain: int) -> None:
        self.session = session
        self.domain = domain
        self.zid = str(session.info.zid())
        self._next_id = 0
        self._tokens: list[zenoh.LivelinessToken] = []
        self._publishers: dict[str, zenoh.Publisher] = {}

    def _entity_id(self) -> int:
        self._next_id += 1
        return self._next_id

    def hold(self, token: zenoh.LivelinessToken) -> None:
        """Keep a token (of any key) as long as the graph's entities."""
        self._tokens.append(token)

    def node(self, name: str, namespace: str = "/") -> Node:
        node = Node(domain=self.domain, zid=self.zid, node_id=self._entity_id(), name=name, namespace=namespace)
        self.hold(self.session.liveliness().declare_token(node.token()))
        return node

    def publisher(self, node: Node, topic: str, ros_type: str, qos: Qos = DEFAULT_QOS) -> Publisher:
        pub = Publisher(node, self._entity_id(), topic, ros_type, cdr.type_hash(ros_type), qos)
        self._publishers[pub.key] = self.session.declare_publisher(
            pub.key, congestion_control=zenoh.CongestionControl.DROP, reliability=zenoh.Reliability.RELIABLE)
        self.hold(self.session.liveliness().declare_token(pub.token))
        return pub

    def subscription(self, node: Node, topic: str, ros_type: str, callback: Callable[[zenoh.Sample], None],
                     qos: Qos = DEFAULT_QOS) -> str:
        """A ROS 2 subscription: rmw_zenoh's MS token and a subscriber on the topic's key (returned)."""
        type_hash = cdr.type_hash(ros_type)
        key = topic_key(node.domain, topic, ros_type, type_hash)
        self.session.declare_subscriber(key, callback)
        self.hold(self.session.liveliness().declare_token(
            node.endpoint_token(SUBSCRIPTION, self._entity_id(), topic, ros_type, type_hash, qos)))
        return key

    def put(self, pub: Publisher, payload: bytes) -> None:
        self._publishers[pub.key].put(payload, attachment=pub.attachment(time.time_ns()))


def attached(sample: zenoh.Sample) -> bool:
    """Whether a sample carries rmw_zenoh's attachment (its subscribers drop one that does not)."""
    attachment = sample.attachment
    if attachment is None or len(attachment) != ATTACHMENT_SIZE:
        return False
    try:
        Attachment.unpack(attachment.to_bytes())
    except WireError:
        return False
    return True
