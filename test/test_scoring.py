"""``pcac-ros score`` and ``pcac-ros replay``: scoring and replay from the bag alone.

Bags come from in-process runs written with :func:`pcac_ros.offline.scoring.write_run_bag` (no ROS), and
once from a real ROS 2 graph run (``pcac-ros run``, lock-step), which is compared with
``pcac-ros sim`` of the same scenario.
"""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pcac_ros import cli
from pcac_ros.core import engine, interfaces, metrics, registry
from pcac_ros.core.scenario import dump_scenario_yaml, load_scenario_file, validate
from pcac_ros.offline.bag import BagWriter, cdr_float64, read_bag
from pcac_ros.offline.replay import replay_bag
from pcac_ros.offline.scoring import score_bag, write_run_bag

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"


def run(params):
    return engine.run_scenario(params)


def cli_run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def lqg_bag(tmp_path_factory):
    """LQG + IM at T_s = 0.25, 60 s (score window 20 s), in-process, as a bag."""
    params = load_scenario_file(CONFIG / "lqg_im_ts0.25.yaml",
                                {"duration": 60.0, "score_window": 20.0})
    res = run(params)
    path = write_run_bag(res, params, tmp_path_factory.mktemp("bags") / "lqg_im.mcap",
                         scenario="lqg_im_ts0.25")
    return path, params, res


@pytest.fixture(scope="module")
def pcac_bag(tmp_path_factory):
    """PCAC at T_s = 1, 150 s, in-process, as a bag (the input hits its bounds here)."""
    params = load_scenario_file(CONFIG / "pcac_ts0.25.yaml",
                                {"sample_interval": 1.0, "duration": 150.0, "score_window": 50.0})
    res = run(params)
    path = write_run_bag(res, params, tmp_path_factory.mktemp("bags") / "pcac.mcap")
    return path, params, res


# --- score ---------------------------------------------------------------------------------
def test_score_equals_in_process_result(lqg_bag, pcac_bag):
    for path, params, res in (lqg_bag, pcac_bag):
        r = score_bag(path)
        assert r["rms"] == res.rms                      # bit for bit
        assert r["rms_sampled"] == res.rms_sampled
        assert r["steps"] == res.steps == r["steps_planned"]
        assert r["window"] == [res.t_end - params["score_window"], res.t_end]
        assert r["u_max_abs"] == float(np.max(np.abs(res.u_applied)))
        assert r["complete"] and "warning" not in r


def test_score_equals_pcac_ros_sim(capsys, tmp_path):
    """Same scenario file and overrides: the bag's score equals ``pcac-ros sim``."""
    over = ["duration=60.0", "score_window=20.0"]
    code, out, _ = cli_run(capsys, "sim", CONFIG / "lqg_ts0.25.yaml",
                           *sum([["--param", o] for o in over], []), "--json")
    assert code == 0
    sim = json.loads(out)
    params = load_scenario_file(CONFIG / "lqg_ts0.25.yaml",
                                {"duration": 60.0, "score_window": 20.0})
    path = write_run_bag(run(params), params, tmp_path / "lqg.mcap")
    code, out, err = cli_run(capsys, "score", path, "--json")
    assert code == 0 and err == ""
    (r,) = json.loads(out)
    for key in ("rms", "rms_sampled", "steps", "u_max_abs", "window", "sample_interval",
                "controller"):
        assert r[key] == sim[key], key


def test_bound_shares_pcac(pcac_bag):
    path, params, res = pcac_bag
    r = score_bag(path)
    u = res.u_applied[:, 0]
    du = np.diff(np.concatenate([[0.0], u]))
    exp_u = np.mean(np.abs(u) >= params["u_max"] * (1 - 1e-9))
    exp_du = np.mean(np.abs(du) >= params["du_max"] * (1 - 1e-9))
    assert r["u_at_bound_share"] == pytest.approx(exp_u, abs=0)
    assert r["du_at_bound_share"] == pytest.approx(exp_du, abs=0)
    assert 0 < r["u_at_bound_share"] + r["du_at_bound_share"]   # this run does touch a bound
    assert r["u_max_abs"] <= params["u_max"]


