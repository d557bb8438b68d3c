"""Harmonic disturbance ``w(t) = amplitude * sin(frequency * t + phase)`` (Section V).

The paper (and docs/conventions.md) use ``frequency = w_p``, the plant's peak-amplification frequency
(resonance), unit amplitude, zero phase, continuous in time from ``t = 0``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HarmonicDisturbance:
    amplitude: float = 1.0
    frequency: float = 1.0
    phase: float = 0.0

    def __call__(self, t) -> np.ndarray:
        """Value(s) of ``w`` at time(s) ``t`` (seconds)."""
        return self.amplitude * np.sin(self.frequency * np.asarray(t, dtype=float) + self.phase)

    def fine_samples(self, first_index: int, count: int, h: float) -> np.ndarray:
        """``w(i h)`` for ``i = first_index .. first_index + count - 1``.

        Times are formed as integer index times ``h`` (not by accumulating ``h``), so the ROS
        disturbance node and the in-process engine produce bit-identical samples.
        """
        return self(np.arange(first_index, first_index + count, dtype=float) * h)
