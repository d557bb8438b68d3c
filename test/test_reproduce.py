"""``pcac-ros reproduce``: figure files, CSV data against independent recomputation, the
claims' verdicts against the numbers (also from the CSV files of an earlier call), and
Dask == local processes.

The sweeps use small grids (Fig. 3 with the quick 61 alphas, Fig. 4 at four sample intervals)
to keep the module short.
"""
from __future__ import annotations

import filecmp
import math
import re
import shutil
import sys

import numpy as np
import pytest

from pcac_ros import cli
from pcac_ros.core import engine, linear_loop
from pcac_ros.core.controller import OpenLoop
from pcac_ros.core.lqg import LQGController, design_for_paper_plant
from pcac_ros.core.plant import peak_frequency
from pcac_ros.core.scenario import validate
from pcac_ros.offline.reproduce import (
    DEFAULT_ENSEMBLE,
    FIGURES,
    NEAR_ALPHA,
    NEAR_ANGLE,
    NEAR_CIRCLE,
    NEAR_ZERO,
    PAPER_TS,
    SUPPRESS_FRACTION,
    Grids,
    ReproduceError,
    Runner,
    claim4,
    judge_claims,
    open_loop_point,
    read_csv,
    reproduce,
)
from pcac_ros.offline.reproduce import command as reproduce_command

TEST_GRIDS = Grids(fig3_alphas=Grids.quick().fig3_alphas, fig3_ts=PAPER_TS,
                   fig4_ts=(0.05, 0.25, 1.0, 5.0), star_ts=PAPER_TS, fig5_ts=PAPER_TS,
                   fig6_ts=0.25, name="test")
FIGS = ["fig3", "fig4", "fig5", "fig6"]


