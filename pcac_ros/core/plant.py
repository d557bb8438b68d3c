"""Continuous-time LTI plant, ZOH discretization and exact intersample integration.

The plant of the paper is (51)-(53)::

    G(s) = wn^2 / (s^2 (s^2 + 2 zeta wn s + wn^2))

with a rigid-body mode and a lightly damped mode, realized as (52)-(53) with ``B = D1``
(matched disturbance).

Sampled-data convention (docs/conventions.md): the input is held at ``u_k`` over ``[k T_s, (k+1) T_s)``; the
disturbance is continuous in time and is delivered as samples on the fine grid
``t_i = i h, h = T_s / N``; between fine points it is interpolated by the cubic through the four
nearest samples of the same interval (``hold = "cubic"``, the default) or linearly
(``"linear"``, a first-order hold). The integration over each fine step is exact for that input
(matrix exponentials of augmented systems, Van Loan), so the only approximation in the
intersample output is the interpolation of ``w`` between fine points: O(h^4) for the cubic,
O(h^2) for the linear hold, both measured in ``test/test_plant.py``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .grid import SampleGrid


def peak_frequency(natural_frequency: float, damping_ratio: float) -> float:
    """Peak-amplification frequency ``w_p = w_n sqrt(1 - 2 zeta^2)`` of the lightly damped mode."""
    arg = 1.0 - 2.0 * damping_ratio ** 2
    if arg <= 0.0:
        raise ValueError(
            f"damping_ratio={damping_ratio} has no peak-amplification frequency "
            "(needs damping_ratio < 1/sqrt(2))")
    return natural_frequency * math.sqrt(arg)


@dataclass(frozen=True)
class ContinuousPlant:
    """Continuous-time LTI plant ``x' = A x + B u + D1 w``, ``y = C x`` of (1)-(2) with D2 = 0."""

    A: np.ndarray
    B: np.ndarray
    D1: np.ndarray
    C: np.ndarray

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def p(self) -> int:
        return self.C.shape[0]

    @property
    def lw(self) -> int:
        return self.D1.shape[1]

    def discretize(self, sample_interval: float):
        """ZOH discretization (3)-(4) at ``T_s``: returns ``(A, B, D1, C)`` of the sampled system.

        ``B`` and ``D1`` are ``int_0^Ts e^{A s} ds B`` (resp. ``D1``), i.e. both inputs held,
        computed as one matrix exponential of the augmented matrix ``[[A, B, D1], [0, 0, 0]]``.
        """
        n, m, lw = self.n, self.m, self.lw
        M = np.zeros((n + m + lw, n + m + lw))
        M[:n, :n] = self.A
        M[:n, n:n + m] = self.B
        M[:n, n + m:] = self.D1
        E = expm(M * sample_interval)
        return E[:n, :n], E[:n, n:n + m], E[:n, n + m:], self.C.copy()


def paper_plant(natural_frequency: float = 2 * math.pi, damping_ratio: float = 0.01) -> ContinuousPlant:
    """The 4th-order plant (51)-(53): rigid-body mode plus a lightly damped mode."""
    wn2 = natural_frequency ** 2
    A = np.array([[0.0, 1.0, 0.0, 0.0],
                  [0.0, 0.0, 1.0, 0.0],
                  [0.0, 0.0, 0.0, 1.0],
                  [0.0, 0.0, -wn2, -2.0 * damping_ratio * natural_frequency]])
    B = np.array([[0.0], [0.0], [0.0], [wn2]])
    C = np.array([[1.0, 0.0, 0.0, 0.0]])
    return ContinuousPlant(A=A, B=B, D1=B.copy(), C=C)


#: interpolations of ``w`` between fine points (:class:`SampledPlant`)
HOLDS = ("cubic", "linear")


def _monomial_input_maps(A: np.ndarray, D1: np.ndarray, h: float, count: int) -> list:
    """``G_n = int_0^h e^{A (h - s)} D1 (s / h)^n ds`` for ``n < count``, each from one matrix
    exponential of ``[x, m_0 .. m_n]`` with ``m_0' = 0`` and ``m_i' = (i / h) m_{i-1}``, so that
    ``m_n(s) = (s / h)^n`` from ``m(0) = e_0``."""
    n, lw = A.shape[0], D1.shape[1]
    maps = []
    for order in range(count):
        dim = n + (order + 1) * lw
        M = np.zeros((dim, dim))
        M[:n, :n] = A
        M[:n, n + order * lw:n + (order + 1) * lw] = D1          # x' = A x + D1 m_order
        for i in range(1, order + 1):
            M[n + i * lw:n + (i + 1) * lw, n + (i - 1) * lw:n + i * lw] = (i / h) * np.eye(lw)
        maps.append(expm(M * h)[:n, n:n + lw])
    return maps