def test_score_window_option(lqg_bag):
    path, params, res = lqg_bag
    r = score_bag(path, window=5.0)
    assert r["rms"] == metrics.rms_window(res.t_fine, res.y_fine[:, 0], 5.0)
    assert r["rms_sampled"] == metrics.rms_window(res.t, res.y[:, 0], 5.0, t_end=res.t_end)
    assert r["window"] == [res.t_end - 5.0, res.t_end]


def test_score_table_json_csv(capsys, lqg_bag, pcac_bag):
    code, out, err = cli_run(capsys, "score", lqg_bag[0], pcac_bag[0])
    assert code == 0 and err == ""
    lines = out.strip().splitlines()
    assert len(lines) == 3                               # header + one row per bag
    assert "RMS intersample" in lines[0] and "max|u|" in lines[0] and "deadline" in lines[0]
    assert lines[1].startswith("lqg_im_ts0.25") and " lqg_im " in lines[1]
    assert " pcac " in lines[2]
    code, out, _ = cli_run(capsys, "score", lqg_bag[0], pcac_bag[0], "--csv")
    rows = [ln.split(",") for ln in out.strip().splitlines()]
    assert len(rows) == 3 and rows[0][0] == "scenario"
    rms_col = rows[0].index("rms")
    assert float(rows[1][rms_col]) == score_bag(lqg_bag[0])["rms"]
    code, out, _ = cli_run(capsys, "score", pcac_bag[0], "--json", "--window", "10")
    (r,) = json.loads(out)
    assert r["window"][1] - r["window"][0] == pytest.approx(10.0)
    assert "params" not in r


def test_realtime_deadline_statistics(capsys, tmp_path):
    params = load_scenario_file(CONFIG / "lqg_ts0.25.yaml",
                                {"duration": 20.0, "score_window": 10.0,
                                 "clock_mode": "realtime"})
    stats = {"plant_sim": {"node": "plant_sim", "event": "end", "clock_mode": "realtime",
                           "deadline_misses": 3, "w_misses": 0,
                           "jitter_ms": {"median": 0.1, "p99": 0.75, "max": 1.5}},
             "lqg_controller": {"node": "lqg_controller",
                                "compute_ms": {"median": 0.05, "p99": 0.2, "max": 0.3}}}
    path = write_run_bag(run(params), params, tmp_path / "rt.mcap", stats=stats)
    r = score_bag(path)
    assert r["clock_mode"] == "realtime" and r["deadline_misses"] == 3
    assert r["jitter_ms"]["p99"] == 0.75 and r["compute_ms"]["p99"] == 0.2
    code, out, _ = cli_run(capsys, "score", path)
    # the table's cells by column (cells are separated by two or more spaces)
    header, row = (re.split(r"\s{2,}", line.strip()) for line in out.strip().splitlines()[:2])
    cell = dict(zip(header, row, strict=True))
    assert cell["mode"] == "realtime" and cell["deadline misses"] == "3"
    assert float(cell["jitter p99 ms"]) == 0.75 and float(cell["compute p99 ms"]) == 0.2
    code, out, _ = cli_run(capsys, "score", path, "--csv")
    head, values = (line.split(",") for line in out.strip().splitlines())
    csv_cell = dict(zip(head, values, strict=True))
    assert csv_cell["deadline_misses"] == "3" and float(csv_cell["jitter_p99_ms"]) == 0.75
    assert float(csv_cell["compute_p99_ms"]) == 0.2


