"""``recorder``: record a run's topics into a crash-safe MCAP bag (no rosbag2 needed).

Subscribes to the run's topics with ``raw=True`` (the serialized CDR bytes are written as
they came off the wire, never decoded/re-encoded) and writes them through
:class:`pcac_ros.offline.bag.BagWriter`.

Run::

    python -m pcac_ros.graph.nodes.recorder --ros-args -p bag_path:=bags/run.mcap \\
        [--params-file config/pcac_ts0.1.yaml] [-r __ns:=/robot1]

Self-contained: given only a ``bag_path`` (or nothing: a new timestamped name), the recorder
writes a bag that scores, labels and replays like one from ``pcac-ros run``. The plant
publishes the resolved scenario on ``/pcac/scenario`` (latched) when the graph is connected,
before ``y_0`` (a recorded run starts only once the recorder is matched: ``wait_for_recorder``,
docs/graph.md); the recorder opens the bag with it as the ``pcac_ros.scenario`` record (the
plant's value wins for every parameter outside the recorder's section). Data that arrives
before any scenario opens the bag without a scenario record -- never one guessed from the
recorder's own parameters -- and the plant's, should it come later, is written then (readers
take the last record); without one, ``score`` and ``replay`` need ``--config``.

Names: the default topics are created with relative names
(:func:`pcac_ros.core.interfaces.node_relative`), so ``-r __ns:=/robot1`` records
``/robot1/pcac/y`` ...; ``/clock`` stays global. The bag's topics are the resolved names.

Parameters (all read-only; every other parameter of the params file is accepted too and
stored, with these, in the ``pcac_ros.scenario`` metadata record at open):

``bag_path`` (string, default: ``pcac_ros_<YYYY_MM_DD-HH_MM_SS>.mcap`` in the working directory)
    output ``.mcap`` file; an existing file is refused (exit 2, untouched) unless ``overwrite``.
``overwrite`` (bool, default false)
    replace an existing ``bag_path``.
``topics`` (string array, default the run's topics)
    topics to record; an entry may be ``name:pkg/msg/Type`` to give the type explicitly,
    otherwise :func:`pcac_ros.offline.schemas.type_for_topic` guesses it (``clock`` -> Clock,
    ``stats`` -> String, else Float64). Remapping (``-r``) applies as usual. Default: the
    run's topics of :func:`pcac_ros.offline.bag.run_topics` -- ``/clock``, one topic per
    channel of ``y``, ``u``, ``w``, ``y_intersample`` (p, m, l_w: docs/plants.md) and
    ``/pcac/stats`` -- for the scenario of the plant's message, else of the recorder's own
    parameters; until the plant's scenario is known, channel topics (``pcac/y_2`` ...) that
    appear in the graph in the recorder's namespace are subscribed too, so that the plant's
    handshake (which waits for the recorder's subscriptions) completes.
``clock_mode`` (string, default ``lockstep``; not given: the plant's scenario decides)
    with ``lockstep`` the node uses sim time (``use_sim_time`` is set True), so log times are
    the plant's ``/clock`` (0 until the first ``/clock`` arrives).
``flush_interval_s`` (double, default 0.5)
    end chunk + fsync at least this often: a SIGKILL loses at most this much.
``drain_s`` (double, default 6.0)
    on SIGINT/SIGTERM keep receiving until every node with a statistics publisher has sent
    its final ``stats`` and then no message arrived for 0.3 s, at most ``drain_s``; then
    finalize; a second signal finalizes at once.
``scenario_file`` (string, default '')
    if set, the YAML file is also stored (record ``pcac_ros.scenario_file``) and its
    parameters of every section are merged into ``pcac_ros.scenario``.

End of the run: when the plant announces it on ``/pcac/stats`` (``event`` ``end``, ``abort``
or ``stopped``), the recorder keeps recording until every node with a publisher on the stats
topic has sent its statistics and the plant has left the graph (its final flush is then
acknowledged: everything it published is here), at most :data:`END_DRAIN_S`; then it
finalizes the bag and exits by itself: 0 after ``end`` and ``stopped``,
:data:`pcac_ros.base.EXIT_ABORTED` (3) after ``abort``.

QoS: reliable, KEEP_ALL, volatile (nothing is dropped on the subscriber side; note that a
publisher with KEEP_LAST history can still overwrite samples the recorder has not
acknowledged yet, so fine-grid publishers should use KEEP_ALL or a deep history). A publisher
offering best-effort cannot match a reliable subscription: the recorder logs a warning
naming the topic. Each channel's ``offered_qos_profiles`` are the QoS of every publisher
discovered on the topic during the recording, also those gone by the time their first message
is written (like rosbag2's), falling back to the recorder's own profile.

Runs on the nodes' runtime (:mod:`pcac_ros.graph.runtime`): SIGINT, SIGTERM and SIGHUP set the
stop flag, the node drains, writes the ``pcac_ros.stats`` metadata record and the MCAP summary
(before the bounded teardown, so never cut short), and exits 0 (3 if the plant had aborted the
run); an existing ``bag_path`` or a malformed ROS argument exits 2 with one line, a bag file
that cannot be created exits 1.
"""
from __future__ import annotations

