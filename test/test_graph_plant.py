"""Tests of plant_sim and disturbance as ROS 2 citizens: namespaces, one /clock per domain, the
resolved scenario on /pcac/scenario, sensor noise and MIMO channel topics, each against the
in-process engine bit for bit.

Processes are started from the ament prefix (``install/pcac_ros/lib/pcac_ros/<node>``) in a
ROS domain of the test's own (helpers of test/test_graph.py).
"""
from __future__ import annotations

import json
import signal
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import exit_code, logs
from test_graph import (
    LIB,
    PY,
    in_process,
    locked_domain,
    node_cmd,
    params_file,
    start,
    start_fake,
    start_recorder,
    stop_recorder,
    wait_until,
)

from pcac_ros.core import interfaces, scenario
from pcac_ros.core.interfaces import channel_topics, in_namespace
from pcac_ros.offline import bag as B

pytestmark = pytest.mark.skipif(not LIB.is_dir(),
                                reason="no ament prefix: run scripts/bootstrap.sh")


@pytest.fixture
def env():
    with locked_domain() as e:
        yield e


def recorded_topics(p: int, m: int, lw: int, namespace: str = "/", closed_loop: bool = True):
    """The recorder's ``topics`` parameter for a run with p outputs, m inputs, l_w channels."""
    names = [interfaces.CLOCK]
    names += channel_topics(interfaces.Y_INTERSAMPLE, p) + channel_topics(interfaces.W, lw)
    if closed_loop:
        names += channel_topics(interfaces.Y, p) + channel_topics(interfaces.U, m)
    names.append(interfaces.STATS)
    return "[" + ",".join(in_namespace(t, namespace) for t in names) + "]"


# --------------------------------------------------------------------------- one /clock per domain

def test_second_lockstep_plant_refuses_to_start(tmp_path, env, procs):
    """A lock-step plant refuses to start (exit 2) while another plant publishes /clock in its
    domain, whatever its namespace, and names it and the domain; it publishes no end of run, so
    the running graph's nodes go on."""
    pfile, _ = params_file(tmp_path, "open_loop_ts0.25", controller="lqg", duration=10.0,
                           score_window=10.0, input_timeout=60.0)
    # the first graph runs and then waits: its stand-in controller answers y_0 only after 60 s
    fake, _out, _ = start_fake(procs, tmp_path, env, "controller",
                               {"values": [0.0] * 40, "subscribers": 1, "delays": {"0": 60}})
    dist = start(procs, node_cmd("disturbance", "--params-file", pfile), env, tmp_path / "d.log")
    first_log = tmp_path / "p1.log"
    first = start(procs, node_cmd("plant_sim", "--params-file", pfile), env, first_log)
    wait_until(lambda: "graph connected" in first_log.read_text(errors="replace"), 60,
               "first plant running", first)
    second_log = tmp_path / "p2.log"
    second = start(procs, node_cmd("plant_sim", "--params-file", pfile, "-r", "__ns:=/robot2"),
                   env, second_log)
    assert exit_code(procs, second, 60) == 2, logs(procs)
    text = second_log.read_text()
    assert "[plant_sim] error: another node publishes /clock in ROS domain " \
        f"{env['ROS_DOMAIN_ID']} (ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']})" in text, text
    assert "discovery range LOCALHOST: /plant_sim." in text, text
    assert "Two lock-step graphs cannot share /clock" in text
    assert "graph connected" not in text and "statistics:" not in text
    # the first graph is untouched: its plant and disturbance still run; stopped, it ends
    assert first.poll() is None and dist.poll() is None, logs(procs)
    first.send_signal(signal.SIGINT)
    assert exit_code(procs, first, 30) == 0, logs(procs)
    assert exit_code(procs, dist, 30) == 0, logs(procs)
    fake.kill()


# --------------------------------------------------------------------------- sensor noise

def test_lockstep_with_sensor_noise_equals_in_process(tmp_path, env, procs):
    """y carries y(k T_s) + v_k (what the controller sees), y_intersample the true y(t); the
    graph equals the engine bit for bit."""
    K = 80
    pfile, params = params_file(tmp_path, "sensor_noise_ts0.25", duration=K * 0.25,
                                score_window=10.0, wait_for_recorder=True)
    bag = tmp_path / "noise.mcap"
    rec, _ = start_recorder(procs, tmp_path, env, pfile, bag)
    ctrl = start(procs, node_cmd("pcac_controller", "--params-file", pfile), env,
                 tmp_path / "c.log")
    start(procs, node_cmd("disturbance", "--params-file", pfile), env, tmp_path / "d.log")
    plant = start(procs, node_cmd("plant_sim", "--params-file", pfile), env, tmp_path / "p.log")
    assert exit_code(procs, plant, 120) == 0, logs(procs)
    assert exit_code(procs, ctrl, 60) == 0, logs(procs)
    stop_recorder(procs, rec)
    ref = in_process(params)
    assert not np.array_equal(ref.y_measured, ref.y)           # the noise is there
    data = B.read_bag(bag)
    assert np.array_equal(data.values(interfaces.Y), ref.y_measured[:, 0])
    assert np.array_equal(data.values(interfaces.U), ref.u_command[:, 0])
    assert np.array_equal(data.values(interfaces.Y_INTERSAMPLE), ref.y_fine[:, 0])
    assert np.array_equal(data.values(interfaces.W), ref.w_fine[:, 0])
    assert data.stats["plant_sim"]["steps"] == K


