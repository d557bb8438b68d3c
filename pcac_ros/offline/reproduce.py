"""``pcac-ros reproduce``: the paper's figures (and one beyond it) in one command.

``pcac-ros reproduce fig3|fig4|fig5|fig6|fig3-pcac|all [...] [--out DIR] [--workers N]
[--dask ADDRESS] [--quick]`` writes, per figure, ``<fig>.png`` (matplotlib Agg) and
``<fig>.csv`` (the plotted numbers, floats in ``repr`` form so they read back bit for bit), and
``summary.md`` with the key numbers and, for each of the paper's claims, the criterion, the
numbers behind it and HOLDS / DOES NOT HOLD. docs/reproduction.md describes the figures,
grids and criteria.

Sweeps run as independent tasks (pure functions of their parameters) on local processes
(:class:`concurrent.futures.ProcessPoolExecutor`, ``--workers``, default ``os.cpu_count()``) or
on an existing Dask cluster (``--dask ADDRESS``); the numbers do not depend on where a task ran.

Exit codes: 0 figures written (whatever the claims' verdicts); 1 a run-time failure (e.g. Dask
not installed or its scheduler unreachable); 2 bad command line.
"""
from __future__ import annotations

import csv
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

FIGURES = ("fig3", "fig4", "fig5", "fig6", "fig3-pcac")
PAPER_TS = (0.05, 0.25, 5.0)
#: largest sample interval that avoids aliasing the 1 Hz mode (two samples per period)
NYQUIST_TS = 0.5

# --- the claims' criteria (docs/reproduction.md); fixed here, never tuned to the data -------
SUPPRESS_FRACTION = 0.10      # "suppresses" / "rejects well": RMS < 10 % of the open-loop RMS
NEAR_ALPHA = 0.05             # "near alpha = 1": |alpha - 1| <= 0.05
NEAR_CIRCLE = 0.05            # "near the unit circle": | 1 - |p| | < 0.05
NEAR_ANGLE = 0.10             # "at angle ~ w_p T_s": |angle - w_p T_s| < 0.1 rad
NEAR_ZERO = 0.10              # "a zero near it": |z - p| < 0.1


class ReproduceError(RuntimeError):
    """A run-time failure of ``pcac-ros reproduce`` (reported as one line, exit 1)."""


# --- grids ---------------------------------------------------------------------------------
def _round_sig(values, digits: int = 4) -> np.ndarray:
    return np.array([float(f"{v:.{digits}g}") for v in values])


@dataclass(frozen=True)
class Grids:
    """Everything a reproduction sweeps over. ``full()`` is the paper's, ``quick()`` coarse."""

    fig3_alphas: tuple
    fig3_ts: tuple = PAPER_TS
    fig4_ts: tuple = ()
    star_ts: tuple = PAPER_TS          # Fig. 4 stars (PCAC and LQG + internal model)
    fig5_ts: tuple = PAPER_TS
    fig6_ts: float = 0.25
    pcac_alphas: tuple = ()            # fig3-pcac
    pcac_alpha_ts: tuple = PAPER_TS
    duration: float = 400.0
    score_window: float = 100.0
    name: str = "custom"

    @staticmethod
    def full() -> "Grids":
        return Grids(
            fig3_alphas=tuple(np.round(np.linspace(0.5, 1.5, 600), 12)),
            fig4_ts=tuple(_round_sig(np.geomspace(0.01, 5.0, 40))),
            pcac_alphas=tuple(np.round(np.linspace(0.5, 1.5, 41), 12)),
            pcac_alpha_ts=PAPER_TS, name="full")

    @staticmethod
    def quick() -> "Grids":
        return Grids(
            fig3_alphas=tuple(np.round(np.linspace(0.5, 1.5, 61), 12)),
            fig4_ts=tuple(_round_sig(np.geomspace(0.05, 5.0, 8))),
            pcac_alphas=tuple(np.round(np.linspace(0.5, 1.5, 11), 12)),
            pcac_alpha_ts=(0.25,), name="quick")

    def pcac_ts_grid(self) -> list:
        """Fig. 4 sample intervals: the sweep grid plus the star intervals, sorted."""
        return sorted(set(map(float, self.fig4_ts)) | set(map(float, self.star_ts)))


def base_params(grids: Grids, **overrides) -> dict:
    """Validated scenario parameters shared by every run (paper defaults + the grid's run
    length and score window)."""
    from pcac_ros.core.scenario import validate
    return validate({"duration": float(grids.duration),
                     "score_window": float(grids.score_window), **overrides})


# --- tasks (module level: picklable for processes and Dask) ---------------------------------
def _zero_controller():
    """``u = 0`` in the state-space form :func:`simulate_linear` takes (open loop)."""
    z = np.zeros((1, 1))
    return SimpleNamespace(Ac=z, Bc=z, Cc=z)


def open_loop_point(task: dict) -> dict:
    """Open-loop RMS for one scenario (exact linear recursion, no controller)."""
    from pcac_ros.core import engine, linear_loop
    from pcac_ros.core.scenario import validate
    params = validate({**task["params"], "controller": "open_loop"})
    plant = engine.build_plant(params)
    r, rs, _, y_fine = linear_loop.simulate_linear(plant, engine.build_disturbance(params),
                                                   _zero_controller(), params["duration"],
                                                   params["score_window"])
    return {"sample_interval": params["sample_interval"],
            "natural_frequency": params["natural_frequency"], "rms": r, "rms_sampled": rs,
            "max_abs_y": float(np.max(np.abs(y_fine)))}


def lqg_chunk(task: dict) -> list:
    """LQG (``internal_model`` False/True) at one ``T_s`` for a list of ``alphas``.

    Per alpha: ``status`` = ``stable`` | ``unstable`` (closed-loop spectral radius >= 1) |
    ``design_failed`` (:class:`LQGDesignError`); RMS from :func:`simulate_linear`.
    """
    from pcac_ros.core import engine, linear_loop
    from pcac_ros.core.lqg import LQGDesignError, design_for_paper_plant
    from pcac_ros.core.scenario import validate
    im = bool(task["internal_model"])
    params = validate({**task["params"], "controller": "lqg", "internal_model": im})
    Ts = params["sample_interval"]
    plant = engine.build_plant(params)
    dist = engine.build_disturbance(params)
    out = []
    for alpha in task["alphas"]:
        rec = {"sample_interval": Ts, "controller": "lqg_im" if im else "lqg",
               "alpha": float(alpha), "status": "", "spectral_radius": math.nan,
               "rms": math.nan, "rms_sampled": math.nan, "error": ""}
        try:
            design = design_for_paper_plant(
                params["natural_frequency"], params["damping_ratio"], Ts, internal_model=im,
                model_frequency_factor=float(alpha), control_weight=params["control_weight"],
                measurement_noise=params["measurement_noise"],
                internal_model_noise=params["internal_model_noise"])
        except LQGDesignError as exc:
            rec.update(status="design_failed", error=str(exc).splitlines()[0][:200])
            out.append(rec)
            continue
        rho = linear_loop.spectral_radius(plant, design)
        r, rs, _, _ = linear_loop.simulate_linear(plant, dist, design, params["duration"],
                                                  params["score_window"])
        rec.update(status="stable" if rho < 1.0 else "unstable", spectral_radius=rho,
                   rms=r, rms_sampled=rs)
        out.append(rec)
    return out


