"""MCAP recording and reading for pcac_ros runs (ROS-free: mcap, mcap_ros2, numpy, stdlib).

Writing (:class:`BagWriter`) produces files that rosbag2 tooling and third-party readers
treat as ordinary rosbag2 MCAP bags: header profile ``ros2``, ``ros2msg`` Schema records
with the complete message definitions (:mod:`pcac_ros.offline.schemas`), channels with
``message_encoding='cdr'`` and the ``offered_qos_profiles`` channel metadata (YAML text, as
rosbag2 writes it), CDR payloads exactly as they came off the wire.

Crash safety: the scenario parameters go into a Metadata record right at open (flushed and
fsynced before the first message), and every ``flush_interval_s`` the writer ends the chunk
in progress, writes it with its message indexes and fsyncs the file. A recorder killed
with SIGKILL therefore leaves a file that :func:`read_bag` reads up to the last flush
(``truncated=True``); only a clean :meth:`BagWriter.close` writes the summary and footer.

Reading (:func:`read_bag`) uses the ``mcap`` reader with the ``mcap_ros2`` decoder and
returns numpy arrays per topic (:class:`BagData`).
"""

from __future__ import annotations

import json
import os
import struct
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2.decoder import DecoderFactory

from pcac_ros.core import interfaces, record, scenario
from pcac_ros.core.interfaces import RECORDING_METADATA, SCENARIO_METADATA, STATS_METADATA
from pcac_ros.offline import schemas as T

try:
    from importlib.metadata import version as _pkg_version
    _MCAP_VERSION = _pkg_version("mcap")
except Exception:  # noqa: BLE001
    _MCAP_VERSION = "0"

__all__ = [
    "BagError", "BagTruncatedWarning", "BagWriter", "BagData", "TopicSeries", "read_bag",
    "require_topics", "qos_profile", "qos_profiles_yaml", "DEFAULT_QOS_PROFILE",
    "DEFAULT_QOS_YAML", "cdr_float64", "cdr_string", "cdr_clock", "metadata_value",
    "metadata_dict", "SCENARIO_METADATA", "STATS_METADATA", "RECORDING_METADATA", "LIBRARY",
    "MCAP_MAGIC", "run_topics", "run_channels", "bag_scenario", "scenario_topics",
    "claim_bag_file", "new_bag_file", "clock_ns_of_cdr",
]

MCAP_MAGIC = b"\x89MCAP0\r\n"
try:
    from pcac_ros import __version__ as _PCAC_VERSION
except ImportError:  # pragma: no cover
    _PCAC_VERSION = "0"
LIBRARY = f"pcac_ros/{_PCAC_VERSION} mcap-python/{_MCAP_VERSION}"

_CDR_LE = b"\x00\x01\x00\x00"  # CDR encapsulation header, little endian
_INFINITE_SEC = 9223372036     # rosbag2's spelling of an infinite rmw duration
_INFINITE_NSEC = 854775807


class BagError(Exception):
    """A bag cannot be read or written; the message names the file and the problem."""


class BagTruncatedWarning(UserWarning):
    """The bag was not finalized (no summary/footer); it was read up to the damage."""


# --- small helpers -----------------------------------------------------------------------

def cdr_float64(value: float) -> bytes:
    """CDR (little endian) serialization of ``std_msgs/msg/Float64``."""
    return _CDR_LE + struct.pack("<d", value)


def cdr_string(text: str) -> bytes:
    """CDR serialization of ``std_msgs/msg/String``."""
    raw = text.encode("utf-8")
    return _CDR_LE + struct.pack("<I", len(raw) + 1) + raw + b"\x00"


def cdr_clock(time_ns: int) -> bytes:
    """CDR serialization of ``rosgraph_msgs/msg/Clock`` at ``time_ns`` nanoseconds."""
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    return _CDR_LE + struct.pack("<iI", sec, nsec)


def clock_ns_of_cdr(data: bytes, default: int) -> int:
    """Time (ns) of a serialized ``rosgraph_msgs/msg/Clock`` (CDR, either endianness);
    ``default`` for a message too short to hold one."""
    if len(data) < 12:
        return default
    sec, nsec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


def metadata_value(value: Any) -> str:
    """Text form of a parameter value for a str->str metadata record.

    bool -> ``true``/``false``; float -> ``repr`` (round-trips exactly); int/str as is;
    sequences (incl. ``array.array``) -> JSON list; None -> ``''``.
    """
    if value is None:
        return ""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (int, str)):
        return str(value)
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    try:
        return json.dumps([v.item() if isinstance(v, np.generic) else v for v in value])
    except TypeError:
        return str(value)


