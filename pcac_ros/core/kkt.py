"""Compiled kernels of the least-squares QP's working sets and optimality check.

The arithmetic of :class:`pcac_ros.core.lsq.LeastSquaresQP` on one working set, written as loops
and compiled by Numba: a few dozen NumPy calls of 1-3 µs each on vectors of 50 entries were
most of the check's cost (docs/performance.md). Same conventions as :mod:`pcac_ros.core.lsq`:
inputs in internal (channel-major) order, ``first[i]`` marks the first input of a channel (the
row ``u_1 - u_k`` of (50)), ``sL``/``sD`` the working set of the level (49) and move (50) rows,
-1 lower, +1 upper, 0 free, already independent (one anchor per block at most).

``cache=True``: each process loads the machine code from ``__pycache__`` instead of compiling
(``python -m pcac_ros.core.compiled`` fills it, the bootstrap runs it).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

EPS = float(np.finfo(float).eps)


@njit(cache=True)
def blocks(sL, sD, first):
    """Blocks of linked inputs: ``(bid, starts, ends, apos)``.

    ``bid[i]`` the block of input i; ``starts``/``ends`` its first/last input; ``apos`` its
    anchor (an active level bound, or the channel's first move), -1 if the block is free.
    """
    n = sL.size
    bid = np.empty(n, np.int64)
    count = 0
    for i in range(n):
        if sD[i] == 0 or first[i]:
            count += 1
        bid[i] = count - 1
    starts = np.empty(count, np.int64)
    ends = np.empty(count, np.int64)
    apos = np.full(count, -1, np.int64)
    for i in range(n):
        k = bid[i]
        if sD[i] == 0 or first[i]:
            starts[k] = i
        ends[k] = i
        if sL[i] != 0 or (sD[i] != 0 and first[i]):
            apos[k] = i
    return bid, starts, ends, apos


@njit(cache=True)
def snap(U, sL, sD, first, loL, hiL, loD, hiD):
    """The plan of the working set nearest ``U``: every active bound made to hold exactly.

    An anchored block is fixed by its bounds; a free block keeps ``U`` at its first input and
    takes the active moves after it. A solver's point (DAQP's, on the squared Hessian form) meets
    its working set only to its primal tolerance; the least-squares check is made on this one.
    """
    bid, starts, ends, apos = blocks(sL, sD, first)
    n = U.size
    cmv = np.empty(n)
    c = 0.0
    for i in range(n):
        if sD[i] != 0 and not first[i]:
            c += loD[i] if sD[i] < 0 else hiD[i]
        cmv[i] = c
    out = np.empty(n)
    for k in range(starts.size):
        a = apos[k]
        if a < 0:
            base = U[starts[k]] - cmv[starts[k]]
        elif sL[a] != 0:
            base = (loL[a] if sL[a] < 0 else hiL[a]) - cmv[a]
        else:
            base = (loD[a] if sD[a] < 0 else hiD[a]) - cmv[a]
        for i in range(starts[k], ends[k] + 1):
            out[i] = base + cmv[i]
    return out


@njit(cache=True)
def feasible(U, first, lowL, upL, lowD, upD):
    """(49)-(50) hold at ``U`` within the widened bounds ``low*``/``up*`` (NaN fails)."""
    for i in range(U.size):
        d = U[i] if first[i] else U[i] - U[i - 1]
        if not (U[i] >= lowL[i] and U[i] <= upL[i] and d >= lowD[i] and d <= upD[i]):
            return False
    return True


@njit(cache=True)
def kkt(M, b, U, sL, sD, first, colnorm, bnorm, lowL, upL, lowD, upD, lamL, lamD):
    """KKT conditions of ``min |M U - b|^2`` on the working set ``sL, sD`` at ``U``.

    Fills the multipliers ``lamL``/``lamD`` (stationarity ``M^T (M U - b) + A_W^T lam = 0``, by
    sums within each block) and returns ``(stationarity, sign, feasible, worst_kind,
    worst_index)``: the largest reduced gradient of a free block in units of the columnwise
    backward error of a QR solution, ``eps (sum of the block's |M_j|) (|r| + sum_j |M_j| |U_j|
    + |b|)``; the most wrong-signed multiplier in units of the componentwise round-off of
    ``M^T (M U - b)`` over its block (0 if none; its kind 0 level, 1 move, and index); and
    primal feasibility. The thresholds are applied by the caller
    (:meth:`pcac_ros.core.lsq.LeastSquaresQP._kkt`).
    """
    rows, n = M.shape
    bid, starts, ends, apos = blocks(sL, sD, first)
    nb = starts.size
    g = np.zeros(n)            # M^T r, half the gradient of |M U - b|^2
    gc = np.zeros(n)           # |M|^T (eps (|M| |U| + |b| + |r|)), its round-off
    rr = 0.0
    for i in range(rows):
        s = -b[i]
        e = abs(b[i])
        for j in range(n):
            s += M[i, j] * U[j]
            e += abs(M[i, j]) * abs(U[j])
        rr += s * s
        er = EPS * (e + abs(s))
        for j in range(n):
            g[j] += M[i, j] * s
            gc[j] += er * abs(M[i, j])
    cu = 0.0
    for j in range(n):
        cu += colnorm[j] * abs(U[j])
    scale = EPS * (math.sqrt(rr) + cu + bnorm)
    bsum = np.zeros(nb)
    unit = np.zeros(nb)
    unit_c = np.zeros(nb)
    for j in range(n):
        k = bid[j]
        bsum[k] += g[j]
        unit[k] += colnorm[j]
        unit_c[k] += gc[j]
    stationarity = 0.0
    for k in range(nb):
        if apos[k] < 0:
            red = abs(bsum[k]) / (unit[k] * scale + 1e-300)
            if not red <= stationarity:            # NaN counts as not stationary
                stationarity = red if red == red else np.inf
    lamL[:] = 0.0
    lamD[:] = 0.0
    for k in range(nb):
        a = apos[k]
        if a >= 0:
            if sL[a] != 0:
                lamL[a] = -bsum[k]
            else:
                lamD[a] = -bsum[k]
        if ends[k] > starts[k]:
            # a link's multiplier: the block's gradient before it (left of the anchor), or minus
            # the gradient from it on (right of the anchor, and in a free block)
            s0, e1 = starts[k], ends[k] + 1
            if a < 0:
                a = s0
            c = 0.0
            for j in range(s0, a):
                c += g[j]
                lamD[j + 1] = c
            c = 0.0
            for j in range(e1 - 1, a, -1):
                c += g[j]
                lamD[j] = -c
    sign, kind, index = 0.0, 0, 0
    vL, iL, vD, iD = np.inf, 0, np.inf, 0
    for j in range(n):
        u = unit_c[bid[j]] + 1e-300
        w = sL[j] * lamL[j] / u
        if w < vL or w != w:
            vL, iL = (w if w == w else -np.inf), j
        w = sD[j] * lamD[j] / u
        if w < vD or w != w:
            vD, iD = (w if w == w else -np.inf), j
    if vL <= vD:
        sign, kind, index = vL, 0, iL
    else:
        sign, kind, index = vD, 1, iD
    return stationarity, sign, feasible(U, first, lowL, upL, lowD, upD), kind, index


@njit(cache=True)
def independent(sL, sD, first):
    """Make the working set independent in place: at most one anchor per block.

    A level and the first move bound at one input keep the level; of several anchors of one
    block the leftmost stays (the others would fix the block twice)."""
    anchored = False
    for i in range(sL.size):
        if first[i] and sL[i] != 0 and sD[i] != 0:
            sD[i] = 0
        if sD[i] == 0 or first[i]:
            anchored = False                     # a new block starts here
        if sL[i] != 0 or (sD[i] != 0 and first[i]):
            if anchored:
                sL[i] = 0
            anchored = True


@njit(cache=True)
def box(lo, hi, perm, tol):
    """Bounds of the rows ``[I; D]`` in internal order: level and move bounds, their
    feasibility tolerances ``tol (1 + max(|lo|, |hi|))`` and the widened boxes of the checks."""
    n = perm.size
    out = np.empty((10, n))
    for k in range(n):
        j = perm[k]
        loL, hiL, loD, hiD = lo[j], hi[j], lo[n + j], hi[n + j]
        ftL = tol * (1.0 + max(abs(loL), abs(hiL)))
        ftD = tol * (1.0 + max(abs(loD), abs(hiD)))
        out[0, k], out[1, k], out[2, k], out[3, k] = loL, hiL, loD, hiD
        out[4, k], out[5, k] = ftL, ftD
        out[6, k], out[7, k] = loL - ftL, hiL + ftL
        out[8, k], out[9, k] = loD - ftD, hiD + ftD
    return out


@njit(cache=True)
def within_rows(U, lo, hi, m, tol):
    """``lo - tol (1 + |lo| + |hi|) <= [I; D] U <= hi + ...`` in the original order (inputs
    interleaved, ``m`` per step; the first move of a channel is ``u_1``, its bound holds
    ``u_k``): a solver's point checked against (49)-(50) with a relative slack."""
    n = U.size
    for i in range(2 * n):
        j = i if i < n else i - n
        v = U[j] if (i < n or j < m) else U[j] - U[j - m]
        slack = tol * (1.0 + abs(lo[i]) + abs(hi[i]))
        if not (v >= lo[i] - slack and v <= hi[i] + slack):
            return False
    return True


