"""RMS scores over time windows, on the fine (intersample) grid and on the samples.

The paper scores the RMS of ``y(t)`` over the last 100 s of a 400 s run, "including the
intersample behavior" (Section II). A window ``[t_end - window, t_end]`` includes both ends.
"""
from __future__ import annotations

import numpy as np


def window_mask(t: np.ndarray, t_end: float, window: float) -> np.ndarray:
    """Points with ``t_end - window <= t <= t_end`` (a relative 1e-9 guards round-off in t)."""
    eps = 1e-9 * max(1.0, abs(t_end))
    return (t >= t_end - window - eps) & (t <= t_end + eps)


def rms(values: np.ndarray) -> float:
    """RMS of a signal; for a vector signal (one row per time) the RMS of its Euclidean norm."""
    v = np.asarray(values, dtype=float)
    if v.ndim == 2 and v.shape[1] == 1:
        v = v[:, 0]
    if v.size == 0:
        return float("nan")
    with np.errstate(over="ignore", invalid="ignore"):
        if v.ndim == 2:
            return float(np.sqrt(np.mean(np.sum(np.square(v), axis=1))))
        return float(np.sqrt(np.mean(np.square(v))))


def rms_window(t: np.ndarray, y: np.ndarray, window: float, t_end: float | None = None) -> float:
    """RMS of ``y`` over the last ``window`` seconds ending at ``t_end`` (default ``t[-1]``)."""
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return float("nan")
    end = float(t[-1]) if t_end is None else float(t_end)
    return rms(np.asarray(y)[window_mask(t, end, window)])
