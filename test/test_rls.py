"""RLS (24)-(33) and variable-rate forgetting (34)-(36).

RLS is checked against the exact minimizer of (25), computed as a regularized batch least-squares
problem with ``numpy.linalg.lstsq``; VRF against (34)-(36) evaluated here from the raw residual
windows, and against ``scipy.stats.f``.
"""
import math

import numpy as np
import pytest
from scipy.stats import f as f_dist

from pcac_ros.core.rls import RecursiveLeastSquares, VariableRateForgetting, vrf_constants


# --- data -------------------------------------------------------------------------------------
def arx_data(F, G, K, rng, noise=0.0, u=None):
    """y_k = -sum F_i y_{k-i} + sum G_i u_{k-i} + e_k, zero history, random input.

    F: (n, p, p), G: (n, p, m). Returns y (K, p), u (K, m)."""
    n, p, m = F.shape[0], F.shape[1], G.shape[2]
    u = rng.standard_normal((K, m)) if u is None else u
    y = np.zeros((K, p))
    for k in range(K):
        acc = noise * rng.standard_normal(p)
        for i in range(1, n + 1):
            if k - i >= 0:
                acc += -F[i - 1] @ y[k - i] + G[i - 1] @ u[k - i]
        y[k] = acc
    return y, u


def regressors(y, u, n):
    """r_k = [-y_{k-1}; ..; -y_{k-n}; u_{k-1}; ..; u_{k-n}] (zero before k = 0), (K, n(p+m))."""
    K, p = y.shape
    m = u.shape[1]
    ypad = np.vstack([np.zeros((n, p)), y])
    upad = np.vstack([np.zeros((n, m)), u])
    rows = []
    for k in range(K):
        yp = [ypad[n + k - i] for i in range(1, n + 1)]
        up = [upad[n + k - i] for i in range(1, n + 1)]
        rows.append(np.concatenate([-np.concatenate(yp), np.concatenate(up)]))
    return np.array(rows)


def histories(y, u, k, n):
    """Newest-first y_past, u_past at step k, zeros before the start."""
    p, m = y.shape[1], u.shape[1]
    yp = np.zeros((n, p))
    up = np.zeros((n, m))
    for i in range(1, n + 1):
        if k - i >= 0:
            yp[i - 1] = y[k - i]
            up[i - 1] = u[k - i]
    return yp, up


def run_rls(rls, y, u):
    thetas, lams, zs = [], [], []
    for k in range(len(y)):
        yp, up = histories(y, u, k, rls.n)
        rls.update(y[k], yp, up)
        thetas.append(rls.theta.copy())
        lams.append(rls.lam)
        zs.append(rls.z.copy())
    return np.array(thetas), np.array(lams), np.array(zs)


def stable_siso(rng):
    # poles 0.9 e^{+-0.5i} and 0.5, 0.3 -> A(q) = (1 - 1.8cos(.5) q^-1 + .81 q^-2)(1 - .8 q^-1 + .15 q^-2)
    a = np.polymul([1, -1.8 * math.cos(0.5), 0.81], [1, -0.8, 0.15])
    F = a[1:].reshape(4, 1, 1)
    G = np.array([1.0, 0.5, -0.3, 0.2]).reshape(4, 1, 1)
    return F, G


def stable_mimo(rng, n=2, p=2, m=2):
    while True:
        F = 0.3 * rng.standard_normal((n, p, p))
        G = rng.standard_normal((n, p, m))
        # companion matrix of the AR part must be stable
        A = np.zeros((n * p, n * p))
        A[:, :p] = -F.reshape(n * p, p)
        A[:-p, p:] += np.eye((n - 1) * p)
        if np.abs(np.linalg.eigvals(A)).max() < 0.9:
            return F, G


def true_theta(F, G):
    """vec[F_1 .. F_n G_1 .. G_n] (27), column-major vec."""
    Theta = np.hstack(list(F) + list(G))
    return Theta.reshape(-1, order="F")


