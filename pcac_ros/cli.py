"""``pcac-ros``: command-line tool of pcac_ros.

Subcommands::

    pcac-ros sim CONFIG.yaml [--param NAME=VALUE ...] [--json]     in-process run of a scenario
    pcac-ros bench [--json]                                         PCAC compute-time benchmark
    pcac-ros run CONFIG.yaml [--mode lockstep|realtime] [--bag PATH] [--param ...] [--json]
                                                                    ROS 2 graph run, recorded
    pcac-ros score BAG.mcap [BAG ...] [--window S] [--json|--csv]   score recordings
    pcac-ros replay BAG.mcap [--config CONFIG.yaml] [--json]        re-run a controller on a bag
    pcac-ros reproduce fig3|fig4|fig5|fig6|fig3-pcac|all [--out DIR] [--workers N] [--quick]
    pcac-ros demo [--in-process]                                    the README's main job

Exit codes: 0 success, 1 run-time failure (a failed design, a node that died, a bad bag),
2 bad command line or scenario (the message names the parameter and its valid range),
130 interrupted (Ctrl-C).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .base import (EXIT_INTERRUPTED, EXIT_OK, CommandError,
                   config_dir, format_value, load_params)
from .graph.launcher import add_run_parser, demo_graph
from .offline.reproduce import add_reproduce_parser
from .offline.replay import add_replay_parser
from .offline.scoring import add_score_parser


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
    if getattr(controller, "name", "") == "pcac":
        out["qp_status"] = dict(controller.status_counts)
        out["osqp_status"] = dict(controller.osqp_status_counts)
        out["nonfinite_measurements"] = int(controller.nonfinite_measurements)
        out["forgetting_factor_final"] = float(controller.rls.lam)
    return out


def sim_result(params: dict, config: str | None = None, progress: bool = False) -> dict:
    """Run a validated scenario in-process and return the JSON-able summary."""
    from .core.engine import build_disturbance, build_noise, build_plant, simulate
    from .core.grid import SampleGrid
    from .core.registry import build_controller
    from .core.lqg import LQGDesignError
    from .core.registry import controller_label
    t0 = time.perf_counter()
    plant = build_plant(params)
    try:
        controller = build_controller(params)
    except LQGDesignError as exc:
        raise CommandError(f"LQG design failed for {config or 'scenario'}: {exc}") from None
    cb, close = progress_bar(SampleGrid.from_params(params).steps,
                             controller_label(params), progress)
    try:
        result = simulate(plant, build_disturbance(params), controller, params["duration"],
                          params["score_window"], progress=cb, noise=build_noise(params))
    finally:
        close()
    wall = time.perf_counter() - t0
    out = {
        "scenario": config, "controller": controller_label(params),
        "sample_interval": params["sample_interval"], "substeps": plant.N,
        "rms": result.rms, "rms_sampled": result.rms_sampled,
        "window": [result.t_end - params["score_window"], result.t_end],
        "steps": result.steps, "wall_s": wall,
        "u_max_abs": float(np.max(np.abs(result.u_applied))) if result.steps else 0.0,
    }
    out.update(summarize_controller(controller, result))
    if hasattr(controller, "design"):
        from .core.linear_loop import spectral_radius
        rho = spectral_radius(plant, controller.design)
        out["spectral_radius"], out["stable"] = rho, bool(rho < 1.0)
    out["_result"] = result
    return out


def _json_ready(d: dict) -> dict:
    return {k: v for k, v in d.items() if not k.startswith("_")}


def format_value(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


# --- subcommands -------------------------------------------------------------------------------
def cmd_sim(args) -> int:
    params = load_params(args.config, args.param)
    out = sim_result(params, args.config, progress=not args.json and sys.stderr.isatty())
    if args.json:
        print(json.dumps(_json_ready(out)))
    else:
        keys = ["controller", "sample_interval", "steps", "rms", "rms_sampled", "wall_s",
                "step_ms_median", "step_ms_p99", "qp_status", "spectral_radius"]
        for k in keys:
            if k in out:
                print(f"{k:16s} {format_value(out[k])}")
    return EXIT_OK


def cmd_bench(args) -> int:
    from .offline.bench import run_bench
    report = run_bench(duration=args.duration, sample_interval=args.sample_interval,
                       repeats=args.repeats, progress=not args.json)
    if args.json:
        print(json.dumps(report))
    else:
        for k, v in report.items():
            print(f"{k:28s} {format_value(v)}")
        p99 = report["pcac_step_ms_p99"]
        if args.sample_interval == 0.05 and args.duration == 400.0:
            print(f"target: PCAC step p99 < 1 ms (T_s = 0.05, 400 s, 2 cores) -> "
                  f"{'met' if p99 < 1.0 else 'NOT met'} ({p99:.3f} ms; machine noise moves it, "
                  f"see pcac_step_ms_p99_each_run)")
    return EXIT_OK


def cmd_demo(args) -> int:
    if args.in_process:
        return demo_in_process()
    return demo_graph(args)


def demo_in_process() -> int:
    """Every paper scenario of config/ in-process, one RMS table."""
    from .core.scenario import load_scenario_file
    root = config_dir()
    rows = []
    for ts in ("0.05", "0.25", "5"):
        for kind in ("open_loop", "lqg", "lqg_im", "pcac"):
            path = root / f"{kind}_ts{ts}.yaml"
            params = load_scenario_file(path)
            print(f"running {path.name} ...", file=sys.stderr, flush=True)
            out = sim_result(params, str(path), progress=sys.stderr.isatty())
            rows.append(out)
    print(f"{'scenario':24s} {'T_s':>6s} {'RMS (intersample)':>18s} {'RMS (samples)':>14s} {'wall s':>7s}")
    for r in rows:
        name = Path(r["scenario"]).stem
        print(f"{name:24s} {r['sample_interval']:6.2f} {r['rms']:18.6g} {r['rms_sampled']:14.6g} "
              f"{r['wall_s']:7.2f}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pcac-ros", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="exit codes: 0 ok, 1 run-time failure, 2 bad input, "
                                        "130 interrupted")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("sim", help="run a scenario in-process (no ROS)")
    p.add_argument("config", help="scenario file (ROS 2 params YAML), e.g. config/pcac_ts0.25.yaml")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="override a scenario parameter (repeatable)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("bench", help="PCAC per-step compute time and engine speed")
    p.add_argument("--sample-interval", type=float, default=0.05)
    p.add_argument("--duration", type=float, default=400.0)
    p.add_argument("--repeats", type=int, default=3,
                   help="independent runs; median/p99 over all their steps, and p99 of each run "
                        "(the spread shows the machine's noise) (default: 3)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("demo", help="the README's main job")
    p.add_argument("--in-process", action="store_true",
                   help="all paper scenarios in-process (no ROS), one RMS table")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_demo)

    for add_parser in (add_run_parser, add_score_parser, add_replay_parser,
                       add_reproduce_parser):
        add_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    from .diagnostics import dump_stacks_on_sigusr1
    dump_stacks_on_sigusr1()       # as the nodes do: one "where are you" across the graph
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CommandError as exc:
        print(f"pcac-ros {args.command}: error: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        print(f"pcac-ros {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