def identified_model(controller) -> dict:
    """Poles and zeros of the ARX model PCAC holds now (p = m = 1).

    Poles: ``eig(A_hat)`` = roots of ``z^n + F_1 z^{n-1} + .. + F_n``; zeros: the transmission
    zeros of ``(A_hat, B_hat, C_hat)`` = roots of ``G_1 z^{n-1} + .. + G_n``.
    """
    F, G = controller.rls.coefficients()
    A, _, _ = controller.model()
    return {"F": F[:, 0, 0].copy(), "G": G[:, 0, 0].copy(),
            "poles": np.linalg.eigvals(A), "zeros": np.roots(G[:, 0, 0])}


def pcac_point(task: dict) -> dict:
    """One PCAC run (engine.simulate); with ``series`` the time series, with ``model`` the
    identified model at the end of the run."""
    from pcac_ros.core import engine
    from pcac_ros.core.scenario import validate
    params = validate({**task["params"], "controller": "pcac"})
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):          # a diverging run is recorded (finite = False)
        result = engine.run_scenario(params)
    wall = time.perf_counter() - t0
    ctrl = result.info.pop("controller_object")
    y_abs = np.abs(result.y_fine[:, 0])
    applied = result.u_applied[:, 0]
    moves = np.diff(np.concatenate([[0.0], applied]))
    bound_tol = 1 - 1e-9
    out = {
        "sample_interval": params["sample_interval"],
        "natural_frequency": params["natural_frequency"],
        "disturbance_frequency": params["frequency"],
        "rms": result.rms, "rms_sampled": result.rms_sampled,
        "max_abs_y": float(np.max(y_abs)) if np.all(np.isfinite(y_abs)) else math.inf,
        "finite": bool(np.all(np.isfinite(y_abs)) and np.all(np.isfinite(applied))),
        "u_max_abs": float(np.max(np.abs(applied))) if np.all(np.isfinite(applied)) else math.nan,
        "u_at_bound_share": float(np.mean(np.abs(applied) >= params["u_max"] * bound_tol)),
        "du_at_bound_share": float(np.mean(np.abs(moves) >= params["du_max"] * bound_tol)),
        "steps": result.steps, "substeps": result.substeps,
        "qp_status": dict(ctrl.status_counts),
        "nonfinite_measurements": int(ctrl.nonfinite_measurements), "wall_s": wall,
    }
    if task.get("series"):
        out["series"] = {"t_fine": result.t_fine, "y_fine": result.y_fine[:, 0].copy(),
                         "t": result.t, "y": result.y[:, 0].copy(),
                         "u": result.u_applied[:, 0].copy()}
    if task.get("model"):
        out["model"] = identified_model(ctrl)
    return out


def _pcac_cost(params: dict) -> float:
    """Rough relative cost of a PCAC run (for scheduling the expensive ones first)."""
    from pcac_ros.core.engine import step_count
    from pcac_ros.core.plant import substeps_for
    Ts = params["sample_interval"]
    return step_count(params["duration"], Ts) * (1.5 + 0.02 * substeps_for(Ts, params["substeps"]))


# --- running tasks: local processes or Dask -----------------------------------------------
def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="run", file=sys.stderr, leave=False,
                mininterval=0.3, disable=None if enabled else True, dynamic_ncols=True)


class Runner:
    """Maps a task function over a list of tasks and returns the results in task order.

    ``workers=1`` runs in this process; otherwise a pool of ``workers`` processes
    (default ``os.cpu_count()``); ``dask`` (a scheduler address or a ``distributed.Client``)
    sends the tasks to a Dask cluster instead. Tasks are submitted most expensive first.
    """

    def __init__(self, workers: int | None = None, dask=None, progress: bool = True):
        self.workers = int(workers) if workers else (os.cpu_count() or 1)
        self.progress = progress
        self.client = None
        self._own_client = False
        self.sweeps: list[dict] = []            # per sweep: desc, tasks, runs, wall_s
        if dask is not None:
            try:
                import distributed
            except ImportError:
                raise ReproduceError("--dask needs dask.distributed, which is not installed: "
                                     "pip install 'dask[distributed]' (or pip install -e "
                                     "'.[dask]')") from None
            if isinstance(dask, distributed.Client):
                self.client = dask
            else:
                try:
                    self.client = distributed.Client(dask, timeout=20)
                except (OSError, TimeoutError, ValueError) as exc:
                    raise ReproduceError(f"cannot connect to the Dask scheduler at {dask}: "
                                         f"{exc}") from None
                self._own_client = True

    @property
    def where(self) -> str:
        if self.client is not None:
            n = len(self.client.scheduler_info().get("workers", {}))
            return f"Dask cluster {self.client.scheduler.address} ({n} workers)"
        return "this process" if self.workers == 1 else f"{self.workers} local processes"

    def map(self, fn, tasks: list, desc: str, costs=None, runs=None) -> list:
        """``[fn(t) for t in tasks]``, in parallel. ``runs[i]``: simulations in task i (for
        the progress bar and the runs/s figure); ``costs[i]``: scheduling priority."""
        n = len(tasks)
        runs = list(runs) if runs is not None else [1] * n
        costs = list(costs) if costs is not None else [0.0] * n
        order = sorted(range(n), key=lambda i: -costs[i])
        results = [None] * n
        t0 = time.perf_counter()
        bar = _progress(sum(runs), desc, self.progress)
        try:
            if self.client is not None:
                from distributed import as_completed
                futures = {}
                for i in order:
                    f = self.client.submit(fn, tasks[i], pure=False, priority=costs[i])
                    futures[f] = i
                for f in as_completed(list(futures)):
                    i = futures[f]
                    results[i] = f.result()
                    bar.update(runs[i])
            elif self.workers == 1 or n <= 1:
                for i in order:
                    results[i] = fn(tasks[i])
                    bar.update(runs[i])
            else:
                from concurrent.futures import as_completed
                with _pool(min(self.workers, n)) as pool:
                    futures = {pool.submit(fn, tasks[i]): i for i in order}
                    for f in as_completed(futures):
                        i = futures[f]
                        results[i] = f.result()
                        bar.update(runs[i])
        finally:
            bar.close()
        wall = time.perf_counter() - t0
        self.sweeps.append({"desc": desc, "tasks": n, "runs": sum(runs), "wall_s": wall})
        if self.progress:
            print(f"pcac-ros reproduce: {desc}: {sum(runs)} runs in {wall:.1f} s "
                  f"({sum(runs) / wall if wall > 0 else float('inf'):.1f} runs/s) on "
                  f"{self.where}", file=sys.stderr, flush=True)
        return results

    def close(self):
        if self._own_client and self.client is not None:
            self.client.close()