def _cubic_stencil(j: int, N: int) -> list:
    """For the fine step ``[j, j+1]`` of an interval with samples ``0 .. N``: the four sample
    indices of its cubic (``j-1 .. j+2``, shifted to stay in ``0 .. N``) and, for each, the
    weights of its sample in the coefficients ``a_0 .. a_3`` of ``w = sum_n a_n tau^n``,
    ``tau = (t - t_j) / h`` (Lagrange interpolation: the inverse Vandermonde matrix)."""
    first = min(max(j - 1, 0), N - 3)
    nodes = np.arange(first, first + 4)
    V = np.vander(nodes - j, 4, increasing=True).astype(float)   # V[i, n] = (node_i - j)^n
    inv = np.linalg.inv(V)                                       # a = inv @ w_nodes
    return [(int(i), inv[:, col]) for col, i in enumerate(nodes)]


class SampledPlant:
    """Sampled-data plant: one call to :meth:`step` integrates one sample interval exactly.

    Parameters
    ----------
    plant : ContinuousPlant
    grid : SampleGrid or float
        The run's grid (``T_s``, ``N``, ``h`` are read from it, never derived again here); a
        bare ``T_s`` in seconds stands for ``SampleGrid.from_values(T_s, 0, substeps)``.
    substeps : int, optional
        Only with a bare ``T_s``: ``N`` fine steps per interval; 0 applies the default rule of
        :mod:`pcac_ros.core.grid`.
    hold : {"cubic", "linear"}
        How ``w`` is interpolated between fine points: the cubic through the fine points
        ``j-1 .. j+2`` around the step ``[j, j+1]`` (shifted inside the interval at its ends,
        so a step needs only the interval's own ``N + 1`` samples), or linearly.

    Notes
    -----
    Over one fine step with held ``u`` and ``w(t) = sum_n a_n (t / h)^n`` (``a`` linear in the
    samples)::

        x_{j+1} = Phi x_j + Gu u + sum_n G_n a_n,    G_n = int_0^h e^{A (h - s)} D1 (s / h)^n ds

    Composing the N fine steps gives linear maps from ``(x_k, u_k, w_{kN..(k+1)N})`` to every fine
    output of the interval and to ``x_{k+1}``; they are built once here, so a step is three
    matrix-vector products with no Python loop over the fine grid.
    """

    def __init__(self, plant: ContinuousPlant, grid: SampleGrid | float, substeps: int = 0,
                 hold: str = "cubic"):
        if isinstance(grid, SampleGrid):
            if substeps:
                # two sources of N would disagree sooner or later: the grid is the one
                raise ValueError(f"substeps={substeps} given with a SampleGrid (N = "
                                 f"{grid.substeps}): N comes from the grid")
        else:
            # a bare T_s: the grid's own rule for N, no steps (the run's length is not known)
            grid = SampleGrid.from_values(grid, 0.0, substeps)
        if hold not in HOLDS:
            raise ValueError(f"hold must be one of {', '.join(HOLDS)}, got {hold!r}")
        self.plant = plant
        self.grid = grid
        n, m, lw, p, N = plant.n, plant.m, plant.lw, plant.p, self.N
        # Van Loan: states [x, u, w0, s] with w' = s (slope), u' = w0' = s' = 0
        dim = n + m + 2 * lw
        M = np.zeros((dim, dim))
        M[:n, :n] = plant.A
        M[:n, n:n + m] = plant.B
        M[:n, n + m:n + m + lw] = plant.D1
        M[n + m:n + m + lw, n + m + lw:] = np.eye(lw)
        E = expm(M * self.h)
        Phi = E[:n, :n]
        Gu = E[:n, n:n + m]
        Gw_level = E[:n, n + m:n + m + lw]
        Gw_slope = E[:n, n + m + lw:] / self.h      # multiplies (w_{j+1} - w_j)
        Gw0 = Gw_level - Gw_slope
        Gw1 = Gw_slope
        # Interval maps: x_j = Sx[j] x_0 + Su[j] u + Sw[j] wvec, wvec = (w_0..w_N) stacked (N+1)*lw
        Sx = np.eye(n)
        Su = np.zeros((n, m))
        Sw = np.zeros((n, (N + 1) * lw))
        self.out_x = np.zeros((N * p, n))            # fine outputs j = 1..N
        self.out_u = np.zeros((N * p, m))
        self.out_w = np.zeros((N * p, (N + 1) * lw))
        C = plant.C
        cubic = hold == "cubic" and N >= 3
        if cubic:
            G = _monomial_input_maps(plant.A, plant.D1, self.h, 4)
        for j in range(N):
            Sx = Phi @ Sx
            Su = Phi @ Su + Gu
            Sw = Phi @ Sw
            if cubic:
                for i, weights in _cubic_stencil(j, N):
                    Sw[:, i * lw:(i + 1) * lw] += sum(c * Gn for c, Gn in zip(weights, G))
            else:
                Sw[:, j * lw:(j + 1) * lw] += Gw0
                Sw[:, (j + 1) * lw:(j + 2) * lw] += Gw1
            self.out_x[j * p:(j + 1) * p] = C @ Sx
            self.out_u[j * p:(j + 1) * p] = C @ Su
            self.out_w[j * p:(j + 1) * p] = C @ Sw
        self.step_x, self.step_u, self.step_w = Sx, Su, Sw

    @property
    def sample_interval(self) -> float:
        """``T_s`` [s] (of :attr:`grid`)."""
        return self.grid.sample_interval

    @property
    def N(self) -> int:
        """Fine steps per sample interval (of :attr:`grid`)."""
        return self.grid.substeps

    @property
    def h(self) -> float:
        """Fine step ``h = T_s / N`` [s] (of :attr:`grid`)."""
        return self.grid.h

    def output(self, x: np.ndarray) -> np.ndarray:
        """Sampled output ``y_k = C x_k`` (4) with D2 = 0."""
        return self.plant.C @ x

    def step(self, x: np.ndarray, u: np.ndarray, w_interval: np.ndarray):
        """Integrate one sample interval.

        Parameters
        ----------
        x : (n,) state at ``k T_s``
        u : (m,) input held over the interval
        w_interval : (N+1, lw) or (N+1,) disturbance at ``k T_s + j h``, ``j = 0..N``

        Returns
        -------
        x_next : (n,) state at ``(k+1) T_s``
        y_fine : (N, p) output at ``k T_s + j h``, ``j = 1..N`` (the last equals ``C x_next``)
        """
        wv = np.asarray(w_interval, dtype=float).reshape(-1)
        x_next = self.step_x @ x + self.step_u @ u + self.step_w @ wv
        y_fine = (self.out_x @ x + self.out_u @ u + self.out_w @ wv).reshape(self.N, -1)
        y_fine[-1] = self.plant.C @ x_next
        return x_next, y_fine


