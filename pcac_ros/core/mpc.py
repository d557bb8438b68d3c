"""Receding-horizon QP (47)-(50) of PCAC, solved and verified in least-squares form.

With the prediction (43) ``Y = Gamma x_{1|k} + T U`` and ``Delta U = D U - E u_k`` (47), the cost
(48) with tracking weight ``Q = q I`` and move weight ``R = r I`` is ``|M U - b|^2`` with::

    M = [sqrt(q) T; sqrt(r) D],    b = [sqrt(q) (R_ref - Gamma x_{1|k}); sqrt(r) E u_k]

(:meth:`MPCQP.least_squares_data`), subject to (49) ``U_min <= U <= U_max`` and (50)
``dU_min <= D U - E u_k <= dU_max``. Its Hessian form ``U^T H U + 2 g^T U``, ``H = M^T M``,
``g = -M^T b`` (:meth:`MPCQP.hessian_gradient`), has cond(H) = cond(M)^2, up to 1e15 and more
on the PCAC QPs: a solution computed or checked on ``H`` is not the minimizer to working
precision (docs/qp_accuracy.md). So the applied plan always comes from
:class:`~pcac_ros.core.lsq.LeastSquaresQP`, a primal active-set method whose subproblems are
solved by QR of ``M Z`` and whose optimality check is that of the least-squares problem. The
solvers on ``H`` only supply its starting working set:

1. DAQP (dense dual active set, C) warm-started with the previous step's multipliers shifted
   by one step. DAQP's point, made to meet its final working set exactly, is the plan when the
   KKT conditions of the least-squares problem hold there (most steps); else the
   least-squares finish starts from that working set.
2. Only if DAQP fails or the finish does not verify: OSQP (set up once, its matrix values
   updated, warm-started with the shifted previous plan and multipliers, at most 50 ADMM
   iterations), DAQP from OSQP's multipliers, and the finish again from that working set.

Status of every step (one of :data:`STATUSES`):

``exact``      the plan is verified optimal: the KKT conditions of the least-squares QP hold to
               round-off (:meth:`~pcac_ros.core.lsq.LeastSquaresQP.kkt`);
``active_set`` applied but NOT verified optimal: the finish stopped (iteration limit, or a
               subproblem not solved to round-off) at a feasible plan, the cheapest one found,
               or, with no least-squares form (:meth:`MPCQP.solve_qp` with an ``H`` that is
               not positive definite), DAQP's feasible point;
``osqp``       no feasible active-set point: OSQP's point, projected onto the bounds;
``fallback``   non-finite data, or nothing usable: the previous plan shifted one step and
               projected onto the bounds (hold ``u_k`` if there is none).

In every case the returned first move satisfies (49)-(50) exactly and is finite.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import daqp
import numpy as np
import osqp
import scipy.sparse as sp
from scipy.linalg import solve_triangular

from .kkt import hessian_form as _hessian_form
from .kkt import siso_least_squares_data as _siso_least_squares_data
from .kkt import within_rows as _within_rows
from .lsq import LeastSquaresQP
from .qp_status import STATUSES  # noqa: F401 - the statuses documented above

#: ``QPResult.osqp_status`` of a step that stage 1 (DAQP + least-squares finish) completed
OSQP_NOT_RUN = "not run"

#: OSQP settings (stage 2). OSQP only has to bring the working set close: the least-squares
#: finish makes the answer independent of where OSQP stopped, so its ADMM iterations are capped
#: (``max_iter``, a count, not a time limit, so that a run stays deterministic). Polishing is
#: left to the finish. No Ruiz scaling (``scaling=0``): the cost is scaled to an O(1) Hessian
#: and the rows ``[I; D]`` have entries +-1, while OSQP would recompute its equilibration on
#: every update of P (docs/qp_accuracy.md).
DEFAULT_OSQP_SETTINGS = dict(
    verbose=False, warm_starting=True, polishing=False, eps_abs=1e-4, eps_rel=1e-4,
    max_iter=50, adaptive_rho=True, check_termination=10, scaling=0,
)

#: DAQP settings: primal feasibility to 1e-9; DAQP's point is only a guess of the working set.
DAQP_SETTINGS = dict(primal_tol=1e-9)
#: stage 0 (``MPCQP(start_from_previous=True)``): primal active-set iterations and added
#: violated bounds allowed from the previous working set before DAQP is asked instead. Off by
#: default: at T_s = 0.05 the previous working set verifies at once in 46 % of the steps, and
#: one subproblem + check costs more than DAQP, so stage 0 made the step slower
#: (docs/performance.md)
WARM_ITERATIONS = 0
WARM_REPAIRS = 0
#: the last DAQP attempt when the others fail: automatic proximal regularization, for Hessians
#: that are numerically singular (cond ~1e23 early in a run at T_s = 5, where DAQP without it
#: stops with exit flag -2)
DAQP_SINGULAR_SETTINGS = dict(primal_tol=1e-9, eps_prox=-1)


@dataclass
class QPResult:
    U: np.ndarray
    status: str
    osqp_status: str
    osqp_iterations: int
    refine_iterations: int = 0
    stats: dict = field(default_factory=dict)


def _scaled_hessian(H: np.ndarray, g: np.ndarray):
    """``(H / s, g / s, s)``, ``s`` the largest diagonal entry of ``H`` (1 if not positive and
    finite). The minimizer does not change when the cost is scaled; an O(1) Hessian keeps
    OSQP's and DAQP's factorizations from reporting a numerically indefinite P when
    q T^T T ~ 1e8."""
    cost_scale = float(H.diagonal().max())
    if not (cost_scale > 0 and np.isfinite(cost_scale)):
        cost_scale = 1.0
    return H / cost_scale, g / cost_scale, cost_scale


class MPCQP:
    """The QP (47)-(50) for one controller: set up once, updated and solved every step.

    Parameters
    ----------
    horizon : int  (ell)
    p, m : int
    output_weight : float  (q in Q = q I_{ell p})
    move_weight : float    (r in R = r I_{ell m})
    u_min, u_max, du_min, du_max : float or (m,) arrays
    start_from_previous : bool
        Stage 0: try the previous step's verified working set first (least-squares finish
        only) and skip DAQP when it verifies; off by default (slower on the PCAC QPs,
        docs/performance.md).
    snap : bool
        Stage 1 first makes DAQP's point meet DAQP's working set exactly and checks the KKT
        conditions of the least-squares problem there; only if they fail is the working set's
        subproblem solved by QR (the plan is verified either way).
    """

    def __init__(self, horizon: int, p: int, m: int, output_weight: float, move_weight: float,
                 u_min, u_max, du_min, du_max, osqp_settings: dict | None = None,
                 max_refine_iterations: int | None = None, start_from_previous: bool = False,
                 snap: bool = True):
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
        # the bounds of the rows [I; D] before u_k is folded into the first move's (_bounds)
        self._lo_rows = np.concatenate([self.U_min, self.dU_min])
        self._hi_rows = np.concatenate([self.U_max, self.dU_max])
        self._D_rows = np.ascontiguousarray(D)
        self.sqrt_q, self.sqrt_r = np.sqrt(self.q), np.sqrt(self.r)
        self.sqrt_r_D = self.sqrt_r * D
        self.lsq = LeastSquaresQP(self.ell, self.m, max_refine_iterations)
        # full upper triangle as the sparsity pattern, so every entry of H can be updated
        rows, cols = np.triu_indices(nU)
        order = np.lexsort((rows, cols))                      # CSC order: by column, then row
        self._triu_rows, self._triu_cols = rows[order], cols[order]
        self._triu_flat = self._triu_rows * nU + self._triu_cols    # for H.take: P's values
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
        #: working set of the last verified plan (rows of ``[I; D]``), stage 0's start
        self.last_side: np.ndarray | None = None
        self.start_from_previous = bool(start_from_previous)
        self.snap = bool(snap)
        self._usable_status = {int(v) for v in (osqp.SolverStatus.OSQP_SOLVED,
                                                osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
                                                osqp.SolverStatus.OSQP_MAX_ITER_REACHED)}


    @property
    def constraint_rows(self) -> np.ndarray:
        """The rows ``D`` of the general constraints ``lo <= D U <= hi`` (the moves), as the
        solver takes them."""
        return self._D_rows
    def _bounds(self, u_k):
        lo = self._lo_rows.copy()
        hi = self._hi_rows.copy()
        # (50): the first move is relative to u_k
        lo[self.nU:self.nU + self.m] += u_k
        hi[self.nU:self.nU + self.m] += u_k
        return lo, hi

    def hessian_gradient(self, free_response: np.ndarray, T: np.ndarray, u_k: np.ndarray,
                         reference: np.ndarray | None = None):
        """``H`` and ``g`` of the cost (48); ``free_response = Gamma x_{1|k}``."""
        e = free_response if reference is None else free_response - reference
        qTt = self.q * T.T
        H = qTt @ T + self.rDtD
        g = qTt @ e - self.rDtE @ u_k
        return H, g

    def least_squares_data(self, free_response: np.ndarray, T: np.ndarray, u_k: np.ndarray,
                           reference: np.ndarray | None = None):
        """``M, b`` with (48) ``= |M U - b|^2`` + const; ``free_response = Gamma x_{1|k}``.

        ``M = [sqrt(q) T; sqrt(r) D]``, ``b = [sqrt(q) (R_ref - Gamma x_{1|k}); sqrt(r) E u_k]``,
        so ``M^T M = H`` and ``M^T b = -g`` of :meth:`hessian_gradient`.
        """
        e = -free_response if reference is None else reference - free_response
        M = np.vstack([self.sqrt_q * T, self.sqrt_r_D])
        b = np.concatenate([self.sqrt_q * e, np.zeros(self.nU)])
        b[T.shape[0]:T.shape[0] + self.m] = self.sqrt_r * u_k
        return M, b

    def siso_least_squares_data(self, free_response: np.ndarray, h: np.ndarray, u_k: float):
        """:meth:`least_squares_data` for p = m = 1 from the Markov parameters
        ``h = [0, H_1, .., H_{ell-1}]`` instead of ``T`` (46): the same ``M, b``, bit for bit,
        in one compiled pass."""
        return _siso_least_squares_data(np.ascontiguousarray(free_response, dtype=float),
                                        np.ascontiguousarray(h, dtype=float), float(u_k),
                                        self.sqrt_q, self.sqrt_r_D, self.sqrt_r)

    def project_first_move(self, u1, u_k):
        """Nearest first move that satisfies (49)-(50) given ``u_k``."""
        if self.m == 1:                # scalars: a quarter of the time of four array calls
            prev = float(u_k[0])
            lo = max(float(self.u_min[0]), prev + float(self.du_min[0]))
            hi = min(float(self.u_max[0]), prev + float(self.du_max[0]))
            return np.array([min(max(float(u1[0]), lo), hi)])
        lo = np.maximum(self.u_min, u_k + self.du_min)
        hi = np.minimum(self.u_max, u_k + self.du_max)
        return np.clip(u1, lo, hi)

    def project_plan(self, U, u_k):
        """Make a whole plan feasible by clipping moves and levels sequentially."""
        if self.m == 1:
            # scalar loop: ~20x faster than 2 ell calls of np.clip on 1-element arrays
            lo, hi = float(self.u_min[0]), float(self.u_max[0])
            dlo, dhi = float(self.du_min[0]), float(self.du_max[0])
            prev = float(np.asarray(u_k, float).reshape(-1)[0])
            out = []
            for v in np.asarray(U, float).tolist():
                prev = min(max(min(max(v, prev + dlo), prev + dhi), lo), hi)
                out.append(prev)
            return np.array(out)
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
        """Solve (47)-(50) for the prediction (43) ``Y = free_response + T U``."""
        u_k = np.asarray(u_k, float).reshape(self.m)
        M, b = self.least_squares_data(free_response, T, u_k, reference)
        return self.solve_lsq(M, b, u_k)

    def solve_lsq(self, M: np.ndarray, b: np.ndarray, u_k: np.ndarray) -> QPResult:
        """Solve ``min |M U - b|^2`` s.t. (49)-(50) for the current ``u_k``."""
        u_k = np.asarray(u_k, float).reshape(self.m)
        M = np.ascontiguousarray(M, dtype=float)
        b = np.ascontiguousarray(b, dtype=float)
        form = self._stage1_form(M, b, u_k)
        if form is None:
            return self._fallback(u_k, "non-finite problem data")
        H, g, lo, hi, cost_scale = form
        if self.start_from_previous and self.last_side is not None:
            # stage 0: the previous step's working set, completed in least-squares form; when it
            # verifies, neither the squared form nor DAQP is needed
            sol = self.lsq.solve_warm(M, b, lo, hi, self.last_side, repairs=WARM_REPAIRS,
                                      max_iterations=WARM_ITERATIONS)
            if sol is not None:
                # the multipliers in the units of the scaled Hessian form of _solve, whose
                # diagonal is the squared column norms of M (they warm-start DAQP later)
                scale = float(self.lsq.colnorm.max()) ** 2
                if not (scale > 0 and np.isfinite(scale)):
                    scale = 1.0
                res = self._accept(sol.U, sol.lam / scale, u_k, "exact", OSQP_NOT_RUN, 0,
                                   sol.iterations, sol.reason, side=sol.side)
                res.stats["start"] = "previous"
                return res
        # the squared form only feeds the fast guess (OSQP, DAQP); the answer is M's
        return self._solve(H, g, u_k, M, b, (lo, hi, cost_scale))

    def solve_qp(self, H: np.ndarray, g: np.ndarray, u_k: np.ndarray) -> QPResult:
        """Solve ``min U^T H U + 2 g^T U`` s.t. (49)-(50): the Hessian form, for callers that have
        only ``H, g``. A positive definite ``H`` is brought to least-squares form by Cholesky
        (``H = R^T R``, ``M = R``, ``b = -R^{-T} g``), which inherits cond(H); otherwise the plan
        is at best DAQP's unverified point (``active_set``)."""
        u_k = np.asarray(u_k, float).reshape(self.m)
        if not (np.isfinite(H).all() and np.isfinite(g).all()):
            return self._fallback(u_k, "non-finite problem data")
        M = b = None
        try:
            R = np.linalg.cholesky(H).T
            b = solve_triangular(R, -g, trans="T")
            if np.isfinite(b).all():
                M = R
        except (np.linalg.LinAlgError, ValueError):
            pass
        return self._solve(H, g, u_k, M, b)

    def hessian_form(self, M: np.ndarray, b: np.ndarray, u_k: np.ndarray):
        """``(H, g, lo, hi)`` of ``|M U - b|^2`` exactly as DAQP receives them in stage 1
        (cost scaled to an O(1) Hessian): the problem of the solver floor in ``pcac-ros
        bench``. Raises ValueError for non-finite data (stage 1 is then not run)."""
        form = self._stage1_form(np.ascontiguousarray(M, dtype=float),
                                 np.ascontiguousarray(b, dtype=float),
                                 np.asarray(u_k, float).reshape(self.m))
        if form is None:
            raise ValueError("non-finite problem data")
        return form[:4]

    def _stage1_form(self, M: np.ndarray, b: np.ndarray, u_k: np.ndarray):
        """Stage 1's problem from ``M, b``: ``(H, g, lo, hi, cost_scale)``, ``H, g`` scaled to an
        O(1) Hessian and the bounds of the rows ``[I; D]``; None for non-finite data. When
        ``T`` is block Toeplitz (46), ``H, g`` follow in O(ell^2) with the bounds in one
        compiled pass (checked), else from the dense products."""
        if M.shape[0] == self.ell * (self.p + self.m):
            flag, H, g, lo, hi, cost_scale = _hessian_form(
                M, b, self.rDtD, self._lo_rows, self._hi_rows, u_k, self.p, self.m)
            if flag == 0:
                return None
            if flag == 1:
                return H, g, lo, hi, cost_scale
        elif not (np.isfinite(M).all() and np.isfinite(b).all()):
            return None
        Mt = M.T
        H, g, cost_scale = _scaled_hessian(Mt @ M, -(Mt @ b))
        return (H, g, *self._bounds(u_k), cost_scale)

    def _shift_rows(self, lam):
        """Multipliers of the rows ``[I; D]`` one step on (receding horizon), 0 appended."""
        n, m = self.nU, self.m
        out = np.zeros_like(lam)
        out[:n - m], out[n:2 * n - m] = lam[m:n], lam[n + m:]
        return out

    def _solve(self, H, g, u_k, M, b, prepared=None) -> QPResult:
        """Stages 1 and 2. ``prepared``: ``(lo, hi, cost_scale)`` when ``H, g`` are already
        scaled and the bounds made (:func:`~pcac_ros.core.kkt.hessian_form`)."""
        if prepared is None:
            H, g, cost_scale = _scaled_hessian(H, g)
            lo, hi = self._bounds(u_k)
        else:
            lo, hi, cost_scale = prepared
        shifted = dual = None
        if self.last_U is not None:
            shifted = np.concatenate([self.last_U[self.m:], self.last_U[-self.m:]])
        if self.last_y is not None:
            dual = self._shift_rows(self.last_y)
        starts = lambda *pts: (lambda: [self.project_plan(v, u_k) for v in
                                        (*pts, shifted, np.tile(u_k, self.ell)) if v is not None])
        # stage 1: DAQP warm-started with the previous step's working set, LSQ finish
        U_d, lam_d = self.dense_active_set_solve(H, g, lo, hi, dual_start=dual)
        best = None                                  # (cost, LSQSolution) of unverified plans
        if M is not None and U_d is not None:
            # the snap and its check in one compiled pass; on a refusal the QR finish starts
            # from the same working set
            sol = self.lsq.snap_solve(M, b, lo, hi, lam_d, U_d) if self.snap else None
            if sol is None:
                sol = self.lsq.solve(M, b, lo, hi, np.sign(lam_d), starts(U_d))
            if sol is not None:
                if sol.verified:
                    res = self._accept(sol.U, sol.lam / cost_scale, u_k, "exact",
                                       OSQP_NOT_RUN, 0, sol.iterations, sol.reason,
                                       side=sol.side)
                    res.stats["finish"] = sol.finish
                    return res
                best = (self.lsq.cost(sol.U[self.lsq.perm]), sol)
        # stage 2 (DAQP failed, or its working set could not be completed): OSQP, set up once and
        # updated here, warm-started; DAQP from OSQP's multipliers; LSQ finish from that
        self.solver.update(Px=H.take(self._triu_flat), q=g, l=lo, u=hi)
        if shifted is not None:
            self.solver.warm_start(x=shifted, y=dual if dual is not None else
                                   np.zeros(2 * self.nU))
        res = self.solver.solve(raise_error=False)
        osqp_status = str(res.info.status)
        iters = int(res.info.iter)
        x, y = res.x, res.y
        usable = (x is not None and int(res.info.status_val) in self._usable_status
                  and np.isfinite(x).all() and np.isfinite(y).all())
        if usable:
            U_o, lam_o = self.dense_active_set_solve(H, g, lo, hi, dual_start=y)
            if U_o is not None:
                U_d, lam_d = U_o, lam_o
        if M is not None and (usable or U_d is not None):
            if lam_d is not None:
                guess = np.sign(lam_d)
            else:
                guess = np.where(abs(y) > 1e-9 * max(float(abs(y).max()), 1e-300), np.sign(y), 0)
            sol = self.lsq.solve(M, b, lo, hi, guess,
                                 starts(U_d, np.asarray(x, float) if usable else None))
            if sol is not None:
                if sol.verified:
                    return self._accept(sol.U, sol.lam / cost_scale, u_k, "exact", osqp_status,
                                        iters, sol.iterations, sol.reason, side=sol.side)
                c = self.lsq.cost(sol.U[self.lsq.perm])
                if best is None or c < best[0]:
                    best = (c, sol)
        if best is not None:
            sol = best[1]
            return self._accept(sol.U, sol.lam / cost_scale, u_k, "active_set", osqp_status,
                                iters, sol.iterations, sol.reason)
        if U_d is not None:
            return self._accept(U_d, lam_d, u_k, "active_set", osqp_status, iters, 0)
        if usable:
            return self._accept(self.project_plan(np.asarray(x, float), u_k), y, u_k, "osqp",
                                osqp_status, iters, 0)
        return self._fallback(u_k, osqp_status, iters)

    def _accept(self, U, y, u_k, status, osqp_status, iters, n_ref, lsq_reason="",
                side=None) -> QPResult:
        # the feasibility checks allow ~1e-10 relative slack; the move actually applied must
        # satisfy (49)-(50) exactly, so it is projected (a no-op beyond that slack)
        U = np.array(U, dtype=float)
        if not np.isfinite(U).all():       # never reached in tests; the last line of defence
            return self._fallback(u_k, f"non-finite {status} solution", iters)
        U[:self.m] = self.project_first_move(U[:self.m], u_k)
        if y is None:
            y = np.zeros(self.A_con.shape[0])
        self.last_U, self.last_y = U, y
        # only a verified working set is worth starting the next step from
        self.last_side = side if status == "exact" else None
        return QPResult(U, status, osqp_status, iters, n_ref,
                        {"lsq": lsq_reason} if lsq_reason else {})

    def _fallback(self, u_k, osqp_status, iters: int = 0) -> QPResult:
        if self.last_U is not None:
            shifted = np.concatenate([self.last_U[self.m:], self.last_U[-self.m:]])
            U = self.project_plan(shifted, u_k)
        else:
            U = np.tile(u_k, self.ell)
        # OSQP's iterates may be NaN after a failed solve: restart them from the fallback plan
        zeros = np.zeros(self.A_con.shape[0])
        self.solver.warm_start(x=U, y=zeros)
        self.last_U, self.last_y, self.last_side = U, zeros, None
        return QPResult(U, "fallback", str(osqp_status), iters, 0)

    def dense_active_set_solve(self, H, g, lo, hi, dual_start=None):
        """DAQP's solution of the Hessian form: ``(U, lam)``, or ``(None, None)``.

        Only a guess for the least-squares finish (its Hessian is squared, so its point is not
        trusted): returned when DAQP reports success and ``U`` is primal feasible (1e-8
        relative). ``lam`` is DAQP's final working set's multipliers, in the order of the rows
        of ``[I; D]``, ``> 0`` on upper and ``< 0`` on lower bounds (as OSQP's). ``dual_start``
        (OSQP's multipliers) sets DAQP's initial active set.
        """
        nU = self.nU
        # a failed warm start is retried cold, and then with regularization
        attempts = [DAQP_SETTINGS, DAQP_SINGULAR_SETTINGS]
        if dual_start is not None and np.isfinite(dual_start).all():
            attempts.insert(0, dict(DAQP_SETTINGS, dual_start=np.asarray(dual_start, float)))
        for kw in attempts:
            try:
                # DAQP writes its final working set into ``sense``: pass a fresh one
                # bounds on U as DAQP's simple bounds (the first nU entries of lo/hi), only
                # D U as general rows: a quarter less work than the dense [I; D]
                U, _, flag, info = daqp.solve(H, g, self._D_rows, hi, lo,
                                              np.zeros(2 * nU, dtype=np.int32), **kw)
            except Exception:  # noqa: BLE001 - any solver failure falls through to the next stage
                continue
            U = np.asarray(U, float)
            if flag == 1 and np.isfinite(U).all():
                break
        else:
            return None, None
        if not _within_rows(U, lo, hi, self.m, 1e-8):
            return None, None
        return U, np.asarray(info["lam"], float)
