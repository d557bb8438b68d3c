"""Your own plant: state-space and transfer-function plants, sensor noise, harmonics and a
scheduled change of the disturbance, MIMO, checked against SciPy and closed forms."""
import math

import numpy as np
import pytest
from scipy.signal import cont2discrete, tf2ss

from pcac_ros.core import engine
from pcac_ros.core.disturbance import HarmonicDisturbance, disturbance_from_params
from pcac_ros.core.metrics import rms
from pcac_ros.core.noise import SensorNoise
from pcac_ros.core.plant import ContinuousPlant, paper_plant, plant_from_params
from pcac_ros.core.registry import build_controller
from pcac_ros.core.scenario import ScenarioError, validate

WN, ZETA = 2 * math.pi, 0.01
WP = WN * math.sqrt(1 - 2 * ZETA ** 2)
NUM = [WN ** 2]
DEN = [1.0, 2 * ZETA * WN, WN ** 2, 0.0, 0.0]
PAPER = paper_plant(WN, ZETA)


def state_space_params(plant: ContinuousPlant, **extra) -> dict:
    n, m, p, lw = plant.n, plant.m, plant.p, plant.lw
    return dict(plant_model="state_space", state_dim=n, input_count=m, output_count=p,
                disturbance_count=lw, plant_A=plant.A.ravel().tolist(),
                plant_B=plant.B.ravel().tolist(), plant_C=plant.C.ravel().tolist(),
                plant_D1=plant.D1.ravel().tolist(), frequency=WP, **extra)


def two_mode_plant() -> ContinuousPlant:
    """Two unit masses on springs, coupled; force inputs, position outputs (docs/plants.md)."""
    k, kc = WN ** 2, ((3 * math.pi) ** 2 - WN ** 2) / 2
    K = np.array([[k + kc, -kc], [-kc, k + kc]])
    Cd = 0.02 / WN * K
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-K, -Cd]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    C = np.hstack([np.eye(2), np.zeros((2, 2))])
    return ContinuousPlant(A=A, B=B, D1=B.copy(), C=C)


def run(params: dict):
    p = validate(params)
    return engine.run_scenario(p), p


# --- plants ------------------------------------------------------------------------------------
def test_transfer_function_is_its_tf2ss_state_space_form_in_open_loop():
    """The transfer-function plant equals SciPy's realization given as a state-space plant, to
    round-off, and the paper plant's output (another realization) to 1e-9 relative."""
    A, B, C, D = tf2ss(NUM, DEN)
    assert np.all(D == 0)
    common = dict(controller="open_loop", sample_interval=0.25, duration=60.0, score_window=20.0)
    tf, _ = run(dict(common, plant_model="transfer_function", plant_num=NUM, plant_den=DEN,
                     frequency=WP))
    ss, _ = run(dict(common, **state_space_params(ContinuousPlant(A=A, B=B, D1=B, C=C))))
    paper, _ = run(dict(common))
    np.testing.assert_allclose(tf.y_fine, ss.y_fine, rtol=0, atol=1e-12 * np.abs(ss.y_fine).max())
    np.testing.assert_allclose(tf.y_fine, paper.y_fine, rtol=0,
                               atol=1e-9 * np.abs(paper.y_fine).max())


def test_state_space_paper_plant_is_bit_identical_to_the_preset():
    common = dict(controller="lqg", internal_model=True, sample_interval=0.25, duration=50.0,
                  score_window=10.0)
    ss, _ = run(dict(common, internal_model_frequency=WP, **state_space_params(PAPER)))
    preset, _ = run(common)
    assert ss.rms == preset.rms
    np.testing.assert_array_equal(ss.u_command, preset.u_command)


