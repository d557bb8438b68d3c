"""Block observable canonical realization (37)-(42) and ell-step prediction (43)-(46).

For the ARX model (24) with coefficients ``F_i`` (p x p) and ``G_i`` (p x m)::

    A_hat = [[-F_1, I, 0, ..], [-F_2, 0, I, ..], .., [-F_n, 0, .., 0]]     (41)
    B_hat = [G_1; ..; G_n],  C_hat = [I 0 .. 0]                               (41)-(42)

and the state estimate (39)-(40) is built from past data, so ``x_{1|k} = A_hat x_hat_k + B_hat u_k``
(37) is the one-step prediction of the model state and ``C_hat x_{1|k} = y_hat_{k+1}``.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit


def block_observable_realization(F: np.ndarray, G: np.ndarray):
    """``(A_hat, B_hat, C_hat)`` of (41)-(42) from ``F`` (n, p, p) and ``G`` (n, p, m)."""
    n, p, _ = F.shape
    m = G.shape[2]
    A = np.zeros((n * p, n * p))
    A[:, :p] = -F.reshape(n * p, p)
    A[:-p, p:] += np.eye((n - 1) * p)
    B = G.reshape(n * p, m)
    C = np.zeros((p, n * p))
    C[:, :p] = np.eye(p)
    return A, B, C


@lru_cache(maxsize=16)
def _hankel_index(n: int):
    """Index ``i + j - 2`` (0-based coefficient) and mask ``i + j - 1 <= n`` for (40)."""
    i = np.arange(2, n + 1)[:, None]
    j = np.arange(1, n)[None, :]
    mask = (i + j - 1) <= n
    return np.where(mask, i + j - 2, 0), mask


def state_estimate(F: np.ndarray, G: np.ndarray, y: np.ndarray, y_past: np.ndarray,
                   u_past: np.ndarray) -> np.ndarray:
    """``x_hat_k`` of (39)-(40).

    ``y_past[j-1] = y_{k-j}``, ``u_past[j-1] = u_{k-j}`` (newest first, at least n-1 rows).
    ``x_hat_{1,k} = y_k``;
    ``x_hat_{i,k} = sum_{j=1}^{n-i+1} (-F_{i+j-1} y_{k-j} + G_{i+j-1} u_{k-j})``,
    evaluated as one contraction with a Hankel arrangement of the coefficients.
    """
    n, p, _ = F.shape
    x = np.empty((n, p))
    x[0] = y
    if n > 1:
        idx, mask = _hankel_index(n)
        Fh = F[idx] * mask[:, :, None, None]          # (n-1, n-1, p, p)
        Gh = G[idx] * mask[:, :, None, None]          # (n-1, n-1, p, m)
        x[1:] = (-np.einsum("ijab,jb->ia", Fh, y_past[:n - 1])
                 + np.einsum("ijab,jb->ia", Gh, u_past[:n - 1]))
    return x.reshape(-1)


@njit(cache=True)
def _siso_one_step_state(f, g, y, y_past, u_past, u_now):
    n = f.size
    x1 = np.empty(n)
    for i in range(n):
        x1[i] = g[i] * u_now - f[i] * y               # (A_hat x_hat)_i with x_hat_1 = y_k
    # x_hat_2 .. x_hat_n of (40), added to rows 1 .. n-1 of A_hat x_hat
    for i in range(n - 1):
        su = 0.0
        sy = 0.0
        for j in range(n - 1 - i):
            su += g[i + j + 1] * u_past[j]
            sy += f[i + j + 1] * y_past[j]
        x1[i] += su - sy
    return x1


def siso_one_step_state(f: np.ndarray, g: np.ndarray, y: float, y_past: np.ndarray,
                        u_past: np.ndarray, u_now: float) -> np.ndarray:
    """P = m = 1 fast path of (37)-(40): ``x_{1|k} = A_hat x_hat_k + B_hat u_k``.

    Same numbers as :func:`state_estimate` with :func:`block_observable_realization` to
    round-off (tested), without forming ``A_hat``: with the companion structure (41),
    ``(A_hat x)_i = -f_i x_1 + x_{i+1}`` (``x_{n+1} = 0``) and ``B_hat = g``.
    ``f = (f_1 .. f_n)``, ``g = (g_1 .. g_n)``; ``y_past``/``u_past`` newest first, length >= n-1.
    """
    return _siso_one_step_state(np.ascontiguousarray(f, dtype=float),
                                np.ascontiguousarray(g, dtype=float), float(y),
                                np.ascontiguousarray(y_past, dtype=float),
                                np.ascontiguousarray(u_past, dtype=float), float(u_now))


@njit(cache=True)
def _block_one_step_state(F, G, y, y_past, u_past, u_now):
    n, p, _ = F.shape
    m = G.shape[2]
    x1 = np.empty(n * p)
    for i in range(n):
        for a in range(p):
            s = 0.0                                    # (A_hat x_hat)_i with x_hat_1 = y_k
            for c in range(m):
                s += G[i, a, c] * u_now[c]
            for b in range(p):
                s -= F[i, a, b] * y[b]
            # x_hat_{i+2} of (40), added to block row i of A_hat x_hat
            for j in range(n - 1 - i):
                for c in range(m):
                    s += G[i + j + 1, a, c] * u_past[j, c]
                for b in range(p):
                    s -= F[i + j + 1, a, b] * y_past[j, b]
            x1[i * p + a] = s
    return x1


def block_one_step_state(F: np.ndarray, G: np.ndarray, y: np.ndarray, y_past: np.ndarray,
                         u_past: np.ndarray, u_now: np.ndarray) -> np.ndarray:
    """Any p, m: (37)-(40) ``x_{1|k} = A_hat x_hat_k + B_hat u_k`` without forming ``A_hat``
    (the block companion structure (41): ``(A_hat x)_i = -F_i x_1 + x_{i+1}``, ``B_hat`` the
    stacked ``G_i``), in one compiled pass. Equal to :func:`state_estimate` with
    :func:`block_observable_realization` to round-off (tested). ``F`` (n, p, p), ``G``
    (n, p, m); ``y_past``/``u_past`` newest first, at least n-1 rows."""
    return _block_one_step_state(np.ascontiguousarray(F, dtype=float),
                                 np.ascontiguousarray(G, dtype=float),
                                 np.ascontiguousarray(y, dtype=float).reshape(-1),
                                 np.ascontiguousarray(y_past, dtype=float),
                                 np.ascontiguousarray(u_past, dtype=float),
                                 np.ascontiguousarray(u_now, dtype=float).reshape(-1))


@lru_cache(maxsize=16)
def _toeplitz_index(ell: int):
    i = np.arange(ell)[:, None]
    j = np.arange(ell)[None, :]
    return np.where(i > j, i - j, 0)                 # 0 selects the zero block


def prediction_matrices(A: np.ndarray, B: np.ndarray, C: np.ndarray, horizon: int):
    """``Gamma`` (45) and the block lower-triangular Toeplitz ``T`` (46) for ``ell = horizon``.

    ``Gamma = [C; C A; ..; C A^{ell-1}]``; ``T`` has a zero first block row and row ``i`` (i >= 2)
    equal to ``[H_{i-1} .. H_1 0 .. 0]`` with Markov parameters ``H_i = C A^{i-1} B``
    (docs/conventions.md),
    so that ``Y_{1|k} = Gamma x_{1|k} + T U_{1|k}`` (43).
    """
    p, m = C.shape[0], B.shape[1]
    ell = int(horizon)
    Gamma = np.empty((ell * p, A.shape[0]))
    row = C.copy()
    for i in range(ell):
        Gamma[i * p:(i + 1) * p] = row
        row = row @ A
    H = np.zeros((ell, p, m))
    H[1:] = (Gamma[:(ell - 1) * p] @ B).reshape(ell - 1, p, m)            # H_1 .. H_{ell-1}
    T = H[_toeplitz_index(ell)].transpose(0, 2, 1, 3).reshape(ell * p, ell * m)
    return Gamma, T


@njit(cache=True)
def _block_free_response_and_toeplitz(F, G, x1, horizon):
    n, p, _ = F.shape
    m = G.shape[2]
    free = np.empty(horizon * p)
    H = np.zeros((horizon, p, m))                 # H[0] = 0, H[i] = C A^{i-1} B
    row = np.zeros((p, n * p))                    # C A^i, block by block
    for a in range(p):
        row[a, a] = 1.0
    nxt = np.empty((p, n * p))
    for i in range(horizon):
        for a in range(p):
            s = 0.0
            for k in range(n * p):
                s += row[a, k] * x1[k]
            free[i * p + a] = s
        if i + 1 < horizon:
            for a in range(p):                    # H_{i+1} = (C A^i) B, B = [G_1; ..; G_n]
                for c in range(m):
                    s = 0.0
                    for j in range(n):
                        for b in range(p):
                            s += row[a, j * p + b] * G[j, b, c]
                    H[i + 1, a, c] = s
            # (C A^i) A with the companion structure (41): the first block column is
            # -sum_j R_j F_{j+1}, block column j >= 1 is R_{j-1}
            for a in range(p):
                for c in range(p):
                    s = 0.0
                    for j in range(n):
                        for b in range(p):
                            s -= row[a, j * p + b] * F[j, b, c]
                    nxt[a, c] = s
                for k in range(p, n * p):
                    nxt[a, k] = row[a, k - p]
            row, nxt = nxt, row
    T = np.zeros((horizon * p, horizon * m))
    for i in range(1, horizon):
        for j in range(i):
            for a in range(p):
                for c in range(m):
                    T[i * p + a, j * m + c] = H[i - j, a, c]
    return free, T


def block_free_response_and_toeplitz(F: np.ndarray, G: np.ndarray, x1: np.ndarray,
                                     horizon: int):
    """``Gamma x_{1|k}`` (43), (45) and ``T`` (46) for any p, m without forming ``A_hat`` or
    ``Gamma``: ``C A^i`` is propagated with the block companion structure (41), ``O(n p^2)`` per
    step instead of a dense product. Equal to :func:`prediction_matrices` to round-off
    (tested)."""
    return _block_free_response_and_toeplitz(np.ascontiguousarray(F, dtype=float),
                                             np.ascontiguousarray(G, dtype=float),
                                             np.ascontiguousarray(x1, dtype=float),
                                             int(horizon))


def markov_parameters(A, B, C, count: int) -> np.ndarray:
    """``H_i = C A^{i-1} B`` for ``i = 1..count`` (count, p, m)."""
    out = []
    row = C.copy()
    for _ in range(count):
        out.append(row @ B)
        row = row @ A
    return np.stack(out)


@njit(cache=True)
def _siso_free_response_and_markov(f, g, x1, horizon):
    n = f.size
    free = np.empty(horizon)
    h = np.empty(horizon)
    z = x1.copy()                          # the state of the free response
    w = np.zeros(n)                        # the state of the impulse response
    for t in range(horizon):
        yf = z[0]
        yh = w[0]                          # b_0 = 0: no direct feedthrough
        x = 1.0 if t == 0 else 0.0         # the unit impulse
        for i in range(n - 1):
            z[i] = z[i + 1] - f[i] * yf
            w[i] = g[i] * x + w[i + 1] - f[i] * yh
        z[n - 1] = -f[n - 1] * yf
        w[n - 1] = g[n - 1] * x - f[n - 1] * yh
        free[t] = yf
        h[t] = yh
    return free, h


def siso_free_response_and_markov(f: np.ndarray, g: np.ndarray, x1: np.ndarray, horizon: int):
    """P = m = 1 fast path of (43)-(46): ``Gamma x_{1|k}`` and ``H_1 .. H_{ell-1}``.

    The block observable canonical form (41) with p = m = 1 is the state of the transposed
    direct-form-II filter ``G(z)/F(z)``, ``F(z) = 1 + f_1 z^-1 + .. + f_n z^-n``,
    ``G(z) = g_1 z^-1 + .. + g_n z^-n`` (the recursion of :func:`scipy.signal.lfilter`): the
    free response from ``x_{1|k}`` (zero input) and the impulse response (unit impulse from the
    zero state) are two runs of that filter instead of ``ell`` products with ``A_hat``. Equal to
    :func:`prediction_matrices` to round-off (tested). Returns ``Gamma x_{1|k}`` and
    ``[0, H_1, .., H_{ell-1}]``.
    """
    return _siso_free_response_and_markov(np.ascontiguousarray(f, dtype=float),
                                          np.ascontiguousarray(g, dtype=float),
                                          np.ascontiguousarray(x1, dtype=float), int(horizon))


def toeplitz_from_markov(h: np.ndarray) -> np.ndarray:
    """``T`` of (46) for p = m = 1 from ``h = [0, H_1, .., H_{ell-1}]``."""
    ell = h.size
    return h[_toeplitz_index(ell)]
