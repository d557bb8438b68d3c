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

from pcac_ros.core.mpc import STATUSES

from .sweeps import NYQUIST_TS, Grids

FIG3_COLUMNS = ["sample_interval", "controller", "alpha", "grid", "status", "spectral_radius",
                "rms", "rms_sampled", "rms_open_loop"]
FIG4_COLUMNS = (["controller", "sample_interval", "star", "finite", "rms", "rms_sampled",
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
    fig, axes = plt.subplots(1, len(sample_intervals), figsize=(5.2 * len(sample_intervals), 4.4),
                             squeeze=False)
    rows = []
    for ax, ts in zip(axes[0], sample_intervals):
        ol = open_loop[(float(ts), wn0)]["rms"]
        rows.append({"sample_interval": ts, "controller": "open_loop", "grid": "reference",
                     "status": "stable", "rms": ol, "rms_open_loop": ol})
        tops = []
        for ctrl, color, label in (("lqg", "tab:blue", "LQG"),
                                   ("lqg_im", "tab:red", "LQG + internal model")):
            recs = sorted((r for r in lqg if r["sample_interval"] == ts and r["controller"] == ctrl
                           and r["grid"] == "sweep"), key=lambda r: r["alpha"])
            a = np.array([r["alpha"] for r in recs])
            y = np.array([r["rms"] if r["status"] == "stable" else np.nan for r in recs])
            ax.semilogy(a, y, color=color, lw=1.2, label=label)
            uns = a[[r["status"] == "unstable" for r in recs]]
            bad = a[[r["status"] == "design_failed" for r in recs]]
            tops.append((uns, bad, color, label))
            for r in lqg:
                if r["sample_interval"] == ts and r["controller"] == ctrl:
                    rows.append({**r, "rms_open_loop": ol})
        if pcac is not None:
            recs = sorted((r for r in pcac if r["sample_interval"] == ts), key=lambda r: r["alpha"])
            if recs:
                ax.semilogy([r["alpha"] for r in recs], [r["rms"] for r in recs], "k-o", ms=3,
                            lw=1.2, label="PCAC (true plant w_n = 2 pi / alpha)")
        ax.axhline(ol, color="0.5", ls="--", lw=1, label="open loop")
        ylo, yhi = ax.get_ylim()
        for j, (uns, bad, color, label) in enumerate(tops):
            yk = yhi * (0.75 ** j)
            if uns.size:
                ax.plot(uns, np.full(uns.size, yk), "x", color=color, ms=3,
                        label=f"{label}: unstable closed loop")
            if bad.size:
                ax.plot(bad, np.full(bad.size, yk * 0.6), "v", color=color, ms=4,
                        label=f"{label}: design failed")
        ax.set_ylim(ylo, yhi * 1.5)
        ax.axvline(1.0, color="0.8", lw=0.8, zorder=0)
        ax.set_xlabel("alpha (model peak frequency / true peak frequency)")
        ax.set_ylabel("RMS position, last 100 s (intersample)")
        ax.set_title(f"T_s = {ts:g} s/step")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6.5, loc="best", framealpha=0.6)
    title = "Fig. 3: LQG with and without internal model vs modal-frequency error" \
        if pcac is None else "fig3-pcac: PCAC vs true-plant frequency error, LQG overlaid"
    fig.suptitle(title)
    fig.tight_layout()
    png = _save(fig, plt, out / f"{name}.png")
    csv_path = write_csv(out / f"{csv_name or name}.csv", FIG3_COLUMNS, rows)
    return {"png": png, "csv": csv_path}


def _qp_split(st: dict) -> dict:
    """Steps per QP outcome of :data:`pcac_ros.core.mpc.STATUSES`; an unknown one counts as
    ``fallback``."""
    out = {f"qp_{k}": int(st.get(k, 0)) for k in STATUSES}
    out["qp_fallback"] += int(sum(st.values())) - sum(out.values())
    return out


def figure4(out: Path, grids: Grids, pcac: dict, open_loop: dict, lqg_stars: list,
            wn0: float) -> dict:
    """Fig. 4: PCAC RMS vs sample interval, with the LQG + internal model stars.

    Returns
    -------
    dict
        ``png`` and ``csv`` paths and the CSV's ``rows``.
    """
    plt = _plt()
    ts_grid = grids.pcac_ts_grid()
    rows = []
    for ts in ts_grid:
        r = pcac[(ts, wn0)]
        rows.append({**_qp_split(r["qp_status"]), "controller": "pcac", "sample_interval": ts,
                     "star": ts in grids.star_ts,
                     **{k: r[k] for k in ("finite", "rms", "rms_sampled", "max_abs_y", "u_max_abs",
                                          "u_at_bound_share", "du_at_bound_share", "steps",
                                          "substeps")},
                     "rms_open_loop": open_loop[(ts, wn0)]["rms"]})
    for r in lqg_stars:
        rows.append({"controller": "lqg_im", "sample_interval": r["sample_interval"], "star": True,
                     "rms": r["rms"], "rms_sampled": r["rms_sampled"],
                     "rms_open_loop": open_loop[(r["sample_interval"], wn0)]["rms"]})
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    p = [r for r in rows if r["controller"] == "pcac"]
    ax.loglog([r["sample_interval"] for r in p], [r["rms"] for r in p], "k-", lw=1.2,
              label="PCAC (no prior model)")
    ax.loglog([r["sample_interval"] for r in p], [r["rms_open_loop"] for r in p], "--",
              color="0.5", lw=1, label="open loop")
    st = [r for r in p if r["star"]]
    ax.loglog([r["sample_interval"] for r in st], [r["rms"] for r in st], "k*", ms=12,
              label="PCAC at the Fig. 3 sample intervals")
    lq = [r for r in rows if r["controller"] == "lqg_im"]
    ax.loglog([r["sample_interval"] for r in lq], [r["rms"] for r in lq], "r*", ms=12,
              label="LQG + internal model (alpha = 1)")
    bad = [r["sample_interval"] for r in p if not (r["finite"] and math.isfinite(r["rms"]))]
    if bad:
        ax.plot(bad, np.full(len(bad), ax.get_ylim()[1]), "rx", ms=9, mew=2, clip_on=False,
                label="PCAC run diverged (non-finite)")
    ax.axvline(NYQUIST_TS, color="tab:blue", lw=1, label="T_s = 0.5 s (no aliasing below)")
    ticks = [t for t in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5)
             if ts_grid[0] * 0.99 <= t <= ts_grid[-1] * 1.01]
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:g}" for t in ticks])
    ax.minorticks_off()
    ax.set_xlabel("sample interval T_s [s/step]")
    ax.set_ylabel("RMS position, last 100 s (intersample)")
    ax.set_title("Fig. 4: PCAC RMS vs sample interval")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    png = _save(fig, plt, out / "fig4.png")
    csv_path = write_csv(out / "fig4.csv", FIG4_COLUMNS, rows)
    return {"png": png, "csv": csv_path, "rows": rows}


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
    fig, ax = plt.subplots(figsize=(5.8, 5.8))
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="0.6", lw=1)
    ax.plot(np.real(poles), np.imag(poles), "x", color="tab:blue", ms=8, mew=1.5, label="poles")
    ax.plot(np.real(zeros), np.imag(zeros), "o", mfc="none", color="tab:red", ms=8, mew=1.5,
            label="zeros")
    ax.plot([0, 1.15 * math.cos(angle)], [0, 1.15 * math.sin(angle)], ":", color="tab:green")
    ax.plot([math.cos(angle)], [math.sin(angle)], "*", color="tab:green", ms=12,
            label=f"disturbance: angle w_p T_s = {angle:.4f} rad")
    lim = max(1.3, float(np.max(np.abs(np.concatenate([poles, zeros])))) * 1.05)
    lim = min(lim, 3.0)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.85", lw=0.8, zorder=0)
    ax.axvline(0, color="0.85", lw=0.8, zorder=0)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title(f"Fig. 6: model identified by PCAC, T_s = {ts:g} s (end of run)", fontsize=10)
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(True, alpha=0.3)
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
