"""The sweeps behind the figures: grids, picklable tasks and the runner that maps them.

Every task is a module-level pure function of a plain dict (picklable for processes and Dask),
so a number does not depend on where its task ran. :class:`SweepPlan` collects what the
requested figures need, deduplicated, and runs each kind of sweep once.
"""
from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from pcac_ros.base import BLAS_THREAD_VARIABLES

#: The sample intervals of the paper's Fig. 3 and of Fig. 4's stars [s].
PAPER_TS = (0.05, 0.25, 5.0)
#: Largest sample interval that avoids aliasing the 1 Hz mode (two samples per period) [s].
NYQUIST_TS = 0.5


class ReproduceError(RuntimeError):
    """A run-time failure of ``pcac-ros reproduce`` (reported as one line, exit 1)."""


# --- grids ---------------------------------------------------------------------------------
def _round_sig(values, digits: int = 4) -> np.ndarray:
    return np.array([float(f"{v:.{digits}g}") for v in values])


@dataclass(frozen=True)
class Grids:
    """Everything a reproduction sweeps over.

    :meth:`full` is the paper's grid, :meth:`quick` a coarse one (same run length and score
    window); docs/reproduction.md tabulates both.
    """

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
    #: Fig. 4 runs per T_s and n_hat rule: member j has theta_0 scaled by 1 + 1e-6 j (j = 0 is
    #: the unperturbed run; docs/reproduction.md, "Ensemble")
    ensemble: int = 1
    #: Fig. 4's second curve: n_hat = max(n_hat of the paper, ceil(window_seconds / T_s))
    window_seconds: float = 0.32
    #: identification diagnostic: (T_s, n_hat rule "paper" or "window", run length [s])
    identification: tuple = ((0.01, "paper", 60.0), (0.01, "window", 60.0),
                             (0.25, "paper", 400.0))

    @staticmethod
    def full() -> Grids:
        """The paper's grids."""
        return Grids(
            fig3_alphas=tuple(np.round(np.linspace(0.5, 1.5, 600), 12)),
            fig4_ts=tuple(_round_sig(np.geomspace(0.01, 5.0, 40))),
            pcac_alphas=tuple(np.round(np.linspace(0.5, 1.5, 41), 12)),
            pcac_alpha_ts=PAPER_TS, name="full", ensemble=DEFAULT_ENSEMBLE)

    @staticmethod
    def quick() -> Grids:
        """Coarse grids for a first look (``--quick``)."""
        return Grids(
            fig3_alphas=tuple(np.round(np.linspace(0.5, 1.5, 61), 12)),
            fig4_ts=tuple(_round_sig(np.geomspace(0.05, 5.0, 8))),
            pcac_alphas=tuple(np.round(np.linspace(0.5, 1.5, 11), 12)),
            pcac_alpha_ts=(0.25,), name="quick", ensemble=DEFAULT_ENSEMBLE,
            identification=((0.01, "paper", 40.0), (0.01, "window", 40.0),
                            (0.25, "paper", 400.0)))

    def pcac_ts_grid(self) -> list[float]:
        """Fig. 4 sample intervals: the sweep grid plus the star intervals, sorted."""
        return sorted(set(map(float, self.fig4_ts)) | set(map(float, self.star_ts)))

    def model_order(self, rule: str, sample_interval: float, base: int) -> int:
        """``n_hat`` of an n_hat rule: ``paper`` (``base``, fixed) or ``window``
        (:func:`pcac_ros.offline.identification.window_model_order` with
        :attr:`window_seconds`)."""
        from pcac_ros.offline.identification import window_model_order
        if rule == "paper":
            return int(base)
        if rule == "window":
            return window_model_order(sample_interval, base, self.window_seconds)
        raise ValueError(f"unknown n_hat rule {rule!r} (paper or window)")


#: The n_hat rules of Fig. 4, in plotting order.
N_HAT_RULES = ("paper", "window")
#: Relative step of the theta_0 perturbation of ensemble member j: theta_0 (1 + ENSEMBLE_STEP j).
ENSEMBLE_STEP = 1e-6
#: Default ``--ensemble`` (docs/reproduction.md, "Timing": what keeps ``all`` under 5 minutes).
DEFAULT_ENSEMBLE = 3


