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

Exit codes: 0 ok; 1 a bag cannot be used (one line on stderr naming the file and what is
missing); 2 bad command line. Replay is :mod:`pcac_ros.offline.replay`.
"""
from __future__ import annotations

import csv
import io
import json
import sys
import warnings
from pathlib import Path

import numpy as np

from pcac_ros.core import interfaces
from pcac_ros.core.interfaces import RUN_METADATA
from pcac_ros.offline.bag import (STATS_METADATA, BagData, BagError, BagWriter, cdr_clock,
                                  cdr_float64, read_bag, require_topics)
from pcac_ros.core import metrics
from pcac_ros.core.grid import SampleGrid
from pcac_ros.core.record import decode_record
from pcac_ros.core.registry import CONTROLLER_NODES, controller_label
from pcac_ros.core.scenario import (ScenarioError, plant_disturbance_count, plant_input_count,
                                    plant_output_count)


#: relative tolerance for "at a bound" (the applied move is projected exactly onto the bounds)
BOUND_RTOL = 1e-9


# --- reading a recording ------------------------------------------------------------------
def scenario_from_bag(bag: BagData) -> dict:
    """Validated flat parameters of the run recorded in ``bag``."""
    raw = bag.scenario
    if not raw:
        raise BagError(f"{bag.path}: no scenario metadata record (pcac_ros.scenario): "
                       "not a pcac_ros recording")
    try:
        return decode_record(raw)
    except ScenarioError as exc:
        raise BagError(f"{bag.path}: scenario metadata is invalid: {exc}") from None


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


def run_channels(params: dict, namespace: str = "/") -> dict[str, list[str]]:
    """The bag topics of each signal of a run: ``{default topic: [channel topics]}``."""
    counts = {interfaces.Y: plant_output_count(params), interfaces.U: plant_input_count(params),
              interfaces.W: plant_disturbance_count(params),
              interfaces.Y_INTERSAMPLE: plant_output_count(params)}
    return {t: [interfaces.in_namespace(c, namespace) for c in interfaces.channel_topics(t, n)]
            for t, n in counts.items()}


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


def score_bag(path, window: float | None = None, *, bag: BagData | None = None,
              namespace: str | None = None) -> dict:
    """Score one bag. Raises :class:`BagError` with a one-line message for unusable files.

    ``rms``: intersample RMS of ``y(t)`` over the last ``window`` seconds (default the scenario's
    ``score_window``) of the recorded part; ``rms_sampled``: RMS of the samples ``y_k`` in that
    window (both of the Euclidean norm for p > 1). A bag without summary (crashed recorder) is
    scored up to its last complete sample interval and gets a ``warning``. ``u_max_abs`` and
    the bound shares are over the applied inputs ``u_0 = 0, u_1 .. u_{K-1}`` of every channel
    (the last command ``u_K`` is never applied), so they equal ``pcac-ros sim`` for a lock-step
    bag. ``namespace``: where the run's topics are (default: found, :func:`run_namespace`).
    """
    bag = bag or load_bag(path)
    params = scenario_from_bag(bag)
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
    complete_steps = min((y_fine_all.shape[0] - 1) // N, y_all.shape[0], planned)
    if complete_steps < 1:
        raise BagError(f"{bag.path}: not one complete sample interval recorded "
                       f"({y_fine_all.shape[0]} of {N + 1} fine points of the first interval "
                       f"on {', '.join(topics[interfaces.Y_INTERSAMPLE])}, {y_all.shape[0]} "
                       f"samples on {', '.join(topics[interfaces.Y])})")
    y_fine = y_fine_all[:complete_steps * N + 1]
    y = y_all[:complete_steps]
    t_fine = np.arange(y_fine.shape[0]) * h          # the engine's grid, bit for bit
    t = np.arange(y.shape[0]) * Ts
    t_end = float(t_fine[-1])
    win = params["score_window"] if window is None else float(window)
    if not win > 0:
        raise BagError(f"{bag.path}: --window must be > 0, got {win:g}")
    rms = metrics.rms_window(t_fine, y_fine, win)
    rms_sampled = metrics.rms_window(t, y, win, t_end=t_end)
    u_topics = topics[interfaces.U]
    u = signal_values(bag, u_topics) if all(c in bag.topics for c in u_topics) else np.zeros(0)
    steps = complete_steps
    applied = _applied(u, steps) if u.size else np.zeros(0)
    at_u, at_du = _bound_shares(params, u, steps) if u.size else (None, None)
    out = {
        "bag": str(bag.path), "scenario": scenario_name(bag, params),
        "controller": controller_label(params),
        "sample_interval": Ts, "clock_mode": params["clock_mode"],
        "rms": rms, "rms_sampled": rms_sampled, "window": [max(0.0, t_end - win), t_end],
        "steps": int(steps), "steps_planned": planned,
        # a run is complete when every planned step was recorded and the bag was closed
        "complete": bool(bag.complete and steps == planned), "bag_closed": bool(bag.complete),
        "u_max_abs": float(np.max(np.abs(applied))) if applied.size else 0.0,
        "u_at_bound_share": at_u if at_u is not None else 0.0,
        "du_at_bound_share": at_du,
    }
    if ns != "/":
        out["namespace"] = ns
    if y.ndim == 2:
        out["outputs"], out["inputs"] = y.shape[1], len(u_topics)
    if win > t_end + 1e-9 * max(1.0, t_end):
        out["window_note"] = f"window {win:g} s is longer than the recorded {t_end:g} s"
    if not bag.complete or complete_steps < planned:
        why = "bag has no summary (recording was cut off)" if not bag.complete else \
            "run ended early"
        out["warning"] = (f"{bag.path}: {why}; scored up to t = {t_end:g} s "
                          f"({complete_steps} of {planned} steps)")
    stats = bag.stats if isinstance(bag.stats, dict) else {}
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
                                       "source": "pcac_ros.offline.scoring.write_run_bag (in-process)"})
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
            "complete", "bag"]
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
    from pcac_ros.base import EXIT_FAILURE, EXIT_OK, EXIT_USAGE, CommandError
    if args.window is not None and not args.window > 0:
        raise CommandError(f"--window must be > 0, got {args.window:g}", EXIT_USAGE)
    rows, failed = [], 0
    for path in args.bags:
        try:
            r = score_bag(path, args.window, namespace=args.namespace)
        except BagError as exc:
            print(f"pcac-ros score: error: {exc}", file=sys.stderr)
            failed += 1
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
    return EXIT_FAILURE if failed else EXIT_OK


def add_score_parser(sub):
    p = sub.add_parser("score", help="score recordings (MCAP bags) from the bag alone",
                       description="Score pcac_ros recordings: RMS of the intersample output "
                       "and of the samples over the score window, max |u|, share of inputs at "
                       "a bound, deadline statistics of a real-time run. Exit 1 if a bag "
                       "cannot be scored (the others are still scored).")
    p.add_argument("bags", nargs="+", metavar="BAG.mcap", help="recording(s)")
    p.add_argument("--window", type=float, metavar="SECONDS",
                   help="RMS over the last SECONDS of the run (default: the scenario's "
                        "score_window)")
    p.add_argument("--namespace", metavar="NS",
                   help="score the run recorded under namespace NS (default: the one namespace "
                        "the bag's topics are in)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--json", action="store_true", help="print a JSON list, one object per bag")
    g.add_argument("--csv", action="store_true", help="print CSV, one row per bag")
    p.set_defaults(func=cmd_score)
