"""The figures: their CSV files (written and read back) and their plots.

Each ``figureN`` function writes ``<name>.png`` (matplotlib, Agg) and ``<name>.csv`` with the
numbers it plots. Floats are written in ``repr`` form so that :func:`read_csv` gives them back
bit for bit; the claims are judged from these files (:mod:`.claims`).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from pcac_ros.core.qp_status import STATUSES

from .sweeps import N_HAT_RULES, NYQUIST_TS, Grids, SweepResults

FIG3_COLUMNS = ["sample_interval", "controller", "alpha", "grid", "status", "spectral_radius",
                "rms", "rms_sampled", "rms_open_loop"]
FIG4_COLUMNS = (["controller", "sample_interval", "star", "n_hat_rule", "model_order", "member",
                 "theta0", "finite", "rms", "rms_sampled",
                 "rms_open_loop", "max_abs_y", "u_max_abs", "u_at_bound_share",
                 "du_at_bound_share", "steps", "substeps"]
                + [f"qp_{s}" for s in STATUSES])
FIG5_COLUMNS = ["sample_interval", "kind", "t", "y"]
FIG6_COLUMNS = ["kind", "real", "imag", "modulus", "angle"]
FIG3P_COLUMNS = ["sample_interval", "alpha", "natural_frequency", "disturbance_frequency",
                 "finite", "rms", "rms_sampled", "rms_open_loop", "max_abs_y", "u_max_abs",
                 "u_at_bound_share", "du_at_bound_share", "steps"]


# --- CSV -----------------------------------------------------------------------------------
def _csv_value(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return "" if v is None else str(v)


def write_csv(path: Path, columns: list[str], rows: list[dict]) -> Path:
    """Write ``rows`` as CSV with ``columns`` (a missing value is an empty field)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([_csv_value(r.get(c)) for c in columns])
    return path


def read_csv(path) -> list[dict]:
    """Rows of a CSV written by :func:`write_csv`, numbers as float where they parse."""
    out = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            conv = {}
            for k, v in row.items():
                try:
                    conv[k] = float(v)
                except ValueError:
                    conv[k] = v
            out.append(conv)
    return out


