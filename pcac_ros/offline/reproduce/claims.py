"""The paper's claims: fixed criteria, verdicts judged from the figures' CSV files, summary.md.

A claim is judged from the rows of the CSV its figure wrote (:func:`.figures.read_csv`), so a
verdict follows from the files alone, whether the figure was computed in this call or in an
earlier one into the same folder. The thresholds are fixed here, never tuned to the data;
docs/reproduction.md states and explains them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .sweeps import NYQUIST_TS, PAPER_TS, Grids

SUPPRESS_FRACTION = 0.10      # "suppresses" / "rejects well": RMS < 10 % of the open-loop RMS
NEAR_ALPHA = 0.05             # "near alpha = 1": |alpha - 1| <= 0.05
NEAR_CIRCLE = 0.05            # "near the unit circle": | 1 - |p| | < 0.05
NEAR_ANGLE = 0.10             # "at angle ~ w_p T_s": |angle - w_p T_s| < 0.1 rad
NEAR_ZERO = 0.10              # "a zero near it": |z - p| < 0.1

NOT_EVALUATED = "NOT EVALUATED"


@dataclass
class Claim:
    """One of the paper's claims with its criterion, verdict and the numbers behind it.

    Attributes
    ----------
    number, text, criterion
        As in :data:`CLAIM_TEXT`.
    verdict : str
        ``HOLDS``, ``DOES NOT HOLD`` or ``NOT EVALUATED``.
    numbers : list of str
        Lines of evidence.
    source : str
        The CSV file of an earlier call the claim was judged from ("" if computed now).
    """

    number: int
    text: str
    criterion: str
    verdict: str = NOT_EVALUATED
    numbers: list = field(default_factory=list)
    source: str = ""

    @property
    def holds(self) -> bool | None:
        """True / False for a verdict, None if not evaluated."""
        return {"HOLDS": True, "DOES NOT HOLD": False}.get(self.verdict)


CLAIM_TEXT = {
    1: ("With alpha = 1 the internal model improves LQG at T_s = 0.05 and 0.25 s.",
        "At alpha = 1 exactly, both closed loops stable and RMS(LQG + IM) < RMS(LQG), at "
        "T_s = 0.05 and at T_s = 0.25."),
    2: ("The improvement is largest near alpha = 1.",
        f"At T_s = 0.05 and 0.25, the improvement ratio RMS(LQG) / RMS(LQG + IM), over the "
        f"alphas where both closed loops are stable, is largest at an alpha with "
        f"|alpha - 1| <= {NEAR_ALPHA}."),
    3: ("At T_s = 5 s both LQG designs reject poorly.",
        f"At T_s = 5, no alpha (stable closed loop) gives LQG or LQG + IM an RMS below "
        f"{SUPPRESS_FRACTION:.0%} of the open-loop RMS (the same 'rejects well' bar PCAC is "
        f"held to in claim 4)."),
    4: ("PCAC, with no prior model, suppresses the disturbance for T_s both below and above "
        "0.5 s and stays bounded everywhere.",
        f"Suppresses: RMS < {SUPPRESS_FRACTION:.0%} of the open-loop RMS at the same T_s; HOLDS "
        f"if that is true at every Fig. 3 sample interval on the grid (0.05, 0.25, 5) and at "
        f"least at one grid T_s < 0.5 and one > 0.5 (the share on each side is reported). "
        f"Bounded: at every grid T_s the RMS and max |y(t)| are finite and the RMS is below the "
        f"open-loop RMS."),
    5: ("The model identified at T_s = 0.25 has a pole near the unit circle at angle ~ pi/2 "
        "with a zero near it.",
        f"At the end of the T_s = 0.25 run: some pole p with |1 - |p|| < {NEAR_CIRCLE} and "
        f"|angle(p) - w_p T_s| < {NEAR_ANGLE} rad, and a zero z with |z - p| < {NEAR_ZERO} for "
        f"such a pole."),
}


def new_claim(n: int) -> Claim:
    """Claim ``n``, not evaluated."""
    text, crit = CLAIM_TEXT[n]
    return Claim(n, text, crit)


def _pct(x: float) -> str:
    return f"{100 * x:.3g} %"


def _verdict(ok: bool) -> str:
    return "HOLDS" if ok else "DOES NOT HOLD"


def _pick(lqg, ts, ctrl, grid="sweep"):
    return sorted((r for r in lqg if r["sample_interval"] == ts and r["controller"] == ctrl
                   and r["grid"] == grid), key=lambda r: r["alpha"])


def claims_from_lqg(rows: list[dict]) -> list[Claim]:
    """Claims 1-3 from the rows of ``fig3.csv``.

    Parameters
    ----------
    rows : list of dict
        The LQG records and the open-loop reference row of each sample interval.

    Returns
    -------
    list of Claim
        Claims 1 and 2 (evaluated if T_s = 0.05 and 0.25 are present) and 3 (if T_s = 5 is).
    """
    c1, c2, c3 = new_claim(1), new_claim(2), new_claim(3)
    lqg = [r for r in rows if r["controller"] in ("lqg", "lqg_im")]
    open_loop = {r["sample_interval"]: r["rms"] for r in rows if r["controller"] == "open_loop"}
    tss = {r["sample_interval"] for r in lqg}
    if {0.05, 0.25} <= tss:
        ok = True
        for ts in (0.05, 0.25):
            a = _pick(lqg, ts, "lqg", "alpha1")[0]
            b = _pick(lqg, ts, "lqg_im", "alpha1")[0]
            good = a["status"] == b["status"] == "stable" and b["rms"] < a["rms"]
            ok &= good
            c1.numbers.append(f"T_s = {ts:g}: RMS LQG = {a['rms']:.4g} ({a['status']}, rho = "
                              f"{a['spectral_radius']:.6f}), LQG + IM = {b['rms']:.4g} "
                              f"({b['status']}, rho = {b['spectral_radius']:.6f}); ratio "
                              f"{a['rms'] / b['rms']:.3g}")
        c1.verdict = _verdict(ok)
        ok2 = True
        for ts in (0.05, 0.25):
            A, B = _pick(lqg, ts, "lqg"), _pick(lqg, ts, "lqg_im")
            both = [(x["alpha"], x["rms"] / y["rms"]) for x, y in zip(A, B)
                    if x["status"] == y["status"] == "stable"]
            if not both:
                ok2 = False
                c2.numbers.append(f"T_s = {ts:g}: no alpha with both closed loops stable")
                continue
            al, ratio = max(both, key=lambda t: t[1])
            near = [r for a_, r in both if abs(a_ - 1) <= NEAR_ALPHA]
            far = [r for a_, r in both if abs(a_ - 1) > NEAR_ALPHA]
            ok2 &= abs(al - 1) <= NEAR_ALPHA
            c2.numbers.append(
                f"T_s = {ts:g}: largest ratio {ratio:.4g} at alpha = {al:.4f}; median ratio "
                f"{np.median(near) if near else float('nan'):.4g} for |alpha - 1| <= "
                f"{NEAR_ALPHA}, {np.median(far) if far else float('nan'):.4g} elsewhere "
                f"({len(both)} of {len(A)} alphas with both stable)")
        c2.verdict = _verdict(ok2)
    if 5.0 in tss:
        ol = open_loop[5.0]
        ok3 = True
        for ctrl in ("lqg", "lqg_im"):
            recs = _pick(lqg, 5.0, ctrl) + _pick(lqg, 5.0, ctrl, "alpha1")
            stable = [r for r in recs if r["status"] == "stable"]
            a1 = _pick(lqg, 5.0, ctrl, "alpha1")[0]
            if stable:
                best = min(stable, key=lambda r: r["rms"])
                ok3 &= best["rms"] >= SUPPRESS_FRACTION * ol
                best_txt = (f"best RMS {best['rms']:.4g} at alpha = {best['alpha']:.4f} "
                            f"({_pct(best['rms'] / ol)} of open loop)")
            else:
                best_txt = "no stable closed loop"
            n_uns = sum(r["status"] == "unstable" for r in recs)
            n_bad = sum(r["status"] == "design_failed" for r in recs)
            c3.numbers.append(
                f"{'LQG + IM' if ctrl == 'lqg_im' else 'LQG'}: RMS at alpha = 1 = "
                f"{a1['rms']:.4g} ({a1['status']}, {_pct(a1['rms'] / ol)} of open loop); "
                f"{best_txt}; {n_uns} unstable, {n_bad} failed designs of {len(recs)}")
        c3.numbers.append(f"open-loop RMS at T_s = 5: {ol:.4g}")
        c3.verdict = _verdict(ok3)
    return [c1, c2, c3]


def _rule(r: dict) -> str:
    """The n_hat rule of a fig4.csv row (a file from before the window rule: ``paper``)."""
    v = r.get("n_hat_rule")
    return v if isinstance(v, str) and v else "paper"


def fig4_members(rows: list[dict], rule: str = "paper") -> dict[float, list[dict]]:
    """The PCAC rows of ``fig4.csv`` with n_hat ``rule``, grouped by T_s (sorted), every
    ensemble member (a file from before the ensemble has one member per T_s)."""
    out: dict[float, list[dict]] = {}
    for r in rows:
        if r["controller"] == "pcac" and _rule(r) == rule:
            out.setdefault(r["sample_interval"], []).append(r)
    return dict(sorted(out.items()))


def _rms(r: dict) -> float:
    return r["rms"] if math.isfinite(r["rms"]) else math.inf


def _judge4(members: dict[float, list[dict]], by: str) -> dict:
    """Claim 4's criterion on grouped rows; ``by`` = ``every`` (every member must meet it) or
    ``median`` (the median member's RMS and max |y| are judged)."""
    sup, bnd = {}, {}
    for ts, ms in members.items():
        ol = ms[0]["rms_open_loop"]
        if by == "every":
            sup[ts] = all(_rms(r) < SUPPRESS_FRACTION * ol for r in ms)
            bnd[ts] = all(math.isfinite(r["rms"]) and math.isfinite(r["max_abs_y"])
                          and r["rms"] < ol for r in ms)
        else:
            med = float(np.median([_rms(r) for r in ms]))
            my = float(np.median([r["max_abs_y"] for r in ms]))
            sup[ts] = med < SUPPRESS_FRACTION * ol
            bnd[ts] = math.isfinite(med) and math.isfinite(my) and med < ol
    below = [t for t in sup if t < NYQUIST_TS]
    above = [t for t in sup if t > NYQUIST_TS]
    paper = [t for t in PAPER_TS if t in sup]
    ok = (all(sup[t] for t in paper) and any(sup[t] for t in below)
          and any(sup[t] for t in above) and all(bnd.values()))
    return {"ok": ok, "sup": sup, "bounded": bnd, "below": below, "above": above,
            "paper": paper}


def _stats(ms: list[dict]) -> tuple[float, float, float]:
    v = [_rms(r) for r in ms]
    return float(np.median(v)), min(v), max(v)


def _holds_from(j: dict) -> float | None:
    """Smallest grid T_s from which on every T_s is suppressed and bounded (None: not even at
    the largest)."""
    good = None
    for ts in sorted(j["sup"], reverse=True):
        if not (j["sup"][ts] and j["bounded"][ts]):
            break
        good = ts
    return good


def claim4(rows: list[dict], open_loop_max_abs_y: dict | None = None) -> Claim:
    """Claim 4 from the rows of ``fig4.csv``.

    Parameters
    ----------
    rows : list of dict
        The PCAC rows with the paper's n_hat (``n_hat_rule = paper``) are judged: every ensemble
        member of every grid sample interval must meet the criterion (the members differ only by
        a 1e-6 relative change of theta_0, so a claim about the controller must not depend on
        which of them ran). The median's verdict and the window rule's are reported beside it.
    open_loop_max_abs_y : dict, optional
        ``T_s -> max |y(t)|`` of the open loop, quoted next to PCAC's when known (fig4.csv
        does not hold it).
    """
    c = new_claim(4)
    members = fig4_members(rows, "paper")
    K = max(len(ms) for ms in members.values())
    j = _judge4(members, "every")
    c.verdict = _verdict(j["ok"])
    for ts in j["paper"]:
        ms = members[ts]
        med, lo, hi = _stats(ms)
        ol = ms[0]["rms_open_loop"]
        spread = "" if len(ms) == 1 else f" (members {lo:.4g} .. {hi:.4g})"
        ol_y = ("" if open_loop_max_abs_y is None else
                f" (open loop {open_loop_max_abs_y[ts]:.4g})")
        c.numbers.append(f"T_s = {ts:g}: RMS {'median ' if len(ms) > 1 else ''}{med:.4g}{spread}"
                         f" = {_pct(med / ol)} of open loop {ol:.4g} "
                         f"({'suppressed' if j['sup'][ts] else 'NOT suppressed'}); "
                         f"max |y(t)| over the whole run "
                         f"{max(r['max_abs_y'] for r in ms):.4g}{ol_y}")
    tss = list(members)
    c.numbers.append(f"grid: {len(tss)} sample intervals in [{tss[0]:g}, {tss[-1]:g}] s"
                     + ("" if tss[0] <= 0.01 and tss[-1] >= 5.0 else
                        " (narrower than the paper's [0.01, 5]: the verdict covers this range "
                        "only)"))
    if K > 1:
        jm = _judge4(members, "median")
        c.numbers.append(f"ensemble: {K} runs per T_s, theta_0 scaled by 1 + 1e-6 j (j = 0 .. "
                         f"{K - 1}); the verdict needs every member to meet the criterion; by "
                         f"the median member it would be {_verdict(jm['ok'])}")
        wide = max(members.items(), key=lambda kv: _stats(kv[1])[2] / _stats(kv[1])[1]
                   if _stats(kv[1])[1] > 0 else math.inf)
        _, lo, hi = _stats(wide[1])
        c.numbers.append(f"largest member spread: RMS {lo:.4g} .. {hi:.4g} (x {hi / lo:.3g}) at "
                         f"T_s = {wide[0]:g}")
    sup = j["sup"]
    c.numbers.append(f"suppressed at {sum(sup[t] for t in j['below'])} of {len(j['below'])} grid "
                     f"T_s < 0.5 and {sum(sup[t] for t in j['above'])} of {len(j['above'])} grid "
                     f"T_s > 0.5")
    ratio = [(ts, max(_rms(r) / r["rms_open_loop"] for r in ms)) for ts, ms in members.items()]
    worst = max(ratio, key=lambda t: t[1])
    c.numbers.append(f"largest RMS / open loop on the grid: {_pct(worst[1])} at T_s = "
                     f"{worst[0]:g}; all finite and below open loop: {all(j['bounded'].values())}")
    notsup = [f"{ts:g}" for ts in sup if not sup[ts]]
    if notsup:
        c.numbers.append("not suppressed at T_s = " + ", ".join(notsup))
    start = _holds_from(j)
    if start is not None and start > tss[0]:
        c.numbers.append(f"with the paper's n_hat every member is suppressed and bounded from "
                         f"T_s = {start:g} to {tss[-1]:g}")
    window = fig4_members(rows, "window")
    if window:
        jw = _judge4(window, "every")
        changed = [(ts, int(ms[0]["model_order"])) for ts, ms in window.items()
                   if int(ms[0]["model_order"]) != int(members[ts][0]["model_order"])]
        txt = ", ".join(f"{ts:g} (n_hat {n}: RMS {_stats(window[ts])[0]:.4g}"
                        + (f", members {_stats(window[ts])[1]:.4g} .. {_stats(window[ts])[2]:.4g}"
                           if len(window[ts]) > 1 else "") + ")" for ts, n in changed)
        notw = [f"{ts:g}" for ts in jw["sup"] if not (jw["sup"][ts] and jw["bounded"][ts])]
        c.numbers.append(
            "window rule (fig4.csv n_hat_rule = window, n_hat = max(20, ceil(W / T_s))), "
            "the same criterion: "
            f"{_verdict(jw['ok'])}"
            + (f"; it changes n_hat at T_s = {txt}" if changed else
               "; it changes n_hat at no grid T_s (all runs are the paper's)")
            + ("; not suppressed or not bounded at T_s = " + ", ".join(notw) if notw else
               "; every member suppressed and bounded at every grid T_s"))
    return c


def claim5(rows: list[dict]) -> Claim:
    """Claim 5 from the rows of ``fig6.csv`` (poles, zeros and the disturbance point)."""
    c = new_claim(5)
    (disturbance,) = [r for r in rows if r["kind"] == "disturbance"]
    angle = disturbance["angle"]
    poles = [complex(r["real"], r["imag"]) for r in rows if r["kind"] == "pole"]
    zeros = [complex(r["real"], r["imag"]) for r in rows if r["kind"] == "zero"]
    near = [p for p in poles if p.imag >= 0 and abs(1 - abs(p)) < NEAR_CIRCLE
            and abs(np.angle(p) - angle) < NEAR_ANGLE]
    best = min(poles, key=lambda p: abs(abs(np.angle(p)) - angle) + abs(1 - abs(p)))
    c.numbers.append(f"w_p T_s = {angle:.4f} rad; {len(poles)} poles, {len(zeros)} zeros")
    c.numbers.append(f"pole closest to the disturbance point: |p| = {abs(best):.4f}, angle "
                     f"{abs(np.angle(best)):.4f} rad")
    ok = False
    for p in near:
        dz = min(abs(z - p) for z in zeros) if len(zeros) else math.inf
        zbest = min(zeros, key=lambda z: abs(z - p)) if len(zeros) else None
        c.numbers.append(f"pole |p| = {abs(p):.4f}, angle {np.angle(p):.4f} rad: nearest "
                         f"zero at distance {dz:.4f}" + (f" (|z| = {abs(zbest):.4f}, angle "
                                                          f"{np.angle(zbest):.4f} rad)"
                                                          if zbest is not None else ""))
        ok |= dz < NEAR_ZERO
    if not near:
        c.numbers.append("no pole meets the unit-circle and angle criterion")
    c.verdict = _verdict(ok)
    return c


# --- summary.md ----------------------------------------------------------------------------
def write_summary(out: Path, figures, data: dict, wn0: float, wp: float) -> Path:
    """Write ``summary.md``: the claims, the key numbers of this call, sweeps and files.

    Parameters
    ----------
    out : Path
        The output folder.
    figures : list of str
        The figures computed in this call.
    data : dict
        What :func:`reproduce` collected (grids, claims, sweeps, files, ...).
    wn0, wp : float
        Nominal natural and peak-amplification frequency [rad/s].
    """
    g: Grids = data["grids"]
    ol = data["open_loop"]
    read_back = sorted({c.source for c in data["claims"] if c.source})
    L = ["# pcac_ros reproduction summary", "",
         f"Figures: {', '.join(figures)}; grid `{g.name}`; runs of {g.duration:g} s, RMS of the "
         f"intersample output y(t) over the last {g.score_window:g} s. Computed on "
         f"{data['where']} in {data['timing']['total_s']:.1f} s."
         + ("" if not read_back else " Claims also judged from files of an earlier call in "
            "this folder: " + ", ".join(f"`{s}`" for s in read_back) + "."), "",
         "Criteria and their fixed thresholds are in docs/reproduction.md; they are constants "
         "of pcac_ros/offline/reproduce/claims.py, not tuned to the data.", "", "## Claims", "",
         "| # | claim | verdict |", "| --- | --- | --- |"]
    for c in data["claims"]:
        L.append(f"| {c.number} | {c.text} | **{c.verdict}** |")
    L.append("")
    for c in data["claims"]:
        L += [f"### Claim {c.number}: {c.verdict}", "", c.text, "", f"Criterion: {c.criterion}",
              ""]
        if c.source:
            L += [f"Judged from `{c.source}`, written to this folder by an earlier call.", ""]
        if c.numbers:
            L += [f"- {n}" for n in c.numbers]
        else:
            L.append("- not evaluated: this folder has no data for it (its figure was not "
                     "requested, or not on a grid with the sample intervals it needs)")
        L.append("")
    L += mechanism_section(out)
    L += ["## Key numbers", ""]
    base_ts = sorted({k[0] for k in ol if k[1] == wn0})
    shown = [ts for ts in base_ts if ts in PAPER_TS]
    if shown:
        L += ["Open-loop RMS (nominal plant): " + ", ".join(
            f"T_s = {ts:g}: {ol[(ts, wn0)]['rms']:.4g}" for ts in shown) + ".", ""]
    lqg = data.get("lqg") or []

    def cnt(recs) -> str:
        return (f"{sum(r['status'] == 'unstable' for r in recs)} / "
                f"{sum(r['status'] == 'design_failed' for r in recs)}")
    if lqg:
        L += ["| T_s | LQG RMS (alpha=1) | LQG+IM RMS (alpha=1) | LQG unstable / failed | "
              "LQG+IM unstable / failed | alphas |", "| --- | --- | --- | --- | --- | --- |"]
        for ts in sorted({r["sample_interval"] for r in lqg}):
            a = _pick(lqg, ts, "lqg", "alpha1")[0]
            b = _pick(lqg, ts, "lqg_im", "alpha1")[0]
            A, B = _pick(lqg, ts, "lqg"), _pick(lqg, ts, "lqg_im")
            L.append(f"| {ts:g} | {a['rms']:.4g} ({a['status']}) | {b['rms']:.4g} "
                     f"({b['status']}) | {cnt(A)} | {cnt(B)} | {len(A)} |")
        L.append("")
    rows = data.get("fig4_rows")
    if rows:
        paper, window = fig4_members(rows, "paper"), fig4_members(rows, "window")
        K = max(len(ms) for ms in paper.values())
        L += ["| T_s | PCAC RMS | PCAC / open loop | LQG+IM RMS (alpha=1) | max abs u | "
              "share at abs u bound |", "| --- | --- | --- | --- | --- | --- |"]
        lq = {r["sample_interval"]: r["rms"] for r in rows if r["controller"] == "lqg_im"}
        for ts, ms in paper.items():
            r = ms[0]
            if r["star"] in (True, "true"):
                L.append(f"| {ts:g} | {r['rms']:.4g} | "
                         f"{_pct(r['rms'] / r['rms_open_loop'])} | "
                         f"{lq.get(ts, float('nan')):.4g} | "
                         f"{r['u_max_abs']:.3g} | {_pct(r['u_at_bound_share'])} |")
        allr = [_rms(r) for ms in paper.values() for r in ms]
        L += ["", f"Member 0 (the unperturbed run) above. Fig. 4 grid: {len(paper)} sample "
              f"intervals in [{min(paper):g}, {max(paper):g}] s; PCAC RMS from {min(allr):.4g} to "
              f"{max(allr):.4g}.", ""]
        L += ["### Fig. 4 per T_s: ensemble and window rule", "",
              f"{K} run(s) per T_s and rule (member j: theta_0 scaled by 1 + 1e-6 j); median "
              f"[min, max] of the RMS. Window rule: n_hat = max(20, ceil(W / T_s)), "
              f"W = {g.window_seconds:g} s.", "",
              "| T_s | open loop | paper n_hat | paper RMS median [min, max] | window n_hat | "
              "window RMS median [min, max] |", "| --- | --- | --- | --- | --- | --- |"]
        for ts, ms in paper.items():
            med, lo, hi = _stats(ms)
            w = window.get(ts)
            wtxt = "| | " if not w else (f"| {int(w[0]['model_order'])} | "
                                         f"{_stats(w)[0]:.4g} [{_stats(w)[1]:.4g}, "
                                         f"{_stats(w)[2]:.4g}] |")
            L.append(f"| {ts:g} | {ms[0]['rms_open_loop']:.4g} | {int(ms[0]['model_order'])} | "
                     f"{med:.4g} [{lo:.4g}, {hi:.4g}] {wtxt}")
        L.append("")
    prow = data.get("fig3_pcac")
    if prow:
        L += ["## Beyond the paper: fig3-pcac", "",
              "PCAC against true plants whose modal frequency is off: w_n = 2 pi / alpha "
              "(alpha = assumed / true frequency, as for LQG in Fig. 3), disturbance at that "
              "plant's peak frequency, PCAC unchanged (it uses no model).", "",
              "| T_s | alphas | suppressed (< 10 % of open loop) | largest PCAC RMS (alpha) | "
              "median PCAC RMS | LQG+IM stable alphas (of the Fig. 3 grid) |",
              "| --- | --- | --- | --- | --- | --- |"]
        for ts in g.pcac_alpha_ts:
            rr = [r for r in prow if r["sample_interval"] == ts]
            sup = sum(r["rms"] < SUPPRESS_FRACTION * r["rms_open_loop"] for r in rr)
            worst = max(rr, key=lambda r: r["rms"] if math.isfinite(r["rms"]) else math.inf)
            B = _pick(lqg, float(ts), "lqg_im")
            L.append(f"| {ts:g} | {len(rr)} | {sup} | {worst['rms']:.4g} ({worst['alpha']:g}) | "
                     f"{np.median([r['rms'] for r in rr]):.4g} | "
                     f"{sum(r['status'] == 'stable' for r in B)} of {len(B)} |")
        L.append("")
    L += ["## Sweeps", "", "| sweep | runs | tasks | wall s | runs/s |",
          "| --- | --- | --- | --- | --- |"]
    for s in data.get("sweeps", []):
        L.append(f"| {s['desc']} | {s['runs']} | {s['tasks']} | {s['wall_s']:.1f} | "
                 f"{s['runs'] / s['wall_s'] if s['wall_s'] > 0 else float('inf'):.1f} |")
    L += ["", "## Files", ""] + [f"- `{Path(f).name}`" for f in data["files"]] + [""]
    path = out / "summary.md"
    path.write_text("\n".join(L))
    return path


def mechanism_section(out: Path) -> list[str]:
    """Markdown lines on claim 4 below T_s = 0.016, from ``identification.csv`` in ``out``
    (none if the file is absent; a line with the error if it cannot be read)."""
    from pcac_ros.offline.identification import mechanism

    from .figures import identification_points, read_csv
    path = out / "identification.csv"
    if not path.is_file():
        return []
    L = ["## Claim 4 below T_s = 0.016: the mechanism (`identification.csv`)", ""]
    try:
        points = identification_points(read_csv(path))
        found = {k: mechanism(p) for k, p in points.items()}
    except (OSError, KeyError, IndexError, ValueError, TypeError) as exc:
        return L + [f"- `identification.csv` could not be read: {type(exc).__name__}: {exc}", ""]
    L += ["Instrumented PCAC runs (the first seconds of the Fig. 4 run of the same T_s and "
          "n_hat). The model's step response over the horizon comes from theta at evenly "
          "spaced snapshots, through the block observable realization; the true one is the "
          "ZOH-sampled plant's. Forgetting acts only while the F-test statistic g_k > 0.", "",
          "| T_s | n_hat (window n_hat T_s) | run | true step response at horizon end | model's "
          "median | snapshots with the wrong sign at the horizon end / summed over the horizon "
          "| u held at its bound from | share of steps at the bound | first forgetting (g > 0) "
          "| median abs z / abs y (second half) |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for (ts, rule), m in found.items():
        p = points[(ts, rule)]
        n = p["model_order"]
        tb = m["t_bound_from"]
        ff = m["first_forgetting_t"]
        L.append(f"| {ts:g} | {n} ({rule}, {n * ts:.3g} s) | {p['t'][-1] + ts:g} s | "
                 f"{m['true_end']:.4g} | {m['end_median']:.4g} | {m['end_negative']} / "
                 f"{m['sum_negative']} of {m['snapshots']} | "
                 f"{f'{tb:.4g} s' if math.isfinite(tb) else 'not held at the end'} | "
                 f"{_pct(m['bound_share'])} | {f'{ff:.4g} s' if math.isfinite(ff) else 'never'} | "
                 f"{m['residual_ratio']:.3g} |")
    L += ["", "Where the model's step response over the horizon has the opposite sign to the "
          "plant's, the MPC pushes u the wrong way; the residuals stay small (the model "
          "predicts one step ahead), so the F-test does not trigger forgetting and nothing "
          "corrects the model. docs/reproduction.md discusses the numbers.", ""]
    return L