@pytest.fixture(scope="module")
def repro(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    data = reproduce(FIGS, out, TEST_GRIDS, workers=2, progress=False)
    return out, data


@pytest.fixture(scope="module")
def pcac_runs():
    """Independent in-process PCAC runs (engine.simulate), cached for the module."""
    cache = {}

    def get(ts):
        if ts not in cache:
            cache[ts] = engine.run_scenario(validate({"controller": "pcac",
                                                      "sample_interval": ts}))
        return cache[ts]
    return get


def _rows(out, name, **match):
    return [r for r in read_csv(out / f"{name}.csv")
            if all(r[k] == v for k, v in match.items())]


def _verdicts(out) -> dict:
    text = (out / "summary.md").read_text()
    return {int(m.group(1)): m.group(2)
            for m in re.finditer(r"^\| (\d) \| .* \| \*\*(HOLDS|DOES NOT HOLD|NOT EVALUATED)\*\* \|$",
                                 text, re.M)}


# --- files ---------------------------------------------------------------------------------
def test_files_exist(repro):
    out, _ = repro
    for name in FIGS:
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
        assert (out / f"{name}.csv").stat().st_size > 0
    assert set(_verdicts(out)) == {1, 2, 3, 4, 5}
    rows = read_csv(out / "fig3.csv")
    sweep = [r for r in rows if r["grid"] == "sweep"]
    assert len(sweep) == 61 * 3 * 2
    assert {r["status"] for r in sweep} <= {"stable", "unstable", "design_failed"}
    assert len([r for r in rows if r["grid"] == "alpha1"]) == 6
    assert len([r for r in rows if r["controller"] == "open_loop"]) == 3


def test_grids():
    full, quick = Grids.full(), Grids.quick()
    a = np.array(full.fig3_alphas)
    assert a.size == 600 and a[0] == 0.5 and a[-1] == 1.5 and np.all(np.diff(a) > 0)
    ts = np.array(full.fig4_ts)
    assert ts.size >= 40 and ts[0] == 0.01 and ts[-1] == 5.0
    ratios = ts[1:] / ts[:-1]
    assert np.allclose(ratios, ratios.mean(), rtol=2e-3)            # log-spaced (4 digits)
    assert set(PAPER_TS) <= set(full.pcac_ts_grid())
    assert len(quick.fig3_alphas) == 61 and len(quick.fig4_ts) == 8
    assert 1.0 in full.pcac_alphas and 1.0 in quick.pcac_alphas


# --- CSV values against independent recomputation -----------------------------------------
def _lqg_params(ts, alpha, im):
    return validate({"controller": "lqg", "sample_interval": ts, "internal_model": im,
                     "model_frequency_factor": alpha})


def test_fig3_csv_matches_recomputed(repro):
    out, _ = repro
    rows = read_csv(out / "fig3.csv")
    picks = [next(r for r in rows if r["sample_interval"] == 0.25 and r["controller"] == "lqg"
                  and r["grid"] == "alpha1"),
             next(r for r in rows if r["sample_interval"] == 0.05 and r["controller"] == "lqg_im"
                  and r["grid"] == "alpha1"),
             next(r for r in rows if r["sample_interval"] == 5.0 and r["controller"] == "lqg"
                  and r["grid"] == "sweep" and r["status"] == "stable"),
             next(r for r in rows if r["sample_interval"] == 0.25 and r["controller"] == "lqg_im"
                  and r["grid"] == "sweep" and r["alpha"] > 1.2)]
    unstable = [r for r in rows if r["status"] == "unstable"][:2]
    assert unstable, "the quick grid has unstable LQG loops (alpha far from 1)"
    for r in picks + unstable:
        im = r["controller"] == "lqg_im"
        params = _lqg_params(r["sample_interval"], r["alpha"], im)
        plant = engine.build_plant(params)
        design = design_for_paper_plant(params["natural_frequency"], params["damping_ratio"],
                                        params["sample_interval"], internal_model=im,
                                        model_frequency_factor=r["alpha"])
        rho = linear_loop.spectral_radius(plant, design)
        assert rho == r["spectral_radius"]
        assert (rho < 1) == (r["status"] == "stable")
        if r["status"] != "stable":
            continue
        # the step-by-step engine (not the linear recursion the sweep uses)
        res = engine.simulate(plant, engine.build_disturbance(params), LQGController(design),
                              400.0, 100.0)
        assert res.rms == pytest.approx(r["rms"], rel=1e-8, abs=1e-12)
        assert res.rms_sampled == pytest.approx(r["rms_sampled"], rel=1e-8, abs=1e-12)
        # and the linear recursion again, bit for bit
        rl, rs, _, _ = linear_loop.simulate_linear(plant, engine.build_disturbance(params),
                                                   design, 400.0, 100.0)
        assert (rl, rs) == (r["rms"], r["rms_sampled"])
    for r in [r for r in rows if r["controller"] == "open_loop"][:2]:
        params = validate({"controller": "open_loop", "sample_interval": r["sample_interval"]})
        res = engine.simulate(engine.build_plant(params), engine.build_disturbance(params),
                              OpenLoop(), 400.0, 100.0)
        assert res.rms == pytest.approx(r["rms"], rel=1e-9)


def test_open_loop_point_equals_engine():
    for ts in (0.25, 5.0):
        params = validate({"controller": "open_loop", "sample_interval": ts})
        res = engine.run_scenario(params)
        r = open_loop_point({"params": params})
        assert r["rms"] == pytest.approx(res.rms, rel=1e-9)
        assert r["rms_sampled"] == pytest.approx(res.rms_sampled, rel=1e-9)


def test_fig4_csv_matches_recomputed(repro, pcac_runs):
    out, _ = repro
    for ts in (1.0, 5.0):
        (r,) = _rows(out, "fig4", controller="pcac", sample_interval=ts, n_hat_rule="paper")
        res = pcac_runs(ts)
        assert r["rms"] == res.rms and r["rms_sampled"] == res.rms_sampled     # bit for bit
        assert r["u_max_abs"] == float(np.max(np.abs(res.u_applied)))
        assert r["steps"] == res.steps
    stars = _rows(out, "fig4", controller="lqg_im")
    assert sorted(r["sample_interval"] for r in stars) == sorted(PAPER_TS)
    for r in stars:
        params = _lqg_params(r["sample_interval"], 1.0, True)
        res = engine.run_scenario(params)
        assert res.rms == pytest.approx(r["rms"], rel=1e-8, abs=1e-12)
    pc = _rows(out, "fig4", controller="pcac", n_hat_rule="paper")
    assert [r["sample_interval"] for r in pc] == sorted(TEST_GRIDS.pcac_ts_grid())
    # the window rule changes no n_hat on this grid (T_s >= 0.05): the same runs
    win = _rows(out, "fig4", controller="pcac", n_hat_rule="window")
    assert [(r["rms"], r["model_order"]) for r in win] == [(r["rms"], 20.0) for r in pc]
    assert {r["member"] for r in pc + win} == {0.0}
    assert {r["sample_interval"] for r in pc if r["star"] == "true"} == set(PAPER_TS)


def test_fig5_csv_matches_recomputed(repro, pcac_runs):
    out, _ = repro
    res = pcac_runs(5.0)
    s = _rows(out, "fig5", sample_interval=5.0, kind="sample")
    f = _rows(out, "fig5", sample_interval=5.0, kind="intersample")
    assert [r["y"] for r in s] == res.y[:, 0].tolist()
    assert [r["t"] for r in s] == res.t.tolist()
    assert len(f) == res.y_fine.shape[0] and f[-1]["y"] == res.y_fine[-1, 0]
    assert {r["sample_interval"] for r in read_csv(out / "fig5.csv")} == set(PAPER_TS)


def test_fig6_csv_matches_recomputed(repro, pcac_runs):
    out, _ = repro
    res = pcac_runs(0.25)
    ctrl = res.info["controller_object"]
    F, G = ctrl.rls.coefficients()
    A, B, C = ctrl.model()
    poles = np.linalg.eigvals(A)
    zeros = np.roots(G[:, 0, 0])
    csv_p = np.array([complex(r["real"], r["imag"]) for r in _rows(out, "fig6", kind="pole")])
    csv_z = np.array([complex(r["real"], r["imag"]) for r in _rows(out, "fig6", kind="zero")])
    assert np.array_equal(csv_p, poles) and np.array_equal(csv_z, zeros)
    # the zeros are the realization's transmission zeros: the Rosenbrock matrix
    # [zI - A, -B; C, 0] loses rank there (sigma ratio ~1e-17) and not 1 % away (>= 1e-7 here)
    n = A.shape[0]
    assert csv_z.size == n - 1

    def rank_gap(z):
        ros = np.block([[z * np.eye(n) - A, -B], [C, np.zeros((1, 1))]])
        sv = np.linalg.svd(ros, compute_uv=False)
        return sv[-1] / sv[0]
    for z in csv_z:
        assert rank_gap(z) < 1e-12 and rank_gap(1.01 * z + 0.01) > 1e-9
    # the poles are the roots of z^n + F_1 z^(n-1) + ... + F_n
    by_roots = np.roots(np.concatenate([[1.0], F[:, 0, 0]]))
    assert np.allclose(np.sort_complex(by_roots), np.sort_complex(poles), atol=1e-6)
    (d,) = _rows(out, "fig6", kind="disturbance")
    assert d["angle"] == peak_frequency(2 * math.pi, 0.01) * 0.25
    assert abs(d["angle"] - math.pi / 2) < 1e-3        # docs/conventions.md: w_p T_s ~ pi/2


# --- the claims, recomputed from the CSVs -------------------------------------------------
def _independent_verdicts(out) -> dict:
    f3 = read_csv(out / "fig3.csv")
    ol = {r["sample_interval"]: r["rms"] for r in f3 if r["controller"] == "open_loop"}

    def rows(ts, ctrl, grid=None):
        return sorted((r for r in f3 if r["sample_interval"] == ts and r["controller"] == ctrl
                       and (grid is None or r["grid"] == grid)), key=lambda r: r["alpha"])
    v = {}
    ok = True
    for ts in (0.05, 0.25):
        (a,), (b,) = rows(ts, "lqg", "alpha1"), rows(ts, "lqg_im", "alpha1")
        ok &= a["status"] == b["status"] == "stable" and b["rms"] < a["rms"]
    v[1] = ok
    ok = True
    for ts in (0.05, 0.25):
        pairs = [(x["alpha"], x["rms"] / y["rms"]) for x, y in
                 zip(rows(ts, "lqg", "sweep"), rows(ts, "lqg_im", "sweep"))
                 if x["status"] == y["status"] == "stable"]
        ok &= abs(max(pairs, key=lambda t: t[1])[0] - 1) <= NEAR_ALPHA
    v[2] = ok
    v[3] = all(min(r["rms"] for r in rows(5.0, c) if r["status"] == "stable")
               >= SUPPRESS_FRACTION * ol[5.0] for c in ("lqg", "lqg_im"))
    f4 = [r for r in read_csv(out / "fig4.csv") if r["controller"] == "pcac"
          and r["n_hat_rule"] == "paper"]
    sup = {r["sample_interval"]: r["rms"] < SUPPRESS_FRACTION * r["rms_open_loop"] for r in f4}
    bounded = all(math.isfinite(r["rms"]) and math.isfinite(r["max_abs_y"])
                  and r["rms"] < r["rms_open_loop"] for r in f4)
    v[4] = (all(sup[t] for t in PAPER_TS) and any(s for t, s in sup.items() if t < 0.5)
            and any(s for t, s in sup.items() if t > 0.5) and bounded)
    f6 = read_csv(out / "fig6.csv")
    (d,) = [r for r in f6 if r["kind"] == "disturbance"]
    poles = [complex(r["real"], r["imag"]) for r in f6 if r["kind"] == "pole"]
    zeros = [complex(r["real"], r["imag"]) for r in f6 if r["kind"] == "zero"]
    v[5] = any(p.imag >= 0 and abs(1 - abs(p)) < NEAR_CIRCLE
               and abs(np.angle(p) - d["angle"]) < NEAR_ANGLE
               and min(abs(z - p) for z in zeros) < NEAR_ZERO for p in poles)
    return {k: "HOLDS" if x else "DOES NOT HOLD" for k, x in v.items()}


def test_claim_verdicts_follow_from_the_numbers(repro):
    out, data = repro
    mine = _independent_verdicts(out)
    assert _verdicts(out) == mine
    assert {c.number: c.verdict for c in data["claims"]} == mine
    for c in data["claims"]:
        assert c.numbers, c.number          # every verdict comes with its numbers


def test_claim_verdicts_of_this_implementation(repro):
    """What the paper claims and what this reproduction finds: claim 3 does not reproduce
    under the 10 % criterion (docs/reproduction.md, "What did not reproduce")."""
    out, _ = repro
    v = _verdicts(out)
    assert v[1] == v[2] == v[4] == v[5] == "HOLDS"
    assert v[3] == "DOES NOT HOLD"
    f3 = read_csv(out / "fig3.csv")
    (a,) = [r for r in f3 if r["sample_interval"] == 0.25 and r["grid"] == "alpha1"
            and r["controller"] == "lqg"]
    (b,) = [r for r in f3 if r["sample_interval"] == 0.25 and r["grid"] == "alpha1"
            and r["controller"] == "lqg_im"]
    assert b["rms"] < 0.01 * a["rms"]       # the internal model wins by orders of magnitude


def test_claims_judged_from_the_csv_files_alone(repro, tmp_path):
    """The CSVs of an earlier call give the same verdicts and numbers as the call itself;
    only the open-loop max |y| (not in fig4.csv) is left out of claim 4."""
    out, data = repro
    for name in ("fig3.csv", "fig4.csv", "fig6.csv"):
        shutil.copy(out / name, tmp_path / name)
    again = {c.number: c for c in judge_claims(tmp_path, (), None)}
    source = {1: "fig3.csv", 2: "fig3.csv", 3: "fig3.csv", 4: "fig4.csv", 5: "fig6.csv"}
    for c in data["claims"]:
        r = again[c.number]
        assert r.verdict == c.verdict and r.source == source[c.number]
        if c.number == 4:
            assert r.numbers == [re.sub(r" \(open loop [^)]*\)$", "", n) for n in c.numbers]
            assert r.numbers != c.numbers
        else:
            assert r.numbers == c.numbers
    assert [c.source for c in data["claims"]] == [""] * 5        # computed in that call


def test_unreadable_earlier_csv_leaves_its_claims_unevaluated(tmp_path):
    (tmp_path / "fig4.csv").write_text("controller,sample_interval\npcac,zero\n")
    (tmp_path / "fig6.csv").write_text("")
    claims = {c.number: c for c in judge_claims(tmp_path, (), None)}
    assert {n: c.verdict for n, c in claims.items()} == {n: "NOT EVALUATED" for n in range(1, 6)}
    for n in (4, 5):
        assert "could not be judged" in claims[n].numbers[0] and not claims[n].source
    assert not claims[1].numbers


# --- Dask and the command line ------------------------------------------------------------
SMALL = Grids(fig3_alphas=(0.6, 0.95, 1.0, 1.3), fig3_ts=(0.25, 5.0), fig4_ts=(1.0, 5.0),
              star_ts=(5.0,), fig5_ts=(5.0,), fig6_ts=1.0, name="small")


def test_dask_equals_local(tmp_path):
    distributed = pytest.importorskip("distributed")
    figs = ["fig3", "fig4", "fig5", "fig6"]
    reproduce(figs, tmp_path / "local", SMALL, workers=2, progress=False)
    with distributed.LocalCluster(n_workers=2, processes=False, dashboard_address=None,
                                  threads_per_worker=1) as cluster:
        data = reproduce(figs, tmp_path / "dask", SMALL, dask=cluster.scheduler_address,
                         progress=False)
    assert data["where"].startswith("Dask cluster")
    for name in ("fig3.csv", "fig4.csv", "fig5.csv", "fig6.csv"):
        assert filecmp.cmp(tmp_path / "local" / name, tmp_path / "dask" / name, shallow=False), name


def test_runner_orders_results():
    r = Runner(workers=2, progress=False)
    tasks = [{"params": validate({"sample_interval": ts})} for ts in (5.0, 0.25, 1.0)]
    res = r.map(open_loop_point, tasks, "open loop", costs=[0, 2, 1])
    assert [x["sample_interval"] for x in res] == [5.0, 0.25, 1.0]
    assert r.sweeps[-1]["runs"] == 3


def test_dask_not_installed(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ReproduceError, match="pip install"):
        Runner(dask="tcp://127.0.0.1:8786")
    code = cli.main(["reproduce", "fig6", "--dask", "tcp://127.0.0.1:8786", "--out",
                     str(tmp_path), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and "dask.distributed" in err


def test_cli_quick_fig3(capsys, tmp_path):
    code = cli.main(["reproduce", "fig3", "--quick", "--out", str(tmp_path), "--workers", "2",
                     "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0
    assert (tmp_path / "fig3.png").exists() and (tmp_path / "summary.md").exists()
    assert "claim 1: HOLDS" in out and "claim 4: NOT EVALUATED" in out
    assert len([r for r in read_csv(tmp_path / "fig3.csv") if r["grid"] == "sweep"]) == 366
    code = cli.main(["reproduce", "fig3", "--workers", "0", "--out", str(tmp_path)])
    assert code == 2


def test_cli_later_figure_keeps_earlier_claims(capsys, tmp_path):
    """``reproduce fig6`` after ``reproduce fig3`` into the same folder: summary.md still
    judges claims 1-3 from fig3.csv, with the same verdicts and numbers."""
    args = ["--quick", "--out", str(tmp_path), "--workers", "1", "--no-progress"]
    assert cli.main(["reproduce", "fig3", *args]) == 0
    first = (tmp_path / "summary.md").read_text()
    v3 = _verdicts(tmp_path)
    assert v3[4] == v3[5] == "NOT EVALUATED" and "NOT EVALUATED" not in {v3[1], v3[2], v3[3]}
    capsys.readouterr()
    assert cli.main(["reproduce", "fig6", *args]) == 0
    out = capsys.readouterr().out
    v6 = _verdicts(tmp_path)
    assert {n: v6[n] for n in (1, 2, 3)} == {n: v3[n] for n in (1, 2, 3)}
    assert v6[5] == "HOLDS" and v6[4] == "NOT EVALUATED"
    assert f"claim 1: {v3[1]}" in out and "claim 5: HOLDS" in out
    second = (tmp_path / "summary.md").read_text()

    def section(text, n):
        return re.search(rf"^### Claim {n}:.*?(?=^### |^## )", text,
                         re.MULTILINE | re.DOTALL).group(0)
    for n in (1, 2, 3):
        evidence = [ln for ln in section(first, n).splitlines() if ln.startswith("- ")]
        assert evidence and evidence == [ln for ln in section(second, n).splitlines()
                                         if ln.startswith("- ")]
        assert "Judged from `fig3.csv`" in section(second, n)
    assert (tmp_path / "fig3.png").exists() and (tmp_path / "fig6.png").exists()


# --- the Fig. 4 ensemble and the window rule ----------------------------------------------
ENSEMBLE_GRIDS = Grids(fig3_alphas=(1.0,), fig4_ts=(0.0125, 1.0), star_ts=(5.0,), duration=6.0,
                       score_window=3.0, ensemble=3, name="ensemble")


def test_fig4_ensemble_and_window_rule(tmp_path):
    """Every member in the CSV (member j: theta_0 (1 + 1e-6 j)), the band of the plot holds the
    members with the median as its curve, the window rule's n_hat where it differs from 20."""
    data = reproduce(["fig4"], tmp_path, ENSEMBLE_GRIDS, workers=2, progress=False)
    rows = _rows(tmp_path, "fig4", controller="pcac")
    tss = ENSEMBLE_GRIDS.pcac_ts_grid()
    keys = sorted((r["n_hat_rule"], r["sample_interval"], r["member"]) for r in rows)
    assert keys == sorted((rule, ts, float(j)) for rule in ("paper", "window") for ts in tss
                          for j in range(3))
    for r in rows:
        assert r["theta0"] == 1e-10 * (1.0 + 1e-6 * r["member"])
        window = r["n_hat_rule"] == "window" and r["sample_interval"] == 0.0125
        assert r["model_order"] == (26.0 if window else 20.0)      # ceil(0.32 / 0.0125) = 26
        assert r["steps"] == int(6.0 / r["sample_interval"] + 1e-9)
    # where the rule keeps n_hat = 20 it is the paper's run, not a new one
    for ts in (1.0, 5.0):
        p = sorted(_rows(tmp_path, "fig4", sample_interval=ts, n_hat_rule="paper"),
                   key=lambda r: r["member"])
        w = sorted(_rows(tmp_path, "fig4", sample_interval=ts, n_hat_rule="window"),
                   key=lambda r: r["member"])
        assert [r["rms"] for r in p] == [r["rms"] for r in w]
    for (rule, ts), (med, lo, hi) in data["fig4_bands"].items():
        v = [r["rms"] for r in rows if r["n_hat_rule"] == rule and r["sample_interval"] == ts]
        assert len(v) == 3 and lo == min(v) and hi == max(v) and med == float(np.median(v))
    # 3 x 3 paper runs + 3 window-rule runs at T_s = 0.0125, nothing duplicated
    assert len(data["pcac"]) == 12


def _fig4_row(ts, rms, member=0, rule="paper", n=20):
    return {"controller": "pcac", "sample_interval": ts, "n_hat_rule": rule, "member": member,
            "model_order": n, "rms": rms, "rms_open_loop": 55.9, "max_abs_y": 1.0,
            "star": ts in PAPER_TS}


def test_claim4_needs_every_member():
    """One member above the bar at one T_s fails claim 4 although the median passes; the
    window rule is judged beside it, and a file from before the ensemble still reads."""
    rows = [_fig4_row(ts, 0.01 * (1 + j), j) for ts in (0.01, 0.05, 0.25, 1.0, 5.0)
            for j in range(3)]
    assert claim4(rows).verdict == "HOLDS"
    rows[0] = _fig4_row(0.01, 80.0, 0)        # member 0 at T_s = 0.01: above the open loop
    c = claim4(rows)
    assert c.verdict == "DOES NOT HOLD"
    assert any("by the median member it would be HOLDS" in n for n in c.numbers)
    assert any("not suppressed at T_s = 0.01" in n for n in c.numbers)
    assert any("all finite and below open loop: False" in n for n in c.numbers)
    assert any("from T_s = 0.05 to 5" in n for n in c.numbers)
    rows += [_fig4_row(ts, 0.01, j, "window", 32 if ts == 0.01 else 20)
             for ts in (0.01, 0.05, 0.25, 1.0, 5.0) for j in range(3)]
    (w,) = [n for n in claim4(rows).numbers if n.startswith("window rule")]
    assert "HOLDS" in w and "T_s = 0.01 (n_hat 32" in w
    old = [{k: v for k, v in r.items() if k not in ("n_hat_rule", "member")}
           for r in rows if r["member"] == 0 and r["n_hat_rule"] == "paper"]
    assert claim4(old).verdict == "DOES NOT HOLD"


def test_cli_ensemble_and_figure_names(monkeypatch, tmp_path):
    assert "identification" in FIGURES
    seen = {}

    def fake(figures, out, grids, **kw):
        seen.update(figures=figures, grids=grids)
        return {"files": [], "claims": [], "timing": {"total_s": 0.0}}
    monkeypatch.setattr(reproduce_command, "reproduce", fake)
    assert cli.main(["reproduce", "fig4", "identification", "--ensemble", "5", "--out",
                     str(tmp_path)]) == 0
    assert seen["figures"] == ["fig4", "identification"] and seen["grids"].ensemble == 5
    assert cli.main(["reproduce", "fig4", "--quick", "--out", str(tmp_path)]) == 0
    assert seen["grids"].ensemble == DEFAULT_ENSEMBLE and seen["grids"].name == "quick"
    assert Grids.full().ensemble == DEFAULT_ENSEMBLE
    assert cli.main(["reproduce", "fig4", "--ensemble", "0", "--out", str(tmp_path)]) == 2


def test_a_run_of_another_true_plant_derives_its_own_disturbance():
    """fig3-pcac's runs have a true plant with w_n = 2 pi / alpha, and the disturbance stays at
    that plant's w_p (docs/reproduction.md). A value derived for the nominal plant (a resolved
    change_frequency with change_time 0) once put every such PCAC run's disturbance at the
    nominal w_p, and made the open-loop reference refuse to run."""
    from pcac_ros.offline.reproduce import sweeps
    shared = sweeps._shared(sweeps.base_params(Grids.quick()))          # noqa: SLF001
    wn = 2 * math.pi / 0.8
    params = validate({**shared, "sample_interval": 0.25, "natural_frequency": wn,
                       "controller": "pcac"})
    dist = engine.build_disturbance(params)
    assert params["frequency"] == peak_frequency(wn, params["damping_ratio"])
    assert not dist.changes
    t = np.arange(0.0, 20.0, 0.005)
    np.testing.assert_array_equal(dist.fine_samples(0, t.size, 0.005),
                                  np.sin(params["frequency"] * t))
    # the open-loop reference of that plant (exact recursion) equals the step-by-step engine
    got = open_loop_point({"params": {**shared, "sample_interval": 0.25,
                                      "natural_frequency": wn}})
    ref = engine.simulate(engine.build_plant(params), dist, OpenLoop(), params["duration"],
                          params["score_window"])
    assert math.isclose(got["rms"], ref.rms, rel_tol=1e-9), (got["rms"], ref.rms)


def test_unsupported_loop_error_crosses_a_process_boundary():
    """A worker's UnsupportedLoopError reaches the parent with its message (it broke the
    process pool when it could not be unpickled)."""
    import pickle
    exc = linear_loop.UnsupportedLoopError("change_frequency", 6.28, "not generated")
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is type(exc) and str(back) == str(exc)
    assert (back.parameter, back.value) == ("change_frequency", 6.28)


def test_fig3_pcac_end_to_end_on_processes(tmp_path):
    """fig3-pcac on worker processes (the path that broke): each row's disturbance is at its
    true plant's w_p, its open-loop reference is that plant's (the engine, run here), and the
    PCAC row equals an in-process run of the same scenario."""
    from pcac_ros.core.registry import build_controller
    from pcac_ros.offline.reproduce import sweeps
    grids = Grids(fig3_alphas=(1.0,), fig3_ts=(0.25,), pcac_alphas=(0.8, 1.25),
                  pcac_alpha_ts=(0.25,), duration=60.0, score_window=20.0, name="test")
    reproduce(["fig3-pcac"], tmp_path, grids, workers=2, progress=False)
    rows = read_csv(tmp_path / "fig3_pcac.csv")
    assert sorted(float(r["alpha"]) for r in rows) == [0.8, 1.25]
    shared = sweeps._shared(sweeps.base_params(grids))                   # noqa: SLF001
    for r in rows:
        wn = 2 * math.pi / float(r["alpha"])
        params = validate({**shared, "sample_interval": 0.25, "natural_frequency": wn,
                           "controller": "pcac"})
        assert float(r["disturbance_frequency"]) == peak_frequency(wn, params["damping_ratio"])
        plant, dist = engine.build_plant(params), engine.build_disturbance(params)
        ol = engine.simulate(plant, dist, OpenLoop(), 60.0, 20.0)
        assert math.isclose(float(r["rms_open_loop"]), ol.rms, rel_tol=1e-9)
        pc = engine.simulate(plant, dist, build_controller(params), 60.0, 20.0)
        assert math.isclose(float(r["rms"]), pc.rms, rel_tol=1e-9), (r["rms"], pc.rms)
