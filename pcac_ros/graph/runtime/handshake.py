"""The start handshake: each node announces on ``/pcac/ready`` how far its endpoints are matched.

DDS matches a writer and a reader separately on each side; a message published before the
*reader's* side has matched the writer is lost for a volatile reader, and the writer cannot see
that. So the plant starts only when every peer reports both sides matched (docs/graph.md,
"Start and stop").

The announcements go to the node's namespace (``/pcac/ready`` in the root namespace,
``/robot1/pcac/ready`` with ``-r __ns:=/robot1``), and their keys are resolved topic names
(``pub:/robot1/pcac/w``), so graphs in different namespaces of one domain never mix.
"""
from __future__ import annotations

import json

from rclpy.node import Node
from std_msgs.msg import String

from pcac_ros.core import interfaces, record
from pcac_ros.graph.qos import LATCHED_QOS, for_topic

#: readiness announcements of the nodes before a run (std_msgs/String JSON, not recorded);
#: created with :func:`ready_topic` so that the node's namespace moves it
READY_TOPIC = interfaces.READY
#: transient-local: the plant gets every node's latest announcement whenever it matches
READY_QOS = for_topic(interfaces.READY)


def ready_topic() -> str:
    """The name a node creates its ``/pcac/ready`` endpoint with (relative: namespaced)."""
    return interfaces.node_relative(READY_TOPIC)


class ReadyAnnouncer:
    """Publishes ``{"node", "role", "section", "matched": {"pub:<topic>": n, "sub:<topic>":
    n}, ...}`` (its writers' matched subscriptions, its readers' matched publishers, keyed by
    their resolved names) whenever it changes. ``section``: the node's scenario section (its
    name before any remapping); ``extra``: a callable returning more keys (the recorder's
    ``sections``: whose scenario sections it has)."""

    def __init__(self, node: Node, role: str, publishers=(), subscriptions=(), *,
                 section: str = "", extra=None):
        self.node, self.role, self.section, self.extra = node, role, section, extra
        self.pub = node.create_publisher(String, ready_topic(), READY_QOS)
        self.counters = {}
        for pub in publishers:
            self.counters[f"pub:{pub.topic_name}"] = pub.get_subscription_count
        for sub in subscriptions:
            self.counters[f"sub:{sub.topic_name}"] = sub.get_publisher_count
        self.last = None

    def poll(self) -> None:
        state = {"matched": {k: int(f()) for k, f in self.counters.items()},
                 **(self.extra() if self.extra is not None else {})}
        if state != self.last:
            self.last = state
            self.pub.publish(String(data=json.dumps(
                {"node": self.node.get_name(), "role": self.role, "section": self.section,
                 **state})))


class SectionPublisher:
    """Publishes the node's scenario section (:func:`pcac_ros.core.record.section_message`:
    the parameters it declared, validated, derived defaults resolved) on ``pcac/scenario``,
    latched, so the recorder writes the run's scenario from its owners."""

    def __init__(self, node: Node, section: str, params: dict):
        self.pub = node.create_publisher(String, interfaces.node_relative(interfaces.SCENARIO),
                                         LATCHED_QOS)
        self.text = record.section_message(section, node.get_namespace(), params)

    def publish(self) -> None:
        self.pub.publish(String(data=self.text))