# --- plots ---------------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, plt, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure3(out: Path, lqg: list, open_loop: dict, wn0: float, sample_intervals,
            name: str = "fig3", pcac: list | None = None, csv_name: str | None = None) -> dict:
    """Fig. 3 (and the panels of fig3-pcac): RMS vs alpha, one panel per ``T_s``.

    LQG with and without the internal model, unstable closed loops and failed designs marked,
    the open loop for reference; with ``pcac`` (fig3-pcac rows) the PCAC curve overlaid.

    Returns
    -------
    dict
        ``png`` and ``csv`` paths.
    """
    plt = _plt()
    sample_intervals = list(sample_intervals)
    ncol = len(sample_intervals)
    fig = plt.figure(figsize=(5.2 * ncol, 5.0))
    # the unstable / failed alphas go on a thin strip of their own above each panel: drawn on
    # the RMS axis they would sit at some height that reads as an RMS value
    gs = fig.add_gridspec(2, ncol, height_ratios=[1, 6.5], hspace=0.04)
    rows = []
    for col, ts in enumerate(sample_intervals):
        ax = fig.add_subplot(gs[1, col])
        strip = fig.add_subplot(gs[0, col], sharex=ax)
        ol = open_loop[(float(ts), wn0)]["rms"]
        rows.append({"sample_interval": ts, "controller": "open_loop", "grid": "reference",
                     "status": "stable", "rms": ol, "rms_open_loop": ol})
        for lane, (ctrl, color, label) in enumerate((("lqg", "tab:blue", "LQG"),
                                                     ("lqg_im", "tab:red", "LQG + IM"))):
            recs = sorted((r for r in lqg if r["sample_interval"] == ts and r["controller"] == ctrl
                           and r["grid"] == "sweep"), key=lambda r: r["alpha"])
            a = np.array([r["alpha"] for r in recs])
            y = np.array([r["rms"] if r["status"] == "stable" else np.nan for r in recs])
            ax.semilogy(a, y, color=color, lw=1.2,
                        label="LQG + internal model" if ctrl == "lqg_im" else label)
            uns = a[[r["status"] == "unstable" for r in recs]]
            bad = a[[r["status"] == "design_failed" for r in recs]]
            yl = 1 - lane
            strip.plot(uns, np.full(uns.size, yl), "|", color=color, ms=7, mew=1.2,
                       label=f"{label}: unstable" if uns.size else None)
            strip.plot(bad, np.full(bad.size, yl), "v", color=color, ms=4,
                       label=f"{label}: design failed" if bad.size else None)
            for r in lqg:
                if r["sample_interval"] == ts and r["controller"] == ctrl:
                    rows.append({**r, "rms_open_loop": ol})
        strip.set_ylim(-0.7, 1.7)
        strip.set_yticks([1, 0])
        strip.set_yticklabels(["LQG", "LQG + IM"], fontsize=7)
        strip.tick_params(axis="x", labelbottom=False)
        strip.grid(True, axis="x", alpha=0.3)
        strip.axvline(1.0, color="0.8", lw=0.8, zorder=0)
        strip.set_title(f"T_s = {ts:g} s/step\nstrip: alphas with an unstable closed loop (|) "
                        f"or a failed design (v)", fontsize=9)
        if pcac is not None:
            recs = sorted((r for r in pcac if r["sample_interval"] == ts), key=lambda r: r["alpha"])
            if recs:
                ax.semilogy([r["alpha"] for r in recs], [r["rms"] for r in recs], "k-o", ms=3,
                            lw=1.2, label="PCAC (true plant w_n = 2 pi / alpha)")
        ax.axhline(ol, color="0.5", ls="--", lw=1, label="open loop")
        ax.axvline(1.0, color="0.8", lw=0.8, zorder=0)
        ax.set_xlabel("alpha (model peak frequency / true peak frequency)")
        ax.set_ylabel("RMS position, last 100 s (intersample)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6.5, loc="best", framealpha=0.6)
    title = "Fig. 3: LQG with and without internal model vs modal-frequency error" \
        if pcac is None else "fig3-pcac: PCAC vs true-plant frequency error, LQG overlaid"
    fig.suptitle(title)
    fig.subplots_adjust(left=0.08 if ncol > 1 else 0.18, right=0.98, top=0.85, bottom=0.1,
                        wspace=0.28)
    png = _save(fig, plt, out / f"{name}.png")
    csv_path = write_csv(out / f"{csv_name or name}.csv", FIG3_COLUMNS, rows)
    return {"png": png, "csv": csv_path}


def _qp_split(st: dict) -> dict:
    """Steps per QP outcome of :data:`pcac_ros.core.qp_status.STATUSES`; an unknown one counts as
    ``fallback``."""
    out = {f"qp_{k}": int(st.get(k, 0)) for k in STATUSES}
    out["qp_fallback"] += int(sum(st.values())) - sum(out.values())
    return out


def _band(rows: list[dict]) -> tuple[float, float, float]:
    """Median, min and max RMS of an ensemble's members (a non-finite RMS counts as +inf)."""
    v = np.array([r["rms"] if math.isfinite(r["rms"]) else math.inf for r in rows])
    return float(np.median(v)), float(np.min(v)), float(np.max(v))


def figure4(out: Path, grids: Grids, res: SweepResults, open_loop: dict | None = None,
            lqg_stars: list | None = None) -> dict:
    """Fig. 4: PCAC RMS vs sample interval, with the LQG + internal model stars.

    Two n_hat rules (:data:`.sweeps.N_HAT_RULES`): the paper's fixed n_hat = 20 and the window
    rule n_hat = max(20, ceil(window_seconds / T_s)). Each has ``grids.ensemble`` members per
    T_s (theta_0 scaled by 1 + 1e-6 j); the curve is their median, the band their min-max.

    Returns
    -------
    dict
        ``png`` and ``csv`` paths, the CSV's ``rows`` and the plotted ``bands``:
        ``(rule, T_s) -> (median, min, max)`` of the members' RMS.
    """
    plt = _plt()
    open_loop = res.open_loop if open_loop is None else open_loop
    lqg_stars = res.stars if lqg_stars is None else lqg_stars
    wn0 = res.wn0
    ts_grid = grids.pcac_ts_grid()
    rows = []
    for rule in N_HAT_RULES:
        for ts in ts_grid:
            n = grids.model_order(rule, ts, res.base_order)
            for j in range(grids.ensemble):
                r = res.pcac_run(ts, wn0, n, j)
                rows.append({**_qp_split(r["qp_status"]), "controller": "pcac",
                             "sample_interval": ts, "star": ts in grids.star_ts,
                             "n_hat_rule": rule, "model_order": n, "member": j,
                             **{k: r[k] for k in ("theta0", "finite", "rms", "rms_sampled",
                                                  "max_abs_y", "u_max_abs", "u_at_bound_share",
                                                  "du_at_bound_share", "steps", "substeps")},
                             "rms_open_loop": open_loop[(ts, wn0)]["rms"]})
    for r in lqg_stars:
        rows.append({"controller": "lqg_im", "sample_interval": r["sample_interval"], "star": True,
                     "rms": r["rms"], "rms_sampled": r["rms_sampled"],
                     "rms_open_loop": open_loop[(r["sample_interval"], wn0)]["rms"]})
    fig, ax = plt.subplots(figsize=(11.5, 5.4))
    K = grids.ensemble
    styles = {"paper": ("k", "-", "0.55", f"PCAC, n_hat = {res.base_order} (paper)"),
              "window": ("tab:orange", "--", "tab:orange",
                         f"PCAC, n_hat = max({res.base_order}, ceil({grids.window_seconds:g} s "
                         f"/ T_s))")}
    bands = {}
    for rule in N_HAT_RULES:
        color, ls, band_color, label = styles[rule]
        p = [r for r in rows if r["controller"] == "pcac" and r["n_hat_rule"] == rule]
        med = [_band([r for r in p if r["sample_interval"] == ts]) for ts in ts_grid]
        bands.update(((rule, ts), m) for ts, m in zip(ts_grid, med))
        ax.loglog(ts_grid, [m[0] for m in med], ls, color=color, lw=1.3,
                  label=label + (f": median of {K}" if K > 1 else ""), zorder=3)
        if K > 1:
            ax.fill_between(ts_grid, [m[1] for m in med], [min(m[2], 1e300) for m in med],
                            color=band_color, alpha=0.25 if rule == "paper" else 0.2, lw=0,
                            label=f"{label}: min-max of {K} (theta_0 x (1 + 1e-6 j))",
                            zorder=1)
        if rule == "paper":
            st = [(ts, m[0]) for ts, m in zip(ts_grid, med) if ts in grids.star_ts]
            ax.loglog([t for t, _ in st], [v for _, v in st], "k*", ms=12,
                      label="PCAC (paper) at the Fig. 3 sample intervals", zorder=4)
        bad = sorted({r["sample_interval"] for r in p
                      if not (r["finite"] and math.isfinite(r["rms"]))})
        if bad:
            ax.plot(bad, np.full(len(bad), ax.get_ylim()[1]), "x", color=color, ms=9, mew=2,
                    clip_on=False, label=f"{label}: a member diverged (non-finite)")
    ax.loglog(ts_grid, [open_loop[(ts, wn0)]["rms"] for ts in ts_grid], ":", color="0.4",
              lw=1.2, label="open loop")
    lq = [r for r in rows if r["controller"] == "lqg_im"]
    ax.loglog([r["sample_interval"] for r in lq], [r["rms"] for r in lq], "r*", ms=12,
              label="LQG + internal model (alpha = 1)")
    ax.axvline(NYQUIST_TS, color="tab:blue", lw=1, label="T_s = 0.5 s (no aliasing below)")
    ticks = [t for t in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5)
             if ts_grid[0] * 0.99 <= t <= ts_grid[-1] * 1.01]
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:g}" for t in ticks])
    ax.minorticks_off()
    ax.set_xlabel("sample interval T_s [s/step]")
    ax.set_ylabel(f"RMS position, last {grids.score_window:g} s (intersample)")
    ax.set_title("Fig. 4: PCAC RMS vs sample interval")
    ax.grid(True, which="both", alpha=0.3)
    # outside the axes: inside, it would cover the diverging runs at small T_s
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    png = _save(fig, plt, out / "fig4.png")
    csv_path = write_csv(out / "fig4.csv", FIG4_COLUMNS, rows)
    return {"png": png, "csv": csv_path, "rows": rows, "bands": bands}