def test_truncated_bag_scored_up_to_its_end(capsys, tmp_path):
    params = load_scenario_file(CONFIG / "lqg_ts0.25.yaml", {"duration": 100.0,
                                                            "score_window": 10.0})
    res = run(params)
    full = write_run_bag(res, params, tmp_path / "full.mcap")
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[:int(len(data) * 0.6)])       # a recorder killed mid-run
    bag = read_bag(cut, warn=False)
    assert not bag.complete
    r = score_bag(cut)
    K = r["steps"]
    assert 0 < K < res.steps and "warning" in r
    N = res.substeps
    # equals the engine's numbers over the first K intervals
    assert r["rms"] == metrics.rms_window(res.t_fine[:K * N + 1], res.y_fine[:K * N + 1, 0], 10.0)
    assert r["rms_sampled"] == metrics.rms_window(res.t[:K], res.y[:K, 0], 10.0,
                                                  t_end=res.t_fine[K * N])
    # the end is missing: exit 4 with the missing steps named, unless scored anyway
    code, out, err = cli_run(capsys, "score", cut)
    assert code == 4 and out == ""
    assert err.count("\n") == 1 and "incomplete recording" in err and str(cut) in err
    Ky = bag.count(interfaces.Y)                       # samples recorded (>= K scored)
    assert f"missing samples k = {Ky}..{res.steps - 1} (t = {Ky * 0.25:g} .. 99.75 s)" in err
    code, out, err = cli_run(capsys, "score", cut, "--allow-incomplete")
    assert code == 0
    assert err.count("\n") == 1 and "warning" in err and str(cut) in err
    assert f"missing samples k = {Ky}..{res.steps - 1} " in err
    assert f"{K}/{res.steps}" in out
    # without summary via write_run_bag(complete=False) too
    nosum = write_run_bag(res, params, tmp_path / "nosum.mcap", complete=False)
    r2 = score_bag(nosum)
    assert not r2["complete"] and "warning" in r2 and r2["steps"] <= res.steps


def test_run_that_ended_early_is_not_complete(tmp_path):
    """A closed bag of a run stopped at step 30 of 80 (e.g. Ctrl-C) scores with
    ``complete: false`` and says how many steps were recorded and planned."""
    params = validate({"controller": "lqg", "sample_interval": 5.0, "duration": 400.0})
    short = engine.run_scenario(validate(dict(params, duration=150.0, score_window=100.0)))
    bag = write_run_bag(short, params, tmp_path / "early.mcap")
    r = score_bag(bag)
    assert r["bag_closed"] and not r["complete"]
    assert (r["steps"], r["steps_planned"]) == (30, 80)
    assert "30 of 80 steps" in r["warning"]


def _one_line_error(capsys, path, what):
    code, out, err = cli_run(capsys, "score", path)
    assert code == 1, err
    assert out == ""
    assert err.count("\n") == 1 and str(path) in err and "Traceback" not in err
    for w in what:
        assert w in err, err
    return err


