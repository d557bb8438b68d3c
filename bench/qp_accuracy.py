"""How good is the applied PCAC plan? Its cost against an independent, verified optimum.

For PCAC runs of the paper's scenario (``config/pcac_ts0.25.yaml`` defaults, ``sample_interval``
overridden) every QP (47)-(50) the controller solves is captured (its ``M``, ``b``, ``u_k``:
:meth:`pcac_ros.core.mpc.MPCQP.solve_lsq` is wrapped) together with the plan it applied and its
status. Each QP is checked against the least-squares form written out here

    min |M U - b|^2,  M = [sqrt(q) T; sqrt(r) D],  b = [-sqrt(q) Gamma x; sqrt(r) E u_k]

and solved again by the reference, from another solver family than the pipeline's active-set
methods: Clarabel (interior point, test/bench-only dependency) on the second-order cone form
``min t s.t. |M U - b| <= t`` (no squared Hessian), tolerances 1e-12, then *polished*: the
bounds Clarabel finds active (slack < dual) are imposed as equalities and the least-squares
problem on them is solved with an SVD null space (scipy; bounds it violates are added), and
that point is accepted as the
reference only if it is feasible (1e-9) and its multipliers (non-negative least squares on the
sign-adjusted active rows) make it stationary. Clarabel is also run on the QP form with
``P = M^T M`` scaled to unit diagonal maximum (squared conditioning, but it resolves U where the
residual is so large that U changes ``|M U - b|`` below the SOC form's relative tolerance), and
polished the same way; the cheapest verified point is the reference. If neither verifies, the
cheapest feasible raw Clarabel point is, and the step is counted in ``ref unverified``.

Printed per T_s: the status counts, cond(M) range, the largest relative cost excess
``(J - J_ref) / J_ref`` of the applied plan (``J = |M U - b|^2``) and how many steps exceed 1e-9,
the largest ``(J_ref - J) / J`` (the reference above ours: must be round-off, or it is not the
reference), the largest first-move difference where cond(M) < 1e10 and overall, and the largest
bound violation of the applied plan. Run: ``.venv/bin/python bench/qp_accuracy.py``
(``--sample-intervals``, ``--duration``; 4-6 min for the default six runs of 400 s, most of it
Clarabel on the 8000 QPs at T_s = 0.05).
"""
from __future__ import annotations

import argparse
import time
from collections import Counter

import clarabel
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.optimize import nnls

from pcac_ros.core import mpc
from pcac_ros.core.engine import build_disturbance, build_plant, simulate
from pcac_ros.core.pcac import PCAC
from pcac_ros.core.scenario import validate

Q, R, U_MAX, DU_MAX, ELL = 1000.0, 1e-4, 10.0, 5.0, 50


def capture(Ts: float, duration: float):
    """Every QP of a PCAC run, at the one entry all of them pass
    (:meth:`pcac_ros.core.mpc.MPCQP.solve_lsq`): (M, b, u_k, applied plan U, status)."""
    records = []
    original = mpc.MPCQP.solve_lsq

    def solve_lsq(self, M, b, u_k):
        res = original(self, M, b, u_k)
        records.append((np.array(M, float), np.array(b, float),
                        np.array(u_k, float).reshape(-1), res.U.copy(), res.status))
        return res
    mpc.MPCQP.solve_lsq = solve_lsq
    try:
        params = validate({"controller": "pcac", "sample_interval": Ts, "duration": duration})
        simulate(build_plant(params), build_disturbance(params), PCAC(), duration)
    finally:
        mpc.MPCQP.solve_lsq = original
    return records


def least_squares_form(free, T, u_k):
    """M, b, and the rows A = [I; D] with bounds lo <= A U <= hi, written out from (47)-(50)."""
    n = T.shape[1]
    D = np.eye(n) - np.eye(n, k=-1)
    M = np.vstack([np.sqrt(Q) * T, np.sqrt(R) * D])
    b = np.concatenate([-np.sqrt(Q) * free, np.sqrt(R) * np.r_[u_k, np.zeros(n - 1)]])
    A = np.vstack([np.eye(n), D])
    lo = np.r_[np.full(n, -U_MAX), np.full(n, -DU_MAX)]
    hi = np.r_[np.full(n, U_MAX), np.full(n, DU_MAX)]
    lo[n] += u_k[0]
    hi[n] += u_k[0]
    return M, b, A, lo, hi


