"""Statistics of a node and the end of the run, both on ``/pcac/stats`` (JSON), and the final
flush: a node publishes its statistics, then waits until its subscribers have everything;
after that, a late stop signal no longer changes how the process exits."""
from __future__ import annotations

import json
import signal
import time
from collections.abc import Callable

import numpy as np
from rclpy.node import Node
from std_msgs.msg import String

from pcac_ros.graph import timing
from pcac_ros.graph.runtime.signals import stop_requested, stop_signal_name

#: the plant's ``event`` values that end the run for the other nodes
END_EVENTS = ("end", "abort", "stopped")
#: the node whose statistics carry the run's end
PLANT_NODE = "plant_sim"


def percentiles_ms(seconds) -> dict:
    a = np.asarray(seconds, dtype=float) * 1e3
    if a.size == 0:
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(np.max(a))}


_cpu_when_built: float | None = None    # user + system CPU seconds once the node was built


def mark_node_built() -> None:
    """Note the CPU time the process has used by now (imports, rclpy init, the node's design
    and warm-up), so its statistics can tell the run's share (:func:`process_usage`)."""
    import resource
    global _cpu_when_built
    usage = resource.getrusage(resource.RUSAGE_SELF)
    _cpu_when_built = usage.ru_utime + usage.ru_stime


def process_usage() -> dict:
    """The process's CPU time so far (user, system), the part since the node was built (its
    run: ``bench/graph_bench.py`` divides it by the samples) and its peak resident memory."""
    import resource
    usage = resource.getrusage(resource.RUSAGE_SELF)
    out = {"cpu_user_s": round(usage.ru_utime, 3), "cpu_system_s": round(usage.ru_stime, 3)}
    if _cpu_when_built is not None:
        out["cpu_since_built_s"] = round(usage.ru_utime + usage.ru_stime - _cpu_when_built, 3)
    out["max_rss_mib"] = round(usage.ru_maxrss / 1024, 1)                  # Linux: KiB
    return out


def publish_stats(node: Node, publisher, stats: dict) -> None:
    stats = {"node": node.get_name(), **stats, **process_usage()}
    node.get_logger().info("statistics: " + json.dumps(stats))
    publisher.publish(String(data=json.dumps(stats)))


def plant_end_event(msg: String):
    """The plant's end-of-run announcement on ``/pcac/stats`` ('end'/'abort'/'stopped'), or None."""
    return end_event(msg.data)


def end_event(text: str) -> str | None:
    """:func:`plant_end_event` of a statistics message's text."""
    try:
        info = json.loads(text)
    except ValueError:
        return None
    if isinstance(info, dict) and info.get("node") == PLANT_NODE and \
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


def publish_final(node: Node, stats_publisher, stats: dict, publishers,
                  plant_event: str | None) -> None:
    """A node's last act: its statistics (``event: stopped`` with the signal, if one stopped
    it), then the flush of those and of ``publishers`` -- bounded short after the plant's abort
    or a stop, when a reader may be dead (it counts as matched until its lease expires)."""
    if stop_requested():
        stats = {**stats, "event": "stopped", "signal": stop_signal_name()}
    publish_stats(node, stats_publisher, stats)
    short = plant_event == "abort" or stop_requested()
    flush_publishers(stats_publisher, *publishers,
                     timeout_s=timing.PEER_ABORT_FLUSH_S if short else timing.FINAL_FLUSH_S,
                     node=node)


def ignore_late_stops(code: int) -> int:
    """Ignore SIGINT/SIGTERM/SIGHUP from now on and return ``code``: a node whose run is over
    (its statistics out, the bag closed) that is asked to stop while it exits -- the launcher
    stops what is still running at the end -- must exit with its code. Python restores the
    default action of a signal with a Python handler while the interpreter shuts down, so such
    a signal would otherwise kill it (exit -2)."""
    from pcac_ros.graph.runtime.signals import STOP_SIGNALS
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    return code


class StatisticsLog:
    """The statistics messages a recorder took: each node's last, and the plant's end of the
    run (``event``); what the end of a recording waits for, and its ``pcac_ros.stats`` record.
    """

    def __init__(self):
        #: (json text, publishing node name or "", the lookup of that name)
        self.texts: list[tuple[str, str, Callable[[], str]]] = []
        self.nodes: set[str] = set()             # nodes whose statistics were taken
        self.end_event: str | None = None        # the plant's end of the run

    def add(self, text: str, publisher_node: Callable[[], str]) -> None:
        """One statistics message. ``publisher_node``: looks up its publisher's node name ("" while
        discovery has not told it), now and, if it was not known yet, again when the record is
        written (the name can arrive after the message)."""
        name = publisher_node()
        self.texts.append((text, name, publisher_node))
        node = self._node_of(text) or name
        if node:
            self.nodes.add(node)
        if self.end_event is None:
            self.end_event = end_event(text)

    @staticmethod
    def _node_of(text: str) -> str:
        try:
            obj = json.loads(text)
        except ValueError:
            return ""
        return str(obj["node"]) if isinstance(obj, dict) and obj.get("node") else ""

    def awaited(self, publishers: set[str]) -> list[str]:
        """The nodes among ``publishers`` (of a statistics topic) that have not reported."""
        return [f"the statistics of {n}" for n in sorted(publishers - self.nodes)]

    def record(self) -> dict[str, str]:
        """Node -> its last statistics JSON (unnamed ones by their order)."""
        out: dict[str, str] = {}
        for i, (text, name, publisher_node) in enumerate(self.texts):
            node = self._node_of(text) or name or publisher_node()
            out[node or f"stats_{i}"] = text
        return out