def metadata_dict(values: Mapping[str, Any]) -> dict[str, str]:
    """Convert a mapping of parameter values to a str -> str metadata dict."""
    return {str(k): metadata_value(v) for k, v in values.items()}


def run_channels(params: Mapping[str, Any] | None = None,
                 namespace: str = "/") -> dict[str, list[str]]:
    """:func:`pcac_ros.core.interfaces.run_channels` of a validated scenario ``params`` (its
    p, m, l_w; None: SISO), resolved in ``namespace``."""
    if params is None:
        return interfaces.run_channels(namespace=namespace)
    return interfaces.run_channels(scenario.plant_output_count(params),
                                   scenario.plant_input_count(params),
                                   scenario.plant_disturbance_count(params), namespace)


def run_topics(params: Mapping[str, Any] | None = None, namespace: str = "/") -> list[str]:
    """The topics of a run, in :data:`~pcac_ros.core.interfaces.DEFAULT_TOPICS` order: the
    channels of :func:`run_channels`, ``/clock`` (stays global) and the stats topic, resolved
    in ``namespace``."""
    channels = run_channels(params, namespace)
    out: list[str] = []
    for topic in interfaces.DEFAULT_TOPICS:
        out += channels.get(topic, [interfaces.in_namespace(topic, namespace)])
    return out


def scenario_topics(bag: BagData, namespace: str | None = None) -> list[str]:
    """The bag's scenario topics with a message: ``pcac/scenario`` in any namespace (only
    ``namespace``'s if given), sorted."""
    if namespace:
        wanted = interfaces.in_namespace(interfaces.SCENARIO, "/" + namespace.strip("/"))
        return [wanted] if bag.count(wanted) else []
    return sorted(t for t in bag.topics
                  if (t == interfaces.SCENARIO or t.endswith(interfaces.SCENARIO)) and bag.count(t))


def bag_scenario(bag: BagData, namespace: str | None = None,
                 fallback: dict[str, Any] | None = None) -> tuple[dict[str, Any], str]:
    """The validated scenario of the run recorded in ``bag`` and where it came from.

    In this order: the ``pcac_ros.scenario`` metadata record (the pcac_ros recorder's, old
    bags included: :func:`pcac_ros.core.record.decode_record`); the nodes' section messages
    on a ``pcac/scenario`` topic, as ``ros2 bag record`` keeps them (any namespace, or
    ``namespace``'s: :func:`pcac_ros.core.record.scenario_from_messages`); ``fallback`` (the
    validated parameters of ``--config``).

    Raises
    ------
    BagError
        No source, several namespaces' scenarios and no ``namespace``, or an invalid scenario.
    """
    raw = bag.scenario
    if raw:
        try:
            return record.decode_record(raw), f"metadata record {SCENARIO_METADATA}"
        except scenario.ScenarioError as exc:
            raise BagError(f"{bag.path}: scenario metadata is invalid: {exc}") from None
    topics = scenario_topics(bag, namespace)
    if len(topics) > 1:
        raise BagError(f"{bag.path}: the scenarios of several namespaces are recorded "
                       f"({', '.join(topics)}): choose one with --namespace")
    if topics:
        topic = topics[0]
        try:
            return record.scenario_from_messages(bag.strings(topic)), f"topic {topic}"
        except ValueError as exc:        # ScenarioError is one
            raise BagError(f"{bag.path}: the scenario on {topic} is invalid: "
                           f"{exc}".replace("\n", " ")) from None
    if fallback is not None:
        return dict(fallback), "--config"
    raise BagError(f"{bag.path}: no scenario: no {SCENARIO_METADATA} metadata record and no "
                   f"message on a {interfaces.SCENARIO} topic (any namespace); give the run's "
                   "scenario file with --config")


