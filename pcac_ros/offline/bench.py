"""Benchmark: PCAC per-step compute time and in-process engine speed (issue: speed goals).

Measured with the paper's PCAC at ``T_s = 0.05`` over 400 s (8000 steps), after the kind's process
warm-up as the PCAC node does it (the compiled kernels' first calls are not steps): the time of each
``make_step`` (RLS + VRF + realization + prediction + QP) as median/p99, the split by stage, and the
whole engine's steps per second including the plant's intersample integration.

The solver floor is measured in the same run: :data:`FLOOR_QPS` QPs of the run, evenly spaced,
are kept, and after the run DAQP alone solves them cold (no warm start, the settings of stage 1
of :mod:`pcac_ros.core.mpc`, the same ``H``, ``g`` and bounds), in passes over the kept QPs until
it has made as many solves as the run made steps. The step is reported as a multiple of that
floor, so that a reader compares it with the machine's speed at that moment rather than with a
number measured elsewhere. With ``repeats`` > 1 each run is compared with its own floor, measured
just after it, and the ratios are the median over the runs: a virtual machine's speed can move
by 1.7x within seconds, and step and floor times pooled over several runs may compare a fast
phase with a slow one (docs/performance.md, section 16). The pooled ratios are reported too.

The floor has as many samples as the step, over 200 distinct QPs: its p99 no longer rests on
two or three single solves (with 200 solves it was the second slowest, and one preemption moved
it by 60 %), though it is a p99 of 200 problems where the step's is one of 8000. Both are also
given in thread CPU time, which a preemption does not reach.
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


def finite_qps(qp, problems: list) -> list:
    """The kept QPs whose data stage 1 accepts (non-finite data never reaches DAQP)."""
    valid = []
    for problem in problems:
        try:
            qp.hessian_form(*problem)
        except ValueError:
            continue
        valid.append(problem)
    return valid


def daqp_floor_ms(qp, problems: list, solves: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Wall and thread CPU time (ms) of cold DAQP solves of ``problems``, as stage 1 calls it.

    ``problems``: kept QPs with finite data (:func:`finite_qps`; stage 1 never sees others).
    They are solved in passes, in order, until ``solves`` solves are made (default: one pass).
    Each QP's ``H`` is formed just before its solve, untimed, as stage 1 forms it just before
    DAQP, so that the solver meets its data in the cache state it meets in a step.
    """
    import daqp

    from pcac_ros.core.mpc import DAQP_SETTINGS
    total = len(problems) if solves is None else (solves if problems else 0)
    wall, cpu = np.empty(total), np.empty(total)
    for i in range(total):
        H, g, lo, hi = qp.hessian_form(*problems[i % len(problems)])
        sense = np.zeros(lo.size, dtype=np.int32)
        c0, t0 = time.thread_time_ns(), time.perf_counter()
        daqp.solve(H, g, qp.constraint_rows, hi, lo, sense, **DAQP_SETTINGS)
        wall[i], cpu[i] = (time.perf_counter() - t0) * 1e3, (time.thread_time_ns() - c0) * 1e-6
    return wall, cpu


def ratios_each_run(step_runs: list, floor_runs: list, q: float) -> list[float]:
    """The ``q``-th percentile of each run's step times over that of its own floor."""
    return [float(np.percentile(a, q) / np.percentile(f, q))
            for a, f in zip(step_runs, floor_runs, strict=True)]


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
    # as the PCAC node does before its run: the compiled kernels' first calls are not steps
    from pcac_ros.core.registry import CONTROLLERS
    CONTROLLERS["pcac"].warm_up_process()
    floor_ms: list[np.ndarray] = []
    floor_cpu_ms: list[np.ndarray] = []
    floor_qps: list[int] = []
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
        finite = finite_qps(ctrl.qp, kept)
        wall, cpu = daqp_floor_ms(ctrl.qp, finite, solves=res.steps)
        floor_qps.append(len(finite))
        floor_ms.append(wall)
        floor_cpu_ms.append(cpu)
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
    floor, floor_cpu = np.concatenate(floor_ms), np.concatenate(floor_cpu_ms)
    # each run against its own floor, measured just after it
    series = {"median": (steps_ms, floor_ms, 50), "p99": (steps_ms, floor_ms, 99),
              "cpu_median": (cpu_ms, floor_cpu_ms, 50), "cpu_p99": (cpu_ms, floor_cpu_ms, 99)}
    each_run = {key: ratios_each_run(*args) for key, args in series.items()}
    for key, ratios in each_run.items():
        report[f"step_over_daqp_{key}_each_run"] = [round(r, 3) for r in ratios]
    report["daqp_alone_qps_per_run"] = floor_qps
    report["daqp_alone_solves"] = int(floor.size)
    report["daqp_alone_ms_median"] = float(np.median(floor))
    report["daqp_alone_ms_p99"] = float(np.percentile(floor, 99))
    report["daqp_alone_cpu_ms_median"] = float(np.median(floor_cpu))
    report["daqp_alone_cpu_ms_p99"] = float(np.percentile(floor_cpu, 99))
    # the target's ratios: the median over the runs (cpu: in thread CPU time, which the VM's
    # preemptions do not move)
    for key, ratios in each_run.items():
        report[f"step_over_daqp_{key}"] = float(np.median(ratios))
    # pooled over the runs, for comparison: a speed change between runs moves it
    report["step_over_daqp_pooled_median"] = (report["pcac_step_ms_median"]
                                              / report["daqp_alone_ms_median"])
    report["step_over_daqp_pooled_p99"] = (report["pcac_step_ms_p99"]
                                           / report["daqp_alone_ms_p99"])
    return report
