"""``pcac-ros run``: start a scenario's ROS 2 graph as separate processes, record, score.

Every node is started as its own process with exactly what ``ros2 run`` would execute::

    <prefix>/lib/pcac_ros/<node> --ros-args --params-file <scenario.yaml> [-p bag_path:=...]

where ``<prefix>`` is pcac_ros's ament prefix (:func:`pcac_ros.graph.ros_env.find_executable`). The
scenario file given to the nodes is the user's file resolved with the ``--param`` overrides and
``--mode`` (written next to the bag as ``<bag>.yaml``, so the run can be repeated with ``ros2 run``
alone). The environment gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a free
``ROS_DOMAIN_ID`` unless the user set them.

Order: the recorder starts first; the plant (``wait_for_recorder``) starts the run only when the
recorder, the disturbance and the controller report on ``/pcac/ready`` that both sides of every
connection are matched, so nothing published is lost (docs/graph.md, "Start and stop"). The
launcher is a small ROS participant itself: it learns that the run started and how far it is
from the plant's messages on ``/pcac/progress`` (:mod:`pcac_ros.graph.progress`); the nodes' logs
serve its error messages only. The plant announces the end of the run on ``/pcac/stats``; the
other nodes publish their statistics and exit; the recorder is then stopped with SIGINT, which
finalizes the MCAP file.

Exit codes: 0 done; 1 a node failed to start, died or aborted the run (the node is named with
its own message -- for a controller or disturbance that dies in lock-step, the plant's
``input_timeout`` message follows -- the other nodes are stopped, the bag written so far is
finalized); 2 bad scenario (caught before any node starts); 130 SIGINT/Ctrl-C, 143 SIGTERM (all
nodes stopped, bag finalized). The nodes get SIGTERM should the launcher itself die
(``PR_SET_PDEATHSIG``). See docs/graph.md.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

from pcac_ros.base import (EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, EXIT_TERMINATED, EXIT_USAGE,
                           CommandError, format_value, load_params)
from pcac_ros.core.grid import SampleGrid
from pcac_ros.core.registry import CONTROLLER_NODES, controller_label, nodes_for
from pcac_ros.core.scenario import dump_scenario_yaml
from pcac_ros.graph import ros_env
from pcac_ros.graph.timing import (ABORT_REPORT_MARGIN_S, LAUNCHER_POLL_S, NODE_STOP_TIMEOUT_S,
                                   PLANT_ABORT_FLUSH_S)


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
        #: the launcher's subscription to the plant's /pcac/progress (set by run_graph)
        self.progress = None

    def command(self, node: str, params_file: Path) -> list[str]:
        exe = ros_env.find_executable(node)
        cmd = [exe, "--ros-args", "--params-file", str(params_file)]
        if node == "recorder":
            cmd += ["-p", f"scenario_file:={params_file}"]
        else:
            cmd += ["--log-level", "warn"] if node != "plant_sim" else []
        return cmd

    def start(self, node: str, params_file: Path):
        log = self.log_dir / f"{node}.log"
        self.logs[node] = log
        with open(log, "wb") as fh:
            self.procs[node] = subprocess.Popen(
                self.command(node, params_file), env=self.env, stdout=fh,
                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                preexec_fn=_die_with_parent)

    def log_text(self, node: str) -> str:
        try:
            return self.logs[node].read_text(errors="replace")
        except (OSError, KeyError):
            return ""

    def error_message(self, node: str, lines: int = 3) -> str:
        """The node's own error message: its last error lines (else its last lines)."""
        text = [ln.strip() for ln in self.log_text(node).strip().splitlines() if ln.strip()]
        errors = [ln for ln in text if "error" in ln.lower() and not ln.startswith("File ")
                  and "statistics: {" not in ln]
        picked = (errors or text)[-lines:]
        return " | ".join(picked) if picked else "(no output)"

    def alive(self) -> dict[str, subprocess.Popen]:
        return {n: p for n, p in self.procs.items() if p.poll() is None}

    def stop(self, nodes=None, sig=signal.SIGINT, timeout=NODE_STOP_TIMEOUT_S):
        """Signal the nodes (SIGINT, plus SIGCONT for a stopped one), wait, SIGKILL leftovers."""
        targets = {n: p for n, p in self.procs.items() if (nodes is None or n in nodes)}
        for p in targets.values():
            if p.poll() is None:
                for s in (sig, signal.SIGCONT):
                    try:
                        p.send_signal(s)
                    except ProcessLookupError:
                        pass
        deadline = time.monotonic() + timeout
        for n, p in targets.items():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def poll_progress(self) -> None:
        if self.progress is not None:
            self.progress.poll()

    def run_started(self) -> bool:
        """Whether the plant has said (on /pcac/progress) that the graph is connected and the
        run started. While the plant lives, an answer waits for the launcher's subscription to
        match the plant's publisher (its latched messages then arrive; at most
        PROGRESS_SETTLE_S)."""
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


