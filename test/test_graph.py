"""Tests of the ROS 2 graph: plant_sim, disturbance, lqg/pcac_controller and recorder as real,
separate processes, started through `pcac-ros run` or directly from the ament prefix
(``install/pcac_ros/lib/pcac_ros/<node>``, what ``ros2 run`` executes).

Every test gets its own ROS_DOMAIN_ID, locked with pcac_ros.graph.ros_env's lock files for the
test's lifetime (so parallel sessions and other engineers' runs never share it), and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. Processes a test starts are killed (by pid) at its end
should they still run.

The recorder's own fault behaviour (SIGKILL leaves a bag readable up to the last flush) is
tested in test/test_bag.py::test_recorder_sigkill_leaves_readable_prefix.
"""
from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import exit_code, logs

from pcac_ros.core import interfaces, scenario
from pcac_ros.core.record import decode_record
from pcac_ros.graph import ros_env
from pcac_ros.offline import bag as B
from pcac_ros.offline import schemas as T

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
# `pcac-ros` (python -m pcac_ros.cli would load cli twice: as __main__ and as pcac_ros.cli)
PCAC_ROS = [PY, "-c", "import sys; from pcac_ros.cli import main; sys.exit(main())"]
LIB = REPO / "install" / "pcac_ros" / "lib" / "pcac_ros"
CONFIG = REPO / "config"

pytestmark = pytest.mark.skipif(not LIB.is_dir(), reason="no ament prefix: run scripts/bootstrap.sh")


# --------------------------------------------------------------------------- helpers

@contextlib.contextmanager
def locked_domain():
    """A ROS domain id no other pcac_ros process holds (ros_env's flock files), held while
    the block runs; yields the environment for child processes."""
    taken = ros_env.lock_free_domain()
    if taken is None:
        pytest.skip("every ROS domain id is locked")
    domain, fd = taken
    try:
        env = dict(os.environ)
        for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS",
                    "ROS_LOCALHOST_ONLY"):
            env.pop(key, None)
        env["ROS_DOMAIN_ID"] = str(domain)
        env = ros_env.ros_environ(env)
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        env["PYTHONUNBUFFERED"] = "1"
        yield env
    finally:
        ros_env.unlock_domain(fd)


@pytest.fixture
def env():
    with locked_domain() as e:
        yield e


def start(procs, cmd, env, log: Path, **kw) -> subprocess.Popen:
    fh = open(log, "wb")
    p = subprocess.Popen([str(c) for c in cmd], env=env, cwd=REPO, stdout=fh,
                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, **kw)
    fh.close()
    p.log_path = log
    p.dumps_on_usr1 = True          # every command started here registers faulthandler on it
    procs.append(p)
    return p


def node_cmd(node: str, *ros_args) -> list:
    return [LIB / node, "--ros-args", *ros_args]


def params_file(tmp_path: Path, config: str, **overrides) -> tuple[Path, dict]:
    """The scenario ``config`` with overrides, resolved and written as a params file. A graph
    without a recorder must say so (``wait_for_recorder`` is true by default): the tests'
    graphs do unless given ``wait_for_recorder=True``."""
    overrides.setdefault("wait_for_recorder", False)
    params = scenario.load_scenario_file(CONFIG / f"{config}.yaml", overrides)
    path = tmp_path / f"{config}_resolved.yaml"
    # no bag_path in the file: a node section would win over the recorder's -p bag_path:=
    path.write_text(scenario.dump_scenario_yaml(
        {k: v for k, v in params.items() if k != "bag_path"}))
    return path, params


