"""Block observable canonical realization (37)-(42), prediction (43)-(46), and the QP (47)-(50).

References are independent: the ARX recursion (24) run by hand, closed-form unconstrained
minimizers (``np.linalg.solve``), DAQP (a dense active-set solver) and a KKT check written here.
"""
from pathlib import Path

import daqp
import numpy as np
import pytest
from scipy.optimize import nnls
from scipy.signal import cont2discrete

from pcac_ros.core.mpc import MPCQP, STATUSES
from pcac_ros.core.plant import paper_plant
from pcac_ros.core.realization import (
    block_observable_realization,
    markov_parameters,
    prediction_matrices,
    state_estimate,
)


# --- ARX helpers (independent of realization.py) ------------------------------------------------
def random_arx(rng, n, p, m, radius=0.9):
    """Random ARX coefficients F (n,p,p), G (n,p,m) with a stable AR part."""
    if p == 1:
        # AR polynomial from random roots inside |z| < radius (conjugate pairs + a real root)
        roots = []
        while len(roots) < n - 1:
            z = radius * np.sqrt(rng.random()) * np.exp(1j * np.pi * rng.random())
            roots += [z, np.conj(z)]
        if len(roots) < n:
            roots.append(radius * rng.uniform(-1, 1))
        a = np.real(np.poly(roots[:n]))
        return a[1:].reshape(n, 1, 1), rng.standard_normal((n, 1, m))
    while True:
        F = 0.4 * rng.standard_normal((n, p, p))
        G = rng.standard_normal((n, p, m))
        comp = np.zeros((n * p, n * p))
        for i in range(n):
            comp[:p, i * p:(i + 1) * p] = -F[i]
        comp[p:, :-p] = np.eye((n - 1) * p)
        if np.abs(np.linalg.eigvals(comp)).max() < radius:
            return F, G


def arx_simulate(F, G, y_hist, u_hist, u_future):
    """Run y_k = -sum F_i y_{k-i} + sum G_i u_{k-i} forward.

    y_hist, u_hist: oldest first, lists of vectors (the past, including the current y_k, u_k);
    u_future: inputs applied after u_k. Returns the predicted outputs y_{k+1}, y_{k+2}, ...
    (one more than len(u_future))."""
    n = F.shape[0]
    ys, us = list(y_hist), list(u_hist)
    out = []
    for j in range(len(u_future) + 1):
        y = np.zeros(F.shape[1])
        for i in range(1, n + 1):
            y += -F[i - 1] @ ys[-i] + G[i - 1] @ us[-i]
        out.append(y)
        ys.append(y)
        if j < len(u_future):
            us.append(u_future[j])
    return np.array(out)


def arx_impulse_response(F, G, count):
    """Markov parameters by the ARX recursion with an impulse on each input channel."""
    n, p, m = F.shape[0], F.shape[1], G.shape[2]
    H = np.zeros((count, p, m))
    for ch in range(m):
        K = count + 1
        u = np.zeros((K, m))
        u[0, ch] = 1.0
        y = np.zeros((K, p))
        for k in range(K):
            for i in range(1, n + 1):
                if k - i >= 0:
                    y[k] += -F[i - 1] @ y[k - i] + G[i - 1] @ u[k - i]
        H[:, :, ch] = y[1:]
    return H


# --- realization --------------------------------------------------------------------------------
@pytest.mark.parametrize("n,p,m", [(1, 1, 1), (4, 1, 1), (20, 1, 1), (3, 2, 2), (2, 2, 1)])
def test_realization_structure_and_impulse_response(n, p, m):
    rng = np.random.default_rng(n * 10 + p * 3 + m)
    F, G = random_arx(rng, n, p, m)
    A, B, C = block_observable_realization(F, G)
    assert A.shape == (n * p, n * p) and B.shape == (n * p, m) and C.shape == (p, n * p)
    # (41)-(42) block by block
    for i in range(n):
        np.testing.assert_array_equal(A[i * p:(i + 1) * p, :p], -F[i])
        np.testing.assert_array_equal(B[i * p:(i + 1) * p], G[i])
        for j in range(1, n):
            blk = A[i * p:(i + 1) * p, j * p:(j + 1) * p]
            np.testing.assert_array_equal(blk, np.eye(p) if j == i + 1 else 0)
    np.testing.assert_array_equal(C, np.hstack([np.eye(p)] + [np.zeros((p, p))] * (n - 1)))
    # impulse response of (A, B, C) equals the ARX model's
    count = 3 * n + 5
    H_ref = arx_impulse_response(F, G, count)
    H = markov_parameters(A, B, C, count)
    Hm = np.stack([C @ np.linalg.matrix_power(A, i) @ B for i in range(count)])
    # the AR recursion of a 20th-order polynomial amplifies round-off: scale the tolerance
    tol = 1e-12 * max(1.0, np.abs(F).max()) ** 2 * count * max(1.0, np.abs(H_ref).max())
    np.testing.assert_allclose(H, H_ref, rtol=0, atol=tol)
    np.testing.assert_allclose(Hm, H_ref, rtol=0, atol=tol)