class _Terminated(Exception):
    pass


def _on_sigterm(_signum, _frame):
    raise _Terminated()


def run_graph(params: dict, config: str, bag: Path | None = None, progress: bool = True,
              wall_limit_s: float | None = None) -> dict:
    """Run one scenario as a ROS 2 graph and return the scored result (raises CommandError)."""
    from pcac_ros.offline.bag import BagError, read_bag
    from pcac_ros.offline.scoring import score_bag
    mode = params["clock_mode"]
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
    env = ros_env.ros_environ()
    graph = Graph(resolved, bag, log_dir, env)
    # where to look while the run is still going (kill -USR1 <node pid>: stacks to its log)
    print(f"pcac-ros run: node logs in {log_dir}", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    interrupted = None
    failure = None          # (node, text)
    bar = None
    old_term = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        try:
            for node in nodes_for(params):
                graph.start(node, params_file)
            # after the nodes: they are forked with a preexec_fn, unsafe once DDS threads run here
            from pcac_ros.graph.progress import ProgressListener
            graph.progress = ProgressListener(env)
            if progress and sys.stderr.isatty():
                from tqdm import tqdm
                steps = SampleGrid.from_params(params).steps
                bar = tqdm(total=steps, desc=f"{controller_label(params)} {mode}", unit="step",
                           file=sys.stderr, leave=False)
            failure = _supervise(graph, params, bar, t0, wall_limit_s)
            if not failure:
                # plant finished: the controller and disturbance end by themselves after its
                # end-of-run message; give them a moment, then stop the recorder (finalizes)
                others = [n for n in graph.procs if n not in ("recorder", "plant_sim")]
                deadline = time.monotonic() + NODE_STOP_TIMEOUT_S
                while any(graph.procs[n].poll() is None for n in others) and \
                        time.monotonic() < deadline:
                    time.sleep(LAUNCHER_POLL_S)
                graph.stop(others)
                graph.stop(["recorder"])
        except KeyboardInterrupt:
            interrupted = ("interrupted (SIGINT)", EXIT_INTERRUPTED)
        except _Terminated:
            interrupted = ("terminated (SIGTERM)", EXIT_TERMINATED)
        finally:
            if bar is not None:
                bar.close()
            if interrupted or failure:
                # a second Ctrl-C while stopping must not leave nodes behind
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                graph.stop([n for n in graph.procs if n != "recorder"])
                graph.stop(["recorder"])
                graph.close_progress()
                signal.signal(signal.SIGINT, signal.default_int_handler)
            graph.close_progress()
    finally:
        signal.signal(signal.SIGTERM, old_term)
    wall = time.monotonic() - t0
    if interrupted:
        text, code = interrupted
        print(f"pcac-ros run: {text}; all nodes stopped, bag finalized: {bag}", file=sys.stderr)
        raise CommandError(text, code)
    if failure:
        name, text = failure
        raise CommandError(f"{text}\nother nodes stopped; bag so far: {bag}; logs: {log_dir}",
                       EXIT_FAILURE)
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
    for key in ("late_ticks", "loop_ms"):
        if key in plant:
            result[key] = plant[key]
    for name in CONTROLLER_NODES:
        c = stats.get(name)
        if isinstance(c, dict) and "nonfinite_y" in c:
            result["nonfinite_y"] = c["nonfinite_y"]
    result.update({"wall_s": wall, "logs": str(log_dir), "scenario": config,
                   "stats": stats})
    if bad:
        text = "; ".join(f"{n} {describe_exit(c)}" for n, c in bad.items())
        result["warning"] = f"{result['warning']}; {text}" if "warning" in result else text
    return result


def _supervise(graph: Graph, params: dict, bar, t0: float, wall_limit_s):
    """Poll the nodes until the plant has finished; return None or (node, failure text)."""
    plant = graph.procs["plant_sim"]
    while True:
        for name, p in graph.procs.items():
            code = p.poll()
            if code in (None, 0) or name == "plant_sim":
                continue
            started = graph.run_started()
            what = "died" if started else "failed to start"
            text = f"node {name} {what} ({describe_exit(code)}): {graph.error_message(name)}"
            if name != "recorder" and started and params["clock_mode"] == "lockstep" \
                    and plant.poll() is None:
                # the plant waits for this node's messages: let it say what it waited for
                # (input_timeout), publish that and flush it (up to PLANT_ABORT_FLUSH_S), exit
                try:
                    plant.wait(params["input_timeout"] + PLANT_ABORT_FLUSH_S
                               + ABORT_REPORT_MARGIN_S)
                except subprocess.TimeoutExpired:
                    pass
            if plant.poll() not in (None, 0):
                text += (f"\nplant_sim {describe_exit(plant.returncode)}: "
                         f"{graph.error_message('plant_sim', 1)}")
            return name, text
        code = plant.poll()
        if code is not None:
            if code != 0:
                what = "aborted the run" if graph.run_started() else "failed to start"
                return "plant_sim", (f"node plant_sim {what} ({describe_exit(code)}): "
                                     f"{graph.error_message('plant_sim')}")
            return None
        graph.poll_progress()
        if bar is not None and graph.progress is not None and graph.progress.step != bar.n:
            bar.n = graph.progress.step
            bar.refresh()
        if wall_limit_s and time.monotonic() - t0 > wall_limit_s:
            return "plant_sim", f"wall-clock limit of {wall_limit_s:g} s reached"
        time.sleep(LAUNCHER_POLL_S)


RESULT_KEYS = ("controller", "clock_mode", "sample_interval", "steps", "rms", "rms_sampled",
               "wall_s", "bag")
STATS_KEYS = ("steps_per_s", "deadline_misses", "w_misses", "late_ticks", "nonfinite_u",
              "nonfinite_w", "nonfinite_y", "jitter_ms", "loop_ms", "compute_ms", "qp_status",
              "warning")


def public(result: dict) -> dict:
    return {k: v for k, v in result.items() if k != "params"}


def cmd_run(args) -> int:
    params = load_params(args.config, args.param)
    if args.mode:
        params["clock_mode"] = args.mode
    result = run_graph(params, args.config, args.bag, progress=not args.json)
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
    p.add_argument("--bag", type=Path, help="MCAP file to write (default: bags/<scenario>_<mode>_<time>.mcap)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_run)


def demo_graph(args) -> int:
    """README main job: resonance at T_s = 0.25 s, LQG + internal model and PCAC as ROS graphs."""
    from pcac_ros.base import config_dir, load_params as _load
    rows = []
    for name in ("lqg_im_ts0.25", "pcac_ts0.25"):
        config = str(config_dir() / f"{name}.yaml")
        params = _load(config, None)
        print(f"running {name} as a ROS 2 graph (lock-step) ...", file=sys.stderr, flush=True)
        rows.append(run_graph(params, config, None, progress=True))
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
