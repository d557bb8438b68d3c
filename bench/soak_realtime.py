"""Soak: a real-time PCAC graph at T_s = 0.01 s for a long time (a benchmark, not a CI test).

    .venv/bin/python bench/soak_realtime.py --duration 3600      # 1 h; prints the numbers

Runs ``pcac-ros run config/pcac_ts0.05.yaml --mode realtime --param sample_interval=0.01
--param duration=D --param score_window=10 --json --bag BAG`` (the launcher starts the five
processes as ``ros2 run`` would, in a private ROS domain) and meanwhile samples every node's
resident memory (``VmRSS`` of ``/proc/<pid>/status``) every ``--sample-every`` seconds. Prints:
RSS of every node at the start of the run and at its end (and the peak), the plant's deadline
misses, late ticks, jitter and loop times, the controller's compute times, the bag's size and
whether every sample was recorded (y, u: K; w, y_intersample: K N + 1, from the bag itself).
``--json FILE`` also writes all of it.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
NODES = ("recorder", "plant_sim", "disturbance", "pcac_controller")
#: seconds after every node is there before the "start" RSS is taken (imports, warm-up done)
SETTLE_S = 10.0


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def node_pids(launcher_pid: int) -> dict[str, int]:
    """node -> pid of the launcher's children that run a pcac_ros node executable."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid != launcher_pid:
                continue
            argv = (d / "cmdline").read_bytes().split(b"\0")
        except (OSError, IndexError, ValueError):
            continue
        for a in argv[:3]:
            name = os.path.basename(a.decode(errors="replace"))
            if name in NODES:
                out[name] = int(d.name)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="run length [s] (sim = wall)")
    ap.add_argument("--sample-every", type=float, default=5.0, help="RSS sampling period [s]")
    ap.add_argument("--bag", type=Path, help="bag path (default: a temporary directory)")
    ap.add_argument("--json", type=Path, help="also write the numbers as JSON here")
    args = ap.parse_args(argv)

    from pcac_ros.core import interfaces, scenario
    from pcac_ros.offline import bag as B

    bag = args.bag or Path(tempfile.mkdtemp(prefix="pcac_ros_soak_")) / "soak.mcap"
    params = ["sample_interval=0.01", f"duration={args.duration:g}", "score_window=10"]
    cmd = [sys.executable, "-c", "import sys; from pcac_ros.cli import main; sys.exit(main())",
           "run", str(REPO / "config" / "pcac_ts0.05.yaml"), "--mode", "realtime", "--json",
           "--bag", str(bag)] + [a for p in params for a in ("--param", p)]
    print(" ".join(cmd[:2] + ["'...'"] + cmd[3:]), flush=True)
    load0 = os.getloadavg()
    t0 = time.monotonic()
    err_path = bag.with_suffix(".stderr.log")
    with open(err_path, "w") as err:
        launcher = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=err,
                                    text=True, stdin=subprocess.DEVNULL)
    first: dict[str, tuple[float, int]] = {}
    last: dict[str, tuple[float, int]] = {}
    peak: dict[str, int] = {}
    all_seen_at = None
    while launcher.poll() is None:
        pids = node_pids(launcher.pid)
        now = time.monotonic() - t0
        if all_seen_at is None and set(pids) == set(NODES):
            all_seen_at = now
        for node, pid in pids.items():
            kib = rss_kib(pid)
            if kib is None:
                continue
            peak[node] = max(peak.get(node, 0), kib)
            if all_seen_at is not None and now - all_seen_at >= SETTLE_S and node not in first:
                first[node] = (now, kib)
            if len(pids) == len(NODES):       # the end: the last sample while all still ran
                last[node] = (now, kib)
        try:
            launcher.wait(timeout=min(args.sample_every, 1.0) if not first else args.sample_every)
        except subprocess.TimeoutExpired:
            pass
    out_text = launcher.stdout.read()
    wall = time.monotonic() - t0
    result: dict = {"command": cmd, "exit": launcher.returncode, "wall_s": round(wall, 1),
                    "load_start": load0, "load_end": os.getloadavg(), "bag": str(bag)}
    try:
        result["run"] = json.loads(out_text)
    except ValueError:
        result["run"] = None
        print(f"pcac-ros run printed no JSON (exit {launcher.returncode}); stderr in {err_path}")
    result["rss_kib"] = {n: {"start": first.get(n, (None, None))[1],
                             "start_at_s": round(first[n][0], 1) if n in first else None,
                             "end": last.get(n, (None, None))[1],
                             "end_at_s": round(last[n][0], 1) if n in last else None,
                             "peak": peak.get(n)} for n in NODES}
    if bag.exists():
        data = B.read_bag(bag)
        p = scenario.load_scenario_file(REPO / "config" / "pcac_ts0.05.yaml",
                                        {"sample_interval": 0.01, "duration": args.duration,
                                         "score_window": 10.0})
        K = int(math.floor(p["duration"] / p["sample_interval"] + 1e-9))
        N = p["substeps"] or max(10, math.ceil(p["sample_interval"] / 0.005))
        want = {interfaces.Y: K, interfaces.U: K, interfaces.W: K * N + 1,
                interfaces.Y_INTERSAMPLE: K * N + 1}
        got = {t: data.count(t) for t in want}
        result["bag_bytes"] = bag.stat().st_size
        result["bag_complete"] = bool(data.complete)
        result["samples"] = {t: {"recorded": got[t], "expected": want[t]} for t in want}
        result["every_sample_recorded"] = got == want
        result["stats"] = {n: data.stats.get(n) for n in NODES}
    print_report(result)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1, default=str))
    ok = result["exit"] == 0 and result.get("every_sample_recorded")
    return 0 if ok else 1


def print_report(r: dict) -> None:
    print(f"exit {r['exit']}, wall {r['wall_s']} s, load {r['load_start'][0]:.2f} -> "
          f"{r['load_end'][0]:.2f}")
    print("RSS [MiB]      start      end     peak   (start at / end at [s])")
    for n, v in r["rss_kib"].items():
        f = (lambda k: f"{k / 1024:8.1f}" if k else "       -")
        print(f"  {n:<15}{f(v['start'])} {f(v['end'])} {f(v['peak'])}   "
              f"({v['start_at_s']} / {v['end_at_s']})")
    stats = r.get("stats") or {}
    plant = stats.get("plant_sim") or {}
    ctrl = stats.get("pcac_controller") or {}
    if plant:
        print(f"plant: steps {plant.get('steps')}/{plant.get('steps_planned')}, deadline misses "
              f"{plant.get('deadline_misses')}, late ticks {plant.get('late_ticks')}, w misses "
              f"{plant.get('w_misses')}, steal {plant.get('steal_ms')} ms, scheduling "
              f"{plant.get('scheduling')}")
        print(f"  jitter_ms {plant.get('jitter_ms')}")
        print(f"  loop_ms (y_k -> u_(k+1)) {plant.get('loop_ms')}")
        print(f"  worst ticks {plant.get('worst_ticks_ms')}")
    if ctrl:
        print(f"controller: compute_ms {ctrl.get('compute_ms')}, slowest {ctrl.get('slowest_steps')}")
    if "bag_bytes" in r:
        print(f"bag: {r['bag_bytes'] / 2**20:.1f} MiB, complete {r['bag_complete']}, every sample "
              f"recorded {r['every_sample_recorded']}: "
              + ", ".join(f"{t} {v['recorded']}/{v['expected']}" for t, v in r["samples"].items()))


if __name__ == "__main__":
    sys.exit(main())