def figure5(out: Path, grids: Grids, pcac: dict, wn0: float) -> dict:
    """Fig. 5: position vs time under PCAC, whole run and score window, per ``T_s``.

    Returns
    -------
    dict
        ``png`` and ``csv`` paths.
    """
    plt = _plt()
    tss = list(grids.fig5_ts)
    fig, axes = plt.subplots(len(tss), 2, figsize=(12, 2.6 * len(tss)), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 2]})
    rows = []
    for (ax, az), ts in zip(axes, tss):
        s = pcac[(float(ts), wn0)]["series"]
        t_end = float(s["t_fine"][-1])
        for a, lo in ((ax, -np.inf), (az, t_end - grids.score_window)):
            mf, ms = s["t_fine"] >= lo - 1e-9, s["t"] >= lo - 1e-9
            a.plot(s["t_fine"][mf], s["y_fine"][mf], "-", color="tab:blue", lw=0.6,
                   label="y(t), intersample")
            a.plot(s["t"][ms], s["y"][ms], ".", color="k", ms=2 if ts < 1 else 5,
                   label="samples y_k")
            a.grid(True, alpha=0.3)
        ax.set_title(f"T_s = {ts:g} s/step (PCAC), whole run", fontsize=10)
        az.set_title(f"T_s = {ts:g} s/step, score window (last {grids.score_window:g} s)",
                     fontsize=10)
        ax.set_ylabel("position")
        ax.legend(fontsize=7, loc="upper right")
        rows += [{"sample_interval": ts, "kind": "intersample", "t": t, "y": y}
                 for t, y in zip(s["t_fine"].tolist(), s["y_fine"].tolist())]
        rows += [{"sample_interval": ts, "kind": "sample", "t": t, "y": y}
                 for t, y in zip(s["t"].tolist(), s["y"].tolist())]
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.suptitle("Fig. 5: position vs time under PCAC")
    fig.tight_layout()
    png = _save(fig, plt, out / "fig5.png")
    csv_path = write_csv(out / "fig5.csv", FIG5_COLUMNS, rows)
    return {"png": png, "csv": csv_path}


