"""Predictive cost adaptive control (Section IV): RLS + VRF identification, block observable
canonical realization, and output-feedback MPC.

Each :meth:`PCAC.make_step` at step k, given ``y_k``:

1. ``z_k = y_k - phi_k theta_k`` (29), ``lambda_k`` by VRF (34)-(36), RLS update (30)-(32)
   gives ``theta_{k+1}``;
2. realization (37)-(42) with ``theta_{k+1}``: ``x_{1|k} = A_hat x_hat_k + B_hat u_k`` where ``u_k``
   is the input already applied over ``[k T_s, (k+1) T_s)`` (timing of docs/conventions.md);
3. prediction (43)-(46) and the QP (47)-(50); the first move ``u_{1|k}`` is returned as
   ``u_{k+1}``.

A non-finite ``y_k`` never reaches RLS or the QP: it is replaced by the model's one-step
prediction ``phi_k theta_k``, identification is skipped for that step, and the event is counted
in :attr:`PCAC.nonfinite_measurements`.
"""
from __future__ import annotations

import time
from collections import Counter

import numpy as np

from .mpc import MPCQP
from .realization import (
    block_free_response_and_toeplitz,
    block_observable_realization,
    block_one_step_state,
    siso_free_response_and_markov,
    siso_one_step_state,
)
from .rls import ConstantForgetting, RecursiveLeastSquares, VariableRateForgetting