@pytest.mark.parametrize("ts", [0.05, 0.25, 1.3])
def test_mimo_zoh_discretization_equals_scipy_cont2discrete(ts):
    plant = two_mode_plant()
    D1 = np.array([[0.0, 0.2], [0.1, 0.0], [1.0, 0.5], [0.3, 1.0]])
    plant = ContinuousPlant(A=plant.A, B=plant.B, D1=D1, C=plant.C)
    Ad, Bd, D1d, Cd = plant.discretize(ts)
    ref = cont2discrete((plant.A, np.hstack([plant.B, D1]), plant.C, np.zeros((2, 4))), ts,
                        method="zoh")
    np.testing.assert_allclose(Ad, ref[0], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(np.hstack([Bd, D1d]), ref[1], rtol=1e-12, atol=1e-13)
    np.testing.assert_array_equal(Cd, plant.C)


def test_mimo_rms_is_rms_of_the_euclidean_norm():
    rng = np.random.default_rng(3)
    y = rng.standard_normal((500, 2))
    assert rms(y) == pytest.approx(math.sqrt(np.mean(y[:, 0] ** 2 + y[:, 1] ** 2)), rel=1e-14)
    assert rms(y[:, :1]) == rms(y[:, 0])             # p = 1: today's score, bit for bit


def test_mimo_lqg_with_internal_model_rejects_the_harmonic():
    """LQG + internal model (one internal model per input) on the two-mode plant: stable and
    far below open loop; PCAC with p = m = 2 runs and suppresses too."""
    params = dict(state_space_params(two_mode_plant()), sample_interval=0.25, duration=200.0,
                  score_window=50.0, channel_gains=[1.0, 0.5], channel_phases=[0.0, 0.0],
                  internal_model_frequency=WP)
    open_loop, _ = run(dict(params, controller="open_loop"))
    lqg_im, p = run(dict(params, controller="lqg", internal_model=True))
    from pcac_ros.core.linear_loop import spectral_radius
    rho = spectral_radius(engine.build_plant(p), build_controller(p).design)
    assert rho < 1.0
    assert lqg_im.rms < 0.01 * open_loop.rms
    assert lqg_im.u_command.shape == (800, 2)
    # PCAC identifies the 2x2 plant from nothing (theta_0) and suppresses to 0.27 % here
    pcac, p = run(dict(params, controller="pcac"))
    assert pcac.u_command.shape == (800, 2)
    assert np.all(np.abs(pcac.u_command).max(axis=0) > 0.1)     # both inputs act
    assert pcac.rms < 0.01 * open_loop.rms


# --- disturbance -------------------------------------------------------------------------------
def test_extra_harmonics_add_to_the_first():
    d = HarmonicDisturbance(1.5, 2.0, 0.3, extra=((0.5, 7.0, -1.0), (0.25, 0.0, 0.2)))
    t = np.linspace(0, 10, 1001)
    expected = 1.5 * np.sin(2 * t + 0.3) + 0.5 * np.sin(7 * t - 1) + 0.25 * np.sin(0.2)
    np.testing.assert_allclose(d(t), expected, rtol=0, atol=1e-14)


def test_scheduled_change_is_phase_continuous():
    d = HarmonicDisturbance(1.0, 3.0, 0.4, change_time=5.0, change_amplitude=2.0,
                            change_frequency=1.0)
    t = np.linspace(0, 10, 2001)
    before = np.sin(3 * t + 0.4)
    after = 2.0 * np.sin(3 * 5.0 + 1.0 * (t - 5.0) + 0.4)
    np.testing.assert_allclose(d(t), np.where(t >= 5.0, after, before), rtol=0, atol=1e-14)
    # the phase (argument) is continuous: the unit-amplitude signal has no jump at t = 5
    unit = HarmonicDisturbance(1.0, 3.0, 0.4, change_time=5.0, change_frequency=1.0)
    eps = 1e-7
    assert abs(unit(5.0 + eps) - unit(5.0 - eps)) < 1e-6


def test_channels_scale_and_shift_the_signal():
    params = validate(dict(state_space_params(two_mode_plant()), channel_gains=[1.0, 0.5],
                           channel_phases=[0.0, 0.7], extra_amplitudes=[0.1],
                           extra_frequencies=[2.0]))
    d = disturbance_from_params(params, channels=2)
    t = np.linspace(0, 3, 301)
    w = d(t)
    assert w.shape == (301, 2)
    np.testing.assert_allclose(w[:, 0], np.sin(WP * t) + 0.1 * np.sin(2 * t), atol=1e-14)
    np.testing.assert_allclose(w[:, 1], 0.5 * (np.sin(WP * t + 0.7) + 0.1 * np.sin(2 * t + 0.7)),
                               atol=1e-14)


def test_default_disturbance_is_the_paper_sine_bit_for_bit():
    params = validate({})
    t = np.arange(1000) * 0.005
    np.testing.assert_array_equal(disturbance_from_params(params)(t), np.sin(params["frequency"] * t))


# --- sensor noise ------------------------------------------------------------------------------
def test_noise_statistics_of_the_measured_samples():
    std = 0.02
    r, _ = run(dict(controller="open_loop", sample_interval=0.05, duration=400.0,
                    sensor_noise_std=std, noise_seed=7))
    v = (r.y_measured - r.y)[:, 0]
    assert v.size == 8000
    # mean within 4 standard errors, std within 4 standard errors of the sample std
    assert abs(v.mean()) < 4 * std / math.sqrt(v.size)
    assert abs(v.std(ddof=1) - std) < 4 * std / math.sqrt(2 * (v.size - 1))
    # the score stays on the true output
    clean, _ = run(dict(controller="open_loop", sample_interval=0.05, duration=400.0))
    assert r.rms == clean.rms and r.rms_sampled == clean.rms_sampled


def test_same_seed_same_run_other_seed_other_run():
    base = dict(controller="pcac", sample_interval=0.25, duration=60.0, score_window=20.0,
                sensor_noise_std=1e-3)
    a, _ = run(dict(base, noise_seed=1))
    b, _ = run(dict(base, noise_seed=1))
    c, _ = run(dict(base, noise_seed=2))
    np.testing.assert_array_equal(a.u_command, b.u_command)
    assert a.rms == b.rms
    assert not np.array_equal(a.u_command, c.u_command)


def test_noise_per_output():
    n = SensorNoise([0.0, 0.5], seed=4, steps=4000, outputs=2)
    assert np.all(n.values[:, 0] == 0.0)
    assert n.values[:, 1].std() == pytest.approx(0.5, rel=0.05)
    assert not SensorNoise([0.0], 1, 10, 1).enabled


def test_zero_noise_changes_nothing():
    a, _ = run(dict(controller="pcac", sample_interval=0.25, duration=40.0, score_window=10.0))
    b, _ = run(dict(controller="pcac", sample_interval=0.25, duration=40.0, score_window=10.0,
                    noise_seed=99))
    np.testing.assert_array_equal(a.u_command, b.u_command)
    assert a.y_measured is a.y


# --- forgetting variants -----------------------------------------------------------------------
def _weighted_batch_theta(y, u, n, lam, p0, theta0):
    """argmin of (25) with a constant lambda: sum_i lam^(K-1-i) (y_i - phi_i theta)^2 +
    lam^K / p0 |theta - theta0|^2, by lstsq (p = m = 1; phi_i from the run's y and applied u)."""
    K = y.shape[0]
    ypad, upad = np.r_[np.zeros(n), y[:, 0]], np.r_[np.zeros(n), u[:, 0]]
    R = np.array([np.r_[-ypad[k:k + n][::-1], upad[k:k + n][::-1]] for k in range(K)])
    w = lam ** np.arange(K - 1, -1, -1.0)
    prior = math.sqrt(lam ** K / p0)
    Ra = np.vstack([R * np.sqrt(w)[:, None], prior * np.eye(2 * n)])
    Ya = np.r_[y[:, 0] * np.sqrt(w), prior * np.full(2 * n, theta0)]
    return np.linalg.lstsq(Ra, Ya, rcond=None)[0]


@pytest.mark.parametrize("forgetting, lam", [("constant", 0.95), ("none", 1.0)])
def test_forgetting_none_and_constant(forgetting, lam):
    """The scenario's forgetting reaches the run's RLS: after 120 closed-loop steps theta is the
    minimizer of (25) with that lambda (weighted batch least squares of the run's own data),
    and not the one of the other lambda."""
    p = validate(dict(controller="pcac", sample_interval=0.25, duration=30.0, score_window=10.0,
                      forgetting=forgetting, forgetting_factor=lam))
    c = build_controller(p)
    res = engine.simulate(engine.build_plant(p), engine.build_disturbance(p), c, 30.0, 10.0)
    assert (c.rls.forgetting is None) == (forgetting == "none")
    th = _weighted_batch_theta(res.y, res.u_applied, c.n, lam, p["p0"], p["theta0"])
    np.testing.assert_allclose(c.rls.theta, th, rtol=0, atol=1e-10 * np.abs(th).max())
    other = _weighted_batch_theta(res.y, res.u_applied, c.n, 1.95 - lam, p["p0"], p["theta0"])
    assert np.abs(c.rls.theta - other).max() > 1e-3 * np.abs(th).max()


# --- bad input ---------------------------------------------------------------------------------
def ss(**over):
    p = state_space_params(PAPER)
    p.update(over)
    return p


@pytest.mark.parametrize("params, needles", [
    (ss(plant_A=[0.0] * 15), ["plant_A", "15", "16", "state_dim * state_dim"]),
    (ss(plant_B=[1.0, 2.0]), ["plant_B", "2", "expected 4"]),
    (ss(plant_C=[]), ["plant_C", "0", "expected 4"]),
    (ss(plant_D1=[1.0] * 3), ["plant_D1", "3", "expected 4"]),
    (ss(state_dim=0, plant_A=[], plant_B=[], plant_C=[], plant_D1=[]), ["state_dim", ">= 1"]),
    (ss(plant_A=[float("nan")] + [0.0] * 15), ["plant_A", "nan", "finite"]),
    (ss(plant_B=[0.0, 0.0, 0.0, float("inf")]), ["plant_B", "inf"]),
    (ss(plant_A="1 2 3"), ["plant_A", "list of numbers"]),
    (ss(disturbance_count=2, plant_D1=[]), ["plant_D1", "disturbance_count = 2",
                                            "input_count = 1"]),
    (ss(input_count=0), ["input_count", ">= 1"]),
    (ss(output_count=2, plant_C=[1.0, 0.0, 0.0, 0.0]), ["plant_C", "expected 8"]),
    (dict(plant_model="transfer_function", plant_num=[1.0, 0.0], plant_den=[1.0, 2.0],
          frequency=1.0), ["strictly proper", "plant_num", "plant_den"]),
    (dict(plant_model="transfer_function", plant_num=[1.0, 2.0, 3.0], plant_den=[1.0, 2.0],
          frequency=1.0), ["strictly proper"]),
    (dict(plant_model="transfer_function", plant_num=[1.0], plant_den=[], frequency=1.0),
     ["plant_den", "non-zero"]),
    (dict(plant_model="transfer_function", plant_num=[0.0], plant_den=[1.0, 1.0],
          frequency=1.0), ["plant_num", "non-zero"]),
    (dict(plant_model="transfer_function", plant_num=[1.0], plant_den=[1.0, float("nan")],
          frequency=1.0), ["plant_den", "nan"]),
    (dict(plant_model="transfer_function", plant_num=NUM, plant_den=DEN),
     ["frequency", "required"]),
    (dict(plant_model="transfer_function", plant_num=NUM, plant_den=DEN, frequency=WP,
          controller="lqg", internal_model=True), ["internal_model_frequency", "required"]),
    (dict(plant_model="lumped"), ["plant_model", "lumped", "paper"]),
    (dict(sensor_noise_std=-0.1), ["sensor_noise_std", "-0.1", ">= 0"]),
    (dict(sensor_noise_std=[0.1, 0.2]), ["sensor_noise_std", "2 entries", "1 or output_count"]),
    (dict(sensor_noise_std=float("nan")), ["sensor_noise_std", "nan"]),
    (dict(noise_seed=-1), ["noise_seed", ">= 0"]),
    (dict(noise_seed=1.5), ["noise_seed", "int"]),
    (dict(extra_amplitudes=[1.0]), ["extra_frequencies", "0 entries", "expected 1"]),
    (dict(extra_amplitudes=[1.0], extra_frequencies=[1.0], extra_phases=[0.0, 1.0]),
     ["extra_phases", "2 entries"]),
    (dict(extra_amplitudes=[1.0], extra_frequencies=[-1.0]), ["extra_frequencies", ">= 0"]),
    (dict(change_time=-5.0), ["change_time", ">= 0"]),
    (dict(change_frequency=float("inf")), ["change_frequency", "inf"]),
    (dict(channel_gains=[1.0, 2.0]), ["channel_gains", "2 entries", "expected 1"]),
    (dict(forgetting="sometimes"), ["forgetting", "vrf"]),
    (dict(forgetting_factor=0.0), ["forgetting_factor", "0 < value <= 1"]),
    (dict(forgetting_factor=1.5), ["forgetting_factor", "1.5"]),
])
def test_bad_plant_noise_and_disturbance_parameters(params, needles):
    with pytest.raises(ScenarioError) as e:
        validate(params)
    text = str(e.value)
    for needle in needles:
        assert needle in text, f"{needle!r} not in {text!r}"


def test_plant_from_params_shapes():
    p = validate(ss())
    plant = plant_from_params(p)
    np.testing.assert_array_equal(plant.A, PAPER.A)
    np.testing.assert_array_equal(plant.D1, PAPER.B)
    tf = plant_from_params(validate(dict(plant_model="transfer_function", plant_num=NUM,
                                         plant_den=DEN, frequency=WP)))
    assert (tf.n, tf.m, tf.p, tf.lw) == (4, 1, 1, 1)