def _duration(ns: int | None) -> dict[str, int]:
    if ns is None or ns < 0:
        return {"sec": _INFINITE_SEC, "nsec": _INFINITE_NSEC}
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def qos_profile(history: str = "keep_all", depth: int = 0, reliability: str = "reliable",
                durability: str = "volatile", deadline_ns: int | None = None,
                lifespan_ns: int | None = None, liveliness: str = "automatic",
                liveliness_lease_duration_ns: int | None = None,
                avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One QoS profile as rosbag2 stores it (policy names lower case; None = infinite)."""
    return {
        "history": str(history).lower(),
        "depth": int(depth),
        "reliability": str(reliability).lower(),
        "durability": str(durability).lower(),
        "deadline": _duration(deadline_ns),
        "lifespan": _duration(lifespan_ns),
        "liveliness": str(liveliness).lower(),
        "liveliness_lease_duration": _duration(liveliness_lease_duration_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """YAML text of a list of QoS profiles (the ``offered_qos_profiles`` channel metadata)."""
    if not profiles:
        return "[]"
    lines: list[str] = []
    for p in profiles:
        first = True
        for key in ("history", "depth", "reliability", "durability", "deadline", "lifespan",
                    "liveliness", "liveliness_lease_duration",
                    "avoid_ros_namespace_conventions"):
            val = p[key]
            lead = "- " if first else "  "
            first = False
            if isinstance(val, Mapping):
                lines.append(f"{lead}{key}:")
                lines.append(f'    sec: {int(val["sec"])}')
                lines.append(f'    nsec: {int(val["nsec"])}')
            elif isinstance(val, bool):
                lines.append(f'{lead}{key}: {"true" if val else "false"}')
            else:
                lines.append(f"{lead}{key}: {val}")
    return "\n".join(lines)


#: the profile the recorder subscribes with (reliable, keep all)
#: what a run's data publishers offer (:data:`pcac_ros.core.interfaces.DATA_QOS`)
DEFAULT_QOS_PROFILE = qos_profile(interfaces.DATA_QOS.history, interfaces.DATA_QOS.depth,
                                  interfaces.DATA_QOS.reliability,
                                  interfaces.DATA_QOS.durability)
DEFAULT_QOS_YAML = qos_profiles_yaml([DEFAULT_QOS_PROFILE])

_COMPRESSION = {
    "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE,
    "": CompressionType.NONE, None: CompressionType.NONE,
}


# --- writing ---------------------------------------------------------------------------

def _end_chunk(writer: McapWriter) -> None:
    """Force a chunk boundary: write the chunk in progress (+ message indexes) now."""
    writer.flush()                 # mcap >= 1.6 (pinned): ends the chunk, flushes


def claim_bag_file(path: str | os.PathLike, overwrite: bool = False) -> None:
    """Create ``path`` empty and exclusively (its directory too), so that an existing file --
    another recorder's as well -- is never replaced: raises FileExistsError unless
    ``overwrite``; OSError if it cannot be created. The writer then opens its own file."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    if overwrite:
        open(path, "ab").close()
    else:
        os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))


def new_bag_file(directory: str | os.PathLike = ".", prefix: str = "pcac_ros") -> str:
    """Claim a new bag name in ``directory``, timestamped as rosbag2 names its bags
    (``pcac_ros_2026_12_21-18_30_05.mcap``; ``_1``, ``_2`` ... within one second): two
    recorders started in the same second never get the same one."""
    stamp = time.strftime("%Y_%m_%d-%H_%M_%S")
    for n in range(10_000):
        path = os.path.join(os.fspath(directory), f"{prefix}_{stamp}{f'_{n}' if n else ''}.mcap")
        try:
            claim_bag_file(path)
            return path
        except FileExistsError:
            continue
    raise BagError(f"no free bag name {prefix}_{stamp}_N.mcap in {directory}")


