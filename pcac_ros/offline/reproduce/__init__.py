"""``pcac-ros reproduce``: the paper's figures (and one beyond it) in one command.

``pcac-ros reproduce fig3|fig4|fig5|fig6|fig3-pcac|identification|all [...] [--out DIR]
[--workers N] [--dask ADDRESS] [--quick] [--ensemble K]`` writes, per figure, ``<fig>.png``
(matplotlib Agg) and
``<fig>.csv`` (the plotted numbers, floats in ``repr`` form so they read back bit for bit), and
``summary.md`` with the key numbers and, for each of the paper's claims, the criterion, the
numbers behind it and HOLDS / DOES NOT HOLD. docs/reproduction.md describes the figures,
grids and criteria.

Sweeps run as independent tasks (pure functions of their parameters) on local processes
(:class:`concurrent.futures.ProcessPoolExecutor`, ``--workers``, default ``os.cpu_count()``) or
on an existing Dask cluster (``--dask ADDRESS``); the numbers do not depend on where a task ran.

Exit codes: 0 figures written (whatever the claims' verdicts); 1 a run-time failure (e.g. Dask
not installed or its scheduler unreachable); 2 bad command line.

Modules
-------
sweeps
    Grids, the picklable tasks, the process / Dask :class:`Runner`, the sweeps and their plan.
figures
    CSV write / read and the plots.
claims
    The claims' fixed criteria, their judgement from the CSV files, ``summary.md``.
run
    The table of figures (:data:`FIGURE_SPECS`) and :func:`reproduce`.
command
    The ``pcac-ros reproduce`` parser and entry point.
"""
from __future__ import annotations

from .claims import (
                     CLAIM_TEXT,
                     NEAR_ALPHA,
                     NEAR_ANGLE,
                     NEAR_CIRCLE,
                     NEAR_ZERO,
                     SUPPRESS_FRACTION,
                     Claim,
                     claim4,
                     claim5,
                     claims_from_lqg,
                     fig4_members,
                     mechanism_section,
                     write_summary,
)
from .command import add_reproduce_parser, cmd_reproduce
from .figures import (
                     FIG3_COLUMNS,
                     FIG3P_COLUMNS,
                     FIG4_COLUMNS,
                     FIG5_COLUMNS,
                     FIG6_COLUMNS,
                     IDENT_COLUMNS,
                     figure3,
                     figure3_pcac,
                     figure4,
                     figure5,
                     figure6,
                     figure_identification,
                     identification_points,
                     read_csv,
                     write_csv,
)
from .run import FIGURE_SPECS, FIGURES, FigureSpec, judge_claims, reproduce
from .sweeps import (
                     DEFAULT_ENSEMBLE,
                     ENSEMBLE_STEP,
                     N_HAT_RULES,
                     NYQUIST_TS,
                     PAPER_TS,
                     Grids,
                     ReproduceError,
                     Runner,
                     SweepPlan,
                     SweepResults,
                     base_params,
                     identified_model,
                     lqg_chunk,
                     open_loop_point,
                     pcac_key,
                     pcac_point,
                     sweep_lqg,
                     sweep_open_loop,
                     sweep_pcac,
)

__all__ = [
    "DEFAULT_ENSEMBLE", "ENSEMBLE_STEP", "IDENT_COLUMNS", "N_HAT_RULES", "fig4_members",
    "figure_identification", "identification_points", "mechanism_section", "pcac_key",
    "CLAIM_TEXT", "FIG3P_COLUMNS", "FIG3_COLUMNS", "FIG4_COLUMNS", "FIG5_COLUMNS",
    "FIG6_COLUMNS", "FIGURES", "FIGURE_SPECS", "NEAR_ALPHA", "NEAR_ANGLE", "NEAR_CIRCLE",
    "NEAR_ZERO", "NYQUIST_TS", "PAPER_TS", "SUPPRESS_FRACTION", "Claim", "FigureSpec", "Grids",
    "ReproduceError", "Runner", "SweepPlan", "SweepResults", "add_reproduce_parser",
    "base_params", "claim4", "claim5", "claims_from_lqg", "cmd_reproduce", "figure3",
    "figure3_pcac", "figure4", "figure5", "figure6", "identified_model", "judge_claims",
    "lqg_chunk", "open_loop_point", "pcac_point", "read_csv", "reproduce", "sweep_lqg",
    "sweep_open_loop", "sweep_pcac", "write_csv", "write_summary",
]
