"""PCAC (Section IV) on the paper's plant (Section V-B) and on a small MIMO plant.

Open-loop references are computed here; the QP that PCAC poses is rebuilt independently from
its identified coefficients with the ARX recursion (24) and solved with DAQP.
"""
import math

import daqp
import numpy as np
import pytest

from pcac_ros.core import engine
from pcac_ros.core.controller import Controller, OpenLoop
from pcac_ros.core.disturbance import HarmonicDisturbance
from pcac_ros.core.mpc import STATUSES
from pcac_ros.core.pcac import PCAC
from pcac_ros.core.plant import SampledPlant, paper_plant

WN = 2 * math.pi
ZETA = 0.01
WP = WN * math.sqrt(1 - 2 * ZETA ** 2)
DIST = HarmonicDisturbance(1.0, WP, 0.0)
U_MAX, DU_MAX = 10.0, 5.0          # paper values, PCAC defaults
BOUND_TOL = 1e-12                  # "exactly" (mpc.py): round-off only


def solver_plans(qp) -> list:
    """Record each solve's plan U as the QP solver returned it, with u_k and the status, before
    ``MPCQP._accept`` projects the first move onto (49)-(50): the projection alone makes the
    applied input feasible, so only the unprojected plan shows whether the solver's answer is."""
    seen, accept = [], qp._accept                          # noqa: SLF001

    def spy(U, y, u_k, status, *args, **kwargs):
        seen.append((np.array(U, float), np.array(u_k, float), status))
        return accept(U, y, u_k, status, *args, **kwargs)
    qp._accept = spy                                       # noqa: SLF001
    return seen


def assert_solver_moves_feasible(seen, u_max, du_max, rel=1e-9):
    """Every recorded plan's first move within (49)-(50) given its u_k, to ``rel`` of the bounds
    (the feasibility checks' slack is ~1e-10 relative, mpc.py)."""
    m = seen[0][1].size
    u_max, du_max = np.broadcast_to(u_max, (m,)), np.broadcast_to(du_max, (m,))
    tol = rel * (1.0 + u_max.max() + du_max.max())
    worst = 0.0
    for U, u_k, _status in seen:
        u1 = U[:m]
        lo, hi = np.maximum(-u_max, u_k - du_max), np.minimum(u_max, u_k + du_max)
        worst = max(worst, float(np.max(lo - u1)), float(np.max(u1 - hi)))
    assert np.isfinite(worst) and worst <= tol, (worst, tol)


@pytest.fixture(scope="module")
def paper_runs():
    """400 s runs with the paper's PCAC values (the constructor defaults), and open loop; with
    the solver's unprojected first moves."""
    out = {}
    for ts in (0.05, 0.25, 5.0):
        plant = SampledPlant(paper_plant(), ts)
        ol = engine.simulate(plant, DIST, OpenLoop(), 400.0, 100.0)
        ctl = PCAC()
        seen = solver_plans(ctl.qp)
        res = engine.simulate(plant, DIST, ctl, 400.0, 100.0)
        out[ts] = (ol.rms, res, ctl, seen)
    return out


def test_pcac_defaults_are_paper_values():
    c = PCAC()
    assert (c.n, c.horizon, c.p, c.m) == (20, 50, 1, 1)
    assert c.qp.q == 1000.0 and c.qp.r == 1e-4
    assert np.all(c.qp.U_max == 10.0) and np.all(c.qp.U_min == -10.0)
    assert np.all(c.qp.dU_max == 5.0) and np.all(c.qp.dU_min == -5.0)
    assert c.rls.n_theta == 40
    np.testing.assert_array_equal(c.rls.theta, np.full(40, 1e-10))
    np.testing.assert_array_equal(c.rls.P, np.eye(40))
    v = c.rls.forgetting
    assert (v.eta, v.tau_n, v.tau_d) == (0.1, 40, 200)
    assert isinstance(c, Controller)


@pytest.mark.parametrize("ts", [0.05, 0.25])
def test_pcac_suppresses_disturbance(paper_runs, ts):
    ol, res, ctl, _ = paper_runs[ts]
    print(f"\nT_s = {ts}: open-loop RMS {ol:.4g}, PCAC RMS {res.rms:.4g} "
          f"({100 * res.rms / ol:.3g} %), QP statuses {dict(ctl.status_counts)}")
    assert np.all(np.isfinite(res.y_fine))
    assert res.rms < 0.01 * ol
    assert set(ctl.status_counts) <= set(STATUSES)
    assert sum(ctl.status_counts.values()) == res.steps


