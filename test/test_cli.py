"""`pcac-ros` command line: JSON output of `sim`, and bad input refused with a clear one-line
error and exit code 2 before anything runs (never a traceback)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "pcac_ros.cli"]


def run(*args, cwd=ROOT):
    return subprocess.run([*CLI, *args], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_sim_json_fields_and_values_match_engine():
    from pcac_ros.core.engine import run_scenario
    from pcac_ros.core.scenario import load_scenario_file
    cfg = ROOT / "config" / "lqg_im_ts5.yaml"
    r = run("sim", str(cfg), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("rms", "rms_sampled", "window", "steps", "controller", "wall_s", "run_wall_s",
                "steps_per_s"):
        assert key in out
    assert out["controller"] == "lqg_im" and out["steps"] == 80
    assert out["window"] == [300.0, 400.0]
    ref = run_scenario(load_scenario_file(cfg))
    assert out["rms"] == ref.rms and out["rms_sampled"] == ref.rms_sampled


def test_sim_json_pcac_reports_step_times_and_qp_status():
    cfg = ROOT / "config" / "pcac_ts5.yaml"
    r = run("sim", str(cfg), "--json", "--param", "duration=100.0", "--param", "score_window=50.0")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["steps"] == 20
    # the steps are part of the run, and the run part of the command: half of the steps took
    # at least the median
    assert 0 < out["step_ms_median"] * out["steps"] / 2 / 1e3 <= out["run_wall_s"] <= out["wall_s"]
    assert out["steps_per_s"] == out["steps"] / out["run_wall_s"]
    assert sum(out["qp_status"].values()) == 20
    assert np.isfinite(out["rms"])


@pytest.mark.parametrize("args, needle", [
    (["--param", "no_such_param=1"], "no_such_param"),
    (["--param", "sample_interval=-0.1"], "sample_interval"),
    (["--param", "sample_interval=abc"], "sample_interval"),
    (["--param", "model_order=0"], "model_order"),
    (["--param", "model_order=2.5"], "model_order"),
    (["--param", "tau_n=200"], "tau_n"),
    (["--param", "u_max=0"], "u_max"),
    (["--param", "internal_model=3"], "internal_model"),
    (["--param", "controller=mpc"], "controller"),
    (["--param", "novalue"], "NAME=VALUE"),
])
def test_bad_parameter_is_refused_with_its_name(args, needle):
    r = run("sim", str(ROOT / "config" / "pcac_ts0.25.yaml"), *args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert needle in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert r.stdout == ""


def test_out_of_range_message_names_value_and_range():
    r = run("sim", str(ROOT / "config" / "pcac_ts0.25.yaml"), "--param", "sample_interval=-0.1")
    assert "-0.1" in r.stderr and "> 0" in r.stderr


@pytest.mark.parametrize("content, needle", [
    ("/**:\n  ros__parameters:\n    sample_interval: [0.1\n", "malformed YAML"),
    ("just a string\n", "not a ROS 2 parameters file"),
    ("/**:\n  ros__parameters:\n    bogus: 1.0\n", "bogus"),
    ("/**:\n  ros__parameters:\n    sample_interval: fast\n", "sample_interval"),
    ("pcac_controller:\n  ros__parameters:\n    internal_model: true\n", "internal_model"),
    ("", "not a ROS 2 parameters file"),
])
def test_bad_scenario_file(tmp_path, content, needle):
    f = tmp_path / "bad.yaml"
    f.write_text(content)
    r = run("sim", str(f))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and needle in r.stderr and str(f) in r.stderr


def test_missing_scenario_file(tmp_path):
    r = run("sim", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and "nope.yaml" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("sub", ["sim", "run", "score", "replay", "reproduce", "bench", "demo"])
def test_help_is_available(sub):
    r = run(sub, "--help")
    assert r.returncode == 0 and "usage" in r.stdout


def test_pcac_ros_on_path_after_sourcing_the_prefix():
    """A clean shell that sources install/setup.bash finds `pcac-ros` (colcon puts
    <prefix>/bin on PATH; scripts/pcac-ros there runs the console script of lib/pcac_ros)."""
    import shutil
    root = Path(__file__).resolve().parent.parent
    setup = root / "install" / "setup.bash"
    bash = shutil.which("bash")
    if not setup.is_file() or bash is None:
        pytest.skip("no colcon prefix install/ (run scripts/bootstrap.sh)")
    env = {"HOME": os.environ.get("HOME", "/tmp"), "PATH": "/usr/bin:/bin"}
    r = subprocess.run([bash, "-c", f"source {setup} && command -v pcac-ros && "
                        "pcac-ros score --help"], cwd=root, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    first = r.stdout.splitlines()[0]
    assert first == str(root / "install" / "pcac_ros" / "bin" / "pcac-ros")
    assert "usage: pcac-ros score" in r.stdout


def test_plant_log_line_of_the_start_is_recognised():
    """The launcher's second evidence that the run started (a node that fails later "died",
    it did not "fail to start"): the plant's own log line, as rcutils writes it, with and
    without a namespace; the lines before the start are not taken for it."""
    from pcac_ros.graph.progress import STARTED_LOG_TEXT, log_says_started
    before = ("[INFO] [1766620000.100] [plant_sim]: waiting for the graph: controller, "
              "disturbance, recorder\n")
    assert not log_says_started(before)
    for name in ("plant_sim", "robot1.plant_sim"):
        line = (f"[INFO] [1766620001.200] [{name}]: graph connected after 0.84 s, "
                f"{STARTED_LOG_TEXT} (recorded)\n")
        assert log_says_started(before + line)


def test_launcher_warns_of_a_node_that_missed_the_end_and_of_missing_statistics(tmp_path):
    """`pcac-ros run`'s result: a node the launcher had to stop after the plant's end, and a
    node whose final statistics are not in the bag, are named in its warning (the bag holds
    every sample; what is lost is that node's statistics)."""
    from types import SimpleNamespace

    from pcac_ros.core.engine import run_scenario
    from pcac_ros.core.scenario import load_scenario_file
    from pcac_ros.graph.launcher import _score
    from pcac_ros.offline.scoring import write_run_bag
    params = load_scenario_file(ROOT / "config" / "lqg_im_ts5.yaml")
    stats = {n: {"node": n, "event": "end"} for n in ("plant_sim", "lqg_controller", "recorder")}
    path = write_run_bag(run_scenario(params), params, tmp_path / "b.mcap", stats=stats)
    done = SimpleNamespace(returncode=0)
    procs = {n: done for n in ("recorder", "plant_sim", "disturbance", "lqg_controller")}
    graph = SimpleNamespace(bag=path, procs=procs, late=["disturbance"],
                            stacks_dumped=["disturbance"], log_dir=tmp_path, wall_s=1.0)
    warning = _score(graph, "lqg_im_ts5.yaml")["warning"]
    assert "disturbance had not ended 15 s after plant_sim exited and was stopped" in warning
    assert "Python stacks of disturbance in" in warning
    assert "no final statistics from disturbance in the bag" in warning
    graph.late, graph.procs = [], {n: done for n in ("recorder", "plant_sim", "lqg_controller")}
    assert "warning" not in _score(graph, "lqg_im_ts5.yaml")
