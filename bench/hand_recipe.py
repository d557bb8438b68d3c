"""The README's hand recipe, repeated: one ``ros2 run`` per node (each in a session of its own,
as in its own shell), in several start orders, with and without a namespace, while CPU-bound
processes keep both cores busy. Per run: is the bag complete from ``y_0``, and does its score
equal ``pcac-ros sim`` to the last bit?

    .venv/bin/python bench/hand_recipe.py --runs 20          # after scripts/bootstrap.sh

The nodes' command lines are the recipe's, nothing added::

    ros2 run pcac_ros recorder --ros-args --params-file config/<scenario>.yaml [-p duration:=D ...] -p bag_path:=BAG [-r __ns:=/NS]
    ros2 run pcac_ros <node>   --ros-args --params-file config/<scenario>.yaml [-p duration:=D ...] [-r __ns:=/NS]

with the real ``ros2`` (scripts/ros2tools.sh builds it from ../shared/tools). The user exports no
ROS_DOMAIN_ID; this tool starts whole graphs, so, by the project's policy for such tools, each
run gets a private free domain (pcac_ros.graph.ros_env's lock) exported to all of its nodes.
Prints one row per run and a summary; exit 0 when every run is complete from y_0 and equal.
test/test_hand_recipe.py runs :func:`run_once` in CI (fewer runs).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"

#: start order -> nodes in the order they are started ("controller": the scenario's)
ORDERS: dict[str, tuple[str, ...]] = {
    "recorder first": ("recorder", "plant_sim", "controller", "disturbance"),
    "recorder last": ("plant_sim", "disturbance", "controller", "recorder"),
    "plant first": ("plant_sim", "recorder", "disturbance", "controller"),
    "plant last": ("recorder", "disturbance", "controller", "plant_sim"),
}
#: short enough for CI, long enough that every node is up long before the run ends
DEFAULT_OVERRIDES = {"duration": 25.0, "score_window": 10.0}


def ros2tools() -> Path:
    """The scratch venv's ``ros2`` (built once by scripts/ros2tools.sh)."""
    import importlib.metadata
    env = dict(os.environ)
    for distro in ("jazzy", "kilted"):      # the distro of this venv's rclpy wheel
        try:
            importlib.metadata.version(f"ros-{distro}-rclpy")
            env.setdefault("PCAC_ROS_DISTRO", distro)
        except importlib.metadata.PackageNotFoundError:
            pass
    r = subprocess.run(["bash", str(REPO / "scripts" / "ros2tools.sh")], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=1800, stdin=subprocess.DEVNULL)
    if r.returncode != 0:
        raise SystemExit(f"scripts/ros2tools.sh failed (exit {r.returncode}): {r.stderr[-2000:]}")
    return Path(r.stdout.strip().splitlines()[-1]) / "bin" / "ros2"


def setup_bash_vars() -> dict[str, str]:
    """What ``source install/setup.bash`` exports."""
    r = subprocess.run(["bash", "-c", "source install/setup.bash >/dev/null && env -0"],
                       cwd=REPO, capture_output=True, timeout=60, check=True)
    env = dict(e.split("=", 1) for e in r.stdout.decode().split("\0") if "=" in e)
    return {k: env[k] for k in ("AMENT_PREFIX_PATH", "PYTHONPATH", "PATH", "COLCON_PREFIX_PATH")
            if k in env}


def node_commands(ros2: Path, config: str, controller_exe: str, bag: Path,
                  overrides: dict, namespace: str) -> dict[str, list[str]]:
    ns = ["-r", f"__ns:=/{namespace}"] if namespace else []
    over = [a for k, v in overrides.items() for a in ("-p", f"{k}:={v}")]
    scen = ["--params-file", str(CONFIG / f"{config}.yaml"), *over]
    # the README's recipe: the recorder gets the scenario file too, and its bag_path
    cmds = {"recorder": [str(ros2), "run", "pcac_ros", "recorder", "--ros-args", *scen,
                         "-p", f"bag_path:={bag}", *ns]}
    for node in ("plant_sim", "disturbance", controller_exe):
        if node:
            cmds[node] = [str(ros2), "run", "pcac_ros", node, "--ros-args", *scen, *ns]
    return cmds