def test_pcac_bounded_when_undersampled(paper_runs):
    ol, res, ctl, _ = paper_runs[5.0]
    print(f"\nT_s = 5: open-loop RMS {ol:.4g}, PCAC RMS {res.rms:.4g}, "
          f"statuses {dict(ctl.status_counts)}")
    assert np.all(np.isfinite(res.y_fine))
    assert np.isfinite(res.rms) and res.rms < ol
    # bounded: no growth over the run (last 100 s not larger than the 100 s before)
    t = res.t_fine
    late = np.abs(res.y_fine[t >= 300, 0]).max()
    mid = np.abs(res.y_fine[(t >= 200) & (t < 300), 0]).max()
    assert late <= 1.5 * mid
    assert set(ctl.status_counts) <= set(STATUSES)


def assert_input_bounds(u_cmd, u_max, du_max, u0=None):
    """|u_{k+1}| <= u_max and |u_{k+1} - u_k| <= du_max (u_0 = 0) to round-off."""
    u_cmd = np.asarray(u_cmd, float).reshape(len(u_cmd), -1)
    prev = np.vstack([np.zeros((1, u_cmd.shape[1])) if u0 is None else u0, u_cmd[:-1]])
    level = (np.abs(u_cmd) - u_max).max()
    move = (np.abs(u_cmd - prev) - du_max).max()
    assert np.all(np.isfinite(u_cmd))
    assert level <= BOUND_TOL and move <= BOUND_TOL, (level, move)


@pytest.mark.parametrize("ts", [0.05, 0.25, 5.0])
def test_pcac_inputs_within_bounds_paper_runs(paper_runs, ts):
    _, res, _, seen = paper_runs[ts]
    # the plant holds what the controller commanded, one step later
    np.testing.assert_array_equal(res.u_applied[1:], res.u_command[:-1])
    np.testing.assert_array_equal(res.u_applied[0], [0.0])
    assert_input_bounds(res.u_command, U_MAX, DU_MAX)
    assert len(seen) == res.steps
    assert_solver_moves_feasible(seen, U_MAX, DU_MAX)


def test_pcac_inputs_within_bounds_ts1_start():
    """T_s = 1 s, the first 10 steps: the QPs here are solved by the dense active-set path;
    its first moves are feasible before the projection."""
    ctl = PCAC()
    seen = solver_plans(ctl.qp)
    res = engine.simulate(SampledPlant(paper_plant(), 1.0), DIST, ctl, 10.0, 5.0)
    assert_input_bounds(res.u_command, U_MAX, DU_MAX)
    assert len(seen) == res.steps
    assert_solver_moves_feasible(seen, U_MAX, DU_MAX)


def arx_affine_prediction(F, G, y_hist, u_hist, ell):
    """Y(U) = Y0 + T U for the ARX model (24), by the recursion (ARX is linear in U)."""
    n, p, m = F.shape[0], F.shape[1], G.shape[2]

    def sim(U):
        ys, us = list(y_hist), list(u_hist)
        out = []
        for j in range(ell):
            y = np.zeros(p)
            for i in range(1, n + 1):
                y += -F[i - 1] @ ys[-i] + G[i - 1] @ us[-i]
            out.append(y)
            ys.append(y)
            us.append(U[j * m:(j + 1) * m])
        return np.concatenate(out)

    Y0 = sim(np.zeros(ell * m))
    T = np.column_stack([sim(e) - Y0 for e in np.eye(ell * m)])
    return Y0, T


def test_pcac_step_solves_the_paper_qp():
    """At several steps, u_{k+1} equals the first move of the QP (47)-(50) built here from
    theta_{k+1} and the data (y_k, u_k with u_k the input already applied), solved by DAQP."""
    ts, ell = 0.25, 50
    plant = SampledPlant(paper_plant(), ts)
    ctl = PCAC()
    x = np.zeros(4)
    u = np.zeros(1)
    N = plant.N
    checked = 0
    for k in range(320):
        y = plant.output(x)
        snap = (ctl.y_past.copy(), ctl.u_past.copy(), ctl.u_now.copy())
        u_next = ctl.make_step(y)
        np.testing.assert_array_equal(snap[2], u)         # PCAC's u_k is the applied input
        if k in (5, 60, 150, 250, 319):
            F, G = ctl.rls.coefficients()
            y_past, u_past, u_k = snap
            y_hist = list(y_past[::-1]) + [y]              # oldest first, ends with y_k
            u_hist = list(u_past[::-1]) + [u_k]            # ends with u_k
            Y0, T = arx_affine_prediction(F, G, y_hist[1:], u_hist[1:], ell)
            nU = ell
            D = np.eye(nU) - np.eye(nU, k=-1)
            H = 1000.0 * T.T @ T + 1e-4 * D.T @ D
            g = 1000.0 * T.T @ Y0 - 1e-4 * D.T[:, 0] * u_k[0]
            A = np.vstack([np.eye(nU), D])
            lo = np.concatenate([np.full(nU, -U_MAX), np.full(nU, -DU_MAX)])
            hi = np.concatenate([np.full(nU, U_MAX), np.full(nU, DU_MAX)])
            lo[nU] += u_k[0]
            hi[nU] += u_k[0]
            Ud, _, flag, _ = daqp.solve(H, g, A, hi, lo, np.zeros(2 * nU, dtype=np.int32))
            assert flag == 1
            assert ctl.last_result.status in STATUSES
            assert abs(u_next[0] - Ud[0]) <= 1e-8 * max(1.0, abs(Ud[0])), (k, u_next, Ud[0])
            checked += 1
        x, _ = plant.step(x, u, DIST.fine_samples(k * N, N + 1, plant.h))
        u = u_next
    assert checked == 5


