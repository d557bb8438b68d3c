"""What PCAC's identified model predicts over its horizon, against the true plant.

The diagnostic behind claim 4 below ``T_s = 0.016`` (docs/reproduction.md): one instrumented
closed-loop PCAC run records, at every step, the VRF forgetting factor ``lambda_k``, its F-test
statistic ``g_k`` (forgetting acts only while ``g_k > 0``), the a-priori residual ``z_k``, ``y_k``
and ``u_k``, and at a few snapshot steps the coefficients ``theta_{k+1}`` the MPC predicts with.
From each snapshot the model's sampled step response over the horizon is formed through the
block observable realization of ``pcac_ros.core.realization`` and compared with the true
plant's ZOH-sampled step response.

The loop is :func:`pcac_ros.core.engine.simulate` with the controller wrapped (and the scenario's
sensor noise, as :func:`~pcac_ros.core.engine.run_scenario` runs it), so the run is the
first ``duration`` seconds of the run of the same scenario in Fig. 4, number for number (the
loop is causal; the duration only sets the number of steps).

The window rule :func:`window_model_order` lengthens the identification window ``n_hat T_s``
to at least :data:`WINDOW_SECONDS`.
"""
from __future__ import annotations

import math

import numpy as np

#: Shortest identification window ``n_hat T_s`` [s] of the window rule (docs/reproduction.md:
#: the divergence threshold measured at several T_s lies at 0.28-0.32 s; the rule takes the top).
WINDOW_SECONDS = 0.32
#: Relative tolerance of "at the input bound".
_BOUND_TOL = 1 - 1e-9


def window_model_order(sample_interval: float, base: int = 20,
                       window: float = WINDOW_SECONDS) -> int:
    """``n_hat = max(base, ceil(window / T_s))``: the paper's order, or more at small ``T_s``.

    Parameters
    ----------
    sample_interval : float
        ``T_s`` [s].
    base : int
        The paper's ``n_hat`` (20).
    window : float
        Shortest window ``n_hat T_s`` [s].

    Returns
    -------
    int
        The model order; ``window / T_s`` within 1e-9 of an integer counts as that integer
        (0.32 / 0.01 gives 32, not 33).
    """
    return max(int(base), math.ceil(window / float(sample_interval) - 1e-9))


def plant_step_response(params: dict, count: int) -> np.ndarray:
    """The true plant's sampled step response ``s_0 .. s_count`` (``s_k = y_k``, ``u = 1`` held
    from ``k = 0``, ``x_0 = 0``), under the ZOH discretization at ``T_s``.

    ``s_k = sum_{i=1..k} C A_d^{i-1} B_d``: the same timing as the model's
    (:func:`model_step_response`), with ``u_k`` acting on ``y_{k+1}`` first.
    """
    from pcac_ros.core import engine
    from pcac_ros.core.realization import markov_parameters
    Ad, Bd, _, C = engine.build_plant(params).plant.discretize(params["sample_interval"])
    h = markov_parameters(Ad, Bd, C, count)[:, 0, 0]
    return np.concatenate([[0.0], np.cumsum(h)])


def model_step_response(F: np.ndarray, G: np.ndarray, count: int) -> np.ndarray:
    """The identified ARX model's step response ``s_0 .. s_count``.

    Markov parameters ``H_i = C_hat A_hat^{i-1} B_hat`` of the block observable realization
    (41)-(42) built from ``F`` (n, 1, 1) and ``G`` (n, 1, 1), summed: ``s_k = sum_{i<=k} H_i``.
    These are the ``H_i`` of the MPC's Toeplitz matrix (46), so ``s_k`` is what the MPC
    predicts ``y`` does ``k`` steps after a unit step of ``u``.
    """
    from pcac_ros.core.realization import block_observable_realization, markov_parameters
    A, B, C = block_observable_realization(F, G)
    h = markov_parameters(A, B, C, count)[:, 0, 0]
    return np.concatenate([[0.0], np.cumsum(h)])


class _Recorder:
    """A PCAC controller that records its identification at every step.

    ``make_step`` is the wrapped controller's; afterwards ``lam``, ``g`` and ``z`` of that step
    are stored, and at the snapshot steps the coefficients ``(F, G)`` of ``theta_{k+1}``, the
    model the MPC just predicted with.
    """

    def __init__(self, controller, steps: int, snapshot_steps):
        self.inner = controller
        self.p, self.m = controller.p, controller.m
        self.k = 0
        self.lam = np.empty(steps)
        self.g = np.empty(steps)
        self.z = np.empty(steps)
        self.snap_at = set(int(s) for s in snapshot_steps)
        self.snapshots: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def reset(self) -> None:
        self.inner.reset()
        self.k = 0

    def make_step(self, y):
        u = self.inner.make_step(y)
        rls = self.inner.rls
        k = self.k
        self.lam[k] = rls.lam
        f = rls.forgetting
        self.g[k] = f.last_g if f is not None else math.nan
        self.z[k] = float(rls.z[0])
        if k in self.snap_at:
            F, G = rls.coefficients()
            self.snapshots[k] = (F.copy(), G.copy())
        self.k += 1
        return u