def figure6(out: Path, grids: Grids, pcac: dict, wn0: float, wp: float) -> dict:
    """Fig. 6: pole-zero map of the model PCAC identified, with the disturbance point.

    Returns
    -------
    dict
        ``png`` and ``csv`` paths.
    """
    plt = _plt()
    ts = float(grids.fig6_ts)
    model = pcac[(ts, wn0)]["model"]
    poles, zeros = model["poles"], model["zeros"]
    angle = wp * ts
    rows = [{"kind": kind, "real": float(np.real(z)), "imag": float(np.imag(z)),
             "modulus": float(abs(z)), "angle": float(np.angle(z))}
            for kind, zs in (("pole", poles), ("zero", zeros)) for z in zs]
    rows.append({"kind": "disturbance", "real": math.cos(angle), "imag": math.sin(angle),
                 "modulus": 1.0, "angle": angle})
    d = complex(math.cos(angle), math.sin(angle))
    # the zoom: the pole nearest the disturbance point and the zero nearest that pole (the pair
    # claim 5 is about), which the disturbance marker covers at full scale
    p_near = min(poles, key=lambda z: abs(z - d)) if len(poles) else d
    z_near = min(zeros, key=lambda z: abs(z - p_near)) if len(zeros) else p_near
    half = min(max(1.6 * max(abs(p_near - d), abs(z_near - d)), 0.03), 0.3)
    fig, (ax, az) = plt.subplots(1, 2, figsize=(11.0, 5.6))
    th = np.linspace(0, 2 * np.pi, 2000)
    for a_, big in ((ax, True), (az, False)):
        a_.plot(np.cos(th), np.sin(th), color="0.6", lw=1, label="unit circle" if big else None)
        a_.plot(np.real(poles), np.imag(poles), "x", color="tab:blue", ms=8 if big else 11,
                mew=1.5, label="poles", zorder=4)
        a_.plot(np.real(zeros), np.imag(zeros), "o", mfc="none", color="tab:red",
                ms=8 if big else 11, mew=1.5, label="zeros", zorder=4)
        a_.plot([0, 1.15 * math.cos(angle)], [0, 1.15 * math.sin(angle)], ":", color="tab:green")
        # at full scale the star would cover the pole/zero pair: a small open marker instead
        a_.plot([d.real], [d.imag], "*" if big else "+", color="tab:green",
                ms=9 if big else 14, mew=1.5, mfc="none", zorder=3,
                label=f"disturbance e^(j w_p T_s), w_p T_s = {angle:.4f} rad")
        a_.set_aspect("equal")
        a_.set_xlabel("Re")
        a_.set_ylabel("Im")
        a_.grid(True, alpha=0.3)
    lim = max(1.3, float(np.max(np.abs(np.concatenate([poles, zeros])))) * 1.05)
    lim = min(lim, 3.0)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.axhline(0, color="0.85", lw=0.8, zorder=0)
    ax.axvline(0, color="0.85", lw=0.8, zorder=0)
    ax.set_title(f"Fig. 6: model identified by PCAC, T_s = {ts:g} s (end of run)", fontsize=10)
    ax.legend(fontsize=7.5, loc="lower left")
    az.set_xlim(d.real - half, d.real + half)
    az.set_ylim(d.imag - half, d.imag + half)
    az.set_title(f"zoom +-{half:.3g} around the disturbance point: pole |p| = {abs(p_near):.4f}"
                 f",\nnearest zero {abs(z_near - p_near):.4f} away", fontsize=9)
    ax.indicate_inset_zoom(az, edgecolor="0.3")
    fig.tight_layout()
    png = _save(fig, plt, out / "fig6.png")
    csv_path = write_csv(out / "fig6.csv", FIG6_COLUMNS, rows)
    return {"png": png, "csv": csv_path}