def checked_form(M, b, u_k):
    """The controller's ``M, b`` with the rows and bounds of (47)-(50), after checking that
    they are (48) written out here: the prediction's ``T`` (lower-triangular Toeplitz, zero
    diagonal, (46)) and ``Gamma x`` are read off the top rows and the whole form is rebuilt
    from them (equal to round-off of the division by sqrt(q))."""
    n = M.shape[1]
    T, free = M[:n] / np.sqrt(Q), -b[:n] / np.sqrt(Q)
    assert np.array_equal(np.tril(T, -1), T), "T is not strictly lower triangular"
    assert all(np.ptp(np.diagonal(T, -d)) == 0 for d in range(1, n)), "T is not Toeplitz"
    M_w, b_w, A, lo, hi = least_squares_form(free, T, u_k)
    np.testing.assert_allclose(M, M_w, rtol=4e-16, atol=0)
    np.testing.assert_allclose(b, b_w, rtol=4e-16, atol=0)
    return M, b, A, lo, hi


def _clarabel(P, q, Ac, bc, cones, tol):
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol
    st.tol_ktratio = 1e-10
    st.max_iter = 500
    st.presolve_enable = False
    return clarabel.DefaultSolver(P, q, Ac, bc, cones, st).solve()


def clarabel_socp(M, b, A, lo, hi, tol=1e-12):
    """Clarabel on ``min t s.t. |M U - b| <= t, lo <= A U <= hi``: (U, s, z, status)."""
    rows, n = M.shape
    nc = A.shape[0]
    zero_col = sp.csc_matrix((nc, 1))
    Ac = sp.vstack([sp.hstack([sp.csc_matrix(A), zero_col]),
                    sp.hstack([sp.csc_matrix(-A), zero_col]),
                    sp.hstack([sp.csc_matrix((1, n)), sp.csc_matrix(-np.ones((1, 1)))]),
                    sp.hstack([sp.csc_matrix(-M), sp.csc_matrix((rows, 1))])]).tocsc()
    bc = np.concatenate([hi, -lo, [0.0], -b])
    q = np.zeros(n + 1)
    q[-1] = 1.0
    cones = [clarabel.NonnegativeConeT(2 * nc), clarabel.SecondOrderConeT(rows + 1)]
    sol = _clarabel(sp.csc_matrix((n + 1, n + 1)), q, Ac, bc, cones, tol)
    return np.asarray(sol.x)[:n], np.asarray(sol.s)[:2 * nc], np.asarray(sol.z)[:2 * nc], \
        str(sol.status)


def clarabel_qp(M, b, A, lo, hi, tol=1e-12):
    """Clarabel on ``min 1/2 U^T P U + c^T U``, ``P = M^T M / s``, ``c = -M^T b / s``.

    ``s = max diag(M^T M)``. Squares cond(M), but resolves U where the SOC form cannot: when
    the residual is large, the part of ``|M U - b|`` that U changes is below the SOC
    objective's relative tolerance (early steps, T ~ 0 and ``|b|`` ~ 1e4).
    """
    P = M.T @ M
    s = float(P.diagonal().max())
    Ac = sp.vstack([sp.csc_matrix(A), sp.csc_matrix(-A)]).tocsc()
    sol = _clarabel(sp.csc_matrix(np.triu(P / s)), -(M.T @ b) / s, Ac, np.concatenate([hi, -lo]),
                    [clarabel.NonnegativeConeT(2 * A.shape[0])], tol)
    return np.asarray(sol.x), np.asarray(sol.s), np.asarray(sol.z), str(sol.status)


