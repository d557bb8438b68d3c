"""Statistics of a node and the end of the run, both on ``/pcac/stats`` (JSON), and the final
flush: a node publishes its statistics, then waits until its subscribers have everything."""
from __future__ import annotations

import json
import time

import numpy as np
from rclpy.node import Node
from std_msgs.msg import String

from pcac_ros.graph import timing

#: the plant's ``event`` values that end the run for the other nodes
END_EVENTS = ("end", "abort", "stopped")


def percentiles_ms(seconds) -> dict:
    a = np.asarray(seconds, dtype=float) * 1e3
    if a.size == 0:
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(np.max(a))}


def publish_stats(node: Node, publisher, stats: dict) -> None:
    stats = {"node": node.get_name(), **stats}
    node.get_logger().info("statistics: " + json.dumps(stats))
    publisher.publish(String(data=json.dumps(stats)))


def plant_end_event(msg: String):
    """The plant's end-of-run announcement on ``/pcac/stats`` ('end'/'abort'/'stopped'), or None."""
    try:
        info = json.loads(msg.data)
    except ValueError:
        return None
    if isinstance(info, dict) and info.get("node") == "plant_sim" and \
            info.get("event") in END_EVENTS:
        return info["event"]
    return None


def flush_publishers(*publishers, timeout_s: float = timing.FINAL_FLUSH_S,
                     node: Node | None = None) -> bool:
    """Wait, bounded by ``timeout_s`` in all, until every subscriber acknowledged what was
    published (reliable QoS). A reader that died keeps counting as matched until its
    participant's lease expires, so the bound matters. True if everything was acknowledged;
    otherwise ``node`` (if given) logs a warning naming the topics."""
    from rclpy.duration import Duration
    end = time.monotonic() + timeout_s
    pending = []
    for pub in publishers:
        left = max(0.0, end - time.monotonic())
        if not pub.wait_for_all_acked(Duration(seconds=left)):
            pending.append(pub.topic_name)
    if pending and node is not None:
        node.get_logger().warning(f"not acknowledged by every subscriber within {timeout_s:g} s: "
                                  + ", ".join(pending))
    return not pending