# --------------------------------------------------------------------------- scenario message

SCENARIO_LISTENER = textwrap.dedent("""
    import json, os, sys, time
    import rclpy
    from std_msgs.msg import String
    from pcac_ros.diagnostics import dump_stacks_on_sigusr1
    from pcac_ros.graph.qos import LATCHED_QOS

    dump_stacks_on_sigusr1()
    out_path, topic = sys.argv[1], sys.argv[2]
    rclpy.init()
    node = rclpy.create_node("scenario_listener")
    got = []
    def on_message(m):
        got.append(m.data)
        print(f"got {len(got)}", flush=True)

    sub = node.create_subscription(String, topic, on_message, LATCHED_QOS)
    print("listening", flush=True)
    matched = False
    end = time.monotonic() + 90
    # every message until the test is done with the run (a participant leaving mid-run is not
    # what is tested here)
    while not os.path.exists(out_path + ".stop") and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
        if not matched and sub.get_publisher_count() > 0:
            matched = True
            print("matched", flush=True)
    rclpy.spin_once(node, timeout_sec=0.2)
    open(out_path, "w").write(json.dumps(got))
    node.destroy_node()
    rclpy.try_shutdown()
""")


def listen_for_scenario(procs, tmp_path, env, topic=interfaces.SCENARIO):
    """A subscriber to the scenario topic in its own process; once ``stop_listener`` is called
    it writes the messages it got (a JSON list) to the returned path and exits."""
    script = tmp_path / "scenario_listener.py"
    script.write_text(SCENARIO_LISTENER)
    out, log = tmp_path / "scenario.json", tmp_path / "listener.log"
    listener = start(procs, [PY, script, out, topic], env, log)
    wait_until(lambda: "listening" in log.read_text(), 60, "listener up", listener)
    return listener, out, log


def stop_listener(procs, listener, out) -> list[str]:
    Path(f"{out}.stop").touch()
    assert exit_code(procs, listener, 60) == 0, logs(procs)
    return json.loads(out.read_text())


def test_every_node_publishes_its_own_section(tmp_path, env, procs):
    """Each node's message holds the parameters it owns (shared + its section), as declared,
    derived defaults resolved and -p overrides applied; their union is the run's scenario."""
    from pcac_ros.core import record
    # real time: the plant lives 10 s, so the listener (not a recorder: nobody waits for it)
    # has time to discover its latched section; in lock-step the run can end first under load
    pfile, params = params_file(tmp_path, "lqg_im_ts0.25", duration=10.0, score_window=10.0,
                                wait_for_recorder=False, clock_mode="realtime")
    listener, out, log = listen_for_scenario(procs, tmp_path, env)
    extra = ["-p", "noise_seed:=7"]
    start(procs, node_cmd("disturbance", "--params-file", pfile, *extra), env, tmp_path / "d.log")
    ctrl = start(procs, node_cmd("lqg_controller", "--params-file", pfile, *extra), env,
                 tmp_path / "c.log")
    # the listener is no recorder, which the plant would wait for: let it have both first
    wait_until(lambda: "got 2" in log.read_text(), 60, "two sections heard", listener)
    plant = start(procs, node_cmd("plant_sim", "--params-file", pfile, *extra), env,
                  tmp_path / "p.log")
    wait_until(lambda: "got 3" in log.read_text(), 60, "the plant's section heard", listener)
    assert exit_code(procs, plant, 120) == 0, logs(procs)
    assert exit_code(procs, ctrl, 60) == 0, logs(procs)
    messages = [record.parse_section_message(t) for t in stop_listener(procs, listener, out)]
    by_section = {m["section"]: m for m in messages}
    assert sorted(by_section) == ["disturbance", "lqg_controller", "plant_sim"]
    want = dict(params, noise_seed=7)
    for section, message in by_section.items():
        owned = {p.name for p in scenario.parameters_for_node(section)}
        assert set(message["parameters"]) == owned and message["namespace"] == "/"
        assert message["parameters"] == {k: want[k] for k in owned}
    assert by_section["disturbance"]["parameters"]["frequency"] == params["frequency"]  # w_p
    assert record.scenario_from_messages(json.loads(out.read_text())) == \
        {**want, "bag_path": ""}


