"""``recorder``: record a run's topics into a crash-safe MCAP bag (no rosbag2 needed).

Subscribes to the run's topics with ``raw=True`` (the serialized CDR bytes are written as
they came off the wire, never decoded/re-encoded) and writes them through
:class:`pcac_ros.offline.bag.BagWriter`.

Run::

    python -m pcac_ros.graph.nodes.recorder --ros-args -p bag_path:=bags/run.mcap \\
        [--params-file config/pcac_ts0.1.yaml]

Parameters (all read-only; every other parameter of the params file is accepted too and
stored, with these, in the ``pcac_ros.scenario`` metadata record at open):

``bag_path`` (string, required)
    output ``.mcap`` file.
``topics`` (string array, default the DESIGN.md topics)
    topics to record; an entry may be ``name:pkg/msg/Type`` to give the type explicitly,
    otherwise :func:`pcac_ros.offline.schemas.type_for_topic` guesses it (``clock`` -> Clock,
    ``stats`` -> String, else Float64). Remapping (``-r``) applies as usual.
``clock_mode`` (string, default ``lockstep``)
    with ``lockstep`` the node uses sim time (``use_sim_time`` is set True), so log times are
    the plant's ``/clock`` (0 until the first ``/clock`` arrives).
``flush_interval_s`` (double, default 0.5)
    end chunk + fsync at least this often: a SIGKILL loses at most this much.
``drain_s`` (double, default 1.0)
    on SIGINT/SIGTERM keep receiving (to catch the other nodes' final ``stats``) until no
    message arrived for 0.3 s or ``drain_s`` elapsed, then finalize; a second signal
    finalizes at once.
``scenario_file`` (string, default '')
    if set, the YAML file is also stored (record ``pcac_ros.scenario_file``) and its
    parameters of every section are merged into ``pcac_ros.scenario``.

QoS: reliable, KEEP_ALL, volatile (nothing is dropped on the subscriber side; note that a
publisher with KEEP_LAST history can still overwrite samples the recorder has not
acknowledged yet, so fine-grid publishers should use KEEP_ALL or a deep history). A publisher
offering best-effort cannot match a reliable subscription: the recorder logs a warning
naming the topic. Each channel's ``offered_qos_profiles`` are the QoS of every publisher
discovered on the topic during the recording, also those gone by the time their first message
is written (like rosbag2's), falling back to the recorder's own profile.

Runs on the nodes' runtime (:mod:`pcac_ros.graph.runtime`): SIGINT, SIGTERM and SIGHUP set the
stop flag, the node drains, writes the ``pcac_ros.stats`` metadata record and the MCAP summary
(before the bounded teardown, so never cut short), and exits 0; a missing ``bag_path`` or a
malformed ROS argument exits 2 with one line.
"""
from __future__ import annotations

import heapq
import importlib
import json
import os
import struct
import sys
import time
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from pcac_ros.core import interfaces
from pcac_ros.core.interfaces import SCENARIO_FILE_METADATA
from pcac_ros.graph import timing
from pcac_ros.graph.qos import RECORD_QOS
from pcac_ros.graph.runtime.handshake import ReadyAnnouncer
from pcac_ros.graph.runtime.loop import LoopNode
from pcac_ros.graph.runtime.parameters import ParameterError
from pcac_ros.graph.runtime.run import run_node
from pcac_ros.graph.runtime.signals import stop_count, stop_requested
from pcac_ros.offline import schemas as T
from pcac_ros.offline.bag import (RECORDING_METADATA, STATS_METADATA, BagWriter, qos_profile,
                                  qos_profiles_yaml)

NODE_NAME = "recorder"
READY_TEXT = "recorder ready"

_INFINITE_NS = 9223372036854775807
#: sleep between takes while data keeps coming (``PCAC_ROS_RECORDER_BATCH_S``, 0: never)
BATCH_S = float(os.environ.get("PCAC_ROS_RECORDER_BATCH_S", str(timing.RECORDER_BATCH_S)))
#: the node name rmw reports for a writer whose node is not known (yet)
_NODE_NAME_UNKNOWN = "_NODE_NAME_UNKNOWN_"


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


def _clock_ns(data: bytes, default: int) -> int:
    """Time (ns) of a serialized rosgraph_msgs/Clock (CDR, either endianness)."""
    if len(data) < 12:
        return default
    sec, nsec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


def _msg_class(type_name: str) -> Any:
    module, cls = T.python_class_path(type_name)
    return getattr(importlib.import_module(module), cls)


def _flatten_params(doc: Any) -> dict[str, Any]:
    """All ``ros__parameters`` of a ROS 2 params YAML document, nested keys joined by '.'."""
    out: dict[str, Any] = {}

    def walk(prefix: str, d: Any) -> None:
        if isinstance(d, dict):
            for k, v in d.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            out[prefix] = d

    def find(d: Any) -> None:
        if isinstance(d, dict):
            for k, v in d.items():
                if k == "ros__parameters":
                    walk("", v)
                else:
                    find(v)
    find(doc)
    return out