def polish(M, b, A, lo, hi, U_ip, s, z, max_added: int = 10):
    """Least squares on the bounds the interior point finds active; None unless verified.

    Active: slack below the dual (``s < z``) or within 1e-7 of the bound at its point. Bounds
    that the equality-constrained solution then violates are added (most violated first, at
    most ``max_added``): weakly active bounds (multiplier ~ slack ~ 1e-5) are ambiguous to the
    interior point. Verified: feasible to 1e-9 and stationary,
    ``M^T (M U - b) + A_W^T mu = 0`` with the signs of ``mu`` enforced (non-negative least
    squares), to 1e-12 of ``max_j |M_j|_1 (|M U - b| + sum_j |M_j|_1 |U_j| + |b|)``.
    """
    nc = A.shape[0]
    AU = A @ U_ip
    scale = 1.0 + np.maximum(abs(lo), abs(hi))
    up = (s[:nc] < z[:nc]) | (hi - AU < 1e-7 * scale)
    dn = ((s[nc:] < z[nc:]) | (AU - lo < 1e-7 * scale)) & ~up
    for _ in range(max_added + 1):
        W = np.flatnonzero(up | dn)
        c = np.where(up[W], hi[W], lo[W])
        if W.size:
            AW = A[W]
            U0 = np.linalg.lstsq(AW, c, rcond=None)[0]
            N = sla.null_space(AW)
        else:
            U0, N = np.zeros(M.shape[1]), np.eye(M.shape[1])
        U = U0 + N @ np.linalg.lstsq(M @ N, b - M @ U0, rcond=None)[0] if N.size else U0
        AU = A @ U
        viol = np.maximum(lo - AU, AU - hi) / scale
        j = int(np.argmax(viol))
        if viol[j] <= 1e-9:
            break
        (up if AU[j] > hi[j] else dn)[j] = True
    else:
        return None
    side = np.where(up[W], 1.0, -1.0)
    r = M @ U - b
    g = M.T @ r
    if W.size:
        cols = A[W].T * side
        mu, _ = nnls(cols, -g, maxiter=50 * W.size)
        res = g + cols @ mu
    else:
        res = g
    colsum = np.abs(M).sum(0)
    size = colsum.max() * (np.linalg.norm(r) + colsum @ np.abs(U) + np.linalg.norm(b))
    return U if np.abs(res).max() <= 1e-12 * size else None


def reference(M, b, A, lo, hi):
    """The reference: the cheapest verified polished point of Clarabel's two forms, else the
    cheapest feasible (1e-9) raw one. Returns ``(U_ref, verified)``."""
    scale = 1.0 + np.maximum(abs(lo), abs(hi))
    J = lambda U: float(np.sum((M @ U - b) ** 2))
    polished, raw = [], []
    for form in (clarabel_socp, clarabel_qp):
        U, s, z, _ = form(M, b, A, lo, hi)
        Up = polish(M, b, A, lo, hi, U, s, z)
        if Up is not None:
            polished.append(Up)
        AU = A @ U
        if np.isfinite(U).all() and not ((AU < lo - 1e-9 * scale).any()
                                         or (AU > hi + 1e-9 * scale).any()):
            raw.append(U)
    if polished:
        return min(polished, key=J), True
    if raw:
        return min(raw, key=J), False
    return clarabel_socp(M, b, A, lo, hi)[0], False       # no feasible point: flagged


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=400.0)
    ap.add_argument("--sample-intervals", type=float, nargs="+",
                    default=[0.05, 0.25, 0.5, 1.0, 2.0, 5.0])
    args = ap.parse_args()
    print(f"{'T_s':>5} {'QPs':>5} | {'cond(M) min':>11} {'med':>8} {'max':>8} | "
          f"{'excess max':>10} {'>1e-9':>5} {'ref above':>9} {'ref unver':>9} | "
          f"{'du1 c<1e10':>10} {'du1 all':>8} | {'bound viol':>10} | statuses")
    for Ts in args.sample_intervals:
        t0 = time.perf_counter()
        recs = capture(Ts, args.duration)
        conds, excess, above, du_ok, du_all, viol = [], [], [], [], [], []
        unverified, statuses = 0, Counter()
        for M, b, u_k, U, status in recs:
            statuses[status] += 1
            M, b, A, lo, hi = checked_form(M, b, u_k)
            cond = np.linalg.cond(M)
            Ur, verified = reference(M, b, A, lo, hi)
            unverified += not verified
            J, Jr = float(np.sum((M @ U - b) ** 2)), float(np.sum((M @ Ur - b) ** 2))
            tiny = 1e-300
            excess.append((J - Jr) / max(Jr, tiny))
            above.append((Jr - J) / max(J, tiny))
            (du_ok if cond < 1e10 else du_all).append(abs(U[0] - Ur[0]))
            conds.append(cond)
            AU = A @ U
            viol.append(max(0.0, float(np.max(lo - AU)), float(np.max(AU - hi))))
        excess, conds = np.asarray(excess), np.asarray(conds)
        du_all = du_all + du_ok
        print(f"{Ts:5.2f} {len(recs):5d} | {conds.min():11.1e} {np.median(conds):8.1e} "
              f"{conds.max():8.1e} | {excess.max():10.1e} {int(np.sum(excess > 1e-9)):5d} "
              f"{max(above):9.1e} {unverified:9d} | {max(du_ok, default=0.0):10.1e} "
              f"{max(du_all):8.1e} | {max(viol):10.1e} | {dict(statuses)} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