# --------------------------------------------------------------------------- MIMO

def _mimo_graph(tmp_path, env, procs, controller: str, **extra):
    K = 40
    pfile, params = params_file(tmp_path, "mimo_2x2_ts0.25", controller=controller,
                                duration=K * 0.25, score_window=5.0, wait_for_recorder=True,
                                **extra)
    closed = controller != "open_loop"
    bag = tmp_path / "mimo.mcap"
    rec, _ = start_recorder(procs, tmp_path, env, pfile, bag,
                            extra=["-p", f"topics:={recorded_topics(2, 2, 2, closed_loop=closed)}"])
    ctrl = None
    if closed:
        node = "lqg_controller" if controller == "lqg" else "pcac_controller"
        ctrl = start(procs, node_cmd(node, "--params-file", pfile), env, tmp_path / "c.log")
    start(procs, node_cmd("disturbance", "--params-file", pfile), env, tmp_path / "d.log")
    plant = start(procs, node_cmd("plant_sim", "--params-file", pfile), env, tmp_path / "p.log")
    assert exit_code(procs, plant, 120) == 0, logs(procs)
    if ctrl is not None:
        assert exit_code(procs, ctrl, 60) == 0, logs(procs)
    stop_recorder(procs, rec)
    return params, B.read_bag(bag), K


def test_mimo_open_loop_lockstep_equals_in_process(tmp_path, env, procs):
    """2 outputs, 2 disturbance channels: one topic per channel, each equal to the engine's."""
    params, data, K = _mimo_graph(tmp_path, env, procs, "open_loop")
    ref = in_process(params)
    for j in range(2):
        assert np.array_equal(data.values(f"{interfaces.Y_INTERSAMPLE}_{j + 1}"),
                              ref.y_fine[:, j])
        assert np.array_equal(data.values(f"{interfaces.W}_{j + 1}"), ref.w_fine[:, j])
    assert not np.array_equal(ref.w_fine[:, 0], ref.w_fine[:, 1])    # gains 1 and 0.5
    stats = data.stats["plant_sim"]
    assert stats["steps"] == K and stats["nonfinite_w"] == 0
    assert data.count(interfaces.CLOCK) == K


@pytest.mark.parametrize("controller", ["lqg", "pcac"])
def test_mimo_closed_loop_lockstep_equals_in_process(tmp_path, env, procs, controller):
    """With sensor noise on both outputs (another level each): the controller sees y + v_k in
    the graph exactly as in pcac-ros sim."""
    params, data, K = _mimo_graph(tmp_path, env, procs, controller,
                                  sensor_noise_std=[1e-3, 2e-3], noise_seed=5)
    assert params["sensor_noise_std"] == [1e-3, 2e-3]
    ref = in_process(params)
    for j in range(2):
        assert np.array_equal(data.values(f"{interfaces.Y}_{j + 1}"), ref.y_measured[:, j])
        assert np.array_equal(data.values(f"{interfaces.U}_{j + 1}"), ref.u_command[:, j])
        assert np.array_equal(data.values(f"{interfaces.Y_INTERSAMPLE}_{j + 1}"),
                              ref.y_fine[:, j])
        assert np.array_equal(data.values(f"{interfaces.W}_{j + 1}"), ref.w_fine[:, j])
    assert data.stats["plant_sim"]["steps"] == K


# --------------------------------------------------------------------------- namespaces

