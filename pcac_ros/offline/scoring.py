"""Offline scoring of recordings: everything comes from the bag itself.

``pcac-ros score BAG.mcap [BAG ...] [--window SECONDS] [--namespace NS] [--json | --csv]``
    The scenario parameters come from the bag's metadata record (``pcac_ros.scenario``), the
    intersample output from ``/pcac/y_intersample`` (fine point ``i h`` is the i-th message, from
    ``y(0)``), the samples from ``/pcac/y`` and the inputs from ``/pcac/u``. The score of a
    lock-step bag equals ``pcac-ros sim`` of the same scenario because both are computed by
    :func:`pcac_ros.core.metrics.rms_window` on identical numbers and identical time grids.

    A vector signal is one topic per channel (``/pcac/y_1 .. /pcac/y_p``, docs/plants.md); its
    RMS is the RMS of the Euclidean norm. The run's topics are found under whatever namespace
    they were recorded in (``/robot1/pcac/y``): the unique prefix of the bag's intersample
    topic (:func:`run_namespace`), or ``--namespace``.

    A rosbag2 bag (directory with ``metadata.yaml``, mcap or sqlite3 storage; an ``.mcap`` or
    ``.db3`` it wrote) scores the same; its scenario is the recorded ``pcac/scenario`` topic, or
    ``--config`` (:func:`pcac_ros.offline.bag.bag_scenario`). A bag with missing samples, inputs
    or fine points names them (:func:`coverage`, docs/bags.md).

Exit codes: 0 ok; 1 a bag cannot be used (one line on stderr naming the file and what is
missing); 2 bad command line; 4 (:data:`pcac_ros.base.EXIT_INCOMPLETE`) a bag is incomplete,
unless ``--allow-incomplete``. Replay is :mod:`pcac_ros.offline.replay`.
"""
from __future__ import annotations

import csv
import io
import json
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pcac_ros.core import interfaces, metrics
from pcac_ros.core.grid import SampleGrid
from pcac_ros.core.interfaces import RUN_METADATA
from pcac_ros.core.registry import CONTROLLER_NODES, controller_label
from pcac_ros.core.scenario import plant_output_count
from pcac_ros.offline.bag import (
    STATS_METADATA,
    BagData,
    BagError,
    BagWriter,
    bag_scenario,
    cdr_clock,
    cdr_float64,
    read_bag,
    require_topics,
    run_channels,
)

#: relative tolerance for "at a bound" (the applied move is projected exactly onto the bounds)
BOUND_RTOL = 1e-9


# --- reading a recording ------------------------------------------------------------------
def run_namespace(bag: BagData, params: dict, namespace: str | None = None) -> str:
    """The namespace the run's topics were recorded in (``/`` for the root).

    ``namespace`` given: that one. Else the prefix before the first intersample channel
    (``/pcac/y_intersample``, or ``/pcac/y_intersample_1`` for p > 1) on the bag's topics; none
    found: the root (the missing topics are then reported by name); several: a BagError naming
    them (choose one with ``--namespace``).
    """
    if namespace:
        return "/" + namespace.strip("/")
    marker = interfaces.channel_topics(interfaces.Y_INTERSAMPLE, plant_output_count(params))[0]
    found = sorted({t[:-len(marker)] or "/" for t in bag.topics
                    if t == marker or t.endswith(marker)})
    if len(found) > 1:
        raise BagError(f"{bag.path}: the runs of several namespaces are recorded "
                       f"({', '.join(found)}; topics ending in {marker}): choose one with "
                       "--namespace")
    return found[0] if found else "/"


def signal_values(bag: BagData, topics: list[str]) -> np.ndarray:
    """One topic's values (1-D), or several channels' values as the columns of a 2-D array
    (cut to the shortest channel: a row is complete when every channel has it)."""
    if len(topics) == 1:
        return bag.values(topics[0])
    columns = [bag.values(t) for t in topics]
    n = min(c.size for c in columns)
    return np.column_stack([c[:n] for c in columns])


