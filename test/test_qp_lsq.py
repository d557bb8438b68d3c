"""The QP (47)-(50) in least-squares form: recorded ill-conditioned PCAC QPs and small exact cases.

References are independent of ``pcac_ros.core.lsq``: Clarabel (interior point, SOCP form
``min t s.t. |M U - b| <= t``, a test-only dependency) polished on its active set with an SVD
null space, and brute-force enumeration of every working set for small sizes.
"""
import itertools
from pathlib import Path

import clarabel
import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from pcac_ros.core.mpc import MPCQP, STATUSES

DATA = Path(__file__).parent / "data" / "recorded_qps.npz"
Q, R = 1000.0, 1e-4


def ls_form(free, T, u_k, m=1, q=Q, r=R):
    """(48) written out: M = [sqrt(q) T; sqrt(r) D], b = [-sqrt(q) free; sqrt(r) E u_k]."""
    n = T.shape[1]
    D = np.eye(n) - np.eye(n, k=-m)
    Eu = np.zeros(n)
    Eu[:m] = u_k
    return np.vstack([np.sqrt(q) * T, np.sqrt(r) * D]), np.r_[-np.sqrt(q) * free, np.sqrt(r) * Eu]


def rows_and_bounds(ell, m, u_k, u_max, du_max):
    n = ell * m
    D = np.eye(n) - np.eye(n, k=-m)
    lo = np.r_[np.tile(-np.broadcast_to(u_max, (m,)), ell), np.tile(-np.broadcast_to(du_max, (m,)), ell)]
    hi = -lo
    lo[n:n + m] += u_k
    hi[n:n + m] += u_k
    return np.vstack([np.eye(n), D]), lo, hi


def cost(M, b, U):
    return float(np.sum((M @ U - b) ** 2))


def clarabel_reference(M, b, A, lo, hi):
    """Clarabel on the SOC form, then least squares on the bounds it finds active (plus any the
    result violates); the point must be feasible. Returns U."""
    rows, n = M.shape
    nc = A.shape[0]
    z1 = sp.csc_matrix((nc, 1))
    Ac = sp.vstack([sp.hstack([sp.csc_matrix(A), z1]), sp.hstack([sp.csc_matrix(-A), z1]),
                    sp.hstack([sp.csc_matrix((1, n)), sp.csc_matrix(-np.ones((1, 1)))]),
                    sp.hstack([sp.csc_matrix(-M), sp.csc_matrix((rows, 1))])]).tocsc()
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-12
    st.presolve_enable = False
    sol = clarabel.DefaultSolver(sp.csc_matrix((n + 1, n + 1)), np.r_[np.zeros(n), 1.0], Ac,
                                 np.r_[hi, -lo, 0.0, -b],
                                 [clarabel.NonnegativeConeT(2 * nc),
                                  clarabel.SecondOrderConeT(rows + 1)], st).solve()
    s, z = np.asarray(sol.s), np.asarray(sol.z)
    up, dn = s[:nc] < z[:nc], (s[nc:2 * nc] < z[nc:2 * nc]) & ~(s[:nc] < z[:nc])
    scale = 1 + np.maximum(abs(lo), abs(hi))
    for _ in range(10):
        W = np.flatnonzero(up | dn)
        c = np.where(up[W], hi[W], lo[W])
        U0 = np.linalg.lstsq(A[W], c, rcond=None)[0] if W.size else np.zeros(n)
        N = sla.null_space(A[W]) if W.size else np.eye(n)
        U = U0 + N @ np.linalg.lstsq(M @ N, b - M @ U0, rcond=None)[0]
        AU = A @ U
        viol = np.maximum(lo - AU, AU - hi) / scale
        j = int(np.argmax(viol))
        if viol[j] <= 1e-9:
            return U
        (up if AU[j] > hi[j] else dn)[j] = True
    raise AssertionError("reference not feasible")


def brute_force_ls(M, b, A, lo, hi):
    """Global minimizer of |M U - b|^2 s.t. lo <= A U <= hi: every working set (inactive, at
    its lower or upper bound), the equality-constrained least squares on each, the cheapest
    feasible one. Independent of any QP solver."""
    n, ncon = M.shape[1], A.shape[0]
    best, best_J = None, np.inf
    for sides in itertools.product((0, -1, 1), repeat=ncon):
        W = [i for i in range(ncon) if sides[i]]
        c = np.array([lo[i] if sides[i] < 0 else hi[i] for i in W])
        if W:
            U0 = np.linalg.lstsq(A[W], c, rcond=None)[0]
            if np.abs(A[W] @ U0 - c).max() > 1e-9:
                continue                                     # inconsistent working set
            N = sla.null_space(A[W])
        else:
            U0, N = np.zeros(n), np.eye(n)
        U = U0 + (N @ np.linalg.lstsq(M @ N, b - M @ U0, rcond=None)[0] if N.size else 0)
        AU = A @ U
        if np.any(AU < lo - 1e-9) or np.any(AU > hi + 1e-9):
            continue
        J = cost(M, b, U)
        if J < best_J:
            best, best_J = U, J
    return best


def recorded_cases():
    d = np.load(DATA)
    for ts, k, free, col, u_k in zip(d["sample_interval"], d["step"], d["free_response"],
                                     d["markov_column"], d["u_k"]):
        n = col.size
        T = np.zeros((n, n))
        for i in range(n):
            T[i, :i + 1] = col[i::-1]                       # T_ij = h_{i-j-1}, (46)
        yield float(ts), int(k), free, T, u_k


