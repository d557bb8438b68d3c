"""``reproduce()``: the figures as a table of :class:`FigureSpec`, run in one pass.

Each figure says which sweeps it needs (``plan``), how it is drawn (``plot``) and which claims
its CSV feeds (``judge``). :func:`reproduce` plans the requested figures into one
:class:`.SweepPlan` (shared runs computed once), draws them, then judges every claim whose
figure's CSV is in the output folder, whether written now or by an earlier call.
"""
from __future__ import annotations

import csv
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from . import claims as cl
from . import figures as fg
from .claims import Claim, new_claim, write_summary
from .sweeps import N_HAT_RULES, Grids, Runner, SweepPlan, SweepResults

#: What a plot returns: the files it wrote and entries for the data :func:`reproduce` returns.
Plotted = tuple[list[Path], dict]


@dataclass(frozen=True)
class FigureSpec:
    """One figure of ``pcac-ros reproduce``.

    Attributes
    ----------
    name : str
        Its name on the command line.
    plan : callable
        ``plan(sweep_plan, grids)`` adds the runs it needs.
    plot : callable
        ``plot(out, grids, results) -> (files, data)`` writes its PNG and CSV files.
    csv : str
        The file in the output folder its claims are judged from ("" if none).
    judge : callable, optional
        ``judge(rows, results) -> [Claim]`` from that file's rows; ``results`` is the
        :class:`.SweepResults` of this call, or None if the file is from an earlier call.
    claims : tuple of int
        The claims ``judge`` evaluates.
    """

    name: str
    plan: Callable[[SweepPlan, Grids], None]
    plot: Callable[[Path, Grids, SweepResults], Plotted]
    csv: str = ""
    judge: Callable[[list[dict], SweepResults | None], list[Claim]] | None = None
    claims: tuple[int, ...] = ()


# --- fig3 ----------------------------------------------------------------------------------
def _plan_fig3(plan: SweepPlan, grids: Grids) -> None:
    plan.lqg(grids.fig3_ts)


def _plot_fig3(out: Path, grids: Grids, res: SweepResults) -> Plotted:
    f = fg.figure3(out, res.lqg, res.open_loop, res.wn0, grids.fig3_ts)
    return [f["png"], f["csv"]], {}


def _judge_fig3(rows: list[dict], res: SweepResults | None) -> list[Claim]:
    return cl.claims_from_lqg(rows)


# --- fig4 ----------------------------------------------------------------------------------
def _plan_fig4(plan: SweepPlan, grids: Grids) -> None:
    for ts in grids.pcac_ts_grid():
        for rule in N_HAT_RULES:
            n = grids.model_order(rule, ts, plan.base_order)
            for j in range(grids.ensemble):
                plan.pcac(ts, model_order=n, member=j)       # the paper's runs dedupe
        plan.open_loop([(ts, plan.wn0)])
    plan.lqg_stars()


def _plot_fig4(out: Path, grids: Grids, res: SweepResults) -> Plotted:
    f = fg.figure4(out, grids, res)
    return [f["png"], f["csv"]], {"fig4_rows": f["rows"], "fig4_bands": f["bands"],
                                  "lqg_stars": res.stars}


def _judge_fig4(rows: list[dict], res: SweepResults | None) -> list[Claim]:
    # fig4.csv has no open-loop max |y|: quoted only when the open loop ran in this call
    ol_y = None if res is None else {ts: r["max_abs_y"] for (ts, wn), r in res.open_loop.items()
                                     if wn == res.wn0}
    return [cl.claim4(rows, ol_y)]


# --- fig5 ----------------------------------------------------------------------------------
def _plan_fig5(plan: SweepPlan, grids: Grids) -> None:
    for ts in grids.fig5_ts:
        plan.pcac(ts, series=True)


def _plot_fig5(out: Path, grids: Grids, res: SweepResults) -> Plotted:
    f = fg.figure5(out, grids, res.pcac, res.wn0)
    return [f["png"], f["csv"]], {}


# --- fig6 ----------------------------------------------------------------------------------
def _plan_fig6(plan: SweepPlan, grids: Grids) -> None:
    plan.pcac(grids.fig6_ts, model=True)


def _plot_fig6(out: Path, grids: Grids, res: SweepResults) -> Plotted:
    f = fg.figure6(out, grids, res.pcac, res.wn0, res.wp)
    return [f["png"], f["csv"]], {}


def _judge_fig6(rows: list[dict], res: SweepResults | None) -> list[Claim]:
    return [cl.claim5(rows)]


# --- fig3-pcac -----------------------------------------------------------------------------
def _plan_fig3_pcac(plan: SweepPlan, grids: Grids) -> None:
    plan.lqg(grids.pcac_alpha_ts)
    for ts in grids.pcac_alpha_ts:
        for a in grids.pcac_alphas:
            wn = plan.wn0 / float(a)
            plan.pcac(ts, wn)
            plan.open_loop([(ts, wn)])