# --- RLS ----------------------------------------------------------------------------------------
def test_rls_recovers_siso_arx_and_equals_batch_ls():
    rng = np.random.default_rng(10)
    F, G = stable_siso(rng)
    n, K, p0 = 4, 300, 1e6
    y, u = arx_data(F, G, K, rng)
    rls = RecursiveLeastSquares(n, p=1, m=1, p0=p0, theta0=0.0)
    thetas, lams, _ = run_rls(rls, y, u)
    assert np.all(lams == 1.0)
    # regularized batch LS: min ||Y - R theta||^2 + theta^T theta / p0
    R = regressors(y, u, n)
    Ra = np.vstack([R, np.eye(R.shape[1]) / math.sqrt(p0)])
    Ya = np.concatenate([y[:, 0], np.zeros(R.shape[1])])
    th_batch = np.linalg.lstsq(Ra, Ya, rcond=None)[0]
    np.testing.assert_allclose(rls.theta, th_batch, rtol=0, atol=1e-8 * np.abs(th_batch).max())
    # noise-free, persistently exciting: the true coefficients, up to the bias of the tiny prior
    # weight, |bias| <= ||(R^T R)^-1|| ||theta_true|| / p0
    th_true = true_theta(F, G)
    bias_bound = np.linalg.norm(np.linalg.inv(R.T @ R), 2) * np.linalg.norm(th_true) / p0
    assert bias_bound < 1e-4
    assert np.linalg.norm(rls.theta - th_true) <= 1.01 * bias_bound + 1e-9
    Fh, Gh = rls.coefficients()
    np.testing.assert_allclose(Fh, F, atol=1e-4)
    np.testing.assert_allclose(Gh, G, atol=1e-4)


def weighted_batch_theta(R, y, lam_seq, k, p0, Theta0):
    """argmin J_k of (25) as weighted regularized batch least squares in matrix form,
    y_i = Theta r_i: data weights prod_{j=i+1}^k lambda_j, prior weight prod_{j<=k} lambda_j /
    p0 on |Theta - Theta0|_F^2; returns theta = vec(Theta) (column-major, (27))."""
    w = np.array([np.prod(lam_seq[i + 1:k + 1]) for i in range(k + 1)])
    w0 = np.prod(lam_seq[:k + 1])
    Ra = np.vstack([R[:k + 1] * np.sqrt(w)[:, None], np.sqrt(w0 / p0) * np.eye(R.shape[1])])
    Ya = np.vstack([y[:k + 1] * np.sqrt(w)[:, None], np.sqrt(w0 / p0) * Theta0.T])
    return np.linalg.lstsq(Ra, Ya, rcond=None)[0].T.reshape(-1, order="F")


class Prescribed:
    """A forgetting source that returns a given lambda sequence, one value per update."""

    def __init__(self, lam_seq):
        self.lam_seq, self.k = lam_seq, 0

    def reset(self):
        self.k = 0

    def update(self, z):
        lam = self.lam_seq[self.k]
        self.k += 1
        return lam


def test_rls_minimizes_cost_25_with_prior_and_forgetting():
    """Exact identity at every step: theta_{k+1} = argmin J_k of (25) for an arbitrary prescribed
    lambda sequence, prior P0 = p0 I and theta0 != 0, i.e. the weighted regularized batch LS with
    data weights rho_i / rho_k = prod_{j=i+1}^k lambda_j and prior weight 1/rho_k."""
    rng = np.random.default_rng(11)
    F, G = stable_siso(rng)
    n, K, p0 = 4, 120, 1.0
    y, u = arx_data(F, G, K, rng, noise=0.05)
    lam_seq = np.where(rng.random(K) < 0.3, rng.uniform(0.8, 1.0, K), 1.0)
    theta0 = 0.1 * rng.standard_normal(2 * n)

    rls = RecursiveLeastSquares(n, p=1, m=1, p0=p0, theta0=theta0, forgetting=Prescribed(lam_seq))
    thetas, lams, zs = run_rls(rls, y, u)
    np.testing.assert_array_equal(lams, lam_seq)
    R = regressors(y, u, n)
    for k in (0, 5, 30, K - 1):
        th = weighted_batch_theta(R, y, lam_seq, k, p0, theta0[None, :])
        np.testing.assert_allclose(thetas[k], th, rtol=0, atol=1e-9 * max(1, np.abs(th).max()))
    # the residual (29) is the a-priori one, z_k = y_k - phi_k theta_k
    for k in (1, 50, K - 1):
        assert zs[k][0] == pytest.approx(y[k, 0] - R[k] @ thetas[k - 1], abs=1e-12)
    assert zs[0][0] == pytest.approx(y[0, 0] - R[0] @ theta0, abs=1e-15)