def test_unusable_bags(capsys, tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    _one_line_error(capsys, empty, ["empty file"])
    text = tmp_path / "notes.mcap"
    text.write_text("not a bag\n")
    _one_line_error(capsys, text, ["not an MCAP file"])
    _one_line_error(capsys, tmp_path / "missing.mcap", ["no such bag file"])
    params = validate({"controller": "lqg", "duration": 10.0, "score_window": 5.0})
    only_y = tmp_path / "only_y.mcap"
    with BagWriter(only_y, params) as w:
        for k in range(10):
            w.write(interfaces.Y, cdr_float64(0.0), k)
    _one_line_error(capsys, only_y, ["missing required topics", interfaces.Y_INTERSAMPLE,
                                     interfaces.U])
    no_meta = tmp_path / "no_meta.mcap"
    with BagWriter(no_meta) as w:
        w.write(interfaces.Y, cdr_float64(0.0), 0)
    _one_line_error(capsys, no_meta, ["no scenario", "pcac/scenario topic", "--config"])
    # several bags: the good ones are scored, the bad one reported, exit 1
    good = write_run_bag(run(params), params, tmp_path / "good.mcap")
    code, out, err = cli_run(capsys, "score", good, empty)
    assert code == 1 and len(out.strip().splitlines()) == 2 and str(empty) in err


def test_open_loop_bag(capsys, tmp_path):
    params = load_scenario_file(CONFIG / "open_loop_ts0.25.yaml",
                                {"duration": 50.0, "score_window": 20.0})
    res = run(params)
    path = write_run_bag(res, params, tmp_path / "ol.mcap")
    r = score_bag(path)
    assert r["rms"] == res.rms and r["controller"] == "open_loop" and r["u_max_abs"] == 0.0
    code, _, err = cli_run(capsys, "replay", path)
    assert code == 1 and "nothing to replay" in err and err.count("\n") == 1


# --- replay --------------------------------------------------------------------------------
def test_replay_unchanged_is_identical(capsys, lqg_bag, pcac_bag):
    for path, _, res in (lqg_bag, pcac_bag):
        r = replay_bag(path)
        assert r["identical"] and r["max_abs_diff"] == 0.0 and r["steps_compared"] == res.steps
        code, out, _ = cli_run(capsys, "replay", path)
        assert code == 0
        assert "identical" in out and "max abs diff     0" in out


def test_replay_changed_controller_reports_step(capsys, tmp_path, pcac_bag, lqg_bag):
    path, params, res = pcac_bag
    changed = dict(params, move_weight=params["move_weight"] * 10)
    cfg = tmp_path / "pcac_changed.yaml"
    cfg.write_text(dump_scenario_yaml(changed))
    code, out, err = cli_run(capsys, "replay", path, "--config", cfg, "--json")
    assert code == 1, err
    r = json.loads(out)
    assert not r["identical"] and r["verdict"] == "differ"
    assert r["changed_parameters"] == {"move_weight": [params["move_weight"],
                                                       changed["move_weight"]]}
    # independently: the first step where a controller with the new weight answers differently
    ctrl = registry.build_controller(validate(changed))
    mine = np.array([ctrl.make_step(res.y[k])[0] for k in range(res.steps)])
    k0 = int(np.argmax(mine != res.u_command[:, 0]))
    assert r["first_diff_step"] == k0
    assert r["first_diff_replayed"] == mine[k0]
    assert r["first_diff_recorded"] == res.u_command[k0, 0]
    assert r["max_abs_diff"] == float(np.max(np.abs(mine - res.u_command[:, 0])))
    code, out, _ = cli_run(capsys, "replay", path, "--config", cfg)
    assert code == 1 and f"step k = {k0}" in out and "verdict          differ" in out
    # LQG with a detuned model (--param on top of the bag's own parameters)
    code, out, _ = cli_run(capsys, "replay", lqg_bag[0], "--param",
                           "model_frequency_factor=1.02", "--json")
    r = json.loads(out)
    assert code == 1 and r["first_diff_step"] >= 1 and r["max_abs_diff"] > 0
    # within a tolerance: exit 0, verdict 'match'
    code, out, _ = cli_run(capsys, "replay", lqg_bag[0], "--param",
                           "model_frequency_factor=1.02", "--atol", "1e3", "--json")
    assert code == 0 and json.loads(out)["verdict"] == "match"


# --- a real ROS 2 graph run --------------------------------------------------------------------
def _ros_available() -> bool:
    try:
        from pcac_ros.graph import ros_env
        ros_env.find_executable("plant_sim")
        import rclpy  # noqa: F401
        return True
    except Exception:  # noqa: BLE001
        return False


@pytest.fixture(scope="module")
def ros_bag(tmp_path_factory):
    if not _ros_available():
        pytest.skip("ROS 2 nodes not installed (run scripts/bootstrap.sh)")
    bag = tmp_path_factory.mktemp("rosbag") / "lqg_im_ts5.mcap"
    args = [str(REPO / ".venv/bin/pcac-ros") if (REPO / ".venv/bin/pcac-ros").exists()
            else sys.executable, "run", str(CONFIG / "lqg_im_ts5.yaml"), "--param",
            "duration=50.0", "--param", "score_window=20.0", "--bag", str(bag), "--json"]
    if args[0] == sys.executable:
        args.insert(1, "-m")
        args.insert(2, "pcac_ros.cli")
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    proc = subprocess.run(args, capture_output=True, text=True, timeout=180, env=env,
                          cwd=tmp_path_factory.getbasetemp())
    assert proc.returncode == 0, proc.stderr[-2000:]
    return bag, json.loads(proc.stdout)


def test_real_ros_bag_numbers_equal_in_process(capsys, ros_bag):
    """Every recorded number equals the in-process run, and the score of the recorded part
    equals the engine's score of the same part (whatever the recorder kept)."""
    bag, run_out = ros_bag
    params = load_scenario_file(CONFIG / "lqg_im_ts5.yaml",
                                {"duration": 50.0, "score_window": 20.0})
    res = run(params)
    b = read_bag(bag, warn=False)
    yf = b.values(interfaces.Y_INTERSAMPLE)
    assert b.values(interfaces.Y).tolist() == res.y[:, 0].tolist()
    assert b.values(interfaces.U).tolist() == res.u_command[:, 0].tolist()
    assert yf.tolist() == res.y_fine[:yf.size, 0].tolist()        # a prefix, bit for bit
    # fine points lost at the end make the bag incomplete (exit 4): scored anyway here
    code, out, _ = cli_run(capsys, "score", bag, "--json", "--allow-incomplete")
    assert code == 0
    (r,) = json.loads(out)
    K, N = r["steps"], res.substeps
    assert K >= 1 and r["clock_mode"] == "lockstep" and r["scenario"] == "lqg_im_ts5"
    assert r["rms"] == metrics.rms_window(res.t_fine[:K * N + 1], res.y_fine[:K * N + 1, 0],
                                          20.0)
    assert r["rms"] == run_out["rms"]


def test_real_ros_bag_score_equals_sim(capsys, ros_bag):
    bag, _ = ros_bag
    code, out, _ = cli_run(capsys, "sim", CONFIG / "lqg_im_ts5.yaml", "--param",
                           "duration=50.0", "--param", "score_window=20.0", "--json")
    sim = json.loads(out)
    b = read_bag(bag, warn=False)
    counts = {t: b.count(t) for t in (interfaces.Y_INTERSAMPLE, interfaces.Y, interfaces.U)}
    # nothing lost: every fine point, sample and input of the run is in the bag
    assert counts == {interfaces.Y_INTERSAMPLE: sim["steps"] * sim["substeps"] + 1,
                      interfaces.Y: sim["steps"], interfaces.U: sim["steps"]}, counts
    code, out, err = cli_run(capsys, "score", bag, "--json")
    assert code == 0 and err == ""
    (r,) = json.loads(out)
    assert r["complete"] and r["steps"] == sim["steps"] == 10
    for key in ("rms", "rms_sampled", "u_max_abs", "window"):
        assert r[key] == sim[key], key
    code, out, _ = cli_run(capsys, "score", bag)
    assert code == 0 and out.splitlines()[1].startswith("lqg_im_ts5")


def test_real_ros_bag_replay(capsys, ros_bag):
    bag, _ = ros_bag
    code, out, _ = cli_run(capsys, "replay", bag, "--json")
    r = json.loads(out)
    assert code == 0 and r["identical"] and r["max_abs_diff"] == 0.0 and r["steps_compared"] == 10
    code, out, _ = cli_run(capsys, "replay", bag, "--param", "model_frequency_factor=1.01",
                           "--json")
    r = json.loads(out)
    assert code == 1 and not r["identical"] and isinstance(r["first_diff_step"], int)
    assert math.isfinite(r["first_diff"]) and r["first_diff"] != 0


# --- MIMO and namespaced bags (write_run_bag in the recorder's layout) ----------------------
MIMO = {"duration": 20.0, "score_window": 10.0}


@pytest.fixture(scope="module")
def mimo_bag(tmp_path_factory):
    """The 2x2 plant with LQG + internal model, 20 s, in-process, as a bag: one topic per
    channel (/pcac/y_1, /pcac/y_2, /pcac/u_1 ...)."""
    params = load_scenario_file(CONFIG / "mimo_2x2_ts0.25.yaml", dict(MIMO, controller="lqg"))
    res = run(params)
    path = write_run_bag(res, params, tmp_path_factory.mktemp("mimo") / "mimo.mcap")
    return path, params, res


def test_mimo_bag_scores_as_sim(capsys, mimo_bag):
    """RMS of the Euclidean norm of y over the window, bit for bit as `pcac-ros sim`; every
    channel on its own topic."""
    path, params, res = mimo_bag
    bag = read_bag(path)
    assert {"/pcac/y_1", "/pcac/y_2", "/pcac/u_1", "/pcac/u_2", "/pcac/w_1", "/pcac/w_2",
            "/pcac/y_intersample_1", "/pcac/y_intersample_2"} <= set(bag.topics)
    assert interfaces.Y not in bag.topics and interfaces.U not in bag.topics
    r = score_bag(path)
    assert res.y_fine.shape[1] == 2
    assert r["rms"] == res.rms == metrics.rms_window(res.t_fine, res.y_fine, 10.0)
    assert r["rms_sampled"] == res.rms_sampled
    assert r["u_max_abs"] == float(np.max(np.abs(res.u_applied)))
    assert (r["outputs"], r["inputs"]) == (2, 2) and r["complete"] and r["steps"] == res.steps
    code, out, _ = cli_run(capsys, "sim", CONFIG / "mimo_2x2_ts0.25.yaml", "--param",
                           "controller=lqg", "--param", "duration=20.0", "--param",
                           "score_window=10.0", "--json")
    assert code == 0
    sim = json.loads(out)
    for key in ("rms", "rms_sampled", "u_max_abs", "steps", "controller"):
        assert r[key] == sim[key], key


def test_mimo_bag_replays_every_input_channel(mimo_bag, tmp_path):
    path, params, res = mimo_bag
    r = replay_bag(path)
    assert r["verdict"] == "identical" and r["steps_compared"] == res.steps
    # a changed control weight: the first differing step and channel, found independently
    changed = validate(dict(params, control_weight=2.0))
    ctrl = registry.build_controller(changed)
    mine = np.array([ctrl.make_step(res.y[k].copy()) for k in range(res.steps)])
    differ = mine != res.u_command
    k0 = int(np.argmax(differ.any(axis=1)))
    j0 = int(np.argmax(differ[k0]))
    r = replay_bag(path, changed)
    assert not r["identical"] and r["first_diff_step"] == k0
    assert r["first_diff_channel"] == f"/pcac/u_{j0 + 1}"
    assert r["first_diff_replayed"] == mine[k0, j0]
    assert r["first_diff_recorded"] == res.u_command[k0, j0]
    assert r["max_abs_diff"] == float(np.max(np.abs(mine - res.u_command)))
    # a cut-off channel: the steps compared are those every channel has
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[:int(len(data) * 0.5)])
    r = replay_bag(cut)
    assert r["identical"] and 0 < r["steps_compared"] < res.steps


