"""``pcac-ros run``: start a scenario's ROS 2 graph as separate processes, record, score.

Every node is started as its own process with exactly what ``ros2 run`` would execute::

    <prefix>/lib/pcac_ros/<node> --ros-args --params-file <scenario.yaml> [-p scenario_file:=...]

(``scenario_file`` for the recorder, which stores the file; ``--log-level warn`` for the disturbance
and the controller), where ``<prefix>`` is pcac_ros's ament prefix
(:func:`pcac_ros.graph.ros_env.find_executable`). The scenario file given to the nodes is the user's
file resolved with the ``--param`` overrides and ``--mode`` (written next to the bag as
``<bag>.yaml``, so the run can be repeated with ``ros2 run`` alone). The environment gets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a private, locked
``ROS_DOMAIN_ID`` unless the user set them (:func:`pcac_ros.graph.ros_env.graph_environ`; a node
started on its own keeps the user's domain or ROS's default 0).

Order: the recorder starts first; the plant (``wait_for_recorder``) starts the run only when the
recorder, the disturbance and the controller report on ``/pcac/ready`` that both sides of every
connection are matched, so nothing published is lost (docs/graph.md, "Start and stop"). The
launcher is a small ROS participant itself: it learns that the run started and how far it is
from the plant's messages on ``/pcac/progress`` (:mod:`pcac_ros.graph.progress`); the nodes' logs
serve its error messages only. The plant announces the end of the run on ``/pcac/stats``; the
other nodes publish their statistics and exit; the recorder is then stopped with SIGINT, which
finalizes the MCAP file.

Exit codes: 0 done; 1 a node failed to start, died, aborted the run or ended it early (a node
stopped by SIGTERM exits 0 after its statistics, but the run is incomplete) -- the node is named
with its own message (for a controller or disturbance that dies in lock-step, the plant's
``input_timeout`` message follows), the other nodes are stopped, the bag written so far is
finalized; 2 bad scenario (caught before any node starts); 130 SIGINT/Ctrl-C, 143 SIGTERM, at
any moment (all nodes stopped; one line that says whether a bag was written). While the graph
runs, SIGINT/SIGTERM only set a flag (:class:`_StopFlag`). The nodes get SIGTERM should the
launcher itself die (``PR_SET_PDEATHSIG``). See docs/graph.md.
"""
from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

from pcac_ros.base import (
    EXIT_ABORTED,
    EXIT_FAILURE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_TERMINATED,
    EXIT_USAGE,
    CommandError,
    format_value,
    interrupts_seen,
    load_params,
)
from pcac_ros.core.grid import SampleGrid
from pcac_ros.core.registry import CONTROLLER_NODES, controller_kind, controller_label, nodes_for
from pcac_ros.core.scenario import dump_scenario_yaml
from pcac_ros.graph import ros_env
from pcac_ros.graph.timing import (
    ABORT_REPORT_MARGIN_S,
    EARLY_EXIT_GRACE_S,
    LAUNCHER_POLL_S,
    NODE_STOP_TIMEOUT_S,
    PLANT_ABORT_FLUSH_S,
    STACK_DUMP_S,
)


def default_bag_path(config: str, mode: str) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f")[:-3]
    root = Path.cwd() / "bags"
    return root / f"{Path(config).stem}_{mode}_{stamp}.mcap"


def describe_exit(code) -> str:
    """``exit 3`` / ``killed by SIGKILL``."""
    if code is None:
        return "running"
    if isinstance(code, int) and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit {code}"


