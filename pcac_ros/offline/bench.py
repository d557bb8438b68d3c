"""Benchmark: PCAC per-step compute time and in-process engine speed (issue: speed goals).

Measured with the paper's PCAC at ``T_s = 0.05`` over 400 s (8000 steps): the time of each
``make_step`` (RLS + VRF + realization + prediction + QP) as median/p99, the split by stage, and
the whole engine's steps per second including the plant's intersample integration.

The solver floor is measured in the same run: :data:`FLOOR_QPS` QPs of the run, evenly spaced,
are kept, and after the run DAQP alone solves each of them cold (no warm start, the settings of
stage 1 of :mod:`pcac_ros.core.mpc`, the same ``H``, ``g`` and bounds). The step is reported as
a multiple of that floor, so that a reader compares it with the machine's speed at that moment
rather than with a number measured elsewhere.
"""
from __future__ import annotations

import os
import platform
import time

import numpy as np


def _count_cpu_time(ctrl) -> list:
    """Wrap ``ctrl.make_step`` so that the thread CPU time of every step lands in a list (ms)."""
    out: list[float] = []
    step = ctrl.make_step

    def timed(y):
        t0 = time.thread_time_ns()
        u = step(y)
        out.append((time.thread_time_ns() - t0) * 1e-6)
        return u
    ctrl.make_step = timed
    return out


#: QPs of each run that DAQP solves alone, cold, for the floor
FLOOR_QPS = 200


def _keep_qps(qp, steps: int, count: int) -> list:
    """Wrap ``qp.solve_lsq`` so that ``count`` evenly spaced QPs ``(M, b, u_k)`` are kept."""
    keep = set(np.linspace(0, steps - 1, min(count, steps)).round().astype(int).tolist())
    kept: list = []
    solve = qp.solve_lsq
    k = [0]

    def wrapped(M, b, u_k):
        if k[0] in keep:
            kept.append((M.copy(), b.copy(), np.array(u_k, float)))
        k[0] += 1
        return solve(M, b, u_k)
    qp.solve_lsq = wrapped
    return kept


def daqp_floor_ms(qp, problems: list) -> np.ndarray:
    """Wall time (ms) of one cold DAQP solve of each kept QP, as stage 1 would call it (a QP
    with non-finite data is skipped: stage 1 never sees it)."""
    import daqp

    from pcac_ros.core.mpc import DAQP_SETTINGS
    out = []
    for M, b, u_k in problems:
        try:
            H, g, lo, hi = qp.hessian_form(M, b, u_k)
        except ValueError:
            continue
        sense = np.zeros(lo.size, dtype=np.int32)
        t0 = time.perf_counter()
        daqp.solve(H, g, qp.constraint_rows, hi, lo, sense, **DAQP_SETTINGS)
        out.append((time.perf_counter() - t0) * 1e3)
    return np.asarray(out)


def run_bench(duration: float = 400.0, sample_interval: float = 0.05, repeats: int = 1,
              progress: bool = True) -> dict:
    from pcac_ros.core.engine import build_disturbance, build_plant, simulate
    from pcac_ros.core.grid import step_count
    from pcac_ros.core.pcac import PCAC
    from pcac_ros.core.scenario import validate
    params = validate({"controller": "pcac", "sample_interval": sample_interval,
                       "duration": duration, "score_window": min(100.0, duration)})
    steps_ms, stages, walls, steps = [], {"rls": [], "realization": [], "qp": []}, [], 0
    cpu_ms: list[list[float]] = []
    floor_ms: list[np.ndarray] = []
    starts: dict[str, int] = {}
    for _ in range(repeats):
        plant = build_plant(params)
        ctrl = PCAC(timing=True)
        cpu_ms.append(_count_cpu_time(ctrl))
        kept = _keep_qps(ctrl.qp, step_count(duration, sample_interval), FLOOR_QPS)
        step = ctrl.make_step

        def counted(y, step=step, ctrl=ctrl):
            u = step(y)
            start = ctrl.last_result.stats.get("start", "solvers")
            starts[start] = starts.get(start, 0) + 1
            return u
        ctrl.make_step = counted
        cb = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=step_count(duration, sample_interval), desc="pcac bench",
                       unit="step", leave=False)
            cb = lambda d, t: (bar.update(d - bar.n) if d % 200 == 0 or d == t else None)
        t0 = time.perf_counter()
        res = simulate(plant, build_disturbance(params), ctrl, duration, progress=cb)
        walls.append(time.perf_counter() - t0)
        if progress:
            bar.close()
        steps = res.steps
        steps_ms.append(res.step_seconds * 1e3)
        floor_ms.append(daqp_floor_ms(ctrl.qp, kept))
        for k, v in ctrl.stage_times.items():
            stages[k].append(np.asarray(v) * 1e3)
    ms = np.concatenate(steps_ms)
    report = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "sample_interval": sample_interval, "steps": steps, "repeats": repeats,
        "pcac_step_ms_median": float(np.median(ms)),
        "pcac_step_ms_p99": float(np.percentile(ms, 99)),
        "pcac_step_ms_p99_each_run": [round(float(np.percentile(m, 99)), 4) for m in steps_ms],
        "pcac_step_ms_max": float(np.max(ms)),
        # CPU time of the thread in each step: what the step itself costs, without the time the
        # (virtual) machine took the CPU away or ran something else; wall time is the target
        "pcac_step_cpu_ms_median": float(np.median(np.concatenate(cpu_ms))),
        "pcac_step_cpu_ms_p99": float(np.percentile(np.concatenate(cpu_ms), 99)),
        "engine_steps_per_s": steps / float(np.median(walls)),
        "engine_wall_s": float(np.median(walls)),
        "rms_last_run": float(res.rms),
    }
    for k, v in stages.items():
        v = np.concatenate(v)
        report[f"stage_{k}_ms_median"] = float(np.median(v))
        report[f"stage_{k}_ms_p99"] = float(np.percentile(v, 99))
    report["qp_status_last_run"] = dict(ctrl.status_counts)
    # "previous": the previous step's working set verified (no DAQP); "solvers": DAQP (and,
    # if needed, OSQP) supplied the working set
    report["qp_start_all_runs"] = starts
    floor = np.concatenate(floor_ms)
    report["daqp_alone_qps"] = int(floor.size)
    report["daqp_alone_ms_median"] = float(np.median(floor))
    report["daqp_alone_ms_p99"] = float(np.percentile(floor, 99))
    report["step_over_daqp_median"] = report["pcac_step_ms_median"] / report["daqp_alone_ms_median"]
    report["step_over_daqp_p99"] = report["pcac_step_ms_p99"] / report["daqp_alone_ms_p99"]
    return report