def plant_from_params(params: dict) -> ContinuousPlant:
    """The continuous-time plant of a validated scenario (``plant_model``).

    ``paper``: (51)-(53) from ``natural_frequency`` and ``damping_ratio``. ``state_space``: the
    row-major matrices ``plant_A`` (n*n), ``plant_B`` (n*m), ``plant_C`` (p*n) and ``plant_D1``
    (n*l_w; empty: ``D1 = B``). ``transfer_function``: the controllable canonical realization of
    ``plant_num / plant_den`` (:func:`scipy.signal.tf2ss`) with ``D1 = B`` (docs/plants.md).
    """
    model = params["plant_model"]
    if model == "paper":
        return paper_plant(params["natural_frequency"], params["damping_ratio"])
    if model == "state_space":
        n, m, p = params["state_dim"], params["input_count"], params["output_count"]
        A = np.asarray(params["plant_A"], dtype=float).reshape(n, n)
        B = np.asarray(params["plant_B"], dtype=float).reshape(n, m)
        C = np.asarray(params["plant_C"], dtype=float).reshape(p, n)
        D1 = (np.asarray(params["plant_D1"], dtype=float).reshape(n, params["disturbance_count"])
              if params["plant_D1"] else B.copy())
        return ContinuousPlant(A=A, B=B, D1=D1, C=C)
    if model == "transfer_function":
        from scipy.signal import tf2ss
        A, B, C, D = tf2ss(params["plant_num"], params["plant_den"])
        if np.any(D != 0.0):
            raise ValueError("transfer function is not strictly proper")
        return ContinuousPlant(A=np.asarray(A, float), B=np.asarray(B, float),
                               D1=np.asarray(B, float).copy(), C=np.asarray(C, float))
    raise ValueError(f"unknown plant_model {model!r}")
