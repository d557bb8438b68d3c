"""Tests of pcac_ros.offline.bag, pcac_ros.offline.schemas and the recorder node.

Pure tests exercise BagWriter/read_bag without ROS. The recorder tests start real separate
processes (a small rclpy publisher and ``python -m pcac_ros.graph.nodes.recorder``), each test
with its own ROS_DOMAIN_ID (150..230, never 0) and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
and check the bags with two independent readers: ``mcap`` + ``mcap_ros2`` and
``rosbags.highlevel.AnyReader``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import exit_code, logs
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pcac_ros.core import interfaces
from pcac_ros.core.record import decode_record
from pcac_ros.offline import bag as B
from pcac_ros.offline import schemas as T

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable

# --------------------------------------------------------------------------- helpers

_HELD_DOMAIN_LOCKS: list[int] = []      # flock fds, kept for the session (pytest -n workers)


def _free_domain() -> int:
    """An id of 150..230 that no other test process holds (ros_env's lock files)."""
    from pcac_ros.graph import ros_env as policy
    taken = policy.lock_free_domain(range(150, 231))
    if taken is None:
        pytest.skip("every ROS domain id 150..230 is locked")
    _HELD_DOMAIN_LOCKS.append(taken[1])
    return taken[0]


def ros_env() -> dict:
    """Environment for one ROS test: its own domain id, localhost-only discovery."""
    env = os.environ.copy()
    env["ROS_DOMAIN_ID"] = str(_free_domain())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"]
                                     if env.get("PYTHONPATH") else "")
    env.pop("ROS_STATIC_PEERS", None)
    return env


def read_with_mcap(path) -> dict:
    """Independent reader 1: mcap SeekingReader + mcap_ros2 decoder."""
    out = {"topics": {}, "metadata": {}}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out["header"] = reader.get_header()
        summary = reader.get_summary()
        out["summary"] = summary
        for md in reader.iter_metadata():
            out["metadata"][md.name] = dict(md.metadata)
        for schema, channel, msg, dec in reader.iter_decoded_messages(log_time_order=False):
            out["topics"].setdefault(channel.topic, []).append((msg.log_time, dec))
    return out


def read_with_rosbags(path) -> dict:
    """Independent reader 2: rosbags AnyReader (types from the bag's own schemas)."""
    from rosbags.highlevel import AnyReader
    out = {"topics": {}, "connections": {}}
    with AnyReader([Path(path)]) as reader:
        for c in reader.connections:
            out["connections"][c.topic] = c
        for conn, ts, raw in reader.messages(connections=reader.connections):
            out["topics"].setdefault(conn.topic, []).append(
                (ts, reader.deserialize(raw, conn.msgtype)))
    return out


def wait_for_text(path: Path, text: str, timeout: float, proc=None) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        content = path.read_text(errors="replace") if path.exists() else ""
        if text in content:
            return content
        if proc is not None and proc.poll() is not None:
            break
        time.sleep(0.05)
    content = path.read_text(errors="replace") if path.exists() else ""
    raise AssertionError(f"{text!r} not seen in {path} within {timeout}s:\n{content}")


# A stand-in for plant_sim/controller: per sample k it publishes /clock = k*T, y = k, u = -k
# and `fine` fine-grid values on w and y_intersample; at the end one stats String.
PUBLISHER = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from rclpy.duration import Duration
    from pcac_ros.diagnostics import dump_stacks_on_sigusr1
    from pcac_ros.graph.runtime.teardown import teardown_guard
    dump_stacks_on_sigusr1()          # the test's report on a timeout
    from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy
    from std_msgs.msg import Float64, String
    from rosgraph_msgs.msg import Clock

    samples, fine, rate = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    name_in_stats = len(sys.argv) < 5 or sys.argv[4] != 'anonymous'
    T_NS = 100_000_000
    rclpy.init()
    node = rclpy.create_node('testpub')
    q = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                   reliability=ReliabilityPolicy.RELIABLE)
    pubs = {t: node.create_publisher(Float64, t, q)
            for t in ('/pcac/y', '/pcac/u', '/pcac/w', '/pcac/y_intersample')}
    clock = node.create_publisher(Clock, '/clock', q)
    stats = node.create_publisher(String, '/pcac/stats', q)
    allpubs = list(pubs.values()) + [clock, stats]

    def publish(pub, msg):
        while True:  # KEEP_ALL: publish() raises if the reader lags > resource limits
            try:
                pub.publish(msg)
                return
            except Exception:
                time.sleep(0.001)

    t0 = time.monotonic()
    while any(p.get_subscription_count() < 1 for p in allpubs):
        if time.monotonic() - t0 > 30:
            sys.exit('no subscriber matched')
        time.sleep(0.02)
    time.sleep(0.2)
    print('publishing', time.time(), flush=True)
    start = time.monotonic()
    for k in range(samples):
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(k * T_NS, 10**9)
        publish(clock, c)
        publish(pubs['/pcac/y'], Float64(data=float(k)))
        publish(pubs['/pcac/u'], Float64(data=-float(k)))
        for i in range(fine):
            publish(pubs['/pcac/w'], Float64(data=k + i / fine))
            publish(pubs['/pcac/y_intersample'], Float64(data=-(k + i / fine)))
        if k % 10 == 9:
            print('sent', k + 1, flush=True)
        if rate > 0:
            delay = start + (k + 1) / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    st = {'samples': samples}
    if name_in_stats:
        st['node'] = 'testpub'
    publish(stats, String(data=json.dumps(st)))
    for p in allpubs:
        p.wait_for_all_acked(Duration(seconds=20))
    if not name_in_stats:
        # an anonymous message is keyed by its publisher's node name, which rclpy of Jazzy
        # learns from discovery only while the publisher is in the graph; under load that
        # takes longer than this script's life would otherwise be (CI on Jazzy, 2 workers)
        time.sleep(1.0)
    print('done', time.time(), flush=True)
    with teardown_guard('testpub', lambda: 0):   # bounded, like the nodes' (one CI hang)
        node.destroy_node()
        rclpy.shutdown()