@njit(cache=True)
def _minus_MT_b(M, b):
    """``g = -M^T b``, row by row, skipping the zero entries of ``b`` (most of its move rows)."""
    g = np.zeros(M.shape[1])
    for k in range(M.shape[0]):
        bk = b[k]
        if bk != 0.0:
            for j in range(M.shape[1]):
                g[j] -= M[k, j] * bk
    return g


@njit(cache=True)
def block_toeplitz_hessian(M, b, rDtD, p, m):
    """``H = M^T M`` and ``g = -M^T b`` for ``M = [sqrt(q) T; sqrt(r) D]`` whose top block is
    block lower-triangular Toeplitz (46) (blocks of p x m, inputs and outputs interleaved per
    step: ``T_{ki} = c_{k-i}``) in O(ell^2 p m^2) instead of a dense product:
    ``(T^T T)_{ij} = (T^T T)_{i+1,j+1} + c_{ell-1-i}^T c_{ell-1-j}``. Returns ``(H, g, ok)``;
    ``ok`` is False (and H, g unset) when the top block is not such a matrix, then the caller
    forms them densely. For p = m = 1 the arithmetic of :func:`toeplitz_hessian`."""
    n = M.shape[1]
    ell = n // m
    if ell * m != n or M.shape[0] < ell * p:
        return np.empty((0, 0)), np.empty(0), False
    for k in range(ell):
        for i in range(ell):
            for o in range(p):
                for c in range(m):
                    v = M[k * p + o, i * m + c]
                    if (k < i and v != 0.0) or (k >= i and v != M[(k - i) * p + o, c]):
                        return np.empty((0, 0)), np.empty(0), False
    H = np.empty((n, n))
    S = np.empty((m, m))
    for d in range(ell):                     # the block diagonals j = i + d, from the end
        S[:, :] = 0.0
        for i in range(ell - 1 - d, -1, -1):
            j = i + d
            ki, kj = ell - 1 - i, ell - 1 - j    # blocks c_ki, c_kj of the first block column
            for c1 in range(m):
                for c2 in range(m):
                    acc = 0.0
                    for o in range(p):
                        acc += M[ki * p + o, c1] * M[kj * p + o, c2]
                    S[c1, c2] += acc
                    v = S[c1, c2] + rDtD[i * m + c1, j * m + c2]
                    H[i * m + c1, j * m + c2] = v
                    H[j * m + c2, i * m + c1] = v
    return H, _minus_MT_b(M, b), True


