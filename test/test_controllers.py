"""What every controller kind of the registry shares: the Controller protocol with
``diagnostics()``, and one error type (``ControllerDesignError``) for a design that fails.

The diagnostics are checked against what they count (steps, non-finite inputs, the design's
closed-loop eigenvalues assembled here from SciPy's ZOH model), not against themselves.
"""
import json
import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from pcac_ros.core.controller import Controller, ControllerDesignError, OpenLoop
from pcac_ros.core.lqg import LQGDesignError
from pcac_ros.core.registry import CONTROLLERS, build_controller
from pcac_ros.core.scenario import validate

WN = 2 * math.pi
ZETA = 0.01
WP = WN * math.sqrt(1 - 2 * ZETA ** 2)
IN_PROCESS = [k for k, c in CONTROLLERS.items() if c.in_process]


@pytest.mark.parametrize("kind", IN_PROCESS)
def test_every_kind_is_a_controller_with_json_ready_diagnostics(kind):
    ctl = build_controller(validate({"controller": kind, "model_order": 4, "horizon": 10}))
    assert isinstance(ctl, Controller)
    rng = np.random.default_rng(1)
    for _ in range(5):
        ctl.make_step(rng.standard_normal(ctl.p))
    diag = ctl.diagnostics()
    assert isinstance(diag, dict)
    assert json.loads(json.dumps(diag)) == diag      # plain numbers, strings and dicts


def test_open_loop_has_no_diagnostics():
    assert OpenLoop().diagnostics() == {}


def _zoh_paper(ts):
    A = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -WN ** 2, -2 * ZETA * WN]],
                 dtype=float)
    B = np.array([[0], [0], [0], [WN ** 2]], dtype=float)
    C = np.array([[1, 0, 0, 0]], dtype=float)
    Ad, Bd, Cd, _, _ = cont2discrete((A, B, C, np.zeros((1, 1))), ts, method="zoh")
    return Ad, Bd, Cd


@pytest.mark.parametrize("ts,im", [(0.05, False), (0.25, False), (0.25, True), (5.0, True)])
def test_lqg_diagnostics(ts, im):
    ctl = build_controller(validate({"controller": "lqg", "internal_model": im,
                                     "sample_interval": ts}))
    diag = ctl.diagnostics()
    assert set(diag) == {"nonfinite_measurements", "regulator_spectral_radius",
                         "observer_spectral_radius"}
    # separation principle: with the exact model (alpha = 1) the loop of the plant and the
    # controller has the eigenvalues of A - BK and A - LC; that loop assembled independently
    A, B, C = _zoh_paper(ts)
    d = ctl.design
    loop = np.block([[A, B @ d.Cc], [d.Bc @ C, d.Ac]])
    rho = np.abs(np.linalg.eigvals(loop)).max()
    assert max(diag["regulator_spectral_radius"], diag["observer_spectral_radius"]) == \
        pytest.approx(rho, rel=1e-6)
    assert diag["regulator_spectral_radius"] < 1 and diag["observer_spectral_radius"] < 1
    for y in (0.1, float("nan"), 0.2, float("-inf")):
        ctl.make_step(np.array([y]))
    assert ctl.diagnostics()["nonfinite_measurements"] == 2
    ctl.reset()
    assert ctl.diagnostics()["nonfinite_measurements"] == 0


def test_pcac_diagnostics_count_what_happened():
    ctl = build_controller(validate({"controller": "pcac", "model_order": 4, "horizon": 10,
                                     "forgetting": "constant", "forgetting_factor": 0.97}))
    ys = [0.1, -0.2, float("nan"), 0.05, 0.3, float("inf"), -0.1]
    for y in ys:
        ctl.make_step(np.array([y]))
    diag = ctl.diagnostics()
    assert set(diag) == {"qp_status", "osqp_status", "nonfinite_measurements",
                         "forgetting_factor_final"}
    assert sum(diag["qp_status"].values()) == len(ys)          # one QP per step
    assert sum(diag["osqp_status"].values()) == len(ys)
    assert diag["nonfinite_measurements"] == 2
    assert diag["forgetting_factor_final"] == 0.97             # constant forgetting: lambda
    ctl.reset()
    assert ctl.diagnostics()["qp_status"] == {}


def test_one_error_type_for_a_failed_design():
    assert issubclass(LQGDesignError, ControllerDesignError)
    assert issubclass(ControllerDesignError, ValueError)
    # the internal model at 2 pi / T_s: A_im = I and B_im = 0 (13)-(15), an uncontrollable mode
    # on the unit circle; a caller catches the one base type
    params = validate({"controller": "lqg", "internal_model": True, "sample_interval": 0.25,
                       "internal_model_frequency": 2 * math.pi / 0.25})
    with pytest.raises(ControllerDesignError, match="Riccati"):
        build_controller(params)