class _pool:
    """A ProcessPoolExecutor on the forkserver context (safe with threads in the parent:
    tqdm, Dask) whose workers run single-threaded BLAS (unless the user set
    OPENBLAS_NUM_THREADS / OMP_NUM_THREADS): each worker is one of the N parallel runs."""

    def __init__(self, workers: int):
        self.workers = workers

    def __enter__(self):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["pcac_ros.offline.reproduce"])
        saved = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
        for k, v in saved.items():
            if v is None:
                os.environ[k] = "1"
        try:
            self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
            # start the workers now, while the environment holds the thread limits
            list(self.pool.map(_noop, range(self.workers)))
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
        return self.pool

    def __exit__(self, *exc):
        self.pool.shutdown(wait=True, cancel_futures=True)


def _noop(x):
    return x


# --- sweeps --------------------------------------------------------------------------------
def sweep_open_loop(runner: Runner, grids: Grids, points: list[tuple]) -> dict:
    """Open-loop RMS for ``points`` = [(T_s, natural_frequency)]; keyed by the point."""
    points = sorted(set(points))
    base = base_params(grids)
    shared = {k: v for k, v in _shared(base).items() if k != "frequency"}
    tasks = [{"params": {**shared, "sample_interval": ts, "natural_frequency": wn}}
             for ts, wn in points]
    res = runner.map(open_loop_point, tasks, "open loop", runs=None)
    return {p: r for p, r in zip(points, res)}


def _shared(params: dict) -> dict:
    """The scenario parameters a task needs (plain, picklable)."""
    from pcac_ros.core.scenario import PARAMETERS
    return {k: v for k, v in params.items() if k in PARAMETERS and v is not None
            and k not in ("bag_path",)}


def sweep_lqg(runner: Runner, grids: Grids, sample_intervals, alphas, chunk: int = 25) -> list:
    """LQG and LQG + internal model over ``alphas`` at each ``T_s``, plus ``alpha = 1``
    exactly (records with ``grid = 'alpha1'``). Returns one record per (T_s, design, alpha)."""
    base = _shared(base_params(grids))
    tasks, runs, costs = [], [], []
    alphas = [float(a) for a in alphas]
    for ts in sample_intervals:
        for im in (False, True):
            for i in range(0, len(alphas), chunk):
                part = alphas[i:i + chunk]
                tasks.append({"params": {**base, "sample_interval": float(ts)},
                              "internal_model": im, "alphas": part, "grid": "sweep"})
                runs.append(len(part))
                costs.append(len(part) * (1 + 1 / float(ts)))
            tasks.append({"params": {**base, "sample_interval": float(ts)},
                          "internal_model": im, "alphas": [1.0], "grid": "alpha1"})
            runs.append(1)
            costs.append(0.0)
    res = runner.map(lqg_chunk, tasks, "LQG sweep", costs=costs, runs=runs)
    out = []
    for task, recs in zip(tasks, res):
        for r in recs:
            out.append({**r, "grid": task["grid"]})
    return out


def pcac_tasks_for(figures, grids: Grids) -> dict:
    """The PCAC runs the requested figures need, deduplicated: key (T_s, w_n) -> task."""
    base = {k: v for k, v in _shared(base_params(grids)).items() if k != "frequency"}
    wn0 = base["natural_frequency"]
    tasks: dict = {}

    def need(ts, wn=wn0, series=False, model=False):
        key = (float(ts), float(wn))
        t = tasks.setdefault(key, {"params": {**base, "sample_interval": float(ts),
                                              "natural_frequency": float(wn)},
                                   "series": False, "model": False})
        t["series"] |= series
        t["model"] |= model
    if "fig4" in figures:
        for ts in grids.pcac_ts_grid():
            need(ts)
    if "fig5" in figures:
        for ts in grids.fig5_ts:
            need(ts, series=True)
    if "fig6" in figures:
        need(grids.fig6_ts, model=True)
    if "fig3-pcac" in figures:
        for ts in grids.pcac_alpha_ts:
            for a in grids.pcac_alphas:
                need(ts, wn0 / float(a))
    return tasks


def sweep_pcac(runner: Runner, tasks: dict) -> dict:
    keys = list(tasks)
    from pcac_ros.core.scenario import validate
    costs = [_pcac_cost(validate(tasks[k]["params"])) for k in keys]
    res = runner.map(pcac_point, [tasks[k] for k in keys], "PCAC runs", costs=costs)
    return dict(zip(keys, res))


# --- CSV -----------------------------------------------------------------------------------
def _csv_value(v):
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return "" if v is None else str(v)


def write_csv(path: Path, columns: list[str], rows: list[dict]) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([_csv_value(r.get(c)) for c in columns])
    return path


def read_csv(path) -> list[dict]:
    """Rows of a CSV written by :func:`write_csv`, numbers as float where they parse."""
    out = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            conv = {}
            for k, v in row.items():
                try:
                    conv[k] = float(v)
                except ValueError:
                    conv[k] = v
            out.append(conv)
    return out


# --- figures -------------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


FIG3_COLUMNS = ["sample_interval", "controller", "alpha", "grid", "status", "spectral_radius",
                "rms", "rms_sampled", "rms_open_loop"]


