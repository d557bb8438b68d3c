"""rclpy QoS profiles made from :class:`pcac_ros.core.interfaces.QosSpec` (the one definition).

Imports rclpy: import it after the ROS environment policy is applied (the runtime package does
that for the nodes, the launcher before its own participant).
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pcac_ros.core import interfaces
from pcac_ros.core.interfaces import QosSpec


def profile(spec: QosSpec) -> QoSProfile:
    """The rclpy profile of ``spec`` (rosbag2 spelling: ``keep_all``, ``transient_local``)."""
    return QoSProfile(history=HistoryPolicy[spec.history.upper()], depth=spec.depth,
                      reliability=ReliabilityPolicy[spec.reliability.upper()],
                      durability=DurabilityPolicy[spec.durability.upper()])


#: y, u, w, y_intersample, /clock: lose nothing (docs/graph.md, "QoS")
DATA_QOS = profile(interfaces.DATA_QOS)
#: /pcac/stats, /pcac/ready, /pcac/progress: a late subscriber still gets the last messages
LATCHED_QOS = profile(interfaces.LATCHED_QOS)
#: what the recorder subscribes with
RECORD_QOS = profile(interfaces.RECORD_QOS)


def for_topic(topic: str) -> QoSProfile:
    """The profile the publisher of a default topic offers (:data:`interfaces.TOPIC_QOS`)."""
    return profile(interfaces.TOPIC_QOS[topic])
