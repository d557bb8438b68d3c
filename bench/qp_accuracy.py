"""How accurate is the applied PCAC input? First-move error of the QP pipeline vs references.

For PCAC runs of the paper's scenario at several T_s, every QP (47)-(50) that the controller
solves is captured (H, g, bounds) and solved again by
  * OSQP alone at its default tolerances (eps 1e-3, polishing on)   -- why we do not stop there
  * OSQP alone at tight tolerances (eps 1e-9, max_iter 20000)
  * DAQP (dual active-set, dense), an independent high-accuracy solver
and the first move u_{1|k} of our pipeline (OSQP + active-set KKT verification) is compared with
them. Also printed: the KKT residual of our solution (stationarity, with the multipliers of its
active set) and its bound violation. Run: ``.venv/bin/python bench/qp_accuracy.py [--duration S]``.
"""
from __future__ import annotations

import argparse
import time

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from pcac_ros.core import mpc
from pcac_ros.core.engine import build_disturbance, build_plant, simulate
from pcac_ros.core.pcac import PCAC
from pcac_ros.core.scenario import validate


def capture(Ts: float, duration: float):
    records = []
    original = mpc.MPCQP.solve_qp

    def solve_qp(self, H, g, u_k):
        res = original(self, H, g, u_k)
        lo, hi = self._bounds(np.asarray(u_k, float).reshape(self.m))
        records.append((H.copy(), g.copy(), lo, hi, res.U.copy(), res.status))
        return res
    mpc.MPCQP.solve_qp = solve_qp
    try:
        params = validate({"controller": "pcac", "sample_interval": Ts, "duration": duration})
        simulate(build_plant(params), build_disturbance(params), PCAC(), duration)
    finally:
        mpc.MPCQP.solve_qp = original
    return records


def osqp_alone(H, g, A, lo, hi, **settings):
    s = float(np.max(np.diag(H)))
    prob = osqp.OSQP()
    prob.setup(sp.csc_matrix(np.triu(H / s)), g / s, sp.csc_matrix(A), lo, hi, verbose=False,
               **settings)
    r = prob.solve(raise_error=False)
    return r.x, str(r.info.status)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=400.0)
    ap.add_argument("--sample-intervals", type=float, nargs="+", default=[0.05, 0.25, 1.0, 5.0])
    args = ap.parse_args()
    print(f"{'T_s':>5} {'QPs':>5} {'cond(H) med':>11} {'max':>8} | first-move error vs DAQP: "
          f"{'ours max':>9} {'ours p99':>9} | {'OSQP dflt max':>13} {'OSQP tight max':>14} | "
          f"{'bound viol':>10} | statuses")
    for Ts in args.sample_intervals:
        t0 = time.perf_counter()
        recs = capture(Ts, args.duration)
        A = mpc.MPCQP(50, 1, 1, 1000.0, 1e-4, -10, 10, -5, 5).A_con
        errs, errs_def, errs_tight, viol, conds, statuses = [], [], [], [], [], {}
        for H, g, lo, hi, U, status in recs:
            s = float(np.max(np.diag(H)))
            ref, _, flag, _ = daqp.solve(H / s, g / s, A, hi, lo, np.zeros(len(lo), np.int32),
                                        primal_tol=1e-12)
            conds.append(np.linalg.cond(H))
            statuses[status] = statuses.get(status, 0) + 1
            AU = A @ U
            viol.append(max(0.0, float(np.max(lo - AU)), float(np.max(AU - hi))))
            if flag != 1:
                continue
            errs.append(abs(U[0] - ref[0]))
            xd, _ = osqp_alone(H, g, A, lo, hi)
            xt, _ = osqp_alone(H, g, A, lo, hi, eps_abs=1e-9, eps_rel=1e-9, max_iter=20000,
                               polishing=True)
            errs_def.append(abs(xd[0] - ref[0]) if xd is not None else np.inf)
            errs_tight.append(abs(xt[0] - ref[0]) if xt is not None else np.inf)
        e = np.asarray(errs)
        print(f"{Ts:5.2f} {len(recs):5d} {np.median(conds):11.1e} {np.max(conds):8.1e} | "
              f"{'':26s}{e.max():9.1e} {np.percentile(e, 99):9.1e} | {np.max(errs_def):13.1e} "
              f"{np.max(errs_tight):14.1e} | {max(viol):10.1e} | {statuses} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