def figure3(out: Path, lqg: list, open_loop: dict, wn0: float, sample_intervals,
            name: str = "fig3", pcac: list | None = None, csv_name: str | None = None) -> dict:
    """Fig. 3 (and the panels of fig3-pcac): RMS vs alpha, LQG with and without the internal
    model, unstable closed loops and failed designs marked, open loop for reference."""
    plt = _plt()
    sample_intervals = list(sample_intervals)
    fig, axes = plt.subplots(1, len(sample_intervals), figsize=(5.2 * len(sample_intervals), 4.4),
                             squeeze=False)
    rows = []
    for ax, ts in zip(axes[0], sample_intervals):
        ol = open_loop[(float(ts), wn0)]["rms"]
        rows.append({"sample_interval": ts, "controller": "open_loop", "grid": "reference",
                     "status": "stable", "rms": ol, "rms_open_loop": ol})
        tops = []
        for ctrl, color, label in (("lqg", "tab:blue", "LQG"),
                                   ("lqg_im", "tab:red", "LQG + internal model")):
            recs = sorted((r for r in lqg if r["sample_interval"] == ts and r["controller"] == ctrl
                           and r["grid"] == "sweep"), key=lambda r: r["alpha"])
            a = np.array([r["alpha"] for r in recs])
            y = np.array([r["rms"] if r["status"] == "stable" else np.nan for r in recs])
            ax.semilogy(a, y, color=color, lw=1.2, label=label)
            uns = a[[r["status"] == "unstable" for r in recs]]
            bad = a[[r["status"] == "design_failed" for r in recs]]
            tops.append((uns, bad, color, label))
            for r in lqg:
                if r["sample_interval"] == ts and r["controller"] == ctrl:
                    rows.append({**r, "rms_open_loop": ol})
        if pcac is not None:
            recs = sorted((r for r in pcac if r["sample_interval"] == ts), key=lambda r: r["alpha"])
            if recs:
                ax.semilogy([r["alpha"] for r in recs], [r["rms"] for r in recs], "k-o", ms=3,
                            lw=1.2, label="PCAC (true plant w_n = 2 pi / alpha)")
        ax.axhline(ol, color="0.5", ls="--", lw=1, label="open loop")
        ylo, yhi = ax.get_ylim()
        for j, (uns, bad, color, label) in enumerate(tops):
            yk = yhi * (0.75 ** j)
            if uns.size:
                ax.plot(uns, np.full(uns.size, yk), "x", color=color, ms=3,
                        label=f"{label}: unstable closed loop")
            if bad.size:
                ax.plot(bad, np.full(bad.size, yk * 0.6), "v", color=color, ms=4,
                        label=f"{label}: design failed")
        ax.set_ylim(ylo, yhi * 1.5)
        ax.axvline(1.0, color="0.8", lw=0.8, zorder=0)
        ax.set_xlabel("alpha (model peak frequency / true peak frequency)")
        ax.set_ylabel("RMS position, last 100 s (intersample)")
        ax.set_title(f"T_s = {ts:g} s/step")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6.5, loc="best", framealpha=0.6)
    title = "Fig. 3: LQG with and without internal model vs modal-frequency error" \
        if pcac is None else "fig3-pcac: PCAC vs true-plant frequency error, LQG overlaid"
    fig.suptitle(title)
    fig.tight_layout()
    png = out / f"{name}.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    csv_path = out / f"{csv_name or name}.csv"
    write_csv(csv_path, FIG3_COLUMNS, rows)
    return {"png": png, "csv": csv_path}


FIG4_COLUMNS = ["controller", "sample_interval", "star", "finite", "rms", "rms_sampled",
                "rms_open_loop", "max_abs_y", "u_max_abs", "u_at_bound_share",
                "du_at_bound_share", "steps", "substeps", "qp_exact", "qp_active_set", "qp_osqp",
                "qp_fallback"]
QP_STATUSES = ("exact", "active_set", "osqp", "fallback")


def _qp_split(st: dict) -> dict:
    """Steps per QP outcome (pcac_ros.core.mpc: exact, active_set, osqp, fallback)."""
    out = {f"qp_{k}": int(st.get(k, 0)) for k in QP_STATUSES}
    out["qp_fallback"] += int(sum(st.values())) - sum(out.values())
    return out


def figure4(out: Path, grids: Grids, pcac: dict, open_loop: dict, lqg_stars: list,
            wn0: float) -> dict:
    plt = _plt()
    ts_grid = grids.pcac_ts_grid()
    rows = []
    for ts in ts_grid:
        r = pcac[(ts, wn0)]
        rows.append({**_qp_split(r["qp_status"]), "controller": "pcac", "sample_interval": ts, "star": ts in grids.star_ts,
                     **{k: r[k] for k in ("finite", "rms", "rms_sampled", "max_abs_y", "u_max_abs",
                                          "u_at_bound_share", "du_at_bound_share", "steps",
                                          "substeps")},
                     "rms_open_loop": open_loop[(ts, wn0)]["rms"]})
    for r in lqg_stars:
        rows.append({"controller": "lqg_im", "sample_interval": r["sample_interval"], "star": True,
                     "rms": r["rms"], "rms_sampled": r["rms_sampled"],
                     "rms_open_loop": open_loop[(r["sample_interval"], wn0)]["rms"]})
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    p = [r for r in rows if r["controller"] == "pcac"]
    ax.loglog([r["sample_interval"] for r in p], [r["rms"] for r in p], "k-", lw=1.2,
              label="PCAC (no prior model)")
    ax.loglog([r["sample_interval"] for r in p], [r["rms_open_loop"] for r in p], "--",
              color="0.5", lw=1, label="open loop")
    st = [r for r in p if r["star"]]
    ax.loglog([r["sample_interval"] for r in st], [r["rms"] for r in st], "k*", ms=12,
              label="PCAC at the Fig. 3 sample intervals")
    lq = [r for r in rows if r["controller"] == "lqg_im"]
    ax.loglog([r["sample_interval"] for r in lq], [r["rms"] for r in lq], "r*", ms=12,
              label="LQG + internal model (alpha = 1)")
    bad = [r["sample_interval"] for r in p if not (r["finite"] and math.isfinite(r["rms"]))]
    if bad:
        ax.plot(bad, np.full(len(bad), ax.get_ylim()[1]), "rx", ms=9, mew=2, clip_on=False,
                label="PCAC run diverged (non-finite)")
    ax.axvline(NYQUIST_TS, color="tab:blue", lw=1, label="T_s = 0.5 s (no aliasing below)")
    ticks = [t for t in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5)
             if ts_grid[0] * 0.99 <= t <= ts_grid[-1] * 1.01]
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:g}" for t in ticks])
    ax.minorticks_off()
    ax.set_xlabel("sample interval T_s [s/step]")
    ax.set_ylabel("RMS position, last 100 s (intersample)")
    ax.set_title("Fig. 4: PCAC RMS vs sample interval")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    png = out / "fig4.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    write_csv(out / "fig4.csv", FIG4_COLUMNS, rows)
    return {"png": png, "csv": out / "fig4.csv", "rows": rows}