def base_params(grids: Grids, **overrides) -> dict:
    """Validated scenario parameters shared by every run.

    The project defaults (docs/conventions.md) with the grid's run length and score window.
    """
    from pcac_ros.core.scenario import validate
    return validate({"duration": float(grids.duration),
                     "score_window": float(grids.score_window), **overrides})


def _shared(params: dict) -> dict:
    """The scenario parameters a task needs (plain, picklable): not the derived ones, which
    each task derives for its own plant (a true plant with another w_n has another w_p)."""
    from pcac_ros.core.scenario import DERIVED_DEFAULTS, PARAMETERS
    return {k: v for k, v in params.items() if k in PARAMETERS and v is not None
            and k not in ("bag_path", *DERIVED_DEFAULTS)}


# --- tasks (module level: picklable for processes and Dask) ---------------------------------
def _zero_controller() -> SimpleNamespace:
    """``u = 0`` in the state-space form :func:`simulate_linear` takes (open loop)."""
    z = np.zeros((1, 1))
    return SimpleNamespace(Ac=z, Bc=z, Cc=z)


def open_loop_point(task: dict) -> dict:
    """Open-loop RMS for one scenario (exact linear recursion, no controller).

    Parameters
    ----------
    task : dict
        ``{"params": scenario parameters}``.

    Returns
    -------
    dict
        ``sample_interval``, ``natural_frequency``, ``rms``, ``rms_sampled``, ``max_abs_y``.
    """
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


def lqg_chunk(task: dict) -> list[dict]:
    """LQG (``internal_model`` False/True) at one ``T_s`` for a list of ``alphas``.

    Parameters
    ----------
    task : dict
        ``params`` (scenario), ``internal_model`` (bool), ``alphas`` (model frequency factors).

    Returns
    -------
    list of dict
        One record per alpha. ``status`` is ``stable``, ``unstable`` (closed-loop spectral
        radius >= 1) or ``design_failed`` (:class:`LQGDesignError`, its first line in
        ``error``); the RMS comes from :func:`simulate_linear`.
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
    """One PCAC run (:func:`engine.run_scenario`).

    Parameters
    ----------
    task : dict
        ``params`` (scenario); ``series`` (bool): also return the time series; ``model``
        (bool): also return the model identified at the end of the run.

    Returns
    -------
    dict
        RMS, bounds shares, step counts, QP outcome counts and wall time of the run.
    """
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
        "model_order": params["model_order"], "theta0": params["theta0"],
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
    """Rough relative cost of a PCAC run, to schedule the expensive ones first."""
    from pcac_ros.core.grid import SampleGrid
    grid = SampleGrid.from_params(params)
    return grid.steps * (1.5 + 0.02 * grid.substeps)


# --- running tasks: local processes or Dask -----------------------------------------------
def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="run", file=sys.stderr, leave=False,
                mininterval=0.3, disable=None if enabled else True, dynamic_ncols=True)


class Runner:
    """Maps a task function over a list of tasks and returns the results in task order.

    Parameters
    ----------
    workers : int, optional
        ``1`` runs in this process; otherwise a pool of ``workers`` processes (default
        ``os.cpu_count()``).
    dask : str or distributed.Client, optional
        A scheduler address or a client: the tasks go to that Dask cluster instead.
    progress : bool
        A tqdm bar per sweep and one summary line on stderr.

    Notes
    -----
    Tasks are submitted most expensive first, so the longest run does not start last.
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
        """Where the tasks run, in words (for the summary)."""
        if self.client is not None:
            n = len(self.client.scheduler_info().get("workers", {}))
            return f"Dask cluster {self.client.scheduler.address} ({n} workers)"
        return "this process" if self.workers == 1 else f"{self.workers} local processes"

    def map(self, fn, tasks: list, desc: str, costs=None, runs=None) -> list:
        """``[fn(t) for t in tasks]``, in parallel.

        Parameters
        ----------
        fn : callable
            A module-level task function.
        tasks : list
            Its arguments.
        desc : str
            The sweep's name (progress bar, :attr:`sweeps`).
        costs : list of float, optional
            Scheduling priority per task (highest first).
        runs : list of int, optional
            Simulations per task (progress bar and runs/s).
        """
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

    def close(self) -> None:
        """Close the Dask client if this runner opened it."""
        if self._own_client and self.client is not None:
            self.client.close()