def test_pcac_nonfinite_measurement():
    ts = 0.25
    plant = SampledPlant(paper_plant(), ts)
    ctl = PCAC()
    x, u, N = np.zeros(4), np.zeros(1), plant.N
    for k in range(260):                                   # past tau_d: VRF active
        u_prev = u
        if k in (100, 230, 231):
            theta, P = ctl.rls.theta.copy(), ctl.rls.P.copy()
            # the substitute is the model's one-step prediction (28), phi_k theta_k:
            # -sum F_i y_{k-i} + sum G_i u_{k-i}, written out from the coefficients
            F, G = ctl.rls.coefficients()
            y_past, u_past = ctl.y_past.copy(), ctl.u_past.copy()
            y_hat = sum(-F[i] @ y_past[i] + G[i] @ u_past[i] for i in range(F.shape[0]))
            bad = np.array([np.nan if k != 231 else np.inf])
            u = ctl.make_step(bad)
            np.testing.assert_array_equal(ctl.rls.theta, theta)
            np.testing.assert_array_equal(ctl.rls.P, P)
            assert np.all(np.isfinite(ctl.y_past)) and np.all(np.isfinite(u))
            np.testing.assert_allclose(ctl.y_past[0], y_hat, rtol=1e-12,
                                       atol=1e-12 * np.abs(y_past).max())
            assert abs(y_hat[0]) > 1e-6 * np.abs(y_past).max()   # a prediction, not zero
        else:
            u = ctl.make_step(plant.output(x))
        assert np.all(np.isfinite(u))
        assert abs(u[0]) <= U_MAX + BOUND_TOL and abs(u[0] - u_prev[0]) <= DU_MAX + BOUND_TOL
        x, _ = plant.step(x, u_prev, DIST.fine_samples(k * N, N + 1, plant.h))
    assert ctl.nonfinite_measurements == 3
    assert np.all(np.isfinite(ctl.rls.theta))


def test_pcac_reset_restores_initial_state():
    """After a run in which the forgetting fired (short VRF windows, a variance jump) and a
    measurement was non-finite, reset gives the same moves and the same lambda sequence again,
    and the counters start from zero."""
    ctl = PCAC(model_order=4, horizon=10, tau_n=5, tau_d=60)

    def run():
        rng = np.random.default_rng(0)
        moves, lams = [], []
        for k in range(100):
            y = rng.standard_normal(1) * (1.0 if k < 70 else 30.0)
            if k == 90:
                y = np.array([np.nan])
            moves.append(ctl.make_step(y).copy())
            lams.append(ctl.rls.lam)
        return np.array(moves), np.array(lams)
    first, lams_first = run()
    assert (lams_first < 1.0).any() and ctl.nonfinite_measurements == 1
    ctl.reset()
    assert ctl.nonfinite_measurements == 0 and sum(ctl.status_counts.values()) == 0
    again, lams_again = run()
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(lams_first, lams_again)


def random_stable_plant(rng, n=4, p=2, m=2, radius=0.95):
    while True:
        A = rng.standard_normal((n, n))
        A *= radius * rng.uniform(0.7, 1.0) / np.abs(np.linalg.eigvals(A)).max()
        B = rng.standard_normal((n, m))
        C = rng.standard_normal((p, n))
        if np.linalg.matrix_rank(C @ B) == min(p, m):
            return A, B, C