def test_namespaced_lockstep_open_loop_run(tmp_path, env, procs):
    """``-r __ns:=/robot1`` on every node: the run's topics are under /robot1 (the handshake
    with resolved names), /clock stays global, and the run equals the engine."""
    K = 40
    pfile, params = params_file(tmp_path, "open_loop_ts0.25", duration=K * 0.25,
                                score_window=5.0, wait_for_recorder=True)
    ns = ["-r", "__ns:=/robot1"]
    bag = tmp_path / "ns.mcap"
    topics = recorded_topics(1, 1, 1, "/robot1", closed_loop=False)
    rec, _ = start_recorder(procs, tmp_path, env, pfile, bag, extra=[*ns, "-p",
                                                                     f"topics:={topics}"])
    listener, out, log = listen_for_scenario(procs, tmp_path, env, "/robot1/pcac/scenario")
    plant = start(procs, node_cmd("plant_sim", "--params-file", pfile, *ns), env,
                  tmp_path / "p.log")
    wait_until(lambda: "matched" in log.read_text(), 60, "listener matched", listener)
    start(procs, node_cmd("disturbance", "--params-file", pfile, *ns), env, tmp_path / "d.log")
    assert exit_code(procs, plant, 120) == 0, logs(procs)
    stop_recorder(procs, rec)
    messages = [json.loads(t) for t in stop_listener(procs, listener, out)]
    assert messages and all(m["namespace"] == "/robot1" for m in messages), messages
    data = B.read_bag(bag)
    ref = in_process(params)
    assert np.array_equal(data.values("/robot1/pcac/y_intersample"), ref.y_fine[:, 0])
    assert np.array_equal(data.values("/robot1/pcac/w"), ref.w_fine[:, 0])
    assert data.count(interfaces.CLOCK) == K
    nodes = {json.loads(s)["node"] for s in data.strings("/robot1/pcac/stats")}
    assert nodes >= {"plant_sim", "disturbance"}
    assert "namespace /robot1" in (tmp_path / "p.log").read_text()


def test_realtime_graphs_in_two_namespaces_run_side_by_side(tmp_path, env, procs):
    """Real time publishes no /clock: two open-loop graphs in /robot1 and /robot2 of one domain
    run at once, each disturbance ticking on its own plant's y (no cross-talk: every fine point
    once, no w held)."""
    K = 16
    pfile, _ = params_file(tmp_path, "open_loop_ts0.25", duration=K * 0.25, score_window=2.0,
                           clock_mode="realtime")
    plants = []
    for robot in ("robot1", "robot2"):
        ns = ["-r", f"__ns:=/{robot}"]
        start(procs, node_cmd("disturbance", "--params-file", pfile, *ns), env,
              tmp_path / f"d_{robot}.log")
        plants.append(start(procs, node_cmd("plant_sim", "--params-file", pfile, *ns), env,
                            tmp_path / f"p_{robot}.log"))
    for plant in plants:
        assert exit_code(procs, plant, 120) == 0, logs(procs)
    for robot in ("robot1", "robot2"):
        text = (tmp_path / f"p_{robot}.log").read_text()
        stats = json.loads(text.split("statistics: ", 1)[1].splitlines()[0])
        assert stats["steps"] == K and stats["w_misses"] == 0, text
        d_text = (tmp_path / f"d_{robot}.log").read_text()
        d_stats = json.loads(d_text.split("statistics: ", 1)[1].splitlines()[0])
        assert d_stats["samples"] == K * 50 + 1, d_text


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


# --------------------------------------------------------------------------- per-tick columns

def test_series_behaves_as_the_list_it_replaces_in_8_bytes_a_value():
    """runtime.series.Series against a list fed the same values: length, truth, elements
    (Python scalars, bit for bit), slices, negative indices, iteration, np.asarray, growth past
    its first capacity; and its memory per value (tracemalloc) against the list's."""
    import math
    import tracemalloc

    from pcac_ros.graph.runtime.series import Series
    rng = np.random.default_rng(7)
    values = rng.standard_normal(5000).tolist() + [math.inf, -0.0, 5e-324]
    s, ref = Series(np.float64, capacity=100), []
    assert not s and len(s) == 0
    for v in values:
        s.append(v)
        ref.append(v)
    assert s and len(s) == len(ref)
    for i in (0, 1, 99, 100, 101, 4999, -1, -3):
        assert type(s[i]) is float and math.copysign(1, s[i]) == math.copysign(1, ref[i])
        assert s[i] == ref[i] or (math.isnan(s[i]) and math.isnan(ref[i]))
    assert s[10:20].tolist() == ref[10:20] and s[:].tolist() == ref
    assert list(s) == ref and np.asarray(s, dtype=float).tolist() == ref
    copied = np.array(s, copy=True)
    copied[0] += 1.0
    assert s[0] == ref[0]                                  # a copy when asked for one
    with pytest.raises(IndexError):
        s[len(ref)]
    stamps = Series(np.int64, 4)
    for t in (1_797_887_263_350_303_665, 0, 2**62):
        stamps.append(t)
    assert list(stamps) == [1_797_887_263_350_303_665, 0, 2**62] and type(stamps[0]) is int

    def bytes_per_value(make, n=200_000):
        tracemalloc.start()
        col = make()
        for i in range(n):
            col.append(i * 0.5 + 0.25)
        size, _ = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return size / n
    as_series = bytes_per_value(lambda: Series(np.float64, 200_000))
    as_list = bytes_per_value(list)
    print(f"\nbytes per value: Series {as_series:.1f}, list {as_list:.1f}")
    assert as_series <= 8.5 and as_list >= 3 * as_series
