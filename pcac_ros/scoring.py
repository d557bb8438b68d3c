"""Offline scoring of recordings: everything comes from the bag itself.

The scenario parameters come from the bag's metadata record (``pcac_ros.scenario``), the
intersample output from ``/pcac/y_intersample`` (fine point ``i h`` is the i-th message) and the
samples from ``/pcac/y``. The score of a lock-step bag equals ``pcac-ros sim`` of the same scenario
because both are computed by :func:`pcac_ros.core.metrics.rms_window` on identical numbers.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from . import topics
from .bag import BagData, BagError, read_bag, require_topics
from .core import metrics
from .core.plant import substeps_for
from .core.scenario import PARAMETERS, ScenarioError, controller_label, parse_value, validate


def scenario_from_bag(bag: BagData) -> dict:
    """Validated flat parameters of the run recorded in ``bag``."""
    raw = bag.scenario
    if not raw:
        raise BagError(f"{bag.path}: no scenario metadata record (pcac_ros.scenario): "
                       "not a pcac_ros recording")
    params = {}
    try:
        for name, text in raw.items():
            if name in PARAMETERS:        # skip use_sim_time, recorder-only extras
                params[name] = parse_value(name, text)
        return validate(params)
    except ScenarioError as exc:
        raise BagError(f"{bag.path}: scenario metadata is invalid: {exc}") from None


def score_bag(path, window: float | None = None, *, bag: BagData | None = None) -> dict:
    """Score one bag. Raises :class:`BagError` with a one-line message for unusable files."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bag = bag or read_bag(path)
    params = scenario_from_bag(bag)
    require_topics(bag, [topics.Y_INTERSAMPLE, topics.Y])
    Ts = params["sample_interval"]
    N = substeps_for(Ts, params["substeps"])
    h = Ts / N
    y_fine = bag.values(topics.Y_INTERSAMPLE)
    y = bag.values(topics.Y)
    t_fine = np.arange(y_fine.size) * h
    t = np.arange(y.size) * Ts
    complete_steps = (y_fine.size - 1) // N
    t_end = complete_steps * Ts
    win = params["score_window"] if window is None else float(window)
    mask_end = t_fine <= t_end + 1e-9 * max(1.0, t_end)
    rms = metrics.rms_window(t_fine[mask_end], y_fine[mask_end], win, t_end=t_end)
    rms_sampled = metrics.rms_window(t, y, win, t_end=t_end)
    u = bag.values(topics.U) if topics.U in bag.topics else np.zeros(0)
    u_max = params["u_max"] if params["controller"] == "pcac" else None
    at_bound = (float(np.mean(np.abs(u) >= u_max * (1 - 1e-9))) if (u_max and u.size) else 0.0)
    planned = int(math.floor(params["duration"] / Ts + 1e-9))
    out = {
        "bag": str(bag.path), "scenario": raw_name(bag), "controller": controller_label(params),
        "sample_interval": Ts, "clock_mode": params["clock_mode"],
        "rms": rms, "rms_sampled": rms_sampled, "window": [t_end - win, t_end],
        "steps": int(y.size), "steps_planned": planned, "complete": bool(bag.complete),
        "u_max_abs": float(np.max(np.abs(u))) if u.size else 0.0,
        "u_at_bound_share": at_bound,
    }
    if not bag.complete:
        out["warning"] = (f"{bag.path}: bag has no summary (recording was cut off); scored up to "
                          f"t = {t_end:g} s ({complete_steps} of {planned} steps)")
    stats = bag.stats
    plant = stats.get("plant_sim", {}) if isinstance(stats, dict) else {}
    if isinstance(plant, dict):
        for key in ("deadline_misses", "w_misses", "nonfinite_u", "nonfinite_w", "jitter_ms",
                    "steps_per_s"):
            if key in plant:
                out[key] = plant[key]
    for name in ("pcac_controller", "lqg_controller"):
        c = stats.get(name) if isinstance(stats, dict) else None
        if isinstance(c, dict):
            out["compute_ms"] = c.get("compute_ms")
            if "qp_status" in c:
                out["qp_status"] = c["qp_status"]
    out["params"] = params
    return out


def raw_name(bag: BagData) -> str:
    meta = bag.metadata.get("pcac_ros.run", {})
    return meta.get("scenario", "") if isinstance(meta, dict) else ""