class PCAC:
    """PCAC controller with the :class:`~pcac_ros.core.controller.Controller` interface.

    Parameters mirror the scenario parameters (paper values, Section V-B): ``model_order`` n_hat=20,
    ``horizon`` ell=50, ``output_weight`` Q=1000, ``move_weight`` R=1e-4, ``u_max`` 10,
    ``du_max`` 5, ``p0`` 1, ``theta0`` 1e-10, ``forgetting_eta`` 0.1, ``tau_n`` 40, ``tau_d`` 200,
    ``significance`` 0.001. Input bounds are symmetric: ``u_min = -u_max``, ``du_min = -du_max``.
    """

    name = "pcac"

    def __init__(self, *, p: int = 1, m: int = 1, model_order: int = 20, horizon: int = 50,
                 output_weight: float = 1000.0, move_weight: float = 1e-4, u_max=10.0,
                 du_max=5.0, p0: float = 1.0, theta0=1e-10, forgetting_eta: float = 0.1,
                 tau_n: int = 40, tau_d: int = 200, significance: float = 0.001,
                 forgetting: str = "vrf", forgetting_factor: float = 1.0,
                 osqp_settings: dict | None = None, timing: bool = False):
        self.p, self.m, self.n = int(p), int(m), int(model_order)
        self.horizon = int(horizon)
        if forgetting == "vrf":
            vrf = VariableRateForgetting(p=self.p, eta=forgetting_eta, tau_n=tau_n,
                                         tau_d=tau_d, significance=significance)
        elif forgetting == "constant":
            vrf = ConstantForgetting(forgetting_factor)
        elif forgetting == "none":
            vrf = None
        else:
            raise ValueError(f"forgetting must be vrf, constant or none, got {forgetting!r}")
        self.rls = RecursiveLeastSquares(self.n, p=self.p, m=self.m, p0=p0, theta0=theta0,
                                         forgetting=vrf)
        u_max = np.broadcast_to(np.asarray(u_max, float), (self.m,))
        du_max = np.broadcast_to(np.asarray(du_max, float), (self.m,))
        self.qp = MPCQP(self.horizon, self.p, self.m, output_weight, move_weight,
                        -u_max, u_max, -du_max, du_max, osqp_settings=osqp_settings)
        self.timing = timing
        self.reset()

    def reset(self) -> None:
        self.rls.reset()
        # newest first: y_past[j-1] = y_{k-j}, u_past[j-1] = u_{k-j}
        self.y_past = np.zeros((self.n, self.p))
        self.u_past = np.zeros((self.n, self.m))
        self.u_now = np.zeros(self.m)               # u_k, applied over the current interval
        self.status_counts: Counter = Counter()
        self.osqp_status_counts: Counter = Counter()
        self.nonfinite_measurements = 0
        self.last_result = None
        self.stage_times: dict[str, list[float]] = {"rls": [], "realization": [], "qp": []}
        self.qp.last_U = None
        self.qp.last_y = None
        self.qp.last_side = None

    def model(self):
        """``(A_hat, B_hat, C_hat)`` of the current estimate ``theta_{k+1}``."""
        F, G = self.rls.coefficients()
        return block_observable_realization(F, G)

    def make_step(self, y: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter() if self.timing else 0.0
        y = np.asarray(y, dtype=float).reshape(self.p)
        if np.all(np.isfinite(y)):
            self.rls.update(y, self.y_past, self.u_past)
        else:
            self.nonfinite_measurements += 1
            y = self.rls.coefficient_matrix() @ self.rls.regressor_vector(self.y_past, self.u_past)
        t1 = time.perf_counter() if self.timing else 0.0
        F, G = self.rls.coefficients()
        if self.p == 1 and self.m == 1:
            f, g = F[:, 0, 0], G[:, 0, 0]
            x1 = siso_one_step_state(f, g, y[0], self.y_past[:, 0], self.u_past[:, 0],
                                     self.u_now[0])                         # (37)-(40)
            free, h = siso_free_response_and_markov(f, g, x1, self.horizon)  # (43)-(45)
            T = None                                      # (46) from h, inside the QP's data
        else:
            x1 = block_one_step_state(F, G, y, self.y_past, self.u_past,
                                      self.u_now)                           # (37)-(41)
            free, T = block_free_response_and_toeplitz(F, G, x1, self.horizon)  # (43)-(46)
        t2 = time.perf_counter() if self.timing else 0.0
        if T is None:
            M, b = self.qp.siso_least_squares_data(free, h, self.u_now[0])  # (46)-(48)
            result = self.qp.solve_lsq(M, b, self.u_now)                    # (47)-(50)
        else:
            result = self.qp.solve(free, T, self.u_now)                     # (43), (47)-(50)
        self.last_result = result
        self.status_counts[result.status] += 1
        self.osqp_status_counts[result.osqp_status] += 1
        u_next = result.U[:self.m].copy()
        # shift histories: y_k and u_k become the newest past samples
        self.y_past[1:] = self.y_past[:-1]
        self.y_past[0] = y
        self.u_past[1:] = self.u_past[:-1]
        self.u_past[0] = self.u_now
        self.u_now = u_next
        if self.timing:
            t3 = time.perf_counter()
            self.stage_times["rls"].append(t1 - t0)
            self.stage_times["realization"].append(t2 - t1)
            self.stage_times["qp"].append(t3 - t2)
        return u_next

    def diagnostics(self) -> dict:
        """QP outcome counts (``qp_status``, ``osqp_status``), ``nonfinite_measurements`` and
        ``forgetting_factor_final``, the last ``lambda_k`` of RLS (34)."""
        return {"qp_status": dict(self.status_counts),
                "osqp_status": dict(self.osqp_status_counts),
                "nonfinite_measurements": int(self.nonfinite_measurements),
                "forgetting_factor_final": float(self.rls.lam)}


def from_params(params: dict, timing: bool = False) -> PCAC:
    """PCAC of a validated scenario (the ``pcac`` registry entry); ``timing`` records the time
    of each stage of a step."""
    from .scenario import plant_input_count, plant_output_count
    return PCAC(p=plant_output_count(params), m=plant_input_count(params),
                model_order=params["model_order"], horizon=params["horizon"],
                output_weight=params["output_weight"], move_weight=params["move_weight"],
                u_max=params["u_max"], du_max=params["du_max"], p0=params["p0"],
                theta0=params["theta0"], forgetting_eta=params["forgetting_eta"],
                tau_n=params["tau_n"], tau_d=params["tau_d"],
                significance=params["significance"], forgetting=params["forgetting"],
                forgetting_factor=params["forgetting_factor"], timing=timing)
