"""LQG (6)-(11) and LQG with internal model (12)-(23) against the paper's equations.

The design model is rebuilt here from (52)-(53) and ``scipy.signal.cont2discrete``; the Riccati
residuals are evaluated exactly as (9), (11), (19), (21) are written in docs/conventions.md, and the
closed-loop matrices are assembled independently of ``linear_loop``.
"""
import math

import numpy as np
import pytest
from scipy.linalg import block_diag
from scipy.signal import cont2discrete

from pcac_ros.core import engine, linear_loop
from pcac_ros.core.controller import OpenLoop
from pcac_ros.core.disturbance import HarmonicDisturbance
from pcac_ros.core.lqg import (
    LQGController,
    LQGDesignError,
    design_for_paper_plant,
    design_lqg,
    design_lqg_internal_model,
    internal_model_matrices,
)
from pcac_ros.core.plant import SampledPlant, paper_plant

WN = 2 * math.pi
ZETA = 0.01
WP = WN * math.sqrt(1 - 2 * ZETA ** 2)
CASES = [(ts, im) for ts in (0.05, 0.25, 5.0) for im in (False, True)]


def zoh_model(ts, alpha=1.0):
    """Discretized design model (docs/conventions.md: w_n -> alpha w_n, zeta unchanged), via SciPy."""
    wn = alpha * WN
    A = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -wn ** 2, -2 * ZETA * wn]],
                 dtype=float)
    B = np.array([[0], [0], [0], [wn ** 2]], dtype=float)
    C = np.array([[1, 0, 0, 0]], dtype=float)
    Ad, Bd, Cd, _, _ = cont2discrete((A, B, C, np.zeros((1, 1))), ts, method="zoh")
    return Ad, Bd, Bd.copy(), Cd


def riccati_residuals(A, B, C, P, Q, R1, R2, V1, V2):
    """Relative residuals of the regulator (11)/(21) and observer (9)/(19) equations."""
    BPB = B.T @ P @ B + R2
    resP = A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(BPB, B.T @ P @ A) + R1 - P
    CQC = C @ Q @ C.T + V2
    resQ = A @ Q @ A.T - A @ Q @ C.T @ np.linalg.solve(CQC, C @ Q @ A.T) + V1 - Q
    return (np.abs(resP).max() / np.abs(P).max(), np.abs(resQ).max() / np.abs(Q).max())


def augmented(A, B, C, omega, ts):
    """(13)-(17) typed in from the paper."""
    c, s = math.cos(omega * ts), math.sin(omega * ts)
    A_im = np.array([[c, s / omega], [-omega * s, c]])
    B_im = np.array([[-(c - 1) / omega ** 2], [s / omega]])
    C_im = np.array([[1.0, 0.0]])
    n = A.shape[0]
    A_aug = np.block([[A, B @ C_im], [np.zeros((2, n)), A_im]])
    B_aug = np.vstack([np.zeros((n, 1)), B_im])
    C_aug = np.hstack([C, np.zeros((1, 2))])
    return A_im, B_im, C_im, A_aug, B_aug, C_aug