def figure3_pcac(out: Path, grids: Grids, lqg: list, pcac: dict, open_loop: dict,
                 wn0: float) -> dict:
    """fig3-pcac: PCAC against true plants with ``w_n = w_n0 / alpha``, LQG overlaid.

    Returns
    -------
    dict
        ``png``, ``csv`` (the PCAC runs, ``fig3_pcac.csv``) and ``lqg_csv`` (the overlaid
        LQG sweep, ``fig3_pcac_lqg.csv``) paths and the PCAC ``rows``.
    """
    rows = []
    for ts in grids.pcac_alpha_ts:
        for a in grids.pcac_alphas:
            key = (float(ts), wn0 / float(a))
            r = pcac[key]
            rows.append({**{k: r[k] for k in FIG3P_COLUMNS if k in r}, "alpha": float(a),
                         "rms_open_loop": open_loop[key]["rms"]})
    tss = set(map(float, grids.pcac_alpha_ts))
    f = figure3(out, [r for r in lqg if r["sample_interval"] in tss], open_loop, wn0,
                grids.pcac_alpha_ts, name="fig3_pcac", pcac=rows, csv_name="fig3_pcac_lqg")
    csv_path = write_csv(out / "fig3_pcac.csv", FIG3P_COLUMNS, rows)
    return {"png": f["png"], "csv": csv_path, "lqg_csv": f["csv"], "rows": rows}


# --- identification (the diagnostic of claim 4 below T_s = 0.016) -------------------------
IDENT_COLUMNS = ["case", "sample_interval", "model_order", "n_hat_rule", "kind", "snapshot",
                 "step", "t", "lag", "tau", "value"]
#: Per-step series of identification.csv (kind -> key of the identification_point result).
_IDENT_SERIES = {"y": "y", "u": "u", "lambda": "lam", "g": "g", "z": "z"}


def _case_name(ts: float, rule: str, n: int) -> str:
    return f"T_s={ts:g} n_hat={n} ({rule})"


def identification_rows(points: dict) -> list[dict]:
    """The rows of ``identification.csv`` from ``{(T_s, rule): identification_point}``.

    Kinds: ``u_max`` and ``horizon`` (one row each), ``true_step`` (``lag`` 0 .. ell, ``tau =
    lag T_s``), ``model_step`` (per ``snapshot``: its ``step`` and time ``t``, ``lag``, ``tau``)
    and the per-step series ``y``, ``u`` (applied), ``lambda``, ``g`` (F-test statistic),
    ``z`` (a-priori residual).
    """
    rows = []
    for (ts, rule), p in points.items():
        base = {"case": _case_name(ts, rule, p["model_order"]), "sample_interval": ts,
                "model_order": p["model_order"], "n_hat_rule": rule}
        rows.append({**base, "kind": "u_max", "value": p["u_max"]})
        rows.append({**base, "kind": "horizon", "value": p["horizon"]})
        rows += [{**base, "kind": "true_step", "lag": i, "tau": i * ts, "value": v}
                 for i, v in enumerate(p["true_step"].tolist())]
        for j, sn in enumerate(p["snapshots"]):
            rows += [{**base, "kind": "model_step", "snapshot": j, "step": sn["step"],
                      "t": sn["t"], "lag": i, "tau": i * ts, "value": v}
                     for i, v in enumerate(sn["model_step"].tolist())]
        t = p["t"].tolist()
        for kind, key in _IDENT_SERIES.items():
            rows += [{**base, "kind": kind, "step": k, "t": tk, "value": v}
                     for k, (tk, v) in enumerate(zip(t, p[key].tolist()))]
    return rows