@pytest.mark.parametrize("case", list(recorded_cases()), ids=lambda c: f"Ts{c[0]}-k{c[1]}")
def test_recorded_ill_conditioned_qp_reaches_the_reference_cost(case):
    """PCAC QPs recorded at T_s = 0.5 (steps 14, 15, 17, cond(M) 6e6-2.5e7, where the Hessian
    pipeline applied DAQP's unverified plan with cost 1.1e-2, 0.46, 0.36 above the optimum), at
    T_s = 1 step 11 and T_s = 2 step 8 (cond(M) 6e8, 1e12: wrong-signed multipliers that a
    normwise round-off bound let pass). The plan is verified (``exact``) and its cost is that of
    the independent reference to 1e-9."""
    ts, k, free, T, u_k = case
    qp = MPCQP(50, 1, 1, Q, R, -10.0, 10.0, -5.0, 5.0)
    res = qp.solve(free, T, u_k)
    M, b = ls_form(free, T, u_k)
    A, lo, hi = rows_and_bounds(50, 1, u_k, 10.0, 5.0)
    U_ref = clarabel_reference(M, b, A, lo, hi)
    J, J_ref = cost(M, b, res.U), cost(M, b, U_ref)
    assert res.status == "exact"
    assert J <= J_ref * (1 + 1e-9), (J - J_ref) / J_ref
    assert J_ref <= J * (1 + 1e-9)                     # the reference is not worse than ours
    if np.linalg.cond(M) < 1e10:
        assert abs(res.U[0] - U_ref[0]) <= 1e-6
    AU = A @ res.U
    assert (AU >= lo - 1e-9).all() and (AU <= hi + 1e-9).all()


def test_old_plan_fails_the_least_squares_check():
    """The plan the Hessian pipeline applied at T_s = 0.5, step 15 (DAQP's point, cost 0.46 above
    the optimum) is feasible but fails LeastSquaresQP.kkt with its own active set; the optimum
    passes with its own."""
    ts, k, free, T, u_k = [c for c in recorded_cases() if c[1] == 15][0]
    qp = MPCQP(50, 1, 1, Q, R, -10.0, 10.0, -5.0, 5.0)
    M, b = ls_form(free, T, u_k)
    A, lo, hi = rows_and_bounds(50, 1, u_k, 10.0, 5.0)
    U_ref = clarabel_reference(M, b, A, lo, hi)
    # the old pipeline's point: DAQP on the Hessian form, cold
    import daqp
    H, g = M.T @ M, -(M.T @ b)
    s = H.diagonal().max()
    U_old, _, flag, _ = daqp.solve(H / s, g / s, A, hi, lo, np.zeros(100, dtype=np.int32),
                                   primal_tol=1e-9)
    U_old = np.asarray(U_old)
    assert cost(M, b, U_old) > 1.1 * cost(M, b, U_ref)
    for U, expected in ((U_old, False), (U_ref, True)):
        AU = A @ U
        side = np.where(abs(AU - hi) <= 1e-9, 1, np.where(abs(AU - lo) <= 1e-9, -1, 0))
        assert qp.lsq.kkt(M, b, lo, hi, np.clip(U, -10, 10), side) is expected


def random_ill_conditioned(rng, rows, n, cond):
    Uq, _ = np.linalg.qr(rng.standard_normal((rows, n)))
    Vq, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (Uq * np.logspace(0, -np.log10(cond), n)) @ Vq.T


@pytest.mark.parametrize("ell,m,cond", [(4, 1, 1e2), (4, 1, 1e7), (2, 2, 1e6), (3, 1, 1e9)])
def test_lsq_matches_brute_force_enumeration(ell, m, cond):
    """Random least-squares QPs with (49)-(50) active, cond(M) up to 1e9, m = 1 and 2 inputs (the
    channel-major order inside LeastSquaresQP): cost equal to the enumerated optimum to 1e-9,
    plan to the accuracy cond(M) allows, status exact, from any guessed working set."""
    rng = np.random.default_rng(int(cond) % 1000 + 10 * ell + m)
    n = ell * m
    u_max, du_max = np.array([1.0, 2.0])[:m], np.array([0.6, 0.9])[:m]
    qp = MPCQP(ell, 1, m, 1.0, 1.0, -u_max, u_max, -du_max, du_max)
    active = 0
    for trial in range(3):
        M = random_ill_conditioned(rng, n + 2, n, cond) * 10 ** rng.uniform(-1, 3)
        b = M @ (3.0 * rng.standard_normal(n)) + 0.1 * rng.standard_normal(n + 2)
        u_k = rng.uniform(-1, 1, m) * u_max
        A, lo, hi = rows_and_bounds(ell, m, u_k, u_max, du_max)
        U_bf = brute_force_ls(M, b, A, lo, hi)
        res = qp.solve_lsq(M, b, u_k)
        assert res.status == "exact"
        J_bf = cost(M, b, U_bf)
        assert cost(M, b, res.U) <= J_bf * (1 + 1e-9) + 1e-12
        np.testing.assert_allclose(res.U, U_bf, atol=1e-6 * max(1.0, cond * 1e-6))
        # the active-set iteration alone, from a random (wrong) working set
        guess = rng.integers(-1, 2, 2 * n)
        sol = qp.lsq.solve(M, b, lo, hi, guess, [qp.project_plan(np.zeros(n), u_k)])
        assert sol.verified
        assert cost(M, b, sol.U) <= J_bf * (1 + 1e-9) + 1e-12
        AU = A @ U_bf
        active += int(np.sum(np.isclose(AU, lo) | np.isclose(AU, hi)))
    assert active > 0