def test_pcac_mimo_2x2():
    rng = np.random.default_rng(40)
    A, B, C = random_stable_plant(rng)
    Dw = rng.standard_normal((4, 2))
    u_max, du_max = np.array([2.0, 3.0]), np.array([0.5, 1.0])
    ctl = PCAC(p=2, m=2, model_order=4, horizon=10, output_weight=10.0, move_weight=0.1,
               u_max=u_max, du_max=du_max, tau_n=20, tau_d=100)
    assert ctl.rls.n_theta == 4 * 2 * (2 + 2)
    seen = solver_plans(ctl.qp)
    K, ell, m = 400, 10, 2
    x, u = np.zeros(4), np.zeros(2)
    us, ys = [], []
    checked = 0
    for k in range(K):
        w = np.array([math.sin(0.4 * k), math.cos(1.1 * k)]) + 0.01 * rng.standard_normal(2)
        y = C @ x
        snap = (ctl.y_past.copy(), ctl.u_past.copy(), ctl.u_now.copy())
        u_next = ctl.make_step(y)
        assert u_next.shape == (2,)
        if k in (30, 120, 250, 399):
            # the QP (47)-(50) rebuilt here from theta_{k+1} by the ARX recursion, solved by DAQP
            F, G = ctl.rls.coefficients()
            y_past, u_past, u_k = snap
            Y0, T = arx_affine_prediction(F, G, (list(y_past[::-1]) + [y])[1:],
                                          (list(u_past[::-1]) + [u_k])[1:], ell)
            nU = ell * m
            D = np.eye(nU) - np.eye(nU, k=-m)
            H = 10.0 * T.T @ T + 0.1 * D.T @ D
            g = 10.0 * T.T @ Y0 - 0.1 * D.T[:, :m] @ u_k
            lo = np.concatenate([np.tile(-u_max, ell), np.tile(-du_max, ell)])
            hi = -lo
            lo[nU:nU + m] += u_k
            hi[nU:nU + m] += u_k
            Ud, _, flag, _ = daqp.solve(H, g, np.vstack([np.eye(nU), D]), hi, lo,
                                        np.zeros(2 * nU, dtype=np.int32))
            assert flag == 1
            assert np.abs(u_next - Ud[:m]).max() <= 1e-8 * max(1.0, np.abs(Ud[:m]).max()), \
                (k, u_next, Ud[:m])
            checked += 1
        us.append(u_next.copy())
        ys.append(y)
        x = A @ x + B @ u + Dw @ w
        u = u_next
    assert checked == 4
    us, ys = np.array(us), np.array(ys)
    assert np.all(np.isfinite(us)) and np.all(np.isfinite(ys))
    assert np.all(np.abs(us) <= u_max + BOUND_TOL)
    moves = np.abs(np.diff(np.vstack([np.zeros(2), us]), axis=0))
    assert np.all(moves <= du_max + BOUND_TOL)
    assert len(seen) == K
    assert_solver_moves_feasible(seen, u_max, du_max)


_KERNEL_LOADS = """
import json, pkgutil, importlib, sys
from numba.core.registry import CPUDispatcher
import pcac_ros.core
from pcac_ros.core import engine
from pcac_ros.core.registry import CONTROLLERS
from pcac_ros.core.scenario import load_scenario_file
kernels = {}
for info in pkgutil.iter_modules(pcac_ros.core.__path__):
    module = importlib.import_module("pcac_ros.core." + info.name)
    for name, obj in vars(module).items():
        if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == module.__name__:
            kernels[module.__name__ + "." + name] = obj
if sys.argv[1] == "warm":
    CONTROLLERS["pcac"].warm_up_process()
before = {k: len(d.signatures) for k, d in kernels.items()}
for config, duration in (("pcac_ts5", 400.0), ("pcac_ts0.25", 100.0), ("mimo_2x2_ts0.25", 60.0)):
    engine.run_scenario(load_scenario_file(f"config/{config}.yaml",
                                           {"duration": duration, "score_window": 10.0}))
print(json.dumps({"kernels": len(kernels),
                  "loaded_in_runs": sorted(k for k, d in kernels.items()
                                           if len(d.signatures) > before[k])}))
"""


def test_pcac_process_warm_up_loads_every_kernel_a_run_calls():
    """After the PCAC kind's process warm-up (what its node runs before the run), PCAC runs at
    T_s = 5 and 0.25 and MIMO call no compiled kernel for the first time: a first call loads
    the kernel from the cache, 3-7 ms, a real-time step's deadline at T_s = 0.01 (it happened
    at steps 21 and 200 of a run). Without the warm-up the same runs do load kernels, so the
    check sees them. Fresh interpreters: kernels loaded by other tests would hide a miss."""
    import json
    import subprocess
    import sys
    from pathlib import Path
    repo = Path(__file__).parents[1]
    out = {}
    for mode in ("warm", "cold"):
        r = subprocess.run([sys.executable, "-c", _KERNEL_LOADS, mode], cwd=repo,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        out[mode] = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["warm"]["kernels"] >= 15
    assert out["warm"]["loaded_in_runs"] == []
    assert len(out["cold"]["loaded_in_runs"]) >= 10