@njit(cache=True)
def toeplitz_hessian(M, b, rDtD):
    """:func:`block_toeplitz_hessian` for p = m = 1 (``T_ki = h_{k-i}``): the same arithmetic
    without the block loops (a third of the time)."""
    ell = M.shape[1]
    for i in range(ell):
        for j in range(ell):
            v = M[i, j]
            if (i < j and v != 0.0) or (i >= j and v != M[i - j, 0]):
                return np.empty((0, 0)), np.empty(0), False
    c = M[:ell, 0]
    H = np.empty((ell, ell))
    for d in range(ell):                     # the diagonals j = i + d, from the end
        s = 0.0
        for i in range(ell - 1 - d, -1, -1):
            j = i + d
            s += c[ell - 1 - i] * c[ell - 1 - j]
            H[i, j] = s + rDtD[i, j]
            H[j, i] = H[i, j]
    return H, _minus_MT_b(M, b), True


@njit(cache=True)
def siso_least_squares_data(free, h, u_k, sqrt_q, sqrt_r_D, sqrt_r):
    """``M = [sqrt(q) T; sqrt(r) D]`` and ``b = [-sqrt(q) Gamma x_{1|k}; sqrt(r) E u_k]`` of
    (48) for p = m = 1 straight from ``h = [0, H_1, .., H_{ell-1}]`` (``T_ki = h_{k-i}``),
    with the arithmetic of :func:`pcac_ros.core.realization.toeplitz_from_markov` and
    :meth:`pcac_ros.core.mpc.MPCQP.least_squares_data` (the same bits)."""
    ell = h.size
    M = np.empty((2 * ell, ell))
    for k in range(ell):
        for i in range(ell):
            M[k, i] = sqrt_q * h[k - i] if i < k else sqrt_q * h[0]
    M[ell:, :] = sqrt_r_D
    b = np.zeros(2 * ell)
    for k in range(ell):
        b[k] = sqrt_q * -free[k]
    b[ell] = sqrt_r * u_k
    return M, b