def figure5(out: Path, grids: Grids, pcac: dict, wn0: float) -> dict:
    plt = _plt()
    tss = list(grids.fig5_ts)
    fig, axes = plt.subplots(len(tss), 2, figsize=(12, 2.6 * len(tss)), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 2]})
    rows = []
    for (ax, az), ts in zip(axes, tss):
        s = pcac[(float(ts), wn0)]["series"]
        t_end = float(s["t_fine"][-1])
        for a, lo in ((ax, -np.inf), (az, t_end - grids.score_window)):
            mf, ms = s["t_fine"] >= lo - 1e-9, s["t"] >= lo - 1e-9
            a.plot(s["t_fine"][mf], s["y_fine"][mf], "-", color="tab:blue", lw=0.6,
                   label="y(t), intersample")
            a.plot(s["t"][ms], s["y"][ms], ".", color="k", ms=2 if ts < 1 else 5,
                   label="samples y_k")
            a.grid(True, alpha=0.3)
        ax.set_title(f"T_s = {ts:g} s/step (PCAC), whole run", fontsize=10)
        az.set_title(f"T_s = {ts:g} s/step, score window (last {grids.score_window:g} s)",
                     fontsize=10)
        ax.set_ylabel("position")
        ax.legend(fontsize=7, loc="upper right")
        rows += [{"sample_interval": ts, "kind": "intersample", "t": t, "y": y}
                 for t, y in zip(s["t_fine"].tolist(), s["y_fine"].tolist())]
        rows += [{"sample_interval": ts, "kind": "sample", "t": t, "y": y}
                 for t, y in zip(s["t"].tolist(), s["y"].tolist())]
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.suptitle("Fig. 5: position vs time under PCAC")
    fig.tight_layout()
    png = out / "fig5.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    write_csv(out / "fig5.csv", ["sample_interval", "kind", "t", "y"], rows)
    return {"png": png, "csv": out / "fig5.csv"}


def figure6(out: Path, grids: Grids, pcac: dict, wn0: float, wp: float) -> dict:
    plt = _plt()
    ts = float(grids.fig6_ts)
    model = pcac[(ts, wn0)]["model"]
    poles, zeros = model["poles"], model["zeros"]
    angle = wp * ts
    rows = [{"kind": kind, "real": float(np.real(z)), "imag": float(np.imag(z)),
             "modulus": float(abs(z)), "angle": float(np.angle(z))}
            for kind, zs in (("pole", poles), ("zero", zeros)) for z in zs]
    rows.append({"kind": "disturbance", "real": math.cos(angle), "imag": math.sin(angle),
                 "modulus": 1.0, "angle": angle})
    fig, ax = plt.subplots(figsize=(5.8, 5.8))
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="0.6", lw=1)
    ax.plot(np.real(poles), np.imag(poles), "x", color="tab:blue", ms=8, mew=1.5, label="poles")
    ax.plot(np.real(zeros), np.imag(zeros), "o", mfc="none", color="tab:red", ms=8, mew=1.5,
            label="zeros")
    ax.plot([0, 1.15 * math.cos(angle)], [0, 1.15 * math.sin(angle)], ":", color="tab:green")
    ax.plot([math.cos(angle)], [math.sin(angle)], "*", color="tab:green", ms=12,
            label=f"disturbance: angle w_p T_s = {angle:.4f} rad")
    lim = max(1.3, float(np.max(np.abs(np.concatenate([poles, zeros])))) * 1.05)
    lim = min(lim, 3.0)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.85", lw=0.8, zorder=0)
    ax.axvline(0, color="0.85", lw=0.8, zorder=0)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title(f"Fig. 6: model identified by PCAC, T_s = {ts:g} s (end of run)", fontsize=10)
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    png = out / "fig6.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    write_csv(out / "fig6.csv", ["kind", "real", "imag", "modulus", "angle"], rows)
    return {"png": png, "csv": out / "fig6.csv"}


FIG3P_COLUMNS = ["sample_interval", "alpha", "natural_frequency", "disturbance_frequency",
                 "finite", "rms", "rms_sampled", "rms_open_loop", "max_abs_y", "u_max_abs",
                 "u_at_bound_share", "du_at_bound_share", "steps"]


# --- claims --------------------------------------------------------------------------------
@dataclass
class Claim:
    number: int
    text: str
    criterion: str
    verdict: str = "NOT EVALUATED"
    numbers: list = field(default_factory=list)      # lines of evidence

    @property
    def holds(self):
        return {"HOLDS": True, "DOES NOT HOLD": False}.get(self.verdict)


CLAIM_TEXT = {
    1: ("With alpha = 1 the internal model improves LQG at T_s = 0.05 and 0.25 s.",
        "At alpha = 1 exactly, both closed loops stable and RMS(LQG + IM) < RMS(LQG), at "
        "T_s = 0.05 and at T_s = 0.25."),
    2: ("The improvement is largest near alpha = 1.",
        f"At T_s = 0.05 and 0.25, the improvement ratio RMS(LQG) / RMS(LQG + IM), over the "
        f"alphas where both closed loops are stable, is largest at an alpha with "
        f"|alpha - 1| <= {NEAR_ALPHA}."),
    3: ("At T_s = 5 s both LQG designs reject poorly.",
        f"At T_s = 5, no alpha (stable closed loop) gives LQG or LQG + IM an RMS below "
        f"{SUPPRESS_FRACTION:.0%} of the open-loop RMS (the same 'rejects well' bar PCAC is "
        f"held to in claim 4)."),
    4: ("PCAC, with no prior model, suppresses the disturbance for T_s both below and above "
        "0.5 s and stays bounded everywhere.",
        f"Suppresses: RMS < {SUPPRESS_FRACTION:.0%} of the open-loop RMS at the same T_s; HOLDS "
        f"if that is true at every Fig. 3 sample interval on the grid (0.05, 0.25, 5) and at "
        f"least at one grid T_s < 0.5 and one > 0.5 (the share on each side is reported). "
        f"Bounded: at every grid T_s the RMS and max |y(t)| are finite and the RMS is below the "
        f"open-loop RMS."),
    5: ("The model identified at T_s = 0.25 has a pole near the unit circle at angle ~ pi/2 "
        "with a zero near it.",
        f"At the end of the T_s = 0.25 run: some pole p with |1 - |p|| < {NEAR_CIRCLE} and "
        f"|angle(p) - w_p T_s| < {NEAR_ANGLE} rad, and a zero z with |z - p| < {NEAR_ZERO} for "
        f"such a pole."),
}


def _new_claim(n: int) -> Claim:
    text, crit = CLAIM_TEXT[n]
    return Claim(n, text, crit)


def _pct(x: float) -> str:
    return f"{100 * x:.3g} %"


def _verdict(ok: bool) -> str:
    return "HOLDS" if ok else "DOES NOT HOLD"


def _pick(lqg, ts, ctrl, grid="sweep"):
    return sorted((r for r in lqg if r["sample_interval"] == ts and r["controller"] == ctrl
                   and r["grid"] == grid), key=lambda r: r["alpha"])