def _plot_fig3_pcac(out: Path, grids: Grids, res: SweepResults) -> Plotted:
    f = fg.figure3_pcac(out, grids, res.lqg, res.pcac, res.open_loop, res.wn0)
    return [f["png"], f["csv"], f["lqg_csv"]], {"fig3_pcac": f["rows"]}


# --- identification (claim 4 below T_s = 0.016) ----------------------------------------------
def _plan_identification(plan: SweepPlan, grids: Grids) -> None:
    for ts, rule, duration in grids.identification:
        plan.identification(ts, rule, duration)


def _plot_identification(out: Path, grids: Grids, res: SweepResults) -> Plotted:
    f = fg.figure_identification(out, grids, res.identification)
    return [f["png"], f["csv"]], {}


#: The figures, in the order they are computed, written and listed.
FIGURE_SPECS = (
    FigureSpec("fig3", _plan_fig3, _plot_fig3, "fig3.csv", _judge_fig3, (1, 2, 3)),
    FigureSpec("fig4", _plan_fig4, _plot_fig4, "fig4.csv", _judge_fig4, (4,)),
    FigureSpec("fig5", _plan_fig5, _plot_fig5),
    FigureSpec("fig6", _plan_fig6, _plot_fig6, "fig6.csv", _judge_fig6, (5,)),
    FigureSpec("fig3-pcac", _plan_fig3_pcac, _plot_fig3_pcac),
    FigureSpec("identification", _plan_identification, _plot_identification,
               "identification.csv"),
)
FIGURES = tuple(s.name for s in FIGURE_SPECS)

# what a CSV left by another call (or version) can fail with while it is judged
_READ_BACK_ERRORS = (OSError, csv.Error, KeyError, IndexError, ValueError, TypeError,
                     ZeroDivisionError)


def judge_claims(out: Path, computed, res: SweepResults | None) -> list[Claim]:
    """Every claim, judged from the figures' CSV files in ``out``.

    Parameters
    ----------
    out : Path
        The output folder.
    computed : collection of str
        The figures written in this call (their claims must be judged; an error is a bug).
    res : SweepResults or None
        This call's sweeps.

    Returns
    -------
    list of Claim
        Claims 1-5 in order; a claim whose figure's CSV is absent is NOT EVALUATED.
    """
    got: dict[int, Claim] = {}
    for spec in FIGURE_SPECS:
        if spec.judge is None:
            continue
        path = out / spec.csv
        if spec.name in computed:
            found = spec.judge(fg.read_csv(path), res)
        elif path.is_file():
            try:
                found = spec.judge(fg.read_csv(path), None)
            except _READ_BACK_ERRORS as exc:
                found = [new_claim(n) for n in spec.claims]
                for c in found:
                    c.numbers.append(f"`{spec.csv}` in this folder could not be judged: "
                                     f"{type(exc).__name__}: {exc}")
            else:
                for c in found:
                    if c.verdict != cl.NOT_EVALUATED:
                        c.source = spec.csv
        else:
            continue
        got.update((c.number, c) for c in found)
    return [got.get(n) or new_claim(n) for n in sorted(cl.CLAIM_TEXT)]


def reproduce(figures, out, grids: Grids | None = None, *, workers: int | None = None,
              dask=None, progress: bool = True) -> dict:
    """Compute and write the requested figures and ``summary.md``.

    Parameters
    ----------
    figures : iterable of str
        Names of :data:`FIGURES`, or ``all``.
    out : path-like
        Output folder (created if needed).
    grids : Grids, optional
        Default :meth:`Grids.full`.
    workers, dask, progress
        As for :class:`.Runner`.

    Returns
    -------
    dict
        ``grids``, ``files`` (written, in order), ``claims``, ``timing``, ``open_loop``,
        ``lqg``, ``pcac``, ``sweeps``, ``where`` and each figure's own entries (``fig4_rows``,
        ``lqg_stars``, ``fig3_pcac``).
    """
    wanted = set(figures)
    specs = [s for s in FIGURE_SPECS if s.name in wanted or "all" in wanted]
    names = [s.name for s in specs]
    grids = grids or Grids.full()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan = SweepPlan(grids)
    for spec in specs:
        spec.plan(plan, grids)
    t_start = time.perf_counter()
    runner = Runner(workers, dask, progress)
    data: dict = {"grids": grids, "files": [], "claims": [], "timing": {}}
    try:
        res = plan.run(runner)
        data.update(open_loop=res.open_loop, lqg=res.lqg, pcac=res.pcac)
        data["timing"].update(res.timing)
        for spec in specs:
            files, extra = spec.plot(out, grids, res)
            data["files"] += files
            data.update(extra)
        data["claims"] = judge_claims(out, names, res)
        data["timing"]["total_s"] = time.perf_counter() - t_start
        data["sweeps"] = runner.sweeps
        data["where"] = runner.where
        data["files"].append(write_summary(out, names, data, res.wn0, res.wp))
    finally:
        runner.close()
    return data