def run_cli(args, env, timeout=240) -> subprocess.CompletedProcess:
    return subprocess.run(PCAC_ROS + [str(a) for a in args], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def in_process(params: dict):
    from pcac_ros.core.engine import run_scenario
    return run_scenario(params)


def intersample_with_held_inputs(params: dict, applied) -> list:
    """y(i h), i = 0 .. K N, by the core plant with u_k = applied[k] held over interval k: the
    output the plant node must publish when it holds those inputs."""
    from pcac_ros.core.engine import build_disturbance, build_plant
    plant = build_plant(params)
    N, K = plant.N, len(applied)
    w = build_disturbance(params).fine_samples(0, K * N + 1, plant.h)
    x = np.zeros(plant.plant.n)
    y_fine = [float(plant.output(x)[0])]
    for k in range(K):
        x, yf = plant.step(x, np.array([applied[k]]), w[k * N:(k + 1) * N + 1])
        y_fine += yf[:, 0].tolist()
    return y_fine


def wait_until(predicate, timeout: float, what: str, proc=None):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: process ended ({proc.returncode}) first")
        time.sleep(0.05)
    raise AssertionError(f"{what}: not within {timeout} s")


def children(pid: int) -> dict[int, str]:
    """pid -> command line of the direct children of ``pid``."""
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out[int(d)] = Path(f"/proc/{d}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            pass
    return out


def node_pid(launcher: subprocess.Popen, node: str) -> int:
    for pid, cmd in children(launcher.pid).items():
        if f"lib/pcac_ros/{node} " in cmd:
            return pid
    raise AssertionError(f"{node} is not a child of the launcher")


def log_of(pid: int) -> Path:
    """The log file a launcher-started node writes to (its stdout)."""
    return Path(os.readlink(f"/proc/{pid}/fd/1"))


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


# A stand-in for a node of the graph, in the test's own process tree.
#   controller: answers each y_k with u_{k+1} = values[k] (NaN/inf allowed), optionally late
#   plant:      publishes y_k = values[k] one at a time (lock-step), collects the answers, then
#               announces the end of the run like plant_sim and collects the controller's stats
FAKE = textwrap.dedent("""
    import json, math, sys, time
    import rclpy
    from rclpy.qos import (QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy)
    from std_msgs.msg import Float64, String
    from pcac_ros.diagnostics import dump_stacks_on_sigusr1
    from pcac_ros.graph.runtime.teardown import teardown_guard

    dump_stacks_on_sigusr1()          # the test's report on a timeout
    T0 = time.monotonic()
    def say(text):
        print(f"[fake {time.monotonic() - T0:8.3f} s] {text}", file=sys.stderr, flush=True)
    def give_up(text, state):
        say("error: " + text)
        json.dump({"answers": state["answers"], "stats": state["stats"], "error": text},
                  open(out_path, "w"))
        sys.exit(4)

    role, cfg_path, out_path = sys.argv[1:4]
    cfg = json.load(open(cfg_path))
    values = [float(v) for v in cfg["values"]]
    DATA = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
    STATS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
    rclpy.init()
    node = rclpy.create_node("fake_" + role)
    state = {"done": False, "k": 0, "answers": [], "stats": [], "ready": {}}
    # start handshake (pcac_ros.graph.runtime.handshake.ReadyAnnouncer): matched counts of both sides
    ready_pub = node.create_publisher(String, "/pcac/ready", STATS)
    def on_ready(msg):
        info = json.loads(msg.data)
        state["ready"][info["node"]] = info
    node.create_subscription(String, "/pcac/ready", on_ready, STATS)

    def on_stats(msg):
        info = json.loads(msg.data)
        state["stats"].append(info)
        if role == "controller" and info.get("node") == "plant_sim":
            state["done"] = True
    node.create_subscription(String, "/pcac/stats", on_stats, STATS)

    if role == "controller":
        pub = node.create_publisher(Float64, "/pcac/u", DATA)
        delays = {int(k): v for k, v in cfg.get("delays", {}).items()}
        def on_y(msg):
            k = state["k"]
            end = time.monotonic() + 60
            while pub.get_subscription_count() < cfg["subscribers"]:
                if time.monotonic() > end:
                    give_up(f"u matched {pub.get_subscription_count()} of "
                            f"{cfg['subscribers']} subscribers within 60 s of y_{k}", state)
                time.sleep(0.005)
            if k in delays:
                time.sleep(delays[k])
            pub.publish(Float64(data=values[k] if k < len(values) else 0.0))
            state["k"] = k + 1
        sub = node.create_subscription(Float64, "/pcac/y", on_y, DATA)
        last = None
        end = time.monotonic() + 150
        while rclpy.ok() and not state["done"]:
            if time.monotonic() > end:
                give_up(f"no end of the run within 150 s ({state['k']} answers sent)", state)
            if state["k"] == 0 and cfg.get("announce", True):
                counts = {"pub:/pcac/u": pub.get_subscription_count(),
                          "sub:/pcac/y": sub.get_publisher_count()}
                if counts != last:
                    ready_pub.publish(String(data=json.dumps(
                        {"node": "fake_controller", "role": "controller", "matched": counts})))
                    last = counts
            rclpy.spin_once(node, timeout_sec=0.02)
    else:
        pub = node.create_publisher(Float64, "/pcac/y", DATA)
        spub = node.create_publisher(String, "/pcac/stats", STATS)
        sub = node.create_subscription(Float64, "/pcac/u",
                                       lambda m: state["answers"].append(m.data), DATA)
        def controller_ready():
            m = state["ready"].get(cfg["controller"], {}).get("matched", {})
            return m.get("sub:/pcac/y", 0) >= 1 and m.get("pub:/pcac/u", 0) >= 1
        # every wait has a deadline and says what it waited for: a stalled run ends here with
        # a reason, long before the test's own timeout
        end = time.monotonic() + 60
        while (pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1
               or not controller_ready()):
            if time.monotonic() > end:
                give_up("start handshake not complete within 60 s: y matched "
                        f"{pub.get_subscription_count()}, u matched {sub.get_publisher_count()},"
                        f" ready {state['ready']}", state)
            rclpy.spin_once(node, timeout_sec=0.01)
        say("handshake complete")
        for k, y in enumerate(values):
            pub.publish(Float64(data=y))
            end = time.monotonic() + 30
            while len(state["answers"]) < k + 1:
                if time.monotonic() > end:
                    give_up(f"no answer to y_{k} within 30 s ({len(state['answers'])} answers)",
                            state)
                rclpy.spin_once(node, timeout_sec=0.1)
        say(f"{len(state['answers'])} answers")
        spub.publish(String(data=json.dumps({"node": "plant_sim", "event": "end"})))
        end = time.monotonic() + 30
        while not any(s.get("node") == cfg["controller"] for s in state["stats"]):
            if time.monotonic() > end:
                give_up("no statistics from the controller within 30 s of the end", state)
            rclpy.spin_once(node, timeout_sec=0.1)
        say("controller statistics received")
    json.dump({"answers": state["answers"], "stats": state["stats"]}, open(out_path, "w"))
    say("results written; tearing down")
    # bounded like the pcac_ros nodes' own teardown (a DDS teardown once hung in CI)
    with teardown_guard("fake_" + role, lambda: 0):
        node.destroy_node()
        rclpy.try_shutdown()
    say("done")
""")


def start_fake(procs, tmp_path, env, role, cfg) -> tuple[subprocess.Popen, Path, Path]:
    script = tmp_path / "fake_node.py"
    script.write_text(FAKE)
    cfg_path, out = tmp_path / f"fake_{role}.json", tmp_path / f"fake_{role}_out.json"
    cfg_path.write_text(json.dumps(cfg))
    log = tmp_path / f"fake_{role}.log"
    return start(procs, [PY, script, role, cfg_path, out], env, log), out, log


def start_recorder(procs, tmp_path, env, pfile: Path, bag: Path, mode="lockstep", extra=()):
    log = tmp_path / "recorder.log"
    p = start(procs, node_cmd("recorder", "--params-file", pfile, "-p", f"bag_path:={bag}",
                              "-p", f"scenario_file:={pfile}", "-p", f"clock_mode:={mode}",
                              *extra),
              env, log)
    wait_until(lambda: "recorder ready" in log.read_text(errors="replace"), 60,
               "recorder ready", p)
    return p, log


def stop_recorder(procs, rec: subprocess.Popen):
    rec.send_signal(signal.SIGINT)
    assert exit_code(procs, rec, 60) == 0, logs(procs)


# --------------------------------------------------------------------------- 1. lock-step equality

EQUALITY_SCENARIOS = ("lqg_im_ts0.25", "pcac_ts0.25")


@pytest.fixture(scope="module")
def lockstep_runs(tmp_path_factory):
    """`pcac-ros run` of each scenario over the whole 400 s; name -> (result JSON, bag, s)."""
    out = {}
    for name in EQUALITY_SCENARIOS:
        d = tmp_path_factory.mktemp(name)
        bag = d / f"{name}.mcap"
        with locked_domain() as e:
            t0 = time.monotonic()
            r = run_cli(["run", CONFIG / f"{name}.yaml", "--json", "--bag", bag], e)
            wall = time.monotonic() - t0
        assert r.returncode == 0, r.stderr
        out[name] = (json.loads(r.stdout), bag, wall)
    return out


@pytest.mark.parametrize("name", EQUALITY_SCENARIOS)
def test_lockstep_equals_in_process(lockstep_runs, name):
    result, bag_path, wall = lockstep_runs[name]
    params = scenario.load_scenario_file(CONFIG / f"{name}.yaml")
    ref = in_process(params)
    assert result["steps"] == ref.steps == 1600
    assert abs(result["rms"] - ref.rms) <= 1e-9 * abs(ref.rms)
    assert abs(result["rms_sampled"] - ref.rms_sampled) <= 1e-9 * abs(ref.rms_sampled)
    bag = B.read_bag(bag_path)
    assert bag.complete
    # every sample and every fine point, in order, bit for bit
    assert np.array_equal(bag.values(interfaces.Y), ref.y[:, 0])
    assert np.array_equal(bag.values(interfaces.U), ref.u_command[:, 0])       # u_{k+1} answers y_k
    assert np.array_equal(bag.values(interfaces.Y_INTERSAMPLE), ref.y_fine[:, 0])
    assert np.array_equal(bag.values(interfaces.W), ref.w_fine[:, 0])
    assert bag.count(interfaces.CLOCK) == 1600
    plant = bag.stats["plant_sim"]
    assert plant["event"] == "end" and plant["steps"] == 1600
    assert plant["nonfinite_u"] == plant["nonfinite_w"] == 0
    assert result["steps_per_s"] > 0 and result["compute_ms"]["median"] > 0
    print(f"{name}: run {wall:.1f} s wall, {result['steps_per_s']:.0f} steps/s")


def test_graph_bags_read_by_both_readers(lockstep_runs):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    result, bag_path, _ = lockstep_runs["lqg_im_ts0.25"]
    params = scenario.load_scenario_file(CONFIG / "lqg_im_ts0.25.yaml")
    ref = in_process(params)

    with open(bag_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header, summary = reader.get_header(), reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        decoded: dict = {}
        for _s, channel, _m, msg in reader.iter_decoded_messages(log_time_order=False):
            decoded.setdefault(channel.topic, []).append(msg)
    assert header.profile == "ros2"
    assert {c.topic for c in summary.channels.values()} == set(interfaces.DEFAULT_TOPICS)
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        schema = summary.schemas[ch.schema_id]
        assert schema.encoding == "ros2msg" and schema.data.decode() == T.SCHEMAS[schema.name]
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert qos and all(q["reliability"] == "reliable" for q in qos), ch.topic
        # DDS discovery does not carry the writer's history kind: rosbag2 writes 'unknown' too
        assert all(q["history"] in ("keep_all", "unknown") for q in qos), ch.topic
        want = "transient_local" if ch.topic == interfaces.STATS else "volatile"
        assert all(q["durability"] == want for q in qos), ch.topic
    # every scenario parameter, with its value (as the launcher resolved it), in the record the
    # recorder made of the nodes' sections, read by the plain mcap reader
    meta = metadata[B.SCENARIO_METADATA]
    assert json.loads(meta["sections"]) == ["plant_sim", "disturbance", "lqg_controller"]
    typed = json.loads(meta["scenario"])
    resolved = dict(params, scenario_name="lqg_im_ts0.25", wait_for_recorder=True,
                    bag_path=str(bag_path))
    owned = {q.name for n in ("plant_sim", "disturbance", "lqg_controller")
             for q in scenario.parameters_for_node(n)} | {"bag_path"}
    assert set(typed) == owned                   # the run's nodes' own parameters, no guess
    for name in owned:
        assert typed[name] == resolved[name], name
    assert decode_record(meta) == resolved       # the rest: the schema's defaults
    assert set(json.loads(metadata[B.STATS_METADATA]["plant_sim"])) >= {"steps", "event"}
    assert [m.data for m in decoded[interfaces.Y]] == ref.y[:, 0].tolist()
    assert [m.data for m in decoded[interfaces.U]] == ref.u_command[:, 0].tolist()
    clock = [m.clock.sec * 10**9 + m.clock.nanosec for m in decoded[interfaces.CLOCK]]
    assert clock == [k * 250_000_000 for k in range(1600)]

    with AnyReader([Path(bag_path)]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == set(interfaces.DEFAULT_TOPICS)
        assert conns[interfaces.CLOCK].msgtype == interfaces.CLOCK_TYPE and conns[interfaces.Y].msgtype == interfaces.FLOAT64
        for c in reader.connections:
            assert c.ext.offered_qos_profiles, c.topic
        got: dict = {}
        for conn, _t, raw in reader.messages(connections=reader.connections):
            got.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    assert [m.data for m in got[interfaces.Y_INTERSAMPLE]] == ref.y_fine[:, 0].tolist()
    assert [m.data for m in got[interfaces.U]] == ref.u_command[:, 0].tolist()
    nodes = {json.loads(m.data)["node"] for m in got[interfaces.STATS]}
    assert nodes >= {"plant_sim", "disturbance", "lqg_controller"}


# --------------------------------------------------------------------------- 2. real time

@pytest.mark.parametrize("name", ["lqg_im_ts0.05", "pcac_ts0.05"])
def test_realtime_run_reports_statistics(tmp_path, env, name):
    bag_path = tmp_path / "rt.mcap"
    r = run_cli(["run", CONFIG / f"{name}.yaml", "--mode", "realtime", "--json", "--bag",
                 bag_path, "--param", "duration=10", "--param", "score_window=5"], env)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["clock_mode"] == "realtime" and res["steps"] == 200
    for key in ("jitter_ms", "compute_ms"):
        assert set(res[key]) >= {"median", "p99", "max"}, key
    assert res["jitter_ms"]["median"] < 50.0         # nominal tick schedule kept
    assert 15 < res["steps_per_s"] < 21               # paced by the wall clock at 20 Hz
    bag = B.read_bag(bag_path)
    assert bag.complete and decode_record(bag.scenario)["clock_mode"] == "realtime"
    plant = bag.stats["plant_sim"]                    # metadata record pcac_ros.stats
    misses, ticks = plant["deadline_misses"], plant["deadline_miss_ticks"]
    assert len(ticks) == min(misses, 100) and plant["w_misses"] == 0
    # the misses are what the plant did: a miss at tick k held u_{k-1}'s interval input, every
    # other tick applied the recorded u_k. The recorded output is the exact simulation of that
    # (up to two misses in a row, or past the itemized ticks: which late input came last is
    # not recorded).
    params = scenario.load_scenario_file(CONFIG / f"{name}.yaml",
                                         {"duration": 10.0, "score_window": 5.0})
    u = bag.values(interfaces.U).tolist()
    applied, upto, missed = [0.0] + u[:199], 200, set(ticks)
    for k in sorted(missed):
        if k - 1 in missed:
            upto = k
            break
        applied[k] = applied[k - 1]
    if misses > len(ticks):
        upto = min(upto, ticks[-1])
    ref = intersample_with_held_inputs(params, applied[:upto])
    assert bag.values(interfaces.Y_INTERSAMPLE)[:len(ref)].tolist() == ref, (misses, ticks)
    # diagnostics of late ticks: the VM's steal time (Linux) and where slow ticks went
    assert isinstance(plant["slow_tick_phases_ms"], dict)
    for phases in plant["slow_tick_phases_ms"].values():
        assert set(phases) == {"take", "integrate", "publish", "service"}
    if os.path.exists("/proc/stat"):
        assert plant["steal_ms"] >= 0.0
    controller = "lqg_controller" if name.startswith("lqg") else "pcac_controller"
    # what each node cost: its run's CPU time is part of the process's, within what the cores
    # could give over the run's 10 s plus the start, and its peak RSS is that of a Python process
    for node in ("plant_sim", "disturbance", controller):
        # if missing: the launcher's warning says which node missed the end, and its log (in
        # res["logs"]) holds its stacks from just before it was stopped
        assert node in bag.stats, (node, res.get("warning"), res["logs"], r.stderr[-2000:])
        st = bag.stats[node]
        assert 0 < st["cpu_since_built_s"] <= st["cpu_user_s"] + st["cpu_system_s"], st
        assert st["cpu_since_built_s"] <= (os.cpu_count() or 1) * 60.0, st
        assert 20 < st["max_rss_mib"] < 2000, st
    # the slowest steps with their CPU time: a step cannot use more CPU time than wall time
    # (the two clocks are read a few us apart, and on a VM they tick from different sources)
    ctrl_stats = bag.stats[controller]
    slow, cpu = ctrl_stats["slowest_steps"], ctrl_stats["slowest_steps_cpu_ms"]
    assert len(slow) == 5 and set(cpu) == set(slow)
    assert all(0.0 <= cpu[k] <= 1.02 * slow[k] + 0.1 for k in slow), (slow, cpu)
    on_topic = {json.loads(s)["node"]: json.loads(s) for s in bag.strings(interfaces.STATS)}
    assert on_topic["plant_sim"]["jitter_ms"] == res["jitter_ms"]   # and on the stats topic
    assert on_topic[controller]["steps"] == 200
    print(f"{name} realtime: misses {res['deadline_misses']}, jitter {res['jitter_ms']}, "
          f"compute {res['compute_ms']}")


def held_input_sequences(values: list[float], ticks: list[int], K: int):
    """Every input sequence of K intervals consistent with deadline misses at ``ticks``: interval
    k holds ``u_k = values[k-1]`` (``u_0 = 0``), and at a miss tick k the newest ``u_j`` received
    by then, ``j`` from the last tick on time up to ``k - 1``, never older than at the miss
    before (an answer once received stays received)."""
    miss = sorted(ticks)
    options = [range(max(j for j in range(k) if j not in miss), k) for k in miss]
    for choice in itertools.product(*options):
        if any(b < a for a, b in zip(choice, choice[1:])):
            continue
        applied = [0.0] + values[:K - 1]
        for k, j in zip(miss, choice):
            applied[k] = 0.0 if j == 0 else values[j - 1]
        yield applied


def test_realtime_late_input_is_a_deadline_miss_and_held(tmp_path, env, procs):
    """plant_sim in real time with a stand-in controller that answers y_4 and y_11 late: each
    late answer is one deadline miss, the previous input is held for that interval, and the
    intersample output equals the exact simulation with exactly that input sequence."""
    Ts, K = 0.2, 20
    pfile, params = params_file(tmp_path, "open_loop_ts0.25", controller="lqg",
                                sample_interval=Ts, duration=K * Ts, score_window=K * Ts,
                                clock_mode="realtime", wait_for_recorder=True)
    values = [0.05 * (k + 1) for k in range(K)]            # u_{k+1} answering y_k
    bag = tmp_path / "rt_late.mcap"
    rec, _ = start_recorder(procs, tmp_path, env, pfile, bag, mode="realtime")
    fake, _out, fake_log = start_fake(procs, tmp_path, env, "controller", {
        "values": values, "subscribers": 2, "delays": {"4": 1.5 * Ts, "11": 1.5 * Ts}})
    start(procs, node_cmd("disturbance", "--params-file", pfile), env, tmp_path / "d.log")
    plant = start(procs, node_cmd("plant_sim", "--params-file", pfile), env, tmp_path / "p.log")
    assert exit_code(procs, plant, 120) == 0, logs(procs)
    assert exit_code(procs, fake, 60) == 0, logs(procs)
    stop_recorder(procs, rec)
    data = B.read_bag(bag)
    stats = data.stats["plant_sim"]
    # the two delayed answers are misses at ticks 5 and 12; on a loaded machine another answer
    # may be late too, and every listed miss must then have held its input as well
    ticks = stats["deadline_miss_ticks"]
    assert {5, 12} <= set(ticks) and stats["deadline_misses"] == len(ticks) <= 4, stats
    assert stats["steps"] == K and stats["w_misses"] == 0
    # interval k holds u_k = values[k-1]; at a miss tick k the input in force is held: the
    # newest answer received by then, u_j with j from the last tick on time to k - 1 (after two
    # misses in a row, CI on 2dd184f: ticks 4, 5, 6, 12, either late answer may have come
    # first). The intersample output must be the exact simulation of one such sequence.
    y_fine = data.values(interfaces.Y_INTERSAMPLE).tolist()
    matches = [a for a in held_input_sequences(values, ticks, K)
               if y_fine == intersample_with_held_inputs(params, a)]
    assert matches, ticks
    assert data.values(interfaces.U).tolist() == values


# --------------------------------------------------------------------------- 3. faults

def _start_launcher(tmp_path, env, name, *extra) -> tuple[subprocess.Popen, Path, Path]:
    bag = tmp_path / f"{name}.mcap"
    err = tmp_path / "launcher.err"
    p = subprocess.Popen(PCAC_ROS + ["run", str(CONFIG / f"{name}.yaml"), "--json", "--bag",
                                     str(bag), *extra],
                         env=env, cwd=REPO, stdout=subprocess.PIPE,
                         stderr=open(err, "wb"), stdin=subprocess.DEVNULL, text=True)
    p.log_path, p.dumps_on_usr1 = err, True
    return p, bag, err


def _wait_for_run_start(launcher, min_step_log: str = "graph connected"):
    wait_until(lambda: len(children(launcher.pid)) >= 4, 60, "nodes started", launcher)
    plant_log = log_of(node_pid(launcher, "plant_sim"))
    wait_until(lambda: min_step_log in plant_log.read_text(errors="replace"), 60,
               "plant progress", launcher)
    return plant_log


def test_controller_killed_mid_run(tmp_path, env, procs):
    launcher, bag_path, err = _start_launcher(tmp_path, env, "lqg_im_ts0.25",
                                              "--param", "input_timeout=2.0")
    procs.append(launcher)
    _wait_for_run_start(launcher, "progress 320/1600")
    nodes = children(launcher.pid)
    os.kill(node_pid(launcher, "lqg_controller"), signal.SIGKILL)
    t_kill = time.monotonic()
    out, _ = launcher.communicate(timeout=120)
    waited = time.monotonic() - t_kill
    stderr = err.read_text()
    assert launcher.returncode == 1, stderr
    assert "node lqg_controller died (killed by SIGKILL)" in stderr
    # the plant waited input_timeout for the controller, then said what it waited for
    assert "plant_sim exit 3" in stderr and "input_timeout" in stderr
    assert "waited for u_" in stderr and "/pcac/u from the controller" in stderr
    assert 2.0 <= waited < 30
    assert not any(alive(pid) for pid in nodes), "a node survived the launcher"
    bag = B.read_bag(bag_path)                       # recorder was stopped cleanly
    assert bag.complete and not bag.truncated
    steps = bag.count(interfaces.Y)
    assert 320 <= steps < 1600
    plant = bag.stats["plant_sim"]
    assert plant["event"] == "abort" and "waited for u_" in plant["error"]
    # what was recorded is the in-process run up to there
    ref = in_process(scenario.load_scenario_file(CONFIG / "lqg_im_ts0.25.yaml"))
    assert np.array_equal(bag.values(interfaces.Y), ref.y[:steps, 0])


def test_sigint_on_launcher_stops_everything(tmp_path, env, procs):
    launcher, bag_path, err = _start_launcher(tmp_path, env, "pcac_ts0.25")
    procs.append(launcher)
    _wait_for_run_start(launcher, "progress 160/1600")
    nodes = children(launcher.pid)
    assert len(nodes) == 4
    # SIGUSR1 asks a node for its stacks (faulthandler) and it goes on with the run
    ctrl = node_pid(launcher, "pcac_controller")
    progress_before = log_of(node_pid(launcher, "plant_sim")).read_text().count("progress ")
    os.kill(ctrl, signal.SIGUSR1)
    wait_until(lambda: "most recent call first" in log_of(ctrl).read_text(errors="replace"), 10,
               "stack dump after SIGUSR1")
    plant_log = log_of(node_pid(launcher, "plant_sim"))
    wait_until(lambda: plant_log.read_text().count("progress ") > progress_before, 30,
               "the run going on after SIGUSR1", launcher)
    assert alive(ctrl) and "_controller_node.py" in log_of(ctrl).read_text(errors="replace")
    launcher.send_signal(signal.SIGUSR1)          # and so does pcac-ros, on its stderr
    wait_until(lambda: "launcher.py" in err.read_text(errors="replace"), 10,
               "launcher stack dump after SIGUSR1", launcher)
    launcher.send_signal(signal.SIGINT)
    launcher.communicate(timeout=60)
    stderr = err.read_text()
    assert launcher.returncode == 130, stderr
    assert "all nodes stopped, bag finalized" in stderr
    assert not any(alive(pid) for pid in nodes), "a node survived the launcher"
    bag = B.read_bag(bag_path)
    assert bag.complete and not bag.truncated
    plant = bag.stats["plant_sim"]
    assert plant["event"] == "stopped" and plant["signal"] == "SIGINT"
    assert 160 <= bag.count(interfaces.Y) < 1600
    assert bag.stats["pcac_controller"]["steps"] == bag.count(interfaces.U)


def test_node_rejects_bad_parameters(tmp_path, env, procs):
    """A node started directly (as ros2 run does) with a bad parameter exits 2 with one line
    naming the parameter, its value and its valid range; no traceback."""
    bad_section = tmp_path / "bad_section.yaml"
    bad_section.write_text("pcac_controller:\n  ros__parameters:\n    model_order: 20\n"
                           "    warp_factor: 9\n")
    cases = {
        "range": (node_cmd("pcac_controller", "-p", "model_order:=0"),
                  ["'model_order'", "= 0", ">= 1"]),
        "type": (node_cmd("pcac_controller", "-p", "sample_interval:=abc"),
                 ["'sample_interval'", "'abc'", "float", "> 0"]),
        "unknown": (node_cmd("pcac_controller", "--params-file", bad_section),
                    ["unknown parameter", "warp_factor", "model_order"]),
        "cross": (node_cmd("plant_sim", "-p", "tau_n:=300"),
                  ["unknown parameter", "tau_n"]),
        "relation": (node_cmd("pcac_controller", "-p", "tau_n:=300"),
                     ["'tau_n'", "300", "< tau_d"]),
        # rcl itself refuses a malformed override: our one line, not a traceback
        "malformed": (node_cmd("plant_sim", "-p", "sample_interval"),
                      ["bad ROS arguments", "sample_interval"]),
        "malformed recorder": (node_cmd("recorder", "-p", "bag_path"),
                               ["bad ROS arguments", "bag_path"]),
    }
    running = {k: subprocess.Popen([str(c) for c in cmd], env=env, cwd=REPO,
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
               for k, (cmd, _) in cases.items()}
    procs.extend(running.values())
    for key, p in running.items():
        out, errtext = p.communicate(timeout=60)
        assert p.returncode == 2, (key, errtext)
        # (rcl logs its own "[ERROR] ... [rcl]: Failed to parse global arguments" first)
        lines = [ln for ln in errtext.splitlines() if ln.strip() and "[rcl]" not in ln]
        assert len(lines) == 1 and "Traceback" not in errtext, (key, errtext)
        assert lines[0].startswith("[") and "error:" in lines[0]
        for word in cases[key][1]:
            assert word in lines[0], (key, word, lines[0])


def test_launcher_bad_parameter_and_node_start_failure(tmp_path, env):
    # caught by the launcher before anything starts
    bag = tmp_path / "never.mcap"
    r = run_cli(["run", CONFIG / "pcac_ts0.25.yaml", "--bag", bag, "--param",
                 "model_order=0"], env, timeout=60)
    assert r.returncode == 2
    assert "model_order" in r.stderr and ">= 1" in r.stderr and "Traceback" not in r.stderr
    assert not bag.exists()
    # a node that fails to start: named with its own message, the others stopped, exit 1
    driver = tmp_path / "driver.py"
    driver.write_text(textwrap.dedent("""
        import sys
        from pcac_ros import cli
        from pcac_ros.graph import launcher
        command = launcher.Graph.command
        def bad(self, node, params_file):
            cmd = command(self, node, params_file)
            return cmd + ["-p", "warp_factor:=9"] if node == "pcac_controller" else cmd
        launcher.Graph.command = bad
        sys.exit(cli.main(sys.argv[1:]))
    """))
    bag = tmp_path / "fail.mcap"
    r = subprocess.run([PY, driver, "run", CONFIG / "pcac_ts0.25.yaml", "--bag", bag],
                       env=env, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    assert "node pcac_controller failed to start (exit 2)" in r.stderr
    assert "[pcac_controller] error: unknown parameter(s)" in r.stderr
    assert "warp_factor" in r.stderr and "other nodes stopped" in r.stderr
    assert B.read_bag(bag).complete        # the recorder was stopped cleanly: empty, valid


def test_nonfinite_u_never_reaches_the_integration(tmp_path, env, procs):
    """plant_sim + disturbance + recorder, and a stand-in controller that answers NaN/inf for
    some steps: the plant holds the last finite input, counts the events, and the intersample
    output stays finite and equals the exact simulation with the held inputs. The stand-in
    does not take part in the /pcac/ready handshake: the plant starts without it after a
    grace period (as for any foreign controller)."""
    K = 40
    pfile, params = params_file(tmp_path, "open_loop_ts0.25", controller="lqg",
                                duration=K * 0.25, score_window=K * 0.25,
                                wait_for_recorder=True)
    values = [0.2 * math.sin(0.3 * k) for k in range(K)]
    bad = {5: math.nan, 6: math.nan, 7: math.inf, 20: -math.inf, 30: math.nan}
    sent = [bad.get(k, v) for k, v in enumerate(values)]
    bag = tmp_path / "nan_u.mcap"
    rec, _ = start_recorder(procs, tmp_path, env, pfile, bag)
    fake, _out, fake_log = start_fake(procs, tmp_path, env, "controller",
                                      {"values": sent, "subscribers": 2, "announce": False})
    start(procs, node_cmd("disturbance", "--params-file", pfile), env, tmp_path / "d.log")
    plant = start(procs, node_cmd("plant_sim", "--params-file", pfile), env, tmp_path / "p.log")
    assert exit_code(procs, plant, 120) == 0, logs(procs)
    assert "starting without the readiness announcement of: a controller" in \
        (tmp_path / "p.log").read_text()
    assert exit_code(procs, fake, 60) == 0, logs(procs)
    stop_recorder(procs, rec)
    data = B.read_bag(bag)
    stats = data.stats["plant_sim"]
    assert stats["nonfinite_u"] == len(bad) and stats["nonfinite_w"] == 0
    y_fine = data.values(interfaces.Y_INTERSAMPLE)
    assert y_fine.size == K * 50 + 1 and np.all(np.isfinite(y_fine))
    # expected inputs: u_{k+1} = sent[k], a non-finite one replaced by the last finite one
    held, last = [], 0.0
    for v in sent:
        last = v if math.isfinite(v) else last
        held.append(last)
    expect = intersample_with_held_inputs(params, [0.0] + held[:K - 1])
    assert y_fine.tolist() == expect


def test_nonfinite_y_never_reaches_rls_or_qp(tmp_path, env, procs):
    """pcac_controller with a stand-in plant that publishes NaN/inf samples: every answer is
    finite, the node counts the events, and the answers equal the core controller's."""
    K = 40
    values = [0.1 * math.sin(0.7 * k) + 0.02 * k for k in range(K)]
    for k, v in ((10, math.nan), (11, math.nan), (25, math.inf)):
        values[k] = v
    pfile, params = params_file(tmp_path, "pcac_ts0.25")
    ctrl = start(procs, node_cmd("pcac_controller", "--params-file", pfile), env,
                 tmp_path / "c.log")
    fake, out, fake_log = start_fake(procs, tmp_path, env, "plant",
                                     {"values": values, "controller": "pcac_controller"})
    assert exit_code(procs, fake, 120) == 0, logs(procs)
    assert exit_code(procs, ctrl, 30) == 0, logs(procs)
    res = json.loads(out.read_text())
    answers = res["answers"]
    assert len(answers) == K and all(math.isfinite(u) for u in answers)
    stats = next(s for s in res["stats"] if s.get("node") == "pcac_controller")
    assert stats["nonfinite_y"] == 3 and stats["steps"] == K
    from pcac_ros.core.registry import build_controller
    core = build_controller(params)
    assert answers == [float(core.make_step(np.array([y]))[0]) for y in values]


# --------------------------------------------------------------------------- 4b. progress topic

PROGRESS_LISTENER = textwrap.dedent("""
    import json, os, sys, time
    from pcac_ros.diagnostics import dump_stacks_on_sigusr1
    from pcac_ros.graph.progress import ProgressListener

    dump_stacks_on_sigusr1()
    out_path, steps = sys.argv[1], int(sys.argv[2])
    messages = []

    class Listener(ProgressListener):
        def _on_message(self, msg):
            messages.append(json.loads(msg.data))
            super()._on_message(msg)

    listener = Listener(dict(os.environ))
    print("listening", flush=True)
    matched = False
    end = time.monotonic() + 90
    while listener.step < steps and time.monotonic() < end:
        listener.poll()
        if not matched and listener.sub.get_publisher_count() > 0:
            matched = True
            print("matched", flush=True)
        time.sleep(0.02)
    json.dump(messages, open(out_path, "w"))
    listener.close()
""")


def test_plant_reports_start_and_progress_on_the_progress_topic(tmp_path, env, procs):
    """The plant says on /pcac/progress when the run starts and how far it is (what the
    launcher reads instead of its log); a subscriber there changes nothing in the handshake,
    and the topic is not recorded."""
    K = 400
    pfile, _ = params_file(tmp_path, "open_loop_ts0.25", duration=K * 0.25,
                           score_window=K * 0.25, wait_for_recorder=True)
    script = tmp_path / "progress_listener.py"
    script.write_text(PROGRESS_LISTENER)
    out = tmp_path / "progress.json"
    log = tmp_path / "listener.log"
    listener = start(procs, [PY, script, out, K], env, log)
    wait_until(lambda: "listening" in log.read_text(), 60, "listener up", listener)
    start(procs, node_cmd("disturbance", "--params-file", pfile), env, tmp_path / "d.log")
    plant = start(procs, node_cmd("plant_sim", "--params-file", pfile), env, tmp_path / "p.log")
    # the plant waits for the recorder: start it once the listener matched the plant
    wait_until(lambda: "matched" in log.read_text(), 60, "listener matched the plant", listener)
    bag = tmp_path / "progress.mcap"
    rec, _ = start_recorder(procs, tmp_path, env, pfile, bag)
    assert exit_code(procs, plant, 120) == 0, logs(procs)
    assert exit_code(procs, listener, 60) == 0, logs(procs)
    stop_recorder(procs, rec)
    messages = json.loads(out.read_text())
    assert messages[0] == {"node": "plant_sim", "event": "started", "step": 0, "steps": K}
    rest = messages[1:]
    assert rest and all(m["event"] == "progress" and m["steps"] == K for m in rest)
    steps = [m["step"] for m in rest]
    assert steps == sorted(set(steps)) and steps[-1] == K
    assert len(steps) <= 101          # at most every 1 % of the run
    data = B.read_bag(bag)
    assert data.stats["plant_sim"]["steps"] == K
    assert interfaces.PROGRESS not in data.topics


# --------------------------------------------------------------------------- 5. ros2 run layout

def test_ros2_run_layout_and_direct_open_loop_run(tmp_path, env, procs):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    old = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = env["AMENT_PREFIX_PATH"]
    try:
        prefix = Path(get_package_prefix("pcac_ros"))
        share = Path(get_package_share_directory("pcac_ros"))
    finally:
        if old is None:
            os.environ.pop("AMENT_PREFIX_PATH")
        else:
            os.environ["AMENT_PREFIX_PATH"] = old
    assert ros_env.is_package_prefix(prefix)            # ament marker + lib/pcac_ros
    for node in ros_env.NODE_EXECUTABLES:
        exe = prefix / "lib" / "pcac_ros" / node
        assert exe.is_file() and os.access(exe, os.X_OK), exe
    assert (share / "launch" / "pcac_ros.launch.py").is_file()
    assert (share / "package.xml").is_file()

    # ros2 run pcac_ros plant_sim --ros-args --params-file config/open_loop_ts5.yaml -p ...
    cfg = CONFIG / "open_loop_ts5.yaml"
    common = ["--params-file", cfg, "-p", "duration:=10.0", "-p", "score_window:=10.0"]
    bag = tmp_path / "open_loop.mcap"
    rec, _ = start_recorder(procs, tmp_path, env, cfg, bag, extra=common[2:])
    start(procs, node_cmd("disturbance", *common), env, tmp_path / "d.log")
    plant = start(procs, node_cmd("plant_sim", *common, "-p", "wait_for_recorder:=true"), env,
                  tmp_path / "p.log")
    assert exit_code(procs, plant, 120) == 0, logs(procs)
    stop_recorder(procs, rec)
    data = B.read_bag(bag)
    params = scenario.load_scenario_file(cfg, {"duration": 10.0, "score_window": 10.0})
    ref = in_process(params)
    assert np.array_equal(data.values(interfaces.Y_INTERSAMPLE), ref.y_fine[:, 0])
    assert np.array_equal(data.values(interfaces.Y), ref.y[:, 0])
    assert data.count(interfaces.Y) == 2 and data.stats["plant_sim"]["steps"] == 2
    recorded = decode_record(data.scenario)
    assert recorded["duration"] == 10.0 and recorded["controller"] == "open_loop"


# --------------------------------------------------------------------------- 6. middleware profile

def test_fastdds_profile_is_set_unless_the_user_chose_one_and_parses(env, tmp_path):
    """ros_env points Fast DDS at the package's XML profile (writer heartbeat 10 ms instead of
    3 s, see pcac_ros/graph/fastdds_profiles.xml) unless the user set a profile file; Fast DDS itself
    loads it without a parser error."""
    import xml.etree.ElementTree as ET
    variable, profile = ros_env.fastdds_profile()        # by the installed Fast DDS major
    other = ("FASTRTPS_DEFAULT_PROFILES_FILE" if variable == "FASTDDS_DEFAULT_PROFILES_FILE"
             else "FASTDDS_DEFAULT_PROFILES_FILE")
    element = "heartbeat_period" if ros_env.fastdds_major() >= 3 else "heartbeatPeriod"
    base = {k: v for k, v in os.environ.items()
            if k not in ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")}
    assert ros_env.ros_environ(base)[variable] == str(profile)
    assert other not in ros_env.ros_environ(base)
    assert ros_env.ros_environ({**base, variable: "/mine.xml"})[variable] == "/mine.xml"
    assert variable not in ros_env.ros_environ({**base, other: "/old.xml"})
    ns = {"d": "http://www.eprosima.com"}
    period = ET.parse(profile).getroot().find(
        f"d:profiles/d:data_writer[@is_default_profile='true']/d:times/d:{element}", ns)
    assert float(period.find("d:sec", ns).text) + 1e-9 * float(period.find("d:nanosec", ns).text) \
        == pytest.approx(0.01)
    assert env[variable] == str(profile)
    # the real parser: an unknown element would print "XMLPARSER Error" when a node starts
    code = ("import rclpy; from std_msgs.msg import Float64; rclpy.init(); "
            "n = rclpy.create_node('profile_probe'); n.create_publisher(Float64, 'probe', 10); "
            "n.destroy_node(); rclpy.shutdown(); print('ok')")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr
    assert "XMLPARSER" not in r.stdout + r.stderr
    assert "deprecated" not in (r.stdout + r.stderr).lower()
    bad = tmp_path / "bad.xml"             # the other major version's spelling
    wrong = "heartbeatPeriod" if element == "heartbeat_period" else "heartbeat_period"
    bad.write_text(profile.read_text().replace(element, wrong))
    r = subprocess.run([sys.executable, "-c", code], env={**env, variable: str(bad)},
                       capture_output=True, text=True, timeout=60)
    assert "XMLPARSER" in r.stdout + r.stderr     # the check above can fail


# --------------------------------------------------------------------------- 7. bounded teardown

@pytest.mark.parametrize("hang, expected_code, needle", [
    ("time.sleep(30)", 7, "teardown did not finish within 0.5 s; exiting with code 7"),
    # a C call that never releases the GIL: faulthandler's C thread dumps the stacks, libc's
    # timer thread exits with the node's code
    ("re.match(r'(a+)+$', 'a' * 60 + 'b')", 7, "most recent call first"),
    ("pass", 0, None),
])
def test_teardown_guard_bounds_a_hanging_teardown(env, hang, expected_code, needle):
    code = ("import re, time\n"
            "from pcac_ros.graph.runtime.teardown import teardown_guard\n"
            f"with teardown_guard('probe', lambda: 7 if {hang!r} != 'pass' else 0, timeout_s=0.5):\n"
            f"    {hang}\n")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=60)
    took = time.monotonic() - t0
    assert r.returncode == expected_code, r.stderr
    if needle:
        assert needle in r.stderr
        assert took < 20