def _die_with_parent():
    """preexec_fn of the nodes: SIGTERM them if the launcher dies (even by SIGKILL)."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except Exception:  # noqa: BLE001 - best effort (non-Linux)
        pass


class Graph:
    """The processes of one run."""

    def __init__(self, params: dict, bag: Path, log_dir: Path, env: dict):
        self.params, self.bag, self.log_dir, self.env = params, bag, log_dir, env
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        #: nodes the launcher has asked to stop (their exit is not a fault)
        self.stopping: set[str] = set()
        #: nodes that ended by themselves after the plant's end-of-run message
        self.done: set[str] = set()
        #: nodes still running NODE_STOP_TIMEOUT_S after the plant had exited, then stopped
        self.late: list[str] = []
        #: those of them that wrote their Python stacks to their log first (SIGUSR1)
        self.stacks_dumped: list[str] = []
        #: the launcher's subscription to the plant's /pcac/progress (set by run_graph)
        self.progress = None
        #: each node's last message on /pcac/stats (JSON), read through the progress participant
        self.stats: dict[str, dict] = {}
        self.wall_s = 0.0

    def command(self, node: str, params_file: Path) -> list[str]:
        exe = ros_env.find_executable(node)
        cmd = [exe, "--ros-args", "--params-file", str(params_file)]
        if node == "recorder":
            cmd += ["-p", f"scenario_file:={params_file}"]
        else:
            cmd += ["--log-level", "warn"] if node != "plant_sim" else []
        return cmd

    def start(self, node: str, cmd: list[str]):
        log = self.log_dir / f"{node}.log"
        self.logs[node] = log
        with open(log, "wb") as fh:
            self.procs[node] = subprocess.Popen(
                cmd, env=self.env, stdout=fh, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=_die_with_parent)

    def log_text(self, node: str) -> str:
        try:
            return self.logs[node].read_text(errors="replace")
        except (OSError, KeyError):
            return ""

    def error_message(self, node: str, lines: int = 3) -> str:
        """The node's own error message: its last error lines (else its last lines)."""
        text = [ln.strip() for ln in self.log_text(node).strip().splitlines() if ln.strip()
                and not ln.startswith(f"[{node}] ROS_DOMAIN_ID=")]     # the policy line
        errors = [ln for ln in text if "error" in ln.lower() and not ln.startswith("File ")
                  and "statistics: {" not in ln]
        picked = (errors or text)[-lines:]
        return " | ".join(picked) if picked else "(no output)"

    def alive(self) -> dict[str, subprocess.Popen]:
        return {n: p for n, p in self.procs.items() if p.poll() is None}

    def stop(self, nodes=None, sig=signal.SIGINT, timeout=NODE_STOP_TIMEOUT_S):
        """Signal the nodes (SIGINT, plus SIGCONT for a stopped one), wait, SIGKILL leftovers."""
        targets = {n: p for n, p in self.procs.items() if (nodes is None or n in nodes)}
        self.stopping.update(targets)
        for p in targets.values():
            if p.poll() is None:
                for s in (sig, signal.SIGCONT):
                    with contextlib.suppress(ProcessLookupError):
                        p.send_signal(s)
        deadline = time.monotonic() + timeout
        for p in targets.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def poll_progress(self) -> None:
        if self.progress is not None:
            self.progress.poll()

    def listen_to_stats(self) -> None:
        """Every node's statistics on /pcac/stats, on the progress participant: the plant's
        ``event`` tells a normal end from a stop, and a node that exits 0 before the plant's
        end-of-run message ended the run early."""
        from std_msgs.msg import String

        from pcac_ros.core import interfaces
        from pcac_ros.graph.qos import for_topic

        def on_stats(msg):
            with contextlib.suppress(ValueError):
                info = json.loads(msg.data)
                if isinstance(info, dict) and isinstance(info.get("node"), str):
                    self.stats[info["node"]] = info
        self.progress.node.create_subscription(String, interfaces.STATS, on_stats,
                                               for_topic(interfaces.STATS))

    def plant_stats(self) -> dict:
        """The plant's final statistics: from /pcac/stats, else from its log (it logs them as it
        publishes them; the launcher's subscription may match late on a busy machine)."""
        if "plant_sim" in self.stats:
            return self.stats["plant_sim"]
        marker = "]: statistics: "
        for line in reversed(self.log_text("plant_sim").splitlines()):
            if "[plant_sim]" in line and marker in line:
                with contextlib.suppress(ValueError):
                    info = json.loads(line.split(marker, 1)[1])
                    if isinstance(info, dict):
                        return info
        return {}

    def plant_event(self) -> str | None:
        """The plant's end-of-run event (``end``, ``abort``, ``stopped``) once it is out."""
        event = self.plant_stats().get("event")
        return event if isinstance(event, str) else None

    def run_started(self) -> bool:
        """Whether the plant has said that the graph is connected and the run started: on
        /pcac/progress, or in its log (the line it writes as it publishes that; on a loaded
        machine the launcher's subscription can match seconds later). While the plant lives
        and neither says so, an answer waits for the subscription to match the plant's
        publisher (its latched messages then arrive; at most PROGRESS_SETTLE_S)."""
        from pcac_ros.graph.progress import log_says_started
        if log_says_started(self.log_text("plant_sim")):
            return True
        if self.progress is None:
            return False
        plant = self.procs.get("plant_sim")
        if plant is not None and plant.poll() is None:
            return self.progress.settle()
        self.progress.poll()
        return self.progress.started

    def close_progress(self) -> None:
        """Destroy the launcher's own participant; a failure there never fails the run."""
        listener, self.progress = self.progress, None
        if listener is not None:
            try:
                listener.close()
            except Exception as exc:  # noqa: BLE001
                print(f"pcac-ros run: warning: closing the progress subscription: {exc}",
                      file=sys.stderr)

    def bag_state(self) -> str:
        """What is true about the bag now: finalized, readable up to the last flush, unreadable,
        or never written (and why, as far as the recorder's exit says)."""
        from pcac_ros.offline.bag import BagError, read_bag
        if self.bag.exists() and self.bag.stat().st_size == 0 and all(
                p.poll() is not None for p in self.procs.values()):
            # the recorder claims its file at start: gone before it opened the bag, the claim
            # is all there is (a killed recorder cannot remove it)
            self.bag.unlink()
        if not self.bag.exists():
            rec = self.procs.get("recorder")
            if rec is None:
                why = "the recorder was not started"
            elif rec.returncode in (0, None):
                why = "the recorder was stopped before it opened the bag"
            else:
                why = (f"the recorder ended ({describe_exit(rec.returncode)}) before it opened "
                       "the bag")
            return f"no bag was written ({why})"
        try:
            data = read_bag(self.bag, warn=False)
        except (BagError, OSError) as exc:
            return f"bag {self.bag} is not readable: {exc}"
        if data.truncated:
            return (f"bag readable up to the recorder's last flush (not finalized; "
                    f"{sum(len(s) for s in data.topics.values())} messages): {self.bag}")
        return f"bag finalized: {self.bag}"


