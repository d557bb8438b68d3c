"""Plant (51)-(53): ZOH discretization, exact intersample integration, first-order hold of w.

Every reference value here is computed independently of ``pcac_ros.core.plant``: SciPy's
``cont2discrete``, the analytic solution of the double integrator + damped oscillator, an exact
augmented-oscillator matrix exponential evaluated per fine point, and ``solve_ivp`` (DOP853).
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.signal import cont2discrete

from pcac_ros.core import engine
from pcac_ros.core.controller import OpenLoop
from pcac_ros.core.disturbance import HarmonicDisturbance
from pcac_ros.core.plant import ContinuousPlant, SampledPlant, paper_plant, peak_frequency
from pcac_ros.core.grid import SampleGrid, substeps_for
from pcac_ros.core.scenario import validate

WN = 2 * math.pi
ZETA = 0.01
WP = WN * math.sqrt(1 - 2 * ZETA ** 2)


def paper_matrices(wn=WN, zeta=ZETA):
    """(52)-(53), typed in from the paper (not taken from plant.py)."""
    A = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -wn ** 2, -2 * zeta * wn]],
                 dtype=float)
    B = np.array([[0], [0], [0], [wn ** 2]], dtype=float)
    C = np.array([[1, 0, 0, 0]], dtype=float)
    return A, B, C


def test_paper_plant_is_equation_52_53():
    A, B, C = paper_matrices()
    pl = paper_plant()
    np.testing.assert_array_equal(pl.A, A)
    np.testing.assert_array_equal(pl.B, B)
    np.testing.assert_array_equal(pl.D1, B)      # matched disturbance, B = D1
    np.testing.assert_array_equal(pl.C, C)
    assert (pl.n, pl.m, pl.p, pl.lw) == (4, 1, 1, 1)
    # transfer function (51): C (sI - A)^-1 B = wn^2 / (s^2 (s^2 + 2 zeta wn s + wn^2))
    for s in (0.3 + 1.1j, 2.0 - 0.5j, 7j + 0.01):
        g = (C @ np.linalg.solve(s * np.eye(4) - A, B))[0, 0]
        assert g == pytest.approx(WN ** 2 / (s ** 2 * (s ** 2 + 2 * ZETA * WN * s + WN ** 2)),
                                  rel=1e-12)


def test_peak_frequency():
    assert peak_frequency(WN, ZETA) == pytest.approx(WP, rel=1e-15)
    # |G(i w)| of the modal part wn^2/(s^2 + 2 zeta wn s + wn^2) peaks at w_p
    w = np.linspace(0.9 * WN, 1.1 * WN, 200001)
    mag = np.abs(WN ** 2 / ((1j * w) ** 2 + 2 * ZETA * WN * 1j * w + WN ** 2))
    assert w[np.argmax(mag)] == pytest.approx(WP, abs=2 * (w[1] - w[0]))
    with pytest.raises(ValueError):
        peak_frequency(WN, 0.71)


@pytest.mark.parametrize("ts,n", [(0.05, 10), (0.25, 50), (5.0, 1000), (0.01, 10), (0.0501, 11)])
def test_substeps_rule(ts, n):
    # docs/conventions.md: N = max(10, ceil(T_s / 0.005))
    assert substeps_for(ts) == n
    assert SampledPlant(paper_plant(), ts).N == n
    assert SampledPlant(paper_plant(), ts, substeps=7).N == 7


@pytest.mark.parametrize("ts,substeps", [(0.05, 0), (0.25, 0), (0.0137, 7), (5.0, 0)])
def test_sampled_plant_reads_the_grid(ts, substeps):
    # the grid is the one source of T_s, N and h; a bare T_s builds the same grid
    grid = SampleGrid.from_values(ts, 40 * ts, substeps)
    sp = SampledPlant(paper_plant(), grid)
    assert sp.grid is grid
    assert (sp.sample_interval, sp.N, sp.h) == (grid.sample_interval, grid.substeps, grid.h)
    assert sp.h == ts / (substeps or substeps_for(ts))
    old = SampledPlant(paper_plant(), ts, substeps)
    for name in ("step_x", "step_u", "step_w", "out_x", "out_u", "out_w"):
        np.testing.assert_array_equal(getattr(sp, name), getattr(old, name))
    with pytest.raises(ValueError, match="substeps=3 given with a SampleGrid"):
        SampledPlant(paper_plant(), grid, substeps=3)
    with pytest.raises(ValueError, match="sample_interval must be > 0"):
        SampledPlant(paper_plant(), -ts)


def test_engine_plant_and_run_use_the_scenario_grid():
    params = validate({"sample_interval": 0.25, "duration": 10.0, "score_window": 5.0,
                       "substeps": 13, "controller": "open_loop"})
    plant = engine.build_plant(params)
    assert plant.grid == SampleGrid.from_params(params)
    res = engine.simulate(plant, HarmonicDisturbance(1.0, WP), OpenLoop(), 10.0, 5.0)
    # K = 40 intervals of N = 13 fine steps: i h for i = 0 .. 520, k T_s for k = 0 .. 39
    np.testing.assert_array_equal(res.t_fine, np.arange(521) * (0.25 / 13))
    np.testing.assert_array_equal(res.t, np.arange(40) * 0.25)


@pytest.mark.parametrize("ts", [0.05, 0.25, 5.0, 0.0137])
def test_discretize_matches_scipy_zoh(ts):
    A, B, C = paper_matrices()
    Ad, Bd, Cd, _, _ = cont2discrete((A, np.hstack([B, B]), C, np.zeros((1, 2))), ts,
                                     method="zoh")
    A1, B1, D11, C1 = paper_plant().discretize(ts)
    scale = max(1.0, np.abs(Ad).max())
    np.testing.assert_allclose(A1, Ad, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(B1, Bd[:, :1], rtol=0, atol=1e-12 * max(1.0, np.abs(Bd).max()))
    np.testing.assert_allclose(D11, Bd[:, 1:], rtol=0, atol=1e-12 * max(1.0, np.abs(Bd).max()))
    np.testing.assert_array_equal(C1, C)


def test_discretize_matches_scipy_zoh_mimo_random():
    rng = np.random.default_rng(1)
    n, m, lw, p = 5, 2, 3, 2
    pl = ContinuousPlant(A=rng.standard_normal((n, n)), B=rng.standard_normal((n, m)),
                         D1=rng.standard_normal((n, lw)), C=rng.standard_normal((p, n)))
    Ad, Bd, _, _, _ = cont2discrete((pl.A, np.hstack([pl.B, pl.D1]), pl.C,
                                     np.zeros((p, m + lw))), 0.3, method="zoh")
    A1, B1, D11, _ = pl.discretize(0.3)
    np.testing.assert_allclose(A1, Ad, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(B1, Bd[:, :m], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(D11, Bd[:, m:], rtol=1e-12, atol=1e-13)


def analytic_held_input(x0, u, t, wn=WN, zeta=ZETA):
    """Exact solution of (52) for a held input u, w = 0, at times t (vector), by hand.

    x3 solves the damped oscillator x3'' + 2 zeta wn x3' + wn^2 x3 = wn^2 u:
    x3 = u + Re[c e^{lam t}], lam = -sigma + i wd, c = a - i b, a = x3(0) - u,
    b = (x4(0) + sigma a) / wd; x2 and x1 follow by integrating once and twice.
    """
    sigma, wd = zeta * wn, wn * math.sqrt(1 - zeta ** 2)
    lam = complex(-sigma, wd)
    a = x0[2] - u
    b = (x0[3] + sigma * a) / wd
    c = complex(a, -b)
    e = np.exp(lam * t)
    x1 = x0[0] + x0[1] * t + u * t ** 2 / 2 + np.real(c * ((e - 1) / lam - t) / lam)
    x2 = x0[1] + u * t + np.real(c * (e - 1) / lam)
    x3 = u + np.real(c * e)
    x4 = np.real(c * lam * e)
    return np.stack([x1, x2, x3, x4], axis=-1)


@pytest.mark.parametrize("ts", [0.25, 5.0])
def test_step_held_input_no_disturbance_exact(ts):
    """(a) held u, w = 0: fine outputs and x_{k+1} against the analytic solution, to round-off."""
    sp = SampledPlant(paper_plant(), ts)
    rng = np.random.default_rng(2)
    x = rng.standard_normal(4)
    t_local = np.arange(1, sp.N + 1) * sp.h
    A, B, _ = paper_matrices()
    for _ in range(3):
        u = rng.standard_normal()
        x_next, y_fine = sp.step(x, np.array([u]), np.zeros(sp.N + 1))
        X = analytic_held_input(x, u, t_local)
        scale = max(1.0, np.abs(X).max())
        assert y_fine.shape == (sp.N, 1)
        np.testing.assert_allclose(y_fine[:, 0], X[:, 0], rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(x_next, X[-1], rtol=0, atol=1e-11 * scale)
        # also per fine point with expm(A t) x0 + int_0^t e^{As} ds B u (own Van Loan per point)
        for j in (0, sp.N // 2, sp.N - 1):
            M = np.zeros((5, 5))
            M[:4, :4], M[:4, 4:] = A, B
            E = expm(M * t_local[j])
            xe = E[:4, :4] @ x + E[:4, 4] * u
            np.testing.assert_allclose(xe, X[j], rtol=0, atol=1e-11 * scale)
        x = x_next


def test_step_constant_w_equals_zoh_discretization():
    """A constant w is reproduced exactly by the first-order hold: x_{k+1} = Ad x + Bd u + D1d w."""
    ts = 0.25
    sp = SampledPlant(paper_plant(), ts)
    A, B, C = paper_matrices()
    Ad, Bd, _, _, _ = cont2discrete((A, np.hstack([B, B]), C, np.zeros((1, 2))), ts, method="zoh")
    rng = np.random.default_rng(3)
    x, u, w = rng.standard_normal(4), rng.standard_normal(1), rng.standard_normal()
    x_next, y_fine = sp.step(x, u, np.full(sp.N + 1, w))
    np.testing.assert_allclose(x_next, Ad @ x + Bd[:, 0] * u[0] + Bd[:, 1] * w, rtol=0,
                               atol=1e-12 * max(1, np.abs(x_next).max()))
    assert y_fine[-1, 0] == pytest.approx((C @ x_next)[0], abs=1e-15)


def exact_sinusoid_run(ts, n_intervals, u_seq, amp=1.0, omega=WP, phase=0.3, n_fine=None):
    """Exact y(t) at fine points for held u per interval and w = amp sin(omega t + phase).

    State [x; u; s; c] with s = amp sin(omega t + phase), c = amp cos(...): s' = omega c,
    c' = -omega s, x' = A x + B u + D1 s. One expm per fine time offset (not composed over
    fine steps), propagated interval by interval from the exact state.
    """
    A, B, _ = paper_matrices()
    M = np.zeros((7, 7))
    M[:4, :4] = A
    M[:4, 4] = B[:, 0]
    M[:4, 5] = B[:, 0]
    M[5, 6] = omega
    M[6, 5] = -omega
    N = n_fine
    h = ts / N
    E_fine = [expm(M * (j * h)) for j in range(1, N + 1)]
    z = np.zeros(7)
    z[5], z[6] = amp * math.sin(phase), amp * math.cos(phase)
    ys = []
    for k in range(n_intervals):
        z[4] = u_seq[k]
        for j in range(N):
            ys.append((E_fine[j] @ z)[0])
        z = E_fine[-1] @ z
    return np.array(ys)


def sampled_plant_run(ts, n_intervals, u_seq, N, amp=1.0, omega=WP, phase=0.3, hold="cubic"):
    sp = SampledPlant(paper_plant(), ts, substeps=N, hold=hold)
    dist = HarmonicDisturbance(amp, omega, phase)
    x = np.zeros(4)
    ys = []
    for k in range(n_intervals):
        w = dist.fine_samples(k * N, N + 1, sp.h)
        x, yf = sp.step(x, np.array([u_seq[k]]), w)
        ys.append(yf[:, 0])
    return np.concatenate(ys)


@pytest.mark.parametrize("hold, order, rel_bound", [("linear", 2, 1e-4), ("cubic", 4, 1e-8)])
def test_intersample_sinusoidal_w_hold_error_has_its_order(hold, order, rel_bound):
    """(b) sinusoidal w: the only error is the interpolation of w between fine points: O(h^2)
    for the linear hold, O(h^4) for the cubic, against the exact solution."""
    ts, K = 0.25, 40                    # 10 s: several periods of the mode, drift included
    rng = np.random.default_rng(4)
    u_seq = rng.uniform(-1, 1, K)
    errors, rel = [], []
    for N in (50, 100, 200):            # N = 50 is the default grid, h = 0.005 s
        exact = exact_sinusoid_run(ts, K, u_seq, n_fine=N)
        approx = sampled_plant_run(ts, K, u_seq, N, hold=hold)
        err = np.abs(approx - exact).max()
        errors.append(err)
        rel.append(err / np.abs(exact).max())
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    print(f"\n{hold} hold intersample error (T_s = 0.25 s, 10 s, max|y| = "
          f"{np.abs(exact).max():.3g}): h = 5e-3: {errors[0]:.3e} (rel {rel[0]:.2e}), "
          f"h = 2.5e-3: {errors[1]:.3e}, h = 1.25e-3: {errors[2]:.3e}; ratios {ratios}")
    for r in ratios:                    # halving h divides the error by ~2^order
        assert 0.85 * 2 ** order < r < 1.15 * 2 ** order, ratios
    # linear interpolation of a sinusoid misses it by <= (omega h)^2 / 8 ~ 1.2e-4 of its
    # amplitude; the cubic by ~(omega h)^4 / 24
    assert rel[0] < rel_bound


def test_intersample_against_solve_ivp():
    """Whole fine trajectory against an adaptive DOP853 integration of the true ODE."""
    ts, K, N = 0.25, 8, 50
    rng = np.random.default_rng(5)
    u_seq = rng.uniform(-1, 1, K)
    A, B, _ = paper_matrices()
    phase = 0.3
    approx = sampled_plant_run(ts, K, u_seq, N, phase=phase, hold="linear")
    x = np.zeros(4)
    ys = []
    for k in range(K):
        t_eval = k * ts + np.arange(1, N + 1) * (ts / N)
        f = lambda t, x, u=u_seq[k]: A @ x + B[:, 0] * (u + math.sin(WP * t + phase))
        sol = solve_ivp(f, (k * ts, (k + 1) * ts), x, method="DOP853", rtol=1e-12, atol=1e-14,
                        t_eval=t_eval)
        assert sol.success
        ys.append(sol.y[0])
        x = sol.y[:, -1]
    ref = np.concatenate(ys)
    err = np.abs(approx - ref).max()
    # the FOH error (~h^2) dominates; the integrator is far more accurate than that
    assert err < 1e-4 * np.abs(ref).max()
    exact = exact_sinusoid_run(ts, K, u_seq, phase=phase, n_fine=N)
    assert np.abs(exact - ref).max() < 1e-9 * max(1.0, np.abs(ref).max())


def exact_open_loop_rms(h: float = 0.005) -> float:
    """The exact continuous-time open-loop RMS over the last 100 s of 400 s on the grid ``h``
    (augmented oscillator, no hold of w): z = [x; s; c], s = sin(w_p t), c = cos(w_p t)."""
    A, B, _ = paper_matrices()
    M = np.zeros((6, 6))
    M[:4, :4], M[:4, 4] = A, B[:, 0]
    M[4, 5], M[5, 4] = WP, -WP
    z = expm(M * 300.0) @ np.array([0, 0, 0, 0, 0, 1.0])
    E = expm(M * h)
    ys = np.empty(20001)
    for i in range(20001):
        ys[i] = z[0]
        z = E @ z
    return float(np.sqrt(np.mean(ys ** 2)))


def open_loop_rms(ts: float, hold: str) -> float:
    dist = HarmonicDisturbance(1.0, WP, 0.0)
    res = engine.simulate(SampledPlant(paper_plant(), ts, hold=hold), dist, OpenLoop(), 400.0,
                          100.0)
    assert res.t_fine[-1] == pytest.approx(400.0)
    assert len(res.y_fine) == int(round(400.0 / res.sample_interval)) * res.substeps + 1
    return res.rms


def test_open_loop_rms_with_the_linear_hold():
    """docs/conventions.md: open loop, the RMS over the last 100 s of 400 s is the same for
    every T_s; with the linear hold it is below the exact value by the hold's factor."""
    values = [open_loop_rms(ts, "linear") for ts in (0.05, 0.25, 5.0)]
    for v in values[1:]:
        assert abs(v - values[0]) / values[0] < 1e-9
    exact = exact_open_loop_rms()
    # Linear interpolation of sin(w t) sampled at h keeps the w component with the factor
    # sinc^2(w h / 2) = 1 - (w h)^2 / 12 + ... (triangle-kernel spectrum); the plant filters the
    # images near 2 pi / h away, and the response is linear in that amplitude.
    x = WP * 0.005 / 2
    foh_factor = (math.sin(x) / x) ** 2
    print(f"\nexact continuous open-loop RMS {exact!r}; linear hold: {values!r}, "
          f"simulated/exact - 1 = {values[0] / exact - 1:.4e}, the FOH factor predicts "
          f"{foh_factor - 1:.4e}")
    assert abs(values[0] / exact - foh_factor) < 2e-7