class Recorder(LoopNode):
    """Records raw messages of the configured topics into one MCAP file."""

    node_name = NODE_NAME
    #: an error while finalizing or tearing down is a failed recording: exit 1
    shutdown_errors_fail = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # every parameter of the params file is kept (stored in the bag); an empty list in the
        # file has no ROS type (NOT_SET) and cannot be declared: it is the schema's default
        for name, given in self._parameter_overrides.items():   # noqa: SLF001
            if given.type_ != given.Type.NOT_SET and not self.has_parameter(name):
                self.declare_parameter(name, given.value)
        self._bag_closing = False
        self.bag_path = str(self._param(
            "bag_path", "", "Output MCAP file (required, non-empty)."))
        topics = self._param("topics", list(interfaces.DEFAULT_TOPICS),
                             'Topics to record ("name" or "name:pkg/msg/Type").')
        if isinstance(topics, str):  # tolerate a single string / comma separated list
            topics = [t.strip() for t in topics.split(",") if t.strip()]
        self.clock_mode = str(self._param(
            "clock_mode", "lockstep", "lockstep: sim time from /clock; else wall time."))
        self.flush_interval_s = float(self._param(
            "flush_interval_s", 0.5, "Max seconds between chunk end + fsync."))
        self.drain_s = float(self._param(
            "drain_s", 1.0, "Max seconds to keep receiving after a stop request."))
        scenario_file = str(self._param(
            "scenario_file", "", "Optional scenario YAML to store in the bag."))
        if not self.bag_path:
            raise ParameterError("parameter bag_path is required "
                                 "(e.g. -p bag_path:=bags/run.mcap)")
        if self.clock_mode == "lockstep":
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])

        metadata: dict[str, Any] = {}
        file_md: dict[str, str] | None = None
        if scenario_file:
            metadata, file_md = self._load_scenario_file(scenario_file)
        metadata.update(self._all_parameters())
        self.writer = BagWriter(self.bag_path, metadata, flush_interval_s=self.flush_interval_s)
        self.writer.add_metadata(RECORDING_METADATA, {
            "node": self.get_fully_qualified_name(),
            "start_wall_time_ns": time.time_ns(),
            "clock_mode": self.clock_mode,
            "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", ""),
            "ros_automatic_discovery_range": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", ""),
            "rmw_implementation": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
            "topics": list(topics),
        })
        if file_md is not None:
            self.writer.add_metadata(SCENARIO_FILE_METADATA, file_md)

        self._stats_texts: list[tuple[str, str]] = []  # (json text, publishing node name)
        self._lost: dict[str, int] = {}
        self._subs: dict[str, Any] = {}          # resolved topic -> subscription
        self._types: dict[str, str] = {}
        self._clock_topic: str | None = None     # resolved name of the Clock topic
        self._stats_topics: set[str] = set()     # resolved names of String */stats topics
        self._sim_now = 0
        self._registered: set[str] = set()       # topics with a channel in the bag
        #: every publisher seen per topic: GID -> (node name or "", QoS dict); note_publishers
        self._seen_publishers: dict[str, dict[bytes, Any]] = {}
        #: per topic, at the last graph lookup: (matched count, publishers found with a name)
        self._seen_counts: dict[str, tuple[int, int]] = {}
        self._started = time.monotonic()
        self.last_message_wall = time.monotonic()
        try:
            for spec in topics:
                name, type_name = T.parse_topic_spec(spec)
                self._subscribe(name, type_name)
            self.open_inbox()
        except Exception:
            self.writer.close()
            raise
        # lockstep: log time = the latest /clock the recorder itself received (what sim time
        # is; exact even when the executor is not spun between messages)
        self._sim_from_clock = self.clock_mode == "lockstep" and self._clock_topic is not None
        # start handshake: tell the plant which recorded topics have matched publishers
        self.announcer = ReadyAnnouncer(self, "recorder", (), list(self._subs.values()))
        self.announcer.poll()
        self.get_logger().info(
            f"{READY_TEXT}: recording {', '.join(self._subs)} to {self.bag_path} "
            f"(clock_mode={self.clock_mode})")

    # --- parameters ---------------------------------------------------------------------
    def _param(self, name: str, default: Any, description: str) -> Any:
        """Declare (or adopt the auto-declared override of) a read-only parameter."""
        desc = ParameterDescriptor(description=description, read_only=True)
        if self.has_parameter(name):  # came from the command line / params file
            param = self.get_parameter(name)
            desc.type = param.type_.value
            try:
                self.set_descriptor(name, desc)
            except Exception:  # noqa: BLE001 - descriptor is documentation only
                pass
            return param.value
        return self.declare_parameter(name, default, desc).value

    def _all_parameters(self) -> dict[str, Any]:
        names = self.list_parameters([], 0).names
        return {p.name: p.value for p in self.get_parameters(names)}

    def _load_scenario_file(self, path: str) -> tuple[dict[str, Any], dict[str, str] | None]:
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except OSError as e:
            self.get_logger().warning(f"scenario_file {path}: {e}")
            return {}, None
        flat: dict[str, Any] = {}
        try:
            import yaml
            flat = _flatten_params(yaml.safe_load(text))
        except Exception as e:  # noqa: BLE001
            self.get_logger().warning(f"scenario_file {path}: cannot parse YAML: {e}")
        return flat, {"path": os.path.abspath(path), "yaml": text}

    # --- subscriptions ------------------------------------------------------------------
    def _subscribe(self, topic: str, type_name: str) -> None:
        from rclpy.event_handler import SubscriptionEventCallbacks
        holder: dict[str, str] = {}

        def on_incompatible(info: Any, t: str = topic) -> None:
            self.get_logger().warning(
                f"incompatible QoS on {t} (policy {info.last_policy_kind}): the recorder "
                f"requests reliable; messages of that publisher are NOT recorded")

        def on_lost(info: Any, t: str = topic) -> None:
            self._lost[t] = int(info.total_count)

        callbacks = SubscriptionEventCallbacks(incompatible_qos=on_incompatible,
                                               message_lost=on_lost)
        index = self.subscribe(_msg_class(type_name), topic,
                               lambda data, info: self._on_message(holder["name"], data, info),
                               RECORD_QOS, raw=True, event_callbacks=callbacks)
        sub = self.subscription(index)
        name = holder["name"] = sub.topic_name  # resolved (remapped, expanded) name
        self._subs[name] = sub
        self._types[name] = type_name
        if type_name == interfaces.CLOCK_TYPE and self._clock_topic is None:
            self._clock_topic = name
        if type_name == interfaces.STRING and name.rstrip("/").rsplit("/", 1)[-1] == "stats":
            self._stats_topics.add(name)

    def note_publishers(self) -> None:
        """Remember every publisher seen on a recorded topic (GID -> node name, QoS).

        Why: a topic's channel is written with its first message, and a message can be taken
        after its publisher has left the graph (the nodes publish their final statistics and
        exit while the recorder is still behind); asked only then, the graph has no publisher
        and the channel would get the recorder's own QoS and no node name. The graph is looked
        up again until a lookup has found, with their node names, as many publishers as the
        subscription has matched (discovery can list a writer before its node's name is known:
        ``_NODE_NAME_UNKNOWN_``), and again whenever that matched count changes."""
        for topic, sub in self._subs.items():
            try:
                count = sub.get_publisher_count()
                last = self._seen_counts.get(topic)
                if last is not None and last[0] == count and last[1] >= count:
                    continue
                known = self._seen_publishers.setdefault(topic, {})
                named = 0
                for info in self.get_publishers_info_by_topic(topic):
                    gid = bytes(info.endpoint_gid)
                    name = info.node_name if info.node_name != _NODE_NAME_UNKNOWN else ""
                    if name or gid not in known:      # never forget a name once learned
                        known[gid] = (name, qos_to_dict(info.qos_profile))
                    named += bool(name)
                self._seen_counts[topic] = (count, named)
            except Exception:  # noqa: BLE001 - metadata only: never stop recording for it
                pass

    def _offered_qos(self, topic: str) -> str:
        self._seen_counts.pop(topic, None)      # look the graph up now
        self.note_publishers()
        profiles = [qos for _node, qos in self._seen_publishers.get(topic, {}).values()]
        return qos_profiles_yaml(profiles or [qos_to_dict(RECORD_QOS)])

    def _on_message(self, topic: str, data: bytes, info: dict[str, Any] | None) -> None:
        """Executor path (rare: only when the executor gets to a message first)."""
        self._record(topic, data, info or {})
        self.last_message_wall = time.monotonic()

    def _record(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        type_name = self._types[topic]
        if type_name == interfaces.CLOCK_TYPE and topic == self._clock_topic:
            self._sim_now = _clock_ns(data, self._sim_now)
        if self._sim_from_clock:
            now = self._sim_now
        else:
            now = self.get_clock().now().nanoseconds
        if topic not in self._registered:
            self.writer.add_topic(topic, type_name, self._offered_qos(topic))
            self._registered.add(topic)
        self.writer.write(topic, data, now, info.get("source_timestamp") or now)
        if topic in self._stats_topics:
            try:
                text = deserialize_message(data, String).data
            except Exception:  # noqa: BLE001
                return
            self._stats_texts.append((text, self._publisher_node(topic, info)))

    def _publisher_node(self, topic: str, info: dict[str, Any]) -> str:
        """Name of the node whose publisher sent a message (from its GID), or ''."""
        gid = (info.get("publisher_gid") or {}).get("data")
        if not gid:
            return ""
        gid = bytes(gid)
        for attempt in range(2):          # the remembered publishers, then the graph now
            for ep_gid, (node_name, _qos) in self._seen_publishers.get(topic, {}).items():
                if ep_gid[:len(gid)] == gid[:len(ep_gid)] and node_name:
                    return node_name
            if attempt == 0:
                self._seen_counts.pop(topic, None)
                self.note_publishers()
        return ""

    def take_all(self) -> int:
        """Take every message waiting in the subscriptions (no executor), write them in
        reception order (per-topic order always kept), return how many."""
        lists = []
        for topic, sub in self._subs.items():
            handle, msg_type = sub.handle, sub.msg_type
            items = []
            while True:
                r = handle.take_message(msg_type, True)
                if r is None:
                    break
                items.append((r[1].get("received_timestamp") or 0, topic, r[0], r[1]))
            if items:
                lists.append(items)
        if not lists:
            return 0
        merged = lists[0] if len(lists) == 1 else heapq.merge(*lists, key=lambda m: m[0])
        n = 0
        for _, topic, data, info in merged:
            self._record(topic, data, info)
            n += 1
        self.last_message_wall = time.monotonic()
        return n

    # --- loop -----------------------------------------------------------------------------
    def step(self, timeout_s: float) -> None:
        """Take and write what has arrived (if nothing: wait up to ``timeout_s`` on the wait set
        first); now and then the executor, the handshake and the publisher lookup; flush."""
        if self.take_all() == 0:
            self.inbox.block(timeout_s)
            self.take_all()
        elif BATCH_S > 0:
            # data keeps coming (fine-grid bursts): let it queue in the DDS reader histories
            # and take it in batches instead of waking for every message; costs the graph
            # nothing (the recorder is on no one's critical path; the histories hold 5000)
            time.sleep(BATCH_S)
        if self.spin_services(period_s=timing.RECORDER_SERVICE_PERIOD_S):
            self.announcer.poll()
            self.note_publishers()
        self.writer.maybe_flush()

    def run(self) -> int:
        while self.context.ok() and not stop_requested():
            self.step(timing.POLL_S)
        if not stop_requested():
            return self.exit_code
        # drain: the other nodes publish their final statistics as they shut down
        end = time.monotonic() + self.drain_s
        self.last_message_wall = max(self.last_message_wall, time.monotonic())
        while (self.context.ok() and stop_count() < 2 and time.monotonic() < end
               and time.monotonic() - self.last_message_wall < timing.RECORDER_QUIET_S):
            self.step(timing.RECORDER_SERVICE_PERIOD_S)
        if stop_count() < 2:
            self.take_all()
        return self.exit_code

    # --- shutdown -----------------------------------------------------------------------
    def final_stats(self) -> dict[str, str]:
        """The ``pcac_ros.stats`` record: each node's last stats JSON + the recorder's."""
        out: dict[str, str] = {}
        for i, (text, publisher_node) in enumerate(self._stats_texts):
            key = publisher_node or f"stats_{i}"
            try:
                obj = json.loads(text)
                if isinstance(obj, dict) and obj.get("node"):
                    key = str(obj["node"])
            except ValueError:
                pass
            out[key] = text  # a node's last stats message wins
        out[NODE_NAME] = json.dumps({
            "node": NODE_NAME,
            "message_counts": self.writer.message_counts,
            "messages_lost": self._lost,
            "flushes": self.writer.flush_count,
            "wall_duration_s": round(time.monotonic() - self._started, 6),
        })
        return out

    def close_bag(self) -> None:
        """Finalize the bag, once: empty channels, stats record, summary, footer."""
        writer = getattr(self, "writer", None)
        if self._bag_closing or writer is None or writer.closed:
            return
        self._bag_closing = True
        for topic, type_name in self._types.items():
            if topic not in writer.topics:  # topic present, 0 messages
                writer.add_topic(topic, type_name, qos_profiles_yaml([qos_to_dict(RECORD_QOS)]))
        writer.close({STATS_METADATA: self.final_stats()})
        counts = ", ".join(f"{t}={n}" for t, n in writer.message_counts.items())
        self.get_logger().info(f"bag closed: {self.bag_path} ({counts})")

    def finalize(self) -> None:
        self.close_bag()

    def close(self) -> None:
        """Finalize the bag (if not done yet) and release the runtime's handles."""
        try:
            self.close_bag()
        finally:
            super().close()


def main(args: list[str] | None = None) -> int:
    return run_node(Recorder, args)


if __name__ == "__main__":
    sys.exit(main())
