"""Benchmark: PCAC per-step compute time and in-process engine speed (issue: speed goals).

Measured with the paper's PCAC at ``T_s = 0.05`` over 400 s (8000 steps): the time of each
``make_step`` (RLS + VRF + realization + prediction + QP) as median/p99, the split by stage, and
the whole engine's steps per second including the plant's intersample integration.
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
    for _ in range(repeats):
        plant = build_plant(params)
        ctrl = PCAC(timing=True)
        cpu_ms.append(_count_cpu_time(ctrl))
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
    return report