def test_mimo_pcac_bound_shares_over_every_channel(tmp_path):
    params = load_scenario_file(CONFIG / "mimo_2x2_ts0.25.yaml",
                                {"duration": 10.0, "score_window": 5.0, "u_max": 0.05,
                                 "du_max": 0.02, "horizon": 10, "model_order": 4})
    res = run(params)
    r = score_bag(write_run_bag(res, params, tmp_path / "pcac_mimo.mcap"))
    u = res.u_applied
    du = np.diff(np.vstack([np.zeros((1, 2)), u]), axis=0)
    assert r["u_at_bound_share"] == float(np.mean(np.abs(u) >= params["u_max"] * (1 - 1e-9)))
    assert r["du_at_bound_share"] == float(np.mean(np.abs(du) >= params["du_max"] * (1 - 1e-9)))
    assert r["u_at_bound_share"] + r["du_at_bound_share"] > 0
    assert r["u_max_abs"] == float(np.max(np.abs(u))) and r["rms"] == res.rms


def test_namespaced_bag_scores_and_replays_as_the_root_one(capsys, lqg_bag, tmp_path):
    """Every topic but /clock under /robot1: found from the bag's topics, the same numbers."""
    path, params, res = lqg_bag
    ns_path = write_run_bag(res, params, tmp_path / "robot1.mcap", scenario="lqg_im_ts0.25",
                            namespace="/robot1")
    bag = read_bag(ns_path)
    assert sorted(bag.topics) == sorted(["/clock", "/robot1/pcac/y", "/robot1/pcac/u",
                                         "/robot1/pcac/w", "/robot1/pcac/y_intersample"])
    root, ns = score_bag(path), score_bag(ns_path)
    assert ns["namespace"] == "/robot1" and "namespace" not in root
    for key in ("rms", "rms_sampled", "u_max_abs", "steps", "controller", "complete", "window"):
        assert ns[key] == root[key], key
    assert replay_bag(ns_path)["verdict"] == "identical"
    code, out, _ = cli_run(capsys, "score", ns_path, "--json", "--namespace", "robot1")
    assert code == 0 and json.loads(out)[0]["rms"] == root["rms"]
    code, out, err = cli_run(capsys, "score", ns_path, "--namespace", "/robot2")
    assert code == 1 and "/robot2/pcac/y_intersample" in err and err.count("\n") == 1
    code, out, _ = cli_run(capsys, "replay", ns_path, "--json")
    assert code == 0 and json.loads(out)["identical"]


