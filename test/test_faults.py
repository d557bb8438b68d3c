"""Faults under ``pcac-ros run``: a node killed (SIGKILL) or stopped (SIGTERM) mid-run, in
lock-step and in real time, and Ctrl-C on the launcher at any moment of its start; plus the
DDS domain policy (a node on its own: the user's domain or ROS's default 0; a whole graph: a
private one).

Each case checks what docs/graph.md ("Faults") promises: the launcher exits non-zero (1; 130
for Ctrl-C) naming the node and what happened to it, no process of the run is left behind
(every node's command line holds the bag's name: ``<bag>.yaml`` is its params file), and what
the launcher says about the bag is true (``read_bag``). The measured times are printed
(``pytest -s``) and tabled in docs/graph.md.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest
from test_graph import locked_domain

from pcac_ros.core import interfaces
from pcac_ros.core.registry import nodes_for
from pcac_ros.graph import ros_env
from pcac_ros.offline import bag as B

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
PCAC_ROS = [PY, "-c", "import sys; from pcac_ros.cli import main; sys.exit(main())"]
LIB = REPO / "install" / "pcac_ros" / "lib" / "pcac_ros"
CONFIG = REPO / "config"

pytestmark = [pytest.mark.skipif(not LIB.is_dir(), reason="no ament prefix: run scripts/bootstrap.sh"),
              pytest.mark.ros, pytest.mark.slow]

#: lock-step: 16000 samples (~50 s at ~300 samples/s), so the fault lands mid-run; real time:
#: 60 s at T_s = 0.05; a short input_timeout keeps the plant's abort quick
SCENARIOS = {
    "lockstep": ("lqg_im_ts0.25", ["--param", "duration=4000", "--param", "score_window=10"]),
    "realtime": ("lqg_im_ts0.05", ["--mode", "realtime", "--param", "duration=60",
                                   "--param", "score_window=10"]),
}
COMMON = ["--param", "input_timeout=2.0"]
#: the graph of the lqg scenarios, from the registry
NODES = tuple(nodes_for({"controller": "lqg", "internal_model": True}))
#: the launcher must be gone this long after the fault at most [s]
EXIT_LIMIT_S = 60.0


@pytest.fixture
def env():
    """A domain of the test's own: a graph whose nodes were killed can leave Fast DDS state
    behind (participants until their lease expires, shared-memory ports), which the next test's
    graph must not meet."""
    with locked_domain() as e:
        yield e


def _as_in_a_terminal() -> None:
    """SIGINT as in a terminal's foreground job: a test session started in the background of a
    non-interactive shell inherits it ignored, and a launcher that inherits that would never
    see the Ctrl-C the tests send (CPython keeps an ignored SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


#: samples of y in the bag before a fault counts as mid-run: a fault 58 steps (1.8 s) into a
#: run on a loaded machine came before the launcher had the plant's progress, and it reported
#: "failed to start" (docs/performance.md, 2026-12-24)
MID_RUN_SAMPLES = 200


def _has_y(path: Path, count: int = MID_RUN_SAMPLES) -> bool:
    """The bag being written holds ``count`` messages of y: its records streamed in file order
    up to that one (the file has no footer yet; the last chunk may be incomplete)."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader
    channels, seen = set(), 0
    try:
        with open(path, "rb") as fh:
            for record in StreamReader(fh).records:
                if isinstance(record, Channel) and record.topic == interfaces.Y:
                    channels.add(record.id)
                elif isinstance(record, Message) and record.channel_id in channels:
                    seen += 1
                    if seen >= count:
                        return True
    except Exception:  # noqa: BLE001 - the record being written: not there yet
        pass
    return False


def run_processes(tag: str) -> list[str]:
    """Command lines of every process whose command line holds ``tag`` (the bag's name)."""
    out = subprocess.run(["pgrep", "-af", tag], capture_output=True, text=True).stdout
    return [ln for ln in out.splitlines() if ln.strip() and "pgrep" not in ln]


def wait_gone(tag: str, timeout: float = 10.0) -> list[str]:
    end = time.monotonic() + timeout
    while (left := run_processes(tag)) and time.monotonic() < end:
        time.sleep(0.1)
    return left


def node_pid(tag: str, node: str) -> int:
    for line in run_processes(tag):
        pid, cmd = line.split(" ", 1)
        if f"lib/pcac_ros/{node} " in cmd:
            return int(pid)
    raise AssertionError(f"no {node} process of {tag}: {run_processes(tag)}")


class Launcher:
    """``pcac-ros run`` in the background, stderr to a file."""

    def __init__(self, tmp_path: Path, env: dict, config: str, extra: list[str]):
        self.tag = f"fault_{uuid.uuid4().hex[:10]}"
        self.bag = tmp_path / f"{self.tag}.mcap"
        self.err = tmp_path / f"{self.tag}.err"
        with open(self.err, "wb") as fh:
            self.proc = subprocess.Popen(
                PCAC_ROS + ["run", str(CONFIG / f"{config}.yaml"), "--json", "--bag",
                            str(self.bag), *extra], env=env, cwd=REPO, stdout=subprocess.PIPE,
                stderr=fh, stdin=subprocess.DEVNULL, text=True, preexec_fn=_as_in_a_terminal)

    def stderr(self) -> str:
        return self.err.read_text(errors="replace")

    def log_dir(self, timeout: float = 60.0) -> Path:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = re.search(r"node logs in (\S+)", self.stderr())
            if m:
                return Path(m.group(1))
            assert self.proc.poll() is None, self.stderr()
            time.sleep(0.05)
        raise AssertionError(f"no log dir line: {self.stderr()}")

    def wait_for_run(self, timeout: float = 90.0) -> None:
        plant_log = self.log_dir() / "plant_sim.log"
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if plant_log.exists() and "graph connected" in plant_log.read_text(errors="replace"):
                return
            assert self.proc.poll() is None, self.stderr()
            time.sleep(0.05)
        raise AssertionError(f"run not started within {timeout} s: {self.stderr()}")

    def wait_for_data(self, timeout: float = 30.0) -> None:
        """Until the recorder has flushed :data:`MID_RUN_SAMPLES` samples of y to the bag (read
        while it is written).

        Reads only up to them: a whole read of the growing bag takes about 1.5 s per MB,
        and polling with whole reads let the run reach its end before the fault (CI on
        5a23cbc: no lqg_controller process left to kill)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.bag.exists() and _has_y(self.bag):
                return
            assert self.proc.poll() is None, self.stderr()
            time.sleep(0.1)
        raise AssertionError(f"no y in the bag within {timeout} s: {self.stderr()}")

    def finish(self, timeout: float) -> int:
        try:
            self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            for line in run_processes(self.tag):       # the report, then no leftovers
                os.kill(int(line.split()[0]), signal.SIGUSR1)
            time.sleep(1)
            self.proc.kill()
            for line in run_processes(self.tag):
                os.kill(int(line.split()[0]), signal.SIGKILL)
            pytest.fail(f"launcher still running after {timeout} s\n{self.stderr()}")
        return self.proc.returncode

    def cleanup(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for line in run_processes(self.tag):
            os.kill(int(line.split()[0]), signal.SIGKILL)


# --------------------------------------------------------------------------- the fault matrix

CASES = [pytest.param(mode, node, sig, id=f"{mode}-{node}-{sig}")
         for mode in SCENARIOS for node in NODES for sig in ("SIGKILL", "SIGTERM")]

@pytest.mark.parametrize("mode, node, sig", CASES)
def test_node_fault_under_launcher(tmp_path, env, mode, node, sig):
    """SIGKILL: the node is named as killed; SIGTERM: the node ends its own part cleanly (exit
    0), and the launcher still says the run ended early and exits 1."""
    config, extra = SCENARIOS[mode]
    launcher = Launcher(tmp_path, env, config, extra + COMMON)
    try:
        launcher.wait_for_run()
        launcher.wait_for_data()             # mid-run, with data flushed to the bag
        os.kill(node_pid(launcher.tag, node), getattr(signal, sig))
        t_fault = time.monotonic()
        code = launcher.finish(EXIT_LIMIT_S + 30)
        took = time.monotonic() - t_fault
        stderr = launcher.stderr()
        last = stderr.strip().splitlines()[-3:]
        print(f"\nFAULT {mode} {node} {sig}: exit {code} after {took:.1f} s: {' | '.join(last)}")
        assert code == 1, stderr
        assert took < EXIT_LIMIT_S, stderr
        assert "Traceback" not in stderr, stderr
        if node == "plant_sim" and sig == "SIGTERM":
            assert "node plant_sim was stopped by SIGTERM" in stderr, stderr
            assert "the run ended early" in stderr
        elif sig == "SIGTERM":
            assert f"node {node} ended before the end of the run (exit 0" in stderr, stderr
        else:
            assert f"node {node} died (killed by SIGKILL)" in stderr, stderr
        assert not wait_gone(launcher.tag), f"left behind: {run_processes(launcher.tag)}"
        data = B.read_bag(launcher.bag, warn=False)       # readable up to the fault
        assert data.count(interfaces.Y) > 0
        if node == "recorder" and sig == "SIGKILL":
            assert "bag readable up to the recorder's last flush" in stderr, stderr
        else:
            assert data.complete, data.warning
            assert f"bag finalized: {launcher.bag}" in stderr, stderr
    finally:
        launcher.cleanup()


# --------------------------------------------------------------------------- Ctrl-C at any moment

EARLY_SIGINT_S = (0.05, 0.1, 0.2, 0.4, 0.7, 1.0, 1.3, 2.0)


@pytest.mark.parametrize("delay", EARLY_SIGINT_S)
def test_early_ctrl_c(tmp_path, env, delay):
    """Ctrl-C at ``delay`` s after ``pcac-ros run`` starts: exit 130, one line about the
    interrupt (after at most the launcher's start line), no traceback, nothing left behind,
    and what it says about the bag is true."""
    config, extra = SCENARIOS["lockstep"]
    launcher = Launcher(tmp_path, env, config, extra + COMMON)
    try:
        time.sleep(delay)
        launcher.proc.send_signal(signal.SIGINT)
        _check_interrupted(launcher, launcher.finish(60), f"at {delay:.2f} s")
    finally:
        launcher.cleanup()


def _check_interrupted(launcher: Launcher, code: int, what: str) -> None:
    stderr = launcher.stderr()
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    print(f"\nSIGINT {what}: exit {code}: {' | '.join(lines)}")
    if code == -signal.SIGINT and not stderr.strip():
        # SIGINT before CPython installed its handler (a busy machine's slow start-up): the
        # default action ended the process before any code of ours ran
        assert not wait_gone(launcher.tag), f"left behind: {run_processes(launcher.tag)}"
        pytest.skip(f"SIGINT {what} landed before CPython's own handler (exit -2, no output)")
    before_main = "KeyboardInterrupt" in stderr and ", in main" not in stderr
    if "init_import_site" in stderr or ("Traceback" in stderr and
                                        ("pcac_ros" not in stderr or before_main)):
        # in CPython's start-up (site, .pth files) or in the import of the entry module, before
        # main() could install anything: the interpreter's own KeyboardInterrupt report
        assert not wait_gone(launcher.tag), f"left behind: {run_processes(launcher.tag)}"
        pytest.skip(f"SIGINT {what} landed in CPython's start-up, before pcac_ros code")
    assert "Traceback" not in stderr, stderr
    assert code == 130, stderr
    final = [ln for ln in lines if "node logs in" not in ln]
    assert len(final) == 1 and "interrupted" in final[0], stderr
    assert not wait_gone(launcher.tag), f"left behind: {run_processes(launcher.tag)}"
    if "bag finalized: " in final[0]:
        assert B.read_bag(launcher.bag, warn=False).complete
    elif "no bag was written" in final[0]:
        assert not launcher.bag.exists()
    elif "readable up to" in final[0]:
        b = B.read_bag(launcher.bag, warn=False)
        assert b.truncated and not b.complete, final[0]
        said = int(re.search(r"(\d+) messages", final[0])[1])
        assert sum(len(s) for s in b.topics.values()) == said, final[0]
    elif "not readable" in final[0]:
        with pytest.raises((B.BagError, OSError)):
            B.read_bag(launcher.bag, warn=False)
    else:
        # interrupted before the graph (its argument parsing, its imports): no bag to speak of
        assert not launcher.bag.exists(), final[0]


#: after the launcher's start line (its own code runs): node start, the progress participant's
#: rclpy init, the handshake, the first samples; "twice": a second Ctrl-C during the teardown
AFTER_START_S = (0.0, 0.05, 0.15, 0.3, 0.6, 1.0, "twice")


@pytest.mark.parametrize("offset", AFTER_START_S)
def test_ctrl_c_during_the_launchers_start_and_teardown(tmp_path, env, offset):
    config, extra = SCENARIOS["lockstep"]
    launcher = Launcher(tmp_path, env, config, extra + COMMON)
    try:
        launcher.log_dir()                       # the start line: run_graph is running
        if offset == "twice":
            launcher.wait_for_run()
            launcher.proc.send_signal(signal.SIGINT)
            time.sleep(0.3)
        else:
            time.sleep(offset)
        launcher.proc.send_signal(signal.SIGINT)
        _check_interrupted(launcher, launcher.finish(60), f"{offset} s after the start line")
    finally:
        launcher.cleanup()


# --------------------------------------------------------------------------- DDS domain policy

PROBE = textwrap.dedent("""
    import sys, time
    import rclpy
    from rclpy.context import Context
    name, ns = sys.argv[1], sys.argv[2]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=0)
    node = rclpy.create_node("pcac_domain_probe_" + name, context=ctx, enable_rosout=False,
                             start_parameter_services=False)
    end = time.monotonic() + 30
    while time.monotonic() < end:
        if (name, ns) in node.get_node_names_and_namespaces():
            print("seen in domain 0", flush=True)
            break
        time.sleep(0.1)
    node.destroy_node()
    ctx.try_shutdown()
""")


def test_node_on_its_own_uses_the_ros_default_domain(tmp_path):
    """Started as ros2 run starts it, without ROS_DOMAIN_ID: domain 0, LOCALHOST discovery,
    and the node says so; a participant in domain 0 sees it (unique name and namespace:
    others may use domain 0 on this machine)."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", ros_env.POLICY_MARKER)}
    assert "ROS_DOMAIN_ID" not in ros_env.ros_environ(env)
    assert ros_env.ros_environ(env)["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    name, ns = f"plant_{uuid.uuid4().hex[:8]}", f"/pcac_probe_{os.getpid()}"
    log = tmp_path / "plant.log"
    with open(log, "wb") as fh:
        plant = subprocess.Popen([str(LIB / "plant_sim"), "--ros-args", "-r", f"__node:={name}",
                                  "-r", f"__ns:={ns}"], env=env, cwd=REPO, stdout=fh,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        probe = subprocess.run([PY, "-c", PROBE, name, ns],
                               env={**env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
                               capture_output=True, text=True, timeout=60)
        text = log.read_text(errors="replace")
        assert "[plant_sim] ROS_DOMAIN_ID=0 (ROS default), discovery LOCALHOST (pcac_ros " \
               "default)" in text, text
        assert "seen in domain 0" in probe.stdout, probe.stderr + text
    finally:
        plant.send_signal(signal.SIGINT)
        plant.wait(30)
    # the user's choice is kept and named as such (discovery OFF: nothing leaves the process)
    log = tmp_path / "plant77.log"
    with open(log, "wb") as fh:
        plant = subprocess.Popen([str(LIB / "plant_sim")], cwd=REPO, stdout=fh,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 env={**env, "ROS_DOMAIN_ID": "77",
                                      "ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"})
    try:
        line = "[plant_sim] ROS_DOMAIN_ID=77 (set by you), discovery OFF (set by you)"
        end = time.monotonic() + 60
        while line not in log.read_text(errors="replace") and time.monotonic() < end:
            assert plant.poll() is None, log.read_text(errors="replace")
            time.sleep(0.1)
        assert line in log.read_text(errors="replace")
    finally:
        plant.send_signal(signal.SIGINT)
        plant.wait(30)


def test_launcher_runs_in_a_private_domain(tmp_path):
    """``pcac-ros run`` without ROS_DOMAIN_ID picks a private, locked domain for its graph and
    every node says it runs there."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("ROS_DOMAIN_ID", ros_env.POLICY_MARKER)}
    bag = tmp_path / "private.mcap"
    r = subprocess.run(PCAC_ROS + ["run", str(CONFIG / "open_loop_ts5.yaml"), "--bag", str(bag),
                                   "--param", "duration=10", "--param", "score_window=10"],
                       env=env, cwd=REPO, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    m = re.search(r"ROS_DOMAIN_ID=(\d+) \(private, picked by pcac_ros for the graph\)", r.stderr)
    assert m and ros_env.DOMAIN_ID_MIN <= int(m.group(1)) <= ros_env.DOMAIN_ID_MAX, r.stderr
    log_dir = Path(re.search(r"node logs in (\S+)", r.stderr).group(1))
    for node in ("plant_sim", "disturbance", "recorder"):
        assert f"[{node}] ROS_DOMAIN_ID={m.group(1)} (private, picked by pcac_ros for the " \
               "graph)" in (log_dir / f"{node}.log").read_text(), node


def test_a_domains_shared_memory_clean_up_keeps_a_running_graphs_files(tmp_path, env):
    """The clean-up a tool runs when it takes a domain (:mod:`pcac_ros.graph.fastdds_shm`),
    run every 0.1 s for 3 s over the domain of a graph in full flow (from its 200th sample on,
    well before its 6000th): it finds the graph's Fast DDS port files, removes none (each is
    mapped or held by a node), and the run ends as usual. Polls stop before the teardown, whose
    nodes may leave files unused as they end."""
    from pcac_ros.graph import fastdds_shm
    domain = int(env["ROS_DOMAIN_ID"])
    bag = tmp_path / "live.mcap"
    proc = subprocess.Popen(PCAC_ROS + ["run", str(CONFIG / "lqg_im_ts0.25.yaml"), "--json",
                                        "--bag", str(bag), "--param", "duration=1500",
                                        "--param", "score_window=100"],
                            env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    removed, seen, polls = 0, 0, 0
    try:
        start = time.monotonic()
        while not _has_y(bag) and proc.poll() is None and time.monotonic() - start < 120:
            time.sleep(0.1)
        end = time.monotonic() + 3.0
        while proc.poll() is None and time.monotonic() < end:
            r, candidates, _ = fastdds_shm.remove_unused(domain)
            removed, seen, polls = removed + r, max(seen, candidates), polls + 1
            time.sleep(0.1)
        running = proc.poll() is None
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert running and polls >= 10, f"the run ended within the polls ({polls})"
    assert seen > 0, "no Fast DDS port file of the running graph's domain found"
    assert removed == 0, f"removed {removed} files of a running graph"
    assert json.loads(out)["complete"], out


def test_ctrl_c_swallowed_during_the_start_still_stops_the_run(tmp_path, env, monkeypatch):
    """A Ctrl-C during pcac-ros's start whose KeyboardInterrupt some library swallows (once in
    CI, a SIGINT 0.2 s after the start was lost and the whole run went on) is still counted:
    the launcher then starts no node and reports the interrupt, no bag written."""
    from pcac_ros.base import (
        EXIT_INTERRUPTED,
        CommandError,
        interrupts_seen,
        load_params,
        record_interrupts,
        stop_recording_interrupts,
    )
    from pcac_ros.graph.launcher import run_graph
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    config = str(CONFIG / "lqg_im_ts0.25.yaml")
    params = load_params(config, ["duration=20", "score_window=5"])
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)   # as in a terminal
    assert record_interrupts() is not None
    try:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)                   # the handler runs here
        except KeyboardInterrupt:
            pass                              # what a library that swallows it does
        bag = tmp_path / "run.mcap"
        t0 = time.monotonic()
        with pytest.raises(CommandError) as err:
            run_graph(params, config, bag, progress=False, wall_limit_s=60)
        assert err.value.code == EXIT_INTERRUPTED, err.value
        assert "interrupted (SIGINT)" in str(err.value) and "no bag was written" in str(err.value)
        assert not bag.exists() and time.monotonic() - t0 < 10
    finally:
        stop_recording_interrupts(previous)
    assert interrupts_seen() == 0                 # nothing left for a later run to see