def claims_from_lqg(lqg: list, open_loop: dict, wn0: float) -> list:
    c1, c2, c3 = _new_claim(1), _new_claim(2), _new_claim(3)
    tss = {r["sample_interval"] for r in lqg}
    if {0.05, 0.25} <= tss:
        ok = True
        for ts in (0.05, 0.25):
            a = _pick(lqg, ts, "lqg", "alpha1")[0]
            b = _pick(lqg, ts, "lqg_im", "alpha1")[0]
            good = a["status"] == b["status"] == "stable" and b["rms"] < a["rms"]
            ok &= good
            c1.numbers.append(f"T_s = {ts:g}: RMS LQG = {a['rms']:.4g} ({a['status']}, rho = "
                              f"{a['spectral_radius']:.6f}), LQG + IM = {b['rms']:.4g} "
                              f"({b['status']}, rho = {b['spectral_radius']:.6f}); ratio "
                              f"{a['rms'] / b['rms']:.3g}")
        c1.verdict = _verdict(ok)
        ok2 = True
        for ts in (0.05, 0.25):
            A, B = _pick(lqg, ts, "lqg"), _pick(lqg, ts, "lqg_im")
            both = [(x["alpha"], x["rms"] / y["rms"]) for x, y in zip(A, B)
                    if x["status"] == y["status"] == "stable"]
            if not both:
                ok2 = False
                c2.numbers.append(f"T_s = {ts:g}: no alpha with both closed loops stable")
                continue
            al, ratio = max(both, key=lambda t: t[1])
            near = [r for a_, r in both if abs(a_ - 1) <= NEAR_ALPHA]
            far = [r for a_, r in both if abs(a_ - 1) > NEAR_ALPHA]
            ok2 &= abs(al - 1) <= NEAR_ALPHA
            c2.numbers.append(
                f"T_s = {ts:g}: largest ratio {ratio:.4g} at alpha = {al:.4f}; median ratio "
                f"{np.median(near) if near else float('nan'):.4g} for |alpha - 1| <= "
                f"{NEAR_ALPHA}, {np.median(far) if far else float('nan'):.4g} elsewhere "
                f"({len(both)} of {len(A)} alphas with both stable)")
        c2.verdict = _verdict(ok2)
    if 5.0 in tss:
        ol = open_loop[(5.0, wn0)]["rms"]
        ok3 = True
        for ctrl in ("lqg", "lqg_im"):
            recs = _pick(lqg, 5.0, ctrl) + _pick(lqg, 5.0, ctrl, "alpha1")
            stable = [r for r in recs if r["status"] == "stable"]
            a1 = _pick(lqg, 5.0, ctrl, "alpha1")[0]
            if stable:
                best = min(stable, key=lambda r: r["rms"])
                ok3 &= best["rms"] >= SUPPRESS_FRACTION * ol
                best_txt = (f"best RMS {best['rms']:.4g} at alpha = {best['alpha']:.4f} "
                            f"({_pct(best['rms'] / ol)} of open loop)")
            else:
                best_txt = "no stable closed loop"
            n_uns = sum(r["status"] == "unstable" for r in recs)
            n_bad = sum(r["status"] == "design_failed" for r in recs)
            c3.numbers.append(
                f"{'LQG + IM' if ctrl == 'lqg_im' else 'LQG'}: RMS at alpha = 1 = "
                f"{a1['rms']:.4g} ({a1['status']}, {_pct(a1['rms'] / ol)} of open loop); "
                f"{best_txt}; {n_uns} unstable, {n_bad} failed designs of {len(recs)}")
        c3.numbers.append(f"open-loop RMS at T_s = 5: {ol:.4g}")
        c3.verdict = _verdict(ok3)
    return [c1, c2, c3]


def claim4(grids: Grids, pcac: dict, open_loop: dict, wn0: float) -> Claim:
    c = _new_claim(4)
    rows = []
    for ts in grids.pcac_ts_grid():
        r = pcac[(ts, wn0)]
        ol = open_loop[(ts, wn0)]["rms"]
        rows.append((ts, r["rms"], ol, r["max_abs_y"]))
    sup = {ts: rms < SUPPRESS_FRACTION * ol for ts, rms, ol, _ in rows}
    below = [ts for ts, *_ in rows if ts < NYQUIST_TS]
    above = [ts for ts, *_ in rows if ts > NYQUIST_TS]
    paper = [ts for ts in PAPER_TS if ts in sup]
    bounded = all(math.isfinite(rms) and math.isfinite(my) and rms < ol
                  for _, rms, ol, my in rows)
    ok = (all(sup[ts] for ts in paper) and any(sup[t] for t in below) and
          any(sup[t] for t in above) and bounded)
    c.verdict = _verdict(ok)
    ratio = [(ts, rms / ol) for ts, rms, ol, _ in rows]
    for ts in paper:
        r, o = pcac[(ts, wn0)], open_loop[(ts, wn0)]
        c.numbers.append(f"T_s = {ts:g}: RMS {r['rms']:.4g} = {_pct(r['rms'] / o['rms'])} of open "
                         f"loop {o['rms']:.4g} ({'suppressed' if sup[ts] else 'NOT suppressed'}); "
                         f"max |y(t)| over the whole run {r['max_abs_y']:.4g} (open loop "
                         f"{o['max_abs_y']:.4g})")
    c.numbers.append(f"grid: {len(rows)} sample intervals in [{rows[0][0]:g}, {rows[-1][0]:g}] s"
                     + ("" if rows[0][0] <= 0.01 and rows[-1][0] >= 5.0 else
                        " (narrower than the paper's [0.01, 5]: the verdict covers this range "
                        "only)"))
    c.numbers.append(f"suppressed at {sum(sup[t] for t in below)} of {len(below)} grid T_s < 0.5"
                     f" and {sum(sup[t] for t in above)} of {len(above)} grid T_s > 0.5")
    worst = max(ratio, key=lambda t: t[1])
    c.numbers.append(f"largest RMS / open loop on the grid: {_pct(worst[1])} at T_s = {worst[0]:g}"
                     f"; all finite and below open loop: {bounded}")
    notsup = [f"{ts:g}" for ts, _ in ratio if not sup[ts]]
    if notsup:
        c.numbers.append("not suppressed at T_s = " + ", ".join(notsup))
    return c


def claim5(model: dict, ts: float, wp: float) -> Claim:
    c = _new_claim(5)
    angle = wp * ts
    poles, zeros = model["poles"], model["zeros"]
    near = [p for p in poles if p.imag >= 0 and abs(1 - abs(p)) < NEAR_CIRCLE
            and abs(np.angle(p) - angle) < NEAR_ANGLE]
    best = min(poles, key=lambda p: abs(abs(np.angle(p)) - angle) + abs(1 - abs(p)))
    c.numbers.append(f"w_p T_s = {angle:.4f} rad; {len(poles)} poles, {len(zeros)} zeros")
    c.numbers.append(f"pole closest to the disturbance point: |p| = {abs(best):.4f}, angle "
                     f"{abs(np.angle(best)):.4f} rad")
    ok = False
    for p in near:
        dz = min(abs(z - p) for z in zeros) if len(zeros) else math.inf
        zbest = min(zeros, key=lambda z: abs(z - p)) if len(zeros) else None
        c.numbers.append(f"pole |p| = {abs(p):.4f}, angle {np.angle(p):.4f} rad: nearest "
                         f"zero at distance {dz:.4f}" + (f" (|z| = {abs(zbest):.4f}, angle "
                                                          f"{np.angle(zbest):.4f} rad)"
                                                          if zbest is not None else ""))
        ok |= dz < NEAR_ZERO
    if not near:
        c.numbers.append("no pole meets the unit-circle and angle criterion")
    c.verdict = _verdict(ok)
    return c