def identification_points(rows: list[dict]) -> dict:
    """``{(T_s, rule): point}`` read back from ``identification.csv`` rows, with the keys
    :func:`pcac_ros.offline.identification.mechanism` uses."""
    out: dict = {}
    for r in rows:
        key = (r["sample_interval"], r["n_hat_rule"])
        p = out.setdefault(key, {"sample_interval": r["sample_interval"],
                                 "model_order": int(r["model_order"]), "true_step": [],
                                 "snapshots": {}, **{k: [] for k in _IDENT_SERIES.values()},
                                 "t": []})
        kind = r["kind"]
        if kind == "u_max":
            p["u_max"] = r["value"]
        elif kind == "horizon":
            p["horizon"] = int(r["value"])
        elif kind == "true_step":
            p["true_step"].append(r["value"])
        elif kind == "model_step":
            sn = p["snapshots"].setdefault(int(r["snapshot"]), {"step": int(r["step"]),
                                                                "t": r["t"], "model_step": []})
            sn["model_step"].append(r["value"])
        elif kind in _IDENT_SERIES:
            p[_IDENT_SERIES[kind]].append(r["value"])
            if kind == "y":
                p["t"].append(r["t"])
    for p in out.values():
        p["snapshots"] = [{**sn, "model_step": np.array(sn["model_step"])}
                          for _, sn in sorted(p["snapshots"].items())]
        for k in ("true_step", "t", *_IDENT_SERIES.values()):
            p[k] = np.array(p[k], dtype=float)
    return out