import heapq
import importlib
import json
import os
import re
import struct
import sys
import time
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from pcac_ros.base import EXIT_ABORTED, unique_bag_path
from pcac_ros.core import interfaces
from pcac_ros.core.interfaces import SCENARIO_FILE_METADATA, SCENARIO_METADATA, node_relative
from pcac_ros.graph import timing
from pcac_ros.graph.qos import LATCHED_QOS, RECORD_QOS
from pcac_ros.graph.runtime.handshake import ReadyAnnouncer
from pcac_ros.graph.runtime.loop import Inbox, LoopNode
from pcac_ros.graph.runtime.parameters import ParameterError
from pcac_ros.graph.runtime.run import run_node
from pcac_ros.graph.runtime.signals import stop_count, stop_requested
from pcac_ros.graph.runtime.stats import PLANT_NODE, end_event, ignore_late_stops
from pcac_ros.offline import schemas as T
from pcac_ros.offline.bag import (RECORDING_METADATA, STATS_METADATA, BagError, BagWriter,
                                  parse_scenario_message, qos_profile, qos_profiles_yaml,
                                  run_topics, scenario_record, typed_scenario)

NODE_NAME = "recorder"
READY_TEXT = "recorder ready"

_INFINITE_NS = 9223372036854775807
#: sleep between takes while data keeps coming (``PCAC_ROS_RECORDER_BATCH_S``, 0: never)
BATCH_S = float(os.environ.get("PCAC_ROS_RECORDER_BATCH_S", str(timing.RECORDER_BATCH_S)))
#: the node name rmw reports for a writer whose node is not known (yet)
_NODE_NAME_UNKNOWN = "_NODE_NAME_UNKNOWN_"
#: after the plant's end of the run: at most this long for the others' statistics and for the
#: plant to leave the graph (longer than the plant's flush after an abort) [s]
END_DRAIN_S = timing.PLANT_ABORT_FLUSH_S + 2.0
#: the data signals whose channel topics (``<signal>_<j>``) the recorder looks for in the graph
_CHANNEL_SIGNALS = (interfaces.Y, interfaces.U, interfaces.W, interfaces.Y_INTERSAMPLE)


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
        self.writer: BagWriter | None = None     # opened once the scenario is known
        if self.has_parameter("bag_path") and not self.get_parameter("bag_path").value:
            # given empty: the default (still writable: declared from the overrides above)
            self.set_parameters([Parameter("bag_path", Parameter.Type.STRING, unique_bag_path())])
        self.bag_path = str(self._param(
            "bag_path", unique_bag_path(),
            "Output MCAP file; default: a new pcac_ros_<YYYY_MM_DD-HH_MM_SS>.mcap here."))
        self.overwrite = bool(self._param(
            "overwrite", False, "Replace an existing bag_path (else: refuse, exit 2)."))
        topics = self._param("topics", Parameter.Type.STRING_ARRAY,
                             'Topics to record ("name" or "name:pkg/msg/Type"); default: the '
                             "run's topics.")
        if isinstance(topics, str):  # tolerate a single string / comma separated list
            topics = [t.strip() for t in topics.split(",") if t.strip()]
        self._explicit_topics = bool(topics)
        self._clock_given = "clock_mode" in self._parameter_overrides   # noqa: SLF001
        self.clock_mode = str(self._param(
            "clock_mode", "lockstep", "lockstep: sim time from /clock; else wall time."))
        self.flush_interval_s = float(self._param(
            "flush_interval_s", 0.5, "Max seconds between chunk end + fsync."))
        self.drain_s = float(self._param(
            "drain_s", timing.RECORDER_STOP_DRAIN_S,
            "Max seconds to keep receiving after a stop request (for the final statistics)."))
        scenario_file = str(self._param(
            "scenario_file", "", "Optional scenario YAML to store in the bag."))
        self._check_bag_path()
        if self.clock_mode == "lockstep":
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])

        self._own_metadata: dict[str, Any] = {}
        self._file_metadata: dict[str, str] | None = None
        if scenario_file:
            self._own_metadata, self._file_metadata = self._load_scenario_file(scenario_file)
        self._own_metadata.update(self._all_parameters())
        #: the plant's scenario message: its parameters (as sent) and what it said about them
        self._plant_scenario: dict[str, Any] | None = None
        self._plant_info: dict[str, Any] = {}
        self._scenario_text = ""
        self._scenario_source = "scenario_file" if self._file_metadata is not None else "none"
        self._early: list[tuple[str, bytes, dict[str, Any], int]] = []   # before the bag opens
        self._early_since: float | None = None

        self._stats_texts: list[tuple[str, str]] = []  # (json text, publishing node name)
        self._stats_nodes: set[str] = set()      # nodes whose statistics were recorded
        self._end_event: str | None = None       # the plant's end of the run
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
        self._scenario_sub_index = self.subscribe(
            String, node_relative(interfaces.SCENARIO), self._on_scenario_message, LATCHED_QOS)
        self._scenario_topic = self.subscription(self._scenario_sub_index).topic_name
        if self._explicit_topics:
            for spec in topics:
                name, type_name = T.parse_topic_spec(spec)
                self._subscribe(name, type_name)
        else:
            self._set_topics(self._default_topics(typed_scenario(self._own_metadata)))
        self.open_inbox()
        # lockstep: log time = the latest /clock the recorder itself received (what sim time
        # is; exact even when the executor is not spun between messages)
        self._sim_from_clock = self.clock_mode == "lockstep" and self._clock_topic is not None
        # start handshake: tell the plant which recorded topics have matched publishers
        self.announcer = ReadyAnnouncer(self, "recorder", (), list(self._subs.values()))
        self.announcer.poll()
        self._ready_at = time.monotonic()
        self.get_logger().info(
            f"{READY_TEXT}: recording {', '.join(self._subs)} to {self.bag_path} "
            f"(clock_mode={self.clock_mode}; the bag opens with the plant's scenario from "
            f"{self._scenario_topic})")
        self._constructed = True

    def _check_bag_path(self) -> None:
        """Fail now, not when the bag opens: an existing file (exit 2, untouched, unless
        ``overwrite``) or one that cannot be created (exit 1)."""
        if os.path.exists(self.bag_path) and not self.overwrite:
            size = os.path.getsize(self.bag_path) if os.path.isfile(self.bag_path) else 0
            raise ParameterError(
                f"bag_path {self.bag_path} exists ({size} bytes): refusing to overwrite it; "
                "give a new bag_path, or -p overwrite:=true to replace it")
        try:
            os.makedirs(os.path.dirname(os.path.abspath(self.bag_path)), exist_ok=True)
            existed = os.path.exists(self.bag_path)
            with open(self.bag_path, "ab"):
                pass
            if not existed:         # no empty file left behind should the recorder die
                os.remove(self.bag_path)
        except OSError as e:
            raise BagError(f"{self.bag_path}: cannot create bag file: "
                           f"{e.strerror or e}") from None

    # --- parameters ---------------------------------------------------------------------
    def _param(self, name: str, default: Any, description: str) -> Any:
        """Declare (or adopt the auto-declared override of) a read-only parameter.

        ``default`` may be ``Parameter.Type.STRING_ARRAY``: not given, its value is then ``[]``
        (a parameter without a value would make ``ros2 param dump`` print nothing)."""
        desc = ParameterDescriptor(description=description, read_only=True)
        if default == Parameter.Type.STRING_ARRAY and not self.has_parameter(name):
            # writable until the value is in: rclpy refuses to set a read-only parameter
            self.declare_parameter(name, default, ParameterDescriptor(description=description))
            self.set_parameters([Parameter(name, Parameter.Type.STRING_ARRAY, [])])
            desc.type = Parameter.Type.STRING_ARRAY.value
            self.set_descriptor(name, desc)
            return []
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
        from rclpy.exceptions import ParameterUninitializedException
        out = {}
        for name in self.list_parameters([], 0).names:
            try:
                value = self.get_parameter(name).value
            except ParameterUninitializedException:     # declared by type, not given
                continue
            if value is not None:
                out[name] = value
        return out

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

    # --- topics -------------------------------------------------------------------------
    @staticmethod
    def _default_topics(params: dict[str, Any] | None) -> list[str]:
        """The run's topics for a scenario (None: SISO), as the names to create them with."""
        return [node_relative(t) for t in run_topics(params)]

    def _set_topics(self, names: list[str], drop: bool = False) -> None:
        """Subscribe every topic of ``names`` not subscribed yet; ``drop``: also unsubscribe
        the subscribed topics not in ``names`` that have recorded nothing (a SISO name
        subscribed before the scenario said MIMO)."""
        wanted = {self.resolve_topic_name(n): n for n in names}
        changed = False
        if drop:
            for topic in [t for t in self._subs if t not in wanted]:
                if topic in self._registered or any(e[0] == topic for e in self._early):
                    continue
                self._unsubscribe(topic)
                changed = True
        for topic, name in wanted.items():
            if topic not in self._subs:
                self._subscribe(name, T.type_for_topic(topic))
                changed = True
        if changed and self.inbox is not None:
            # the wait set is made for a fixed set of subscriptions
            self.inbox = Inbox(self, self._inbox_entries, self._stack)
            counters = getattr(getattr(self, "announcer", None), "counters", None)
            if isinstance(counters, dict):
                for key in [k for k in counters if k.startswith("sub:")
                            and k[4:] not in self._subs]:
                    del counters[key]
                for topic, sub in self._subs.items():
                    counters.setdefault(f"sub:{topic}", sub.get_publisher_count)

    def _unsubscribe(self, topic: str) -> None:
        sub = self._subs.pop(topic)
        self._types.pop(topic, None)
        self._stats_topics.discard(topic)
        if self._clock_topic == topic:
            self._clock_topic = None
        self._inbox_entries[:] = [e for e in self._inbox_entries if e[0] is not sub]
        self.destroy_subscription(sub)

    def _discover_channels(self) -> None:
        """Until the plant's scenario is known: subscribe the channel topics of the run's
        signals (``pcac/y_1`` ...) that the graph shows in the recorder's namespace."""
        ns = self.get_namespace()
        patterns = [re.compile(re.escape(interfaces.in_namespace(s, ns)) + r"_[1-9][0-9]*")
                    for s in _CHANNEL_SIGNALS]
        try:
            found = [name for name, types in self.get_topic_names_and_types()
                     if interfaces.FLOAT64 in types and name not in self._subs
                     and any(p.fullmatch(name) for p in patterns)]
        except Exception:  # noqa: BLE001 - a graph lookup never stops the recording
            return
        if found:
            self.get_logger().info(f"channel topics in the graph: {', '.join(sorted(found))}")
            self._set_topics(list(self._subs) + sorted(found))

    # --- the plant's scenario -----------------------------------------------------------
    def _on_scenario_message(self, msg: String, _info: Any) -> None:
        text = msg.data
        if text == self._scenario_text:       # the latched message again
            return
        self._scenario_text = text
        try:
            values, info = parse_scenario_message(text)
        except ValueError as exc:
            self.get_logger().warning(f"ignoring an unreadable message on "
                                      f"{self._scenario_topic}: {exc}")
            return
        typed = typed_scenario(values)
        if typed is None:
            self.get_logger().warning(f"the scenario on {self._scenario_topic} does not "
                                      "validate; stored as sent")
        if info.get("complete") is False:
            self.get_logger().warning(
                f"the plant's scenario is incomplete ({info.get('reason') or 'no reason given'})"
                ": the parameters it lacks come from the recorder's own")
        self._plant_scenario, self._plant_info = values, info
        self._scenario_source = "plant"
        if typed is not None:
            if not self._explicit_topics:
                self._set_topics(self._default_topics(typed), drop=True)
            if not self._clock_given and typed["clock_mode"] != self.clock_mode:
                self._use_clock_mode(typed["clock_mode"])
        if self.writer is not None:
            # the bag opened without it: a second record, the readers take the last
            self.writer.add_metadata(SCENARIO_METADATA, self._scenario_metadata())
            self.get_logger().info(f"the plant's scenario arrived after the bag was opened: "
                                   f"written as a second {SCENARIO_METADATA} record")

    def _use_clock_mode(self, mode: str) -> None:
        self.clock_mode = mode
        self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL,
                                       mode == "lockstep")])
        self._sim_from_clock = mode == "lockstep" and self._clock_topic is not None

    def _take_scenario(self) -> None:
        handle = self.subscription(self._scenario_sub_index).handle
        while True:
            r = handle.take_message(String, False)
            if r is None:
                return
            self._on_scenario_message(r[0], r[1])

    def _scenario_metadata(self) -> dict[str, Any] | None:
        """The scenario record: the plant's scenario (or the given ``scenario_file``) with the
        recorder's own parameters; None without either (no guess from the recorder's)."""
        if self._plant_scenario is None and self._file_metadata is None:
            return None
        return scenario_record(self._own_metadata, self._plant_scenario)

    def _should_open(self) -> bool:
        """Open with the plant's scenario, or at the first recorded message without one (the
        scenario record follows when it comes): never labelled with a guess, never data held
        in memory only."""
        return self._plant_scenario is not None or self._early_since is not None

    def open_bag(self) -> None:
        """Open the bag with its scenario record (the plant's, else the recorder's own), then
        write what arrived before."""
        if self.writer is not None:
            return
        if self._plant_scenario is None and self._file_metadata is None:
            self.get_logger().warning(
                f"data before a scenario on {self._scenario_topic}: the bag opens without a "
                "scenario record (one is written if the plant's arrives; else score and "
                "replay need --config)")
            self._scenario_source = "none"
        self.writer = BagWriter(self.bag_path, self._scenario_metadata(),
                                flush_interval_s=self.flush_interval_s,
                                overwrite=self.overwrite)
        self.writer.add_metadata(RECORDING_METADATA, {
            "node": self.get_fully_qualified_name(),
            "namespace": self.get_namespace(),
            "start_wall_time_ns": time.time_ns(),
            "clock_mode": self.clock_mode,
            "scenario_source": self._scenario_source,
            "scenario_params_files": self._plant_info.get("source", ""),
            "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", ""),
            "ros_automatic_discovery_range": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", ""),
            "rmw_implementation": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
            "topics": list(self._subs),
        })
        if self._file_metadata is not None:
            self.writer.add_metadata(SCENARIO_FILE_METADATA, self._file_metadata)
        early, self._early = self._early, []
        for topic, data, info, now in early:
            self._write(topic, data, info, now)
        self.get_logger().info(f"bag opened: {self.bag_path} (scenario: "
                               f"{self._scenario_source}; {len(early)} messages waited)")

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
        type_name = self._types.get(topic)
        if type_name is None:                 # unsubscribed meanwhile
            return
        if type_name == interfaces.CLOCK_TYPE and topic == self._clock_topic:
            self._sim_now = _clock_ns(data, self._sim_now)
        if self._sim_from_clock:
            now = self._sim_now
        else:
            now = self.get_clock().now().nanoseconds
        if self.writer is None:
            self._early.append((topic, data, info, now))
            if self._early_since is None:
                self._early_since = time.monotonic()
            return
        self._write(topic, data, info, now)

    def _write(self, topic: str, data: bytes, info: dict[str, Any], now: int) -> None:
        type_name = self._types.get(topic)
        if type_name is None:
            return
        if topic not in self._registered:
            self.writer.add_topic(topic, type_name, self._offered_qos(topic))
            self._registered.add(topic)
        self.writer.write(topic, data, now, info.get("source_timestamp") or now)
        if topic in self._stats_topics:
            try:
                text = deserialize_message(data, String).data
            except Exception:  # noqa: BLE001
                return
            node = self._publisher_node(topic, info)
            self._stats_texts.append((text, node))
            try:
                obj = json.loads(text)
            except ValueError:
                obj = None
            if isinstance(obj, dict) and obj.get("node"):
                node = str(obj["node"])
            if node:
                self._stats_nodes.add(node)
            if self._end_event is None:
                self._end_event = end_event(text)

    def _publisher_node(self, topic: str, info: dict[str, Any]) -> str:
        """Name of the node whose publisher sent a message (from its GID), or ''."""
        gid = (info.get("publisher_gid") or {}).get("data")
        if not gid:
            # rclpy of Jazzy gives no publisher_gid: the node is known when the topic has had a
            # single named publisher
            return self._sole_publisher_node(topic)
        gid = bytes(gid)
        for attempt in range(2):          # the remembered publishers, then the graph now
            for ep_gid, (node_name, _qos) in self._seen_publishers.get(topic, {}).items():
                if ep_gid[:len(gid)] == gid[:len(ep_gid)] and node_name:
                    return node_name
            if attempt == 0:
                self._seen_counts.pop(topic, None)
                self.note_publishers()
        return ""

    def _sole_publisher_node(self, topic: str) -> str:
        """The name of the only named publisher seen on ``topic``, or '' (none, or several)."""
        for attempt in range(2):          # the remembered publishers, then the graph now
            names = {name for name, _qos in self._seen_publishers.get(topic, {}).values()
                     if name}
            if len(names) == 1:
                return names.pop()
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
        """Before the bag is open: take the plant's scenario, open when due. Then take and
        write what has arrived (if nothing: wait up to ``timeout_s`` on the wait set first);
        now and then the executor, the handshake and the publisher lookup; flush."""
        self._take_scenario()
        if self.writer is None and self._should_open():
            self.open_bag()
        if self.take_all() == 0:
            self.inbox.block(timeout_s)
            self._take_scenario()
            self.take_all()
        elif BATCH_S > 0:
            # data keeps coming (fine-grid bursts): let it queue in the DDS reader histories
            # and take it in batches instead of waking for every message; costs the graph
            # nothing (the recorder is on no one's critical path; the histories hold 5000)
            time.sleep(BATCH_S)
        if self.spin_services(period_s=timing.RECORDER_SERVICE_PERIOD_S):
            if self._plant_scenario is None and not self._explicit_topics:
                self._discover_channels()
            self.announcer.poll()
            self.note_publishers()
        if self.writer is not None:
            self.writer.maybe_flush()

    def run(self) -> int:
        while self.context.ok() and not stop_requested() and self._end_event is None:
            self.step(timing.POLL_S)
        if self._end_event is not None and not stop_requested():
            self._drain_end()
        if stop_requested():
            # drain: the other nodes publish their final statistics as they shut down (a
            # Ctrl-C of ros2 launch reaches every node at once): until every node with a
            # statistics publisher has reported, then until quiet; at most drain_s
            end = time.monotonic() + self.drain_s
            self.last_message_wall = max(self.last_message_wall, time.monotonic())
            while (self.context.ok() and stop_count() < 2 and time.monotonic() < end
                   and (self._awaited_statistics() or time.monotonic() -
                        self.last_message_wall < timing.RECORDER_QUIET_S)):
                self.step(timing.RECORDER_SERVICE_PERIOD_S)
            if stop_count() < 2:
                self.take_all()
        if self._end_event == "abort":
            self.get_logger().warning("the plant aborted the run: the bag holds what was "
                                      f"recorded; exit {EXIT_ABORTED}")
            self.exit_code = EXIT_ABORTED
        return self.exit_code

    def _drain_end(self) -> None:
        """After the plant's end of the run: record until every node with a statistics
        publisher has reported and the plant has left the graph (at most END_DRAIN_S), then
        until nothing arrived for RECORDER_QUIET_S."""
        self.get_logger().info(f"the plant reported the end of the run ({self._end_event}): "
                               "recording the other nodes' statistics")
        end = time.monotonic() + END_DRAIN_S
        quiet_from = None
        while self.context.ok() and not stop_requested() and time.monotonic() < end:
            self.step(timing.RECORDER_SERVICE_PERIOD_S)
            if quiet_from is None:
                waiting = self._end_waits_for()
                if not waiting:
                    quiet_from = time.monotonic()
                continue
            self.last_message_wall = max(self.last_message_wall, quiet_from)
            if time.monotonic() - self.last_message_wall >= timing.RECORDER_QUIET_S:
                break
        else:
            if not stop_requested() and quiet_from is None:
                self.get_logger().warning(
                    f"finalizing after {END_DRAIN_S:g} s without: "
                    + ", ".join(self._end_waits_for()))
        if not stop_requested():
            self.take_all()

    def _awaited_statistics(self) -> list[str]:
        """The nodes with a publisher on a recorded statistics topic that have not reported."""
        return [w for w in self._end_waits_for() if not w.endswith("to leave the graph")]

    def _end_waits_for(self) -> list[str]:
        """What the end of the run still waits for: statistics of nodes with a publisher on a
        recorded stats topic, and the plant's leaving the graph."""
        waiting = []
        present: set[str] = set()
        for topic in self._stats_topics:
            try:
                present |= {i.node_name for i in self.get_publishers_info_by_topic(topic)}
            except Exception:  # noqa: BLE001
                pass
        present.discard(_NODE_NAME_UNKNOWN)
        waiting += [f"the statistics of {n}" for n in sorted(present - self._stats_nodes)]
        if PLANT_NODE in present:
            waiting.append(f"{PLANT_NODE} to leave the graph")
        return waiting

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
        if getattr(self, "_bag_closing", True) or getattr(self, "writer", None) is None and \
                not getattr(self, "_constructed", False):
            return
        if self.writer is None:
            self.open_bag()                     # stopped before the scenario came
        writer = self.writer
        if writer.closed:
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
    return ignore_late_stops(run_node(Recorder, args))


if __name__ == "__main__":
    sys.exit(main())
