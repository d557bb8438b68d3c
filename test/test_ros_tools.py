"""pcac_ros through the public ROS 2 tools, as a ROS user meets it: ``ros2 run``, ``ros2 param``,
``ros2 launch`` (the unmodified ros2cli / launch sources of ``../shared/tools``), the recorder's
refusal to overwrite a bag, and a controller that is not pcac_ros's (docs/your_controller.md).

The tools live in a scratch venv, ``build-<distro>/ros2tools-venv``, built once by
``scripts/ros2tools.sh`` (a session fixture; about 2.5 min on 2 busy cores, then cached): the
product never depends on them. Where ``../shared/tools`` is absent the tests that need them skip.
Every graph runs in a private ROS domain of its own (test_graph.locked_domain), exported for all
of its processes; the nodes' command lines are the README's.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import exit_code, logs, ros_distro
from test_graph import CONFIG, LIB, REPO, in_process, locked_domain, run_cli, start, wait_until
from test_graph_nodes import sim_json

from pcac_ros.core import interfaces, scenario
from pcac_ros.core.interfaces import in_namespace
from pcac_ros.core.plant import peak_frequency
from pcac_ros.offline import bag as B
from pcac_ros.offline.scoring import score_bag

SHARED_TOOLS = REPO.parent / "shared" / "tools"
HAVE_TOOLS = (SHARED_TOOLS / "ros2cli" / "install.sh").is_file()
needs_tools = pytest.mark.skipif(not HAVE_TOOLS, reason=f"no {SHARED_TOOLS}/ros2cli")
pytestmark = pytest.mark.skipif(not LIB.is_dir(), reason="no ament prefix: run scripts/bootstrap.sh")

EXAMPLE = REPO / "docs" / "examples" / "pd_controller.py"
DOC = REPO / "docs" / "your_controller.md"
LAUNCH_FILE = REPO / "launch" / "pcac_ros.launch.py"
STAMP_RE = r"\d{4}_\d{2}_\d{2}-\d{2}_\d{2}_\d{2}"


# --------------------------------------------------------------------------- the tools

@pytest.fixture(scope="session")
def ros2tools() -> Path:
    """The scratch venv with ``ros2`` (and, for jazzy, ``ros2 launch``), built once."""
    if not HAVE_TOOLS:
        pytest.skip(f"no {SHARED_TOOLS}/ros2cli")
    t0 = time.monotonic()
    # the tools of the distro the product venv runs (.venv may point at either)
    env = dict(os.environ, PCAC_ROS_DISTRO=ros_distro() or "jazzy")
    r = subprocess.run(["bash", str(REPO / "scripts" / "ros2tools.sh")], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=1800, stdin=subprocess.DEVNULL)
    if r.returncode == 3:
        pytest.skip(r.stderr.strip())
    assert r.returncode == 0, r.stderr[-4000:]
    print(f"ros2tools ready in {time.monotonic() - t0:.1f} s")
    return Path(r.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def setup_bash_vars() -> dict:
    """What ``source install/setup.bash`` exports (the README's step before ``ros2 run``)."""
    r = subprocess.run(["bash", "-c", "source install/setup.bash >/dev/null && env -0"],
                       cwd=REPO, capture_output=True, timeout=60)
    assert r.returncode == 0, r.stderr
    env = dict(e.split("=", 1) for e in r.stdout.decode().split("\0") if "=" in e)
    return {k: env[k] for k in ("AMENT_PREFIX_PATH", "PYTHONPATH", "PATH", "COLCON_PREFIX_PATH")
            if k in env}


@pytest.fixture
def env(setup_bash_vars):
    """A private ROS domain of its own, with install/setup.bash sourced."""
    with locked_domain() as e:
        e.update(setup_bash_vars)
        yield e


def ros2(tools: Path, env: dict, *args, timeout: float = 60) -> subprocess.CompletedProcess:
    """``ros2 ARGS``; retried while the CLI's own node has not discovered the target yet
    (``--no-daemon``: each call is a fresh participant, slow to discover on a busy machine)."""
    end = time.monotonic() + timeout
    while True:
        r = subprocess.run([str(tools / "bin" / "ros2"), *map(str, args)], env=env, cwd=REPO,
                           capture_output=True, text=True, timeout=timeout,
                           stdin=subprocess.DEVNULL)
        if "Node not found" not in r.stdout + r.stderr or time.monotonic() > end:
            return r
        time.sleep(0.5)


def _as_in_a_terminal() -> None:
    """SIGINT as in a terminal's foreground job: a test session started in the background of
    a non-interactive shell inherits it ignored, and every process started from it would
    ignore the SIGINT a test sends (CPython keeps an ignored SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_group(procs, cmd, env, log: Path, cwd=REPO) -> subprocess.Popen:
    """A command in its own process group, as in its own shell: :func:`ctrl_c` signals the
    group, as a terminal's Ctrl-C does (``ros2 run`` forwards nothing itself)."""
    fh = open(log, "wb")
    p = subprocess.Popen([str(c) for c in cmd], env=env, cwd=cwd, stdout=fh,
                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                         start_new_session=True, preexec_fn=_as_in_a_terminal)
    fh.close()
    p.log_path = log
    procs.append(p)
    return p


def ctrl_c(p: subprocess.Popen) -> None:
    try:
        os.killpg(p.pid, signal.SIGINT)
    except ProcessLookupError:
        pass


def short_params_file(tmp_path: Path, config: str, name: str | None = None, **overrides):
    """``config`` with overrides, resolved, written with /**/<node> sections (any namespace)."""
    params = scenario.load_scenario_file(CONFIG / f"{config}.yaml", overrides)
    path = tmp_path / f"{name or config}.yaml"
    path.write_text(scenario.dump_scenario_yaml(
        {k: v for k, v in params.items() if k != "bag_path"}))
    return path, params


# --------------------------------------------------------------------------- ros2 param

def effective(params: dict) -> dict:
    """The scenario's values with the derived defaults resolved, as the nodes use them."""
    out = dict(params)
    wp = peak_frequency(params["natural_frequency"], params["damping_ratio"])
    if out.get("frequency") is None:
        out["frequency"] = wp
    if out.get("change_frequency") is None:
        out["change_frequency"] = out["frequency"]
    if out.get("change_amplitude") is None:
        out["change_amplitude"] = out["amplitude"]
    if out.get("internal_model_frequency") is None and params["plant_model"] == "paper":
        out["internal_model_frequency"] = wp
    return out


def same_value(got, want) -> bool:
    if isinstance(want, list):
        return isinstance(got, list) and len(got) == len(want) and \
            all(same_value(g, w) for g, w in zip(got, want))
    if isinstance(want, bool) or isinstance(got, bool):
        return got is want
    if isinstance(want, (int, float)):
        return isinstance(got, (int, float)) and float(got) == float(want)
    return got == want


def dump_when_up(tools, env, node: str, proc, timeout: float = 60) -> dict:
    """``ros2 param dump /<node>``, retried until the node is discovered."""
    end = time.monotonic() + timeout
    while True:
        assert proc.poll() is None, f"{node} ended ({proc.returncode})"
        r = ros2(tools, env, "param", "dump", f"/{node}", "--no-daemon")
        if r.returncode == 0 and r.stdout.strip().startswith(f"/{node}"):
            return yaml.safe_load(r.stdout)[f"/{node}"]["ros__parameters"]
        if time.monotonic() > end:
            raise AssertionError(f"ros2 param dump /{node}: {r.stdout}{r.stderr}")
        time.sleep(0.5)


NODE_CONFIG = {"plant_sim": "lqg_im_ts0.25", "disturbance": "lqg_im_ts0.25",
               "lqg_controller": "lqg_im_ts0.25", "pcac_controller": "pcac_ts0.25",
               "recorder": None}
#: alone, the plant gives up on its graph after max(input_timeout, 30 s); a dozen fresh ``ros2``
#: participants on a busy machine take longer than that
NODE_OVERRIDES = {"plant_sim": {"input_timeout": 3600.0}}
#: the recorder's own parameters (besides the schema's bag_path)
RECORDER_OWN = ("topics", "flush_interval_s", "drain_s", "scenario_file")


@needs_tools
@pytest.mark.parametrize("node", list(NODE_CONFIG))
def test_ros2_param_dump_lists_every_parameter(node, ros2tools, env, procs, tmp_path):
    """Issue 15: `ros2 param dump /<node>` printed `{}` for every node and `ros2 param get
    /disturbance frequency` 'Parameter not set'. Each node alone (waiting for its graph),
    started as the README does: the dump lists every schema parameter of the node (shared +
    its section) with the value it uses (derived defaults resolved), everything `ros2 param
    list` names has a value, and a read-only parameter cannot be set mid-run."""
    config = NODE_CONFIG[node]
    bag = tmp_path / "dump.mcap"
    overrides = NODE_OVERRIDES.get(node, {})
    args = ["-p", f"bag_path:={bag}"] if config is None else \
        ["--params-file", CONFIG / f"{config}.yaml"]
    # node-qualified: a plain `-p` (/**) loses to the params file's node section
    args += [a for name, value in overrides.items() for a in ("-p", f"{node}:{name}:={value}")]
    p = start_group(procs, [ros2tools / "bin" / "ros2", "run", "pcac_ros", node, "--ros-args",
                            *args], env, tmp_path / f"{node}.log")
    dump_when_up(ros2tools, env, node, p)
    # list first, then dump: whatever was declared when listed is in the later dump (a node
    # may declare more in between, e.g. the recorder when it opens its bag)
    listed = ros2(ros2tools, env, "param", "list", f"/{node}", "--no-daemon")
    assert listed.returncode == 0, listed.stderr
    dumped = dump_when_up(ros2tools, env, node, p)
    names = {n.strip() for n in listed.stdout.splitlines() if n.strip()}
    assert names, listed.stdout
    assert names <= set(dumped), f"listed but not dumped: {sorted(names - set(dumped))}"
    assert all(v is not None for v in dumped.values()), dumped
    if config is None:
        assert dumped["bag_path"] == str(bag)
        assert set(RECORDER_OWN) <= set(dumped), sorted(dumped)
    else:
        want = effective(scenario.load_scenario_file(CONFIG / f"{config}.yaml")) | overrides
        missing = [s.name for s in scenario.parameters_for_node(node) if s.name not in dumped]
        assert not missing, f"{node}: not in the dump: {missing}\n{dumped}"
        wrong = {s.name: (dumped[s.name], want[s.name]) for s in scenario.parameters_for_node(node)
                 if want[s.name] is not None and not same_value(dumped[s.name], want[s.name])}
        assert not wrong, f"{node}: dumped vs effective: {wrong}"
        # read-only: a mid-run change of the sample interval would break the run
        r = ros2(ros2tools, env, "param", "set", f"/{node}", "sample_interval", "0.5",
                 "--no-daemon")
        assert "Set parameter successful" not in r.stdout, r.stdout
        assert "read-only" in (r.stdout + r.stderr).lower(), r.stdout + r.stderr
        g = ros2(ros2tools, env, "param", "get", f"/{node}", "sample_interval", "--no-daemon")
        assert p.poll() is None, logs(procs)
        assert g.stdout.strip() == f"Double value is: {want['sample_interval']}", g.stdout
    if node == "disturbance":
        g = ros2(ros2tools, env, "param", "get", "/disturbance", "frequency", "--no-daemon")
        assert g.stdout.strip() == f"Double value is: {want['frequency']}", g.stdout
    assert p.poll() is None, logs(procs)
    ctrl_c(p)
    assert exit_code(procs, p, 30) == 0, logs(procs)


# --------------------------------------------------------------------------- ros2 launch

def needs_launch(tools: Path):
    if not (tools / "bin" / "ros2").exists() or subprocess.run(
            [str(tools / "bin" / "python"), "-c", "import launch_ros"],
            capture_output=True).returncode != 0:
        pytest.skip("no ros2 launch for this distro in ../shared/tools/ros2launch")


def launch(procs, tools, env, tmp_path: Path, *args, log="launch.log") -> subprocess.Popen:
    return start_group(procs, [tools / "bin" / "ros2", "launch", "pcac_ros", "pcac_ros.launch.py",
                               *args], env, tmp_path / log, cwd=tmp_path)


def default_bag(tmp_path: Path) -> Path:
    bags = sorted((tmp_path / "bags").glob("*.mcap"))
    assert len(bags) == 1, bags
    assert re.fullmatch(rf"pcac_ros_{STAMP_RE}\.mcap", bags[0].name), bags[0].name
    return bags[0]


@needs_tools
@pytest.mark.parametrize("config,namespace", [("pcac_ts0.25", ""), ("lqg_im_ts0.25", "robot1")])
def test_ros2_launch_complete_bag_equals_sim(config, namespace, ros2tools, env, procs,
                                            tmp_path):
    """`ros2 launch pcac_ros pcac_ros.launch.py params_file:=...` (with and without
    namespace:=): exit 0, every node cleanly finished, the default bag name (timestamped as
    rosbag2's), a complete bag with every node's final statistics, y/u/y_intersample equal to
    the in-process run and the score equal to `pcac-ros sim` bit for bit."""
    needs_launch(ros2tools)
    overrides = {"duration": 50.0, "score_window": 25.0}
    pfile, params = short_params_file(tmp_path, config, **overrides)
    args = [f"params_file:={pfile}"] + ([f"namespace:={namespace}"] if namespace else [])
    p = launch(procs, ros2tools, env, tmp_path, *args)
    assert exit_code(procs, p, 240) == 0, logs(procs)
    text = (tmp_path / "launch.log").read_text(errors="replace")
    controller = "pcac_controller" if params["controller"] == "pcac" else "lqg_controller"
    nodes = ("plant_sim", "disturbance", controller, "recorder")
    for node in nodes:
        assert re.search(rf"\[{node}-\d+\]: process has finished cleanly", text), (node, text)
    bag = default_bag(tmp_path)
    data = B.read_bag(bag)
    assert data.complete
    assert set(nodes) <= set(data.stats), sorted(data.stats)
    assert data.stats["plant_sim"]["event"] == "end"
    ns = f"/{namespace}" if namespace else "/"
    ref = in_process(params)
    assert np.array_equal(data.values(in_namespace(interfaces.Y, ns)), ref.y[:, 0])
    assert np.array_equal(data.values(in_namespace(interfaces.U, ns)), ref.u_command[:, 0])
    assert np.array_equal(data.values(in_namespace(interfaces.Y_INTERSAMPLE, ns)),
                          ref.y_fine[:, 0])
    r = score_bag(bag)
    sim = sim_json(env, config, **overrides)
    for key in ("rms", "rms_sampled", "u_max_abs"):
        assert r[key] == sim[key], key
    assert r["controller"] == sim["controller"] and r["complete"] and r["steps"] == sim["steps"]


@needs_tools
@pytest.mark.parametrize("how", ["ctrl_c", "kill_int_launch"])
def test_ros2_launch_sigint_mid_run_loses_nothing(how, ros2tools, env, procs, tmp_path):
    """SIGINT mid-run, as Ctrl-C in a terminal (the whole process group: launch and every node
    get it, then launch forwards its own) or to `ros2 launch` alone (`kill -INT`, `timeout -s
    INT`): every node stops cleanly, launch exits 0, the bag is complete and holds every
    node's final statistics (plant: event stopped), and what it recorded equals the
    in-process run's first samples (nothing recorded is lost)."""
    needs_launch(ros2tools)
    # 16 000 steps, the signal after the first tenth: with 1600 steps and the signal at 20 %,
    # the run reached its end before launch had passed the SIGINT on (local run on c6f7b9e)
    pfile, params = short_params_file(tmp_path, "lqg_im_ts0.25", duration=4000.0)
    bag = tmp_path / "stopped.mcap"
    p = launch(procs, ros2tools, env, tmp_path, f"params_file:={pfile}", f"bag_path:={bag}")
    log = tmp_path / "launch.log"
    wait_until(lambda: "progress 1600/16000" in log.read_text(errors="replace"), 120,
               "the run under way", p)
    if how == "ctrl_c":
        ctrl_c(p)
    else:
        p.send_signal(signal.SIGINT)
    assert exit_code(procs, p, 60) == 0, logs(procs)
    text = log.read_text(errors="replace")
    pids = [int(x) for x in re.findall(r"process started with pid \[(\d+)\]", text)]
    assert len(pids) == 4, text
    for pid in pids:
        assert not Path(f"/proc/{pid}").exists() or \
            "zombie" in Path(f"/proc/{pid}/status").read_text().lower(), f"pid {pid} left"
    for node in ("plant_sim", "disturbance", "lqg_controller", "recorder"):
        assert re.search(rf"\[{node}-\d+\]: process has finished cleanly", text), (node, text)
    data = B.read_bag(bag)
    assert data.complete
    missing = {"plant_sim", "disturbance", "lqg_controller"} - set(data.stats)
    assert not missing, f"final statistics missing from the bag: {sorted(missing)}\n{text}"
    assert data.stats["plant_sim"]["event"] == "stopped"
    ref = in_process(params)
    y = data.values(interfaces.Y)
    u = data.values(interfaces.U)
    yf = data.values(interfaces.Y_INTERSAMPLE)
    assert 1600 <= len(y) < 16000
    assert np.array_equal(y, ref.y[:len(y), 0])
    assert np.array_equal(u, ref.u_command[:len(u), 0])
    assert np.array_equal(yf, ref.y_fine[:len(yf), 0])
    plant = data.stats["plant_sim"]
    # the plant integrated `steps` intervals: all of their samples are in the bag
    assert len(y) >= plant["steps"] and len(yf) >= plant["steps"] * 50 + 1, (len(y), plant)


@needs_tools
def test_ros2_launch_controller_that_disagrees_is_an_error_at_once(ros2tools, env, procs,
                                                                  tmp_path):
    """Issue 15: `controller:=open_loop` on a PCAC scenario started a controller the plant did
    not expect (it waited 30 s and gave up). Now launch refuses before any node starts: exit
    non-zero within seconds, the message names both values, no bag."""
    needs_launch(ros2tools)
    t0 = time.monotonic()
    p = launch(procs, ros2tools, env, tmp_path, f"params_file:={CONFIG / 'pcac_ts0.25.yaml'}",
               "controller:=open_loop")
    assert exit_code(procs, p, 60) != 0
    took = time.monotonic() - t0
    text = (tmp_path / "launch.log").read_text(errors="replace")
    assert "controller:=open_loop disagrees with the scenario" in text and "pcac" in text, text
    assert "process started" not in text, text
    assert not (tmp_path / "bags").exists() or not list((tmp_path / "bags").iterdir())
    assert took < 30, took
    # agreeing is accepted (and checked): the same file with controller:=pcac starts the run
    p = launch(procs, ros2tools, env, tmp_path, f"params_file:={CONFIG / 'pcac_ts0.25.yaml'}",
               "controller:=pcac", f"bag_path:={tmp_path / 'agree.mcap'}", log="agree.log")
    wait_until(lambda: "pcac_controller" in (tmp_path / "agree.log").read_text(errors="replace")
               and "process started" in (tmp_path / "agree.log").read_text(errors="replace"),
               60, "the agreeing launch starts its nodes", p)
    ctrl_c(p)
    assert exit_code(procs, p, 60) == 0, logs(procs)


@needs_tools
def test_launch_default_bag_path_is_unique(ros2tools, tmp_path):
    """Two launches in one second get two bags: the launch file's default name is rosbag2's
    timestamp, with `_2`, `_3` ... when that file exists."""
    needs_launch(ros2tools)
    code = (
        "import importlib.util, os, sys, datetime\n"
        f"spec = importlib.util.spec_from_file_location('lf', {str(LAUNCH_FILE)!r})\n"
        "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
        "now = datetime.datetime(2026, 1, 2, 3, 4, 5)\n"
        "os.makedirs('bags')\n"
        "a = m.default_bag_path(now); open(a, 'w').close()\n"
        "b = m.default_bag_path(now); open(b, 'w').close()\n"
        "c = m.default_bag_path(now)\n"
        "print(a, b, c, sep='\\n')\n")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([str(ros2tools / "bin" / "python"), "-c", code], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    a, b, c = (Path(x).name for x in r.stdout.split())
    assert (a, b, c) == ("pcac_ros_2026_01_02-03_04_05.mcap", "pcac_ros_2026_01_02-03_04_05_2.mcap",
                         "pcac_ros_2026_01_02-03_04_05_3.mcap")


# --------------------------------------------------------------------------- never overwrite

def test_recorder_refuses_an_existing_bag(env, procs, tmp_path):
    """Issue 15: the recorder refuses an existing bag_path (exit 2, one line, the file
    untouched byte for byte and in its times) unless told to overwrite."""
    bag = tmp_path / "precious.mcap"
    content = os.urandom(4096)
    bag.write_bytes(content)
    os.utime(bag, (1_000_000_000, 1_000_000_000))
    r = subprocess.run([str(LIB / "recorder"), "--ros-args", "-p", f"bag_path:={bag}"], env=env,
                       cwd=tmp_path, capture_output=True, text=True, timeout=60,
                       stdin=subprocess.DEVNULL)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.strip()]
    # the node's domain line on stderr is not the error: the error is one line of its own
    errors = [ln for ln in lines if "ROS_DOMAIN_ID=" not in ln]
    assert len(errors) == 1, lines
    assert str(bag) in errors[0] and "overwrite" in errors[0], errors[0]
    assert bag.read_bytes() == content
    assert bag.stat().st_mtime == 1_000_000_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["precious.mcap"]


def test_recorder_overwrites_when_told(env, procs, tmp_path):
    """`-p overwrite:=true`: the existing file is replaced by a valid bag (a recorder stopped
    before any plant came opens and finalizes an empty one)."""
    bag = tmp_path / "old.mcap"
    bag.write_bytes(b"not a bag")
    rec = start(procs, [LIB / "recorder", "--ros-args", "-p", f"bag_path:={bag}",
                        "-p", "overwrite:=true"], env, tmp_path / "recorder.log")
    wait_until(lambda: "recorder ready" in (tmp_path / "recorder.log").read_text(
        errors="replace"), 60, "the recorder is up", rec)
    rec.send_signal(signal.SIGINT)
    assert exit_code(procs, rec, 30) == 0, logs(procs)
    assert B.read_bag(bag).complete


def test_recorder_default_bag_names_are_unique(env, procs, tmp_path):
    """A recorder without bag_path writes a timestamped bag (as rosbag2 names its bags); two
    started at once (normally in the same second) in the same directory write two bags,
    neither refused nor overwritten."""
    # just after a second boundary, so that both pick their name within one second (the case
    # that collides when a name is only a timestamp)
    time.sleep(1.05 - time.time() % 1.0)
    recs = [_start_in(procs, env, tmp_path, i) for i in range(2)]
    for i, rec in enumerate(recs):
        wait_until(lambda: "recorder ready" in (tmp_path / f"recorder{i}.log").read_text(
            errors="replace"), 60, "the recorder is up", rec)
    for rec in recs:
        rec.send_signal(signal.SIGINT)
    for rec in recs:
        assert exit_code(procs, rec, 30) == 0, logs(procs)
    bags = sorted(tmp_path.rglob("*.mcap"))
    assert len(bags) == 2, bags
    for b in bags:
        assert re.search(STAMP_RE, b.name), b.name
        assert B.read_bag(b).complete


def _start_in(procs, env, cwd: Path, i: int) -> subprocess.Popen:
    fh = open(cwd / f"recorder{i}.log", "wb")
    p = subprocess.Popen([str(LIB / "recorder")], env=env, cwd=cwd, stdout=fh,
                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    fh.close()
    p.log_path = cwd / f"recorder{i}.log"
    p.dumps_on_usr1 = True
    procs.append(p)
    return p


# --------------------------------------------------------------------------- your own controller

def test_doc_includes_the_example_verbatim():
    """docs/your_controller.md shows docs/examples/pd_controller.py as it is."""
    doc = DOC.read_text()
    m = re.search(r"<!-- BEGIN docs/examples/pd_controller\.py -->\n```python\n(.*?)```\n"
                  r"<!-- END docs/examples/pd_controller\.py -->", doc, re.S)
    assert m, "the example block is missing from docs/your_controller.md"
    assert m.group(1) == EXAMPLE.read_text()


KP, KD = 0.8, 0.05


def pd_law(y: np.ndarray, ts: float) -> np.ndarray:
    """The example's law, recomputed independently: u_{k+1} = -(kp y_k + kd (y_k - y_{k-1})/T_s),
    with y_{-1} := y_0 (no derivative on the first sample)."""
    out, prev = [], None
    for v in map(float, y):
        dy = 0.0 if prev is None else (v - prev) / ts
        prev = v
        out.append(-(KP * v + KD * dy))
    return np.array(out)


def test_external_controller_example_in_lockstep(env, procs, tmp_path):
    """The doc's PD node (plain rclpy, not pcac_ros) against plant_sim + disturbance +
    recorder, scenario `controller: external`, in lock-step: every node exits 0, the bag is
    complete and scores with the label `external`, every recorded u equals the PD law on the
    recorded y bit for bit, and `pcac-ros replay` says it cannot replay an external
    controller."""
    pfile, params = short_params_file(tmp_path, "lqg_ts0.25", name="external",
                                      controller="external", duration=50.0, score_window=25.0,
                                      wait_for_recorder=True)
    doc = yaml.safe_load(pfile.read_text())
    doc["/**/pd_controller"] = {"ros__parameters": {"kp": KP, "kd": KD}}
    pfile.write_text(yaml.safe_dump(doc, sort_keys=False))
    bag = tmp_path / "external.mcap"
    graph = {
        "recorder": start(procs, [LIB / "recorder", "--ros-args", "-p", f"bag_path:={bag}"],
                          env, tmp_path / "recorder.log"),
        "pd_controller": start(procs, [sys.executable, EXAMPLE, "--ros-args", "--params-file",
                                       pfile], env, tmp_path / "pd.log"),
        "disturbance": start(procs, [LIB / "disturbance", "--ros-args", "--params-file", pfile],
                             env, tmp_path / "disturbance.log"),
        "plant_sim": start(procs, [LIB / "plant_sim", "--ros-args", "--params-file", pfile],
                           env, tmp_path / "plant.log"),
    }
    graph["pd_controller"].dumps_on_usr1 = False       # plain rclpy: SIGUSR1 would kill it
    for node, p in graph.items():
        assert exit_code(procs, p, 180) == 0, f"{node}\n{logs(procs)}"
    plant_log = (tmp_path / "plant.log").read_text()
    assert "starting without the readiness announcement" not in plant_log   # it announces
    data = B.read_bag(bag)
    assert data.complete
    y, u = data.values(interfaces.Y), data.values(interfaces.U)
    K = round(params["duration"] / params["sample_interval"])
    assert len(y) == len(u) == K
    assert np.array_equal(u, pd_law(y, params["sample_interval"]))
    assert np.all(np.isfinite(y))
    r = score_bag(bag)
    assert r["controller"] == "external" and r["complete"] and r["steps"] == K
    c = run_cli(["score", bag, "--json"], env)
    assert c.returncode == 0, c.stderr
    assert [s["controller"] for s in json.loads(c.stdout)] == ["external"]
    rep = run_cli(["replay", bag], env)
    assert rep.returncode == 2, rep.stdout + rep.stderr
    assert "external" in rep.stderr and "Traceback" not in rep.stderr, rep.stderr
