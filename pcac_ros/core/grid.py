"""The sample grid of a run: T_s, the fine grid N and h, the number of steps K.

Every part of pcac_ros (engine, plant, nodes, launcher, scoring, figures) reads these numbers
from one :class:`SampleGrid` instead of deriving them again; the rule is in docs/conventions.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Largest fine-grid step of the intersample grid [s]: N = max(10, ceil(T_s / 0.005)).
MAX_FINE_STEP = 0.005
#: Fewest fine points per sample interval.
MIN_SUBSTEPS = 10


def substeps_for(sample_interval: float, substeps: int = 0) -> int:
    """Number N of fine steps per sample interval; ``substeps > 0`` overrides the rule."""
    if substeps and substeps > 0:
        return int(substeps)
    # the 1e-9 keeps T_s = 0.05 at N = 10 despite 0.05/0.005 = 10.000000000000002
    return max(MIN_SUBSTEPS, math.ceil(sample_interval / MAX_FINE_STEP - 1e-9))


def step_count(duration: float, sample_interval: float) -> int:
    """Number of sample intervals K that fit in ``duration`` (round-off tolerant)."""
    return int(np.floor(duration / sample_interval + 1e-9))


@dataclass(frozen=True)
class SampleGrid:
    """Sample instants ``k T_s`` (k = 0 .. K-1) and fine points ``i h`` (i = 0 .. K N).

    Parameters
    ----------
    sample_interval : float
        ``T_s`` [s].
    substeps : int
        ``N``, fine steps per sample interval.
    steps : int
        ``K``, sample intervals of the run.
    """

    sample_interval: float
    substeps: int
    steps: int

    @classmethod
    def from_values(cls, sample_interval: float, duration: float,
                    substeps: int = 0) -> SampleGrid:
        """The grid of a run of ``duration`` seconds (``substeps = 0``: the default rule)."""
        if not sample_interval > 0:
            raise ValueError(f"sample_interval must be > 0, got {sample_interval}")
        return cls(float(sample_interval), substeps_for(sample_interval, substeps),
                   step_count(duration, sample_interval))

    @classmethod
    def from_params(cls, params: dict) -> SampleGrid:
        """The grid of a validated scenario (``sample_interval``, ``duration``, ``substeps``)."""
        return cls.from_values(params["sample_interval"], params["duration"],
                               params["substeps"])

    def with_duration(self, duration: float) -> SampleGrid:
        """The same ``T_s`` and ``N`` over a run of ``duration`` seconds (``K`` recounted)."""
        return SampleGrid(self.sample_interval, self.substeps,
                          step_count(duration, self.sample_interval))

    @property
    def h(self) -> float:
        """Fine step ``h = T_s / N`` [s]."""
        return self.sample_interval / self.substeps

    @property
    def fine_count(self) -> int:
        """Fine points of the run, ``K N + 1`` (both ends included)."""
        return self.steps * self.substeps + 1

    def fine_times(self) -> np.ndarray:
        """``i h`` for ``i = 0 .. K N``."""
        return np.arange(self.fine_count) * self.h

    def sample_times(self) -> np.ndarray:
        """``k T_s`` for ``k = 0 .. K-1``."""
        return np.arange(self.steps) * self.sample_interval