class _pool:
    """A ProcessPoolExecutor on the forkserver context whose workers run single-threaded BLAS.

    Forkserver is safe with threads in the parent (tqdm, Dask); one BLAS thread per worker
    because each worker is already one of N parallel runs (unless the user set one of
    :data:`pcac_ros.base.BLAS_THREAD_VARIABLES`).
    """

    def __init__(self, workers: int):
        self.workers = workers

    def __enter__(self):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
        saved = {k: os.environ.get(k) for k in BLAS_THREAD_VARIABLES}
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
    """Open-loop RMS at ``points`` = [(T_s, natural_frequency)], keyed by the point."""
    points = sorted(set(points))
    base = base_params(grids)
    shared = _shared(base)
    tasks = [{"params": {**shared, "sample_interval": ts, "natural_frequency": wn}}
             for ts, wn in points]
    res = runner.map(open_loop_point, tasks, "open loop", runs=None)
    return {p: r for p, r in zip(points, res)}


def sweep_lqg(runner: Runner, grids: Grids, sample_intervals, alphas, chunk: int = 25) -> list:
    """LQG and LQG + internal model over ``alphas`` at each ``T_s``, plus ``alpha = 1`` exactly.

    Returns
    -------
    list of dict
        One record per (T_s, design, alpha); ``grid`` is ``sweep`` for the alphas and
        ``alpha1`` for the exact ``alpha = 1``.
    """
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


def sweep_pcac(runner: Runner, tasks: dict) -> dict:
    """The PCAC runs ``tasks`` (key -> task), keyed like them."""
    from pcac_ros.core.scenario import validate
    keys = list(tasks)
    costs = [_pcac_cost(validate(tasks[k]["params"])) for k in keys]
    res = runner.map(pcac_point, [tasks[k] for k in keys], "PCAC runs", costs=costs)
    return dict(zip(keys, res))


@dataclass
class SweepResults:
    """What the sweeps of one call computed (empty where no figure asked)."""

    wn0: float
    wp: float
    open_loop: dict = field(default_factory=dict)    # (T_s, w_n) -> open_loop_point
    lqg: list = field(default_factory=list)          # lqg_chunk records (+ grid)
    stars: list = field(default_factory=list)        # LQG + IM at alpha = 1, Fig. 4's stars
    pcac: dict = field(default_factory=dict)         # pcac_key(...) -> pcac_point
    identification: dict = field(default_factory=dict)   # (T_s, rule) -> identification_point
    timing: dict = field(default_factory=dict)
    base_order: int = 20                             # the paper's n_hat (scenario default)

    def pcac_run(self, ts: float, wn: float | None = None, model_order: int | None = None,
                 member: int = 0) -> dict:
        """The :func:`pcac_point` result of a planned run (see :func:`pcac_key`)."""
        return self.pcac[pcac_key(ts, self.wn0 if wn is None else wn, model_order, member,
                                  self.base_order)]


def pcac_key(ts: float, wn: float, model_order: int | None = None, member: int = 0,
             base_order: int = 20) -> tuple:
    """Key of a PCAC run: ``(T_s, w_n)`` for the paper's parameters (member 0, ``n_hat`` =
    ``base_order``), so that figures sharing that run compute it once; ``(T_s, w_n, n_hat,
    member)`` otherwise. A window-rule run whose ``n_hat`` equals the paper's is the paper's run.
    """
    n = int(base_order if model_order is None else model_order)
    if n == int(base_order) and member == 0:
        return (float(ts), float(wn))
    return (float(ts), float(wn), n, int(member))