def test_rls_mimo_minimizes_cost_25_with_prior_and_forgetting():
    """p = m = 2 (the block update of (30)-(33)): theta_{k+1} = argmin J_k of (25) for a
    prescribed lambda sequence with lambda < 1, prior p0 I and theta0 != 0, against the weighted
    regularized batch least squares in matrix form, y_k = Theta r_k, theta = vec(Theta)."""
    rng = np.random.default_rng(21)
    n, p, m, K, p0 = 2, 2, 2, 150, 1.0
    F, G = stable_mimo(rng, n, p, m)
    y, u = arx_data(F, G, K, rng, noise=0.05)
    lam_seq = np.where(rng.random(K) < 0.4, rng.uniform(0.7, 1.0, K), 1.0)
    assert (lam_seq < 0.9).sum() > 10
    n_theta = n * p * (m + p)
    theta0 = 0.1 * rng.standard_normal(n_theta)
    Theta0 = theta0.reshape(p, n * (p + m), order="F")

    rls = RecursiveLeastSquares(n, p=p, m=m, p0=p0, theta0=theta0, forgetting=Prescribed(lam_seq))
    thetas, lams, zs = run_rls(rls, y, u)
    np.testing.assert_array_equal(lams, lam_seq)
    R = regressors(y, u, n)
    for k in (0, 7, 60, K - 1):
        th = weighted_batch_theta(R, y, lam_seq, k, p0, Theta0)
        np.testing.assert_allclose(thetas[k], th, rtol=0, atol=1e-9 * max(1, np.abs(th).max()))
    for k in (1, 50, K - 1):
        z_ref = y[k] - thetas[k - 1].reshape(p, -1, order="F") @ R[k]
        np.testing.assert_allclose(zs[k], z_ref, rtol=0, atol=1e-12)


def test_rls_mimo_recovers_arx_and_equals_batch_ls():
    rng = np.random.default_rng(12)
    n, p, m, K, p0 = 2, 2, 2, 200, 1e6
    F, G = stable_mimo(rng, n, p, m)
    y, u = arx_data(F, G, K, rng)
    rls = RecursiveLeastSquares(n, p=p, m=m, p0=p0, theta0=0.0)
    assert rls.n_theta == n * p * (m + p)
    run_rls(rls, y, u)
    # batch LS in matrix form: y_k = Theta r_k; prior theta^T theta / p0 = ||Theta||_F^2 / p0
    R = regressors(y, u, n)
    Ra = np.vstack([R, np.eye(R.shape[1]) / math.sqrt(p0)])
    Ya = np.vstack([y, np.zeros((R.shape[1], p))])
    ThetaT = np.linalg.lstsq(Ra, Ya, rcond=None)[0]
    np.testing.assert_allclose(rls.coefficient_matrix(), ThetaT.T, rtol=0,
                               atol=1e-8 * np.abs(ThetaT).max())
    # (27)-(28): theta = vec(Theta) and phi_k theta = Theta r_k with phi_k = r_k^T kron I_p
    np.testing.assert_allclose(rls.theta, ThetaT.T.reshape(-1, order="F"), atol=1e-8)
    phi = np.kron(R[7][None, :], np.eye(p))
    np.testing.assert_allclose(phi @ rls.theta, rls.coefficient_matrix() @ R[7], atol=1e-12)
    Fh, Gh = rls.coefficients()
    th_true = true_theta(F, G)
    bias_bound = np.linalg.norm(np.linalg.inv(R.T @ R), 2) * np.linalg.norm(th_true) / p0
    assert bias_bound < 1e-4
    assert np.linalg.norm(rls.theta - th_true) <= 1.01 * bias_bound + 1e-9
    np.testing.assert_allclose(Fh, F, atol=1e-4)
    np.testing.assert_allclose(Gh, G, atol=1e-4)