def load_bag(path) -> BagData:
    """:func:`read_bag` without the truncation warning (the caller reports it once)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_bag(path)


def scenario_name(bag: BagData, params: dict) -> str:
    """Name of the recorded scenario: its ``scenario_name`` parameter, else the name an
    in-process bag was written with (``pcac_ros.run``), else ``<label>_ts<T_s>``."""
    if params.get("scenario_name"):
        return params["scenario_name"]
    meta = bag.metadata.get(RUN_METADATA, {})
    if isinstance(meta, dict) and meta.get("scenario"):
        return meta["scenario"]
    return f"{controller_label(params)}_ts{params['sample_interval']:g}"


def _bound_shares(params: dict, commands: np.ndarray, steps: int):
    """Share of the applied inputs ``u_0 .. u_{K-1}`` at ``|u| = u_max`` and of the moves
    ``u_k - u_{k-1}`` at ``|du| = du_max``, over every input channel (PCAC only; None for
    other controllers)."""
    if params["controller"] != "pcac" or steps == 0:
        return None, None
    applied = _applied(commands, steps)
    moves = np.diff(np.concatenate([np.zeros_like(applied[:1]), applied]), axis=0)
    u_b, du_b = params["u_max"], params["du_max"]
    at_u = float(np.mean(np.abs(applied) >= u_b * (1 - BOUND_RTOL)))
    at_du = float(np.mean(np.abs(moves) >= du_b * (1 - BOUND_RTOL)))
    return at_u, at_du


def _applied(commands: np.ndarray, steps: int) -> np.ndarray:
    """``u_0 = 0, u_1 .. u_{K-1}`` from the commands ``u_1 .. u_K`` (rows for m > 1)."""
    return np.concatenate([np.zeros_like(commands[:1]), commands[:steps - 1]])


# --- which samples a bag holds ----------------------------------------------------------------
#: log times below this are sim time (a lock-step recorder's), above it wall time since 1970
_SIM_TIME_LIMIT_NS = 10**17


@dataclass
class Coverage:
    """Which samples of a run a bag holds (:func:`coverage`).

    ``sample_steps``: the step k of each recorded ``y_k`` row; ``input_first``: the step k of
    the ``y_k`` the first recorded ``u_(k+1)`` answers (None: no input recorded);
    ``fine_first``: the index i of the first recorded fine point ``i h``.
    """

    steps_planned: int
    steps_run: int | None
    plant_event: str | None
    ended: bool
    sample_steps: np.ndarray
    index_source: str
    missing: list[tuple[int, int]]
    input_count: int
    input_first: int | None
    input_missing: list[tuple[int, int]]
    fine_count: int
    fine_expected: int
    fine_first: int
    notes: list[str] = field(default_factory=list)
    #: False: the inputs' count is known, not which are missing (the samples have a gap)
    inputs_placed: bool = True

    @property
    def complete(self) -> bool:
        """Every sample, input and fine point of the planned run is recorded."""
        return not (self.missing or self.input_missing or self.fine_count < self.fine_expected)

    @property
    def from_start(self) -> bool:
        """The recorded samples are ``y_0 .. y_(n-1)``, no gap (the end may be missing)."""
        k = self.sample_steps
        return bool(k.size and k[0] == 0 and k[-1] == k.size - 1)


def _ranges(steps: np.ndarray, total: int) -> list[tuple[int, int]]:
    """The inclusive ranges of ``0 .. total-1`` not in ``steps``."""
    have = np.zeros(total, dtype=bool)
    k = steps[(steps >= 0) & (steps < total)]
    have[k] = True
    out, start = [], None
    for i, h in enumerate(have):
        if not h and start is None:
            start = i
        elif h and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, total - 1))
    return out


def _is_sim_time(log_ns: np.ndarray, Ts: float) -> bool:
    """Log times that are a lock-step recorder's sim time: multiples of T_s (within 1 us)."""
    if not log_ns.size or log_ns.max() >= _SIM_TIME_LIMIT_NS:
        return False
    q = log_ns / (Ts * 1e9)
    return bool(np.all(np.abs(q - np.rint(q)) * Ts < 1e-6))