def _merged(paths, out):
    """One bag holding the messages of several (the runs of several namespaces)."""
    from pcac_ros.offline.bag import cdr_clock
    bags = [read_bag(p) for p in paths]
    with BagWriter(out, bags[0].scenario) as w:
        for bag in bags:
            for topic, series in bag.topics.items():
                if topic == interfaces.CLOCK and topic in w.topics:
                    continue
                enc = cdr_clock if topic == interfaces.CLOCK else cdr_float64
                for v, t in zip(series.values.tolist(), series.log_time_ns.tolist()):
                    w.write(topic, enc(v), t)
    return out


def test_bag_of_two_namespaces_needs_one_chosen(capsys, lqg_bag, tmp_path):
    path, params, res = lqg_bag
    a = write_run_bag(res, params, tmp_path / "a.mcap", namespace="/robot1")
    b = write_run_bag(res, params, tmp_path / "b.mcap", namespace="/robot2")
    both = _merged([a, b], tmp_path / "both.mcap")
    code, out, err = cli_run(capsys, "score", both)
    assert code == 1 and out == "" and err.count("\n") == 1
    assert "several namespaces" in err and "/robot1, /robot2" in err and "--namespace" in err
    r = score_bag(both, namespace="/robot2")
    assert r["rms"] == score_bag(path)["rms"] and r["namespace"] == "/robot2"
    assert replay_bag(both, namespace="/robot1")["identical"]


