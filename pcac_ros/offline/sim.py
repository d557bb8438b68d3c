"""``pcac-ros sim``, ``bench`` and ``demo --in-process``: scenarios run in this process, no ROS.

The in-process engine (:mod:`pcac_ros.core.engine`) with the scenario's plant, disturbance,
sensor noise and controller; the same numbers as a lock-step ROS graph of the scenario.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from pcac_ros.base import EXIT_OK, EXIT_USAGE, CommandError, config_dir, format_value, load_params


# --- helpers -----------------------------------------------------------------------------------
def progress_bar(total: int, desc: str, enabled: bool):
    """A tqdm bar on stderr (or a no-op); returns ``(callback, close)``."""
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm
    bar = tqdm(total=total, desc=desc, unit="step", file=sys.stderr, leave=False,
               mininterval=0.2, disable=None)

    def update(done, _total):
        bar.n = done
        if done == _total or done % 200 == 0:
            bar.refresh()
    return update, bar.close


def summarize_controller(controller, result) -> dict:
    """Per-controller diagnostics for the JSON output."""
    out = {}
    ms = result.step_seconds * 1e3
    out["step_ms_median"] = float(np.median(ms)) if ms.size else float("nan")
    out["step_ms_p99"] = float(np.percentile(ms, 99)) if ms.size else float("nan")
    out.update(controller.diagnostics())          # the controller's own numbers
    return out


def sim_result(params: dict, config: str | None = None, progress: bool = False) -> dict:
    """Run a validated scenario in-process and return the JSON-able summary."""
    from pcac_ros.core.controller import ControllerDesignError
    from pcac_ros.core.engine import build_disturbance, build_noise, build_plant, simulate
    from pcac_ros.core.grid import SampleGrid
    from pcac_ros.core.registry import (
        CONTROLLERS,
        ExternalControllerError,
        build_controller,
        controller_label,
    )
    t0 = time.perf_counter()
    plant = build_plant(params)
    try:
        controller = build_controller(params)
    except ExternalControllerError as exc:
        raise CommandError(f"{config or 'scenario'}: {exc}", EXIT_USAGE) from None
    except ControllerDesignError as exc:
        raise CommandError(f"{params['controller']} design failed for {config or 'scenario'}: "
                           f"{exc}") from None
    # as the kind's node does before its run: first calls (compiled kernels) are not timed steps;
    # a failure costs only speed, as in the node
    try:
        CONTROLLERS[params["controller"]].warm_up_process()
    except Exception as exc:  # noqa: BLE001
        print(f"pcac-ros sim: warning: warm-up failed ({type(exc).__name__}: {exc}); the first "
              "steps include first calls", file=sys.stderr)
    cb, close = progress_bar(SampleGrid.from_params(params).steps,
                             controller_label(params), progress)
    t_run = time.perf_counter()
    try:
        result = simulate(plant, build_disturbance(params), controller, params["duration"],
                          params["score_window"], progress=cb, noise=build_noise(params))
    finally:
        close()
    wall = time.perf_counter() - t0
    run_wall = time.perf_counter() - t_run
    out = {
        "scenario": config, "controller": controller_label(params),
        "sample_interval": params["sample_interval"], "substeps": plant.N,
        "rms": result.rms, "rms_sampled": result.rms_sampled,
        "window": [result.t_end - params["score_window"], result.t_end],
        "steps": result.steps, "wall_s": wall,
        # the run alone (the disturbance, the loop, the score), as the graph's plant counts it
        "run_wall_s": run_wall, "steps_per_s": result.steps / run_wall if run_wall > 0 else None,
        "u_max_abs": float(np.max(np.abs(result.u_applied))) if result.steps else 0.0,
    }
    out.update(summarize_controller(controller, result))
    if hasattr(controller, "design"):
        from pcac_ros.core.linear_loop import spectral_radius
        rho = spectral_radius(plant, controller.design)
        out["spectral_radius"], out["stable"] = rho, bool(rho < 1.0)
    out["_result"] = result
    return out


def _json_ready(d: dict) -> dict:
    return {k: v for k, v in d.items() if not k.startswith("_")}


# --- subcommands -------------------------------------------------------------------------------
def cmd_sim(args) -> int:
    params = load_params(args.config, args.param)
    out = sim_result(params, args.config, progress=not args.json and sys.stderr.isatty())
    if args.json:
        print(json.dumps(_json_ready(out)))
    else:
        keys = ["controller", "sample_interval", "steps", "rms", "rms_sampled", "wall_s",
                "steps_per_s", "step_ms_median", "step_ms_p99", "qp_status", "spectral_radius"]
        for k in keys:
            if k in out:
                print(f"{k:16s} {format_value(out[k])}")
    return EXIT_OK


def cmd_bench(args) -> int:
    from pcac_ros.offline.bench import run_bench
    report = run_bench(duration=args.duration, sample_interval=args.sample_interval,
                       repeats=args.repeats, progress=not args.json)
    if args.json:
        print(json.dumps(report))
    else:
        for k, v in report.items():
            print(f"{k:34s} {format_value(v)}")
        med, p99 = report["step_over_daqp_median"], report["step_over_daqp_p99"]
        ok = med <= 2.5 and p99 <= 3.0
        runs = "" if report["repeats"] == 1 else ", median of the runs' own ratios"
        print(f"target: PCAC step median <= 2.5x and p99 <= 3x one cold DAQP solve of the same "
              f"run -> {'met' if ok else 'NOT met'} ({med:.2f}x, {p99:.2f}x{runs})")
        cpu_med, cpu_p99 = report["step_over_daqp_cpu_median"], report["step_over_daqp_cpu_p99"]
        print(f"in thread CPU time (without the machine's preemptions): "
              f"{cpu_med:.2f}x, {cpu_p99:.2f}x")
    return EXIT_OK


def demo_in_process() -> int:
    """Every paper scenario of config/ in-process, one RMS table."""
    from pcac_ros.core.scenario import load_scenario_file
    root = config_dir()
    rows = []
    for ts in ("0.05", "0.25", "5"):
        for kind in ("open_loop", "lqg", "lqg_im", "pcac"):
            path = root / f"{kind}_ts{ts}.yaml"
            params = load_scenario_file(path)
            print(f"running {path.name} ...", file=sys.stderr, flush=True)
            out = sim_result(params, str(path), progress=sys.stderr.isatty())
            rows.append(out)
    print(f"{'scenario':24s} {'T_s':>6s} {'RMS (intersample)':>18s} {'RMS (samples)':>14s} "
          f"{'wall s':>7s}")
    for r in rows:
        name = Path(r["scenario"]).stem
        print(f"{name:24s} {r['sample_interval']:6.2f} {r['rms']:18.6g} {r['rms_sampled']:14.6g} "
              f"{r['wall_s']:7.2f}")
    return EXIT_OK




def add_sim_parser(sub) -> None:
    p = sub.add_parser("sim", help="run a scenario in-process (no ROS)")
    p.add_argument("config", help="scenario file (ROS 2 params YAML), e.g. config/pcac_ts0.25.yaml")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="override a scenario parameter (repeatable)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_sim)



def add_bench_parser(sub) -> None:
    p = sub.add_parser(
        "bench", help="PCAC per-step compute time and engine speed",
        description="Times every PCAC step of the paper's scenario in this process (wall and "
                    "thread CPU, median and p99, by stage), then DAQP alone, cold, on 200 QPs "
                    "of the same run, as many solves as the run made steps, and prints the step "
                    "as a multiple of that floor: each run against its own floor, the median "
                    "over the runs (target: median <= 2.5x, p99 <= 3x).")
    p.add_argument("--sample-interval", type=float, default=0.05)
    p.add_argument("--duration", type=float, default=400.0)
    p.add_argument("--repeats", type=int, default=3,
                   help="independent runs, each followed by its floor; times: median/p99 over "
                        "all their steps; ratios: the median of the runs' own (default: 3)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)
