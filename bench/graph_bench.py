#!/usr/bin/env python3
"""Speed and timing of the ROS 2 graph (prints numbers; not a test).

In one run:

1. lock-step sample steps per second of the PCAC graph at T_s = 0.05 s over 400 s (``pcac-ros run
   config/pcac_ts0.05.yaml``; ``steps_per_s`` from the plant's statistics), next to the
   in-process engine on the same scenario (``pcac-ros sim``'s ``steps_per_s``: its run after the
   design and the kind's warm-up, as the plant counts the graph's run from the connected graph
   on; the ceiling that the PCAC computation alone sets) and the LQG + internal model graph at
   the same T_s (whose controller costs ~0.05 ms, so it shows what the messaging alone allows),
   in ``--rounds`` rounds of the three back to back, with each round's ratios and their median;
   and each node process's CPU time per sample in the last PCAC graph (user / system, from its
   final statistics);
2. the raw std_msgs/Float64 ping-pong round-trip rate between two rclpy processes
   (bench/pingpong.py, modes ``waitset`` -- the nodes' waiting pattern -- and ``spin_once``)
   and the ratio graph / ping-pong;
3. real time at T_s = 0.01 s for 60 s with PCAC (and LQG + internal model): deadline misses,
   sampling jitter median/p99, controller compute time median/p99, the VM's steal time during
   the run, and beside it the machine's own floor: the wake-up latency of an idle SCHED_FIFO
   thread (bench/wakeup_latency.py, 20 s).

The machine's load (``os.getloadavg``) is printed before and after each measurement: on a
shared machine the numbers move with it.

Usage::

    .venv/bin/python bench/graph_bench.py            # everything (~4 min)
    .venv/bin/python bench/graph_bench.py --quick    # 100 s lock-step, 20 s real time
    .venv/bin/python bench/graph_bench.py --json     # one JSON object at the end
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
PCAC_ROS = [PY, "-c", "import sys; from pcac_ros.cli import main; sys.exit(main())"]


def load() -> str:
    a, b, c = os.getloadavg()
    return f"{a:.2f} {b:.2f} {c:.2f}"


def log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def run_json(cmd, timeout=900) -> dict:
    r = subprocess.run([str(c) for c in cmd], cwd=REPO, capture_output=True, text=True,
                       timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed ({r.returncode}):\n{r.stderr}")
    return json.loads(r.stdout)


def graph_run(config: str, tmp: Path, *params, mode: str = "lockstep") -> dict:
    bag = tmp / f"{Path(config).stem}_{mode}_{time.monotonic_ns()}.mcap"
    args = ["run", REPO / "config" / config, "--json", "--bag", bag, "--mode", mode]
    for p in params:
        args += ["--param", p]
    t0 = time.monotonic()
    res = run_json(PCAC_ROS + args)
    res["command_wall_s"] = time.monotonic() - t0
    res["node_cpu"] = node_cpu(bag, res.get("steps") or 0)
    return res


def node_cpu(bag: Path, steps: int) -> dict:
    """Each node process's CPU time per sample of its run (since it was built: no imports, no
    design), its user share (Python and numerics) against system time (DDS, syscalls) and its
    peak RSS, from the final statistics in the bag."""
    from pcac_ros.offline.bag import read_bag
    out = {}
    for node, st in sorted(read_bag(bag, warn=False).stats.items()):
        if "cpu_since_built_s" not in st or not steps:
            continue
        total = st["cpu_user_s"] + st["cpu_system_s"]
        out[node] = {"cpu_ms_per_sample": round(st["cpu_since_built_s"] / steps * 1e3, 4),
                     "user_share": round(st["cpu_user_s"] / total, 3) if total else None,
                     "max_rss_mib": st["max_rss_mib"]}
    return out


def pingpong(mode: str, n: int) -> dict:
    r = subprocess.run([PY, REPO / "bench" / "pingpong.py", "--mode", mode, "--n", str(n),
                        "--warmup", "500"], cwd=REPO, capture_output=True, text=True,
                       timeout=300)
    if r.returncode != 0:
        raise RuntimeError(f"pingpong {mode} failed:\n{r.stderr}")
    line = r.stdout.strip().splitlines()[-1]
    return {"mode": mode, "round_trips_per_s": float(line.split()[-2]), "line": line}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (100 s lock-step, "
                    "20 s real time)")
    ap.add_argument("--json", action="store_true", help="print one JSON object at the end")
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--rounds", type=int, default=3,
                    help="lock-step rounds (PCAC graph, engine, LQG + IM graph each; default 3)")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    duration = "100" if args.quick else "400"
    rt_duration = "20" if args.quick else "60"
    out = {"machine": f"{os.cpu_count()} cores", "load_start": load()}
    tmp = Path(tempfile.mkdtemp(prefix="pcac_graph_bench_"))

    # 1. lock-step: graph, engine and LQG + IM graph back to back in each round, so that each
    # ratio compares runs a few seconds apart (this VM's speed moves by 1.7x within minutes)
    window = f"score_window={min(100, int(duration))}"
    rounds = []
    for i in range(args.rounds):
        log(f"[1/3] round {i + 1}/{args.rounds}: lock-step PCAC graph, T_s = 0.05 s, {duration} s "
            f"(load {load()})")
        pcac = graph_run("pcac_ts0.05.yaml", tmp, f"duration={duration}", window)
        sim = run_json(PCAC_ROS + ["sim", REPO / "config" / "pcac_ts0.05.yaml", "--json",
                                   "--param", f"duration={duration}", "--param", window])
        log(f"      LQG + internal model graph, same T_s (load {load()})")
        lqg = graph_run("lqg_im_ts0.05.yaml", tmp, f"duration={duration}", window)
        # the loop alone after the kind's warm-up, as the plant counts the graph's steps/s
        engine = sim["steps_per_s"]
        rounds.append({"pcac_graph": pcac["steps_per_s"], "engine": engine,
                       "lqg_im_graph": lqg["steps_per_s"],
                       "pcac_graph_over_engine": pcac["steps_per_s"] / engine,
                       "lqg_im_graph_over_engine": lqg["steps_per_s"] / engine,
                       "pcac_graph_over_lqg_im_graph": pcac["steps_per_s"] / lqg["steps_per_s"],
                       "rms_equal": sim["rms"] == pcac["rms"], "load_after": load()})
    out["lockstep_rounds"] = rounds
    out["lockstep_pcac"] = {k: pcac.get(k) for k in (
        "steps", "steps_per_s", "compute_ms", "loop_ms", "rms", "command_wall_s", "node_cpu")}
    out["lockstep_pcac"]["load_after"] = rounds[-1]["load_after"]
    out["in_process_pcac"] = {"steps": sim["steps"], "steps_per_s": engine,
                              "step_ms_median": sim["step_ms_median"],
                              "rms": sim["rms"], "rms_equal": sim["rms"] == pcac["rms"]}
    out["lockstep_lqg_im"] = {k: lqg.get(k) for k in (
        "steps", "steps_per_s", "compute_ms", "loop_ms", "command_wall_s")}
    out["lockstep_lqg_im"]["load_after"] = rounds[-1]["load_after"]

    # 2. ping-pong
    log(f"[2/3] Float64 ping-pong between two rclpy processes (load {load()})")
    out["pingpong"] = {m: pingpong(m, 5000) for m in ("waitset", "spin_once")}
    for m, pp in out["pingpong"].items():
        rate = pp["round_trips_per_s"]
        pp["ratio_pcac_graph"] = pcac["steps_per_s"] / rate
        pp["ratio_lqg_im_graph"] = lqg["steps_per_s"] / rate
    out["pingpong"]["load_after"] = load()

    # 3. real time
    if not args.skip_realtime:
        log(f"[3/3] wake-up latency of an idle SCHED_FIFO thread, 20 s (load {load()})")
        r = subprocess.run([PY, REPO / "bench" / "wakeup_latency.py", "--seconds", "20"],
                           cwd=REPO, capture_output=True, text=True, timeout=120)
        out["wakeup_latency"] = r.stdout.strip()
        out["realtime_ts0.01"] = {}
        for name, config in (("pcac", "pcac_ts0.05.yaml"), ("lqg_im", "lqg_im_ts0.05.yaml")):
            log(f"[3/3] real time {name}, T_s = 0.01 s, {rt_duration} s (load {load()})")
            rt = graph_run(config, tmp, "sample_interval=0.01", f"duration={rt_duration}",
                           "score_window=10", mode="realtime")
            ctrl = rt["stats"].get("pcac_controller") or rt["stats"].get("lqg_controller") or {}
            out["realtime_ts0.01"][name] = {
                "steps": rt["steps"], "deadline_misses": rt.get("deadline_misses"),
                "w_misses": rt.get("w_misses"), "late_ticks": rt.get("late_ticks"),
                "jitter_ms": rt.get("jitter_ms"), "compute_ms": rt.get("compute_ms"),
                "loop_ms": rt.get("loop_ms"), "rms": rt.get("rms"),
                "scheduling": rt["stats"].get("plant_sim", {}).get("scheduling"),
                "steal_ms": rt["stats"].get("plant_sim", {}).get("steal_ms"),
                "worst_ticks_ms": rt["stats"].get("plant_sim", {}).get("worst_ticks_ms"),
                "slowest_steps_ms": ctrl.get("slowest_steps"),
                "slowest_steps_cpu_ms": ctrl.get("slowest_steps_cpu_ms"),
                "controller_scheduling": ctrl.get("scheduling"), "load_after": load()}
    out["load_end"] = load()

    if args.json:
        print(json.dumps(out))
        return 0
    f = lambda v: "-" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))  # noqa
    ms = lambda d: "-" if not d else f"median {d['median']:.3f} / p99 {d['p99']:.3f} / max {d['max']:.1f}"  # noqa
    print(f"machine: {out['machine']}; load average (1/5/15 min) at start {out['load_start']}, "
          f"at end {out['load_end']}")
    print(f"\nlock-step, T_s = 0.05 s, {duration} s ({pcac['steps']:d} samples), "
          f"{len(rounds)} rounds of PCAC graph, engine, LQG+IM graph")
    for i, r in enumerate(rounds, 1):
        print(f"  round {i}: PCAC graph {r['pcac_graph']:6.0f}, engine {r['engine']:6.0f}, "
              f"LQG+IM graph {r['lqg_im_graph']:6.0f} steps/s; PCAC graph / engine "
              f"{r['pcac_graph_over_engine']:.2f}, LQG+IM graph / engine "
              f"{r['lqg_im_graph_over_engine']:.2f}, PCAC graph / LQG+IM graph "
              f"{r['pcac_graph_over_lqg_im_graph']:.2f} (same rms: {r['rms_equal']}; load after "
              f"{r['load_after']})")
    med = lambda key: float(np.median([r[key] for r in rounds]))  # noqa
    print(f"  median of the rounds: PCAC graph / engine {med('pcac_graph_over_engine'):.2f}, "
          f"LQG+IM graph / engine {med('lqg_im_graph_over_engine'):.2f}, PCAC graph / LQG+IM "
          f"graph {med('pcac_graph_over_lqg_im_graph'):.2f}")
    print(f"  last round, PCAC graph: compute {ms(pcac.get('compute_ms'))} ms; y->u loop "
          f"{ms(pcac.get('loop_ms'))} ms")
    for node, c in out["lockstep_pcac"]["node_cpu"].items():
        print(f"    {node:<22} {c['cpu_ms_per_sample']:.3f} ms CPU per sample "
              f"({100 * (c['user_share'] or 0):.0f} % user), peak RSS {c['max_rss_mib']} MiB")
    cpu = out["lockstep_pcac"]["node_cpu"].values()
    total = sum(c["cpu_ms_per_sample"] for c in cpu)
    user = sum(c["cpu_ms_per_sample"] * (c["user_share"] or 0) for c in cpu)
    if total and user:
        # upper bounds: the nodes never waiting for each other, all cores busy all the time
        cores, eng = os.cpu_count() or 1, rounds[-1]["engine"]
        print(f"    sum {total:.3f} ms CPU per sample: at most {cores * 1e3 / total:.0f} steps/s on "
              f"{cores} cores ({cores * 1e3 / total / eng:.2f}x the engine); its user part alone "
              f"({user:.3f} ms) at most {cores * 1e3 / user:.0f} ({cores * 1e3 / user / eng:.2f}x)")
    print(f"  last round, LQG+IM graph: compute {ms(lqg.get('compute_ms'))} ms")
    print("\nFloat64 ping-pong (bench/pingpong.py, 5000 round trips)")
    for m in ("waitset", "spin_once"):
        pp = out["pingpong"][m]
        print(f"  {m:10s} {pp['round_trips_per_s']:8.0f} round trips/s   PCAC graph / ping-pong "
              f"= {pp['ratio_pcac_graph']:.3f}   LQG+IM graph / ping-pong = "
              f"{pp['ratio_lqg_im_graph']:.3f}")
    if "realtime_ts0.01" in out:
        print(f"\nreal time, T_s = 0.01 s, {rt_duration} s")
        print(f"  machine floor (idle SCHED_FIFO thread, 1 ms sleeps): {out['wakeup_latency']}")
        for name, r in out["realtime_ts0.01"].items():
            print(f"  {name:7s} deadline misses {r['deadline_misses']} of {r['steps']}, "
                  f"w misses {r['w_misses']}, jitter {ms(r['jitter_ms'])} ms, compute "
                  f"{ms(r['compute_ms'])} ms, rms {f(r['rms'])}, {r['scheduling']}, VM steal "
                  f"{f(r['steal_ms'])} ms, latest ticks {r['worst_ticks_ms']} "
                  f"(load after {r['load_after']})")
            wall, cpu = r.get("slowest_steps_ms") or {}, r.get("slowest_steps_cpu_ms") or {}
            if wall:
                # a slow step with little CPU time was not running: preempted or VM stall
                print("          slowest controller steps, wall / CPU ms: " + ", ".join(
                    f"{k}: {v:.1f} / {cpu.get(k, float('nan')):.1f}" for k, v in wall.items()))
    print(f"\nbags and logs: {tmp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
