"""``recorder``: a run's topics into a crash-safe MCAP bag (no rosbag2 needed).

Subscribes to the run's topics with ``raw=True`` (the CDR bytes as they came off the wire) and
writes them through :class:`pcac_ros.offline.bag.BagWriter`; the bag's scenario record is the
union of the nodes' scenario sections (:mod:`pcac_ros.graph.runtime.sections`), never guessed
from the recorder's own parameters. It announces its matches and the sections it holds on
``pcac/ready`` (the plant's start gate waits for them), refuses an existing ``bag_path`` (exit 2)
unless ``overwrite``, and ends by itself after the plant's end of the run (0; 3 after an abort).
On SIGINT/SIGTERM it records the other nodes' final statistics (at most ``drain_s``), then
finalizes. Parameters, QoS, publishers' QoS and names: docs/graph.md ("A recorder on its own").

    ros2 run pcac_ros recorder --ros-args [--params-file S.yaml] [-p bag_path:=run.mcap]
"""
from __future__ import annotations

import heapq
import importlib
import json
import os
import re
import sys
import time
from typing import Any

from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from pcac_ros.base import EXIT_ABORTED
from pcac_ros.core import interfaces, record, scenario
from pcac_ros.core.interfaces import SCENARIO_FILE_METADATA, SCENARIO_METADATA, node_relative
from pcac_ros.graph import timing
from pcac_ros.graph.qos import LATCHED_QOS, RECORD_QOS
from pcac_ros.graph.runtime.handshake import ReadyAnnouncer
from pcac_ros.graph.runtime.loop import LoopNode
from pcac_ros.graph.runtime.parameters import ParameterError, declare_read_only, declared_values
from pcac_ros.graph.runtime.publishers import NODE_NAME_UNKNOWN, PublisherLedger, qos_to_dict
from pcac_ros.graph.runtime.run import run_node
from pcac_ros.graph.runtime.sections import ScenarioSections
from pcac_ros.graph.runtime.signals import stop_count, stop_requested
from pcac_ros.graph.runtime.stats import (
    PLANT_NODE,
    StatisticsLog,
    ignore_late_stops,
    process_usage,
)
from pcac_ros.offline import schemas as T
from pcac_ros.offline.bag import (
    RECORDING_METADATA,
    STATS_METADATA,
    BagError,
    BagWriter,
    claim_bag_file,
    clock_ns_of_cdr,
    new_bag_file,
    qos_profiles_yaml,
    run_topics,
)

NODE_NAME = "recorder"
READY_TEXT = "recorder ready"

#: sleep between takes while data keeps coming (``PCAC_ROS_RECORDER_BATCH_S``, 0: never)
BATCH_S = float(os.environ.get("PCAC_ROS_RECORDER_BATCH_S", str(timing.RECORDER_BATCH_S)))
#: the data signals whose channel topics (``<signal>_<j>``) the recorder looks for in the graph
_CHANNEL_SIGNALS = (interfaces.Y, interfaces.U, interfaces.W, interfaces.Y_INTERSAMPLE)