@njit(cache=True)
def hessian_form(M, b, rDtD, lo_rows, hi_rows, u_k, p, m):
    """Stage 1's data in one pass: ``(flag, H, g, lo, hi, cost_scale)``.

    ``flag`` 0: ``M`` or ``b`` not finite; 2: the top block of ``M`` is not block Toeplitz (the
    caller forms ``H`` densely); 1: ``H = M^T M / c``, ``g = -M^T b / c`` with ``c`` the
    largest diagonal entry of ``M^T M`` (:func:`block_toeplitz_hessian`; the minimizer does not
    change when the cost is scaled), and the bounds of the rows ``[I; D]`` with ``u_k`` (m,)
    folded into the first moves', as :meth:`pcac_ros.core.mpc.MPCQP._bounds` makes them."""
    empty = np.empty((0, 0))
    for v in M.ravel():
        if not np.isfinite(v):
            return 0, empty, np.empty(0), np.empty(0), np.empty(0), 1.0
    for v in b:
        if not np.isfinite(v):
            return 0, empty, np.empty(0), np.empty(0), np.empty(0), 1.0
    if p == 1 and m == 1:
        H, g, ok = toeplitz_hessian(M, b, rDtD)
    else:
        H, g, ok = block_toeplitz_hessian(M, b, rDtD, p, m)
    if not ok:
        return 2, empty, np.empty(0), np.empty(0), np.empty(0), 1.0
    n = H.shape[0]
    scale = H[0, 0]
    for i in range(1, n):
        if H[i, i] > scale:
            scale = H[i, i]
    if not (scale > 0.0 and np.isfinite(scale)):
        scale = 1.0
    for i in range(n):
        for j in range(n):
            H[i, j] = H[i, j] / scale
        g[i] = g[i] / scale
    lo = lo_rows.copy()
    hi = hi_rows.copy()
    for c in range(m):
        lo[n + c] += u_k[c]
        hi[n + c] += u_k[c]
    return 1, H, g, lo, hi, scale


@njit(cache=True)
def snap_check(M, b, x, guess, lo, hi, perm, first, tol):
    """DAQP's point ``x`` checked as the minimizer on its working set in one pass: the working
    set from the signs of ``guess`` (DAQP's multipliers of the rows ``[I; D]``) made
    independent, the bounds of :func:`box`, the point made to meet the working set
    (:func:`snap`) and the KKT conditions there (:func:`kkt`). ``M``, ``x``, ``guess``, ``lo``,
    ``hi`` in the original order; ``perm[k]`` the original index of internal position k.

    Returns ``(U, side, lam, stationarity, sign, feasible)`` in the original order; the
    thresholds are applied by the caller (:meth:`pcac_ros.core.lsq.LeastSquaresQP.snap_solve`).
    """
    n = x.size
    sL = np.zeros(n, np.int8)
    sD = np.zeros(n, np.int8)
    xi = np.empty(n)
    for k in range(n):
        j = perm[k]
        xi[k] = x[j]
        if guess[j] > 0.0:
            sL[k] = 1
        elif guess[j] < 0.0:
            sL[k] = -1
        if guess[n + j] > 0.0:
            sD[k] = 1
        elif guess[n + j] < 0.0:
            sD[k] = -1
    independent(sL, sD, first)
    bx = box(lo, hi, perm, tol)
    rows = M.shape[0]
    identity = True
    for k in range(n):
        identity = identity and perm[k] == k
    if identity:                             # m = 1: the internal order is the original
        Mi = M
    else:
        Mi = np.empty((rows, n))
        for i in range(rows):
            for k in range(n):
                Mi[i, k] = M[i, perm[k]]
    colnorm = np.empty(n)
    for k in range(n):
        s = 0.0
        for i in range(rows):
            s += Mi[i, k] * Mi[i, k]
        colnorm[k] = math.sqrt(s)
    bb = 0.0
    for i in range(rows):
        bb += b[i] * b[i]
    Ui = snap(xi, sL, sD, first, bx[0], bx[1], bx[2], bx[3])
    lamL = np.empty(n)
    lamD = np.empty(n)
    stat, sign, feas, _, _ = kkt(Mi, b, Ui, sL, sD, first, colnorm, math.sqrt(bb),
                                 bx[6], bx[7], bx[8], bx[9], lamL, lamD)
    U = np.empty(n)
    side = np.empty(2 * n, np.int8)
    lam = np.empty(2 * n)
    for k in range(n):
        j = perm[k]
        U[j] = Ui[k]
        side[j], side[n + j] = sL[k], sD[k]
        lam[j], lam[n + j] = lamL[k], lamD[k]
    return U, side, lam, stat, sign, feas