def cpu_load(n: int) -> list[subprocess.Popen]:
    """``n`` CPU-bound processes (a busy machine: both cores)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                             stdin=subprocess.DEVNULL) for _ in range(n)]


def stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        p.wait(timeout=10)


def sim_score(config: str, overrides: dict, env: dict) -> dict:
    """``pcac-ros sim`` of the scenario (JSON)."""
    args = [str(REPO / ".venv" / "bin" / "pcac-ros"), "sim", str(CONFIG / f"{config}.yaml"),
            "--json"] + [a for k, v in overrides.items() for a in ("--param", f"{k}={v}")]
    r = subprocess.run(args, env=env, cwd=REPO, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(f"pcac-ros sim: {r.stderr}")
    return json.loads(r.stdout)


def run_once(ros2: Path, env: dict, workdir: Path, order: str, namespace: str, *,
             config: str = "lqg_im_ts0.25", overrides: dict | None = None,
             gap_s: float = 1.0, timeout_s: float = 240.0, sim: dict | None = None) -> dict:
    """One hand-started graph; returns the row: order, namespace, complete, first_step (index
    of the first recorded y_k; 0 = from y_0; None: the recorded y are not the run's),
    equal (score == sim bit for bit), exit codes, wall time, and why when not."""
    from pcac_ros.core import interfaces, scenario
    from pcac_ros.core.engine import run_scenario
    from pcac_ros.core.interfaces import in_namespace
    from pcac_ros.core.registry import controller_kind
    from pcac_ros.offline import bag as B
    from pcac_ros.offline.scoring import score_bag

    overrides = dict(DEFAULT_OVERRIDES if overrides is None else overrides)
    params = scenario.load_scenario_file(CONFIG / f"{config}.yaml", overrides)
    exe = controller_kind(params).executable
    workdir.mkdir(parents=True, exist_ok=True)
    bag = workdir / "hand.mcap"
    cmds = node_commands(ros2, config, exe, bag, overrides, namespace)
    procs: dict[str, subprocess.Popen] = {}
    row = {"order": order, "namespace": namespace or "-", "complete": False, "first_step": None,
           "equal": False, "exits": {}, "why": ""}
    t0 = time.monotonic()
    try:
        for i, node in enumerate(ORDERS[order]):
            node = exe if node == "controller" else node
            if not node:
                continue
            if i:
                time.sleep(gap_s)             # the user switching shells
            with open(workdir / f"{node}.log", "wb") as log:
                procs[node] = subprocess.Popen(cmds[node], env=env, cwd=REPO, stdout=log,
                                               stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL,
                                               start_new_session=True)
        end = time.monotonic() + timeout_s
        for node, p in procs.items():
            try:
                row["exits"][node] = p.wait(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                row["exits"][node] = "timeout"
    finally:
        for p in procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)     # Ctrl-C in its shell
        for p in procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    row["wall_s"] = round(time.monotonic() - t0, 1)
    bad = {n: c for n, c in row["exits"].items() if c != 0}
    if bad:
        row["why"] = f"exit {bad}"
    if not bag.exists():
        row["why"] += " no bag"
        return row
    try:
        data = B.read_bag(bag)
    except B.BagError as exc:
        row["why"] += f" {exc}"
        return row
    ns = f"/{namespace}" if namespace else "/"
    ref = run_scenario(params)
    K, n_fine = ref.y.shape[0], ref.y_fine.shape[0]
    y = data.values(in_namespace(interfaces.Y, ns))
    yf = data.values(in_namespace(interfaces.Y_INTERSAMPLE, ns))
    if 0 < len(y) <= K and np.array_equal(y, ref.y[K - len(y):, 0]):
        row["first_step"] = K - len(y)
    nodes = {"plant_sim", "disturbance", "recorder"} | ({exe} if exe else set())
    missing_stats = sorted(nodes - set(data.stats))
    row["complete"] = bool(data.complete and len(y) == K and len(yf) == n_fine
                           and np.array_equal(yf, ref.y_fine[:, 0]) and not missing_stats)
    if not row["complete"]:
        row["why"] += (f" y {len(y)}/{K}, y_intersample {len(yf)}/{n_fine}"
                       + (f", no statistics of {missing_stats}" if missing_stats else ""))
    try:
        r = score_bag(bag)
        sim = sim or sim_score(config, overrides, env)
        row["equal"] = all(r[k] == sim[k] for k in ("rms", "rms_sampled", "u_max_abs")) \
            and r["controller"] == sim["controller"]
        row["rms"] = r["rms"]
    except Exception as exc:  # noqa: BLE001 - a row, not a crash
        row["why"] += f" score: {exc}"
    row["why"] = row["why"].strip()
    return row


def private_env(base: dict) -> dict:
    """``base`` with a fresh private locked ROS domain (released from the previous run)."""
    from pcac_ros.graph import ros_env
    ros_env.release_domain_id()
    env = {k: v for k, v in base.items() if k not in ("ROS_DOMAIN_ID", "PCAC_ROS_POLICY")}
    env = ros_env.graph_environ(env)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=8, help="runs (cycling orders x namespaces)")
    ap.add_argument("--config", default="lqg_im_ts0.25", help="scenario in config/")
    ap.add_argument("--duration", type=float, default=DEFAULT_OVERRIDES["duration"])
    ap.add_argument("--load", type=int, default=2, help="CPU-bound processes (default 2)")
    ap.add_argument("--gap", type=float, default=1.0, help="seconds between two starts")
    ap.add_argument("--namespace", default="robot1", help="the namespace of every other run")
    ap.add_argument("--keep", type=Path, help="keep bags and logs here")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO))
    base = dict(os.environ)
    base.update(setup_bash_vars())
    base.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ros2 = ros2tools()
    overrides = {"duration": args.duration, "score_window": min(10.0, args.duration)}
    combos = [(o, ns) for ns in ("", args.namespace) for o in ORDERS]
    root = args.keep or Path(tempfile.mkdtemp(prefix="pcac_ros_hand_recipe_"))
    sim = sim_score(args.config, overrides, private_env(base))
    load = cpu_load(args.load)
    rows = []
    print(f"{args.config}, {overrides}, {args.load} CPU-bound processes, {args.gap:g} s between "
          f"starts; logs and bags in {root}")
    print(f"{'run':>3}  {'order':<15} {'namespace':<9} {'complete':<8} {'first step':<10} "
          f"{'score == sim':<12} {'wall s':>6}  why")
    try:
        for i in range(args.runs):
            order, ns = combos[i % len(combos)]
            row = run_once(ros2, private_env(base), root / f"run{i:02d}", order, ns,
                           config=args.config, overrides=overrides, gap_s=args.gap, sim=sim)
            rows.append(row)
            print(f"{i:>3}  {row['order']:<15} {row['namespace']:<9} {str(row['complete']):<8} "
                  f"{str(row['first_step']):<10} {str(row['equal']):<12} {row['wall_s']:>6}  "
                  f"{row['why']}", flush=True)
    finally:
        stop(load)
    ok = sum(r["complete"] and r["first_step"] == 0 and r["equal"] for r in rows)
    print(f"{ok}/{len(rows)} runs complete from y_0 with score == sim bit for bit "
          f"(sim rms {sim['rms']!r})")
    return 0 if ok == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
