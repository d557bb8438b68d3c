"""The run's interfaces as data: topic names, message types, QoS and bag metadata keys.

ROS-free (plain strings and dataclasses): the nodes turn :class:`QosSpec` into rclpy profiles
(:mod:`pcac_ros.graph.qos`), the bag writer into rosbag2's ``offered_qos_profiles`` text, and
scoring reads the same names. Every topic name is remappable at run time; code that receives a
topic name does not assume it equals one of these defaults.
"""
from __future__ import annotations

from dataclasses import dataclass

# --- topic names (docs/DESIGN.md, "Topics") -------------------------------------------------
#: sim time ``k T_s`` at each sample (lock-step only; published by the plant)
CLOCK = "/clock"
#: sampled output ``y_k``, one message per sample
Y = "/pcac/y"
#: controller output ``u_{k+1}``, one message per sample, answering ``y_k``
U = "/pcac/u"
#: disturbance ``w(i h)`` on the fine grid, every fine point once, in order
W = "/pcac/w"
#: intersample output ``y(i h)`` on the fine grid, every fine point once, in order, from ``y(0)``
Y_INTERSAMPLE = "/pcac/y_intersample"
#: every node's final statistics (JSON); the plant's carries the run's end ``event``
STATS = "/pcac/stats"
#: start handshake: each node's matched endpoints (JSON), not recorded
READY = "/pcac/ready"
#: the plant's run status (JSON ``{"node": "plant_sim", "event": "started" | "progress",
#: "step", "steps"}``), read by the launcher; not recorded
PROGRESS = "/pcac/progress"
#: each node's section of the run's scenario (JSON, :func:`pcac_ros.core.record.section_message`:
#: every parameter the node declares), latched, published by the plant, the disturbance and the
#: controller; the recorder stores their union as the bag's scenario
SCENARIO = "/pcac/scenario"

#: topics that stay global whatever a node's namespace (ROS requires ``/clock`` there)
GLOBAL_TOPICS: tuple[str, ...] = (CLOCK,)

#: the topics a run records, in a stable order (what the recorder records by default)
DEFAULT_TOPICS: tuple[str, ...] = (CLOCK, Y, U, W, Y_INTERSAMPLE, STATS)
#: the Float64 data topics of a run
DATA_TOPICS: tuple[str, ...] = (Y, U, W, Y_INTERSAMPLE)



def node_relative(topic: str) -> str:
    """The name a node creates an endpoint with: relative (``pcac/y``), so that the node's
    namespace (``-r __ns:=/robot1``) moves it (``/robot1/pcac/y``); global topics stay absolute."""
    return topic if topic in GLOBAL_TOPICS else topic.lstrip("/")


def in_namespace(topic: str, namespace: str) -> str:
    """The resolved name of a run topic for nodes in ``namespace`` (``/`` is the root)."""
    if topic in GLOBAL_TOPICS:
        return topic
    ns = namespace.rstrip("/")
    return f"{ns}/{topic.lstrip('/')}"


def channel_topics(topic: str, count: int) -> list[str]:
    """One topic per channel of a vector signal: ``[topic]`` for one channel (SISO names
    unchanged), else ``topic_1 .. topic_count`` (e.g. ``/pcac/y_1``, ``/pcac/y_2``)."""
    if count == 1:
        return [topic]
    return [f"{topic}_{j + 1}" for j in range(count)]


def run_channels(outputs: int = 1, inputs: int = 1, disturbances: int = 1,
                 namespace: str = "/") -> dict[str, list[str]]:
    """The topics of each signal of a run: ``{default topic: [channel topics]}`` for ``y``,
    ``u``, ``w`` and ``y_intersample`` (one per channel: p, m, l_w), resolved in
    ``namespace``. The one list of a run's signal topics: the plant and its start gate, the
    recorder, scoring and replay read it."""
    counts = {Y: outputs, U: inputs, W: disturbances, Y_INTERSAMPLE: outputs}
    return {t: [in_namespace(c, namespace) for c in channel_topics(t, n)]
            for t, n in counts.items()}


# --- message types -----------------------------------------------------------------------------
FLOAT64 = "std_msgs/msg/Float64"
STRING = "std_msgs/msg/String"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
TIME_TYPE = "builtin_interfaces/msg/Time"

#: default topic -> message type name
TOPIC_TYPES: dict[str, str] = {
    CLOCK: CLOCK_TYPE, Y: FLOAT64, U: FLOAT64, W: FLOAT64, Y_INTERSAMPLE: FLOAT64,
    STATS: STRING, READY: STRING, PROGRESS: STRING, SCENARIO: STRING,
}


# --- QoS -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class QosSpec:
    """A QoS profile in rosbag2's spelling (``keep_all``, ``reliable``, ``transient_local``)."""

    history: str
    depth: int
    reliability: str
    durability: str


#: data exchanges must lose nothing: reliable, keep everything until delivered (Fast DDS caps a
#: KEEP_ALL history at 5000 samples; a full writer refuses new samples until acknowledged)
DATA_QOS = QosSpec("keep_all", 0, "reliable", "volatile")
#: published once or rarely (statistics, readiness, progress): a late subscriber still gets it
LATCHED_QOS = QosSpec("keep_last", 10, "reliable", "transient_local")
#: what the recorder subscribes with
RECORD_QOS = QosSpec("keep_all", 1, "reliable", "volatile")

#: default topic -> QoS its publisher offers
TOPIC_QOS: dict[str, QosSpec] = {
    CLOCK: DATA_QOS, Y: DATA_QOS, U: DATA_QOS, W: DATA_QOS, Y_INTERSAMPLE: DATA_QOS,
    STATS: LATCHED_QOS, READY: LATCHED_QOS, PROGRESS: LATCHED_QOS, SCENARIO: LATCHED_QOS,
}

# --- bag metadata records ----------------------------------------------------------------------
#: every scenario parameter of the run, name -> text
SCENARIO_METADATA = "pcac_ros.scenario"
#: final statistics per node (JSON text), written when the bag is closed
STATS_METADATA = "pcac_ros.stats"
#: who recorded, when and how (written when the bag is opened)
RECORDING_METADATA = "pcac_ros.recording"
#: a bag written from an in-process run: scenario name and source
RUN_METADATA = "pcac_ros.run"
#: the scenario file the recorder was given: its path and text
SCENARIO_FILE_METADATA = "pcac_ros.scenario_file"