# --- the command ---------------------------------------------------------------------------
def reproduce(figures, out, grids: Grids | None = None, *, workers: int | None = None,
              dask=None, progress: bool = True) -> dict:
    """Compute and write the requested figures; returns the data, claims and file paths."""
    from pcac_ros.core.plant import peak_frequency
    figures = [f for f in FIGURES if f in set(figures) or "all" in set(figures)]
    grids = grids or Grids.full()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = base_params(grids)
    wn0 = base["natural_frequency"]
    wp = peak_frequency(wn0, base["damping_ratio"])
    t_start = time.perf_counter()
    runner = Runner(workers, dask, progress)
    data: dict = {"grids": grids, "files": [], "claims": [], "timing": {}}
    try:
        # open-loop references
        ol_points = set()
        lqg_ts = []
        if "fig3" in figures:
            lqg_ts += list(grids.fig3_ts)
        if "fig3-pcac" in figures:
            lqg_ts += [t for t in grids.pcac_alpha_ts if t not in lqg_ts]
        ol_points |= {(float(t), wn0) for t in lqg_ts}
        pcac_tasks = pcac_tasks_for(figures, grids)
        if "fig4" in figures:
            ol_points |= {(ts, wn0) for ts in grids.pcac_ts_grid()}
        if "fig3-pcac" in figures:
            ol_points |= {(float(ts), wn0 / float(a)) for ts in grids.pcac_alpha_ts
                          for a in grids.pcac_alphas}
        open_loop = sweep_open_loop(runner, grids, list(ol_points)) if ol_points else {}
        data["open_loop"] = open_loop
        lqg = []
        if lqg_ts:
            t0 = time.perf_counter()
            lqg = sweep_lqg(runner, grids, lqg_ts, grids.fig3_alphas)
            data["timing"]["lqg_sweep_s"] = time.perf_counter() - t0
        stars = []
        if "fig4" in figures:
            stars = sweep_lqg(runner, grids, grids.star_ts, [])
            stars = [r for r in stars if r["controller"] == "lqg_im" and r["grid"] == "alpha1"]
        data["lqg"] = lqg
        pcac = {}
        if pcac_tasks:
            t0 = time.perf_counter()
            pcac = sweep_pcac(runner, pcac_tasks)
            data["timing"]["pcac_sweep_s"] = time.perf_counter() - t0
        data["pcac"] = pcac
        # figures and claims
        if "fig3" in figures:
            f = figure3(out, lqg, open_loop, wn0, grids.fig3_ts)
            data["files"] += [f["png"], f["csv"]]
            data["claims"] += claims_from_lqg([r for r in lqg if r["sample_interval"] in
                                               set(map(float, grids.fig3_ts))], open_loop, wn0)
        if "fig4" in figures:
            f = figure4(out, grids, pcac, open_loop, stars, wn0)
            data["files"] += [f["png"], f["csv"]]
            data["fig4_rows"] = f["rows"]
            data["lqg_stars"] = stars
            data["claims"].append(claim4(grids, pcac, open_loop, wn0))
        if "fig5" in figures:
            f = figure5(out, grids, pcac, wn0)
            data["files"] += [f["png"], f["csv"]]
        if "fig6" in figures:
            f = figure6(out, grids, pcac, wn0, wp)
            data["files"] += [f["png"], f["csv"]]
            data["claims"].append(claim5(pcac[(float(grids.fig6_ts), wn0)]["model"],
                                         float(grids.fig6_ts), wp))
        if "fig3-pcac" in figures:
            prow = []
            for ts in grids.pcac_alpha_ts:
                for a in grids.pcac_alphas:
                    key = (float(ts), wn0 / float(a))
                    r = pcac[key]
                    prow.append({**{k: r[k] for k in FIG3P_COLUMNS if k in r}, "alpha": float(a),
                                 "rms_open_loop": open_loop[key]["rms"]})
            f = figure3(out, [r for r in lqg if r["sample_interval"] in
                              set(map(float, grids.pcac_alpha_ts))], open_loop, wn0,
                        grids.pcac_alpha_ts, name="fig3_pcac", pcac=prow,
                        csv_name="fig3_pcac_lqg")
            write_csv(out / "fig3_pcac.csv", FIG3P_COLUMNS, prow)
            data["files"] += [f["png"], out / "fig3_pcac.csv", f["csv"]]
            data["fig3_pcac"] = prow
        data["timing"]["total_s"] = time.perf_counter() - t_start
        data["sweeps"] = runner.sweeps
        data["where"] = runner.where
        present = {c.number for c in data["claims"]}
        data["claims"] += [_new_claim(n) for n in range(1, 6) if n not in present]
        data["claims"].sort(key=lambda c: c.number)
        summary = write_summary(out, figures, data, wn0, wp)
        data["files"].append(summary)
    finally:
        runner.close()
    return data


