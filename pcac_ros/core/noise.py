"""Sensor noise ``v_k`` of (2): the controller sees ``y_k = y(k T_s) + v_k``.

White Gaussian noise with a standard deviation per output, drawn once for the whole run from
``numpy.random.default_rng(noise_seed)``, so the in-process engine and the plant node of a graph
add the same ``v_k`` at every step, bit for bit.
"""
from __future__ import annotations

import numpy as np


class SensorNoise:
    """``v_k`` for ``k = 0 .. steps - 1`` and ``p`` outputs.

    Parameters
    ----------
    std : sequence of float
        One standard deviation per output, or one for all.
    seed : int
    steps, outputs : int
    """

    def __init__(self, std, seed: int, steps: int, outputs: int):
        self.std = np.broadcast_to(np.asarray(std, dtype=float), (outputs,)).copy()
        self.seed = int(seed)
        self.enabled = bool(np.any(self.std > 0.0))
        if self.enabled:
            rng = np.random.default_rng(self.seed)
            self.values = rng.standard_normal((steps, outputs)) * self.std
        else:
            self.values = np.zeros((steps, outputs))

    def measure(self, k: int, y: np.ndarray) -> np.ndarray:
        """The measurement of step ``k``: ``y + v_k`` (``y`` itself without noise)."""
        return y + self.values[k] if self.enabled else y


def noise_from_params(params: dict, steps: int, outputs: int) -> SensorNoise:
    """The sensor noise of a validated scenario."""
    return SensorNoise(params["sensor_noise_std"], params["noise_seed"], steps, outputs)
