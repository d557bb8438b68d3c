#!/usr/bin/env python3
"""How far is each applied PCAC plan from the exact minimizer? A bound in exact arithmetic.

The cost check of ``bench/qp_accuracy.py`` says the plan's cost is the optimum to round-off;
this says how close the plan itself is to the exact minimizer ``U*`` of the QP (47)-(50) it was
computed for, at every step whose working set is empty (no bound of (49)-(50) active, so
``U* = argmin |M U - b|`` with ``M`` of full column rank). For such a step the gradient
``g = M^T (M U - b)`` of the float plan ``U`` is computed exactly (integers, no rounding), and
since ``g = M^T M (U - U*)``::

    |U - U*|_2 <= |g|_2 / sigma_min(M)^2

(sigma_min from an SVD, relative error ~eps cond(M), taken 1 % smaller). Printed per T_s and
finish: the steps with an empty working set, the largest and the median of the bound
``|U - U*| / |U|`` and the step of the largest. ``--finish qr`` runs the same scenario with the
one-pass snap switched off (``MPCQP.snap = False``), so every plan comes from the QR finish;
each run is its own trajectory.

    .venv/bin/python bench/move_error_bound.py                       # T_s 0.25 and 5, both
    .venv/bin/python bench/move_error_bound.py --sample-intervals 0.25 --finish snap

Besides the bound, the error itself, ``U - U* = (M^T M)^{-1} g`` from the exact ``g`` (an
estimate good to about eps cond(M)^2 relative), of the first move (the one applied) and of
the plan. Prints numbers; not a test (``test/test_qp_lsq.py`` uses :func:`relative_error_bound`).
"""
from __future__ import annotations

import argparse
import math
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

CONFIG = Path(__file__).resolve().parents[1] / "config" / "pcac_ts0.25.yaml"


def _exact_ints(v: np.ndarray) -> tuple[list[int], int]:
    """``v`` as integers ``n_i`` and one exponent ``E`` with ``v_i = n_i 2^-E`` exactly."""
    ratios = [float(x).as_integer_ratio() for x in np.ravel(v)]
    E = max(d.bit_length() - 1 for _, d in ratios)
    return [n << (E - (d.bit_length() - 1)) for n, d in ratios], E


def exact_gradient(M: np.ndarray, b: np.ndarray, U: np.ndarray) -> tuple[list[int], int]:
    """``g = M^T (M U - b)`` of the float data, exactly: integers ``n_j`` and one exponent
    ``E`` with ``g_j = n_j 2^-E``."""
    rows, cols = M.shape
    nM, eM = _exact_ints(M)
    nU, eU = _exact_ints(U)
    nb, eb = _exact_ints(b)
    K = max(eM + eU, eb)                      # the residual's common exponent
    sMU, sb = K - eM - eU, K - eb
    r = [(sum(nM[i * cols + j] * nU[j] for j in range(cols)) << sMU) - (nb[i] << sb)
         for i in range(rows)]
    return [sum(nM[i * cols + j] * r[i] for i in range(rows)) for j in range(cols)], eM + K


