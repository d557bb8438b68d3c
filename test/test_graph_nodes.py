"""Graphs started by hand, one process per node as ``ros2 run`` starts them (the executables
under ``install/pcac_ros/lib/pcac_ros/``): the recorder given nothing but ``bag_path`` writes a
bag that scores, labels and replays like one from ``pcac-ros run``, ends by itself with the run,
and does so in a namespace (``-r __ns:=/robot1``) and for a MIMO plant too.

Helpers and the per-test ROS domain come from test_graph.py.
"""
from __future__ import annotations

import json
import time

import numpy as np
import pytest
import yaml
from conftest import exit_code, logs
from test_graph import (CONFIG, LIB, in_process, locked_domain, node_cmd, params_file, run_cli,
                        start, wait_until)

from pcac_ros.base import EXIT_ABORTED
from pcac_ros.core import interfaces
from pcac_ros.core.interfaces import channel_topics, in_namespace
from pcac_ros.core.record import decode_record
from pcac_ros.offline import bag as B
from pcac_ros.offline.scoring import score_bag

pytestmark = pytest.mark.skipif(not LIB.is_dir(), reason="no ament prefix: run scripts/bootstrap.sh")

@pytest.fixture
def env():
    """The environment of the test's own ROS domain (test_graph.py)."""
    with locked_domain() as e:
        yield e


#: the nodes of a closed loop with LQG, in start order (the recorder first, as the launcher)
LQG_GRAPH = ("recorder", "disturbance", "lqg_controller", "plant_sim")


def start_graph(procs, tmp_path, env, pfile, bag, nodes=LQG_GRAPH, ros_args=()):
    """Every node with the params file, except the recorder: it gets only ``bag_path``."""
    out = {}
    for node in nodes:
        args = ["-p", f"bag_path:={bag}"] if node == "recorder" else ["--params-file", pfile]
        out[node] = start(procs, node_cmd(node, *args, *ros_args), env,
                          tmp_path / f"{node}.log")
    return out


def for_every_namespace(pfile):
    """The params file with each node section as ``/**/<node>``: ROS applies a bare ``<node>``
    section only to the node of that name in the root namespace."""
    doc = yaml.safe_load(pfile.read_text())
    out = pfile.with_name(pfile.stem + "_any_ns.yaml")
    out.write_text(yaml.safe_dump({k if k.startswith("/**") else f"/**/{k}": v for k, v in doc.items()},
                                  sort_keys=False))
    return out


def assert_all_exit(procs, graph: dict, codes: dict | None = None, timeout: float = 180):
    """Every node exits by itself (no signal is sent) with its expected code (default 0)."""
    for node, proc in graph.items():
        want = (codes or {}).get(node, 0)
        assert exit_code(procs, proc, timeout) == want, f"{node}\n{logs(procs)}"


def sim_json(env, config: str, **overrides) -> dict:
    args = ["sim", CONFIG / f"{config}.yaml", "--json"]
    for k, v in overrides.items():
        args += ["--param", f"{k}={v}"]
    r = run_cli(args, env)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def replay_json(env, bag) -> dict:
    r = run_cli(["replay", bag, "--json"], env)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout)


def check_bag_equals_sim(env, bag, config, params, overrides, namespace="/"):
    """The bag's numbers are the in-process run's, its score is ``pcac-ros sim``'s, its label
    the scenario's, and ``pcac-ros replay`` finds the recorded inputs identical."""
    data = B.read_bag(bag)
    assert data.complete
    sections = json.loads(data.scenario["sections"])     # the record is the nodes' own
    assert {"plant_sim", "disturbance"} <= set(sections), sections
    ref = in_process(params)
    p, m = ref.y.shape[1], ref.u_command.shape[1]
    for j, t in enumerate(channel_topics(interfaces.Y, p)):
        assert np.array_equal(data.values(in_namespace(t, namespace)), ref.y[:, j]), t
    for j, t in enumerate(channel_topics(interfaces.U, m)):
        assert np.array_equal(data.values(in_namespace(t, namespace)), ref.u_command[:, j]), t
    for j, t in enumerate(channel_topics(interfaces.Y_INTERSAMPLE, p)):
        assert np.array_equal(data.values(in_namespace(t, namespace)), ref.y_fine[:, j]), t
    r = score_bag(bag)
    sim = sim_json(env, config, **overrides)
    for key in ("rms", "rms_sampled", "u_max_abs"):
        assert abs(r[key] - sim[key]) <= 1e-9 * abs(sim[key]), key
        assert r[key] == sim[key], key                  # lock-step: bit for bit
    assert r["controller"] == sim["controller"] and r["complete"] and r["steps"] == sim["steps"]
    rep = replay_json(env, bag)
    assert rep["verdict"] == "identical" and rep["steps_compared"] == sim["steps"]
    return data, r


# --------------------------------------------------------------------------- by hand, root