@pytest.mark.parametrize("n,p,m", [(1, 1, 1), (5, 1, 1), (20, 1, 1), (3, 2, 2)])
def test_state_estimate_gives_one_step_prediction(n, p, m):
    """(37)-(40): C_hat (A_hat x_hat_k + B_hat u_k) = y_hat_{k+1} of (24), and x_hat_{1,k} = y_k."""
    rng = np.random.default_rng(100 + n)
    F, G = random_arx(rng, n, p, m)
    A, B, C = block_observable_realization(F, G)
    for _ in range(5):
        y_hist = list(rng.standard_normal((n + 1, p)))     # y_{k-n} .. y_k (oldest first)
        u_hist = list(rng.standard_normal((n + 1, m)))     # u_{k-n} .. u_k
        y_k, u_k = y_hist[-1], u_hist[-1]
        y_past = np.array(y_hist[-2::-1])                   # newest first: y_{k-1} .. y_{k-n}
        u_past = np.array(u_hist[-2::-1])
        x_hat = state_estimate(F, G, y_k, y_past, u_past)
        np.testing.assert_array_equal(x_hat[:p], y_k)
        x1 = A @ x_hat + B @ u_k
        y_next = arx_simulate(F, G, y_hist, u_hist, [])[0]
        np.testing.assert_allclose(C @ x1, y_next, rtol=1e-12, atol=1e-12)
        # (40) entry by entry
        for i in range(2, n + 1):
            xi = sum(-F[i + j - 2] @ y_past[j - 1] + G[i + j - 2] @ u_past[j - 1]
                     for j in range(1, n - i + 2))
            np.testing.assert_allclose(x_hat[(i - 1) * p:i * p], xi, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("n,p,m,ell", [(4, 1, 1, 12), (20, 1, 1, 50), (3, 2, 2, 8)])
def test_prediction_matrices_equal_arx_multistep_simulation(n, p, m, ell):
    """(43): Gamma x_{1|k} + T U equals y_{k+1} .. y_{k+ell} of the ARX model driven by the
    future inputs U = (u_{k+1}, .., u_{k+ell})."""
    rng = np.random.default_rng(200 + n + ell)
    F, G = random_arx(rng, n, p, m)
    A, B, C = block_observable_realization(F, G)
    Gamma, T = prediction_matrices(A, B, C, ell)
    assert Gamma.shape == (ell * p, n * p) and T.shape == (ell * p, ell * m)
    y_hist = list(rng.standard_normal((n + 1, p)))
    u_hist = list(rng.standard_normal((n + 1, m)))
    x_hat = state_estimate(F, G, y_hist[-1], np.array(y_hist[-2::-1]), np.array(u_hist[-2::-1]))
    x1 = A @ x_hat + B @ u_hist[-1]
    U = rng.standard_normal((ell, m))
    Y_ref = arx_simulate(F, G, y_hist, u_hist, list(U[:-1]))       # ell outputs
    Y = Gamma @ x1 + T @ U.reshape(-1)
    np.testing.assert_allclose(Y, Y_ref.reshape(-1), rtol=1e-9, atol=1e-10)
    # Gamma rows are C A^{i-1} (45)
    for i in range(ell):
        np.testing.assert_allclose(Gamma[i * p:(i + 1) * p], C @ np.linalg.matrix_power(A, i),
                                   rtol=1e-10, atol=1e-12)
    # T: block lower-triangular Toeplitz, zero first block row, row i = [H_{i-1} .. H_1 0 .. 0]
    H = arx_impulse_response(F, G, ell)
    for i in range(ell):
        for j in range(ell):
            blk = T[i * p:(i + 1) * p, j * m:(j + 1) * m]
            if j >= i:
                np.testing.assert_array_equal(blk, 0.0)
            else:
                np.testing.assert_allclose(blk, H[i - j - 1], rtol=1e-10, atol=1e-12)


# --- QP -----------------------------------------------------------------------------------------
def paper_T(ts, ell=50):
    """A realistic T: Markov parameters of the paper plant's ZOH model (SciPy)."""
    pl = paper_plant()
    Ad, Bd, Cd, _, _ = cont2discrete((pl.A, pl.B, pl.C, np.zeros((1, 1))), ts, method="zoh")
    H = [Cd @ np.linalg.matrix_power(Ad, i) @ Bd for i in range(ell)]
    T = np.zeros((ell, ell))
    for i in range(1, ell):
        for j in range(i):
            T[i, j] = H[i - j - 1][0, 0]
    Gamma = np.vstack([Cd @ np.linalg.matrix_power(Ad, i) for i in range(ell)])
    return Gamma, T


def cost_matrices(q, r, T, free, u_k, m):
    """H, g of U^T H U + 2 g^T U from (48) written out: q|free + T U|^2 + r|D U - E u_k|^2."""
    nU = T.shape[1]
    D = np.eye(nU) - np.eye(nU, k=-m)
    E = np.zeros((nU, m))
    E[:m] = np.eye(m)
    return q * T.T @ T + r * D.T @ D, q * T.T @ free - r * D.T @ E @ u_k


def bounds_rows(ell, m, u_k, u_max, du_max):
    nU = ell * m
    D = np.eye(nU) - np.eye(nU, k=-m)
    A = np.vstack([np.eye(nU), D])
    shift = np.zeros(nU)
    shift[:m] = u_k
    lo = np.concatenate([np.full(nU, -u_max), -du_max + shift])
    hi = np.concatenate([np.full(nU, u_max), du_max + shift])
    return A, lo, hi


def kkt_check(H, g, A, lo, hi, U, tol_feas=1e-9, tol_stat=1e-9):
    """KKT conditions of min 1/2 U^T H U + g^T U s.t. lo <= A U <= hi, checked independently."""
    AU = A @ U
    scale = 1 + np.maximum(np.abs(lo), np.abs(hi))
    assert np.all(AU >= lo - tol_feas * scale) and np.all(AU <= hi + tol_feas * scale)
    act_lo = np.abs(AU - lo) <= 1e-7 * scale
    act_hi = np.abs(AU - hi) <= 1e-7 * scale
    W = act_lo | act_hi
    grad = H @ U + g
    if W.any():
        # multipliers with the right signs (nu >= 0 on upper, <= 0 on lower active bounds):
        # nonnegative least squares on sign-adjusted columns, so degenerate active sets
        # (dependent rows, multipliers not unique) are handled correctly
        side = np.where(act_hi[W], 1.0, -1.0)
        cols = A[W].T * side[None, :]
        mu, _ = nnls(cols, -grad, maxiter=50 * cols.shape[1])
        res = grad + cols @ mu
    else:
        res = grad
    ref = np.abs(H).max() * np.abs(U).max() + np.abs(g).max() + 1e-300
    assert np.abs(res).max() <= tol_stat * ref, np.abs(res).max() / ref
    return int(W.sum())


def daqp_solution(H, g, A, lo, hi):
    x, _, flag, _ = daqp.solve(H, g, A, hi, lo, np.zeros(A.shape[0], dtype=np.int32))
    assert flag == 1
    return np.asarray(x)


def test_hessian_gradient_reproduce_cost_48():
    """U^T H U + 2 g^T U + const equals (48) for any U (here: differences of U cancel const)."""
    rng = np.random.default_rng(300)
    ell, p, m, q, r = 6, 2, 2, 7.0, 0.3
    qp = MPCQP(ell, p, m, q, r, -1, 1, -1, 1)
    T = rng.standard_normal((ell * p, ell * m))
    free, ref, u_k = rng.standard_normal(ell * p), rng.standard_normal(ell * p), rng.standard_normal(m)
    H, g = qp.hessian_gradient(free, T, u_k, reference=ref)

    def cost48(U):
        Y = free + T @ U
        dU = U - np.concatenate([u_k, U[:-m]])
        return q * np.sum((Y - ref) ** 2) + r * np.sum(dU ** 2)

    U1, U2 = rng.standard_normal(ell * m), rng.standard_normal(ell * m)
    quad = lambda U: U @ H @ U + 2 * g @ U
    assert quad(U1) - quad(U2) == pytest.approx(cost48(U1) - cost48(U2), rel=1e-10)
    H2, g2 = cost_matrices(q, r, T, free - ref, u_k, m)
    np.testing.assert_allclose(H, H2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g, g2, rtol=1e-12, atol=1e-12)


def test_qp_unconstrained_well_conditioned_equals_closed_form():
    rng = np.random.default_rng(301)
    ell = 20
    qp = MPCQP(ell, 1, 1, 1.0, 1.0, -1e6, 1e6, -1e6, 1e6)
    for _ in range(3):
        M = rng.standard_normal((ell, ell))
        H = M.T @ M + ell * np.eye(ell)
        g = rng.standard_normal(ell)
        res = qp.solve_qp(H, g, np.zeros(1))
        U_star = np.linalg.solve(H, -g)
        assert res.status == "exact"
        np.testing.assert_allclose(res.U, U_star, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("ts,x_scale", [(0.05, 1e-3), (0.05, 1.0), (0.25, 1e-3)])
def test_qp_unconstrained_ill_conditioned_realistic_T(ts, x_scale):
    """Paper weights, T of the paper plant: cond(H) ~ 2e8 at T_s = 0.05, ~4e10 at 0.25."""
    Gamma, T = paper_T(ts)
    rng = np.random.default_rng(302)
    x1 = x_scale * rng.standard_normal(4)
    u_k = np.array([0.5 * x_scale])
    qp = MPCQP(50, 1, 1, 1000.0, 1e-4, -1e9, 1e9, -1e9, 1e9)
    H, g = cost_matrices(1000.0, 1e-4, T, Gamma @ x1, u_k, 1)
    cond = np.linalg.cond(H)
    assert cond > 1e8
    res = qp.solve(Gamma @ x1, T, u_k)
    U_star = np.linalg.solve(H, -g)
    assert res.status in STATUSES and res.status == "exact"
    scale = np.abs(U_star).max()
    # first move to 1e-8 relative; the whole plan to the accuracy cond(H) allows
    assert abs(res.U[0] - U_star[0]) <= 1e-8 * scale
    assert np.abs(res.U - U_star).max() <= 50 * cond * 2.2e-16 * scale
    # backward error: a true stationary point of the quadratic
    assert np.abs(H @ res.U + g).max() <= 1e-12 * (np.abs(H).max() * scale + np.abs(g).max())


@pytest.mark.parametrize("ts,x_scale", [(0.05, 1.0), (0.05, 10.0), (0.25, 1.0), (0.25, 10.0),
                                        (0.25, 100.0)])
def test_qp_constrained_matches_daqp_and_kkt(ts, x_scale):
    Gamma, T = paper_T(ts)
    rng = np.random.default_rng(303)
    x1 = x_scale * rng.standard_normal(4)
    u_k = np.array([1.0])
    qp = MPCQP(50, 1, 1, 1000.0, 1e-4, -10.0, 10.0, -5.0, 5.0)
    res = qp.solve(Gamma @ x1, T, u_k)
    assert res.status in STATUSES
    assert res.status in ("exact", "active_set")
    H, g = cost_matrices(1000.0, 1e-4, T, Gamma @ x1, u_k, 1)
    A, lo, hi = bounds_rows(50, 1, u_k, 10.0, 5.0)
    n_active = kkt_check(H, g, A, lo, hi, res.U)
    assert n_active > 0                                   # constraints really are active
    U_ref = daqp_solution(H, g, A, lo, hi)
    assert abs(res.U[0] - U_ref[0]) < 1e-8
    # the checker can fail: a feasible but suboptimal plan (towards U = 0, feasible for
    # u_k = 1) is rejected
    with pytest.raises(AssertionError):
        kkt_check(H, g, A, lo, hi, 0.99 * res.U)
    # same objective value (to round-off of the objective itself)
    f = lambda U: 0.5 * U @ H @ U + g @ U
    assert f(res.U) <= f(U_ref) + 1e-10 * (abs(f(U_ref)) + 1)


def test_qp_sequence_with_warm_start_matches_daqp():
    """Consecutive QPs as PCAC poses them (one solver, warm-started, u_k = previous move)."""
    Gamma, T = paper_T(0.25)
    rng = np.random.default_rng(304)
    qp = MPCQP(50, 1, 1, 1000.0, 1e-4, -10.0, 10.0, -5.0, 5.0)
    u_k = np.zeros(1)
    x1 = 3 * rng.standard_normal(4)
    for _ in range(15):
        res = qp.solve(Gamma @ x1, T, u_k)
        H, g = cost_matrices(1000.0, 1e-4, T, Gamma @ x1, u_k, 1)
        A, lo, hi = bounds_rows(50, 1, u_k, 10.0, 5.0)
        U_ref = daqp_solution(H, g, A, lo, hi)
        assert res.status in STATUSES
        assert abs(res.U[0] - U_ref[0]) < 1e-8
        kkt_check(H, g, A, lo, hi, res.U)
        u_k = res.U[:1].copy()
        x1 = 0.9 * x1 + rng.standard_normal(4)


def test_qp_mimo_p2_m2():
    rng = np.random.default_rng(305)
    n, p, m, ell = 3, 2, 2, 10
    F, G = random_arx(rng, n, p, m)
    A_hat, B_hat, C_hat = block_observable_realization(F, G)
    Gamma, T = prediction_matrices(A_hat, B_hat, C_hat, ell)
    u_max, du_max = np.array([1.0, 2.0]), np.array([0.5, 0.8])
    qp = MPCQP(ell, p, m, 100.0, 1e-2, -u_max, u_max, -du_max, du_max)
    u_k = np.array([0.3, -1.5])
    for scale in (1e-3, 5.0):
        x1 = scale * rng.standard_normal(n * p)
        res = qp.solve(Gamma @ x1, T, u_k)
        assert res.status in STATUSES
        H, g = cost_matrices(100.0, 1e-2, T, Gamma @ x1, u_k, m)
        nU = ell * m
        D = np.eye(nU) - np.eye(nU, k=-m)
        A = np.vstack([np.eye(nU), D])
        shift = np.zeros(nU)
        shift[:m] = u_k
        lo = np.concatenate([np.tile(-u_max, ell), np.tile(-du_max, ell) + shift])
        hi = np.concatenate([np.tile(u_max, ell), np.tile(du_max, ell) + shift])
        U_ref = daqp_solution(H, g, A, lo, hi)
        np.testing.assert_allclose(res.U[:m], U_ref[:m], rtol=0, atol=1e-8)
        kkt_check(H, g, A, lo, hi, res.U)
        # every level and move bound, channel by channel
        Um = res.U.reshape(ell, m)
        assert np.all(np.abs(Um) <= u_max * (1 + 1e-12))
        moves = np.diff(np.vstack([u_k, Um]), axis=0)
        assert np.all(np.abs(moves) <= du_max * (1 + 1e-12) + 1e-12)


GARBAGE = {
    "nan_H": lambda n, rng: (np.full((n, n), np.nan), rng.standard_normal(n)),
    "inf_H": lambda n, rng: (np.full((n, n), np.inf), rng.standard_normal(n)),
    "nan_g": lambda n, rng: (np.eye(n), np.full(n, np.nan)),
    "indefinite_H": lambda n, rng: (-np.eye(n) + 0.1 * np.ones((n, n)), rng.standard_normal(n)),
    "mixed_sign_H": lambda n, rng: (np.diag(np.r_[np.ones(n // 2), -np.ones(n - n // 2)]),
                                    rng.standard_normal(n)),
}


@pytest.mark.parametrize("kind", sorted(GARBAGE))
def test_qp_garbage_input_gives_finite_feasible_first_move(kind):
    ell = 10
    rng = np.random.default_rng(306)
    qp = MPCQP(ell, 1, 1, 1000.0, 1e-4, -10.0, 10.0, -5.0, 5.0)
    for u_k in (np.array([8.0]), np.array([-3.0])):
        H, g = GARBAGE[kind](ell, rng)
        res = qp.solve_qp(H, g, u_k)
        assert res.status in STATUSES
        u1 = res.U[0]
        assert np.isfinite(u1)
        assert -10.0 <= u1 <= 10.0
        assert u_k[0] - 5.0 <= u1 <= u_k[0] + 5.0


@pytest.mark.parametrize("kind", sorted(GARBAGE))
def test_qp_recovers_after_garbage_input(kind):
    """One garbage QP must not poison the solver: the next well-posed QP is solved exactly."""
    ell = 10
    rng = np.random.default_rng(307)
    qp = MPCQP(ell, 1, 1, 1.0, 1.0, -10.0, 10.0, -5.0, 5.0)
    M = rng.standard_normal((ell, ell))
    H_ok = M.T @ M + np.eye(ell)
    g_ok = 0.1 * rng.standard_normal(ell)
    qp.solve_qp(*GARBAGE[kind](ell, rng), np.zeros(1))
    for _ in range(2):
        res = qp.solve_qp(H_ok, g_ok, np.zeros(1))
        assert res.status == "exact", (res.status, res.osqp_status)
        np.testing.assert_allclose(res.U, np.linalg.solve(H_ok, -g_ok), rtol=1e-9, atol=1e-12)


def test_qp_first_move_respects_bounds_to_round_off_on_hard_qps():
    """On the paper-plant QPs at large T_s, where cond(H) ~ 1e12-1e15: the solver's whole plan
    (before the first move's projection) satisfies (49)-(50) to round-off, and its cost is an
    interior-point solver's (Clarabel, SOC form) to 1e-9 relative."""
    from test_pcac import solver_plans
    from test_qp_lsq import clarabel_reference, cost, rows_and_bounds
    rng = np.random.default_rng(308)
    worst = excess = 0.0
    for ts in (1.0, 2.0, 5.0):
        Gamma, T = paper_T(ts)
        qp = MPCQP(50, 1, 1, 1000.0, 1e-4, -10.0, 10.0, -5.0, 5.0)
        raw = solver_plans(qp)
        u_k = np.zeros(1)
        for _ in range(12):
            x1 = 2 * rng.standard_normal(4)
            res = qp.solve(Gamma @ x1, T, u_k)
            assert res.status in STATUSES and np.isfinite(res.U).all()
            A, lo, hi = rows_and_bounds(50, 1, u_k, 10.0, 5.0)
            plan = raw[-1][0]
            worst = max(worst, float(np.max(lo - A @ plan)), float(np.max(A @ plan - hi)))
            # against an interior-point solver of the same least-squares QP (another family)
            M, b = qp.least_squares_data(Gamma @ x1, T, u_k)
            ref = clarabel_reference(M, b, A, lo, hi)
            c_ref = cost(M, b, ref)
            excess = max(excess, (cost(M, b, res.U) - c_ref) / max(c_ref, 1e-300))
            u_k = res.U[:1].copy()
    print(f"\nhard QPs: worst bound violation of the plan {worst:.3e}, cost excess {excess:.3e}")
    assert worst <= 1e-9 * 20 and excess <= 1e-9


def test_siso_fast_path_equals_general_prediction():
    """lfilter-based free response / Markov parameters == Gamma x and T of (45)-(46)."""
    from pcac_ros.core.realization import (
        block_observable_realization,
        prediction_matrices,
        siso_free_response_and_markov,
        toeplitz_from_markov,
    )
    rng = np.random.default_rng(7)
    n, ell = 20, 50
    F = 0.2 * rng.normal(size=(n, 1, 1))
    G = rng.normal(size=(n, 1, 1))
    A, B, C = block_observable_realization(F, G)
    x1 = rng.normal(size=n)
    Gamma, T = prediction_matrices(A, B, C, ell)
    free, h = siso_free_response_and_markov(F[:, 0, 0], G[:, 0, 0], x1, ell)
    ref = Gamma @ x1
    assert np.max(np.abs(free - ref)) <= 1e-12 * np.max(np.abs(ref))
    assert np.max(np.abs(toeplitz_from_markov(h) - T)) <= 1e-12 * np.max(np.abs(T))


def test_siso_one_step_state_equals_realization_and_state_estimate():
    """(37)-(40) without forming A_hat == A_hat x_hat + B_hat u_k of the general path."""
    from pcac_ros.core.realization import siso_one_step_state
    rng = np.random.default_rng(8)
    for n in (1, 2, 7, 20):
        F, G = random_arx(rng, n, 1, 1)
        A, B, C = block_observable_realization(F, G)
        y_past = rng.standard_normal((n, 1))
        u_past = rng.standard_normal((n, 1))
        y, u_now = rng.standard_normal(1), rng.standard_normal(1)
        ref = A @ state_estimate(F, G, y, y_past, u_past) + B @ u_now
        got = siso_one_step_state(F[:, 0, 0], G[:, 0, 0], y[0], y_past[:, 0], u_past[:, 0],
                                  u_now[0])
        assert np.max(np.abs(got - ref)) <= 1e-13 * (1 + np.max(np.abs(ref)))


def brute_force_qp(H, g, A, lo, hi):
    """Global minimizer of 1/2 U^T H U + g^T U s.t. lo <= A U <= hi by enumerating every
    working set (each constraint inactive, at its lower or at its upper bound): for a convex QP
    the best feasible minimizer over all faces is the optimum. Independent of any QP solver."""
    import itertools
    n, ncon = H.shape[0], A.shape[0]
    best, best_f = None, np.inf
    for sides in itertools.product((0, -1, 1), repeat=ncon):
        W = [i for i in range(ncon) if sides[i]]
        b = np.array([lo[i] if sides[i] < 0 else hi[i] for i in W])
        K = np.block([[H, A[W].T], [A[W], np.zeros((len(W), len(W)))]]) if W else H
        rhs = np.concatenate([-g, b]) if W else -g
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        U = sol[:n]
        if W and np.abs(A[W] @ U - b).max() > 1e-9:
            continue                               # inconsistent working set
        AU = A @ U
        if np.any(AU < lo - 1e-9) or np.any(AU > hi + 1e-9):
            continue
        f = 0.5 * U @ H @ U + g @ U
        if f < best_f - 1e-12:
            best, best_f = U, f
    return best


def test_qp_matches_brute_force_enumeration():
    """Small random QPs with (49)-(50) active: the pipeline's plan equals the enumerated optimum."""
    rng = np.random.default_rng(309)
    ell = 3
    qp = MPCQP(ell, 1, 1, 1.0, 1.0, -1.0, 1.0, -0.6, 0.6)
    active = 0
    for _ in range(12):
        M = rng.standard_normal((ell, ell))
        H = M.T @ M + 0.1 * np.eye(ell)
        g = 2.0 * rng.standard_normal(ell)
        u_k = rng.uniform(-1, 1, 1)
        res = qp.solve_qp(H, g, u_k)
        A, lo, hi = bounds_rows(ell, 1, u_k, 1.0, 0.6)
        U_ref = brute_force_qp(H, g, A, lo, hi)
        assert res.status == "exact"
        np.testing.assert_allclose(res.U, U_ref, atol=1e-8)
        AU = A @ U_ref
        active += int(np.sum(np.isclose(AU, lo) | np.isclose(AU, hi)))
    assert active > 0


def test_lsq_kkt_accepts_closed_form_and_rejects_wrong_points():
    """M = I, b = c, wide move bounds: U* = clip(c, -1, 1), working set where c is clipped."""
    ell = 6
    qp = MPCQP(ell, 1, 1, 1.0, 1.0, -1.0, 1.0, -1e3, 1e3)
    c = np.array([2.0, -3.0, 0.5, 0.0, 1.5, -0.2])
    M, b = np.eye(ell), c.copy()
    lo, hi = qp._bounds(np.zeros(1))
    U = np.clip(c, -1.0, 1.0)
    side = np.concatenate([np.sign(c - U), np.zeros(ell)]).astype(np.int8)
    check = qp.lsq.kkt
    assert check(M, b, lo, hi, U, side)
    assert not check(M, b, lo, hi, U, -side)                           # not on those bounds
    assert not check(M, b, lo, hi, U + 1e-6, side)                     # not stationary
    wrong = side.copy()
    wrong[2] = 1                                                       # c_2 = 0.5 is inside
    assert not check(M, b, lo, hi, np.where(wrong[:ell] > 0, 1.0, U), wrong)
    loose = side.copy()
    loose[0] = 0                                                       # drops an active bound
    assert not check(M, b, lo, hi, U, loose)
    assert not check(M, b, lo, hi, np.full(ell, np.nan), side)
    res = qp.solve_qp(np.eye(ell), -c, np.zeros(1))
    assert res.status == "exact"
    np.testing.assert_allclose(res.U, U, atol=1e-12)


def _without_stage1(qp):
    """Make stage 1 (DAQP from the previous step's working set) fail, so OSQP runs (stage 2)."""
    orig = qp.dense_active_set_solve

    def daqp_stage2_only(H, g, lo, hi, dual_start=None):
        if dual_start is None or (qp.last_y is not None and
                                  np.array_equal(dual_start, qp._shift_rows(qp.last_y))):
            return None, None
        return orig(H, g, lo, hi, dual_start=dual_start)
    qp.dense_active_set_solve = daqp_stage2_only
    return qp


def test_osqp_iteration_cap_does_not_change_the_applied_move():
    """OSQP is the second stage (when DAQP from the previous working set fails): the finish
    makes the answer independent of where OSQP stopped, the default cap (max_iter = 50) and an
    uncapped OSQP give the same first moves on a PCAC-like sequence."""
    from pcac_ros.core.mpc import DEFAULT_OSQP_SETTINGS, OSQP_NOT_RUN
    assert DEFAULT_OSQP_SETTINGS["max_iter"] <= 100
    Gamma, T = paper_T(0.05)
    rng = np.random.default_rng(310)
    capped = _without_stage1(MPCQP(50, 1, 1, 1000.0, 1e-4, -10.0, 10.0, -5.0, 5.0))
    full = _without_stage1(MPCQP(50, 1, 1, 1000.0, 1e-4, -10.0, 10.0, -5.0, 5.0,
                                 osqp_settings=dict(max_iter=20000, eps_abs=1e-6, eps_rel=1e-6)))
    u_k = np.zeros(1)
    x1 = 5 * rng.standard_normal(4)
    hit_cap = 0
    for _ in range(20):
        a, b = capped.solve(Gamma @ x1, T, u_k), full.solve(Gamma @ x1, T, u_k)
        assert a.osqp_status != OSQP_NOT_RUN and b.osqp_status != OSQP_NOT_RUN
        hit_cap += a.osqp_iterations >= DEFAULT_OSQP_SETTINGS["max_iter"]
        assert a.status == b.status == "exact"
        assert abs(a.U[0] - b.U[0]) <= 1e-9 * (1 + abs(b.U[0]))
        u_k = a.U[:1].copy()
        x1 = 0.9 * x1 + rng.standard_normal(4)
    assert hit_cap > 0                        # the cap was really reached in this sequence


def test_non_finite_plan_from_any_finisher_becomes_the_fallback():
    """Last line of defence: whatever stage produced a plan, a non-finite one is never applied."""
    qp = MPCQP(4, 1, 1, 1.0, 1.0, -1.0, 1.0, -0.5, 0.5)
    u_k = np.array([0.2])
    res = qp._accept(np.array([np.nan, 0.0, 0.0, 0.0]), np.zeros(8), u_k, "exact", "solved", 3, 0)
    assert res.status == "fallback"
    assert np.isfinite(res.U).all()
    assert -1.0 <= res.U[0] <= 1.0 and abs(res.U[0] - u_k[0]) <= 0.5


def test_singular_hessian_where_plain_daqp_fails_still_gives_a_feasible_plan():
    """A QP recorded from a PCAC run at T_s = 5 (step 14, cond(H) ~ 1e23): DAQP without
    regularization stops with a failure flag; the finish retries with DAQP's proximal
    regularization and returns a plan that satisfies (49)-(50), no projected OSQP point."""
    data = np.load(Path(__file__).parent / "data" / "singular_qp_ts5.npz")
    qp = MPCQP(50, 1, 1, 1000.0, 1e-4, -10.0, 10.0, -5.0, 5.0)
    scale = data["H"].diagonal().max()
    H, g, u_k = data["H"] / scale, data["g"] / scale, data["u_k"]
    lo, hi = qp._bounds(u_k)
    _, _, flag, _ = daqp.solve(H, g, qp._D_rows, hi, lo, np.zeros(100, dtype=np.int32),
                               primal_tol=1e-9)
    assert flag != 1                                  # the case this test is about
    U, _ = qp.dense_active_set_solve(H, g, lo, hi)
    assert U is not None
    AU = np.concatenate([U, qp.D @ U])
    tol = 1e-8 * (1 + np.abs(lo) + np.abs(hi))
    assert (AU >= lo - tol).all() and (AU <= hi + tol).all()
    res = qp.solve_qp(data["H"], data["g"], u_k)
    assert res.status in ("exact", "active_set")


@pytest.mark.parametrize("n,p,m,ell", [(3, 2, 2, 6), (4, 1, 1, 7), (2, 3, 2, 5), (20, 2, 2, 50)])
def test_block_free_response_and_toeplitz_equal_dense_powers(n, p, m, ell):
    """The structured propagation of ``C A^i`` (any p, m) gives ``Gamma x_{1|k}`` and ``T`` of
    (45)-(46) computed from dense powers of ``A_hat`` (prediction_matrices) to round-off."""
    from pcac_ros.core.realization import (
        block_free_response_and_toeplitz,
        block_observable_realization,
        prediction_matrices,
    )
    rng = np.random.default_rng(n + 10 * p + 100 * m)
    F = 0.3 / np.sqrt(n) * rng.standard_normal((n, p, p))
    G = rng.standard_normal((n, p, m))
    x1 = rng.standard_normal(n * p)
    A, B, C = block_observable_realization(F, G)
    Gamma, T = prediction_matrices(A, B, C, ell)
    free, T2 = block_free_response_and_toeplitz(F, G, x1, ell)
    scale = max(1.0, float(np.abs(Gamma).max()) * float(np.abs(x1).max()))
    np.testing.assert_allclose(free, Gamma @ x1, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(T2, T, rtol=0, atol=1e-12 * max(1.0, float(np.abs(T).max())))
    assert T2.shape == (ell * p, ell * m) and not T2[:p].any()


@pytest.mark.parametrize("n,p,m", [(1, 2, 2), (3, 2, 1), (20, 2, 2), (7, 3, 2), (5, 1, 1)])
def test_block_one_step_state_equals_realization_and_state_estimate(n, p, m):
    """Any p, m: (37)-(41) without forming A_hat == A_hat x_hat + B_hat u_k of the general
    path (block_observable_realization and state_estimate), to round-off."""
    from pcac_ros.core.realization import block_one_step_state
    rng = np.random.default_rng(10 * n + p + m)
    F, G = 0.4 * rng.standard_normal((n, p, p)), rng.standard_normal((n, p, m))  # an identity
    A, B, _ = block_observable_realization(F, G)
    y_past, u_past = rng.standard_normal((n, p)), rng.standard_normal((n, m))
    y, u_now = rng.standard_normal(p), rng.standard_normal(m)
    ref = A @ state_estimate(F, G, y, y_past, u_past) + B @ u_now
    got = block_one_step_state(F, G, y, y_past, u_past, u_now)
    assert got.shape == ref.shape
    assert np.max(np.abs(got - ref)) <= 1e-13 * (1 + np.max(np.abs(ref)))