@pytest.mark.parametrize("ts", [0.05, 0.25, 5.0])
@pytest.mark.parametrize("alpha", [1.0, 0.8])
def test_lqg_gains_solve_equations_8_to_11(ts, alpha):
    A, B, D1, C = zoh_model(ts, alpha)
    d = design_for_paper_plant(WN, ZETA, ts, internal_model=False, model_frequency_factor=alpha)
    np.testing.assert_allclose(d.A, A, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(d.B, B, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(d.C, C)
    # weights (docs/conventions.md): R1 = C^T C, R2 = 1, V1 = D1 D1^T, V2 = 1e-8
    np.testing.assert_allclose(d.R1, C.T @ C)
    np.testing.assert_allclose(d.R2, [[1.0]])
    np.testing.assert_allclose(d.V1, D1 @ D1.T, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(d.V2, [[1e-8]])
    rP, rQ = riccati_residuals(d.A, d.B, d.C, d.P, d.Q, d.R1, d.R2, d.V1, d.V2)
    assert rP < 1e-8 and rQ < 1e-8, (rP, rQ)
    # symmetric positive semidefinite solutions
    for X in (d.P, d.Q):
        assert np.abs(X - X.T).max() <= 1e-9 * np.abs(X).max()
        assert np.linalg.eigvalsh(0.5 * (X + X.T)).min() > -1e-8 * np.abs(X).max()
    K = np.linalg.solve(d.B.T @ d.P @ d.B + d.R2, d.B.T @ d.P @ d.A)          # (10)
    L = d.A @ d.Q @ d.C.T @ np.linalg.inv(d.C @ d.Q @ d.C.T + d.V2)            # (8)
    np.testing.assert_allclose(d.K, K, rtol=1e-9, atol=1e-12 * np.abs(K).max())
    np.testing.assert_allclose(d.L, L, rtol=1e-9, atol=1e-12 * np.abs(L).max())
    # stabilizing solutions
    assert np.abs(np.linalg.eigvals(d.A - d.B @ d.K)).max() < 1
    assert np.abs(np.linalg.eigvals(d.A - d.L @ d.C)).max() < 1
    # controller (6)-(7): x_hat+ = (A - BK - LC) x_hat + L y, u = -K x_hat
    np.testing.assert_allclose(d.Ac, A - B @ K - L @ C, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(d.Bc, L, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(d.Cc, -K, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("ts", [0.05, 0.25, 5.0])
@pytest.mark.parametrize("alpha", [1.0, 1.2])
def test_lqg_im_gains_solve_equations_18_to_23(ts, alpha):
    A, B, D1, C = zoh_model(ts, alpha)
    omega = alpha * WP
    A_im, B_im, C_im, A_aug, B_aug, C_aug = augmented(A, B, C, omega, ts)
    d = design_for_paper_plant(WN, ZETA, ts, internal_model=True, model_frequency_factor=alpha)
    assert d.internal_model
    np.testing.assert_allclose(d.A, A_aug, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(d.B, B_aug, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(d.C, C_aug)
    np.testing.assert_allclose(d.R1, block_diag(C.T @ C, np.zeros((2, 2))))
    np.testing.assert_allclose(d.V1, block_diag(D1 @ D1.T, np.eye(2)), rtol=1e-10, atol=1e-14)
    rP, rQ = riccati_residuals(d.A, d.B, d.C, d.P, d.Q, d.R1, d.R2, d.V1, d.V2)
    assert rP < 1e-8 and rQ < 1e-8, (rP, rQ)
    K = np.linalg.solve(B_aug.T @ d.P @ B_aug + d.R2, B_aug.T @ d.P @ A_aug)    # (20)
    L = A_aug @ d.Q @ C_aug.T @ np.linalg.inv(C_aug @ d.Q @ C_aug.T + d.V2)     # (18)
    np.testing.assert_allclose(d.K, K, rtol=1e-8, atol=1e-11 * np.abs(K).max())
    np.testing.assert_allclose(d.L, L, rtol=1e-8, atol=1e-11 * np.abs(L).max())
    assert np.abs(np.linalg.eigvals(A_aug - B_aug @ d.K)).max() < 1
    assert np.abs(np.linalg.eigvals(A_aug - d.L @ C_aug)).max() < 1
    # (22)-(23), order n + 2 n_im = 8
    Ac = np.block([[A_aug - B_aug @ K - L @ C_aug, np.zeros((6, 2))], [-B_im @ K, A_im]])
    Bc = np.vstack([L, np.zeros((2, 1))])
    Cc = np.hstack([np.zeros((1, 6)), C_im])
    assert d.Ac.shape == (8, 8)
    np.testing.assert_allclose(d.Ac, Ac, rtol=1e-7, atol=1e-8 * np.abs(Ac).max())
    np.testing.assert_allclose(d.Bc, Bc, rtol=1e-8, atol=1e-11 * np.abs(Bc).max())
    np.testing.assert_array_equal(d.Cc, Cc)


@pytest.mark.parametrize("ts", [0.05, 0.25, 5.0, 1.3])
def test_internal_model_matrices_13_15(ts):
    for omega in (WP, 0.7 * WP, 3.1):
        A_im, B_im, C_im = internal_model_matrices(omega, ts)
        ev = np.sort_complex(np.linalg.eigvals(A_im))
        expected = np.sort_complex(np.array([np.exp(1j * omega * ts), np.exp(-1j * omega * ts)]))
        np.testing.assert_allclose(ev, expected, rtol=0, atol=1e-7)   # double eig if wT ~ k pi
        # ZOH of the harmonic oscillator x1' = x2, x2' = -omega^2 x1 + u, output x1
        Ac = np.array([[0.0, 1.0], [-omega ** 2, 0.0]])
        Ad, Bd, Cd, _, _ = cont2discrete((Ac, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]),
                                          np.zeros((1, 1))), ts, method="zoh")
        np.testing.assert_allclose(A_im, Ad, rtol=0, atol=1e-12 * max(1.0, omega))
        np.testing.assert_allclose(B_im, Bd, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(C_im, Cd)


def closed_loop(ts, d):
    """[x; xi]_{k+1} from the SciPy ZOH plant and the controller (u_k = Cc xi_k)."""
    A, B, _, C = zoh_model(ts, 1.0)
    return np.block([[A, B @ d.Cc], [d.Bc @ C, d.Ac]])


@pytest.mark.parametrize("ts,im", CASES)
def test_closed_loop_stable_at_alpha_1(ts, im):
    d = design_for_paper_plant(WN, ZETA, ts, internal_model=im)
    rho = np.abs(np.linalg.eigvals(closed_loop(ts, d))).max()
    assert rho < 1.0
    # linear_loop's closed-loop matrix is the same system
    assert linear_loop.spectral_radius(SampledPlant(paper_plant(), ts), d) == pytest.approx(
        rho, abs=1e-9)


def test_controller_timing_and_recursion():
    """make_step(y_k) returns u_{k+1} = Cc xi_{k+1}, xi_{k+1} = Ac xi_k + Bc y_k, xi_0 = 0."""
    d = design_for_paper_plant(WN, ZETA, 0.25, internal_model=True)
    ctl = LQGController(d)
    rng = np.random.default_rng(0)
    ys = rng.standard_normal(30)
    xi = np.zeros(d.Ac.shape[0])
    for y in ys:
        xi = d.Ac @ xi + d.Bc[:, 0] * y
        u = ctl.make_step(np.array([y]))
        assert u.shape == (1,)
        assert u[0] == pytest.approx((d.Cc @ xi)[0], rel=1e-12, abs=1e-12)
    ctl.reset()
    np.testing.assert_array_equal(ctl.xi, 0.0)


def test_controller_nonfinite_measurement_does_not_propagate():
    """A non-finite y_k is replaced by C x_hat_k: zero innovation, so the observer (6) takes
    the step without its measurement correction, x_hat_{k+1} = (A - B K) x_hat_k, from the
    design's own A, B, K."""
    d = design_for_paper_plant(WN, ZETA, 0.25, internal_model=False)
    ctl = LQGController(d)
    for y in (0.1, 0.2, float("nan"), float("inf"), 0.3):
        xi = ctl.xi.copy()
        u = ctl.make_step(np.array([y]))
        assert np.all(np.isfinite(u))
        if not np.isfinite(y):
            expected = (d.A - d.B @ d.K) @ xi
            assert np.abs(expected).max() > 1.0                   # the step is not trivial
            np.testing.assert_allclose(ctl.xi, expected, rtol=0,
                                       atol=1e-12 * np.abs(expected).max())
            np.testing.assert_allclose(u, -d.K @ expected, rtol=0,
                                       atol=1e-12 * np.abs(expected).max())
    assert np.all(np.isfinite(ctl.xi))
    assert ctl.nonfinite_measurements == 2


def test_internal_model_improves_rms_at_alpha_1():
    """Paper, Sec. V-A: with the exact model, the internal model improves rejection at
    T_s = 0.05 and 0.25 (engine runs, 400 s, RMS over the last 100 s)."""
    dist = HarmonicDisturbance(1.0, WP, 0.0)
    for ts in (0.05, 0.25):
        plant = SampledPlant(paper_plant(), ts)
        ol = engine.simulate(plant, dist, OpenLoop(), 400.0, 100.0).rms
        r = {}
        for im in (False, True):
            ctl = LQGController(design_for_paper_plant(WN, ZETA, ts, internal_model=im))
            r[im] = engine.simulate(plant, dist, ctl, 400.0, 100.0).rms
        print(f"\nT_s = {ts}: open loop {ol:.4g}, LQG {r[False]:.4g}, LQG+IM {r[True]:.4g}")
        assert r[True] < 0.5 * r[False] < 0.5 * ol


def test_unsolvable_designs_raise_lqg_design_error():
    # unstable mode 2 is uncontrollable: the regulator equation has no stabilizing solution
    A = np.diag([2.0, 0.5])
    with pytest.raises(LQGDesignError):
        design_lqg(A, np.array([[0.0], [1.0]]), np.array([[0.0], [1.0]]), np.array([[1.0, 1.0]]))
    # unstable mode 2 is unobservable: the observer equation has no stabilizing solution
    with pytest.raises(LQGDesignError):
        design_lqg(A, np.array([[1.0], [1.0]]), np.array([[1.0], [1.0]]), np.array([[0.0, 1.0]]))
    # NaN matrices
    with pytest.raises(LQGDesignError):
        design_lqg(np.full((2, 2), np.nan), np.ones((2, 1)), np.ones((2, 1)), np.ones((1, 2)))
    # non-finite plant parameter through the paper-plant path
    for im in (False, True):
        with pytest.raises(LQGDesignError):
            design_for_paper_plant(float("nan"), ZETA, 0.25, internal_model=im)
    # the paper plant with no input (rigid-body mode at z = 1 uncontrollable) / no output
    A, B, D1, C = zoh_model(0.25)
    with pytest.raises(LQGDesignError):
        design_lqg(A, np.zeros_like(B), D1, C)
    with pytest.raises(LQGDesignError):
        design_lqg_internal_model(A, B, D1, np.zeros_like(C), WP, 0.25)


@pytest.mark.parametrize("case", ["im_no_input", "lqg_no_process_noise"])
def test_non_stabilizing_riccati_solution_raises(case):
    """A design without a *stabilizing* Riccati solution is unsolvable and must raise.

    SciPy's solve_discrete_are does not always raise in that case: here it returns finite but
    non-stabilizing solutions (closed-loop eigenvalues on the unit circle; for the first case
    P ~ 1e16 with Riccati residual ~ 1e10), so a finiteness check alone accepts them.
    """
    A, B, D1, C = zoh_model(0.25)
    with pytest.raises(LQGDesignError):
        if case == "im_no_input":
            # plant input zero: the rigid-body mode (z = 1, weighted by R1) is uncontrollable
            d = design_lqg_internal_model(A, np.zeros_like(B), D1, C, WP, 0.25)
        else:
            # V1 = 0: the rigid-body mode is not excited, the observer cannot stabilize it
            d = design_lqg(A, B, np.zeros_like(D1), C)
        # what an accepted design would have to satisfy
        print("\nregulator |eig|max", np.abs(np.linalg.eigvals(d.A - d.B @ d.K)).max(),
              "observer |eig|max", np.abs(np.linalg.eigvals(d.A - d.L @ d.C)).max())


@pytest.mark.parametrize("ts,im,alpha,duration,window", [
    (0.25, True, 1.0, 400.0, 100.0),
    (0.25, False, 0.95, 400.0, 100.0),     # unstable closed loop (model mismatch)
    (0.05, False, 1.2, 100.0, 30.0),       # unstable closed loop at the small T_s
    (5.0, True, 1.0, 400.0, 100.0),
    (0.05, True, 1.0, 200.0, 50.0),        # tiny RMS (~1e-8): absolute floor matters
])
def test_linear_loop_equals_engine(ts, im, alpha, duration, window):
    plant = SampledPlant(paper_plant(), ts)
    dist = HarmonicDisturbance(1.0, WP, 0.0)
    d = design_for_paper_plant(WN, ZETA, ts, internal_model=im, model_frequency_factor=alpha)
    rho = np.abs(np.linalg.eigvals(closed_loop(ts, d))).max()
    if alpha != 1.0:
        assert rho > 1.0            # the case really is unstable
    res = engine.simulate(plant, dist, LQGController(d), duration, window)
    r_lin, rs_lin, t_lin, y_lin = linear_loop.simulate_linear(plant, dist, d, duration, window)
    np.testing.assert_allclose(t_lin, res.t_fine, rtol=0, atol=1e-9)
    floor = 1e-12 * np.abs(res.y_fine).max()
    assert abs(r_lin - res.rms) <= 1e-9 * res.rms + floor, (r_lin, res.rms)
    assert abs(rs_lin - res.rms_sampled) <= 1e-9 * res.rms_sampled + floor
    np.testing.assert_allclose(y_lin, res.y_fine[:, 0], rtol=1e-8,
                               atol=1e-10 * np.abs(res.y_fine).max())


def _lqg_im(**params):
    from pcac_ros.core.lqg import from_params
    from pcac_ros.core.scenario import validate
    full = validate({"controller": "lqg", "internal_model": True, **params})
    return full, from_params(full).design


@pytest.mark.parametrize("ts", [0.05, 0.25])
def test_internal_model_frequency_is_honoured_for_the_paper_plant(ts):
    # scenario.py: the internal model is designed for alpha * internal_model_frequency; for the
    # paper plant the default is w_p. Before, the paper plant ignored the parameter.
    alpha = 0.9
    _, default = _lqg_im(sample_interval=ts, model_frequency_factor=alpha)
    _, explicit = _lqg_im(sample_interval=ts, model_frequency_factor=alpha,
                          internal_model_frequency=WP)
    for name in ("Ac", "Bc", "Cc", "K", "L"):
        np.testing.assert_array_equal(getattr(explicit, name), getattr(default, name))
    for f in (0.8 * WP, 1.1 * WP):
        _, d = _lqg_im(sample_interval=ts, model_frequency_factor=alpha,
                       internal_model_frequency=f)
        # the augmented model (16) carries (13) at alpha * f, typed in from the paper, and the
        # internal model's eigenvalues are exp(+-i alpha f T_s)
        A, B, _, C = zoh_model(ts, alpha)
        _, _, _, A_aug, B_aug, _ = augmented(A, B, C, alpha * f, ts)
        np.testing.assert_allclose(d.A, A_aug, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(d.B, B_aug, rtol=1e-9, atol=1e-12)
        eig = np.sort_complex(np.linalg.eigvals(d.A[4:, 4:]))
        np.testing.assert_allclose(eig, np.sort_complex(np.exp([-1j * alpha * f * ts,
                                                                 1j * alpha * f * ts])),
                                   rtol=0, atol=1e-12)
        assert not np.allclose(d.Ac, default.Ac)


@pytest.mark.parametrize("ts", [0.05, 0.25])
def test_internal_model_at_the_disturbance_frequency_rejects_it(ts):
    # a disturbance at 1.1 w_p: the internal model at 1.1 w_p leaves a fraction of the residual
    # of the one at w_p (T_s = 0.05: 6.1e-3 vs 7.1e-2; T_s = 0.25: 1.05e-2 vs 7.6e-2)
    rms = {}
    for f in (WP, 1.1 * WP):
        params, d = _lqg_im(sample_interval=ts, frequency=1.1 * WP, internal_model_frequency=f)
        plant = engine.build_plant(params)
        assert np.abs(np.linalg.eigvals(closed_loop(ts, d))).max() < 1.0
        rms[f] = linear_loop.simulate_linear(plant, engine.build_disturbance(params), d,
                                             params["duration"], params["score_window"])[0]
    assert rms[1.1 * WP] < rms[WP] / 5, rms


@pytest.mark.parametrize("params,name,value", [
    ({"extra_amplitudes": [0.5], "extra_frequencies": [3.0]}, "extra_amplitudes", [0.5]),
    ({"change_time": 100.0, "change_frequency": 5.0}, "change_frequency", 5.0),
    ({"change_time": 100.0, "change_amplitude": 2.0}, "change_amplitude", 2.0),
    ({"channel_gains": [2.0]}, "channel_gains", [2.0]),
    ({"channel_phases": [0.3]}, "channel_phases", [0.3]),
    ({"plant_model": "state_space", "state_dim": 2, "output_count": 2, "frequency": 1.0,
      "plant_A": [0, 1, -1, -0.1], "plant_B": [0, 1], "plant_C": [1, 0, 0, 1]},
     "output_count", 2),
])
def test_linear_loop_refuses_what_it_does_not_simulate(params, name, value):
    from types import SimpleNamespace

    from pcac_ros.core.scenario import validate
    full = validate({"controller": "open_loop", "duration": 200.0, **params})
    plant = engine.build_plant(full)
    dist = engine.build_disturbance(full)
    z = np.zeros((1, 1))
    with pytest.raises(linear_loop.UnsupportedLoopError) as info:
        linear_loop.simulate_linear(plant, dist, SimpleNamespace(Ac=z, Bc=z, Cc=z), 200.0, 50.0)
    assert isinstance(info.value, ValueError)
    assert (info.value.parameter, info.value.value) == (name, value)
    assert f"'{name}' = {value!r}" in str(info.value)


def test_linear_loop_accepts_a_change_after_the_run():
    # a change scheduled after the last fine point is not in the run: the same numbers
    plant = SampledPlant(paper_plant(), 0.25)
    d = design_for_paper_plant(WN, ZETA, 0.25, internal_model=True)
    plain = linear_loop.simulate_linear(plant, HarmonicDisturbance(1.0, WP), d, 50.0, 20.0)
    later = linear_loop.simulate_linear(
        plant, HarmonicDisturbance(1.0, WP, change_time=50.001, change_frequency=3.0), d,
        50.0, 20.0)
    assert plain[:2] == later[:2]
    with pytest.raises(linear_loop.UnsupportedLoopError):
        linear_loop.simulate_linear(
            plant, HarmonicDisturbance(1.0, WP, change_time=50.0, change_frequency=3.0), d,
            50.0, 20.0)
