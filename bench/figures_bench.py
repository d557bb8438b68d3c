#!/usr/bin/env python3
"""Wall time of the paper's sweeps: the whole Fig. 3 and the whole Fig. 4.

Fig. 3: 600 alphas x 3 sample intervals x {LQG, LQG + internal model} = 3600 closed-loop runs of
400 s with intersample output (:func:`pcac_ros.core.linear_loop.simulate_linear`), plus the 6
alpha = 1 points and 3 open-loop references; target under 60 s on 2 cores.
Fig. 4: PCAC (:func:`pcac_ros.core.engine.simulate`) at 40 log-spaced T_s in [0.01, 5] plus the
stars 0.05 and 0.25 (42 runs of 400 s), the open-loop references and the LQG + IM stars;
target under 5 min on 2 cores.

Each figure is run through :func:`pcac_ros.offline.reproduce.reproduce` exactly as
``pcac-ros reproduce fig3`` / ``fig4`` does (sweeps, PNG, CSV, summary.md) into a temporary
directory; the time of each sweep and of the whole figure is printed with runs per second.

Usage::

    .venv/bin/python bench/figures_bench.py                 # both, all cores
    .venv/bin/python bench/figures_bench.py --only fig3     # Fig. 3 only
    .venv/bin/python bench/figures_bench.py --workers 1     # one process
    .venv/bin/python bench/figures_bench.py --json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time

TARGETS_S = {"fig3": 60.0, "fig4": 300.0}


def bench_figure(fig: str, workers, progress: bool) -> dict:
    from pcac_ros.offline.reproduce import Grids, reproduce
    with tempfile.TemporaryDirectory(prefix=f"pcac_bench_{fig}_") as out:
        t0 = time.perf_counter()
        data = reproduce([fig], out, Grids.full(), workers=workers, progress=progress)
        total = time.perf_counter() - t0
    main = "LQG sweep" if fig == "fig3" else "PCAC runs"
    sweep = next(s for s in data["sweeps"] if s["desc"] == main)
    runs = sum(s["runs"] for s in data["sweeps"])
    return {"figure": fig, "total_s": total, "target_s": TARGETS_S[fig],
            "within_target": total <= TARGETS_S[fig], "runs": runs,
            "runs_per_s": runs / total, "main_sweep": main, "main_sweep_runs": sweep["runs"],
            "main_sweep_s": sweep["wall_s"], "main_sweep_runs_per_s": sweep["runs"] / sweep["wall_s"],
            "sweeps": data["sweeps"], "where": data["where"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=("fig3", "fig4"))
    ap.add_argument("--workers", type=int, default=None, help="default: os.cpu_count()")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    reports = []
    for fig in ([args.only] if args.only else ["fig3", "fig4"]):
        reports.append(bench_figure(fig, args.workers, progress=not args.json))
    env = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "loadavg_before": load, "loadavg_after": os.getloadavg() if load else None}
    if args.json:
        print(json.dumps({"env": env, "figures": reports}))
        return 0
    print(f"machine: {env['machine']}; load average before {load}, after {env['loadavg_after']}")
    for r in reports:
        print(f"{r['figure']}: {r['total_s']:.1f} s total for {r['runs']} runs "
              f"({r['runs_per_s']:.1f} runs/s) on {r['where']}; target {r['target_s']:.0f} s: "
              f"{'met' if r['within_target'] else 'MISSED by %.1f s' % (r['total_s'] - r['target_s'])}")
        for s in r["sweeps"]:
            print(f"    {s['desc']:10s} {s['runs']:5d} runs  {s['wall_s']:7.1f} s  "
                  f"{s['runs'] / s['wall_s']:8.1f} runs/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
