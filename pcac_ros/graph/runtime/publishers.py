"""Who published on a recorded topic, with which QoS: the recorder's ledger of publishers.

A topic's channel is written with its first message, and a message can be taken after its
publisher has left the graph (the nodes publish their final statistics and exit while the
recorder is still behind); asked only then, the graph has no publisher and the channel would get
the recorder's own QoS and no node name. So every publisher seen is remembered: GID -> (node
name, QoS in rosbag2's spelling), for the channel's ``offered_qos_profiles`` and for the node
name of a statistics message.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from rclpy.qos import QoSProfile

from pcac_ros.offline.bag import qos_profile, qos_profiles_yaml

#: the node name rmw reports for a writer whose node is not known (yet)
NODE_NAME_UNKNOWN = "_NODE_NAME_UNKNOWN_"
_INFINITE_NS = 9223372036854775807


def _duration_ns(d: Any) -> int | None:
    """rclpy Duration -> ns, None for 'infinite' (or unspecified, which DDS treats so)."""
    try:
        ns = int(d.nanoseconds)
    except AttributeError:
        return None
    if ns <= 0 or ns >= _INFINITE_NS or ns >= 0x7FFFFFFF * 1_000_000_000:
        return None
    return ns


def qos_to_dict(q: QoSProfile) -> dict[str, Any]:
    """rclpy QoSProfile -> :func:`pcac_ros.offline.bag.qos_profile` dict (rosbag2 spelling)."""
    def name(policy: Any) -> str:
        return getattr(policy, "name", str(policy)).lower()
    return qos_profile(
        history=name(q.history), depth=int(q.depth), reliability=name(q.reliability),
        durability=name(q.durability), deadline_ns=_duration_ns(q.deadline),
        lifespan_ns=_duration_ns(q.lifespan), liveliness=name(q.liveliness),
        liveliness_lease_duration_ns=_duration_ns(q.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))


class PublisherLedger:
    """Every publisher seen per topic of ``subscriptions``: GID -> (node name or "", QoS).

    Parameters
    ----------
    subscriptions : mapping
        Resolved topic -> subscription (``get_publisher_count()``); read at each lookup, so
        topics added later are covered.
    publishers_info : callable
        ``Node.get_publishers_info_by_topic``.
    fallback_qos : QoSProfile
        The profile of a channel whose publishers were never seen.
    """

    def __init__(self, subscriptions: Mapping[str, Any],
                 publishers_info: Callable[[str], list], fallback_qos: QoSProfile):
        self.subscriptions = subscriptions
        self.publishers_info = publishers_info
        self.fallback_qos = fallback_qos
        self.seen: dict[str, dict[bytes, tuple[str, dict]]] = {}
        #: per topic, at the last lookup: (matched count, publishers found with a name)
        self._counts: dict[str, tuple[int, int]] = {}

    def note(self) -> None:
        """Look the graph up for every topic whose publishers may have changed: until a
        lookup has found, with their node names, as many publishers as the subscription has
        matched (discovery can list a writer before its node's name is known), and again
        whenever that matched count changes."""
        for topic, sub in self.subscriptions.items():
            try:
                count = sub.get_publisher_count()
                last = self._counts.get(topic)
                if last is not None and last[0] == count and last[1] >= count:
                    continue
                known = self.seen.setdefault(topic, {})
                named = 0
                for info in self.publishers_info(topic):
                    gid = bytes(info.endpoint_gid)
                    name = info.node_name if info.node_name != NODE_NAME_UNKNOWN else ""
                    if name or gid not in known:      # never forget a name once learned
                        known[gid] = (name, qos_to_dict(info.qos_profile))
                    named += bool(name)
                self._counts[topic] = (count, named)
            except Exception:  # noqa: BLE001 - metadata only: never stop recording for it
                pass

    def _refresh(self, topic: str) -> None:
        self._counts.pop(topic, None)          # look the graph up now
        self.note()

    def offered_qos(self, topic: str) -> str:
        """The channel metadata ``offered_qos_profiles`` (YAML) of ``topic``."""
        self._refresh(topic)
        profiles = [qos for _node, qos in self.seen.get(topic, {}).values()]
        return qos_profiles_yaml(profiles or [qos_to_dict(self.fallback_qos)])

    def node_of(self, topic: str, info: Mapping[str, Any]) -> str:
        """Name of the node whose publisher sent a message (from its GID), or ''."""
        gid = (info.get("publisher_gid") or {}).get("data")
        for attempt in range(2):          # the remembered publishers, then the graph now
            known = self.seen.get(topic, {})
            if not gid:
                # rclpy of Jazzy gives no publisher_gid: the node is known when the topic has
                # had a single named publisher
                names = {name for name, _qos in known.values() if name}
                if len(names) == 1:
                    return names.pop()
            else:
                key = bytes(gid)
                for ep_gid, (node_name, _qos) in known.items():
                    if ep_gid[:len(key)] == key[:len(ep_gid)] and node_name:
                        return node_name
            if attempt == 0:
                self._refresh(topic)
        return ""
