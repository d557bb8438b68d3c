"""The ``pcac-ros reproduce`` subcommand: its parser and its entry point."""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from pcac_ros.base import EXIT_FAILURE, EXIT_OK, EXIT_USAGE, CommandError

from .run import FIGURES, reproduce
from .sweeps import DEFAULT_ENSEMBLE, ENSEMBLE_STEP, Grids, ReproduceError


def cmd_reproduce(args) -> int:
    """Run ``pcac-ros reproduce``; exit 0 once the files are written, whatever the verdicts.

    Raises
    ------
    CommandError
        ``EXIT_USAGE`` for ``--workers`` < 1, ``EXIT_FAILURE`` for a :class:`ReproduceError`.
    """
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers must be >= 1, got {args.workers}", EXIT_USAGE)
    if args.ensemble is not None and args.ensemble < 1:
        raise CommandError(f"--ensemble must be >= 1, got {args.ensemble}", EXIT_USAGE)
    grids = Grids.quick() if args.quick else Grids.full()
    if args.ensemble is not None:
        grids = dataclasses.replace(grids, ensemble=args.ensemble)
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


def add_reproduce_parser(sub) -> None:
    """Add ``reproduce`` to the ``pcac-ros`` subparsers ``sub``."""
    p = sub.add_parser("reproduce", help="the paper's figures (PNG + CSV) and summary.md",
                       description="Compute the paper's Fig. 3-6 (and fig3-pcac, PCAC under "
                       "true-plant frequency error, and identification, why PCAC fails at "
                       "small T_s) as PNG + CSV with summary.md stating "
                       "whether each of the paper's claims holds. Exit 0 when the files are "
                       "written, whatever the verdicts.")
    p.add_argument("figures", nargs="+", choices=FIGURES + ("all",), metavar="FIGURE",
                   help=", ".join(FIGURES) + " or all (several allowed); identification: "
                   "the diagnostic of claim 4 below T_s = 0.016 (model vs true step response, "
                   "VRF forgetting)")
    p.add_argument("--ensemble", type=int, metavar="K",
                   help=f"Fig. 4: K runs per T_s, member j with theta_0 scaled by "
                        f"1 + {ENSEMBLE_STEP:g} j (j = 0 unperturbed); median and min-max band "
                        f"(default {DEFAULT_ENSEMBLE})")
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