class SweepPlan:
    """The runs a set of figures needs, deduplicated across figures.

    Figures add their needs (:meth:`open_loop`, :meth:`lqg`, :meth:`lqg_stars`, :meth:`pcac`);
    :meth:`run` then runs each kind of sweep once: open loop, LQG, LQG stars, PCAC. A PCAC run
    two figures share (key (T_s, w_n)) runs once with both figures' extras.
    """

    def __init__(self, grids: Grids):
        self.grids = grids
        self.base = base_params(grids)
        self.wn0 = self.base["natural_frequency"]
        self._open_loop: set[tuple[float, float]] = set()
        self._lqg_ts: list[float] = []
        self._stars = False
        self._pcac: dict = {}
        self._ident: dict = {}
        self._pcac_base = _shared(self.base)
        self.base_order = int(self.base["model_order"])

    def open_loop(self, points) -> None:
        """Open-loop references at ``points`` = [(T_s, w_n)]."""
        self._open_loop |= {(float(ts), float(wn)) for ts, wn in points}

    def lqg(self, sample_intervals) -> None:
        """The LQG alpha sweep (``grids.fig3_alphas``) at ``sample_intervals``, with the
        open-loop reference at each."""
        self._lqg_ts += [t for t in sample_intervals if t not in self._lqg_ts]
        self.open_loop((t, self.wn0) for t in sample_intervals)

    def lqg_stars(self) -> None:
        """LQG + internal model at alpha = 1 at ``grids.star_ts``."""
        self._stars = True

    def pcac(self, ts: float, wn: float | None = None, series: bool = False,
             model: bool = False, model_order: int | None = None, member: int = 0) -> None:
        """One PCAC run at (``ts``, ``wn``; default the nominal plant).

        ``model_order`` (default the paper's ``n_hat``) sizes ``theta_0`` and ``P_0`` with it
        (:class:`~pcac_ros.core.rls.RecursiveLeastSquares` does); ensemble ``member`` j scales
        every entry of ``theta_0`` by ``1 + ENSEMBLE_STEP * j``.
        """
        wn = float(self.wn0 if wn is None else wn)
        key = pcac_key(ts, wn, model_order, member, self.base_order)
        params = {**self._pcac_base, "sample_interval": float(ts), "natural_frequency": wn}
        if len(key) > 2:
            params["model_order"] = key[2]
            params["theta0"] = self.base["theta0"] * (1.0 + ENSEMBLE_STEP * key[3])
        t = self._pcac.setdefault(key, {"params": params, "series": False, "model": False})
        t["series"] |= series
        t["model"] |= model

    def identification(self, ts: float, rule: str, duration: float,
                       snapshots: int = 40) -> None:
        """One instrumented PCAC run (:func:`pcac_ros.offline.identification.identification_point`)
        of ``duration`` seconds at ``ts`` with the n_hat ``rule``."""
        n = self.grids.model_order(rule, ts, self.base_order)
        self._ident[(float(ts), rule)] = {
            "params": {**self._pcac_base, "sample_interval": float(ts), "model_order": n,
                       "duration": float(duration),
                       "score_window": min(float(duration), self.base["score_window"])},
            "snapshots": int(snapshots)}

    def run(self, runner: Runner) -> SweepResults:
        """Run the planned sweeps on ``runner``."""
        from pcac_ros.core.plant import peak_frequency
        g = self.grids
        res = SweepResults(self.wn0, peak_frequency(self.wn0, self.base["damping_ratio"]),
                           base_order=self.base_order)
        if self._open_loop:
            res.open_loop = sweep_open_loop(runner, g, list(self._open_loop))
        if self._lqg_ts:
            t0 = time.perf_counter()
            res.lqg = sweep_lqg(runner, g, self._lqg_ts, g.fig3_alphas)
            res.timing["lqg_sweep_s"] = time.perf_counter() - t0
        if self._stars:
            res.stars = [r for r in sweep_lqg(runner, g, g.star_ts, [])
                         if r["controller"] == "lqg_im" and r["grid"] == "alpha1"]
        if self._pcac:
            t0 = time.perf_counter()
            res.pcac = sweep_pcac(runner, self._pcac)
            res.timing["pcac_sweep_s"] = time.perf_counter() - t0
        if self._ident:
            from pcac_ros.core.scenario import validate
            from pcac_ros.offline.identification import identification_point
            keys = list(self._ident)
            costs = [_pcac_cost(validate(self._ident[k]["params"])) for k in keys]
            t0 = time.perf_counter()
            out = runner.map(identification_point, [self._ident[k] for k in keys],
                             "identification runs", costs=costs)
            res.identification = dict(zip(keys, out))
            res.timing["identification_s"] = time.perf_counter() - t0
        return res