def exact_gradient_norm(M: np.ndarray, b: np.ndarray, U: np.ndarray) -> float:
    """``|M^T (M U - b)|_2`` of the float data, without rounding until the final float (the
    square root of the exact integer sum of squares, scaled by powers of 2 after it, so
    neither underflows nor overflows before the result does)."""
    g, E = exact_gradient(M, b, U)
    squares = sum(x * x for x in g)             # |g|^2 2^(2E), exact
    if squares == 0:
        return 0.0
    shift = max(0, (squares.bit_length() - 106) // 2)   # keep 106 bits: sqrt exact to an ulp
    return math.ldexp(math.sqrt(squares >> (2 * shift)), shift - E)


def free_chains(side: np.ndarray) -> np.ndarray:
    """The working set ``side`` (rows ``[I; D]``, m = 1) as free parameters: ``Z`` (n x nf,
    0/1) with ``U = U_fixed + Z z`` on it. Active move rows link ``U_j`` to ``U_{j-1}`` (row 0 ties ``U_0`` to ``u_k``);
    a chain of links with an active level or row 0 is fixed, any other chain is one free
    parameter (its members shift together)."""
    n = side.size // 2
    sL, sD = side[:n], side[n:]
    chains, start = [], 0
    for j in range(1, n + 1):
        if j == n or sD[j] == 0:
            chains.append(range(start, j))
            start = j
    free = [c for c in chains if not any(sL[i] for i in c) and not (c[0] == 0 and sD[0] != 0)]
    Z = np.zeros((n, len(free)))
    for k, c in enumerate(free):
        Z[list(c), k] = 1.0
    return Z


def plan_error(M: np.ndarray, b: np.ndarray, U: np.ndarray,
               side: np.ndarray | None = None) -> np.ndarray:
    """``U - U*`` from the exact gradient, ``U*`` the exact minimizer on the working set
    ``side`` (default: empty) and ``U`` on it: ``Z (Z^T M^T M Z)^{-1} Z^T g`` by the SVD of
    ``M Z``. Its own relative error is about eps cond(M Z)^2, so it is a measurement (not a
    bound) while cond << 1e8."""
    g, E = exact_gradient(M, b, U)
    if side is None or not side.any():
        Z = np.eye(U.size)
        gz = np.array([float(Fraction(x, 1 << E)) for x in g])
    else:
        Z = free_chains(side)
        if Z.shape[1] == 0:
            return np.zeros_like(U)
        # the reduced gradient summed in integers, exact until the one rounding
        gz = np.array([float(Fraction(sum(g[j] for j in np.flatnonzero(Z[:, k])), 1 << E))
                       for k in range(Z.shape[1])])
    _, s, Vt = np.linalg.svd(M @ Z, full_matrices=False)
    return Z @ (Vt.T @ ((Vt @ gz) / s ** 2))


def relative_error_bound(M: np.ndarray, b: np.ndarray, U: np.ndarray) -> float:
    """Upper bound of ``|U - U*|_2 / |U|_2`` for the unconstrained least-squares minimizer
    ``U*`` of ``|M U - b|^2`` (valid when no bound is active at ``U*``); inf if ``U = 0`` is
    not exactly stationary."""
    sigma_min = 0.99 * float(np.linalg.svd(M, compute_uv=False)[-1])
    gnorm = exact_gradient_norm(M, b, U)
    if sigma_min == 0.0:
        return 0.0 if gnorm == 0.0 else math.inf
    unorm = float(np.linalg.norm(U))
    if unorm == 0.0:
        return 0.0 if gnorm == 0.0 else math.inf
    return gnorm / sigma_min ** 2 / unorm


#: eps cond(M Z)^2 above which plan_error is no measurement (and no refinement is made)
RELIABLE = 1e-3


def reduced_condition(M: np.ndarray, side: np.ndarray) -> float:
    """cond(M Z), Z the free directions of the working set ``side``."""
    Z = free_chains(side) if side.any() else np.eye(M.shape[1])
    return float(np.linalg.cond(M @ Z)) if Z.shape[1] else 1.0


def reliable(M: np.ndarray, side: np.ndarray) -> bool:
    """Whether :func:`plan_error` measures the error on this QP (eps cond(M Z)^2 small)."""
    return np.finfo(float).eps * reduced_condition(M, side) ** 2 < RELIABLE


def refine_to_exact(M: np.ndarray, b: np.ndarray, U: np.ndarray, side: np.ndarray,
                    sweeps: int = 4) -> bool:
    """``U`` moved in place onto the exact minimizer on its working set, to round-off:
    ``U <- U - (U - U*)`` (:func:`plan_error`), until the correction is below an ulp. Only
    where :func:`reliable`; returns whether it was."""
    if not reliable(M, side):
        return False
    for _ in range(sweeps):
        e = plan_error(M, b, U, side)
        U -= e
        if not (np.abs(e) > np.finfo(float).eps * np.abs(U)).any():
            break
    return True


def capture(sample_interval: float, finish: str, duration: float | None = None):
    """``(kept, steps, rms)``: (step, M, b, U, working set) of every verified step of one PCAC
    run, the run's number of QPs and its RMS. ``finish``: ``snap`` (the product), ``qr`` (snap
    off) or ``exact`` (``qr``, and every verified plan moved onto the exact minimizer on its
    working set before it is applied, where :func:`reliable`: a reference trajectory)."""
    from pcac_ros.core import engine
    from pcac_ros.core.scenario import load_scenario_file
    overrides = {"sample_interval": sample_interval}
    if duration is not None:
        overrides.update(duration=duration, score_window=duration / 2)
    params = load_scenario_file(CONFIG, overrides)
    ctrl = engine.build_controller(params)
    qp, original, kept, step = ctrl.qp, ctrl.qp.solve_lsq, [], [0]
    qp.snap = finish == "snap"

    def solve_lsq(M, b, u_k):
        res = original(M, b, u_k)
        if res.status == "exact" and qp.last_side is not None:
            side = qp.last_side.copy()
            if finish == "exact":
                refine_to_exact(M, b, res.U, side)   # res.U is the controller's last_U too
            kept.append((step[0], np.array(M, float), np.array(b, float), res.U.copy(), side))
        step[0] += 1
        return res
    qp.solve_lsq = solve_lsq
    run = engine.simulate(engine.build_plant(params), engine.build_disturbance(params), ctrl,
                          params["duration"], params["score_window"],
                          noise=engine.build_noise(params))      # as engine.run_scenario
    return kept, step[0], run.rms


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sample-intervals", type=float, nargs="+", default=[0.25, 5.0])
    ap.add_argument("--finish", choices=("snap", "qr", "exact", "all"), default="all",
                    help="snap: the product as it runs; qr: the snap switched off; exact: qr "
                         "with every verified plan moved onto the exact minimizer on its "
                         "working set (a reference trajectory)")
    ap.add_argument("--duration", type=float, help="run length in s (default: the config's)")
    args = ap.parse_args(argv)
    finishes = ("snap", "qr", "exact") if args.finish == "all" else (args.finish,)
    print("per T_s and finish, over the verified steps: cond(M Z) (Z: the working set's free "
          "directions), the bound of |U - U*|/|U| (steps with an empty working set), and, over "
          f"the steps with eps cond(M Z)^2 < {RELIABLE:g} ('meas.'), the error itself of "
          "u_{k+1} (the move applied) and of U, relative")
    print(f"{'T_s':>6} {'finish':>6} {'steps':>6} {'exact':>6} {'empty':>6} {'meas.':>6} "
          f"{'cond max':>9} "
          f"{'bound max':>9} {'u1 max':>9} {'u1 med':>9} {'U max':>9} {'U med':>9} "
          f"{'u1 worst at':>11} {'RMS':>21} {'s':>4}")
    for ts in args.sample_intervals:
        for finish in finishes:
            t0 = time.perf_counter()
            kept, total, rms = capture(ts, finish, args.duration)
            if not kept:
                print(f"{ts:6g} {finish:>6} {total:6d} {0:6d}")
                continue
            bound, u1, plan, cond, worst_at = [], [], [], [], []
            for k, M, b, U, side in kept:
                if not side.any():
                    bound.append(relative_error_bound(M, b, U))
                cond.append(reduced_condition(M, side))
                if np.finfo(float).eps * cond[-1] ** 2 >= RELIABLE:
                    continue
                e = plan_error(M, b, U, side)
                u1.append(abs(e[0]) / abs(U[0]) if U[0] else (0.0 if e[0] == 0 else np.inf))
                plan.append(float(np.linalg.norm(e) / np.linalg.norm(U)) if U.any() else 0.0)
                worst_at.append(k)
            u1 = np.array(u1 or [np.nan])
            plan = np.array(plan or [np.nan])
            print(f"{ts:6g} {finish:>6} {total:6d} {len(kept):6d} {len(bound):6d} "
                  f"{len(worst_at):6d} {max(cond):9.2e} {max(bound, default=0.0):9.2e} "
                  f"{u1.max():9.2e} {np.median(u1):9.2e} {plan.max():9.2e} "
                  f"{np.median(plan):9.2e} "
                  f"{worst_at[int(np.argmax(u1))] if worst_at else -1:11d} {rms!r:>21} "
                  f"{time.perf_counter() - t0:4.0f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
