"""In-process sampled-data engine: plant, disturbance and controller in one loop.

The same core objects run inside the ROS 2 nodes; with the same scenario both give the same numbers.
Loop (timing of docs/conventions.md), for ``k = 0 .. K-1`` with ``u_0 = 0``::

    y_k     = C x_k
    u_{k+1} = controller.make_step(y_k)
    x_{k+1}, y(kT + j h), j = 1..N   <- plant.step(x_k, u_k, w(kT + j h), j = 0..N)
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import metrics
from .controller import Controller
from .disturbance import HarmonicDisturbance, disturbance_from_params
from .grid import SampleGrid
from .noise import SensorNoise, noise_from_params
from .plant import SampledPlant, plant_from_params
from .scenario import plant_disturbance_count, plant_output_count
from .registry import build_controller


@dataclass
class RunResult:
    """Time series and scores of one run.

    ``t_fine``/``y_fine``/``w_fine`` hold every fine point ``i h``, ``i = 0 .. K N``;
    ``t``/``y`` the samples ``y(k T_s)``, ``k = 0 .. K-1``, and ``y_measured`` what the
    controller saw, ``y(k T_s) + v_k`` (the same array as ``y`` without sensor noise); ``u_applied[k] = u_k`` (held over interval k)
    and ``u_command[k] = u_{k+1}`` (what the controller returned at step k).
    """

    t: np.ndarray
    y: np.ndarray
    u_applied: np.ndarray
    u_command: np.ndarray
    t_fine: np.ndarray
    y_fine: np.ndarray
    w_fine: np.ndarray
    step_seconds: np.ndarray
    sample_interval: float
    substeps: int
    score_window: float
    info: dict = field(default_factory=dict)
    y_measured: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return len(self.t)

    @property
    def t_end(self) -> float:
        return float(self.t_fine[-1])

    @property
    def rms(self) -> float:
        """Intersample RMS of ``y(t)`` over the score window (the paper's score)."""
        return metrics.rms_window(self.t_fine, self.y_fine, self.score_window)

    @property
    def rms_sampled(self) -> float:
        """RMS of the samples ``y_k`` with ``k T_s`` in the score window."""
        return metrics.rms_window(self.t, self.y, self.score_window, t_end=self.t_end)


def simulate(plant: SampledPlant, disturbance: HarmonicDisturbance, controller: Controller,
             duration: float, score_window: float = 100.0, progress=None,
             noise: SensorNoise | None = None) -> RunResult:
    """Run the closed loop for ``floor(duration / T_s)`` sample intervals; ``noise``: the
    sensor noise ``v_k`` added to what the controller sees (default none)."""
    grid = plant.grid.with_duration(duration)
    N, h, K = grid.substeps, grid.h, grid.steps
    p, m = plant.plant.p, plant.plant.m
    w_fine = disturbance.fine_samples(0, K * N + 1, h).reshape(-1, plant.plant.lw)
    y_fine = np.empty((K * N + 1, p))
    y = np.empty((K, p))
    y_measured = np.empty((K, p)) if noise is not None and noise.enabled else y
    u_applied = np.empty((K, m))
    u_command = np.empty((K, m))
    step_seconds = np.empty(K)
    x = np.zeros(plant.plant.n)
    u = np.zeros(m)
    y_fine[0] = plant.output(x)
    clock = time.perf_counter
    for k in range(K):
        y_k = plant.output(x)
        y[k] = y_k
        if y_measured is not y:
            y_k = noise.measure(k, y_k)
            y_measured[k] = y_k
        t0 = clock()
        u_next = np.asarray(controller.make_step(y_k), dtype=float).reshape(m)
        step_seconds[k] = clock() - t0
        u_applied[k] = u
        u_command[k] = u_next
        x, yf = plant.step(x, u, w_fine[k * N:(k + 1) * N + 1])
        y_fine[k * N + 1:(k + 1) * N + 1] = yf
        u = u_next
        if progress is not None:
            progress(k + 1, K)
    return RunResult(t=grid.sample_times(), y=y, u_applied=u_applied,
                     u_command=u_command, t_fine=grid.fine_times(), y_fine=y_fine, w_fine=w_fine,
                     step_seconds=step_seconds, sample_interval=plant.sample_interval,
                     substeps=N, score_window=score_window, y_measured=y_measured)


# --- building a scenario's objects from its (validated, flat) parameters -------------------------
def build_plant(params: dict) -> SampledPlant:
    """The sampled plant of a validated scenario (``plant_model``, T_s, fine grid)."""
    return SampledPlant(plant_from_params(params), SampleGrid.from_params(params),
                        hold=params["disturbance_hold"])


def build_disturbance(params: dict) -> HarmonicDisturbance:
    """The disturbance of a validated scenario, one signal per disturbance channel."""
    return disturbance_from_params(params, plant_disturbance_count(params))


def build_noise(params: dict) -> SensorNoise:
    """The sensor noise of a validated scenario, drawn for its whole run."""
    return noise_from_params(params, SampleGrid.from_params(params).steps,
                             plant_output_count(params))


def run_scenario(params: dict, progress=None, timing: bool = False) -> RunResult:
    """Run a validated scenario in-process; ``result.info`` gets the controller
    (``controller_object``) and its ``diagnostics()`` at the end of the run."""
    plant = build_plant(params)
    controller = build_controller(params, timing=timing)
    result = simulate(plant, build_disturbance(params), controller, params["duration"],
                      params["score_window"], progress=progress, noise=build_noise(params))
    result.info["controller_object"] = controller
    result.info["diagnostics"] = controller.diagnostics()
    return result