def test_rls_reset_restores_prior():
    rls = RecursiveLeastSquares(3, p=1, m=1, p0=2.0, theta0=1e-10)
    rng = np.random.default_rng(0)
    for _ in range(10):
        rls.update(rng.standard_normal(1), rng.standard_normal((3, 1)), rng.standard_normal((3, 1)))
    rls.reset()
    np.testing.assert_array_equal(rls.theta, np.full(6, 1e-10))
    np.testing.assert_array_equal(rls.P, 2.0 * np.eye(6))


# --- VRF ----------------------------------------------------------------------------------------
def test_vrf_constants_paper_values():
    a, b, c, f = vrf_constants(1, 40, 200, 0.001)
    assert a == pytest.approx(238 / 196, rel=1e-14)
    assert b == pytest.approx(200.0, rel=1e-12)
    assert c == pytest.approx(0.2, rel=1e-12)
    assert f == pytest.approx(f_dist.ppf(1 - 0.001, 40, b), rel=1e-12)
    assert f == pytest.approx(f_dist.ppf(0.999, 40, 200), rel=1e-9)


@pytest.mark.parametrize("p,tau_n,tau_d,alpha", [(2, 40, 200, 0.01), (1, 10, 50, 0.05),
                                                  (3, 20, 100, 0.001)])
def test_vrf_constants_formula_36(p, tau_n, tau_d, alpha):
    a = (tau_n + tau_d - p - 1) * (tau_d - 1) / ((tau_d - p - 3) * (tau_d - p))
    b = 4 + (p * tau_n + 2) / (a - 1)
    c = p * tau_n * (b - 2) / (b * (tau_d - p - 1))
    got = vrf_constants(p, tau_n, tau_d, alpha)
    np.testing.assert_allclose(got, [a, b, c, f_dist.ppf(1 - alpha, p * tau_n, b)], rtol=1e-12)


def test_vrf_constants_reject_bad_windows():
    for args in [(1, 200, 200, 0.001), (1, 300, 200, 0.001), (3, 2, 200, 0.001)]:
        with pytest.raises(ValueError):
            vrf_constants(*args)


def reference_lambda(window_n, window_d, p, tau_n, tau_d, eta, alpha):
    """(34)-(35) from raw windows: unbiased sample (co)variances; p > 1 via trace / p."""
    a, b, c, f = (None, None, None, None)
    a = (tau_n + tau_d - p - 1) * (tau_d - 1) / ((tau_d - p - 3) * (tau_d - p))
    b = 4 + (p * tau_n + 2) / (a - 1)
    c = p * tau_n * (b - 2) / (b * (tau_d - p - 1))
    f = f_dist.ppf(1 - alpha, p * tau_n, b)
    if p == 1:
        ratio = np.var(window_n, ddof=1) / np.var(window_d, ddof=1)
    else:
        Sn = np.cov(window_n.T, ddof=1)
        Sd = np.cov(window_d.T, ddof=1)
        ratio = np.trace(Sn @ np.linalg.inv(Sd)) / p
    g = math.sqrt(tau_n / tau_d * ratio / c) - math.sqrt(f)
    return (1.0 / (1.0 + eta * g) if g > 0 else 1.0), g