def test_lsq_degenerate_level_and_first_move_bound_coincide():
    """u_k = 5, u_max = 10, du_max = 5: the first move's upper bound and the level bound are the
    same point; both are active, only one can be in the working set."""
    ell = 3
    qp = MPCQP(ell, 1, 1, 1.0, 1.0, -10.0, 10.0, -5.0, 5.0)
    M = np.vstack([np.eye(ell), 0.1 * (np.eye(ell) - np.eye(ell, k=-1))])
    b = np.r_[np.full(ell, 30.0), 0.5, 0, 0]                  # wants U far above 10
    u_k = np.array([5.0])
    A, lo, hi = rows_and_bounds(ell, 1, u_k, 10.0, 5.0)
    U_bf = brute_force_ls(M, b, A, lo, hi)
    res = qp.solve_lsq(M, b, u_k)
    assert res.status == "exact"
    np.testing.assert_allclose(res.U, U_bf, atol=1e-12)
    np.testing.assert_allclose(res.U, 10.0)


def test_unverified_plan_is_never_labelled_exact():
    """With no active-set iterations allowed, a wrong guess cannot be corrected: the plan is the
    feasible start, labelled ``active_set`` (applied but not verified), and satisfies (49)-(50)."""
    ts, k, free, T, u_k = [c for c in recorded_cases() if c[1] == 15][0]
    qp = MPCQP(50, 1, 1, Q, R, -10.0, 10.0, -5.0, 5.0, max_refine_iterations=0)
    M, b = ls_form(free, T, u_k)
    A, lo, hi = rows_and_bounds(50, 1, u_k, 10.0, 5.0)
    sol = qp.lsq.solve(M, b, lo, hi, np.zeros(100), [qp.project_plan(np.tile(u_k, 50), u_k)])
    assert sol is not None and not sol.verified
    res = qp.solve(free, T, u_k)
    assert res.status in STATUSES
    if res.status != "exact":
        assert res.status == "active_set"
    else:                       # DAQP's guess was right: then it must be the optimum
        U_ref = clarabel_reference(M, b, A, lo, hi)
        assert cost(M, b, res.U) <= cost(M, b, U_ref) * (1 + 1e-9)
    AU = A @ res.U
    assert (AU >= lo - 1e-9).all() and (AU <= hi + 1e-9).all()