def _msg_class(type_name: str) -> Any:
    module, cls = T.python_class_path(type_name)
    return getattr(importlib.import_module(module), cls)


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
        self.overwrite = bool(declare_read_only(self,
            "overwrite", False, "Replace an existing bag_path (else: refuse, exit 2)."))
        given = self.get_parameter("bag_path").value if self.has_parameter("bag_path") else ""
        default = "" if given else new_bag_file()
        self._claimed = not given
        if self.has_parameter("bag_path") and not given:
            # given empty: the default (still writable: declared from the overrides above)
            self.set_parameters([Parameter("bag_path", Parameter.Type.STRING, default)])
        self.bag_path = str(declare_read_only(self,
            "bag_path", default,
            "Output MCAP file; default: a new pcac_ros_<YYYY_MM_DD-HH_MM_SS>.mcap here."))
        topics = declare_read_only(self, "topics", Parameter.Type.STRING_ARRAY,
                             'Topics to record ("name" or "name:pkg/msg/Type"); default: the '
                             "run's topics.")
        if isinstance(topics, str):  # tolerate a single string / comma separated list
            topics = [t.strip() for t in topics.split(",") if t.strip()]
        self._explicit_topics = bool(topics)
        self._clock_given = "clock_mode" in self._parameter_overrides   # noqa: SLF001
        self.clock_mode = str(declare_read_only(self,
            "clock_mode", "lockstep", "lockstep: sim time from /clock; else wall time."))
        self.flush_interval_s = float(declare_read_only(self,
            "flush_interval_s", 0.5, "Max seconds between chunk end + fsync."))
        self.drain_s = float(declare_read_only(self,
            "drain_s", timing.RECORDER_STOP_DRAIN_S,
            "Max seconds to keep receiving after a stop request (for the final statistics)."))
        scenario_file = str(declare_read_only(self,
            "scenario_file", "", "Optional scenario YAML to store in the bag."))
        if given:
            self._claim_bag_path()
        if self.clock_mode == "lockstep":
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])

        self._file_metadata = self._load_scenario_file(scenario_file) if scenario_file else None
        self.sections = ScenarioSections(self.get_logger().warning)
        self._early: list[tuple[str, bytes, dict[str, Any], int]] = []   # before the bag opens
        self._early_since: float | None = None

        self.statistics = StatisticsLog()
        self._lost: dict[str, int] = {}
        self._subs: dict[str, Any] = {}          # resolved topic -> subscription
        self._types: dict[str, str] = {}
        self._clock_topic: str | None = None     # resolved name of the Clock topic
        self._stats_topics: set[str] = set()     # resolved names of String */stats topics
        self._sim_now = 0
        self._registered: set[str] = set()       # topics with a channel in the bag
        self.ledger = PublisherLedger(self._subs, self.get_publishers_info_by_topic,
                                          RECORD_QOS)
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
            self._set_topics(self._default_topics(self._own_scenario()))
        self.open_inbox()
        # lockstep: log time = the latest /clock the recorder itself received (what sim time
        # is; exact even when the executor is not spun between messages)
        self._sim_from_clock = self.clock_mode == "lockstep" and self._clock_topic is not None
        # start handshake: tell the plant which recorded topics have matched publishers
        self.announcer = ReadyAnnouncer(self, "recorder", (), list(self._subs.values()),
                                        section=NODE_NAME,
                                        extra=lambda: {"sections":
                                                       sorted(self.sections.by_section)})
        self.announcer.poll()
        self.get_logger().info(
            f"{READY_TEXT}: recording {', '.join(self._subs)} to {self.bag_path} "
            f"(clock_mode={self.clock_mode}; the bag opens with the nodes' scenario sections "
            f"from {self._scenario_topic})")
        self._constructed = True

    def _claim_bag_path(self) -> None:
        """Claim ``bag_path`` now, not when the bag opens (:func:`claim_bag_file`): an existing
        file is refused (exit 2, untouched) unless ``overwrite``; one that cannot be created
        is exit 1."""
        try:
            claim_bag_file(self.bag_path, self.overwrite)
            self._claimed = True
        except FileExistsError:
            size = os.path.getsize(self.bag_path) if os.path.isfile(self.bag_path) else 0
            raise ParameterError(
                f"bag_path {self.bag_path} exists ({size} bytes): refusing to overwrite it; "
                "give a new bag_path, or -p overwrite:=true to replace it") from None
        except OSError as e:
            raise BagError(f"{self.bag_path}: cannot create bag file: "
                           f"{e.strerror or e}") from None

    def _load_scenario_file(self, path: str) -> dict[str, str] | None:
        """The ``pcac_ros.scenario_file`` record: the file as given (kept, not read)."""
        try:
            with open(path, encoding="utf-8") as f:
                return {"path": os.path.abspath(path), "yaml": f.read()}
        except OSError as e:
            self.get_logger().warning(f"scenario_file {path}: {e}")
            return None

    def _own_scenario(self) -> dict[str, Any] | None:
        """The scenario of the recorder's own parameters (to choose its first topics only;
        never the bag's record), None if they do not validate."""
        try:
            return record.decode_values({k: v for k, v in declared_values(self).items()
                                         if k in scenario.PARAMETERS})
        except (scenario.ScenarioError, TypeError, ValueError):
            return None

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
            self.open_inbox()                 # a wait set is made for a fixed set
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
        self.unsubscribe(sub)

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

    # --- the run's scenario, from the nodes' sections ---------------------------------
    def _on_scenario_message(self, msg: String, _info: Any) -> None:
        if not self.sections.add(msg.data):
            return
        scenario_ = self.sections.scenario
        if scenario_ is not None:
            if not self._explicit_topics:
                self._set_topics(self._default_topics(scenario_), drop=True)
            if not self._clock_given and scenario_["clock_mode"] != self.clock_mode:
                self._use_clock_mode(scenario_["clock_mode"])
        if self.writer is not None:
            self._write_scenario_record()

    def _write_scenario_record(self) -> None:
        """A record of the sections there are, if they changed (the readers take the last)."""
        again = bool(self.sections.recorded)
        record_ = self.sections.new_record(bag_path=self.bag_path)
        if record_ is not None:
            self.writer.add_metadata(SCENARIO_METADATA, record_)
            if again:
                self.get_logger().info("scenario record written again with the sections of "
                                       + ", ".join(self.sections.recorded))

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

    def _should_open(self) -> bool:
        """Open once every expected section is in, or when data has waited
        :data:`timing.SECTIONS_AFTER_DATA_S` (then with the sections there are, or none: a later
        record completes it). Never labelled with a guess, data never long in memory only."""
        if self.sections.complete():
            return True
        return self._early_since is not None and \
            time.monotonic() - self._early_since >= timing.SECTIONS_AFTER_DATA_S

    def open_bag(self) -> None:
        """Open the bag with its scenario record (the plant's, else the recorder's own), then
        write what arrived before."""
        if self.writer is not None:
            return
        missing = self.sections.missing()
        if missing:
            self.get_logger().warning(
                f"opening the bag without the scenario sections of {', '.join(missing)} on "
                f"{self._scenario_topic}: they are written when they come"
                + ("" if PLANT_NODE in self.sections.by_section else
                   " (no plant section: without one, score and replay need --config)"))
        self.writer = BagWriter(self.bag_path, None, flush_interval_s=self.flush_interval_s,
                                overwrite=True)      # the file claimed at start
        self._write_scenario_record()
        self.writer.add_metadata(RECORDING_METADATA, {
            "node": self.get_fully_qualified_name(),
            "namespace": self.get_namespace(),
            "start_wall_time_ns": time.time_ns(),
            "clock_mode": self.clock_mode,
            "scenario_sections": ", ".join(self.sections.recorded),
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
        self.get_logger().info(f"bag opened: {self.bag_path} (scenario sections: "
                               f"{', '.join(self.sections.recorded) or 'none'}; {len(early)} "
                               "messages waited)")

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

    def _on_message(self, topic: str, data: bytes, info: dict[str, Any] | None) -> None:
        """Executor path (rare: only when the executor gets to a message first)."""
        self._record(topic, data, info or {})
        self.last_message_wall = time.monotonic()

    def _record(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        type_name = self._types.get(topic)
        if type_name is None:                 # unsubscribed meanwhile
            return
        if type_name == interfaces.CLOCK_TYPE and topic == self._clock_topic:
            self._sim_now = clock_ns_of_cdr(data, self._sim_now)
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
            self.writer.add_topic(topic, type_name, self.ledger.offered_qos(topic))
            self._registered.add(topic)
        self.writer.write(topic, data, now, info.get("source_timestamp") or now)
        if topic in self._stats_topics:
            try:
                text = deserialize_message(data, String).data
            except Exception:  # noqa: BLE001
                return
            self.statistics.add(text, lambda: self.ledger.node_of(topic, info))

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
            if self.sections.scenario is None and not self._explicit_topics:
                self._discover_channels()
            self.announcer.poll()
            self.ledger.note()
        if self.writer is not None:
            self.writer.maybe_flush()

    def run(self) -> int:
        while self.context.ok() and not stop_requested() and self.statistics.end_event is None:
            self.step(timing.POLL_S)
        if self.statistics.end_event is not None and not stop_requested():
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
        if self.statistics.end_event == "abort":
            self.get_logger().warning("the plant aborted the run: the bag holds what was "
                                      f"recorded; exit {EXIT_ABORTED}")
            self.exit_code = EXIT_ABORTED
        return self.exit_code

    def _drain_end(self) -> None:
        """After the plant's end of the run: record until every node with a statistics
        publisher has reported and the plant has left the graph (at most timing.END_DRAIN_S), then
        until nothing arrived for RECORDER_QUIET_S."""
        self.get_logger().info("the plant reported the end of the run "
                               f"({self.statistics.end_event}): recording the other nodes' "
                               "statistics")
        end = time.monotonic() + timing.END_DRAIN_S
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
                    f"finalizing after {timing.END_DRAIN_S:g} s without: "
                    + ", ".join(self._end_waits_for()))
        if not stop_requested():
            self.take_all()

    def _statistics_publishers(self) -> set[str]:
        present: set[str] = set()
        for topic in self._stats_topics:
            try:
                present |= {i.node_name for i in self.get_publishers_info_by_topic(topic)}
            except Exception:  # noqa: BLE001 - a graph lookup never stops the recording
                pass
        return present - {NODE_NAME_UNKNOWN}

    def _awaited_statistics(self) -> list[str]:
        """The nodes with a publisher on a recorded statistics topic that have not reported."""
        return self.statistics.awaited(self._statistics_publishers())

    def _end_waits_for(self) -> list[str]:
        """What the end of the run still waits for: the statistics of nodes with a publisher
        on a recorded statistics topic, and the plant's leaving the graph."""
        present = self._statistics_publishers()
        return self.statistics.awaited(present) + \
            ([f"{PLANT_NODE} to leave the graph"] if PLANT_NODE in present else [])

    # --- shutdown -----------------------------------------------------------------------
    def final_stats(self) -> dict[str, str]:
        """The ``pcac_ros.stats`` record: each node's last statistics + the recorder's."""
        return {**self.statistics.record(), NODE_NAME: json.dumps({
            "node": NODE_NAME, "message_counts": self.writer.message_counts,
            "messages_lost": self._lost, "flushes": self.writer.flush_count,
            "wall_duration_s": round(time.monotonic() - self._started, 6),
            **process_usage()})}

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
        """Finalize the bag (if not done yet) and release the runtime's handles; a claimed
        file that never became a bag (stopped while starting) is removed."""
        try:
            self.close_bag()
        finally:
            path = getattr(self, "bag_path", None)
            if getattr(self, "_claimed", False) and getattr(self, "writer", None) is None \
                    and os.path.isfile(path) and os.path.getsize(path) == 0:
                os.remove(path)
            super().close()


def main(args: list[str] | None = None) -> int:
    return ignore_late_stops(run_node(Recorder, args))


if __name__ == "__main__":
    sys.exit(main())