@pytest.mark.parametrize("p", [1, 2])
def test_vrf_lambda_equals_equations_34_35(p):
    tau_n, tau_d, eta, alpha = 40, 200, 0.1, 0.001
    vrf = VariableRateForgetting(p=p, eta=eta, tau_n=tau_n, tau_d=tau_d, significance=alpha)
    rng = np.random.default_rng(20 + p)
    # white noise whose scale jumps up (forgetting) and down (no forgetting)
    scale = np.concatenate([np.ones(400), 4 * np.ones(150), 0.3 * np.ones(200)])
    z = rng.standard_normal((len(scale), p)) * scale[:, None]
    forgot = 0
    for k in range(len(z)):
        lam = vrf.update(z[k])
        if k < tau_d:
            assert lam == 1.0                  # fewer than tau_d + 1 residuals
            continue
        ref, g = reference_lambda(z[k - tau_n:k + 1], z[k - tau_d:k + 1], p, tau_n, tau_d, eta,
                                  alpha)
        assert lam == pytest.approx(ref, rel=1e-12, abs=1e-12)
        assert vrf.last_g == pytest.approx(g, rel=1e-9, abs=1e-12)
        forgot += lam < 1
    assert forgot >= 3                       # the variance jump did trigger forgetting


def test_vrf_keeps_lambda_one_on_stationary_white_noise():
    vrf = VariableRateForgetting()           # paper values, alpha = 0.001
    rng = np.random.default_rng(30)
    z = rng.standard_normal(20000)
    lam = np.array([vrf.update(np.array([v])) for v in z])
    frac = np.mean(lam < 1.0)
    print(f"\nVRF on white noise: lambda < 1 in {100 * frac:.3f} % of 20000 steps")
    assert frac < 0.01


def test_vrf_detects_abrupt_change_and_speeds_reconvergence():
    """ARX data whose coefficients switch at k0: VRF forgets soon after k0 and re-converges to the
    new coefficients faster than lambda = 1."""
    rng = np.random.default_rng(31)
    F1, G1 = np.array([-1.5, 0.7]).reshape(2, 1, 1), np.array([1.0, 0.5]).reshape(2, 1, 1)
    F2, G2 = np.array([-1.2, 0.5]).reshape(2, 1, 1), np.array([0.5, -0.3]).reshape(2, 1, 1)
    K, k0, noise = 3000, 1500, 0.01
    u = rng.standard_normal((K, 1))
    y = np.zeros((K, 1))
    for k in range(K):
        F, G = (F1, G1) if k < k0 else (F2, G2)
        acc = noise * rng.standard_normal(1)
        for i in range(1, 3):
            if k - i >= 0:
                acc += -F[i - 1] @ y[k - i] + G[i - 1] @ u[k - i]
        y[k] = acc
    vrf_rls = RecursiveLeastSquares(2, p0=1e6, theta0=0.0, forgetting=VariableRateForgetting())
    plain = RecursiveLeastSquares(2, p0=1e6, theta0=0.0)
    th_v, lam_v, _ = run_rls(vrf_rls, y, u)
    th_p, _, _ = run_rls(plain, y, u)
    true1, true2 = true_theta(F1, G1), true_theta(F2, G2)
    # before the change: converged, (almost) no forgetting
    assert np.mean(lam_v[:k0] < 1) < 0.01
    assert np.linalg.norm(th_v[k0 - 1] - true1) < 1e-2
    # forgetting starts within a few steps of the change
    first = int(np.argmax(lam_v[k0:] < 1))
    assert lam_v[k0 + first] < 1 and first < 10
    # and the estimate moves to the new coefficients faster than with lambda = 1
    errs = []
    for dk in (100, 300, 1400):
        e_v = np.linalg.norm(th_v[k0 + dk] - true2)
        e_p = np.linalg.norm(th_p[k0 + dk] - true2)
        errs.append((dk, e_v, e_p))
        assert e_v < 0.8 * e_p, (dk, e_v, e_p)
    print(f"\nVRF after the switch: first lambda < 1 at k0 + {first}; "
          f"|theta - theta_new| (VRF, lambda = 1): {errs}")