def _sample_steps(bag: BagData, topic: str, params: dict, expected: int,
                  ended: bool) -> tuple[np.ndarray, str]:
    """The step k of each recorded sample on ``topic``.

    Lock-step: the ``/clock`` value ``k T_s`` last received before the sample (the plant
    publishes ``/clock`` right before ``y_k``), or the sample's own log time if that is sim
    time. Otherwise (real time: no ``/clock``) from the log times' spacing (about ``T_s``):
    a step of ``d T_s`` means ``d - 1`` samples missing; the recorded block is placed at the
    run's end when the plant ended the run (the recorder was there at the end), else at 0.
    """
    n = bag.count(topic)
    if n == 0:
        return np.zeros(0, dtype=np.int64), "none"
    Ts = params["sample_interval"]
    Ts_ns = Ts * 1e9
    log = bag.log_times(topic)
    if params["clock_mode"] == "lockstep":
        if bag.count(interfaces.CLOCK):
            ck = np.rint(bag.values(interfaces.CLOCK) / Ts_ns).astype(np.int64)
            pos = np.searchsorted(bag.log_times(interfaces.CLOCK), log, side="right") - 1
            if np.all(pos >= 0):
                k = ck[pos]
                if np.all(np.diff(k) > 0):
                    return k, interfaces.CLOCK
            if ck.size == n:
                return ck, interfaces.CLOCK
        if _is_sim_time(log, Ts):
            k = np.rint(log / Ts_ns).astype(np.int64)
            if np.all(np.diff(k) > 0):
                return k, "log time (sim time)"
        rel = np.arange(n, dtype=np.int64)       # wall-time log times say nothing in lock-step
        how = "arrival order"
    elif n >= expected:
        rel, how = np.arange(n, dtype=np.int64), "arrival order"
    else:
        d = np.maximum(np.rint(np.diff(log) / Ts_ns).astype(np.int64), 1)
        rel = np.concatenate([[0], np.cumsum(d)])
        how = "log time spacing (real time)"
        if rel[-1] + 1 > expected:               # tick jitter, not gaps
            rel, how = np.arange(n, dtype=np.int64), "arrival order"
    offset = expected - 1 - int(rel[-1]) if ended and rel[-1] + 1 < expected else 0
    return rel + offset, how + (", placed at the run's end" if offset else "")


def plant_end(bag: BagData, namespace: str = "/") -> tuple[int | None, str | None]:
    """The plant's final statistics: (steps it ran, its end event), None if absent."""
    stats = bag.stats_in(namespace)
    plant = stats.get("plant_sim") or stats.get("engine")
    if not isinstance(plant, dict):
        return None, None
    steps = plant.get("steps")
    return (int(steps) if isinstance(steps, (int, float)) else None), plant.get("event")


def coverage(bag: BagData, params: dict, topics: dict[str, list[str]],
             namespace: str = "/") -> Coverage:
    """Which samples, inputs and fine points of the planned run ``bag`` holds.

    The run's steps K = ``duration / T_s`` (the scenario's plan); the plant's final statistics
    (``/pcac/stats``, the ``pcac_ros.stats`` record) say how many it ran and how it ended. A
    bag whose plant did not announce ``end`` with every step, or that misses a sample, an
    input or a fine point, is incomplete; where the recorded block of inputs and fine points
    lies is told by the samples (fine points and inputs carry no step number): from the start
    unless the samples' start is missing and the plant ended the run (then up to the end).
    """
    grid = SampleGrid.from_params(params)
    K, N = grid.steps, grid.substeps
    steps_run, event = plant_end(bag, namespace)
    ended = bool(event == "end" and bag.complete)
    y_topic = topics[interfaces.Y][0]
    k, how = _sample_steps(bag, y_topic, params, K, ended)
    if len(topics[interfaces.Y]) > 1:            # a row needs every channel: cut to the shortest
        k = k[:signal_values(bag, topics[interfaces.Y]).shape[0]] if k.size else k
    missing = _ranges(k, K)
    notes = []
    if event != "end" or (steps_run is not None and steps_run < K):
        notes.append("the plant did not end the run" if event is None else
                     f"the plant's end event is {event!r}"
                     + (f" after {steps_run} steps" if steps_run is not None else ""))
    k_end = int(k[-1]) + 1 if k.size else 0      # steps of the run as recorded
    starts = bool(k.size and k[0] == 0)
    u_topics = topics[interfaces.U]
    n_u = min((bag.count(t) for t in u_topics), default=0) if params["controller"] != \
        "open_loop" else 0
    u_first, u_missing = None, []
    if params["controller"] != "open_loop":
        if n_u:
            u_first = max(0, k_end - n_u) if ended and not starts else 0
            # all K inputs there: nothing to place. Else, in lock-step, the log time places them
            # (a recorder behind the graph logs u_(k+1) with a later /clock: a guess, not a gap)
            if n_u < K and params["clock_mode"] == "lockstep" and _is_sim_time(
                    bag.log_times(u_topics[0]), params["sample_interval"]):
                # u_(k+1) is logged at k T_s or (k+1) T_s: a later first log time means a gap
                u_first = max(u_first, int(np.rint(bag.log_times(u_topics[0])[0] /
                                                   (params["sample_interval"] * 1e9))) - 1)
            u_missing = _ranges(np.arange(u_first, u_first + n_u), K)
        else:
            u_missing = [(0, K - 1)]
    n_fine = signal_values(bag, topics[interfaces.Y_INTERSAMPLE]).shape[0] \
        if all(t in bag.topics for t in topics[interfaces.Y_INTERSAMPLE]) else 0
    fine_first = 0 if starts or not ended else max(0, k_end * N + 1 - n_fine)
    gap = bool(k.size and np.any(np.diff(k) > 1))
    return Coverage(inputs_placed=not gap,
                    steps_planned=K, steps_run=steps_run, plant_event=event, ended=ended,
                    sample_steps=k, index_source=how, missing=missing, input_count=n_u,
                    input_first=u_first, input_missing=u_missing, fine_count=n_fine,
                    fine_expected=grid.fine_count, fine_first=fine_first, notes=notes)


