"""The QP (47)-(50) in least-squares form, solved and verified by a primal active-set method.

The cost (48) is ``|M U - b|^2`` with ``M = [sqrt(q) T; sqrt(r) D]`` and
``b = [sqrt(q) (R_ref - Gamma x_{1|k}); sqrt(r) E u_k]`` (see :mod:`pcac_ros.core.mpc`), subject to
(49) ``U_min <= U <= U_max`` and (50) ``dU_min <= D U - E u_k <= dU_max``. Forming the Hessian
``M^T M`` squares cond(M) (1e6-1e7 at T_s = 0.5 becomes 1e12-1e14); this module never does: every
equality-constrained subproblem is solved by Householder QR (LAPACK ``dgels``) of ``M Z``, and the
optimality check is the one of that least-squares problem.

Structure used throughout: every row of ``[I; D]`` couples at most two consecutive inputs of one
channel. Per channel, an active move bound ``u_{i} - u_{i-1} = d`` (i >= 1) *links* input i to
input i-1; linked runs of inputs are *blocks*. An active level bound on an input, or an active
bound on the first move ``u_1 - u_k`` (row 0 of (50)), *anchors* its block. A working set is
linearly independent iff no block has more than one anchor, and then its null-space basis ``Z`` is
exact: one 0/1 column per free (unanchored) block, so ``M Z`` is a sum of columns of ``M`` and the
inputs of a block are ``s + cumulative sum of its moves``. The multipliers follow from the
stationarity ``M^T (M U - b) + A_W^T nu = 0`` by prefix/suffix sums within each block, exactly.

Internally inputs are ordered channel by channel (for m = 1 the original order).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgels

from .kkt import box as _box_kernel
from .kkt import feasible as _feasible_kernel
from .kkt import independent as _independent_kernel
from .kkt import kkt as _kkt_kernel
from .kkt import snap as _snap_kernel
from .kkt import snap_check as _snap_check_kernel

EPS = float(np.finfo(float).eps)

#: reduced gradient ``Z^T M^T (M U - b)`` allowed, in units of
#: ``eps * (sum of |M_j| over the block's columns j) * (|M U - b| + sum_j |M_j| |U_j| + |b|)``:
#: the columnwise backward error of a QR solution has this form; QR solutions of the PCAC QPs
#: stay below 2 units. Also the band of wrong-signed multipliers (in the units of SIGN_TOL)
#: whose bound is only dropped on trial (:meth:`LeastSquaresQP._at_minimizer`)
STATIONARITY_TOL = 16.0
#: wrong-signed multipliers accepted, in units of their block's componentwise round-off
#: ``eps |M|^T (|M| |U| + |b|)``. The normwise unit above lets real wrong signs pass where the
#: column norms of M span 1e10 (a bound on the last inputs, whose columns are ~1e-2)
SIGN_TOL = 0.01
#: primal feasibility of the plan, relative to ``1 + |bound|``
FEASIBILITY_TOL = 1e-10


@dataclass
class LSQSolution:
    U: np.ndarray            # plan, original order
    verified: bool           # KKT conditions of the least-squares QP hold (see LeastSquaresQP.kkt)
    iterations: int          # primal active-set iterations after the first subproblem
    side: np.ndarray         # (2 nU,) working set per row of [I; D]: -1 lower, +1 upper, 0 free
    lam: np.ndarray          # (2 nU,) multipliers: M^T (M U - b) + [I; D]^T lam = 0
    reason: str = ""
    #: how the plan was computed: "snap" (the given point made to meet its working set, then
    #: verified) or "qr" (subproblems solved by QR of M Z)
    finish: str = "qr"


class LeastSquaresQP:
    """``min |M U - b|^2`` s.t. (49)-(50) by a primal active-set method in least-squares form.

    Set up once per controller (horizon ``ell``, ``m`` inputs); :meth:`solve` takes each step's
    ``M``, ``b`` and the bounds ``lo, hi`` of the rows ``[I; D]`` (with ``u_k`` folded into the
    first move's row, as in :meth:`pcac_ros.core.mpc.MPCQP._bounds`).
    """

    def __init__(self, ell: int, m: int, max_iterations: int | None = None):
        self.ell, self.m = int(ell), int(m)
        nU = self.nU = self.ell * self.m
        # perm[k] = original index of internal position k (channel-major)
        self.perm = np.arange(nU).reshape(self.ell, self.m).T.ravel()
        self.first = np.zeros(nU, dtype=bool)
        self.first[::self.ell] = True                   # i = 0 of each channel: u_1 - u_k row
        self.not_first = ~self.first
        self.max_iterations = 3 * nU if max_iterations is None else int(max_iterations)

    # --- data of one step -----------------------------------------------------------------------
    def _set(self, M, b, lo, hi):
        perm = self.perm
        if self.m == 1:                                   # internal order = original order
            self.M = np.ascontiguousarray(M, dtype=float)
        else:
            self.M = np.ascontiguousarray(M[:, perm])
        self.b = np.ascontiguousarray(b, dtype=float)
        # rows: level and move bounds, their feasibility tolerances, the widened boxes
        (self.loL, self.hiL, self.loD, self.hiD, self.ftL, self.ftD,
         self.lowL, self.upL, self.lowD, self.upD) = _box_kernel(
            np.ascontiguousarray(lo, dtype=float), np.ascontiguousarray(hi, dtype=float),
            perm, FEASIBILITY_TOL)
        self._Mt = None
        self.colnorm = np.sqrt(np.einsum("ij,ij->j", self.M, self.M))
        self.bnorm = math.sqrt(float(self.b @ self.b))
        self._blocks_key = None

    @property
    def Mt(self) -> np.ndarray:
        """The columns of ``M`` as rows (for the column sums of ``M Z``), made when needed."""
        if self._Mt is None:
            self._Mt = np.ascontiguousarray(self.M.T)
        return self._Mt

    def _moves(self, U):
        """Rows (50) of ``D U`` in internal order (the first move of a channel is ``u_1``)."""
        d = np.empty_like(U)
        d[0] = U[0]
        np.subtract(U[1:], U[:-1], out=d[1:])
        if self.m > 1:
            d[self.first] = U[self.first]
        return d

    def cost(self, U_internal) -> float:
        r = self.M @ U_internal - self.b
        return float(r @ r)

    # --- working sets ---------------------------------------------------------------------------
    def _blocks(self, sL, sD):
        key = sL.tobytes() + sD.tobytes()
        if key == self._blocks_key:                    # eqp, kkt and ratio test share it
            return self._blocks_val
        self._blocks_key, self._blocks_val = key, self._blocks_uncached(sL, sD)
        return self._blocks_val

    def _blocks_uncached(self, sL, sD):
        link = (sD != 0) & self.not_first
        start = ~link
        bid = np.cumsum(start) - 1
        starts = np.flatnonzero(start)
        ends = np.append(starts[1:] - 1, self.nU - 1)
        anc = np.flatnonzero((sL != 0) | ((sD != 0) & self.first))
        apos = np.full(starts.size, -1)
        apos[bid[anc]] = anc
        return link, bid, starts, ends, anc, apos

    def _independent(self, sL, sD):
        """Drop constraints until every block has at most one anchor (the leftmost is kept)."""
        _independent_kernel(sL, sD, self.first)
        return sL, sD

    def _active_at(self, U):
        """Working set of the bounds that hold with equality at ``U`` (made independent)."""
        dU = self._moves(U)
        sL = np.zeros(self.nU, dtype=np.int8)
        sD = np.zeros(self.nU, dtype=np.int8)
        sL[U - self.loL <= self.ftL] = -1
        sL[self.hiL - U <= self.ftL] = 1
        sD[dU - self.loD <= self.ftD] = -1
        sD[self.hiD - dU <= self.ftD] = 1
        return self._independent(sL, sD)

    # --- subproblem and optimality check --------------------------------------------------------
    def _eqp(self, sL, sD):
        """Minimizer of ``|M U - b|`` on the working set: QR of ``M Z``; None if it fails."""
        link, bid, starts, ends, anc, apos = self._blocks(sL, sD)
        dval = np.where(link, np.where(sD < 0, self.loD, self.hiD), 0.0)
        cmv = np.cumsum(dval)
        fixed = apos >= 0
        base = -cmv[starts]
        if anc.size:
            va = np.where(sL[anc] != 0, np.where(sL[anc] < 0, self.loL[anc], self.hiL[anc]),
                          np.where(sD[anc] < 0, self.loD[anc], self.hiD[anc]))
            base[bid[anc]] = va - cmv[anc]
        U = base[bid] + cmv
        free = np.flatnonzero(~fixed)
        if free.size:
            # (M Z)^T: rows of M^T summed over each free block (a copy of rows if no links)
            lk = np.flatnonzero(link)
            if lk.size <= 16:                             # few links: cheaper than reduceat
                MZt = self.Mt[starts]
                for k in lk.tolist():
                    MZt[bid[k]] += self.Mt[k]
                MZt = MZt[free]
            else:
                MZt = np.add.reduceat(self.Mt, starts, axis=0)[free]
            rhs = self.b - self.M @ U
            # unit columns: the column norms of M span up to 1e12 (the Markov parameters of an
            # unstable early model), and Householder QR is accurate per scaled column
            cz = np.sqrt(np.einsum("ij,ij->i", MZt, MZt))
            cz[cz == 0] = 1.0
            MZt /= cz[:, None]
            _, x, info = dgels(MZt.T, rhs)                # Fortran-ordered: no copy
            s = x[:free.size] / cz
            if info != 0 or not np.isfinite(s).all():
                # numerically rank-deficient M Z (cond(M) beyond 1/eps): minimum-norm solution
                try:
                    s = np.linalg.lstsq(MZt.T, rhs, rcond=None)[0] / cz
                except np.linalg.LinAlgError:
                    return None
                if not np.isfinite(s).all():
                    return None
            sb = np.zeros(starts.size)
            sb[free] = s
            U += sb[bid]
        return U

    def _kkt(self, U, sL, sD):
        """Check the KKT conditions of the least-squares QP at ``U`` with working set ``sL, sD``.

        Returns ``(ok, stationary, lamL, lamD, worst)``: ``stationary`` when the reduced gradient
        ``Z^T M^T (M U - b)`` is round-off; ``ok`` when also every multiplier has the sign of its
        bound and ``U`` is feasible; ``worst`` = (kind, index) of the most wrong-signed multiplier.

        The arithmetic is :func:`pcac_ros.core.kkt.kkt`. Every sum over a block adds only the
        block's own terms: a difference of prefix sums over the whole horizon carries the
        round-off of every earlier term, and the gradient at anchored inputs (absorbed by their
        multipliers) can be 1e15 times a free block's reduced gradient: that round-off alone
        failed the check of a stationary point (docs/performance.md, T_s = 0.0138, n_hat = 24).
        The stationarity unit is normwise per block (the column norms of M span 1e12 at
        T_s = 5); the sign unit is componentwise, ``eps |M|^T (|M| |U| + |b|)`` over the block
        (the normwise bound can exceed a real wrong-signed multiplier of an inner block by 100x).
        """
        lamL = np.empty(self.nU)
        lamD = np.empty(self.nU)
        stat, sign, feasible, kind, index = _kkt_kernel(
            self.M, self.b, np.ascontiguousarray(U, dtype=float), sL, sD, self.first,
            self.colnorm, self.bnorm, self.lowL, self.upL, self.lowD, self.upD, lamL, lamD)
        self.last_stationarity, self.last_sign, self.last_feasible = stat, sign, feasible
        stationary = stat <= STATIONARITY_TOL
        signs = sign >= -SIGN_TOL
        worst = ("L" if kind == 0 else "D", int(index))
        return stationary and signs and feasible, stationary, lamL, lamD, worst

    def _ratio_test(self, x, p, sL, sD):
        """Longest step ``alpha <= 1`` along ``p`` that stays feasible; the blocking bound."""
        _, bid, _, _, _, apos = self._blocks(sL, sD)
        fixed = (apos >= 0)[bid]
        fixed_prev = np.concatenate(([True], fixed[:-1]))
        # bounds that depend on the working set are constant along p (exactly, not by round-off)
        candL = (sL == 0) & ~fixed
        candD = (sD == 0) & np.where(self.first, ~fixed, ~(fixed & fixed_prev))
        thr = 1e-13 * max(float(abs(p).max()), 1e-300)
        alpha, block = 1.0, None
        for kind, Ax, Ap, lo, hi, cand in (
                ("L", x, p, self.loL, self.hiL, candL),
                ("D", self._moves(x), self._moves(p), self.loD, self.hiD, candD)):
            up = cand & (Ap > thr)
            dn = cand & (Ap < -thr)
            if not (up.any() or dn.any()):
                continue
            t = np.full(self.nU, np.inf)
            t[up] = (hi[up] - Ax[up]) / Ap[up]
            t[dn] = (lo[dn] - Ax[dn]) / Ap[dn]
            j = int(np.argmin(t))
            if t[j] < alpha:
                alpha, block = max(float(t[j]), 0.0), (kind, j, 1 if Ap[j] > 0 else -1)
        return alpha, block

    # --- the method -----------------------------------------------------------------------------
    def solve(self, M, b, lo, hi, guess_side=None, starts=(),
              snap_from: np.ndarray | None = None) -> LSQSolution | None:
        """Solve, starting from the working set ``guess_side`` (per row of ``[I; D]``).

        ``starts``: feasible plans (original order), or a callable returning them, to start the
        primal iteration from when the guessed working set's subproblem minimizer is
        infeasible; the cheapest is used. ``snap_from``: a plan (original order) that claims to
        be the minimizer on ``guess_side``, as a solver of the Hessian form returns it; it is
        made to meet that working set exactly (:func:`pcac_ros.core.kkt.snap`) and, if the
        least-squares KKT conditions hold there, returned without any QR (``finish="snap"``).
        Returns None if no subproblem could be solved or no start is feasible.
        """
        self._set(M, b, lo, hi)
        nU, perm = self.nU, self.perm
        if guess_side is None:
            sL = np.zeros(nU, dtype=np.int8)
            sD = np.zeros(nU, dtype=np.int8)
        else:
            gs = np.asarray(guess_side).astype(np.int8)
            if self.m == 1:
                sL, sD = gs[:nU], gs[nU:]
            else:
                sL, sD = gs[:nU][perm], gs[nU:][perm]
        sL, sD = self._independent(sL, sD)
        if snap_from is not None:
            x = np.asarray(snap_from, dtype=float)[perm]
            if np.isfinite(x).all():
                x = _snap_kernel(x, sL, sD, self.first, self.loL, self.hiL, self.loD, self.hiD)
                ok, _, lamL, lamD, _ = self._kkt(x, sL, sD)
                if ok:
                    out = self._result(x, True, 0, sL, sD, lamL, lamD)
                    out.finish = "snap"
                    return out
        U = self._eqp(sL, sD)
        if U is None:
            return None
        self._last = None
        done = self._at_minimizer(U, sL, sD, 0)
        if done is not None and (done.verified or self.last_feasible):
            return done
        if self.last_feasible:
            x = U                                        # a bound was dropped: go on from U
        else:
            best = None
            for s in (starts() if callable(starts) else starts):
                xs = np.asarray(s, float)[perm]
                if self._feasible(xs):
                    c = self.cost(xs)
                    if best is None or c < best[0]:
                        best = (c, xs)
            if best is None:
                return None
            x = best[1]
            sL, sD = self._active_at(x)
        return self._iterate(x, sL, sD, self.max_iterations)

    def snap_solve(self, M, b, lo, hi, lam_guess, snap_from) -> LSQSolution | None:
        """:meth:`solve`'s first try alone, in one compiled pass
        (:func:`pcac_ros.core.kkt.snap_check`): the working set of the signs of ``lam_guess``,
        ``snap_from`` made to meet it, and the same KKT conditions with the same tolerances.
        The verified plan (``finish="snap"``), or None (then :meth:`solve` from the same
        working set, without ``snap_from``)."""
        U, side, lam, stat, sign, feasible = _snap_check_kernel(
            np.ascontiguousarray(M, dtype=float), np.ascontiguousarray(b, dtype=float),
            np.ascontiguousarray(snap_from, dtype=float),
            np.ascontiguousarray(lam_guess, dtype=float), np.ascontiguousarray(lo, dtype=float),
            np.ascontiguousarray(hi, dtype=float), self.perm, self.first, FEASIBILITY_TOL)
        self.last_stationarity, self.last_sign, self.last_feasible = stat, sign, feasible
        if not (stat <= STATIONARITY_TOL and sign >= -SIGN_TOL and feasible):
            return None
        return LSQSolution(U, True, 0, side, lam, "", "snap")

    def solve_warm(self, M, b, lo, hi, side, repairs: int = 2,
                   max_iterations: int | None = None) -> LSQSolution | None:
        """Solve from the working set ``side`` of the previous step, without a feasible start.

        The bounds active in the PCAC QPs sit mostly at the end of the horizon and stay there
        from step to step, so the previous step's working set (not shifted) is usually this
        step's, or one bound away (docs/performance.md). If its subproblem minimizer is
        infeasible, the most violated bound joins the working set, at most ``repairs`` times;
        from the first feasible minimizer the primal active-set iteration of :meth:`solve`
        goes on, for at most ``max_iterations``. Returns None when no feasible minimizer was
        reached, or when the iteration did not verify (the caller then starts over from a
        solver's working set): a result of this method is always verified.
        """
        self._set(M, b, lo, hi)
        nU, perm = self.nU, self.perm
        gs = np.asarray(side)
        sL, sD = self._independent(gs[:nU][perm].astype(np.int8),
                                   gs[nU:][perm].astype(np.int8))
        for _ in range(repairs + 1):
            U = self._eqp(sL, sD)
            if U is None:
                return None
            viol = self._violation(U)
            if viol is None:
                break
            kind, j, s = viol
            (sL if kind == "L" else sD)[j] = s
            sL, sD = self._independent(sL, sD)
        else:
            return None
        self._last = None
        done = self._at_minimizer(U, sL, sD, 0)
        if done is None:
            done = self._iterate(U, sL, sD, self.max_iterations if max_iterations is None
                                 else int(max_iterations))
        return done if done is not None and done.verified else None

    def _violation(self, U):
        """The most violated bound at ``U`` as ``(kind, index, side)``, or None if feasible."""
        dU = self._moves(U)
        worst, out = 0.0, None
        for kind, v, lo, hi, ft in (("L", U, self.loL, self.hiL, self.ftL),
                                    ("D", dU, self.loD, self.hiD, self.ftD)):
            below, above = (lo - ft) - v, v - (hi + ft)
            i, j = int(np.argmax(below)), int(np.argmax(above))
            if below[i] > worst:
                worst, out = float(below[i]), (kind, i, -1)
            if above[j] > worst:
                worst, out = float(above[j]), (kind, j, 1)
        return out

    def _iterate(self, x, sL, sD, max_iterations) -> LSQSolution:
        """Primal active-set iteration from the feasible ``x`` with working set ``sL, sD``."""
        xW = None
        for it in range(1, max_iterations + 1):
            xW = self._eqp(sL, sD)
            if xW is None:
                break
            alpha, block = self._ratio_test(x, xW - x, sL, sD)
            if block is None:
                x = xW
                done = self._at_minimizer(x, sL, sD, it)
                if done is not None:
                    return done
            else:
                x = x + alpha * (xW - x)
                kind, j, side = block
                (sL if kind == "L" else sD)[j] = side
        _, _, lamL, lamD, _ = self._kkt(x, sL, sD)
        return self._result(x, False, max_iterations, sL, sD, lamL, lamD,
                            "iteration limit" if xW is not None else "subproblem failed")

    def _at_minimizer(self, x, sL, sD, it) -> LSQSolution | None:
        """At the working set's minimizer ``x``: the result, or None after dropping a bound.

        A wrong-signed multiplier is dropped. If it was within :data:`STATIONARITY_TOL` of its
        round-off, and the next minimizer is not cheaper than this one by more than the
        round-off of the change of ``J``, the multiplier was round-off and this point is the
        answer (verified: dropping the bound does not lower the cost).
        """
        ok, stationary, lamL, lamD, worst = self._kkt(x, sL, sD)
        if ok:
            return self._result(x, True, it, sL, sD, lamL, lamD)
        if not self.last_feasible:
            return self._result(x, False, it, sL, sD, lamL, lamD, "infeasible")
        if not stationary:
            # the subproblem itself is not solved to round-off: no correction helps
            return self._result(x, False, it, sL, sD, lamL, lamD, "not stationary")
        prev = self._last
        if prev is not None:
            # the change of J since the drop, from the step d itself: no cancellation of J's
            # large terms (their round-off can exceed the change by 100x when cond(M) > 1e10)
            d = x - prev[0]
            Md = self.M @ d
            r_prev = self.M @ prev[0] - self.b
            dJ = float(Md @ (Md + 2.0 * r_prev))
            noise = 8.0 * EPS * float(abs(self.M) @ abs(d) @ (abs(Md) + 2.0 * abs(r_prev)))
            if dJ >= -noise:
                return self._result(prev[0], True, it, prev[1], prev[2], prev[3], prev[4],
                                    "sign at round-off")
        # a clearly wrong sign is an ordinary active-set step (J may stall on degenerate steps)
        doubtful = self.last_sign >= -STATIONARITY_TOL
        self._last = (x, sL.copy(), sD.copy(), lamL, lamD) if doubtful else None
        kind, j = worst
        (sL if kind == "L" else sD)[j] = 0
        return None

    def _feasible(self, U) -> bool:
        return bool(np.isfinite(U).all()) and self._feasible_finite(U)

    def _feasible_finite(self, U) -> bool:
        """(49)-(50) hold at ``U`` to the feasibility tolerance (NaN fails every comparison)."""
        return bool(_feasible_kernel(np.ascontiguousarray(U, dtype=float), self.first,
                                     self.lowL, self.upL, self.lowD, self.upD))

    def _result(self, U, verified, it, sL, sD, lamL, lamD, reason="") -> LSQSolution:
        nU, perm = self.nU, self.perm
        Uo = np.empty(nU)
        Uo[perm] = U
        side = np.empty(2 * nU, dtype=np.int8)
        side[perm], side[nU + perm] = sL, sD
        lam = np.empty(2 * nU)
        lam[perm], lam[nU + perm] = lamL, lamD
        return LSQSolution(Uo, verified, it, side, lam, reason)

    def kkt(self, M, b, lo, hi, U, side) -> bool:
        """Independent check of a plan ``U`` (original order) with its working set ``side``.

        The working set's bounds must hold with equality (to the feasibility tolerance), the
        working set must be independent, and the KKT conditions of ``min |M U - b|^2`` must hold
        (:meth:`_kkt`: reduced gradient, multiplier signs to :data:`SIGN_TOL`, feasibility).
        Stricter than :meth:`solve`'s acceptance by the one rule of :meth:`_at_minimizer`.
        """
        self._set(M, b, lo, hi)
        nU, perm = self.nU, self.perm
        Ui = np.asarray(U, float)[perm]
        if not np.isfinite(Ui).all():
            return False
        side = np.asarray(side)
        sL, sD = side[:nU][perm].astype(np.int8), side[nU:][perm].astype(np.int8)
        chk_L, chk_D = sL.copy(), sD.copy()
        if not (np.array_equal(self._independent(chk_L, chk_D)[0], sL) and
                np.array_equal(chk_D, sD)):
            return False
        def on_bounds(s, v, lo_, hi_, ft):
            gap = abs(np.where(s < 0, v - lo_, hi_ - v))
            return bool((gap[s != 0] <= ft[s != 0]).all())
        if not (on_bounds(sL, Ui, self.loL, self.hiL, self.ftL)
                and on_bounds(sD, self._moves(Ui), self.loD, self.hiD, self.ftD)):
            return False
        return self._kkt(Ui, sL, sD)[0]
