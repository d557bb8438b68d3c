"""Discrete-time LQG (6)-(11) and LQG with an internal model of the disturbance (12)-(23).

Both are designed from a *model* of the plant whose modal frequency is off by the factor
``alpha`` (docs/conventions.md): the model's natural frequency is ``alpha * w_n`` (so its peak-amplification
frequency is ``alpha * w_p``), ``zeta`` unchanged, and the internal model uses
``alpha * internal_model_frequency`` (default ``internal_model_frequency = w_p``: ``alpha * w_p``),
the same rule as for the other plant models.

Riccati equations (9), (11), (19), (21) are solved by :func:`scipy.linalg.solve_discrete_are`;
a design that SciPy cannot solve raises :class:`LQGDesignError` instead of crashing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag, solve_discrete_are

from .controller import ControllerDesignError
from .plant import paper_plant, peak_frequency


class LQGDesignError(ControllerDesignError):
    """The Riccati equations of an LQG design have no stabilizing solution (SciPy failed)."""


@dataclass(frozen=True)
class LQGDesign:
    """A designed LQG controller in state-space form ``xi_{k+1} = Ac xi_k + Bc y_k, u_k = Cc xi_k``.

    Attributes also keep the gains and Riccati solutions so tests can check (8)-(11), (18)-(21).
    """

    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    K: np.ndarray            # regulator gain (10)/(20)
    L: np.ndarray            # Kalman (predictor) gain (8)/(18)
    P: np.ndarray            # regulator Riccati solution (11)/(21)
    Q: np.ndarray            # observer Riccati solution (9)/(19)
    A: np.ndarray            # design matrices (A_aug etc. with the internal model)
    B: np.ndarray
    C: np.ndarray
    R1: np.ndarray
    R2: np.ndarray
    V1: np.ndarray
    V2: np.ndarray
    internal_model: bool


def internal_model_matrices(omega: float, sample_interval: float):
    """``(A_im, B_im, C_im)`` of (13)-(15) for a single harmonic at ``omega`` rad/s."""
    c, s = math.cos(omega * sample_interval), math.sin(omega * sample_interval)
    A_im = np.array([[c, s / omega], [-omega * s, c]])
    B_im = np.array([[-(c - 1.0) / omega ** 2], [s / omega]])
    C_im = np.array([[1.0, 0.0]])
    return A_im, B_im, C_im


def _riccati_pair(A, B, C, R1, R2, V1, V2):
    try:
        P = solve_discrete_are(A, B, R1, R2)          # (11)
        Q = solve_discrete_are(A.T, C.T, V1, V2)      # (9), the dual (observer) equation
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise LQGDesignError(f"Riccati equation not solvable: {exc}") from exc
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Q))):
        raise LQGDesignError("Riccati solution is not finite")
    K = np.linalg.solve(B.T @ P @ B + R2, B.T @ P @ A)             # (10)
    L = A @ Q @ C.T @ np.linalg.inv(C @ Q @ C.T + V2)               # (8)
    # SciPy can return a finite but non-stabilizing solution (e.g. an uncontrollable mode on
    # the unit circle); such a design is not an LQG controller, so it is reported, not used
    rho_reg = float(np.max(np.abs(np.linalg.eigvals(A - B @ K))))
    rho_obs = float(np.max(np.abs(np.linalg.eigvals(A - L @ C))))
    if not (rho_reg < 1.0 and rho_obs < 1.0):
        raise LQGDesignError(f"Riccati solution is not stabilizing: spectral radius of A - BK "
                             f"is {rho_reg:.6g}, of A - LC is {rho_obs:.6g} (both must be < 1)")
    return P, Q, K, L


def design_lqg(A, B, D1, C, *, control_weight=1.0, measurement_noise=1e-8) -> LQGDesign:
    """LQG (6)-(11) for the discrete model ``(A, B, D1, C)``.

    Weights (docs/conventions.md): ``R1 = C^T C``, ``R2 = control_weight``, ``V1 = D1 D1^T``,
    ``V2 = measurement_noise``.
    """
    p, m = C.shape[0], B.shape[1]
    R1 = C.T @ C
    R2 = control_weight * np.eye(m)
    V1 = D1 @ D1.T
    V2 = measurement_noise * np.eye(p)
    P, Q, K, L = _riccati_pair(A, B, C, R1, R2, V1, V2)
    Ac = A - B @ K - L @ C                                          # (6)
    return LQGDesign(Ac=Ac, Bc=L, Cc=-K, K=K, L=L, P=P, Q=Q, A=A, B=B, C=C,
                     R1=R1, R2=R2, V1=V1, V2=V2, internal_model=False)


def design_lqg_internal_model(A, B, D1, C, omega_dis, sample_interval, *, control_weight=1.0,
                              measurement_noise=1e-8, internal_model_noise=1.0) -> LQGDesign:
    """LQG on the plant cascaded with an internal model of the harmonic, (12)-(23).

    The implemented controller (22)-(23) has order ``n + 2 n_im``: the LQG controller of the
    augmented plant (16)-(17) plus the internal model itself. Weights: ``R1 = diag(C^T C, 0)``,
    ``V1 = diag(D1 D1^T, eps_im I)`` (docs/conventions.md).
    """
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    A_im, B_im, C_im = internal_model_matrices(omega_dis, sample_interval)
    if m > 1:
        # one copy of (13)-(15) per input channel (the disturbance is matched or enters
        # through every input)
        eye = np.eye(m)
        A_im, B_im, C_im = np.kron(eye, A_im), np.kron(eye, B_im), np.kron(eye, C_im)
    nim = A_im.shape[0]
    A_aug = np.block([[A, B @ C_im], [np.zeros((nim, n)), A_im]])               # (16)
    B_aug = np.vstack([np.zeros((n, m)), B_im])                                  # (17)
    C_aug = np.hstack([C, np.zeros((p, nim))])
    R1 = block_diag(C.T @ C, np.zeros((nim, nim)))
    R2 = control_weight * np.eye(m)
    V1 = block_diag(D1 @ D1.T, internal_model_noise * np.eye(nim))
    V2 = measurement_noise * np.eye(p)
    P, Q, K, L = _riccati_pair(A_aug, B_aug, C_aug, R1, R2, V1, V2)            # (18)-(21)
    na = n + nim
    Ac = np.block([[A_aug - B_aug @ K - L @ C_aug, np.zeros((na, nim))],
                   [-B_im @ K, A_im]])                                           # (22)
    Bc = np.vstack([L, np.zeros((nim, p))])
    Cc = np.hstack([np.zeros((m, na)), C_im])                                    # (23)
    return LQGDesign(Ac=Ac, Bc=Bc, Cc=Cc, K=K, L=L, P=P, Q=Q, A=A_aug, B=B_aug, C=C_aug,
                     R1=R1, R2=R2, V1=V1, V2=V2, internal_model=True)


def design_for_paper_plant(natural_frequency, damping_ratio, sample_interval, *,
                           internal_model, model_frequency_factor=1.0,
                           internal_model_frequency: float | None = None, control_weight=1.0,
                           measurement_noise=1e-8, internal_model_noise=1.0) -> LQGDesign:
    """Design (with or without internal model) from the paper plant detuned by ``alpha``.

    The internal model (13)-(15) is at ``alpha * internal_model_frequency``; ``None`` is the
    plant's peak-amplification frequency ``w_p`` (so ``alpha * w_p``, docs/conventions.md).
    """
    alpha = model_frequency_factor
    model = paper_plant(alpha * natural_frequency, damping_ratio)
    A, B, D1, C = model.discretize(sample_interval)
    if internal_model:
        if internal_model_frequency is None:
            internal_model_frequency = peak_frequency(natural_frequency, damping_ratio)
        omega_dis = alpha * internal_model_frequency
        return design_lqg_internal_model(A, B, D1, C, omega_dis, sample_interval,
                                         control_weight=control_weight,
                                         measurement_noise=measurement_noise,
                                         internal_model_noise=internal_model_noise)
    return design_lqg(A, B, D1, C, control_weight=control_weight,
                      measurement_noise=measurement_noise)


class LQGController:
    """LQG controller with the :class:`~pcac_ros.core.controller.Controller` interface.

    ``make_step(y_k)`` applies (6)/(22) and returns ``u_{k+1} = Cc xi_{k+1}`` (7)/(23).
    A non-finite ``y_k`` is replaced by the observer's own prediction ``C x_hat_k`` (zero
    innovation, so the estimate propagates open-loop for that step) and counted in
    :attr:`nonfinite_measurements`.
    """

    def __init__(self, design: LQGDesign):
        self.design = design
        self.p = design.Bc.shape[1]
        self.m = design.Cc.shape[0]
        self.name = "lqg_im" if design.internal_model else "lqg"
        self.reset()

    def reset(self) -> None:
        self.xi = np.zeros(self.design.Ac.shape[0])
        self.nonfinite_measurements = 0

    def make_step(self, y: np.ndarray) -> np.ndarray:
        d = self.design
        y = np.asarray(y, dtype=float).reshape(self.p)
        if not np.all(np.isfinite(y)):
            self.nonfinite_measurements += 1
            y = d.C @ self.xi[:d.C.shape[1]]
        self.xi = d.Ac @ self.xi + d.Bc @ y
        return d.Cc @ self.xi

    def diagnostics(self) -> dict:
        """``nonfinite_measurements`` and the spectral radii of the design's regulator
        ``A - BK`` (10)/(20) and observer ``A - LC`` (8)/(18), both < 1 for an accepted design.

        These are of the design model (separation principle: its nominal closed loop has the
        eigenvalues of both); the loop with the true plant needs the plant
        (:func:`pcac_ros.core.linear_loop.spectral_radius`).
        """
        d = self.design
        return {"nonfinite_measurements": int(self.nonfinite_measurements),
                "regulator_spectral_radius":
                    float(np.max(np.abs(np.linalg.eigvals(d.A - d.B @ d.K)))),
                "observer_spectral_radius":
                    float(np.max(np.abs(np.linalg.eigvals(d.A - d.L @ d.C))))}


def design_for_plant(plant, sample_interval, *, internal_model, internal_model_frequency=None,
                     model_frequency_factor=1.0, control_weight=1.0, measurement_noise=1e-8,
                     internal_model_noise=1.0) -> LQGDesign:
    """Design (with or without internal model) from a given plant, exactly as it is.

    ``alpha = model_frequency_factor`` scales only the internal model's frequency:
    ``alpha * internal_model_frequency`` (docs/conventions.md).
    """
    A, B, D1, C = plant.discretize(sample_interval)
    if internal_model:
        if internal_model_frequency is None:
            raise ValueError("an internal model needs internal_model_frequency")
        return design_lqg_internal_model(A, B, D1, C,
                                         model_frequency_factor * internal_model_frequency,
                                         sample_interval, control_weight=control_weight,
                                         measurement_noise=measurement_noise,
                                         internal_model_noise=internal_model_noise)
    return design_lqg(A, B, D1, C, control_weight=control_weight,
                      measurement_noise=measurement_noise)


def from_params(params: dict, **_options) -> LQGController:
    """LQG or LQG + internal model of a validated scenario (the ``lqg`` registry entry).

    For ``plant_model = paper`` the design model is the paper plant detuned by ``alpha``
    (:func:`design_for_paper_plant`); for the other plant models it is the scenario's plant
    (:func:`design_for_plant`). For every plant model the internal model is at
    ``alpha * internal_model_frequency`` (the paper plant's default: ``w_p``).

    Raises
    ------
    LQGDesignError
        when a Riccati equation of the design has no stabilizing solution.
    """
    weights = dict(internal_model=params["internal_model"],
                   model_frequency_factor=params["model_frequency_factor"],
                   control_weight=params["control_weight"],
                   measurement_noise=params["measurement_noise"],
                   internal_model_noise=params["internal_model_noise"])
    if params["plant_model"] == "paper":
        return LQGController(design_for_paper_plant(
            params["natural_frequency"], params["damping_ratio"], params["sample_interval"],
            internal_model_frequency=params["internal_model_frequency"], **weights))
    from .plant import plant_from_params
    return LQGController(design_for_plant(
        plant_from_params(params), params["sample_interval"],
        internal_model_frequency=params["internal_model_frequency"], **weights))
