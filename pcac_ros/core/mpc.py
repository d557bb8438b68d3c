"""Receding-horizon QP (47)-(50) of PCAC, solved with OSQP and verified by an active-set KKT solve.

With the prediction (43) ``Y = Gamma x_{1|k} + T U`` and ``Delta U = D U - E u_k`` (47), the cost
(48) with tracking weight ``Q = q I`` and move weight ``R = r I`` is, up to a constant,
``U^T H U + 2 g^T U`` with::

    H = q T^T T + r D^T D,    g = q T^T (Gamma x_{1|k} - R_ref) - r D^T E u_k

subject to (49) ``U_min <= U <= U_max`` and (50) ``dU_min <= D U - E u_k <= dU_max``.

Why not OSQP alone: these QPs are ill-conditioned (cond(H) from 1e5 up to ~1e11, NOTES.md), and at
the tolerances at which OSQP still converges in its iteration limit, the first move it returns can
be off by more than we accept. So every step OSQP (set up once, matrix values updated, warm-started with the shifted
previous plan) supplies a primal-dual point; its active set is then *verified and corrected* by a
dense primal active-set method on the KKT system, which gives the QP's solution to round-off.
Status of every step (one of :data:`STATUSES`):

``exact``      the KKT conditions hold for the refined solution (the normal case);
``active_set`` refinement from OSQP's point did not converge (OSQP's active set was too far off,
               which happens in ~0.5 % of steps); the QP was re-solved by DAQP, a dense dual
               active-set solver, and its solution passed the same KKT check;
``osqp``       neither converged; OSQP's point is used, projected onto the bounds;
``fallback``   OSQP failed or returned non-finite values; the previous plan is shifted one step
               and projected onto the bounds (hold ``u_k`` if there is none).

In every case the returned first move satisfies (49)-(50) exactly and is finite.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import daqp
import osqp
import scipy.sparse as sp

STATUSES = ("exact", "active_set", "osqp", "fallback")

#: OSQP settings. OSQP only has to find the active set: the refinement below makes the solution
#: exact. Tolerances 1e-4 find the right active set in ~99.5 % of steps of the paper's runs at
#: less than half the time of 1e-7 (which also hits max_iter at T_s >= 1); see docs/qp_accuracy.md.
#: Polishing is left to the refinement, which also runs when no constraint is active (OSQP skips
#: polish then).
DEFAULT_OSQP_SETTINGS = dict(
    verbose=False, warm_starting=True, polishing=False, eps_abs=1e-4, eps_rel=1e-4,
    max_iter=4000, adaptive_rho=True, check_termination=10, scaling=10,
)


@dataclass
class QPResult:
    U: np.ndarray
    status: str
    osqp_status: str
    osqp_iterations: int
    refine_iterations: int = 0
    stats: dict = field(default_factory=dict)


class MPCQP:
    """The QP (47)-(50) for one controller: set up once, updated and solved every step.

    Parameters
    ----------
    horizon : int  (ell)
    p, m : int
    output_weight : float  (q in Q = q I_{ell p})
    move_weight : float    (r in R = r I_{ell m})
    u_min, u_max, du_min, du_max : float or (m,) arrays
    """

    def __init__(self, horizon: int, p: int, m: int, output_weight: float, move_weight: float,
                 u_min, u_max, du_min, du_max, osqp_settings: dict | None = None,
                 max_refine_iterations: int = 5):
        self.ell, self.p, self.m = int(horizon), int(p), int(m)
        nU = self.ell * self.m
        self.nU = nU
        self.q, self.r = float(output_weight), float(move_weight)
        tile = lambda v: np.tile(np.broadcast_to(np.asarray(v, float), (self.m,)), self.ell)
        self.U_min, self.U_max = tile(u_min), tile(u_max)
        self.dU_min, self.dU_max = tile(du_min), tile(du_max)
        self.u_min, self.u_max = self.U_min[:m], self.U_max[:m]
        self.du_min, self.du_max = self.dU_min[:m], self.dU_max[:m]
        D = np.eye(nU) - np.eye(nU, k=-m)
        self.D = D
        self.rDtD = self.r * (D.T @ D)
        self.rDtE = self.r * D.T[:, :m]                       # r D^T E
        self.A_con = np.vstack([np.eye(nU), D])
        self.max_refine_iterations = int(max_refine_iterations)
        self._daqp_sense = np.zeros(2 * nU, dtype=np.int32)
        # full upper triangle as the sparsity pattern, so every entry of H can be updated
        rows, cols = np.triu_indices(nU)
        order = np.lexsort((rows, cols))                      # CSC order: by column, then row
        self._triu_rows, self._triu_cols = rows[order], cols[order]
        H0 = self.rDtD
        indptr = np.concatenate([[0], np.cumsum(np.arange(1, nU + 1))])
        P = sp.csc_matrix((H0[self._triu_rows, self._triu_cols], self._triu_rows, indptr),
                          shape=(nU, nU))
        A = sp.csc_matrix(self.A_con)
        lo, hi = self._bounds(np.zeros(m))
        self.settings = dict(DEFAULT_OSQP_SETTINGS)
        if osqp_settings:
            self.settings.update(osqp_settings)
        self.solver = osqp.OSQP()
        self.solver.setup(P, np.zeros(nU), A, lo, hi, **self.settings)
        self.last_U: np.ndarray | None = None
        self.last_y: np.ndarray | None = None

    def _bounds(self, u_k):
        shift = np.zeros(self.nU)
        shift[:self.m] = u_k
        return (np.concatenate([self.U_min, self.dU_min + shift]),
                np.concatenate([self.U_max, self.dU_max + shift]))

    def hessian_gradient(self, free_response: np.ndarray, T: np.ndarray, u_k: np.ndarray,
                         reference: np.ndarray | None = None):
        """``H`` and ``g`` of the cost; ``free_response = Gamma x_{1|k}``."""
        e = free_response if reference is None else free_response - reference
        qTt = self.q * T.T
        H = qTt @ T + self.rDtD
        g = qTt @ e - self.rDtE @ u_k
        return H, g

    def project_first_move(self, u1, u_k):
        """Nearest first move that satisfies (49)-(50) given ``u_k``."""
        lo = np.maximum(self.u_min, u_k + self.du_min)
        hi = np.minimum(self.u_max, u_k + self.du_max)
        return np.clip(u1, lo, hi)

    def project_plan(self, U, u_k):
        """Make a whole plan feasible by clipping moves and levels sequentially."""
        out = np.empty_like(U)
        prev = np.asarray(u_k, float)
        for i in range(self.ell):
            sl = slice(i * self.m, (i + 1) * self.m)
            prev = np.clip(np.clip(U[sl], prev + self.du_min, prev + self.du_max),
                           self.u_min, self.u_max)
            out[sl] = prev
        return out

    def solve(self, free_response: np.ndarray, T: np.ndarray, u_k: np.ndarray,
              reference: np.ndarray | None = None) -> QPResult:
        u_k = np.asarray(u_k, float).reshape(self.m)
        H, g = self.hessian_gradient(free_response, T, u_k, reference)
        return self.solve_qp(H, g, u_k)

    def solve_qp(self, H: np.ndarray, g: np.ndarray, u_k: np.ndarray) -> QPResult:
        """Solve ``min U^T H U + 2 g^T U`` s.t. (49)-(50) for the current ``u_k``."""
        u_k = np.asarray(u_k, float).reshape(self.m)
        if not (np.all(np.isfinite(H)) and np.all(np.isfinite(g))):
            return self._fallback(u_k, "non-finite problem data")
        # the minimizer does not change when the cost is scaled; an O(1) Hessian keeps OSQP's
        # factorization from reporting a numerically indefinite P when q T^T T is ~1e8
        cost_scale = float(np.max(np.diag(H)))
        if cost_scale > 0 and np.isfinite(cost_scale):
            H, g = H / cost_scale, g / cost_scale
        lo, hi = self._bounds(u_k)
        self.solver.update(Px=H[self._triu_rows, self._triu_cols], q=g, l=lo, u=hi)
        if self.last_U is not None:
            # warm start with the previous plan shifted by one step (receding horizon)
            xs = np.concatenate([self.last_U[self.m:], self.last_U[-self.m:]])
            self.solver.warm_start(x=xs, y=self.last_y)
        res = self.solver.solve(raise_error=False)
        osqp_status = str(res.info.status)
        iters = int(res.info.iter)
        x, y = res.x, res.y
        usable = (x is not None and np.all(np.isfinite(x))
                  and res.info.status_val in (osqp.SolverStatus.OSQP_SOLVED,
                                              osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
                                              osqp.SolverStatus.OSQP_MAX_ITER_REACHED))
        if usable:
            U, n_ref = self.active_set_refine(H, g, lo, hi, x, y)
            if U is not None:
                return self._accept(U, y, u_k, "exact", osqp_status, iters, n_ref)
            U = self.dense_active_set_solve(H, g, lo, hi)
            if U is not None:
                return self._accept(U, y, u_k, "active_set", osqp_status, iters, n_ref)
            return self._accept(self.project_plan(np.asarray(x, float), u_k), y, u_k, "osqp",
                                osqp_status, iters, n_ref)
        return self._fallback(u_k, osqp_status, iters)

    def _accept(self, U, y, u_k, status, osqp_status, iters, n_ref) -> QPResult:
        # the KKT/feasibility checks allow ~1e-9 relative slack; the move actually applied must
        # satisfy (49)-(50) exactly, so it is projected (a no-op beyond that slack)
        U = np.array(U, dtype=float)
        U[:self.m] = self.project_first_move(U[:self.m], u_k)
        self.last_U, self.last_y = U, y
        return QPResult(U, status, osqp_status, iters, n_ref)

    def _fallback(self, u_k, osqp_status, iters: int = 0) -> QPResult:
        if self.last_U is not None:
            U = self.project_plan(np.concatenate([self.last_U[self.m:], self.last_U[-self.m:]]), u_k)
        else:
            U = np.tile(u_k, self.ell)
        # OSQP's iterates may be NaN after a failed solve: restart them from the fallback plan
        zeros = np.zeros(self.A_con.shape[0])
        self.solver.warm_start(x=U, y=zeros)
        self.last_U, self.last_y = U, zeros
        return QPResult(U, "fallback", str(osqp_status), iters, 0)

    def dense_active_set_solve(self, H, g, lo, hi):
        """Solve the QP with DAQP and accept it only if it passes the KKT check."""
        try:
            U, _, flag, info = daqp.solve(H, g, self.A_con, hi, lo, self._daqp_sense)
        except Exception:      # noqa: BLE001 - any solver failure falls through to the fallback
            return None
        if flag != 1 or not np.all(np.isfinite(U)):
            return None
        Ax = self.A_con @ U
        feas_tol = 1e-8 * (1.0 + np.abs(lo) + np.abs(hi))
        if np.any(Ax < lo - feas_tol) or np.any(Ax > hi + feas_tol):
            return None
        return np.asarray(U, float)

    def active_set_refine(self, H, g, lo, hi, x0, y0):
        """Primal active-set iterations on the KKT system, started from OSQP's point.

        Returns ``(U, iterations)``; ``U`` is None when the KKT conditions could not be met within
        ``max_refine_iterations``. Convention as in OSQP: ``H U + g + A_W^T nu = 0`` with
        ``nu <= 0`` on active lower bounds and ``nu >= 0`` on active upper bounds.
        """
        A = self.A_con
        ncon = A.shape[0]
        Ax = A @ x0
        span = hi - lo
        tol_active = 1e-6 * (1.0 + span)
        ydual = np.zeros(ncon) if y0 is None else np.asarray(y0, float)
        scale_h = max(1.0, float(np.max(np.abs(np.diag(H)))))
        ytol = 1e-9 * scale_h
        # side: -1 lower active, +1 upper active, 0 inactive
        side = np.zeros(ncon, dtype=int)
        side[(ydual < -ytol) | (Ax - lo < tol_active)] = -1
        side[((ydual > ytol) | (hi - Ax < tol_active)) & (side == 0)] = 1
        feas_tol = 1e-9 * (1.0 + np.abs(lo) + np.abs(hi))
        for it in range(self.max_refine_iterations + 1):
            W = np.flatnonzero(side)
            U, nu = self._kkt_solve(H, g, A[W], np.where(side[W] < 0, lo[W], hi[W]), scale_h)
            if U is None:
                return None, it
            AU = A @ U
            viol = np.maximum(lo - AU, AU - hi)
            viol[W] = 0.0
            wrong = side[W] * nu                      # must be >= 0
            worst_dual = int(np.argmin(wrong)) if W.size else -1
            dual_bad = W.size > 0 and wrong[worst_dual] < -ytol
            worst_primal = int(np.argmax(viol - feas_tol))
            primal_bad = viol[worst_primal] > feas_tol[worst_primal]
            if not dual_bad and not primal_bad:
                return U, it
            if primal_bad:
                side[worst_primal] = -1 if AU[worst_primal] < lo[worst_primal] else 1
            else:
                side[W[worst_dual]] = 0
        return None, self.max_refine_iterations

    @staticmethod
    def _kkt_solve(H, g, A_w, b_w, scale):
        n = H.shape[0]
        k = A_w.shape[0]
        if k == 0:
            try:
                return np.linalg.solve(H, -g), np.zeros(0)
            except np.linalg.LinAlgError:
                return None, None
        # constraint rows scaled by ||H|| to balance the KKT matrix
        K = np.zeros((n + k, n + k))
        K[:n, :n] = H
        K[:n, n:] = scale * A_w.T
        K[n:, :n] = scale * A_w
        rhs = np.concatenate([-g, scale * b_w])
        try:
            sol = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            return None, None
        if not np.all(np.isfinite(sol)):
            return None, None
        return sol[:n], scale * sol[n:]