def describe_steps(ranges: list[tuple[int, int]], Ts: float) -> str:
    """``k = 0..109 (t = 0 .. 27.25 s)``, ranges joined by ``, ``."""
    return ", ".join(f"k = {a}" + (f"..{b}" if b > a else "") + f" (t = {a * Ts:g}"
                     + (f" .. {b * Ts:g}" if b > a else "") + " s)" for a, b in ranges)


def describe_missing(cov: Coverage, params: dict, topics: dict[str, list[str]]) -> str:
    """One sentence naming what ``cov`` lacks (empty when complete)."""
    Ts, K = params["sample_interval"], cov.steps_planned
    parts = []
    if cov.missing:
        parts.append(f"missing samples {describe_steps(cov.missing, Ts)} of {K} on "
                     f"{topics[interfaces.Y][0]}")
    if cov.input_missing and cov.inputs_placed:
        parts.append(f"missing inputs u_(k+1) for {describe_steps(cov.input_missing, Ts)} on "
                     f"{topics[interfaces.U][0]} ({cov.input_count} of {K} recorded)")
    elif cov.input_missing:          # inputs carry no step number: where the gap is, unknown
        parts.append(f"{cov.input_count} of {K} inputs u_(k+1) on {topics[interfaces.U][0]}")
    if cov.fine_count < cov.fine_expected:
        parts.append(f"{cov.fine_count} of {cov.fine_expected} fine points on "
                     f"{topics[interfaces.Y_INTERSAMPLE][0]}")
    if not parts:
        return ""
    return "; ".join(parts) + (f" ({'; '.join(cov.notes)})" if cov.notes else "")


