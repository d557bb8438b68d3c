"""Recursive least squares with variable-rate forgetting, (24)-(36).

The ARX model (24) ``y_k = -sum F_i y_{k-i} + sum G_i u_{k-i}`` is identified online; the
coefficient vector (27) is ``theta = vec[F_1 .. F_n G_1 .. G_n]`` (column-major ``vec``) and the
regressor (28) is ``phi_k = [-y_{k-1}^T .. -y_{k-n}^T u_{k-1}^T .. u_{k-n}^T] kron I_p``, so that
``phi_k theta = Theta @ [-y_{k-1}; ..; u_{k-n}]`` with ``Theta = [F_1 .. G_n]`` (p x n(p+m)).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.stats import f as f_distribution


def vrf_constants(p: int, tau_n: int, tau_d: int, significance: float):
    """Constants ``a, b, c`` of (36) and the threshold ``f = F^{-1}_{p tau_n, b}(1 - alpha)``.

    With p = 1, tau_n = 40, tau_d = 200: a = 238/196, b = 200, c = 0.2 (docs/conventions.md).
    """
    if not (p <= tau_n < tau_d):
        raise ValueError(f"need p <= tau_n < tau_d, got p={p}, tau_n={tau_n}, tau_d={tau_d}")
    if tau_d - p - 3 <= 0:
        raise ValueError(f"need tau_d > p + 3, got tau_d={tau_d}, p={p}")
    a = (tau_n + tau_d - p - 1) * (tau_d - 1) / ((tau_d - p - 3) * (tau_d - p))
    b = 4.0 + (p * tau_n + 2) / (a - 1.0)
    c = p * tau_n * (b - 2.0) / (b * (tau_d - p - 1))
    f = float(f_distribution.ppf(1.0 - significance, p * tau_n, b))
    return a, b, c, f


@njit(cache=True)
def _window_covariances(buf, end, short):
    """Unbiased sample covariances (two-pass) of the rows of the whole ring buffer ``buf``
    (size x p) and of its newest ``short`` rows, which end at row ``end - 1`` (wrapping)."""
    size, p = buf.shape
    out = np.zeros((2, p, p))
    for w in range(2):
        count = size if w == 0 else short
        mean = np.zeros(p)
        for k in range(count):
            i = k if w == 0 else (end - 1 - k) % size
            for a in range(p):
                mean[a] += buf[i, a]
        for a in range(p):
            mean[a] /= count
        for k in range(count):
            i = k if w == 0 else (end - 1 - k) % size
            for a in range(p):
                da = buf[i, a] - mean[a]
                for c in range(p):
                    out[w, a, c] += da * (buf[i, c] - mean[c])
        for a in range(p):
            for c in range(p):
                out[w, a, c] /= count - 1
    return out[0], out[1]


@njit(cache=True)
def _block_residual(theta, r, y):
    """``z_k = y_k - phi_k theta_k`` (29) with ``phi_k = r^T kron I_p`` (28), without phi."""
    p = y.size
    z = y.copy()
    for j in range(r.size):
        for a in range(p):
            z[a] -= r[j] * theta[j * p + a]
    return z


@njit(cache=True)
def _rls_block_update(P, theta, r, z, lam):
    """(30)-(32) for p >= 1 in place, with ``phi = r^T kron I_p`` used through its structure:
    ``L_k phi^T`` is a sum of strided columns of ``L_k = P_k / lambda``. ``P_{k+1} = L_k - W
    (L_k phi^T)^T`` with ``W = L_k phi^T S^{-1}``, ``S = I + phi L_k phi^T``; ``theta_{k+1} =
    theta_k + P_{k+1} phi^T z_k = theta_k + W z_k``; P symmetrized (the round-off of S^{-1}
    is not)."""
    N = P.shape[0]
    p = z.size
    LphiT = np.zeros((N, p))
    for i in range(N):
        for j in range(r.size):
            rj = r[j]
            for a in range(p):
                LphiT[i, a] += (P[i, j * p + a] / lam) * rj
    S = np.eye(p)
    for j in range(r.size):
        for a in range(p):
            for b in range(p):
                S[a, b] += r[j] * LphiT[j * p + a, b]
    Sinv = np.linalg.inv(S)
    W = LphiT @ Sinv
    for i in range(N):
        for j in range(i, N):
            v_ij = P[i, j] / lam
            v_ji = P[j, i] / lam
            for a in range(p):
                v_ij -= W[i, a] * LphiT[j, a]
                v_ji -= W[j, a] * LphiT[i, a]
            v = 0.5 * (v_ij + v_ji)
            P[i, j] = v
            P[j, i] = v
    for i in range(N):
        for a in range(p):
            theta[i] += W[i, a] * z[a]


@njit(cache=True)
def _rls_siso_update(P, theta, r, z, lam):
    """(30)-(32) for p = 1 in place: ``L_k = P_k / lambda``, ``P_{k+1} = L_k - L_k r r^T L_k /
    (1 + r^T L_k r)``, ``theta_{k+1} = theta_k + P_{k+1} r z_k = theta_k + L_k r z_k / (1 + r^T
    L_k r)``. ``P_{k+1}`` stays bitwise symmetric: each entry is ``P_ij / lambda - a_i a_j / d``."""
    n = r.size
    unit = lam == 1.0                        # x / 1 is x: no divisions while lambda = 1
    Lr = np.zeros(n)
    for i in range(n):
        s = 0.0
        if unit:
            for j in range(n):
                s += P[i, j] * r[j]
        else:
            for j in range(n):
                s += (P[i, j] / lam) * r[j]
        Lr[i] = s
    denom = 1.0
    for i in range(n):
        denom += r[i] * Lr[i]
    for i in range(n):
        if unit:
            for j in range(n):
                P[i, j] = P[i, j] - (Lr[i] * Lr[j]) / denom
        else:
            for j in range(n):
                P[i, j] = P[i, j] / lam - (Lr[i] * Lr[j]) / denom
    step = z / denom
    for i in range(n):
        theta[i] += Lr[i] * step


class VariableRateForgetting:
    """Forgetting factor ``lambda_k`` of (34)-(35).

    ``lambda_k = 1 / (1 + eta * g * 1[g])`` with
    ``g = sqrt((tau_n/tau_d) * (Sigma_n Sigma_d^{-1}) / c) - sqrt(f)``, where ``Sigma_n`` and
    ``Sigma_d`` are unbiased sample variances of the residuals ``z_{k-tau_n..k}`` and
    ``z_{k-tau_d..k}``. For p > 1 the matrix ratio is read through ``trace(Sigma_n Sigma_d^{-1})/p``
    (docs/conventions.md). ``lambda_k = 1`` until ``tau_d + 1`` residuals exist.
    """

    def __init__(self, p: int = 1, eta: float = 0.1, tau_n: int = 40, tau_d: int = 200,
                 significance: float = 0.001):
        self.p, self.eta, self.tau_n, self.tau_d = p, float(eta), int(tau_n), int(tau_d)
        self.a, self.b, self.c, self.f = vrf_constants(p, self.tau_n, self.tau_d, significance)
        self.sqrt_f = math.sqrt(self.f)
        self.scale = (self.tau_n / self.tau_d) / self.c
        self.reset()

    def reset(self) -> None:
        self._buf = np.zeros((self.tau_d + 1, self.p))
        self._count = 0
        self.last_g = 0.0

    def update(self, z: np.ndarray) -> float:
        """Push residual ``z_k`` and return ``lambda_k``."""
        self._buf[self._count % (self.tau_d + 1)] = z
        self._count += 1
        if self._count < self.tau_d + 1:
            self.last_g = 0.0
            return 1.0
        # ring buffer: the newest tau_n + 1 rows end at index (count-1) mod (tau_d+1)
        end = self._count % (self.tau_d + 1)
        S_d, S_n = _window_covariances(self._buf, end, self.tau_n + 1)
        if self.p == 1:
            var_d, var_n = float(S_d[0, 0]), float(S_n[0, 0])
            if not var_d > 0.0:
                self.last_g = 0.0
                return 1.0
            ratio = var_n / var_d
        else:
            try:
                ratio = float(np.trace(np.linalg.solve(S_d.T, S_n.T).T)) / self.p
            except np.linalg.LinAlgError:
                self.last_g = 0.0
                return 1.0
        g = math.sqrt(max(self.scale * ratio, 0.0)) - self.sqrt_f
        self.last_g = g
        return 1.0 / (1.0 + self.eta * g) if g > 0.0 else 1.0


class ConstantForgetting:
    """A constant forgetting factor ``lambda_k = lambda`` (the usual exponential forgetting,
    for comparison with VRF); ``lambda = 1`` is ordinary RLS."""

    def __init__(self, factor: float):
        if not 0.0 < factor <= 1.0:
            raise ValueError(f"forgetting factor must be in (0, 1], got {factor}")
        self.factor = float(factor)
        self.last_g = 0.0

    def reset(self) -> None:
        pass

    def update(self, z: np.ndarray) -> float:
        return self.factor


class RecursiveLeastSquares:
    """RLS (30)-(32) for ``theta`` of (27) with an optional forgetting-factor source.

    Parameters
    ----------
    model_order : int
        ``n_hat``.
    p, m : int
        Number of outputs and inputs.
    p0 : float
        ``P_0 = p0 * I``.
    theta0 : float or array
        Initial estimate ``theta_0`` (scalar broadcast to every entry).
    forgetting : VariableRateForgetting, ConstantForgetting or None
        None gives ``lambda = 1`` (ordinary RLS).
    """

    def __init__(self, model_order: int, p: int = 1, m: int = 1, p0: float = 1.0,
                 theta0=1e-10,
                 forgetting: VariableRateForgetting | ConstantForgetting | None = None):
        self.n, self.p, self.m = int(model_order), int(p), int(m)
        self.n_theta = self.n * self.p * (self.p + self.m)
        self.p0 = p0
        self.theta0 = np.broadcast_to(np.asarray(theta0, dtype=float), (self.n_theta,)).copy()
        self.forgetting = forgetting
        self.reset()

    def reset(self) -> None:
        self.theta = self.theta0.copy()
        self.P = self.p0 * np.eye(self.n_theta)
        self.lam = 1.0
        self.z = np.zeros(self.p)
        if self.forgetting is not None:
            self.forgetting.reset()

    # --- views of theta -------------------------------------------------------------------
    def coefficient_matrix(self, theta=None) -> np.ndarray:
        """``Theta = [F_1 .. F_n G_1 .. G_n]`` (p x n(p+m)) from ``theta = vec(Theta)``."""
        th = self.theta if theta is None else theta
        return th.reshape((self.p, self.n * (self.p + self.m)), order="F")

    def coefficients(self, theta=None):
        """``(F, G)`` with ``F[i-1] = F_i`` (p x p) and ``G[i-1] = G_i`` (p x m)."""
        Th = self.coefficient_matrix(theta)
        n, p, m = self.n, self.p, self.m
        F = Th[:, :n * p].reshape(p, n, p).transpose(1, 0, 2)
        G = Th[:, n * p:].reshape(p, n, m).transpose(1, 0, 2)
        return F, G

    # --- update ---------------------------------------------------------------------------
    def regressor_vector(self, y_past: np.ndarray, u_past: np.ndarray) -> np.ndarray:
        """``[-y_{k-1}; ..; -y_{k-n}; u_{k-1}; ..; u_{k-n}]`` from newest-first histories."""
        return np.concatenate([-y_past.reshape(-1), u_past.reshape(-1)])

    def update(self, y: np.ndarray, y_past: np.ndarray, u_past: np.ndarray) -> np.ndarray:
        """One step of (29)-(32) with ``lambda_k`` from the forgetting source.

        ``y_past[i-1] = y_{k-i}`` and ``u_past[i-1] = u_{k-i}``, ``i = 1..n``. Returns
        ``theta_{k+1}``. The residual ``z_k = y_k - phi_k theta_k`` (29) feeds (34).
        """
        y = np.asarray(y, dtype=float).reshape(self.p)
        r = self.regressor_vector(y_past, u_past)
        if self.p == 1:
            z = y - r @ self.theta                       # (29), phi_k = r^T for p = 1
            lam = self.forgetting.update(z) if self.forgetting is not None else 1.0
            # (30)-(32) in place; callers that keep theta or P across steps copy them
            self.theta = self.theta.copy()
            _rls_siso_update(self.P, self.theta, r, float(z[0]), float(lam))
        else:
            z = _block_residual(self.theta, r, y)        # (28)-(29)
            lam = self.forgetting.update(z) if self.forgetting is not None else 1.0
            self.theta = self.theta.copy()
            _rls_block_update(self.P, self.theta, r, z, float(lam))
        self.lam, self.z = lam, z
        return self.theta