def test_least_squares_data_equal_hessian_form():
    """M^T M = H and M^T b = -g of MPCQP.hessian_gradient, for p = m = 2 and a reference."""
    rng = np.random.default_rng(5)
    ell, p, m = 5, 2, 2
    qp = MPCQP(ell, p, m, 7.0, 0.3, -1, 1, -1, 1)
    T = rng.standard_normal((ell * p, ell * m))
    free, ref, u_k = rng.standard_normal(ell * p), rng.standard_normal(ell * p), rng.standard_normal(m)
    H, g = qp.hessian_gradient(free, T, u_k, reference=ref)
    M, b = qp.least_squares_data(free, T, u_k, reference=ref)
    np.testing.assert_allclose(M.T @ M, H, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(M.T @ b, -g, rtol=1e-12, atol=1e-12)


def test_non_finite_least_squares_data_give_the_fallback():
    qp = MPCQP(4, 1, 1, 1.0, 1.0, -1.0, 1.0, -0.5, 0.5)
    M = np.eye(8, 4)
    for bad in (np.nan, np.inf):
        b = np.zeros(8)
        b[3] = bad
        res = qp.solve_lsq(M, b, np.array([0.2]))
        assert res.status == "fallback"
        assert np.isfinite(res.U).all() and abs(res.U[0] - 0.2) <= 0.5


def test_stationary_point_next_to_large_anchored_gradients_is_verified():
    """T_s = 0.0138, n_hat = 24, step 247 of 28 985 (the only one of that run that ended
    ``active_set``): the gradient at the inputs held at a level bound is up to 387, while the
    free block of inputs 43-46 has a reduced gradient of 2e-16. Summed as a difference of prefix
    sums over the horizon, the block's sum carried their round-off (9e-13, 55 units of the
    stationarity bound) and the check refused the optimum. Summed within the block, the plan is
    verified, its cost is the independent reference's (Clarabel), and LeastSquaresQP.kkt accepts
    it with the working set it was verified with. Both stage 1 finishes: the QR solution
    (reduced gradient below one unit) and the snapped DAQP point (within the tolerance)."""
    d = np.load(Path(__file__).parent / "data" / "stationary_qp_ts0.0138.npz")
    M, b, u_k = d["M"], d["b"], d["u_k"]
    for snap in (False, True):
        _check_stationary_case(M, b, u_k, d, snap)


def _check_stationary_case(M, b, u_k, d, snap):
    from pcac_ros.core.lsq import STATIONARITY_TOL
    qp = MPCQP(50, 1, 1, Q, R, -10.0, 10.0, -5.0, 5.0, snap=snap)
    qp.last_U, qp.last_y = d["last_U"], d["last_y"]      # the run's warm start of DAQP
    res = qp.solve_lsq(M, b, u_k)
    assert res.status == "exact"
    A, lo, hi = rows_and_bounds(50, 1, u_k, 10.0, 5.0)
    U_ref = clarabel_reference(M, b, A, lo, hi)
    J, J_ref = cost(M, b, res.U), cost(M, b, U_ref)
    assert abs(J - J_ref) <= 1e-12 * J_ref, (J - J_ref) / J_ref
    assert res.stats["finish"] == ("snap" if snap else "qr")
    assert qp.lsq.last_stationarity < (STATIONARITY_TOL if snap else 1.0)
    assert qp.lsq.kkt(M, b, *qp._bounds(u_k), res.U, qp.last_side)


def _working_set_rows(A, lo, hi, side):
    """The rows of ``[I; D]`` in the working set ``side`` and their signs."""
    idx = np.flatnonzero(side)
    return A[idx], idx


@pytest.mark.parametrize("ell,m,cond", [(4, 1, 1e3), (3, 1, 1e8), (2, 2, 1e5)])
def test_compiled_multipliers_solve_the_stationarity_equations(ell, m, cond):
    """The multipliers of the compiled check (pcac_ros.core.kkt) at the verified optimum are the
    solution of ``M^T (M U - b) + A_W^T lam_W = 0`` computed independently by least squares on
    the working set's rows, and are zero off it; the point is the brute-force optimum."""
    rng = np.random.default_rng(int(np.log10(cond)) + 7 * ell + m)
    n = ell * m
    u_max, du_max = np.array([1.0, 2.0])[:m], np.array([0.6, 0.9])[:m]
    qp = MPCQP(ell, 1, m, 1.0, 1.0, -u_max, u_max, -du_max, du_max)
    checked = 0
    for trial in range(4):
        M = random_ill_conditioned(rng, n + 2, n, cond) * 10 ** rng.uniform(0, 2)
        b = M @ (3.0 * rng.standard_normal(n)) + 0.1 * rng.standard_normal(n + 2)
        u_k = rng.uniform(-1, 1, m) * u_max
        A, lo, hi = rows_and_bounds(ell, m, u_k, u_max, du_max)
        U_bf = brute_force_ls(M, b, A, lo, hi)
        AU = A @ U_bf
        guess = np.where(np.isclose(AU, hi), 1, np.where(np.isclose(AU, lo), -1, 0))
        sol = qp.lsq.solve(M, b, lo, hi, guess, [qp.project_plan(np.zeros(n), u_k)])
        assert sol.verified
        assert cost(M, b, sol.U) <= cost(M, b, U_bf) * (1 + 1e-9) + 1e-12
        AW, idx = _working_set_rows(A, lo, hi, sol.side)
        grad = M.T @ (M @ sol.U - b)
        lam_ref = np.linalg.lstsq(AW.T, -grad, rcond=None)[0] if idx.size else np.zeros(0)
        scale = max(float(np.abs(grad).max()), 1e-12)
        np.testing.assert_allclose(sol.lam[idx], lam_ref, atol=1e-8 * scale * cond ** 0.5)
        assert not sol.lam[np.setdiff1d(np.arange(2 * n), idx)].any()
        # the signs the working set claims: a multiplier pushes against its bound
        assert (sol.side[idx] * sol.lam[idx] >= -1e-9 * scale).all()
        checked += idx.size
    assert checked > 0


@pytest.mark.parametrize("case", list(recorded_cases()), ids=lambda c: f"Ts{c[0]}-k{c[1]}")
def test_snapped_daqp_point_is_verified_or_refined(case):
    """Stage 1 with the snap (DAQP's point made to meet DAQP's working set, then checked with
    the least-squares KKT conditions) on the recorded ill-conditioned QPs: every plan is
    ``exact`` and its cost is the independent reference's (Clarabel) to 1e-9, whether the
    snapped point passed or the QR finish was needed."""
    ts, k, free, T, u_k = case
    M, b = ls_form(free, T, u_k)
    A, lo, hi = rows_and_bounds(50, 1, u_k, 10.0, 5.0)
    J_ref = cost(M, b, clarabel_reference(M, b, A, lo, hi))
    for snap in (True, False):
        qp = MPCQP(50, 1, 1, Q, R, -10.0, 10.0, -5.0, 5.0, snap=snap)
        res = qp.solve(free, T, u_k)
        assert res.status == "exact"
        if not snap:
            assert res.stats.get("finish", "qr") == "qr"
        J = cost(M, b, res.U)
        assert J <= J_ref * (1 + 1e-9) and J_ref <= J * (1 + 1e-9), (snap, (J - J_ref) / J_ref)


def test_snap_refuses_a_point_that_is_not_the_minimizer():
    """A feasible point moved off the minimizer along a free block fails the snap's check, and
    solve finishes by QR with the optimum; the optimum itself passes the snap unchanged. The
    second move bound is active and links inputs 2-3, the rest of the horizon is free."""
    rng = np.random.default_rng(3)
    ell = 5
    qp = MPCQP(ell, 1, 1, 1.0, 1.0, -1.0, 1.0, -0.6, 0.6)
    M = random_ill_conditioned(rng, ell + 2, ell, 1e3) * 10
    target = np.array([0.1, 0.2, 0.9, 0.5, 0.3])       # the jump 0.2 -> 0.9 exceeds 0.6
    b = M @ target
    u_k = np.array([0.0])
    A, lo, hi = rows_and_bounds(ell, 1, u_k, 1.0, 0.6)
    U_bf = brute_force_ls(M, b, A, lo, hi)
    AU = A @ U_bf
    side = np.where(np.isclose(AU, hi), 1, np.where(np.isclose(AU, lo), -1, 0))
    assert 0 < np.count_nonzero(side) < ell, side
    best = qp.lsq.solve(M, b, lo, hi, side, ())
    assert best.verified and best.finish == "qr"
    np.testing.assert_allclose(best.U, U_bf, atol=1e-9)
    moved = best.U + 1e-4 * rng.standard_normal(ell)
    sol = qp.lsq.solve(M, b, lo, hi, best.side, (), snap_from=moved)
    assert sol.verified and sol.finish == "qr"
    np.testing.assert_allclose(sol.U, best.U, atol=1e-9)
    again = qp.lsq.solve(M, b, lo, hi, best.side, (), snap_from=best.U)
    assert again.verified and again.finish == "snap"
    np.testing.assert_allclose(again.U, best.U, rtol=0, atol=1e-15)


def test_toeplitz_hessian_equals_the_dense_products():
    """p = m = 1: ``H = M^T M`` and ``g = -M^T b`` from the Toeplitz recursion equal the dense
    products to round-off, for Markov parameters spanning 1e6; a top block that is not
    lower-triangular Toeplitz is refused (the dense products are used)."""
    from pcac_ros.core.kkt import toeplitz_hessian
    from pcac_ros.core.realization import toeplitz_from_markov
    rng = np.random.default_rng(11)
    ell = 50
    qp = MPCQP(ell, 1, 1, Q, R, -10.0, 10.0, -5.0, 5.0)
    h = np.r_[0.0, rng.standard_normal(ell - 1) * np.logspace(3, -3, ell - 1)]
    T = toeplitz_from_markov(h)
    M, b = qp.least_squares_data(rng.standard_normal(ell), T, np.array([0.3]))
    H, g, ok = toeplitz_hessian(M, b, qp.rDtD)
    assert ok
    Hd, gd = M.T @ M, -(M.T @ b)
    np.testing.assert_allclose(H, Hd, rtol=0, atol=1e-13 * np.abs(Hd).max())
    np.testing.assert_allclose(g, gd, rtol=0, atol=1e-13 * np.abs(gd).max())
    assert np.array_equal(H, H.T)
    T_bad = T.copy()
    T_bad[3, 7] = 1e-3                                 # above the diagonal
    M_bad, b_bad = qp.least_squares_data(np.zeros(ell), T_bad, np.array([0.3]))
    assert not toeplitz_hessian(M_bad, b_bad, qp.rDtD)[2]
    T_bad = T.copy()
    T_bad[20, 3] *= 1.5                                # not constant along a diagonal
    M_bad, b_bad = qp.least_squares_data(np.zeros(ell), T_bad, np.array([0.3]))
    assert not toeplitz_hessian(M_bad, b_bad, qp.rDtD)[2]


def test_siso_step_data_equal_the_written_out_form():
    """p = m = 1, the compiled pass of each step: ``M, b`` from the Markov parameters equal
    (48) written out from ``T`` (46) bit for bit; the scaled ``H, g`` of stage 1 equal the
    dense ``M^T M, -M^T b`` over the largest diagonal entry of ``M^T M`` to round-off, the
    bounds those of (49)-(50) with ``u_k`` in the first move's; non-finite data and a top
    block that is not Toeplitz are refused."""
    from pcac_ros.core.kkt import hessian_form
    from pcac_ros.core.realization import toeplitz_from_markov
    rng = np.random.default_rng(5)
    ell = 50
    qp = MPCQP(ell, 1, 1, Q, R, -10.0, 10.0, -5.0, 5.0)
    h = np.r_[0.0, rng.standard_normal(ell - 1) * np.logspace(4, -3, ell - 1)]
    free, u_k = rng.standard_normal(ell), np.array([0.7])
    M, b = qp.siso_least_squares_data(free, h, u_k[0])
    M_ref, b_ref = ls_form(free, toeplitz_from_markov(h), u_k)
    assert np.array_equal(M, M_ref) and np.array_equal(b, b_ref)
    flag, H, g, lo, hi, scale = hessian_form(M, b, qp.rDtD, qp._lo_rows, qp._hi_rows, u_k, 1, 1)
    assert flag == 1
    Hd = M.T @ M
    assert abs(scale / Hd.diagonal().max() - 1) < 1e-14
    np.testing.assert_allclose(H, Hd / scale, rtol=0, atol=1e-13)
    np.testing.assert_allclose(g, -(M.T @ b) / scale, rtol=0,
                               atol=1e-13 * np.abs(M.T @ b).max() / scale)
    _, lo_ref, hi_ref = rows_and_bounds(ell, 1, u_k, 10.0, 5.0)
    assert np.array_equal(lo, lo_ref) and np.array_equal(hi, hi_ref)
    for bad in (np.nan, np.inf):
        M_bad, b_bad = M.copy(), b.copy()
        M_bad[7, 2] = bad
        assert hessian_form(M_bad, b, qp.rDtD, qp._lo_rows, qp._hi_rows, u_k, 1, 1)[0] == 0
        b_bad[3] = bad
        assert hessian_form(M, b_bad, qp.rDtD, qp._lo_rows, qp._hi_rows, u_k, 1, 1)[0] == 0
    M_bad = M.copy()
    M_bad[20, 3] *= 1.5
    assert hessian_form(M_bad, b, qp.rDtD, qp._lo_rows, qp._hi_rows, u_k, 1, 1)[0] == 2
    # a top block that is not Toeplitz still gets the verified optimum (dense products)
    A, lo_c, hi_c = rows_and_bounds(ell, 1, u_k, 10.0, 5.0)
    res = qp.solve_lsq(M_bad, b, u_k)
    assert res.status == "exact"
    J, J_ref = cost(M_bad, b, res.U), cost(M_bad, b, clarabel_reference(M_bad, b, A, lo_c, hi_c))
    assert abs(J - J_ref) <= 1e-9 * J_ref


def test_fused_snap_check_decides_as_the_stepwise_one():
    """The one-pass snap and check of m = 1 (LeastSquaresQP.snap_solve) on DAQP's answer to the
    recorded QPs: it accepts exactly when the step-by-step snap of LeastSquaresQP.solve does,
    with the same plan, working set and multipliers, and an accepted plan has Clarabel's
    cost; the same point moved off the minimizer along its free inputs is refused."""
    from pcac_ros.core.engine import build_disturbance, build_plant, simulate
    from pcac_ros.core.pcac import PCAC
    from pcac_ros.core.scenario import validate
    from pcac_ros.offline.bench import _keep_qps
    params = validate({"controller": "pcac", "sample_interval": 0.25, "duration": 60.0,
                       "score_window": 30.0})
    ctrl = PCAC()
    kept = _keep_qps(ctrl.qp, 240, 12)            # QPs of a run: the snap mostly passes
    simulate(build_plant(params), build_disturbance(params), ctrl, 60.0)
    cases = [(0.25, i, *ls_form(free, T, u_k), u_k) for i, (free, T, u_k) in
             enumerate((f, T, u) for _, _, f, T, u in recorded_cases())]
    cases += [(0.25, i, M, b, u_k) for i, (M, b, u_k) in enumerate(kept)]
    accepted = refused = 0
    for ts, k, M, b, u_k in cases:
        qp = MPCQP(50, 1, 1, Q, R, -10.0, 10.0, -5.0, 5.0)
        H, g, lo, hi = qp.hessian_form(M, b, u_k)
        U_d, lam_d = qp.dense_active_set_solve(H, g, lo, hi)
        assert U_d is not None
        fused = qp.lsq.snap_solve(M, b, lo, hi, lam_d, U_d)
        stepwise = qp.lsq.solve(M, b, lo, hi, np.sign(lam_d), (), snap_from=U_d)
        assert (fused is not None) == (stepwise is not None and stepwise.finish == "snap"), (ts, k)
        if fused is None:
            refused += 1
            continue
        accepted += 1
        assert np.array_equal(fused.U, stepwise.U) and np.array_equal(fused.side, stepwise.side)
        assert np.array_equal(fused.lam, stepwise.lam)
        A, _, _ = rows_and_bounds(50, 1, u_k, 10.0, 5.0)
        J, J_ref = cost(M, b, fused.U), cost(M, b, clarabel_reference(M, b, A, lo, hi))
        assert J <= J_ref * (1 + 1e-9) and J_ref <= J * (1 + 1e-9), (ts, k)
        free_inputs = fused.side[:50] == 0
        if free_inputs.any():
            moved = fused.U + 1e-6 * (1.0 + np.abs(fused.U).max()) * free_inputs
            assert qp.lsq.snap_solve(M, b, lo, hi, lam_d, moved) is None, (ts, k)
    assert accepted > 0 and refused > 0, (accepted, refused)


@pytest.mark.parametrize("p,m", [(1, 1), (2, 2), (2, 1), (1, 2), (3, 2)])
def test_block_toeplitz_hessian_equals_the_dense_products(p, m):
    """Any p, m: ``H = M^T M`` and ``g = -M^T b`` from the block Toeplitz recursion equal the
    dense products to round-off, for the T (46) of a random system with Markov parameters
    spanning 1e4 (prediction_matrices, inputs and outputs interleaved per step); a top block
    that is not block Toeplitz is refused; the scaled form and bounds of stage 1 follow."""
    from pcac_ros.core.kkt import block_toeplitz_hessian, hessian_form
    from pcac_ros.core.realization import prediction_matrices
    rng = np.random.default_rng(10 * p + m)
    ell, nx = 12, 4
    A = np.diag(rng.uniform(0.3, 0.95, nx)) * 1.05
    B, C = rng.standard_normal((nx, m)) * 50, rng.standard_normal((p, nx))
    _, T = prediction_matrices(A, B, C, ell)
    qp = MPCQP(ell, p, m, Q, R, -10.0, 10.0, -5.0, 5.0)
    u_k = rng.uniform(-1, 1, m)
    M, b = qp.least_squares_data(rng.standard_normal(ell * p), T, u_k)
    H, g, ok = block_toeplitz_hessian(M, b, qp.rDtD, p, m)
    assert ok
    Hd, gd = M.T @ M, -(M.T @ b)
    np.testing.assert_allclose(H, Hd, rtol=0, atol=1e-13 * np.abs(Hd).max())
    np.testing.assert_allclose(g, gd, rtol=0, atol=1e-13 * np.abs(gd).max())
    assert np.array_equal(H, H.T)
    if p == m == 1:                # the SISO kernel is the same recursion without block loops
        from pcac_ros.core.kkt import toeplitz_hessian
        H1, g1, ok1 = toeplitz_hessian(M, b, qp.rDtD)
        assert ok1 and np.array_equal(H1, H) and np.array_equal(g1, g)
    flag, Hs, gs, lo, hi, scale = hessian_form(M, b, qp.rDtD, qp._lo_rows, qp._hi_rows, u_k,
                                               p, m)
    assert flag == 1 and scale == H.diagonal().max()
    assert np.array_equal(Hs, H / scale) and np.array_equal(gs, g / scale)
    _, lo_ref, hi_ref = rows_and_bounds(ell, m, u_k, 10.0, 5.0)
    assert np.array_equal(lo, lo_ref) and np.array_equal(hi, hi_ref)
    for i, j in ((p * 3, m * 7), (p * 9 + p - 1, m * 2 + m - 1)):
        T_bad = T.copy()
        T_bad[i, j] += 1e-3                        # above the diagonal / off its block diagonal
        M_bad, _ = qp.least_squares_data(np.zeros(ell * p), T_bad, u_k)
        assert not block_toeplitz_hessian(M_bad, b, qp.rDtD, p, m)[2]


def test_fused_snap_check_mimo_decides_as_the_stepwise_one():
    """m = 2 (inputs reordered channel by channel inside the check): the one-pass snap and
    check accepts exactly when the step-by-step one does, with the same plan, working set and
    multipliers in the original order, on the QPs of a MIMO 2x2 run; a point moved off the
    minimizer is refused."""
    from pcac_ros.core import engine
    from pcac_ros.core.scenario import load_scenario_file
    from pcac_ros.offline.bench import _keep_qps
    params = load_scenario_file(Path(__file__).parents[1] / "config" / "mimo_2x2_ts0.25.yaml",
                                {"duration": 60.0, "score_window": 30.0})
    ctrl = engine.build_controller(params)
    kept = _keep_qps(ctrl.qp, 240, 12)
    engine.simulate(engine.build_plant(params), engine.build_disturbance(params), ctrl, 60.0)
    ell, m = ctrl.qp.ell, ctrl.qp.m
    accepted = 0
    for M, b, u_k in kept:
        qp = MPCQP(ell, ctrl.qp.p, m, ctrl.qp.q, ctrl.qp.r, ctrl.qp.u_min, ctrl.qp.u_max,
                   ctrl.qp.du_min, ctrl.qp.du_max)
        H, g, lo, hi = qp.hessian_form(M, b, u_k)
        U_d, lam_d = qp.dense_active_set_solve(H, g, lo, hi)
        fused = qp.lsq.snap_solve(M, b, lo, hi, lam_d, U_d)
        stepwise = qp.lsq.solve(M, b, lo, hi, np.sign(lam_d), (), snap_from=U_d)
        assert (fused is not None) == (stepwise is not None and stepwise.finish == "snap")
        if fused is None:
            continue
        accepted += 1
        assert np.array_equal(fused.U, stepwise.U) and np.array_equal(fused.side, stepwise.side)
        assert np.array_equal(fused.lam, stepwise.lam)
        assert qp.lsq.kkt(M, b, lo, hi, fused.U, fused.side)
        free_inputs = fused.side[:ell * m] == 0
        if free_inputs.any():
            moved = fused.U + 1e-6 * (1.0 + np.abs(fused.U).max()) * free_inputs
            assert qp.lsq.snap_solve(M, b, lo, hi, lam_d, moved) is None
    assert accepted > 0


def _move_error_bound_module():
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "move_error_bound", Path(__file__).parents[1] / "bench" / "move_error_bound.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _exact_least_squares(M, b):
    """argmin |M U - b| in rationals (normal equations, Gauss-Jordan): exact in the float data."""
    from fractions import Fraction
    rows, n = M.shape
    Mf = [[Fraction(float(v)) for v in row] for row in M]
    bf = [Fraction(float(v)) for v in b]
    A = [[sum(Mf[i][r] * Mf[i][c] for i in range(rows)) for c in range(n)] +
         [sum(Mf[i][r] * bf[i] for i in range(rows))] for r in range(n)]
    for c in range(n):
        p = next(r for r in range(c, n) if A[r][c] != 0)
        A[c], A[p] = A[p], A[c]
        A[c] = [v / A[c][c] for v in A[c]]
        for r in range(n):
            if r != c and A[r][c] != 0:
                A[r] = [a - A[r][c] * e for a, e in zip(A[r], A[c])]
    return [row[-1] for row in A]


def test_exact_error_bound_holds_on_small_least_squares_problems():
    """The bound the next test uses, ``|U - U*| <= |M^T (M U - b)| / sigma_min^2`` with the
    gradient in exact integers: its gradient norm equals the rational one to an ulp at scales
    1e-80 ... 1e80, and the bound is never below the true error against the rational
    minimizer, for ill-conditioned large-residual problems and a plan moved off the minimizer
    (nor above it by more than cond(M)^2)."""
    from fractions import Fraction
    meb = _move_error_bound_module()
    rng = np.random.default_rng(7)
    F = lambda x: Fraction(float(x))                                     # noqa: E731
    for scale in (1e-80, 1e-5, 1.0, 1e40, 1e80):
        M, b, U = scale * rng.standard_normal((7, 3)), scale * rng.standard_normal(7), \
            rng.standard_normal(3)
        g = [sum(F(M[i, j]) * (sum(F(M[i, c]) * F(U[c]) for c in range(3)) - F(b[i]))
                 for i in range(7)) for j in range(3)]
        exact = Fraction(meb.exact_gradient_norm(M, b, U)) ** 2 / sum(x * x for x in g)
        assert abs(float(exact) - 1) < 5e-16, scale
    for trial in range(6):
        M = rng.standard_normal((9, 4)) @ np.diag([1.0, 1e-2, 1e-4, 10.0 ** -trial])
        b = 1e3 * rng.standard_normal(9)
        exact = _exact_least_squares(M, b)
        cond = np.linalg.cond(M)
        for U in (np.linalg.lstsq(M, b, rcond=None)[0],
                  np.linalg.lstsq(M, b, rcond=None)[0] * (1 + 1e-9)):
            err = float(sum((Fraction(float(u)) - e) ** 2 for u, e in zip(U, exact))) ** 0.5
            bound = meb.relative_error_bound(M, b, U) * np.linalg.norm(U)
            assert err <= bound <= 1.1 * cond ** 2 * err, trial


def test_first_pcac_moves_are_the_exact_minimizer():
    """The first PCAC steps at T_s = 0.25 (model still theta_0, inputs 3e-14 ... 8e-4, QPs
    with a residual far larger than M U and no bound active): every applied plan is the exact
    minimizer of its QP to within 1e-12 relative, a bound in exact arithmetic. A QR
    solution is good only to about eps cond(M)^2 |r| / (|M| |U|) there (1.6e-7 at step 2 in
    docs/performance.md), so a plan that is verified by its KKT check alone need not meet
    this; and the bound sees a 1e-10 change of the plan."""
    from pcac_ros.core import engine
    from pcac_ros.core.scenario import load_scenario_file
    meb = _move_error_bound_module()
    params = load_scenario_file(Path(__file__).parents[1] / "config" / "pcac_ts0.25.yaml",
                                {"duration": 1.5, "score_window": 1.0})
    ctrl = engine.build_controller(params)
    kept, solve_lsq = [], ctrl.qp.solve_lsq

    def recording(M, b, u_k):
        res = solve_lsq(M, b, u_k)
        kept.append((np.array(M), np.array(b), res.U.copy(), res.status,
                     ctrl.qp.last_side.copy()))
        return res
    ctrl.qp.solve_lsq = recording
    engine.simulate(engine.build_plant(params), engine.build_disturbance(params), ctrl, 1.5)
    assert len(kept) == 6
    for k, (M, b, U, status, side) in enumerate(kept[1:], start=1):
        assert status == "exact" and not side.any(), k
        assert 1e-14 < abs(U[0]) < 1e-2, k               # the small first inputs
        assert meb.relative_error_bound(M, b, U) < 1e-12, k
        assert meb.relative_error_bound(M, b, U * (1 + 1e-10)) > 1e-11, k


def test_bench_floor_solves_the_kept_qps_in_passes_as_stage_one_sees_them():
    """`pcac-ros bench`'s floor: as many cold DAQP solves as asked, cycling through the kept
    QPs in order, each formed by stage 1's own `hessian_form` just before its solve, and a QP
    with non-finite data is skipped, not timed."""
    from pcac_ros.core import engine
    from pcac_ros.core.scenario import validate
    from pcac_ros.offline.bench import _keep_qps, daqp_floor_ms, finite_qps
    params = validate({"controller": "pcac", "sample_interval": 0.05, "duration": 10.0,
                       "score_window": 5.0})
    ctrl = engine.build_controller(params)
    kept = _keep_qps(ctrl.qp, 200, 5)
    engine.simulate(engine.build_plant(params), engine.build_disturbance(params), ctrl, 10.0)
    assert len(kept) == 5
    M, b, u_k = kept[2]
    bad = (M, np.where(np.arange(b.size) == 3, np.nan, b), u_k)
    problems = kept[:2] + [bad] + kept[2:]
    seen = []
    form = ctrl.qp.hessian_form

    def recording(M, b, u_k):
        out = form(M, b, u_k)
        seen.append(next(i for i, p in enumerate(problems) if p[1] is b))
        return out
    ctrl.qp.hessian_form = recording
    finite = finite_qps(ctrl.qp, problems)
    assert len(finite) == 5 and all(p is not bad for p in finite)
    wall, cpu = daqp_floor_ms(ctrl.qp, finite, solves=13)
    assert wall.shape == cpu.shape == (13,)
    assert np.all(wall > 0) and np.all(np.isfinite(cpu))
    timed = seen[5:]          # after one untimed pass that drops the non-finite QP
    assert timed == [[0, 1, 3, 4, 5][i % 5] for i in range(13)]
    assert daqp_floor_ms(ctrl.qp, finite)[0].shape == (5,)
    assert daqp_floor_ms(ctrl.qp, finite_qps(ctrl.qp, [bad]), solves=10)[0].shape == (0,)


def test_bench_compares_each_run_with_its_own_floor():
    """The target's ratio is the median over the runs of each run's step over its own floor.
    Three runs of 2x their floor, the second on a machine twice as slow for both: every run
    reads 2x, and so does the ratio. When the slow phase catches only the second run's steps,
    that run reads 4x, the median over the runs still 2x; pooled over the runs, the p99 of the
    steps (the slow run's) over that of the floors (all fast) would read about 4x."""
    from pcac_ros.offline.bench import ratios_each_run
    rng = np.random.default_rng(7)
    base = [rng.uniform(0.05, 0.06, 500) for _ in range(3)]
    floors = [f * speed for f, speed in zip(base, (1.0, 2.0, 1.0))]
    steps = [2.0 * f[::-1] for f in floors]
    for q in (50, 99):
        assert np.allclose(ratios_each_run(steps, floors, q), 2.0, rtol=1e-12)
    steps = [2.0 * base[0], 4.0 * base[1], 2.0 * base[2]]      # the floors all fast
    floors = base
    for q in (50, 99):
        each = ratios_each_run(steps, floors, q)
        assert np.allclose(each, [2.0, 4.0, 2.0], rtol=1e-12), each
        assert np.median(each) == pytest.approx(2.0, rel=1e-12)
    pooled_p99 = (np.percentile(np.concatenate(steps), 99)
                  / np.percentile(np.concatenate(floors), 99))
    assert pooled_p99 > 3.5
