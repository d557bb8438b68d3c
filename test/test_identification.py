"""The identification diagnostic (``pcac-ros reproduce identification``): the window rule, the
step responses against independent constructions, the mechanism's sign on short runs, and the
CSV round trip the summary is judged from.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import ss2tf
from scipy.stats import f as f_dist

from pcac_ros.core import engine
from pcac_ros.core.scenario import validate
from pcac_ros.offline.identification import (
    WINDOW_SECONDS,
    identification_point,
    mechanism,
    model_step_response,
    plant_step_response,
    window_model_order,
)
from pcac_ros.offline.reproduce import (
    IDENT_COLUMNS,
    Grids,
    identification_points,
    read_csv,
    reproduce,
)
from pcac_ros.offline.reproduce.figures import identification_rows


def test_window_model_order():
    assert WINDOW_SECONDS == 0.32
    # 0.32 / 0.01 is 32 in floating point within 1e-9: not rounded up to 33
    assert [window_model_order(ts) for ts in (0.01, 0.01173, 0.01375, 0.01613, 0.02, 0.25, 5.0)] \
        == [32, 28, 24, 20, 20, 20, 20]
    assert window_model_order(0.02, base=10) == 16
    assert window_model_order(0.01, window=0.4) == 40
    for ts in np.geomspace(0.005, 5, 30):
        n = window_model_order(ts)
        assert n >= 20 and n * ts >= WINDOW_SECONDS - 1e-9
        assert n == 20 or (n - 1) * ts < WINDOW_SECONDS


@pytest.mark.parametrize("ts", [0.01, 0.25])
def test_step_responses_against_independent_constructions(ts):
    params = validate({"sample_interval": ts})
    ell = params["horizon"]
    s = plant_step_response(params, ell)
    # the ZOH recursion itself, u = 1 from k = 0
    Ad, Bd, _, C = engine.build_plant(params).plant.discretize(ts)
    x, direct = np.zeros(4), []
    for _ in range(ell + 1):
        direct.append(float((C @ x)[0]))
        x = Ad @ x + Bd[:, 0]
    assert s.shape == (ell + 1,) and s[0] == 0.0
    np.testing.assert_allclose(s, direct, rtol=1e-9, atol=1e-14)
    assert s[-1] > 0        # the plant moves with u over the horizon (double integrator)
    # the true plant as an ARX model (transfer function of the sampled plant, n = 4) through
    # the realization the diagnostic uses for PCAC's model
    num, den = ss2tf(Ad, Bd, C, np.zeros((1, 1)))
    F = den[1:].reshape(4, 1, 1)
    G = num[0, 1:].reshape(4, 1, 1)
    np.testing.assert_allclose(model_step_response(F, G, ell), s, rtol=1e-6,
                               atol=1e-9 * np.max(np.abs(s)))


@pytest.fixture(scope="module")
def short_runs():
    """T_s = 0.01 with the paper's n_hat for 25 s (the drift has begun) and T_s = 0.25 for
    100 s, five snapshots each."""
    return {ts: identification_point({"params": {"sample_interval": ts, "duration": dur,
                                                 "score_window": dur}, "snapshots": 5})
            for ts, dur in ((0.01, 25.0), (0.25, 100.0))}


def test_recorded_series(short_runs):
    p = short_runs[0.25]
    K = 400
    for key in ("t", "y", "u", "lam", "g", "z"):
        assert p[key].shape == (K,), key
    # VRF: lambda = 1 and g = 0 until tau_d + 1 = 201 residuals exist; then the recorded g and
    # lambda are (34)-(35) of the recorded residuals z, evaluated here from the raw windows
    assert np.all(p["lam"][:200] == 1.0) and np.all(p["g"][:200] == 0.0)
    tau_n, tau_d, eta, alpha = 40, 200, 0.1, 0.001          # the paper's, the defaults
    a = (tau_n + tau_d - 2) * (tau_d - 1) / ((tau_d - 4) * (tau_d - 1))
    b = 4 + (tau_n + 2) / (a - 1)
    c = tau_n * (b - 2) / (b * (tau_d - 2))
    sqrt_f = math.sqrt(f_dist.ppf(1 - alpha, tau_n, b))
    for k in range(tau_d, K):
        ratio = np.var(p["z"][k - tau_n:k + 1], ddof=1) / np.var(p["z"][k - tau_d:k + 1], ddof=1)
        g = math.sqrt(tau_n / tau_d * ratio / c) - sqrt_f
        assert p["g"][k] == pytest.approx(g, rel=1e-9, abs=1e-12)
        assert p["lam"][k] == pytest.approx(1.0 / (1.0 + eta * g) if g > 0 else 1.0, rel=1e-12)
    assert [s["step"] for s in p["snapshots"]] == [79, 159, 239, 319, 399]
    assert all(s["model_step"].shape == (p["horizon"] + 1,) for s in p["snapshots"])
    # the run is the first 100 s of the closed loop of engine.run_scenario, sample for sample
    res = engine.run_scenario(validate({"sample_interval": 0.25, "duration": 100.0,
                                        "score_window": 100.0}))
    assert np.array_equal(res.y[:, 0], p["y"]) and np.array_equal(res.u_applied[:, 0], p["u"])


def test_mechanism_sign_on_short_runs(short_runs):
    """The reported mechanism: at T_s = 0.01 with n_hat = 20 the identified model's step
    response at the horizon end has the wrong sign and u is held at its bound; at T_s = 0.25 the
    sign is right and u is not held."""
    small, big = mechanism(short_runs[0.01]), mechanism(short_runs[0.25])
    assert small["true_end"] > 0 and big["true_end"] > 0
    assert short_runs[0.01]["snapshots"][-1]["model_step"][-1] < 0
    assert small["end_negative"] >= 1 and small["sum_negative"] >= 1
    # held: the run ends in a stretch of at least 2 s (200 steps) at |u| = u_max, and most of
    # the run is at the bound (here from 21.27 s on, 73 % of the steps)
    assert np.isfinite(small["t_bound_from"]) and small["t_bound_from"] <= 23.0
    assert small["bound_share"] > 0.5 and big["bound_share"] < 0.05
    assert short_runs[0.25]["snapshots"][-1]["model_step"][-1] > 0
    assert big["end_negative"] == 0 and not np.isfinite(big["t_bound_from"])


def test_csv_round_trip(short_runs, tmp_path):
    from pcac_ros.offline.reproduce import write_csv
    points = {(ts, "paper"): p for ts, p in short_runs.items()}
    rows = identification_rows(points)
    write_csv(tmp_path / "identification.csv", IDENT_COLUMNS, rows)
    back = identification_points(read_csv(tmp_path / "identification.csv"))
    assert set(back) == set(points)
    for k, p in points.items():
        assert mechanism(back[k]) == mechanism(p)
        np.testing.assert_array_equal(back[k]["true_step"], p["true_step"])


def test_reproduce_identification(tmp_path):
    grids = Grids(fig3_alphas=(1.0,), name="tiny",
                  identification=((0.01, "paper", 12.0), (0.01, "window", 12.0),
                                  (0.25, "paper", 60.0)))
    data = reproduce(["identification"], tmp_path, grids, workers=2, progress=False)
    names = {f.name for f in data["files"]}
    assert {"identification.png", "identification.csv", "summary.md"} <= names
    assert (tmp_path / "identification.png").read_bytes()[:4] == b"\x89PNG"
    rows = read_csv(tmp_path / "identification.csv")
    assert list(rows[0]) == IDENT_COLUMNS
    cases = {(r["sample_interval"], r["n_hat_rule"], r["model_order"]) for r in rows}
    assert cases == {(0.01, "paper", 20.0), (0.01, "window", 32.0), (0.25, "paper", 20.0)}
    kinds = {r["kind"] for r in rows}
    assert kinds == {"u_max", "horizon", "true_step", "model_step", "y", "u", "lambda", "g",
                     "z"}
    text = (tmp_path / "summary.md").read_text()
    assert "## Claim 4 below T_s = 0.016: the mechanism" in text
    assert "| 0.01 | 32 (window, 0.32 s) |" in text
