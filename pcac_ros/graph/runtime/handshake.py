"""The start handshake: each node announces on ``/pcac/ready`` how far its endpoints are matched.

DDS matches a writer and a reader separately on each side; a message published before the
*reader's* side has matched the writer is lost for a volatile reader, and the writer cannot see
that. So the plant starts only when every peer reports both sides matched (docs/graph.md,
"Start and stop").
"""
from __future__ import annotations

import json

from rclpy.node import Node
from std_msgs.msg import String

from pcac_ros.core import interfaces
from pcac_ros.graph.qos import for_topic

#: readiness announcements of the nodes before a run (std_msgs/String JSON, not recorded)
READY_TOPIC = interfaces.READY
#: transient-local: the plant gets every node's latest announcement whenever it matches
READY_QOS = for_topic(interfaces.READY)


class ReadyAnnouncer:
    """Publishes ``{"node", "role", "matched": {"pub:<topic>": n, "sub:<topic>": n}}`` (its
    writers' matched subscriptions, its readers' matched publishers) whenever a count changes."""

    def __init__(self, node: Node, role: str, publishers=(), subscriptions=()):
        self.node, self.role = node, role
        self.pub = node.create_publisher(String, READY_TOPIC, READY_QOS)
        self.counters = {}
        for pub in publishers:
            self.counters[f"pub:{pub.topic_name}"] = pub.get_subscription_count
        for sub in subscriptions:
            self.counters[f"sub:{sub.topic_name}"] = sub.get_publisher_count
        self.last = None

    def poll(self) -> None:
        counts = {k: int(f()) for k, f in self.counters.items()}
        if counts != self.last:
            self.last = counts
            self.pub.publish(String(data=json.dumps(
                {"node": self.node.get_name(), "role": self.role, "matched": counts})))