def score_bag(path, window: float | None = None, *, bag: BagData | None = None,
              namespace: str | None = None, fallback: dict | None = None) -> dict:
    """Score one bag. Raises :class:`BagError` with a one-line message for unusable files.

    ``rms``: intersample RMS of ``y(t)`` over the last ``window`` seconds (default the scenario's
    ``score_window``) of the recorded part; ``rms_sampled``: RMS of the samples ``y_k`` in that
    window (both of the Euclidean norm for p > 1). ``u_max_abs`` and the bound shares are over
    the applied inputs ``u_0 = 0, u_1 .. u_{K-1}`` of every channel (the last command ``u_K`` is
    never applied), so they equal ``pcac-ros sim`` for a lock-step bag. ``namespace``: where
    the run's topics are (default: found, :func:`run_namespace`); ``fallback``: the scenario
    when the bag has none (``--config``).

    An incomplete bag (:func:`coverage`) is scored too and says so: ``missing`` names the
    missing samples (``missing_steps`` as ``[first, last]`` ranges), ``warning`` too. Samples
    missing only at the end (a cut-off recording, a run stopped early): scored up to its last
    complete interval. Missing at the start or in a gap: scored over the recorded block after
    the last gap, placed in time from the run's end (which needs the plant's ``end``), the
    window cut to that block.
    """
    bag = bag or load_bag(path)
    params, source = bag_scenario(bag, namespace, fallback)
    ns = run_namespace(bag, params, namespace)
    topics = run_channels(params, ns)
    need = topics[interfaces.Y_INTERSAMPLE] + topics[interfaces.Y]
    if params["controller"] != "open_loop":
        need += topics[interfaces.U]
    require_topics(bag, need)
    grid = SampleGrid.from_params(params)
    Ts, N, h = grid.sample_interval, grid.substeps, grid.h
    y_fine_all = signal_values(bag, topics[interfaces.Y_INTERSAMPLE])
    y_all = signal_values(bag, topics[interfaces.Y])
    planned = grid.steps
    cov = coverage(bag, params, topics, ns)
    win = params["score_window"] if window is None else float(window)
    if not win > 0:
        raise BagError(f"{bag.path}: --window must be > 0, got {win:g}")
    u_topics = topics[interfaces.U]
    u = signal_values(bag, u_topics) if all(c in bag.topics for c in u_topics) else np.zeros(0)
    if cov.from_start or not cov.sample_steps.size:
        # the recorded part starts at y_0: fine point i is the i-th message (the engine's grid)
        complete_steps = min((y_fine_all.shape[0] - 1) // N, y_all.shape[0], planned)
        if complete_steps < 1:
            raise BagError(f"{bag.path}: not one complete sample interval recorded "
                           f"({y_fine_all.shape[0]} of {N + 1} fine points of the first "
                           f"interval on {', '.join(topics[interfaces.Y_INTERSAMPLE])}, "
                           f"{y_all.shape[0]} samples on {', '.join(topics[interfaces.Y])})")
        y_fine = y_fine_all[:complete_steps * N + 1]
        y = y_all[:complete_steps]
        recorded = SampleGrid(Ts, N, complete_steps)      # the run's grid up to its end
        t_fine, t = recorded.fine_times(), recorded.sample_times()   # the engine's, bit for bit
        first_step = 0
    else:
        # samples missing at the start or in a gap: the block after the last gap, placed by
        # its step numbers; the fine points from the run's end (they carry no step number)
        k = cov.sample_steps
        gaps = np.nonzero(np.diff(k) > 1)[0]
        first = int(gaps[-1]) + 1 if gaps.size else 0
        first_step = int(k[first])
        k_end = int(k[-1]) + 1
        if not (cov.ended and k_end == (cov.steps_run or planned)):
            raise BagError(f"{bag.path}: cannot place the recorded fine points in time: "
                           f"{describe_missing(cov, params, topics)}, and the recording does "
                           "not reach the plant's end of the run")
        i = cov.fine_first + np.arange(y_fine_all.shape[0])
        keep = i >= first_step * N
        y_fine, t_fine = y_fine_all[keep], i[keep] * h
        y, t = y_all[first:], k[first:] * Ts
        complete_steps = k_end
        if y_fine.shape[0] < 2:
            raise BagError(f"{bag.path}: no fine points recorded after the last missing "
                           f"sample ({describe_missing(cov, params, topics)})")
    t_end = float(t_fine[-1])
    rms = metrics.rms_window(t_fine, y_fine, win)
    rms_sampled = metrics.rms_window(t, y, win, t_end=t_end)
    steps = complete_steps
    if cov.from_start and cov.input_first == 0:
        applied = _applied(u, steps) if u.size else np.zeros(0)
        at_u, at_du = _bound_shares(params, u, steps) if u.size else (None, None)
    else:
        # the recorded inputs u_(k+1), k = input_first ..; those applied are k + 1 < steps
        ku = (cov.input_first or 0) + np.arange(u.shape[0])
        applied = u[ku + 1 < steps] if u.size else np.zeros(0)
        at_u, at_du = _recorded_bound_shares(params, applied)
    out = {
        "bag": str(bag.path), "scenario": scenario_name(bag, params),
        "controller": controller_label(params),
        "sample_interval": Ts, "clock_mode": params["clock_mode"],
        "rms": rms, "rms_sampled": rms_sampled,
        "window": [max(0.0, t_end - win, float(t_fine[0])), t_end],
        "steps": int(steps if cov.from_start else y.shape[0]), "steps_planned": planned,
        # a run is complete when every planned step was recorded and the bag was closed
        "complete": bool(bag.complete and cov.complete and steps == planned),
        "bag_closed": bool(bag.complete),
    }
    out.update({
        "u_max_abs": float(np.max(np.abs(applied))) if applied.size else 0.0,
        "u_at_bound_share": at_u if at_u is not None else 0.0,
        "du_at_bound_share": at_du,
    })
    if source != f"metadata record {interfaces.SCENARIO_METADATA}":
        out["scenario_source"] = source
    if ns != "/":
        out["namespace"] = ns
    if y.ndim == 2:
        out["outputs"], out["inputs"] = y.shape[1], len(u_topics)
    if win > t_end + 1e-9 * max(1.0, t_end):
        out["window_note"] = f"window {win:g} s is longer than the recorded {t_end:g} s"
    elif t_end - win < float(t_fine[0]) - 1e-9 * max(1.0, t_end):
        out["window_note"] = (f"window cut to the recorded {t_end - float(t_fine[0]):g} s "
                              f"after the missing samples (from t = {float(t_fine[0]):g} s)")
    missing = describe_missing(cov, params, topics)
    if missing:
        out["missing"] = missing
        out["missing_steps"] = [list(r) for r in cov.missing]
    if not bag.complete or complete_steps < planned or missing:
        why = "bag has no summary (recording was cut off)" if not bag.complete else \
            ("run ended early" if cov.from_start and complete_steps < planned
             else "samples are missing")
        out["warning"] = (f"{bag.path}: {why}; " + (f"{missing}; " if missing else "")
                          + f"scored t = {float(t_fine[0]):g} .. {t_end:g} s "
                          f"({out['steps']} of {planned} steps)")
    stats = bag.stats_in(ns)
    plant = stats.get("plant_sim", {})
    if isinstance(plant, dict):
        for key in ("deadline_misses", "w_misses", "nonfinite_u", "nonfinite_w", "jitter_ms",
                    "steps_per_s"):
            if key in plant:
                out[key] = plant[key]
        if plant.get("event") == "abort":
            out["abort"] = plant.get("error", "aborted")
    for name in CONTROLLER_NODES:
        c = stats.get(name)
        if isinstance(c, dict):
            out["compute_ms"] = c.get("compute_ms")
            if "qp_status" in c:
                out["qp_status"] = c["qp_status"]
    out["params"] = params
    return out


def _recorded_bound_shares(params: dict, applied: np.ndarray):
    """:func:`_bound_shares` over recorded applied inputs whose predecessor may be missing:
    the moves between consecutive recorded inputs only."""
    if params["controller"] != "pcac" or not applied.size:
        return None, None
    u_b, du_b = params["u_max"], params["du_max"]
    moves = np.diff(applied, axis=0)
    at_u = float(np.mean(np.abs(applied) >= u_b * (1 - BOUND_RTOL)))
    at_du = float(np.mean(np.abs(moves) >= du_b * (1 - BOUND_RTOL))) if moves.size else None
    return at_u, at_du


# --- writing a bag from an in-process run ---------------------------------------------------
def write_run_bag(result, params: dict, path, *, scenario: str = "",
                  complete: bool = True, stats: dict | None = None,
                  namespace: str = "/") -> Path:
    """Write an in-process run (:class:`pcac_ros.core.engine.RunResult`) as a pcac_ros bag.

    The layout is the recorder's: metadata ``pcac_ros.scenario`` = ``params``; ``/clock`` and
    ``/pcac/y`` one message per sample (``y_k``, log time ``k T_s``), ``/pcac/u`` the controller's
    answers ``u_{k+1}`` (not for open loop), ``/pcac/y_intersample`` and ``/pcac/w`` every fine
    point ``i h`` from ``i = 0``; a vector signal one topic per channel (``/pcac/y_1 ..``), and
    every topic but ``/clock`` under ``namespace``. ``complete=False`` leaves the file without
    summary/footer, as a killed recorder does (messages up to the last chunk are readable).
    ``stats``: per-node statistics (node name -> dict) for the ``pcac_ros.stats`` record, as the
    nodes publish them (default: one ``engine`` entry).
    """
    path = Path(path)
    Ts, N = result.sample_interval, result.substeps
    h = Ts / N
    open_loop = params["controller"] == "open_loop"
    ch = run_channels(params, namespace)
    ys, us, ws, yfs = (ch[t] for t in (interfaces.Y, interfaces.U, interfaces.W,
                                       interfaces.Y_INTERSAMPLE))
    clock = interfaces.CLOCK
    writer = BagWriter(path, params, fsync=False, flush_interval_s=1e9)
    writer.add_metadata(RUN_METADATA, {"scenario": scenario or
                                       f"{controller_label(params)}_ts{Ts:g}",
                                       "source": "pcac_ros.offline.scoring.write_run_bag "
                                                 "(in-process)"})
    for topic in [clock, *ys, *([] if open_loop else us), *yfs, *ws]:
        writer.add_topic(topic)
    fine_ns = [int(round(i * h * 1e9)) for i in range(result.y_fine.shape[0])]
    write = writer.write
    y, u, y_fine, w_fine = (np.asarray(a, dtype=float).reshape(a.shape[0], -1) for a in
                            (result.y, result.u_command, result.y_fine, result.w_fine))

    def fine_point(i: int, t_ns: int) -> None:
        for j, topic in enumerate(yfs):
            write(topic, cdr_float64(float(y_fine[i, j])), t_ns)
        for j, topic in enumerate(ws):
            write(topic, cdr_float64(float(w_fine[i, j])), t_ns)

    # fine point 0 first, then per interval: y_k, u_{k+1}, then the interval's fine points
    fine_point(0, 0)
    for k in range(result.steps):
        t_ns = int(round(k * Ts * 1e9))
        write(clock, cdr_clock(t_ns), t_ns)
        for j, topic in enumerate(ys):
            write(topic, cdr_float64(float(y[k, j])), t_ns)
        if not open_loop:
            for j, topic in enumerate(us):
                write(topic, cdr_float64(float(u[k, j])), t_ns)
        for i in range(k * N + 1, (k + 1) * N + 1):
            fine_point(i, fine_ns[i])
    if complete:
        stats = stats if stats is not None else {"engine": {
            "node": "engine", "event": "end", "steps": result.steps,
            "clock_mode": params["clock_mode"], "source": "in-process"}}
        writer.close({STATS_METADATA: {k: json.dumps(v) for k, v in stats.items()}})
    else:
        writer.flush(force=True)
        writer._file.close()                 # noqa: SLF001 - no summary: a crashed recording
        writer._closed = True                # noqa: SLF001
    return path


# --- command line --------------------------------------------------------------------------
SCORE_COLUMNS = [
    ("scenario", "scenario"), ("controller", "controller"), ("T_s", "sample_interval"),
    ("mode", "clock_mode"), ("steps", "steps"), ("window", "window"),
    ("RMS intersample", "rms"), ("RMS sampled", "rms_sampled"), ("max|u|", "u_max_abs"),
    ("at |u| bound", "u_at_bound_share"), ("at |du| bound", "du_at_bound_share"),
    ("deadline misses", "deadline_misses"), ("jitter p99 ms", "jitter_p99_ms"),
    ("compute p99 ms", "compute_p99_ms"), ("bag", "bag"),
]


def _flat_row(r: dict) -> dict:
    row = dict(r)
    row["window"] = f"{r['window'][0]:g}-{r['window'][1]:g}"
    row["steps"] = f"{r['steps']}/{r['steps_planned']}"
    jit = r.get("jitter_ms")
    row["jitter_p99_ms"] = jit.get("p99") if isinstance(jit, dict) else None
    cm = r.get("compute_ms")
    row["compute_p99_ms"] = cm.get("p99") if isinstance(cm, dict) else None
    if r.get("clock_mode") != "realtime":
        row["deadline_misses"] = None       # lock-step has no deadline
        row["jitter_p99_ms"] = None
    return row


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def format_table(rows: list[dict]) -> str:
    flat = [_flat_row(r) for r in rows]
    cells = [[h for h, _ in SCORE_COLUMNS]] + [[_cell(f.get(k)) for _, k in SCORE_COLUMNS]
                                                for f in flat]
    widths = [max(len(c[i]) for c in cells) for i in range(len(SCORE_COLUMNS))]
    lines = ["  ".join(c[i].ljust(widths[i]) if i in (0, 1, 3, len(widths) - 1)
                       else c[i].rjust(widths[i]) for i in range(len(widths))) for c in cells]
    return "\n".join(lines)


def format_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    keys = ["scenario", "controller", "sample_interval", "clock_mode", "steps", "steps_planned",
            "window_start", "window_end", "rms", "rms_sampled", "u_max_abs", "u_at_bound_share",
            "du_at_bound_share", "deadline_misses", "jitter_p99_ms", "compute_p99_ms",
            "complete", "bag", "missing"]
    w.writerow(keys)
    for r in rows:
        f = _flat_row(r)
        f["steps"] = r["steps"]
        f["window_start"], f["window_end"] = r["window"]
        w.writerow(["" if f.get(k) is None else (repr(f[k]) if isinstance(f[k], float)
                                                  else f[k]) for k in keys])
    return buf.getvalue()


def _public(r: dict) -> dict:
    return {k: v for k, v in r.items() if k != "params"}


def cmd_score(args) -> int:
    from pcac_ros.base import (
        EXIT_FAILURE,
        EXIT_INCOMPLETE,
        EXIT_OK,
        EXIT_USAGE,
        CommandError,
        load_params,
    )
    if args.window is not None and not args.window > 0:
        raise CommandError(f"--window must be > 0, got {args.window:g}", EXIT_USAGE)
    fallback = load_params(args.config, None) if args.config else None
    rows, failed, incomplete = [], 0, 0
    for path in args.bags:
        try:
            r = score_bag(path, args.window, namespace=args.namespace, fallback=fallback)
        except BagError as exc:
            print(f"pcac-ros score: error: {exc}", file=sys.stderr)
            failed += 1
            continue
        if "missing" in r and not args.allow_incomplete:
            # an RMS over a shifted or shortened window must not pass for the run's score
            print(f"pcac-ros score: error: {r['bag']}: incomplete recording: {r['missing']} "
                  "(--allow-incomplete scores the recorded part)", file=sys.stderr)
            incomplete += 1
            continue
        if "warning" in r:
            print(f"pcac-ros score: warning: {r['warning']}", file=sys.stderr)
        rows.append(r)
    if rows:
        if args.json:
            print(json.dumps([_public(r) for r in rows]))
        elif args.csv:
            sys.stdout.write(format_csv(rows))
        else:
            print(format_table(rows))
    if failed:
        return EXIT_FAILURE
    return EXIT_INCOMPLETE if incomplete else EXIT_OK


def add_score_parser(sub):
    import argparse
    p = sub.add_parser("score", help="score recordings (MCAP or rosbag2 bags) from the bag alone",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Score pcac_ros recordings: RMS of the intersample output "
                       "and of the samples over the score window, max |u|, share of inputs at "
                       "a bound, deadline statistics of a real-time run. A bag is a pcac_ros "
                       "MCAP file, an MCAP file or directory written by rosbag2, or a rosbag2 "
                       "directory in sqlite3 storage; its scenario is its pcac_ros.scenario "
                       "record, else its recorded pcac/scenario topic, else --config.",
                       epilog="exit codes: 0 every bag scored; 1 a bag cannot be scored (the "
                       "others are still scored); 2 bad command line or --config; 4 a bag is "
                       "incomplete (samples, inputs or fine points missing: the message names "
                       "them, e.g. 'missing samples k = 0..109 (t = 0 .. 27.25 s) of 1600'; "
                       "--allow-incomplete scores it anyway). docs/bags.md")
    p.add_argument("bags", nargs="+", metavar="BAG", help="recording(s): .mcap, .db3 or a "
                                                         "rosbag2 directory")
    p.add_argument("--window", type=float, metavar="SECONDS",
                   help="RMS over the last SECONDS of the run (default: the scenario's "
                        "score_window)")
    p.add_argument("--namespace", metavar="NS",
                   help="score the run recorded under namespace NS (default: the one namespace "
                        "the bag's topics are in)")
    p.add_argument("--config", metavar="CONFIG.yaml",
                   help="the run's scenario file, used only for a bag that records no scenario "
                        "(no pcac_ros.scenario record, no pcac/scenario topic)")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="score a bag with missing samples anyway (exit 0); the output still "
                        "names what is missing (stderr warning, 'missing' in --json)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--json", action="store_true", help="print a JSON list, one object per bag")
    g.add_argument("--csv", action="store_true", help="print CSV, one row per bag")
    p.set_defaults(func=cmd_score)