class _StopFlag:
    """While the graph runs, SIGINT and SIGTERM only set a flag that the launcher looks at
    between steps: an exception at an arbitrary point (in ``Popen`` between fork and
    bookkeeping, in rclpy's init, in the teardown) could leave a node behind or a traceback."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum: int | None = None
        self._old: dict[int, object] = {}

    def _on_signal(self, signum, _frame):
        if self.signum is None:
            self.signum = signum

    def __enter__(self):
        for sig in self.SIGNALS:
            self._old[sig] = signal.signal(sig, self._on_signal)
        if interrupts_seen() and self.signum is None:
            # a Ctrl-C during the start whose KeyboardInterrupt did not reach pcac-ros's main
            self.signum = signal.SIGINT
        return self

    def __exit__(self, *_exc):
        # SIGTERM first: a SIGINT that lands in between raises KeyboardInterrupt (one line in
        # cli) instead of killing the launcher with the default SIGTERM action
        for sig in reversed(self.SIGNALS):
            signal.signal(sig, self._old.get(sig, signal.SIG_DFL))
        return False

    def __bool__(self) -> bool:
        return self.signum is not None

    def outcome(self) -> tuple[str, int]:
        if self.signum == signal.SIGTERM:
            return "terminated (SIGTERM)", EXIT_TERMINATED
        return "interrupted (SIGINT)", EXIT_INTERRUPTED


def _wait(proc: subprocess.Popen, timeout_s: float, stop: _StopFlag, graph: Graph) -> None:
    """Wait up to ``timeout_s`` for ``proc``, ending early on a stop signal."""
    end = time.monotonic() + timeout_s
    while proc.poll() is None and not stop and time.monotonic() < end:
        graph.poll_progress()
        time.sleep(LAUNCHER_POLL_S)


def run_graph(params: dict, config: str, bag: Path | None = None, progress: bool = True,
              wall_limit_s: float | None = None) -> dict:
    """Run one scenario as a ROS 2 graph and return the scored result (raises CommandError)."""
    with _StopFlag() as stop:
        graph, failure = _run_nodes(params, config, bag, progress, wall_limit_s, stop)
    # every node has exited: from here a Ctrl-C is cli's KeyboardInterrupt (one line)
    if stop:
        text, code = stop.outcome()
        raise CommandError(f"{text}; all nodes stopped, {graph.bag_state()}", code)
    if failure:
        _name, text = failure
        raise CommandError(f"{text}\nother nodes stopped; {graph.bag_state()}; "
                           f"logs: {graph.log_dir}", EXIT_FAILURE)
    return _score(graph, config)


def _run_nodes(params, config, bag, progress, wall_limit_s, stop: _StopFlag):
    """Start, supervise and stop the graph; returns (graph, failure or None). Signals only set
    ``stop``; whatever happens, no node outlives this function."""
    mode = params["clock_mode"]
    if not controller_kind(params).in_process:
        raise CommandError(
            f"{config}: controller {params['controller']!r} is your own node: pcac-ros run "
            "starts only pcac_ros's nodes; start plant_sim, disturbance and recorder with "
            "ros2 run beside it (docs/your_controller.md)", EXIT_USAGE)
    bag = Path(bag) if bag else default_bag_path(config, mode)
    bag.parent.mkdir(parents=True, exist_ok=True)
    if bag.exists():
        raise CommandError(f"bag {bag} exists already; choose another --bag", EXIT_USAGE)
    # the scenario travels as data: its name is a parameter (recorded), not a comment
    name = params.get("scenario_name") or Path(config).stem
    resolved = dict(params, scenario_name=name, wait_for_recorder=True, bag_path=str(bag))
    params_file = bag.with_suffix(".yaml")
    params_file.write_text("# resolved scenario (pcac-ros run)\n" + dump_scenario_yaml(resolved))
    log_dir = Path(tempfile.mkdtemp(prefix=f"pcac_ros_{bag.stem}_"))
    env = ros_env.graph_environ()
    graph = Graph(resolved, bag, log_dir, env)
    try:
        commands = {node: graph.command(node, params_file) for node in nodes_for(params)}
    except ros_env.ExecutableNotFoundError as exc:
        raise CommandError(str(exc)) from None
    # where to look while the run is still going (kill -USR1 <node pid>: stacks to its log)
    print(f"pcac-ros run: {ros_env.describe(env)}; node logs in {log_dir}", file=sys.stderr,
          flush=True)
    t0 = time.monotonic()
    failure = None          # (node, text)
    bar = None
    try:
        for node, cmd in commands.items():
            if stop:
                break
            graph.start(node, cmd)
        if not stop:
            # after the nodes: they are forked with a preexec_fn, unsafe once DDS threads run here
            from pcac_ros.graph.progress import ProgressListener
            graph.progress = ProgressListener(env)
            graph.listen_to_stats()
        if not stop and progress and sys.stderr.isatty():
            from tqdm import tqdm
            steps = SampleGrid.from_params(params).steps
            bar = tqdm(total=steps, desc=f"{controller_label(params)} {mode}", unit="step",
                       file=sys.stderr, leave=False)
        if not stop:
            failure = _supervise(graph, params, bar, t0, wall_limit_s, stop)
        if not failure and not stop:
            # plant finished: the controller and disturbance end by themselves after its
            # end-of-run message; give them a moment, then stop the recorder (finalizes)
            others = [n for n in graph.procs if n not in ("recorder", "plant_sim")]
            deadline = time.monotonic() + NODE_STOP_TIMEOUT_S
            while any(graph.procs[n].poll() is None for n in others) and \
                    time.monotonic() < deadline and not stop:
                time.sleep(LAUNCHER_POLL_S)
            graph.late = [n for n in others if graph.procs[n].poll() is None]
            if graph.late and not stop:
                # it missed the end of the run: where it was goes to its log before the stop
                # (only where SIGUSR1 is still caught: in interpreter shutdown it would kill)
                dumped = [n for n in graph.late if _catches(graph.procs[n].pid, signal.SIGUSR1)]
                for n in dumped:
                    with contextlib.suppress(ProcessLookupError):
                        graph.procs[n].send_signal(signal.SIGUSR1)
                if dumped:
                    time.sleep(STACK_DUMP_S)
                graph.stacks_dumped = dumped
            graph.stop(others)
            graph.stop(["recorder"])
    finally:
        if bar is not None:
            bar.close()
        # the recorder last: it records the others' final statistics, then finalizes the bag
        graph.stop([n for n in graph.procs if n != "recorder"])
        graph.stop(["recorder"])
        graph.close_progress()
    graph.wall_s = time.monotonic() - t0
    return graph, failure


def _score(graph: Graph, config: str) -> dict:
    from pcac_ros.offline.bag import BagError, read_bag
    from pcac_ros.offline.scoring import score_bag
    bag = graph.bag
    rec = graph.procs["recorder"].returncode
    if rec not in (0, None):
        raise CommandError(f"recorder {describe_exit(rec)}: {graph.error_message('recorder')}")
    bad = {n: p.returncode for n, p in graph.procs.items() if p.returncode not in (0, None)}
    try:
        data = read_bag(bag, warn=False)
        result = score_bag(bag, bag=data)
    except BagError as exc:
        raise CommandError(str(exc)) from None
    stats = data.stats if isinstance(data.stats, dict) else {}
    plant = stats.get("plant_sim", {}) if isinstance(stats.get("plant_sim"), dict) else {}
    if plant.get("event") not in (None, "end"):      # backstop of _supervise's checks
        raise CommandError(f"the run ended early: plant_sim's last event is "
                           f"{plant.get('event')!r} ({graph.bag_state()})")
    for key in ("late_ticks", "loop_ms"):
        if key in plant:
            result[key] = plant[key]
    for name in CONTROLLER_NODES:
        c = stats.get(name)
        if isinstance(c, dict) and "nonfinite_y" in c:
            result["nonfinite_y"] = c["nonfinite_y"]
    result.update({"wall_s": graph.wall_s, "logs": str(graph.log_dir), "scenario": config,
                   "stats": stats})
    notes = [f"{n} {describe_exit(c)}" for n, c in bad.items()]
    if graph.late:
        stacks = graph.stacks_dumped
        where = (f"Python stacks of {', '.join(stacks)} in {graph.log_dir}" if stacks
                 else f"logs in {graph.log_dir}")
        notes.append(f"{', '.join(graph.late)} had not ended {NODE_STOP_TIMEOUT_S:g} s after "
                     f"plant_sim exited and {'were' if len(graph.late) > 1 else 'was'} stopped "
                     f"({where})")
    missing = [n for n in graph.procs if n not in stats]
    if missing:
        notes.append(f"no final statistics from {', '.join(missing)} in the bag")
    if notes:
        text = "; ".join(notes)
        result["warning"] = f"{result['warning']}; {text}" if "warning" in result else text
    return result


def _catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` now (``SigCgt`` of its status)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    except (OSError, ValueError):
        pass
    return False


def _plant_stop_text(graph: Graph) -> str | None:
    """``stopped by SIGTERM at step 12/400`` if the plant ended by a stop signal, else None."""
    info = graph.plant_stats()
    if info.get("event") == "stopped":
        return (f"stopped by {info.get('signal') or 'a signal'} at step "
                f"{info.get('steps', '?')}/{info.get('steps_planned', '?')}")
    for line in reversed(graph.log_text("plant_sim").splitlines()):
        if "]: stopped by " in line:
            return line.split("]: ", 1)[1].strip()
    return None


def _early_exit(graph: Graph, name: str, stop: _StopFlag) -> bool:
    """A node other than the plant exited 0: early (it was stopped by a signal) unless it
    answered the plant's end-of-run message. The plant's ``end`` may reach the launcher a moment
    after the node's exit; an ``abort`` or ``stop`` that comes only after the exit is the plant's
    reaction to the missing node (its ``input_timeout``), so the node ended the run."""
    plant = graph.procs["plant_sim"]
    if graph.plant_event() is not None or plant.poll() is not None:
        return False
    end = time.monotonic() + EARLY_EXIT_GRACE_S
    while graph.plant_event() is None and plant.poll() is None and not stop \
            and time.monotonic() < end:
        graph.poll_progress()
        time.sleep(LAUNCHER_POLL_S)
    event = graph.plant_event()
    if event is None and plant.poll() == 0:
        return False        # the plant ended first (its own outcome is reported, not this exit)
    return event != "end"


def _supervise(graph: Graph, params: dict, bar, t0: float, wall_limit_s, stop: _StopFlag):
    """Poll the nodes until the plant has finished; return None or (node, failure text)."""
    plant = graph.procs["plant_sim"]
    while not stop:
        graph.poll_progress()
        for name, p in graph.procs.items():
            code = p.poll()
            if code is None or name == "plant_sim" or name in graph.done:
                continue
            if code == 0:
                if not _early_exit(graph, name, stop):
                    graph.done.add(name)
                    continue
                k = graph.progress.step if graph.progress is not None else 0
                at = f", the plant past step {k}" if k else ""
                text = (f"node {name} ended before the end of the run (exit 0{at}: a node exits "
                        "0 early only when stopped by a signal, e.g. SIGTERM); the run ended "
                        "early")
                if plant.poll() not in (None, 0):
                    text += (f"\nplant_sim {describe_exit(plant.returncode)}: "
                             f"{graph.error_message('plant_sim', 1)}")
                return name, text
            if name == "recorder" and code == EXIT_ABORTED and graph.plant_event() == "abort":
                graph.done.add(name)      # the recorder ends with the plant's abort: reported
                continue                  # as the plant's
            started = graph.run_started()
            what = "died" if started else "failed to start"
            text = f"node {name} {what} ({describe_exit(code)}): {graph.error_message(name)}"
            if name != "recorder" and started and params["clock_mode"] == "lockstep" \
                    and plant.poll() is None:
                # the plant waits for this node's messages: let it say what it waited for
                # (input_timeout), publish that and flush it (up to PLANT_ABORT_FLUSH_S), exit
                _wait(plant, params["input_timeout"] + PLANT_ABORT_FLUSH_S
                      + ABORT_REPORT_MARGIN_S, stop, graph)
            if plant.poll() not in (None, 0):
                text += (f"\nplant_sim {describe_exit(plant.returncode)}: "
                         f"{graph.error_message('plant_sim', 1)}")
            return name, text
        code = plant.poll()
        if code is not None:
            graph.poll_progress()
            if code == 0:
                stopped = _plant_stop_text(graph)
                if stopped:
                    return "plant_sim", (f"node plant_sim was {stopped} (exit 0): the run "
                                         "ended early")
                return None
            if code < 0:
                what = "died"
            else:
                what = "aborted the run" if graph.run_started() else "failed to start"
            return "plant_sim", (f"node plant_sim {what} ({describe_exit(code)}): "
                                 f"{graph.error_message('plant_sim')}")
        if bar is not None and graph.progress is not None and graph.progress.step != bar.n:
            bar.n = graph.progress.step
            bar.refresh()
        if wall_limit_s and time.monotonic() - t0 > wall_limit_s:
            return "plant_sim", f"wall-clock limit of {wall_limit_s:g} s reached"
        time.sleep(LAUNCHER_POLL_S)
    return None


RESULT_KEYS = ("controller", "clock_mode", "sample_interval", "steps", "rms", "rms_sampled",
               "wall_s", "bag")
STATS_KEYS = ("steps_per_s", "deadline_misses", "w_misses", "late_ticks", "nonfinite_u",
              "nonfinite_w", "nonfinite_y", "jitter_ms", "loop_ms", "compute_ms", "qp_status")


def public(result: dict) -> dict:
    return {k: v for k, v in result.items() if k != "params"}


def cmd_run(args) -> int:
    params = load_params(args.config, args.param)
    if args.mode:
        params["clock_mode"] = args.mode
    result = run_graph(params, args.config, args.bag, progress=not args.json)
    if "warning" in result:
        print(f"pcac-ros run: warning: {result['warning']}", file=sys.stderr)
    if args.json:
        print(json.dumps(public(result)))
    else:
        for k in RESULT_KEYS + STATS_KEYS:
            if k in result:
                print(f"{k:16s} {format_value(result[k])}")
    return EXIT_OK


def add_run_parser(sub):
    p = sub.add_parser("run", help="run a scenario as a ROS 2 graph, record it to MCAP, score it")
    p.add_argument("config", help="scenario file (ROS 2 params YAML)")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="override a scenario parameter (repeatable)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), help="clock mode (default: the "
                   "scenario's clock_mode)")
    p.add_argument("--bag", type=Path,
                   help="MCAP file to write (default: bags/<scenario>_<mode>_<time>.mcap)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_run)


def demo_graph(args) -> int:
    """README main job: resonance at T_s = 0.25 s, LQG + internal model and PCAC as ROS graphs."""
    from pcac_ros.base import config_dir
    from pcac_ros.base import load_params as _load
    rows = []
    for name in ("lqg_im_ts0.25", "pcac_ts0.25"):
        config = str(config_dir() / f"{name}.yaml")
        params = _load(config, None)
        print(f"running {name} as a ROS 2 graph (lock-step) ...", file=sys.stderr, flush=True)
        rows.append(run_graph(params, config, None, progress=True))
        if "warning" in rows[-1]:
            print(f"pcac-ros demo: warning: {rows[-1]['warning']}", file=sys.stderr)
    if getattr(args, "json", False):
        print(json.dumps([public(r) for r in rows]))
        return EXIT_OK
    print(f"\nResonance disturbance, T_s = 0.25 s, RMS of y over the last "
          f"{rows[0]['window'][1] - rows[0]['window'][0]:g} s (scored from the bags)")
    print(f"{'':24s}" + "".join(f"{r['controller']:>16s}" for r in rows))
    for key, label in (("rms", "RMS intersample"), ("rms_sampled", "RMS samples"),
                       ("steps", "steps"), ("wall_s", "wall s")):
        print(f"{label:24s}" + "".join(f"{format_value(r[key]):>16s}" for r in rows))
    for r in rows:
        print(f"bag {r['controller']}: {r['bag']}")
    return EXIT_OK