def test_run_topics_per_channel_and_namespace():
    from pcac_ros.offline.bag import run_topics
    assert run_topics() == list(interfaces.DEFAULT_TOPICS)
    mimo = load_scenario_file(CONFIG / "mimo_2x2_ts0.25.yaml")
    assert run_topics(mimo, "/robot1") == [
        "/clock", "/robot1/pcac/y_1", "/robot1/pcac/y_2", "/robot1/pcac/u_1", "/robot1/pcac/u_2",
        "/robot1/pcac/w_1", "/robot1/pcac/w_2", "/robot1/pcac/y_intersample_1",
        "/robot1/pcac/y_intersample_2", "/robot1/pcac/stats"]


def test_inputs_logged_late_by_a_recorder_behind_the_graph_are_placed_from_the_start(
        tmp_path, monkeypatch):
    """Lock-step: the recorder logs each message with the last /clock it took, so one that is
    behind logs u_1 and u_2 at 2 T_s. With all K inputs recorded that is no gap: the score is
    the in-process run's (u_max_abs over u_0 .. u_(K-1), from the start), and the replay
    compares every step (before the fix it refused the bag: "inputs u_(k+1) start at k = 1")."""
    from pcac_ros.offline import scoring
    params = load_scenario_file(CONFIG / "lqg_im_ts0.25.yaml", {"duration": 40.0,
                                                                "score_window": 20.0})
    res = run(params)
    late_ns = int(round(2 * params["sample_interval"] * 1e9))

    class LaggingRecorder(BagWriter):
        def write(self, topic, data, t_ns):
            if topic == interfaces.U:
                t_ns = max(t_ns, late_ns)
            super().write(topic, data, t_ns)
    monkeypatch.setattr(scoring, "BagWriter", LaggingRecorder)
    path = write_run_bag(res, params, tmp_path / "late.mcap")
    assert read_bag(path).log_times(interfaces.U)[0] == late_ns
    r = score_bag(path)
    assert r["complete"] and r["u_max_abs"] == float(np.max(np.abs(res.u_applied)))
    assert r["rms"] == res.rms
    # replay reads the same coverage: all K steps compared
    rep = replay_bag(path)
    assert rep["identical"] and rep["steps_compared"] == len(res.u_applied), rep