class BagWriter:
    """Write a crash-safe rosbag2-style MCAP file.

    Parameters
    ----------
    path : str or PathLike
        Output file (parent directories are created; an existing file is replaced unless
        ``overwrite=False``).
    metadata : mapping, optional
        Scenario parameters (values converted with :func:`metadata_value`), written as Metadata
        record ``metadata_name`` immediately, before any message.
    metadata_name : str
        Name of that record (default ``"pcac_ros.scenario"``).
    chunk_size : int
        Uncompressed bytes after which a chunk is closed (64 KiB).
    flush_interval_s : float
        At most this long between chunk ends + fsync (0.5 s); checked on every :meth:`write`
        and by :meth:`maybe_flush`, which an idle recorder should call periodically. 0 flushes
        after every message (slow).
    compression : str
        ``"zstd"`` (default), ``"lz4"`` or ``"none"``: chunk compression.
    fsync : bool
        fsync after each flush (default True; False only for tests and benchmarks).
    library : str
        Header library string.
    """

    def __init__(self, path: str | os.PathLike, metadata: Mapping[str, Any] | None = None,
                 *, metadata_name: str = SCENARIO_METADATA, chunk_size: int = 64 * 1024,
                 flush_interval_s: float = 0.5, compression: str | None = "zstd",
                 fsync: bool = True, overwrite: bool = True, library: str = LIBRARY):
        self.path = os.fspath(path)
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be zstd, lz4 or none, not {compression!r}")
        if not overwrite and os.path.exists(self.path):
            raise BagError(f"{self.path}: file exists (refusing to overwrite)")
        parent = os.path.dirname(os.path.abspath(self.path))
        try:
            os.makedirs(parent, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as e:
            raise BagError(f"{self.path}: cannot create bag file: {e.strerror or e}") from e
        self.flush_interval_s = float(flush_interval_s)
        self._fsync = bool(fsync)
        self._writer = McapWriter(self._file, chunk_size=int(chunk_size),
                                  compression=_COMPRESSION[compression])
        self._writer.start(profile=T.PROFILE, library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._types: dict[str, str] = {}
        self._counts: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._pending = 0
        self._closed = False
        self._last_flush = time.monotonic()
        self.flush_count = 0
        self.message_count = 0
        self.metadata: dict[str, dict[str, str]] = {}
        if metadata is not None:
            self.add_metadata(metadata_name, metadata)
        self.flush(force=True)

    # context manager: close (finalize) even on exceptions
    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._counts)

    @property
    def topics(self) -> dict[str, str]:
        """Registered topic -> message type."""
        return dict(self._types)

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path}: bag is closed")

    def add_topic(self, topic: str, type_name: str | None = None,
                  qos_profiles: None | str | Sequence[Mapping[str, Any]] = None) -> int:
        """Register a channel (idempotent); returns the channel id.

        ``type_name`` defaults to :func:`pcac_ros.offline.schemas.type_for_topic`;
        ``qos_profiles`` is the offered QoS (YAML text or a list of :func:`qos_profile` dicts;
        default reliable, keep all).
        """
        self._check_open()
        if topic in self._channels:
            return self._channels[topic]
        type_name = T.normalize_type(type_name or T.type_for_topic(topic))
        if type_name not in self._schemas:
            try:
                text = T.schema_for(type_name)
            except (LookupError, OSError, ValueError) as e:
                raise BagError(f"{self.path}: no message definition for {type_name} "
                               f"(topic {topic}): {e}") from e
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=T.SCHEMA_ENCODING, data=text.encode("utf-8"))
        if qos_profiles is None:
            qos_text = DEFAULT_QOS_YAML
        elif isinstance(qos_profiles, str):
            qos_text = qos_profiles
        else:
            qos_text = qos_profiles_yaml(qos_profiles)
        cid = self._writer.register_channel(
            topic=topic, message_encoding=T.MESSAGE_ENCODING,
            schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": qos_text})
        self._channels[topic] = cid
        self._types[topic] = type_name
        self._counts[topic] = 0
        self._sequence[topic] = 0
        return cid

    def write(self, topic: str, data: bytes | bytearray | memoryview, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message; registers the topic on first use."""
        self._check_open()
        cid = self._channels.get(topic)
        if cid is None:
            cid = self.add_topic(topic)
        log_time_ns = int(log_time_ns)
        seq = self._sequence[topic]
        self._sequence[topic] = seq + 1
        self._writer.add_message(
            channel_id=cid, log_time=log_time_ns,
            data=data if isinstance(data, bytes) else bytes(data),
            publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
            sequence=seq & 0xFFFFFFFF)
        self._counts[topic] += 1
        self.message_count += 1
        self._pending += 1
        self.maybe_flush()

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Write a Metadata record now (str -> str; values converted) and flush it to disk."""
        self._check_open()
        md = metadata_dict(data)
        self._writer.add_metadata(name, md)
        self.metadata.setdefault(name, {}).update(md)
        self.flush(force=True)

    def maybe_flush(self, now: float | None = None) -> bool:
        """Flush if ``flush_interval_s`` passed since the last flush and data is pending."""
        if self._closed or not self._pending:
            return False
        now = time.monotonic() if now is None else now
        if now - self._last_flush >= self.flush_interval_s:
            self.flush()
            return True
        return False

    def _sync_file(self) -> None:
        """Push what was written to the OS and, unless disabled, to the disk."""
        self._file.flush()
        if self._fsync:
            try:
                os.fsync(self._file.fileno())
            except OSError:
                pass

    def flush(self, force: bool = False) -> None:
        """End the chunk in progress, write it with its indexes, flush and fsync the file."""
        if self._closed:
            return
        if self._pending or force:
            _end_chunk(self._writer)
            self._sync_file()
            self._pending = 0
            self.flush_count += 1
        self._last_flush = time.monotonic()

    def close(self, metadata: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        """Write ``metadata`` records (name -> dict), the summary and footer; close the file."""
        if self._closed:
            return
        try:
            for name, md in (metadata or {}).items():
                self.add_metadata(name, md)
            self._writer.finish()
            self._sync_file()
        finally:
            self._closed = True
            self._file.close()


# --- reading ---------------------------------------------------------------------------

@dataclass
class TopicSeries:
    """The messages of one topic, in recording (arrival) order.

    ``values``: float64 for Float64 topics, int64 nanoseconds for Clock, an object array of
    str for String, an object array of decoded messages otherwise.
    """

    topic: str
    type_name: str
    values: np.ndarray
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    offered_qos_profiles: str = ""

    def __len__(self) -> int:
        return len(self.values)


@dataclass
class BagData:
    """Everything :func:`read_bag` extracted from one MCAP file."""

    path: str
    profile: str
    library: str
    complete: bool                 # summary + footer present (cleanly closed)
    truncated: bool                # not complete: read up to the first damaged record
    warning: str | None         # explanation when truncated
    metadata: dict[str, dict[str, str]]
    topics: dict[str, TopicSeries]
    schemas: dict[str, tuple[str, str]] = field(default_factory=dict)  # type -> (enc, text)
    size: int = 0                  # file size in bytes
    bytes_read: int = 0            # offset up to which records were good

    def __contains__(self, topic: str) -> bool:
        return topic in self.topics

    def count(self, topic: str) -> int:
        """Number of messages on ``topic`` (0 if absent)."""
        s = self.topics.get(topic)
        return 0 if s is None else len(s)

    def series(self, topic: str) -> TopicSeries:
        try:
            return self.topics[topic]
        except KeyError:
            raise BagError(f'{self.path}: topic {topic} not in bag (topics: '
                           f'{", ".join(sorted(self.topics)) or "none"})') from None

    def values(self, topic: str) -> np.ndarray:
        """Message values of ``topic`` (float64 for Float64 topics)."""
        return self.series(topic).values

    def log_times(self, topic: str) -> np.ndarray:
        """Log times (ns, int64) of ``topic``."""
        return self.series(topic).log_time_ns

    def strings(self, topic: str) -> list[str]:
        return [str(v) for v in self.series(topic).values]

    @property
    def scenario(self) -> dict[str, str]:
        """The scenario parameters (Metadata record ``pcac_ros.scenario``)."""
        return dict(self.metadata.get(SCENARIO_METADATA, {}))

    @property
    def stats_messages(self) -> list[str]:
        """The JSON texts published on the stats topic (``/pcac/stats``)."""
        return self.strings(interfaces.STATS) if interfaces.STATS in self.topics else []

    @property
    def stats(self) -> dict[str, Any]:
        """Final stats per node: the ``pcac_ros.stats`` record (JSON-decoded), or, for a bag
        without it (truncated, or recorded by rosbag2), the stats messages keyed by their
        ``node`` field."""
        return self.stats_in("/")

    def stats_in(self, namespace: str = "/") -> dict[str, Any]:
        """:attr:`stats` of the run in ``namespace`` (its ``pcac/stats`` topic when the bag
        has no ``pcac_ros.stats`` record)."""
        rec = self.metadata.get(STATS_METADATA)
        out: dict[str, Any] = {}
        if rec:
            for k, v in rec.items():
                try:
                    out[k] = json.loads(v)
                except ValueError:
                    out[k] = v
            return out
        topic = interfaces.in_namespace(interfaces.STATS, namespace)
        texts = self.strings(topic) if topic in self.topics else []
        for i, text in enumerate(texts):
            try:
                obj = json.loads(text)
            except ValueError:
                obj = text
            key = obj.get("node") if isinstance(obj, dict) else None
            out[str(key) if key else f"stats_{i}"] = obj
        return out


def _decode_value(type_name: str, msg: Any) -> Any:
    if type_name in (interfaces.FLOAT64, interfaces.STRING):
        return msg.data
    if type_name == interfaces.CLOCK_TYPE:
        return int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)
    return msg


_DTYPES = {interfaces.FLOAT64: np.float64, interfaces.CLOCK_TYPE: np.int64}


class _Collector:
    """Accumulates decoded messages per channel."""

    def __init__(self, path: str):
        self.path = path
        self.factory = DecoderFactory()
        self.decoders: dict[int, Any] = {}
        self.vals: dict[str, list] = {}
        self.logt: dict[str, list] = {}
        self.pubt: dict[str, list] = {}
        self.types: dict[str, str] = {}
        self.qos: dict[str, str] = {}
        self.schemas: dict[str, tuple[str, str]] = {}
        self.metadata: dict[str, dict[str, str]] = {}

    def channel(self, channel: Channel, schema: Schema | None) -> None:
        topic = channel.topic
        if topic not in self.vals:
            self.vals[topic], self.logt[topic], self.pubt[topic] = [], [], []
        self.types[topic] = schema.name if schema is not None else ""
        self.qos[topic] = channel.metadata.get("offered_qos_profiles", "")
        if schema is not None:
            self.schemas[schema.name] = (schema.encoding,
                                         schema.data.decode("utf-8", "replace"))

    def message(self, schema: Schema | None, channel: Channel, message: Message) -> None:
        dec = self.decoders.get(channel.id)
        if dec is None:
            self.channel(channel, schema)
            dec = self.factory.decoder_for(channel.message_encoding, schema)
            if dec is None:
                raise BagError(
                    f"{self.path}: cannot decode topic {channel.topic}: encoding "
                    f"{channel.message_encoding!r}, schema "
                    f"{schema.encoding if schema else None!r} (need cdr + ros2msg)")
            self.decoders[channel.id] = dec
        topic = channel.topic
        self.vals[topic].append(_decode_value(self.types[topic], dec(message.data)))
        self.logt[topic].append(message.log_time)
        self.pubt[topic].append(message.publish_time)

    def add_metadata(self, rec: Metadata) -> None:
        self.metadata.setdefault(rec.name, {}).update(rec.metadata)

    def series(self) -> dict[str, TopicSeries]:
        out = {}
        for topic in self.vals:
            tname = self.types[topic]
            dtype = _DTYPES.get(tname)
            if dtype is not None:
                vals = np.asarray(self.vals[topic], dtype=dtype)
            else:
                vals = np.empty(len(self.vals[topic]), dtype=object)
                vals[:] = self.vals[topic]
            out[topic] = TopicSeries(
                topic=topic, type_name=tname, values=vals,
                log_time_ns=np.asarray(self.logt[topic], dtype=np.int64),
                publish_time_ns=np.asarray(self.pubt[topic], dtype=np.int64),
                offered_qos_profiles=self.qos[topic])
        return out


ROSBAG2_METADATA = "metadata.yaml"


def _rosbag2_target(p: str) -> str | None:
    """What the rosbags reader reads for ``p`` (None: an MCAP file for :func:`_read_mcap`).

    A rosbag2 directory (``metadata.yaml``) in sqlite3 storage or split into several files;
    a ``.db3`` file; a directory without ``metadata.yaml`` (recording not finished) holding
    one ``.db3`` (the database itself lists its topics). A rosbag2 directory with one
    ``.mcap`` is read as that file: the same numbers, and a cut-off file is still read.
    """
    if os.path.isfile(p):
        return p if p.endswith(".db3") else None
    meta_path = os.path.join(p, ROSBAG2_METADATA)
    if os.path.isfile(meta_path):
        try:
            with open(meta_path, encoding="utf-8") as f:
                info = (yaml.safe_load(f) or {}).get("rosbag2_bagfile_information", {})
        except (OSError, yaml.YAMLError, AttributeError) as exc:
            raise BagError(f"{p}/{ROSBAG2_METADATA}: unreadable rosbag2 metadata: "
                           f"{exc}".replace("\n", " ")) from None
        files = info.get("relative_file_paths") or []
        if info.get("storage_identifier") == "mcap" and len(files) == 1:
            return None
        return p
    db3 = sorted(f for f in os.listdir(p) if f.endswith(".db3"))
    if len(db3) == 1 and not any(f.endswith(".mcap") for f in os.listdir(p)):
        return os.path.join(p, db3[0])
    return None


def _resolve_path(path: str | os.PathLike) -> str:
    p = os.fspath(path)
    if os.path.isdir(p):  # a rosbag2 directory holding one .mcap file
        files = sorted(f for f in os.listdir(p) if f.endswith(".mcap"))
        if len(files) != 1:
            raise BagError(f"{p}: is a directory with {len(files)} .mcap files and no "
                           f"{ROSBAG2_METADATA} (need a rosbag2 bag or exactly 1 .mcap)")
        p = os.path.join(p, files[0])
    if not os.path.exists(p):
        raise BagError(f"{p}: no such bag file")
    return p


def _cdr_float64(data: bytes) -> float:
    """``std_msgs/msg/Float64`` from CDR without a type store (the bulk of a run's messages)."""
    return struct.unpack_from("<d" if data[1] == 1 else ">d", data, 4)[0]


def _read_rosbag2(p: str) -> BagData:
    """A rosbag2 bag through the rosbags reader: log time = rosbag2's receive timestamp,
    messages in its (time) order; the CDR decoded with rosbags' type store (Float64 directly).
    A type the store does not know keeps its raw CDR bytes."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    vals: dict[str, list] = {}
    times: dict[str, list] = {}
    types: dict[str, str] = {}
    schemas: dict[str, tuple[str, str]] = {}
    try:
        reader = Reader(p)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags' errors name the file and the problem
        raise BagError(f"{p}: not a readable rosbag2 bag: {type(exc).__name__}: "
                       f"{exc}".replace("\n", " ")) from None
    try:
        for conn in reader.connections:
            vals.setdefault(conn.topic, [])
            times.setdefault(conn.topic, [])
            types[conn.topic] = conn.msgtype
            if conn.msgdef is not None and conn.msgdef.data:
                schemas[conn.msgtype] = ("ros2msg", conn.msgdef.data)
        for conn, timestamp, data in reader.messages():
            tname = conn.msgtype
            if tname == interfaces.FLOAT64:
                value: Any = _cdr_float64(data)
            elif tname in store.types:
                value = _decode_value(tname, store.deserialize_cdr(data, tname))
            else:
                value = bytes(data)
            vals[conn.topic].append(value)
            times[conn.topic].append(timestamp)
        library = f"rosbag2 (read by rosbags; ROS distro {reader.ros_distro or 'not given'})"
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - damaged storage
        raise BagError(f"{p}: damaged rosbag2 bag: {type(exc).__name__}: "
                       f"{exc}".replace("\n", " ")) from None
    finally:
        reader.close()
    topics = {}
    for topic, items in vals.items():
        dtype = _DTYPES.get(types[topic])
        if dtype is not None:
            arr = np.asarray(items, dtype=dtype)
        else:
            arr = np.empty(len(items), dtype=object)
            arr[:] = items
        t = np.asarray(times[topic], dtype=np.int64)
        topics[topic] = TopicSeries(topic=topic, type_name=types[topic], values=arr,
                                    log_time_ns=t, publish_time_ns=t.copy())
    size = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(p) for f in fs) \
        if os.path.isdir(p) else os.path.getsize(p)
    return BagData(path=p, profile="ros2", library=library, complete=True, truncated=False,
                   warning=None, metadata={}, topics=topics, schemas=schemas, size=size,
                   bytes_read=size)


def _read_complete(path: str, f) -> tuple[str, str, _Collector]:
    reader = SeekingReader(f, validate_crcs=True)
    summary = reader.get_summary()
    if summary is None:
        raise McapError("footer has no summary")
    header = reader.get_header()
    col = _Collector(path)
    for ch in summary.channels.values():  # include channels that have no messages
        col.channel(ch, summary.schemas.get(ch.schema_id))
    for rec in reader.iter_metadata():
        col.add_metadata(rec)
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        col.message(schema, channel, message)
    return header.profile, header.library, col


def _read_stream(path: str, f) -> tuple[str, str, _Collector, int, str | None, bool]:
    """Sequential read that stops at the first damaged record.

    Returns profile, library, collector, good offset, error text (None if clean), saw_footer.
    """
    col = _Collector(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    profile = library = ""
    good = 0
    error: str | None = None
    footer = False
    f.seek(0)
    try:
        for rec in StreamReader(f, validate_crcs=True).records:
            name = type(rec).__name__
            if name == "Header":
                profile, library = rec.profile, rec.library
            elif name == "Schema":
                schemas[rec.id] = rec
            elif name == "Channel":
                channels[rec.id] = rec
                col.channel(rec, schemas.get(rec.schema_id))
            elif name == "Message":
                ch = channels.get(rec.channel_id)
                if ch is None:
                    raise McapError(f"message on unknown channel id {rec.channel_id}")
                col.message(schemas.get(ch.schema_id), ch, rec)
            elif name == "Metadata":
                col.add_metadata(rec)
            elif name == "Footer":
                footer = True
            good = f.tell()
    except BagError:
        raise
    except Exception as e:  # noqa: BLE001 - any damage ends the readable part
        if isinstance(e, (struct.error, EOFError)) or type(e).__name__ == "EndOfFile":
            error = f"file ends inside a record after byte {good}"
        else:
            error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
    return profile, library, col, good, error, footer


def read_bag(path: str | os.PathLike, *, warn: bool = True) -> BagData:
    """Read a bag: a pcac_ros MCAP file, an MCAP file or directory written by rosbag2, or a
    rosbag2 bag in sqlite3 storage (directory with ``metadata.yaml``, or its ``.db3``).

    A cleanly closed bag is read through its summary (``complete=True``). A bag without a
    valid summary/footer (recorder killed) or with a damaged record is read sequentially up
    to the first damaged record: ``truncated=True`` and ``warning`` says what was lost (a
    :class:`BagTruncatedWarning` is also issued unless ``warn=False``).

    Raises
    ------
    BagError
        Missing, empty or non-MCAP file, or undecodable channels.
    """
    p0 = os.fspath(path)
    if os.path.exists(p0):
        target = _rosbag2_target(p0)
        if target is not None:
            return _read_rosbag2(target)
    p = _resolve_path(path)
    size = os.path.getsize(p)
    if size == 0:
        raise BagError(f"{p}: empty file (0 bytes): the recorder never wrote to it")
    with open(p, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            kind = "text" if head and all(32 <= b < 127 or b in (9, 10, 13) for b in head) \
                else "binary"
            raise BagError(f"{p}: not an MCAP file (first bytes {head!r} look like {kind} "
                           f"data, expected the MCAP magic {MCAP_MAGIC!r})")
        f.seek(max(len(MCAP_MAGIC), size - len(MCAP_MAGIC)))
        tail_ok = size >= 2 * len(MCAP_MAGIC) and f.read() == MCAP_MAGIC
        complete_error: str | None = None
        if tail_ok:
            try:
                f.seek(0)
                profile, library, col = _read_complete(p, f)
                good, footer, error = size, True, None
            except BagError:
                raise
            except Exception as e:  # noqa: BLE001 - damaged summary or chunk: stream instead
                complete_error = f"{type(e).__name__}: {e}"
                tail_ok = False
        if not tail_ok:
            profile, library, col, good, error, footer = _read_stream(p, f)
            if profile == "" and not col.vals and not col.metadata:
                raise BagError(f"{p}: truncated MCAP file: it ends inside its header record "
                               f"({size} bytes; {error or complete_error})")
    complete = tail_ok
    warning = None
    if not complete:
        why = complete_error or error or "no footer"
        warning = (f"{p}: bag was not finalized (no MCAP summary/footer: the recorder was "
                   f"probably killed or the file is damaged: {why}); read "
                   f"{sum(len(v) for v in col.vals.values())} messages from the first "
                   f"{good} of {size} bytes; messages after the last flush are lost")
        if warn:
            warnings.warn(warning, BagTruncatedWarning, stacklevel=2)
    return BagData(path=p, profile=profile, library=library, complete=complete,
                   truncated=not complete, warning=warning, metadata=col.metadata,
                   topics=col.series(), schemas=col.schemas, size=size, bytes_read=good)


def require_topics(bag: BagData, topics: Iterable[str], min_messages: int = 1) -> None:
    """Raise :class:`BagError` unless every topic has at least ``min_messages`` messages."""
    missing = []
    for t in topics:
        n = bag.count(t)
        if n < min_messages:
            missing.append(f'{t} ({"not recorded" if t not in bag.topics else f"{n} messages"})')
    if missing:
        present = ", ".join(f"{t} ({bag.count(t)})" for t in sorted(bag.topics)) or "none"
        note = " [bag is truncated]" if bag.truncated else ""
        raise BagError(f'{bag.path}: missing required topics: {", ".join(missing)}; '
                       f'present: {present}{note}')