def test_open_loop_rms_with_the_cubic_hold_is_exact_to_1e_7():
    """The default cubic hold: the open-loop RMS is within 1e-7 (relative) of the exact
    continuous-time value at every T_s of the paper (the linear hold misses it by 8e-5)."""
    exact = exact_open_loop_rms()
    values = [open_loop_rms(ts, "cubic") for ts in (0.05, 0.25, 5.0)]
    print(f"\nexact {exact!r}; cubic hold at T_s = 0.05, 0.25, 5: {values!r}, relative "
          f"errors {[v / exact - 1 for v in values]}")
    for v in values:
        assert abs(v / exact - 1) < 1e-7


def test_engine_first_fine_point_and_sample_consistency():
    """y_fine[k N] is the sample y_k: the plant samples the fine trajectory at k T_s."""
    sp = SampledPlant(paper_plant(), 0.25)
    res = engine.simulate(sp, HarmonicDisturbance(1.0, WP, 0.0), OpenLoop(), 20.0, 5.0)
    np.testing.assert_array_equal(res.y_fine[::sp.N][:-1], res.y)
    np.testing.assert_allclose(res.t_fine[::sp.N][:-1], res.t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.u_applied[0], [0.0])
    # w on the fine grid is sin(w_p i h) for every fine index
    np.testing.assert_allclose(res.w_fine[:, 0], np.sin(WP * np.arange(len(res.w_fine)) * sp.h),
                               rtol=0, atol=1e-13)