def figure_identification(out: Path, grids: Grids, points: dict) -> dict:
    """The identification diagnostic: model vs true step response, VRF trace, u and y.

    One column per case ``(T_s, n_hat rule)``. Rows: (1) the true sampled step response over
    the horizon and the model's at six of the snapshots; (2) the model's step response at the
    horizon end at every snapshot, against the true one; (3) ``lambda_k`` and the F-test
    statistic ``g_k`` (forgetting acts only while ``g_k > 0``); (4) ``u_k`` and ``y_k``.

    Returns
    -------
    dict
        ``png``, ``csv`` paths and the CSV ``rows``.
    """
    from pcac_ros.offline.identification import mechanism
    plt = _plt()
    keys = list(points)
    fig, axes = plt.subplots(4, len(keys), figsize=(5.6 * len(keys), 13.5), squeeze=False)
    cmap = plt.get_cmap("viridis")
    for col, key in enumerate(keys):
        ts, rule = key
        p = points[key]
        m = mechanism(p)
        ell = p["horizon"]
        tau = np.arange(ell + 1) * ts
        a1, a2, a3, a4 = axes[:, col]
        snaps = p["snapshots"]
        pick = sorted({round(i * (len(snaps) - 1) / 5) for i in range(6)})
        for i in pick:
            sn = snaps[i]
            a1.plot(tau, sn["model_step"], "-", color=cmap(i / max(1, len(snaps) - 1)), lw=1,
                    label=f"model at t = {sn['t']:.4g} s")
        a1.plot(tau, p["true_step"], "k-", lw=2.2, label="true plant (ZOH, sampled)")
        a1.axhline(0, color="0.6", lw=0.8)
        a1.set_xlabel(f"time after a unit step of u [s] (horizon ell T_s = {ell * ts:g} s)")
        a1.set_ylabel("step response y_k [position per unit u]")
        a1.set_title(f"T_s = {ts:g} s, n_hat = {p['model_order']} ({rule}): window "
                     f"n_hat T_s = {p['model_order'] * ts:.3g} s", fontsize=9.5)
        a1.legend(fontsize=6.5)
        a1.grid(True, alpha=0.3)
        st = np.array([sn["t"] for sn in snaps])
        ends = np.array([sn["model_step"][-1] for sn in snaps])
        wrong = np.sign(ends) == -np.sign(p["true_step"][-1])
        a2.plot(st[~wrong], ends[~wrong], "o", color="tab:green", ms=4,
                label="model, same sign as the true plant")
        a2.plot(st[wrong], ends[wrong], "o", color="tab:red", ms=4,
                label=f"model, opposite sign ({m['end_negative']} of {m['snapshots']})")
        a2.axhline(p["true_step"][-1], color="k", lw=1.5,
                   label=f"true plant: {p['true_step'][-1]:.4g}")
        # the mean over the horizon is what the MPC's cost sees; its sign is the stronger test
        means = np.array([np.mean(sn["model_step"][1:]) for sn in snaps])
        true_mean = float(np.mean(p["true_step"][1:]))
        bad_mean = np.sign(means) == -np.sign(true_mean)
        a2.plot(st, means, "s", mfc="none", color="0.35", ms=4,
                label=f"model, mean over the horizon (opposite sign in {int(bad_mean.sum())})")
        a2.axhline(true_mean, color="k", ls="--", lw=1,
                   label=f"true plant, mean over the horizon: {true_mean:.4g}")
        a2.axhline(0, color="0.6", lw=0.8)
        a2.set_xlabel("snapshot time t [s]")
        a2.set_ylabel(f"step response at the horizon end ({ell * ts:g} s) / mean")
        a2.legend(fontsize=6.5)
        a2.grid(True, alpha=0.3)
        a3.plot(p["t"], p["lam"], "-", color="tab:blue", lw=1, label="lambda_k (VRF)")
        a3.set_ylabel("forgetting factor lambda_k", color="tab:blue")
        a3.set_xlabel("t [s]")
        a3.grid(True, alpha=0.3)
        lo = float(np.nanmin(p["lam"])) if np.isfinite(p["lam"]).any() else 1.0
        a3.set_ylim(min(lo, 0.99) - 0.002, 1.002)
        a3b = a3.twinx()
        a3b.plot(p["t"], p["g"], "-", color="tab:purple", lw=0.7, label="F-test statistic g_k")
        a3b.axhline(0, color="tab:purple", ls=":", lw=1, label="g = 0 (forgetting when above)")
        a3b.set_ylabel("g_k", color="tab:purple")
        h1, l1 = a3.get_legend_handles_labels()
        h2, l2 = a3b.get_legend_handles_labels()
        first = m["first_forgetting_t"]
        a3.set_title("forgetting: " + ("never (g_k <= 0 throughout)" if not math.isfinite(first)
                                       else f"first at t = {first:.4g} s, {m['forgetting_steps']}"
                                       f" steps with lambda < 1"), fontsize=9)
        a3.legend(h1 + h2, l1 + l2, fontsize=6.5, loc="lower left")
        a4.plot(p["t"], p["u"], "-", color="tab:orange", lw=0.6, label="u_k (applied)")
        a4.axhline(p["u_max"], color="tab:orange", ls=":", lw=1)
        a4.axhline(-p["u_max"], color="tab:orange", ls=":", lw=1, label="|u| bound")
        a4.set_ylabel("input u_k", color="tab:orange")
        a4.set_xlabel("t [s]")
        a4.grid(True, alpha=0.3)
        a4b = a4.twinx()
        a4b.plot(p["t"], p["y"], "-", color="k", lw=0.8, label="y_k (samples)")
        a4b.set_ylabel("position y_k")
        tb = m["t_bound_from"]
        if math.isfinite(tb):
            a4.axvline(tb, color="tab:red", lw=1, ls="--", label="u held at its bound from here")
        a4.set_title(f"u at its bound {100 * m['bound_share']:.3g} % of steps"
                     + (f"; held there from t = {tb:.4g} s" if math.isfinite(tb) else ""),
                     fontsize=9)
        h1, l1 = a4.get_legend_handles_labels()
        h2, l2 = a4b.get_legend_handles_labels()
        a4.legend(h1 + h2, l1 + l2, fontsize=6.5, loc="upper left")
    fig.suptitle("Identification diagnostic: PCAC's model over its horizon vs the true plant, "
                 "and VRF forgetting", fontsize=11)
    fig.tight_layout()
    png = _save(fig, plt, out / "identification.png")
    rows = identification_rows(points)
    csv_path = write_csv(out / "identification.csv", IDENT_COLUMNS, rows)
    return {"png": png, "csv": csv_path, "rows": rows}