""")


def expected_series(samples: int, fine: int) -> dict:
    return {
        interfaces.CLOCK: [k * 100_000_000 for k in range(samples)],
        interfaces.Y: [float(k) for k in range(samples)],
        interfaces.U: [-float(k) for k in range(samples)],
        interfaces.W: [k + i / fine for k in range(samples) for i in range(fine)],
        interfaces.Y_INTERSAMPLE: [-(k + i / fine) for k in range(samples) for i in range(fine)],
    }


def start_recorder(tmp_path: Path, env: dict, procs: list, extra: list | None = None,
                   params_file: Path | None = None, bag_name="run.mcap"):
    bag = tmp_path / bag_name
    log = tmp_path / (bag_name + ".log")
    cmd = [PY, "-m", "pcac_ros.graph.nodes.recorder", "--ros-args", "-p", f"bag_path:={bag}"]
    for p in extra or []:
        cmd += ["-p", p]
    if params_file is not None:
        cmd += ["--params-file", str(params_file)]
    with open(log, "wb") as logf:
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=logf, stderr=subprocess.STDOUT)
    proc.log_path, proc.dumps_on_usr1 = log, True
    procs.append(proc)
    wait_for_text(log, B_READY, 60, proc)
    return proc, bag, log


B_READY = "recorder ready"


def start_publisher(tmp_path: Path, env: dict, procs: list, samples: int, fine: int,
                    rate: float, *extra: str):
    script = tmp_path / "testpub.py"
    script.write_text(PUBLISHER)
    out = tmp_path / "testpub.log"
    with open(out, "wb") as f:
        proc = subprocess.Popen([PY, str(script), str(samples), str(fine), str(rate), *extra],
                                cwd=REPO, env=env, stdout=f, stderr=subprocess.STDOUT)
    proc.log_path, proc.dumps_on_usr1 = out, True
    procs.append(proc)
    return proc, out


def write_sample_bag(path, samples=200, fine=10, metadata=None, **kw) -> dict:
    exp = expected_series(samples, fine)
    with B.BagWriter(path, metadata if metadata is not None else {"T_s": 0.1, "N": fine},
                     **kw) as w:
        for k in range(samples):
            t = k * 100_000_000
            w.write(interfaces.CLOCK, B.cdr_clock(t), t)
            w.write(interfaces.Y, B.cdr_float64(exp[interfaces.Y][k]), t)
            w.write(interfaces.U, B.cdr_float64(exp[interfaces.U][k]), t)
            for i in range(fine):
                w.write(interfaces.W, B.cdr_float64(exp[interfaces.W][k * fine + i]), t)
                w.write(interfaces.Y_INTERSAMPLE, B.cdr_float64(exp[interfaces.Y_INTERSAMPLE][k * fine + i]), t)
        w.write(interfaces.STATS, B.cdr_string(json.dumps({"node": "plant_sim", "misses": 0})),
                samples * 100_000_000)
        w.close({B.STATS_METADATA: {"plant_sim": json.dumps({"misses": 0})}})
    return exp


# --------------------------------------------------------------------------- topics.py

def test_topic_constants():
    assert (interfaces.Y, interfaces.U, interfaces.W, interfaces.Y_INTERSAMPLE, interfaces.STATS, interfaces.CLOCK) == (
        "/pcac/y", "/pcac/u", "/pcac/w", "/pcac/y_intersample", "/pcac/stats", "/clock")
    assert interfaces.FLOAT64 == "std_msgs/msg/Float64"
    assert interfaces.CLOCK_TYPE == "rosgraph_msgs/msg/Clock"
    assert interfaces.STRING == "std_msgs/msg/String"
    assert interfaces.TOPIC_TYPES[interfaces.CLOCK] == interfaces.CLOCK_TYPE and interfaces.TOPIC_TYPES[interfaces.STATS] == interfaces.STRING
    assert set(interfaces.DEFAULT_TOPICS) <= set(interfaces.TOPIC_TYPES)
    assert T.type_for_topic("/ns/pcac/stats") == interfaces.STRING
    assert T.type_for_topic("/sim/clock") == interfaces.CLOCK_TYPE
    assert T.type_for_topic("/other/y") == interfaces.FLOAT64
    assert T.parse_topic_spec("/x:std_msgs/String") == ("/x", interfaces.STRING)


def test_schema_texts_are_rosbag2_ros2msg():
    clock = T.SCHEMAS[interfaces.CLOCK_TYPE]
    sep = "\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\n"
    assert sep in clock
    top, dep = clock.split(sep)
    assert top.rstrip().endswith("builtin_interfaces/Time clock")
    assert "int32 sec" in dep and "uint32 nanosec" in dep
    assert top.startswith("# This message communicates the current time.")
    assert T.SCHEMAS[interfaces.FLOAT64].rstrip().endswith("float64 data")
    assert T.SCHEMAS[interfaces.STRING].rstrip().endswith("string data")
    assert "# It is deprecated as of Foxy" in T.SCHEMAS[interfaces.FLOAT64]
    # the hard-coded fallback (Kilted's texts) has the fields of what the installed wheels
    # ship; the texts are equal on Kilted (Jazzy's comments differ: a bag records the installed
    # texts, as rosbag2 of that distro does)
    def fields(text):
        return [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    for t in T.SCHEMAS:
        assert fields(T.SCHEMAS[t]) == fields(T.BUILTIN_SCHEMAS[t]), t
    import importlib.metadata
    try:
        importlib.metadata.version("ros-kilted-rclpy")
        kilted = True
    except importlib.metadata.PackageNotFoundError:
        kilted = False
    if kilted:
        assert T.SCHEMAS == T.BUILTIN_SCHEMAS
        for t in (interfaces.FLOAT64, interfaces.STRING, interfaces.CLOCK_TYPE):
            path = T.find_msg_file(t)
            if path is not None:
                assert Path(path).read_text() == T.BUILTIN_MSG_TEXTS[t]


def test_topics_and_bag_do_not_import_rclpy():
    code = ('import sys; import pcac_ros.offline.schemas, pcac_ros.offline.bag; '
            'bad = [m for m in sys.modules if m.split(".")[0] in ("rclpy", "rosidl_runtime_py")]; '
            'sys.exit("imported: %s" % bad if bad else 0)')
    r = subprocess.run([PY, "-c", code], cwd=REPO, capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert r.returncode == 0, r.stderr + r.stdout


# --------------------------------------------------------------------------- BagWriter

def test_cdr_helpers_match_mcap_ros2_decoding(tmp_path):
    path = tmp_path / "cdr.mcap"
    with B.BagWriter(path, {}) as w:
        w.write(interfaces.W, B.cdr_float64(-1.25e-3), 1)
        w.write(interfaces.STATS, B.cdr_string('héllo {"a": 1}'), 2)
        w.write(interfaces.CLOCK, B.cdr_clock(3_500_000_001), 3)
    bag = B.read_bag(path)
    assert bag.values(interfaces.W).tolist() == [-1.25e-3]
    assert bag.strings(interfaces.STATS) == ['héllo {"a": 1}']
    assert bag.values(interfaces.CLOCK).tolist() == [3_500_000_001]
    # same bytes as rclpy's serializer (checked once against rclpy in development)
    assert B.cdr_float64(1.5).hex() == "00010000000000000000f83f"
    assert B.cdr_string("abc").hex() == "000100000400000061626300"
    assert B.cdr_clock(3_000_000_005).hex() == "000100000300000005000000"


def test_writer_roundtrip_all_readers(tmp_path):
    path = tmp_path / "rt.mcap"
    exp = write_sample_bag(path, metadata={"T_s": 0.1, "controller": "pcac", "flag": True,
                                           "list": [1, 2], "name": "x"})
    bag = B.read_bag(path)
    assert bag.complete and not bag.truncated and bag.warning is None
    assert bag.profile == "ros2" and bag.library.startswith("pcac_ros")
    for topic, vals in exp.items():
        assert bag.values(topic).tolist() == vals, topic
    assert bag.values(interfaces.W).dtype == np.float64
    assert bag.log_times(interfaces.Y).tolist() == exp[interfaces.CLOCK]
    assert bag.scenario == {"T_s": "0.1", "controller": "pcac", "flag": "true",
                            "list": "[1, 2]", "name": "x"}
    assert bag.stats == {"plant_sim": {"misses": 0}}
    assert bag.stats_messages == [json.dumps({"node": "plant_sim", "misses": 0})]
    assert bag.topics[interfaces.W].type_name == interfaces.FLOAT64
    assert "reliability: reliable" in bag.topics[interfaces.W].offered_qos_profiles

    m = read_with_mcap(path)
    assert m["header"].profile == "ros2"
    assert set(m["metadata"]) == {B.SCENARIO_METADATA, B.STATS_METADATA}
    assert m["metadata"][B.SCENARIO_METADATA]["T_s"] == "0.1"
    for ch in m["summary"].channels.values():
        assert ch.message_encoding == "cdr"
        assert "offered_qos_profiles" in ch.metadata
        schema = m["summary"].schemas[ch.schema_id]
        assert schema.encoding == "ros2msg"
        assert schema.data.decode() == T.SCHEMAS[schema.name]
    assert [d.data for _, d in m["topics"][interfaces.W]] == exp[interfaces.W]
    assert [d.clock.sec * 10**9 + d.clock.nanosec for _, d in m["topics"][interfaces.CLOCK]] == \
        exp[interfaces.CLOCK]
    assert m["summary"].statistics.message_count == sum(len(v) for v in exp.values()) + 1

    r = read_with_rosbags(path)
    assert [d.data for _, d in r["topics"][interfaces.Y_INTERSAMPLE]] == exp[interfaces.Y_INTERSAMPLE]
    assert [d.clock.sec for _, d in r["topics"][interfaces.CLOCK]] == [t // 10**9 for t in exp[interfaces.CLOCK]]
    assert r["topics"][interfaces.STATS][0][1].data == json.dumps({"node": "plant_sim", "misses": 0})
    conn = r["connections"][interfaces.W]
    assert conn.msgtype == interfaces.FLOAT64
    assert conn.ext.serialization_format == "cdr"
    qos = conn.ext.offered_qos_profiles
    assert len(qos) == 1 and qos[0].reliability.name == "RELIABLE"
    assert qos[0].history.name == "KEEP_ALL"
    assert r["connections"][interfaces.CLOCK].msgdef.data == T.SCHEMAS[interfaces.CLOCK_TYPE]


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_writer_compressions_readable(tmp_path, compression):
    path = tmp_path / f"c_{compression}.mcap"
    exp = write_sample_bag(path, samples=50, compression=compression)
    assert B.read_bag(path).values(interfaces.W).tolist() == exp[interfaces.W]
    assert [d.data for _, d in read_with_rosbags(path)["topics"][interfaces.W]] == exp[interfaces.W]


def test_qos_yaml_parsed_by_rosbags():
    from rosbags.rosbag2.metadata import parse_qos
    text = B.qos_profiles_yaml([
        B.qos_profile(),
        B.qos_profile(history="keep_last", depth=10, reliability="best_effort",
                      durability="transient_local", deadline_ns=1_500_000_000),
    ])
    q = parse_qos(text)
    assert [x.history.name for x in q] == ["KEEP_ALL", "KEEP_LAST"]
    assert [x.reliability.name for x in q] == ["RELIABLE", "BEST_EFFORT"]
    assert q[1].durability.name == "TRANSIENT_LOCAL" and q[1].depth == 10
    assert (q[1].deadline.sec, q[1].deadline.nsec) == (1, 500_000_000)
    assert (q[0].deadline.sec, q[0].deadline.nsec) == (9223372036, 854775807)


def test_metadata_on_disk_right_at_open(tmp_path):
    path = tmp_path / "open.mcap"
    w = B.BagWriter(path, {"T_s": 0.05, "seed": 7})
    try:
        snap = tmp_path / "snap.mcap"
        shutil.copyfile(path, snap)  # what a SIGKILL right now would leave
        bag = B.read_bag(snap, warn=False)
        assert bag.truncated and not bag.complete
        assert bag.scenario == {"T_s": "0.05", "seed": "7"}
        assert bag.topics == {}
        w.add_metadata("pcac_ros.extra", {"a": 1})
        shutil.copyfile(path, snap)
        assert B.read_bag(snap, warn=False).metadata["pcac_ros.extra"] == {"a": "1"}
    finally:
        w.close()
    assert B.read_bag(path).complete


def test_periodic_flush_makes_data_durable(tmp_path):
    path = tmp_path / "flush.mcap"
    w = B.BagWriter(path, {"x": 1}, flush_interval_s=0.05)
    try:
        for i in range(100):
            w.write(interfaces.W, B.cdr_float64(i), i)
        snap = tmp_path / "snap.mcap"
        shutil.copyfile(path, snap)
        before = B.read_bag(snap, warn=False).count(interfaces.W)
        time.sleep(0.06)
        assert w.maybe_flush()  # an idle recorder calls this from its loop
        assert not w.maybe_flush()  # nothing pending
        shutil.copyfile(path, snap)
        with pytest.warns(B.BagTruncatedWarning):
            bag = B.read_bag(snap)
        assert before < 100
        assert bag.values(interfaces.W).tolist() == list(map(float, range(100)))
        assert bag.truncated and "not finalized" in bag.warning and str(snap) in bag.warning
    finally:
        w.close()


def test_truncated_at_every_cut_reads_a_prefix(tmp_path):
    path = tmp_path / "full.mcap"
    exp = write_sample_bag(path, samples=300, fine=10, chunk_size=4096)
    data = path.read_bytes()
    cut_path = tmp_path / "cut.mcap"
    last = -1
    cuts = sorted(set(list(range(9, 400, 7)) + list(range(400, len(data), 997))
                      + [len(data) - 1, len(data) - 8, len(data) - 30]))
    for cut in cuts:
        cut_path.write_bytes(data[:cut])
        try:
            bag = B.read_bag(cut_path, warn=False)
        except B.BagError as e:
            assert cut < 80 and "ends inside its header record" in str(e), (cut, e)
            continue
        assert bag.truncated and not bag.complete, cut
        n = bag.count(interfaces.W)
        assert n >= last, cut  # more bytes never mean fewer messages
        last = n
        for topic in (interfaces.W, interfaces.Y, interfaces.CLOCK):
            got = bag.values(topic).tolist() if topic in bag else []
            assert got == exp[topic][:len(got)], (cut, topic)
        if cut > 200:
            assert bag.scenario == {"T_s": "0.1", "N": "10"}
    assert last == len(exp[interfaces.W])  # everything before the summary is readable


def test_corrupted_chunk_stops_at_damage(tmp_path):
    path = tmp_path / "bad.mcap"
    exp = write_sample_bag(path, samples=300, chunk_size=4096)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    victim = chunks[len(chunks) // 2]
    data = bytearray(path.read_bytes())
    mid = victim.chunk_start_offset + victim.chunk_length - 40  # inside the chunk's data
    data[mid:mid + 16] = b"\xff" * 16
    path.write_bytes(bytes(data))
    bag = B.read_bag(path, warn=False)
    assert bag.truncated and bag.warning
    n = bag.count(interfaces.W)
    assert 0 < n < len(exp[interfaces.W])
    assert bag.values(interfaces.W).tolist() == exp[interfaces.W][:n]


def test_writer_errors(tmp_path):
    w = B.BagWriter(tmp_path / "e.mcap", {})
    w.close()
    w.close()  # idempotent
    with pytest.raises(B.BagError, match="closed"):
        w.write(interfaces.W, B.cdr_float64(1), 0)
    with pytest.raises(B.BagError, match="exists"):
        B.BagWriter(tmp_path / "e.mcap", {}, overwrite=False)
    with pytest.raises(ValueError):
        B.BagWriter(tmp_path / "f.mcap", {}, compression="bz2")


def test_metadata_value_conversion():
    import array
    assert B.metadata_value(True) == "true"
    assert B.metadata_value(0.1) == "0.1"
    assert float(B.metadata_value(1 / 3)) == 1 / 3
    assert B.metadata_value(array.array("d", [1.0, 2.5])) == "[1.0, 2.5]"
    assert B.metadata_value(["a", "b"]) == '["a", "b"]'
    assert B.metadata_value(np.float64(2.0)) == "2.0"


# --------------------------------------------------------------------------- BagError

def test_bagerror_empty_file(tmp_path):
    p = tmp_path / "empty.mcap"
    p.write_bytes(b"")
    with pytest.raises(B.BagError, match=r"empty\.mcap: empty file"):
        B.read_bag(p)


def test_bagerror_text_file(tmp_path):
    p = tmp_path / "notes.mcap"
    p.write_text("this is not a bag\n" * 10)
    with pytest.raises(B.BagError, match=r"notes\.mcap: not an MCAP file .*text"):
        B.read_bag(p)


def test_bagerror_binary_and_missing(tmp_path):
    p = tmp_path / "rand.mcap"
    p.write_bytes(bytes(range(256)))
    with pytest.raises(B.BagError, match="not an MCAP file"):
        B.read_bag(p)
    with pytest.raises(B.BagError, match="no such bag file"):
        B.read_bag(tmp_path / "nope.mcap")
    (tmp_path / "emptydir").mkdir()
    with pytest.raises(B.BagError, match="directory with 0 .mcap"):
        B.read_bag(tmp_path / "emptydir")


def test_bagerror_missing_topics(tmp_path):
    path = tmp_path / "partial.mcap"
    with B.BagWriter(path, {}) as w:
        w.write(interfaces.Y, B.cdr_float64(1.0), 0)
        w.add_topic(interfaces.U)  # channel without messages
    bag = B.read_bag(path)
    B.require_topics(bag, [interfaces.Y])
    with pytest.raises(B.BagError) as ei:
        B.require_topics(bag, [interfaces.Y, interfaces.U, interfaces.W])
    msg = str(ei.value)
    assert str(path) in msg and "/pcac/u (0 messages)" in msg
    assert "/pcac/w (not recorded)" in msg and "/pcac/y (1)" in msg
    with pytest.raises(B.BagError, match="topic /pcac/w not in bag"):
        bag.values(interfaces.W)


def test_directory_with_one_mcap(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    write_sample_bag(d / "run_0.mcap", samples=3)
    assert B.read_bag(d).count(interfaces.Y) == 3


# --------------------------------------------------------------------------- recorder (ROS)

def test_recorder_sigterm_finalizes_and_both_readers_agree(tmp_path, procs):
    env = ros_env()
    params = tmp_path / "scenario.yaml"
    params.write_text(textwrap.dedent("""
        /**:
          ros__parameters:
            T_s: 0.1
            controller: pcac
            clock_mode: lockstep
            horizon: 20
        recorder:
          ros__parameters:
            flush_interval_s: 0.25
        plant_sim:
          ros__parameters:
            x0: 0.5
    """))
    rec, bag_path, log = start_recorder(tmp_path, env, procs, params_file=params,
                                        extra=[f"scenario_file:={params}"])
    samples, fine = 300, 10
    pub, pub_log = start_publisher(tmp_path, env, procs, samples, fine, rate=0)
    assert exit_code(procs, pub, 120) == 0, logs(procs)
    rec.send_signal(signal.SIGTERM)
    assert exit_code(procs, rec, 30) == 0, logs(procs)
    assert "bag closed" in log.read_text()

    exp = expected_series(samples, fine)
    bag = B.read_bag(bag_path)
    assert bag.complete and not bag.truncated
    for topic, vals in exp.items():
        assert bag.values(topic).tolist() == vals, topic
    B.require_topics(bag, list(interfaces.DEFAULT_TOPICS))
    # lock-step log times are sim time: /clock is stamped with its own value
    assert bag.log_times(interfaces.CLOCK).tolist() == exp[interfaces.CLOCK]
    # data messages carry the sim time at their reception (a DDS retransmission can make
    # them arrive after later /clock messages, so only bounds and monotonicity hold)
    for topic in (interfaces.Y, interfaces.U, interfaces.W, interfaces.Y_INTERSAMPLE):
        lt = bag.log_times(topic)
        assert np.all(np.diff(lt) >= 0) and lt[0] >= 0 and lt[-1] <= exp[interfaces.CLOCK][-1], topic
    # publish times are the publishers' source timestamps (wall clock, in order)
    assert np.all(np.diff(bag.topics[interfaces.W].publish_time_ns) >= 0)
    assert abs(bag.topics[interfaces.W].publish_time_ns[0] / 1e9 - time.time()) < 300
    # no pcac_ros node published its scenario section: no scenario record (never one guessed
    # from the recorder's own parameters); the given scenario_file is kept as it was
    assert bag.scenario == {}
    assert "plant_sim" in bag.metadata["pcac_ros.scenario_file"]["yaml"]
    assert bag.metadata[B.RECORDING_METADATA]["ros_domain_id"] == env["ROS_DOMAIN_ID"]
    assert bag.stats["testpub"] == {"node": "testpub", "samples": samples}
    assert bag.stats["recorder"]["message_counts"][interfaces.W] == samples * fine
    assert "reliability: reliable" in bag.topics[interfaces.W].offered_qos_profiles

    m = read_with_mcap(bag_path)
    assert m["header"].profile == "ros2"
    assert B.SCENARIO_METADATA not in m["metadata"]
    assert B.STATS_METADATA in m["metadata"]
    for ch in m["summary"].channels.values():
        assert ch.message_encoding == "cdr"
        assert ch.metadata["offered_qos_profiles"].startswith("- history:")
        schema = m["summary"].schemas[ch.schema_id]
        assert (schema.encoding, schema.data.decode()) == ("ros2msg", T.SCHEMAS[schema.name])
    assert [d.data for _, d in m["topics"][interfaces.W]] == exp[interfaces.W]
    assert [d.data for _, d in m["topics"][interfaces.U]] == exp[interfaces.U]

    r = read_with_rosbags(bag_path)
    for topic in (interfaces.Y, interfaces.U, interfaces.W, interfaces.Y_INTERSAMPLE):
        assert [d.data for _, d in r["topics"][topic]] == exp[topic], topic
        assert r["connections"][topic].ext.offered_qos_profiles, topic
    assert [d.clock.sec * 10**9 + d.clock.nanosec for _, d in r["topics"][interfaces.CLOCK]] == \
        exp[interfaces.CLOCK]
    assert json.loads(r["topics"][interfaces.STATS][0][1].data)["node"] == "testpub"
    assert r["connections"][interfaces.CLOCK].msgtype == interfaces.CLOCK_TYPE


def test_recorder_sigint_finalizes(tmp_path, procs):
    env = ros_env()
    rec, bag_path, log = start_recorder(tmp_path, env, procs, extra=["controller:=lqg"])
    pub, pub_log = start_publisher(tmp_path, env, procs, 40, 5, 0, "anonymous")
    assert exit_code(procs, pub, 120) == 0, logs(procs)
    rec.send_signal(signal.SIGINT)
    assert exit_code(procs, rec, 30) == 0, logs(procs)
    bag = B.read_bag(bag_path)
    assert bag.complete
    assert bag.count(interfaces.W) == 200 and bag.count(interfaces.CLOCK) == 40
    assert bag.scenario == {}                # no section from a node: no guessed scenario
    # stats without a 'node' field are keyed by the publishing node's name
    assert bag.stats["testpub"] == {"samples": 40}
    assert read_with_rosbags(bag_path)["connections"][interfaces.W].msgtype == interfaces.FLOAT64


def _last_sent(log: Path) -> int:
    sent = [int(line.split()[1]) for line in log.read_text().splitlines()
            if line.startswith("sent ")]
    return sent[-1] if sent else 0


def test_recorder_sigkill_leaves_readable_prefix(tmp_path, procs):
    env = ros_env()
    rec, bag_path, log = start_recorder(tmp_path, env, procs, extra=["T_s:=0.1"])
    rate, fine = 100.0, 10  # samples/s; 22 messages per sample
    pub, pub_log = start_publisher(tmp_path, env, procs, 1000, fine, rate)
    wait_for_text(pub_log, "publishing", 60, pub)
    time.sleep(2.5)
    sent_before = _last_sent(pub_log)  # samples fully published before the kill
    rec.kill()  # SIGKILL: no chance to finalize
    rec.wait(timeout=10)
    pub.kill()
    pub.wait(timeout=10)
    sent_after = _last_sent(pub_log)

    with pytest.warns(B.BagTruncatedWarning):
        bag = B.read_bag(bag_path)
    assert bag.truncated and not bag.complete and "not finalized" in bag.warning
    assert bag.scenario == {}
    got = bag.count(interfaces.Y)
    # at most ~flush_interval (0.5 s) + loop slack of data is lost
    assert sent_before - 1.2 * rate <= got <= sent_after + 10, (got, sent_before, sent_after)
    assert got > 0.5 * sent_before
    exp = expected_series(1000, fine)
    for topic in (interfaces.Y, interfaces.U, interfaces.W, interfaces.Y_INTERSAMPLE, interfaces.CLOCK):
        n = bag.count(topic)
        assert n > 0 and bag.values(topic).tolist() == exp[topic][:n], topic
    with pytest.raises(Exception):  # the summary-based reader cannot open it
        read_with_rosbags(bag_path)


def test_recorder_without_bag_path_names_a_new_bag(tmp_path, procs):
    """Without bag_path the recorder writes pcac_ros_<YYYY_MM_DD-HH_MM_SS>.mcap in its working
    directory (as rosbag2 names its bags), a new name beside an existing one."""
    import re
    env = ros_env()
    taken = tmp_path / time.strftime("pcac_ros_%Y_%m_%d-%H_%M_%S.mcap")
    taken.write_bytes(b"not to be touched")
    log = tmp_path / "rec.log"
    with open(log, "wb") as f:
        rec = subprocess.Popen([PY, "-m", "pcac_ros.graph.nodes.recorder"], cwd=tmp_path,
                               env=env, stdout=f, stderr=subprocess.STDOUT)
    rec.log_path, rec.dumps_on_usr1 = log, True
    procs.append(rec)
    wait_for_text(log, B_READY, 60, rec)
    rec.send_signal(signal.SIGINT)
    assert exit_code(procs, rec, 30) == 0, logs(procs)
    bags = sorted(p.name for p in tmp_path.glob("pcac_ros_*.mcap"))
    assert len(bags) == 2 and all(re.fullmatch(r"pcac_ros_\d{4}_\d\d_\d\d-\d\d_\d\d_\d\d(_\d+)?"
                                               r"\.mcap", b) for b in bags), bags
    assert taken.read_bytes() == b"not to be touched"
    new = [tmp_path / b for b in bags if b != taken.name][0]
    assert B.read_bag(new).complete


GONE_PUBLISHER = textwrap.dedent("""
    import json, sys, time
    from pcac_ros.graph.nodes.recorder import Recorder
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy
    from std_msgs.msg import String

    bag = sys.argv[1]
    rclpy.init(args=['--ros-args', '-p', f'bag_path:={bag}', '-p', 'clock_mode:=realtime'])
    rec = Recorder()
    pub_node = rclpy.create_node('leaving_node')
    # a QoS the recorder does not ask for (transient_local, a lifespan): discovery carries both
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=7,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, lifespan=Duration(seconds=42))
    pub = pub_node.create_publisher(String, '/pcac/stats', qos)

    def until(cond, what):
        end = time.monotonic() + 30
        while not cond():
            if time.monotonic() > end:
                sys.exit(f'not within 30 s: {what}')
            time.sleep(0.02)
    stats_sub = rec._subs['/pcac/stats']
    until(lambda: stats_sub.get_publisher_count() >= 1 and pub.get_subscription_count() >= 1,
          'matched')
    for _ in range(10):        # the recorder's loop runs a while (graph looked at every 50 ms)
        rec.step(0.02)
        time.sleep(0.03)
    pub.publish(String(data=json.dumps({'samples': 3})))   # no 'node' field: keyed by GID
    until(lambda: pub.wait_for_all_acked(Duration(seconds=1)), 'acknowledged')
    pub_node.destroy_node()                                # leaves before its message is taken
    until(lambda: not rec.get_publishers_info_by_topic('/pcac/stats'), 'publisher gone')
    taken = rec.take_all()
    rec.close()
    rec.destroy_node()
    rclpy.try_shutdown()
    print(json.dumps({'taken': taken}))
""")


def test_recorder_keeps_qos_and_name_of_publisher_gone_before_its_message_is_taken(tmp_path):
    """The nodes publish their final statistics and exit while the recorder may still be
    behind: the channel must still carry the publisher's offered QoS (not the recorder's own)
    and the statistics its node's name."""
    env = ros_env()
    script = tmp_path / "gone.py"
    script.write_text(GONE_PUBLISHER)
    bag_path = tmp_path / "gone.mcap"
    r = subprocess.run([PY, str(script), str(bag_path)], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1])["taken"] == 1
    bag = B.read_bag(bag_path)
    assert bag.count(interfaces.STATS) == 1
    offered = bag.topics[interfaces.STATS].offered_qos_profiles
    assert "durability: transient_local" in offered and "sec: 42\n" in offered, offered
    assert bag.stats["leaving_node"] == {"samples": 3}


SEEN_PUBLISHERS = textwrap.dedent("""
    import json
    from types import SimpleNamespace as NS
    from rclpy.qos import QoSProfile
    from pcac_ros.graph.runtime.publishers import PublisherLedger

    graph = {'topic': []}                  # the ledger alone, over a scripted graph
    sub = NS(get_publisher_count=lambda: graph['count'])
    ledger = PublisherLedger({'/t': sub}, lambda topic: graph['topic'], QoSProfile(depth=1))

    def pub(gid, name):
        return NS(endpoint_gid=[gid] * 16, node_name=name, qos_profile=QoSProfile(depth=1))

    def node_of(gid):
        return ledger.node_of('/t', {'publisher_gid': {'data': [gid] * 16}})

    out = {}
    # a writer listed before its node's name is known, then named, then gone
    graph.update(count=1, topic=[pub(1, '_NODE_NAME_UNKNOWN_')])
    ledger.note()
    graph['topic'] = [pub(1, 'plant_sim')]
    ledger.note()                  # same matched count: looked up again, name learned
    graph.update(count=0, topic=[])
    ledger.note()
    out['named_after_leaving'] = node_of(1)
    # a new writer matched before the graph lists it; the count stays 1 while the graph catches up
    graph.update(count=1, topic=[])
    ledger.note()
    graph['topic'] = [pub(2, 'pcac_controller')]
    ledger.note()
    graph.update(count=0, topic=[])
    out['late_listed_writer'] = node_of(2)
    out['qos_profiles'] = len(ledger.seen['/t'])
    print(json.dumps(out))
""")


def test_recorder_remembers_publishers_named_late_or_listed_late(tmp_path):
    """The recorder's memory of publishers (GID -> node, QoS): a writer discovered before its
    node's name is known gets the name once the graph knows it, and a writer matched before the
    graph lists it is looked up until it is listed, both though the matched count never
    changes in between; both are still known after they left."""
    script = tmp_path / "seen.py"
    script.write_text(SEEN_PUBLISHERS)
    r = subprocess.run([PY, str(script)], cwd=REPO, env=ros_env(), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out == {"named_after_leaving": "plant_sim", "late_listed_writer": "pcac_controller",
                   "qos_profiles": 2}


def test_foxglove_layout_names_only_recorded_topics(tmp_path):
    """Every message path of the shipped Foxglove layout is a field of a topic that a run's bag
    holds (a bag written in the recorder's layout from an in-process run)."""
    import json as _json
    from pathlib import Path as _Path

    from pcac_ros.core import engine
    from pcac_ros.core.scenario import validate
    from pcac_ros.offline.scoring import write_run_bag
    layout = _Path(__file__).resolve().parent.parent / "layouts" / "pcac_ros.foxglove.json"
    doc = _json.loads(layout.read_text())
    paths = [p["value"] for cfg in doc["configById"].values() for p in cfg.get("paths", [])]
    paths += [cfg["topicPath"] for cfg in doc["configById"].values() if "topicPath" in cfg]
    topics = {p.split(".")[0] for p in paths}
    assert {interfaces.Y, interfaces.U, interfaces.W, interfaces.Y_INTERSAMPLE} <= topics
    params = validate({"controller": "lqg", "sample_interval": 1.0, "duration": 20.0,
                       "score_window": 10.0})
    bag = B.read_bag(write_run_bag(engine.run_scenario(params), params, tmp_path / "r.mcap"),
                     warn=False)
    missing = sorted(t for t in topics if t not in bag.topics and t != interfaces.STATS)
    assert not missing, f"layout names topics the bag does not have: {missing}"
    assert interfaces.STATS in interfaces.DEFAULT_TOPICS      # recorded by the recorder
    for p in paths:                                            # Float64 and String: .data
        assert p.endswith(".data") or p == interfaces.STATS
    # the layout tree references exactly the configured panels
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(doc["layout"])) == sorted(doc["configById"])


# A stand-in for plant_sim: the scenario message on /pcac/scenario (latched), then 20 samples on
# each of the given topics, then the end of the run on /pcac/stats; with a delay, the scenario
# comes that long after the samples
SCENARIO_PLANT = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy
    from std_msgs.msg import Float64, String
    from pcac_ros.diagnostics import dump_stacks_on_sigusr1
    from pcac_ros.graph.runtime.teardown import teardown_guard
    dump_stacks_on_sigusr1()

    scenario_text, topics, event, delay = sys.argv[1], sys.argv[2].split(','), sys.argv[3], \\
        float(sys.argv[4])
    rclpy.init()
    node = rclpy.create_node('plant_sim')
    data = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pubs = [node.create_publisher(Float64, t, data) for t in topics]
    scenario = node.create_publisher(String, 'pcac/scenario', latched)
    stats = node.create_publisher(String, 'pcac/stats', latched)
    end = time.monotonic() + 30
    while any(p.get_subscription_count() < 1 for p in pubs + [stats]):
        if time.monotonic() > end:
            sys.exit('no subscriber matched')
        time.sleep(0.02)
    if not delay:
        scenario.publish(String(data=scenario_text))
    for k in range(20):
        for j, p in enumerate(pubs):
            p.publish(Float64(data=float(k + j)))
    if delay:                               # the recorder opens the bag without it first
        time.sleep(delay)
        scenario.publish(String(data=scenario_text))
    stats.publish(String(data=json.dumps({'node': 'plant_sim', 'event': event, 'steps': 20})))
    for p in pubs + [stats, scenario]:
        p.wait_for_all_acked(Duration(seconds=20))
    print('done', flush=True)
    with teardown_guard('plant_sim', lambda: 0):
        node.destroy_node()
        rclpy.shutdown()
""")


def start_scenario_plant(tmp_path, env, procs, scenario: dict, topics, event="end", delay=0.0,
                         namespace=""):
    script = tmp_path / "scenario_plant.py"
    script.write_text(SCENARIO_PLANT)
    text = json.dumps({"node": "plant_sim", "complete": True, "params_files": ["/x.yaml"],
                       "scenario": scenario})
    cmd = [PY, str(script), text, ",".join(topics), event, str(delay)]
    if namespace:
        cmd += ["--ros-args", "-r", f"__ns:={namespace}"]
    log = tmp_path / "scenario_plant.log"
    with open(log, "wb") as f:
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=f, stderr=subprocess.STDOUT)
    proc.log_path, proc.dumps_on_usr1 = log, True
    procs.append(proc)
    return proc


@pytest.mark.parametrize("event, code", [("end", 0), ("stopped", 0), ("abort", 3)])
def test_recorder_stores_the_plants_scenario_and_ends_with_the_run(tmp_path, procs, event,
                                                                    code):
    """Given only bag_path, in a namespace: the plant's scenario message is the bag's scenario
    (the recorder's own bag_path kept), the 2x2 plant's channel topics are recorded (found in
    the graph before the scenario says so), and the recorder exits by itself when the plant
    ends the run: 0 after end and stopped, EXIT_ABORTED after abort."""
    env = ros_env()
    sc = {"controller": "lqg", "internal_model": True, "sample_interval": 0.5,
          "duration": 10.0, "score_window": 5.0, "plant_model": "state_space", "state_dim": 2,
          "input_count": 1, "output_count": 2, "disturbance_count": 1,
          "plant_A": [0.0, 1.0, -1.0, -0.1], "plant_B": [0.0, 1.0],
          "plant_C": [1.0, 0.0, 0.0, 1.0], "plant_D1": [], "bag_path": "",
          "internal_model_frequency": 1.0, "frequency": 1.0, "change_frequency": None}
    bag_path, log = tmp_path / "ns.mcap", tmp_path / "ns.log"
    with open(log, "wb") as f:
        rec = subprocess.Popen([PY, "-m", "pcac_ros.graph.nodes.recorder", "--ros-args", "-p",
                                f"bag_path:={bag_path}", "-r", "__ns:=/robot1"],
                               cwd=REPO, env=env, stdout=f, stderr=subprocess.STDOUT)
    rec.log_path, rec.dumps_on_usr1 = log, True
    procs.append(rec)
    wait_for_text(log, B_READY, 60, rec)
    plant = start_scenario_plant(tmp_path, env, procs, sc, ["pcac/y_1", "pcac/y_2"], event,
                                 namespace="/robot1")
    assert exit_code(procs, plant, 60) == 0, logs(procs)
    assert exit_code(procs, rec, 30) == code, logs(procs)
    bag = B.read_bag(bag_path)
    assert bag.complete
    got = decode_record(bag.scenario)
    assert got["internal_model"] is True and got["output_count"] == 2
    assert got["bag_path"] == str(bag_path) and got["plant_A"] == sc["plant_A"]
    assert json.loads(bag.scenario["sections"]) == ["plant_sim"]
    assert bag.values("/robot1/pcac/y_1").tolist() == [float(k) for k in range(20)]
    assert bag.values("/robot1/pcac/y_2").tolist() == [float(k + 1) for k in range(20)]
    assert "/robot1/pcac/y" not in bag.topics and "/robot1/pcac/u" in bag.topics
    assert bag.stats["plant_sim"]["event"] == event


def test_recorder_writes_a_late_scenario_as_a_second_record(tmp_path, procs):
    """Data before the scenario (none within SECTIONS_AFTER_DATA_S of it): the bag opens
    without a scenario record -- not with the recorder's own parameters -- and the plant's,
    when it comes, is the record."""
    env = ros_env()
    rec, bag_path, log = start_recorder(tmp_path, env, procs, extra=["controller:=pcac",
                                                                     "horizon:=20"])
    sc = {"controller": "lqg", "internal_model": True, "sample_interval": 0.5}
    plant = start_scenario_plant(tmp_path, env, procs, sc, ["/pcac/y"], delay=2.0)
    assert exit_code(procs, plant, 60) == 0, logs(procs)
    assert exit_code(procs, rec, 30) == 0, logs(procs)
    text = log.read_text()
    assert "opening the bag without the scenario sections" in text
    bag = B.read_bag(bag_path)
    got = decode_record(bag.scenario)
    assert got["controller"] == "lqg" and got["internal_model"] is True
    assert got["horizon"] == 50                  # the schema's, not the recorder's own 20
    with open(bag_path, "rb") as f:
        records = [dict(m.metadata) for m in make_reader(f).iter_metadata()
                   if m.name == B.SCENARIO_METADATA]
    assert records == [bag.scenario]
    assert bag.metadata[B.RECORDING_METADATA]["scenario_sections"] == ""
    assert bag.values(interfaces.Y).tolist() == [float(k) for k in range(20)]