SHORT = {"duration": 40.0, "score_window": 20.0}


def test_recorder_with_only_bag_path_records_the_plants_scenario(tmp_path, env, procs):
    """LQG + internal model started by hand; the recorder knows only its bag path: it stores
    the plant's scenario (so the bag is labelled lqg_im, scores as `pcac-ros sim` and replays
    identically), and every node, the recorder too, exits 0 by itself at the end."""
    pfile, params = params_file(tmp_path, "lqg_im_ts0.25", wait_for_recorder=True, **SHORT)
    bag = tmp_path / "by_hand.mcap"
    graph = start_graph(procs, tmp_path, env, pfile, bag)
    assert_all_exit(procs, graph)
    data, r = check_bag_equals_sim(env, bag, "lqg_im_ts0.25", params, SHORT)
    assert r["controller"] == "lqg_im"
    assert decode_record(data.scenario)["internal_model"] is True
    assert decode_record(data.scenario)["bag_path"] == str(bag)   # the recorder's own
    assert {"plant_sim", "disturbance", "lqg_controller", "recorder"} <= set(data.stats)
    assert "the plant reported the end of the run (end)" in \
        (tmp_path / "recorder.log").read_text()


# --------------------------------------------------------------------------- namespace

def test_graph_in_a_namespace(tmp_path, env, procs):
    """The same graph with ``-r __ns:=/robot1`` on every node: every recorded topic but
    /clock is under /robot1, and the bag scores, labels and replays the same."""
    pfile, params = params_file(tmp_path, "lqg_im_ts0.25", wait_for_recorder=True, **SHORT)
    bag = tmp_path / "robot1.mcap"
    graph = start_graph(procs, tmp_path, env, for_every_namespace(pfile), bag,
                        ros_args=("-r", "__ns:=/robot1"))
    assert_all_exit(procs, graph)
    data, r = check_bag_equals_sim(env, bag, "lqg_im_ts0.25", params, SHORT,
                                   namespace="/robot1")
    assert r["namespace"] == "/robot1" and r["controller"] == "lqg_im"
    assert set(data.topics) == set(B.run_topics(params, "/robot1"))
    assert all(t.startswith("/robot1/pcac/") for t in data.topics if t != interfaces.CLOCK)
    assert data.metadata[B.RECORDING_METADATA]["namespace"] == "/robot1"


# --------------------------------------------------------------------------- MIMO

def test_mimo_graph_by_hand(tmp_path, env, procs):
    """The 2x2 plant with LQG + internal model: the controller assembles y_k from both output
    channels and answers on both input channels; the recorder, given only its bag path, finds
    the channel topics (from the graph, then the plant's scenario) and the bag scores as
    `pcac-ros sim` and replays identically."""
    over = dict(SHORT, controller="lqg")
    pfile, params = params_file(tmp_path, "mimo_2x2_ts0.25", wait_for_recorder=True, **over)
    bag = tmp_path / "mimo.mcap"
    graph = start_graph(procs, tmp_path, env, pfile, bag)
    assert_all_exit(procs, graph)
    data, r = check_bag_equals_sim(env, bag, "mimo_2x2_ts0.25", params, over)
    assert set(data.topics) == set(B.run_topics(params))
    assert interfaces.Y not in data.topics and (r["outputs"], r["inputs"]) == (2, 2)
    assert data.stats["lqg_controller"]["steps"] == r["steps"]


# --------------------------------------------------------------------------- abort

def test_recorder_exits_aborted_after_the_plants_abort(tmp_path, env, procs):
    """The controller is killed mid-run; the plant aborts after input_timeout and the
    recorder, having recorded the plant's abort and its last messages, finalizes the bag and
    exits with EXIT_ABORTED by itself; the disturbance ends with exit 0."""
    pfile, _ = params_file(tmp_path, "lqg_ts0.25", wait_for_recorder=True,
                           duration=4000.0, score_window=20.0, input_timeout=1.0)
    bag = tmp_path / "abort.mcap"
    graph = start_graph(procs, tmp_path, env, pfile, bag)
    plant_log = tmp_path / "plant_sim.log"
    wait_until(lambda: "starting the run" in plant_log.read_text(errors="replace"), 120,
               "the run started", graph["plant_sim"])
    time.sleep(0.5)
    controller = graph.pop("lqg_controller")
    controller.kill()
    controller.wait(timeout=10)
    assert_all_exit(procs, graph, {"plant_sim": EXIT_ABORTED, "recorder": EXIT_ABORTED})
    data = B.read_bag(bag)
    assert data.complete
    assert data.stats["plant_sim"]["event"] == "abort"
    r = score_bag(bag)
    assert "abort" in r and not r["complete"] and r["bag_closed"]
    assert 0 < r["steps"] < r["steps_planned"]
    assert "the plant aborted the run" in (tmp_path / "recorder.log").read_text()