def write_summary(out: Path, figures, data: dict, wn0: float, wp: float) -> Path:
    g: Grids = data["grids"]
    ol = data["open_loop"]
    L = ["# pcac_ros reproduction summary", "",
         f"Figures: {', '.join(figures)}; grid `{g.name}`; runs of {g.duration:g} s, RMS of the "
         f"intersample output y(t) over the last {g.score_window:g} s. Computed on "
         f"{data['where']} in {data['timing']['total_s']:.1f} s.", "",
         "Criteria and their fixed thresholds are in docs/reproduction.md; they are constants "
         "of pcac_ros/offline/reproduce.py, not tuned to the data.", "", "## Claims", "",
         "| # | claim | verdict |", "| --- | --- | --- |"]
    for c in data["claims"]:
        L.append(f"| {c.number} | {c.text} | **{c.verdict}** |")
    L.append("")
    for c in data["claims"]:
        L += [f"### Claim {c.number}: {c.verdict}", "", c.text, "", f"Criterion: {c.criterion}",
              ""]
        if c.numbers:
            L += [f"- {n}" for n in c.numbers]
        else:
            L.append("- not evaluated: the figure it needs was not requested")
        L.append("")
    L += ["## Key numbers", ""]
    base_ts = sorted({k[0] for k in ol if k[1] == wn0})
    shown = [ts for ts in base_ts if ts in PAPER_TS]
    if shown:
        L += ["Open-loop RMS (nominal plant): " + ", ".join(
            f"T_s = {ts:g}: {ol[(ts, wn0)]['rms']:.4g}" for ts in shown) + ".", ""]
    lqg = data.get("lqg") or []
    if lqg:
        L += ["| T_s | LQG RMS (alpha=1) | LQG+IM RMS (alpha=1) | LQG unstable / failed | "
              "LQG+IM unstable / failed | alphas |", "| --- | --- | --- | --- | --- | --- |"]
        for ts in sorted({r["sample_interval"] for r in lqg}):
            a = _pick(lqg, ts, "lqg", "alpha1")[0]
            b = _pick(lqg, ts, "lqg_im", "alpha1")[0]
            A, B = _pick(lqg, ts, "lqg"), _pick(lqg, ts, "lqg_im")
            cnt = lambda R: (f"{sum(r['status'] == 'unstable' for r in R)} / "   # noqa: E731
                             f"{sum(r['status'] == 'design_failed' for r in R)}")
            L.append(f"| {ts:g} | {a['rms']:.4g} ({a['status']}) | {b['rms']:.4g} "
                     f"({b['status']}) | {cnt(A)} | {cnt(B)} | {len(A)} |")
        L.append("")
    rows = data.get("fig4_rows")
    if rows:
        p = [r for r in rows if r["controller"] == "pcac"]
        L += ["| T_s | PCAC RMS | PCAC / open loop | LQG+IM RMS (alpha=1) | max abs u | "
              "share at abs u bound |", "| --- | --- | --- | --- | --- | --- |"]
        lq = {r["sample_interval"]: r["rms"] for r in rows if r["controller"] == "lqg_im"}
        for r in p:
            if r["star"]:
                L.append(f"| {r['sample_interval']:g} | {r['rms']:.4g} | "
                         f"{_pct(r['rms'] / r['rms_open_loop'])} | "
                         f"{lq.get(r['sample_interval'], float('nan')):.4g} | "
                         f"{r['u_max_abs']:.3g} | {_pct(r['u_at_bound_share'])} |")
        L += ["", f"Fig. 4 grid: {len(p)} sample intervals in [{p[0]['sample_interval']:g}, "
              f"{p[-1]['sample_interval']:g}] s; PCAC RMS from {min(r['rms'] for r in p):.4g} "
              f"to {max(r['rms'] for r in p):.4g}.", ""]
    prow = data.get("fig3_pcac")
    if prow:
        L += ["## Beyond the paper: fig3-pcac", "",
              "PCAC against true plants whose modal frequency is off: w_n = 2 pi / alpha "
              "(alpha = assumed / true frequency, as for LQG in Fig. 3), disturbance at that "
              "plant's peak frequency, PCAC unchanged (it uses no model).", "",
              "| T_s | alphas | suppressed (< 10 % of open loop) | largest PCAC RMS (alpha) | "
              "median PCAC RMS | LQG+IM stable alphas (of the Fig. 3 grid) |",
              "| --- | --- | --- | --- | --- | --- |"]
        for ts in g.pcac_alpha_ts:
            rr = [r for r in prow if r["sample_interval"] == ts]
            sup = sum(r["rms"] < SUPPRESS_FRACTION * r["rms_open_loop"] for r in rr)
            worst = max(rr, key=lambda r: r["rms"] if math.isfinite(r["rms"]) else math.inf)
            B = _pick(lqg, float(ts), "lqg_im")
            L.append(f"| {ts:g} | {len(rr)} | {sup} | {worst['rms']:.4g} ({worst['alpha']:g}) | "
                     f"{np.median([r['rms'] for r in rr]):.4g} | "
                     f"{sum(r['status'] == 'stable' for r in B)} of {len(B)} |")
        L.append("")
    L += ["## Sweeps", "", "| sweep | runs | tasks | wall s | runs/s |", "| --- | --- | --- | --- | --- |"]
    for s in data.get("sweeps", []):
        L.append(f"| {s['desc']} | {s['runs']} | {s['tasks']} | {s['wall_s']:.1f} | "
                 f"{s['runs'] / s['wall_s'] if s['wall_s'] > 0 else float('inf'):.1f} |")
    L += ["", "## Files", ""] + [f"- `{Path(f).name}`" for f in data["files"]] + [""]
    path = out / "summary.md"
    path.write_text("\n".join(L))
    return path


def cmd_reproduce(args) -> int:
    from pcac_ros.base import EXIT_FAILURE, EXIT_OK, EXIT_USAGE, CommandError
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers must be >= 1, got {args.workers}", EXIT_USAGE)
    grids = Grids.quick() if args.quick else Grids.full()
    out = Path(args.out or ("out/quick" if args.quick else "out/paper"))
    try:
        data = reproduce(args.figures, out, grids, workers=args.workers, dask=args.dask,
                         progress=not args.no_progress)
    except ReproduceError as exc:
        raise CommandError(str(exc), EXIT_FAILURE) from None
    print(f"wrote {len(data['files'])} files to {out}/ in {data['timing']['total_s']:.1f} s")
    for f in data["files"]:
        print(f"  {f}")
    for c in data["claims"]:
        print(f"claim {c.number}: {c.verdict:14s} {c.text}")
    return EXIT_OK


def add_reproduce_parser(sub):
    p = sub.add_parser("reproduce", help="the paper's figures (PNG + CSV) and summary.md",
                       description="Compute the paper's Fig. 3-6 (and fig3-pcac, PCAC under "
                       "true-plant frequency error) as PNG + CSV with summary.md stating "
                       "whether each of the paper's claims holds. Exit 0 when the files are "
                       "written, whatever the verdicts.")
    p.add_argument("figures", nargs="+", choices=FIGURES + ("all",), metavar="FIGURE",
                   help="fig3, fig4, fig5, fig6, fig3-pcac or all (several allowed)")
    p.add_argument("--out", help="output directory (default out/paper, or out/quick with "
                                 "--quick)")
    p.add_argument("--workers", type=int, help="local worker processes (default: all cores, "
                                               f"here {os.cpu_count()}); 1 = in this process")
    p.add_argument("--dask", metavar="ADDRESS", help="run the sweeps on the Dask cluster at "
                   "ADDRESS (e.g. tcp://host:8786) instead of local processes")
    p.add_argument("--quick", action="store_true",
                   help="coarse grids for a first look: Fig. 3 with 61 alphas, Fig. 4 with 8 "
                        "T_s in [0.05, 5] (+ the stars), fig3-pcac with 11 alphas at T_s = 0.25 "
                        "only; runs stay 400 s")
    p.add_argument("--no-progress", action="store_true", help="no progress bars / sweep lines")
    p.set_defaults(func=cmd_reproduce)