def identification_point(task: dict) -> dict:
    """One instrumented PCAC run (module level: a picklable sweep task).

    Parameters
    ----------
    task : dict
        ``params`` (scenario parameters; ``duration`` is the run length) and ``snapshots``
        (number of evenly spaced snapshot steps, the last at the end of the run).

    Returns
    -------
    dict
        ``sample_interval``, ``model_order``, ``horizon``, ``u_max``; per step ``t``, ``y``,
        ``u`` (applied), ``lam``, ``g``, ``z``; ``true_step`` (``horizon + 1`` values);
        ``snapshots``: list of ``{"step", "t", "model_step"}``.
    """
    from pcac_ros.core import engine
    from pcac_ros.core.grid import SampleGrid
    from pcac_ros.core.registry import build_controller
    from pcac_ros.core.scenario import validate
    params = validate({**task["params"], "controller": "pcac"})
    grid = SampleGrid.from_params(params)
    K, ell = grid.steps, params["horizon"]
    n_snap = int(task.get("snapshots", 40))
    steps = sorted({max(0, round(j * K / n_snap) - 1) for j in range(1, n_snap + 1)})
    rec = _Recorder(build_controller(params), K, steps)
    with np.errstate(all="ignore"):          # a diverging run is recorded as it is
        # engine.run_scenario's loop, with the recording controller in it
        res = engine.simulate(engine.build_plant(params), engine.build_disturbance(params), rec,
                              params["duration"], params["score_window"],
                              noise=engine.build_noise(params))
        snaps = [{"step": k, "t": float(res.t[k]),
                  "model_step": model_step_response(*rec.snapshots[k], ell)} for k in steps]
    return {"sample_interval": params["sample_interval"], "model_order": params["model_order"],
            "horizon": ell, "u_max": params["u_max"], "duration": params["duration"],
            "t": res.t.copy(), "y": res.y[:, 0].copy(), "u": res.u_applied[:, 0].copy(),
            "lam": rec.lam, "g": rec.g, "z": rec.z,
            "true_step": plant_step_response(params, ell), "snapshots": snaps}


def mechanism(point: dict) -> dict:
    """The numbers of the mechanism, from one :func:`identification_point` result.

    Returns
    -------
    dict
        ``true_end`` (true step response at the horizon end, ``s_ell``), ``true_sum`` (summed
        over the horizon), ``snapshots``, ``end_negative`` / ``sum_negative`` (snapshots whose
        model ``s_ell`` / horizon sum has the opposite sign to the true one), ``end_median``
        (median model ``s_ell``), ``t_bound_from`` (start of the final stretch of steps with
        ``|u| = u_max`` that lasts to the end of the run, NaN if the run does not end there),
        ``bound_share``, ``first_forgetting_t`` (first step with ``g > 0``, NaN if none),
        ``forgetting_steps`` (steps with ``lambda < 1``), ``residual_ratio`` (median of
        ``|z_k| / |y_k|`` over the second half of the run).
    """
    true = np.asarray(point["true_step"], float)
    ends = np.array([s["model_step"][-1] for s in point["snapshots"]])
    sums = np.array([np.sum(s["model_step"][1:]) for s in point["snapshots"]])
    sign_end, sign_sum = np.sign(true[-1]), np.sign(np.sum(true[1:]))
    t = np.asarray(point["t"], float)
    u = np.asarray(point["u"], float)
    at = np.abs(u) >= point["u_max"] * _BOUND_TOL
    t_from = math.nan
    if at.size and at[-1]:
        off = np.flatnonzero(~at)
        t_from = float(t[off[-1] + 1]) if off.size else float(t[0])
    g = np.asarray(point["g"], float)
    first = np.flatnonzero(g > 0)
    y, z = np.asarray(point["y"], float), np.asarray(point["z"], float)
    half = slice(y.size // 2, None)
    with np.errstate(all="ignore"):
        ratio = np.abs(z[half]) / np.abs(y[half])
    ratio = ratio[np.isfinite(ratio)]
    return {"true_end": float(true[-1]), "true_sum": float(np.sum(true[1:])),
            "snapshots": int(ends.size),
            "end_negative": int(np.sum(np.sign(ends) == -sign_end)),
            "sum_negative": int(np.sum(np.sign(sums) == -sign_sum)),
            "end_median": float(np.median(ends)) if ends.size else math.nan,
            "t_bound_from": t_from, "bound_share": float(np.mean(at)) if at.size else math.nan,
            "first_forgetting_t": float(t[first[0]]) if first.size else math.nan,
            "forgetting_steps": int(np.sum(np.asarray(point["lam"]) < 1.0)),
            "residual_ratio": float(np.median(ratio)) if ratio.size else math.nan}
