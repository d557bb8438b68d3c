"""Incomplete bags say so: ``score`` names the missing samples and exits 4 (EXIT_INCOMPLETE) unless
``--allow-incomplete``; ``replay`` refuses a bag that does not begin at step 0 (exit 2), never
'differ'; a bag of ``controller: external`` is scored with its label and not replayed.

The bags are an in-process run written by :func:`pcac_ros.offline.scoring.write_run_bag` with the
messages of some steps left out, as a recorder that subscribed late (missing start), lost a
stretch (gap) or stopped (early end) leaves them; the expected numbers are the engine's.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from pcac_ros import cli
from pcac_ros.base import EXIT_INCOMPLETE, EXIT_USAGE
from pcac_ros.core import engine, interfaces, metrics
from pcac_ros.core.interfaces import RUN_METADATA, SCENARIO_METADATA, STATS_METADATA
from pcac_ros.core.scenario import load_scenario_file, validate
from pcac_ros.offline.bag import BagWriter
from pcac_ros.offline.scoring import score_bag, write_run_bag

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
TS = 0.25
K = 240                       # 60 s at T_s = 0.25


def cli_run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def without(src: Path, dst: Path, first: int, last: int, *, drop_clock: bool = False) -> Path:
    """``src`` without the messages of steps ``first .. last`` (log time in [first T_s,
    (last + 1) T_s): the samples, inputs and fine points of those intervals), metadata kept."""
    lo, hi = round(first * TS * 1e9), round((last + 1) * TS * 1e9)
    with open(src, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        messages = [(c.topic, m.data, m.log_time) for _, c, m in
                    reader.iter_messages(log_time_order=False)]
    w = BagWriter(dst, meta[SCENARIO_METADATA], fsync=False)
    w.add_metadata(RUN_METADATA, meta[RUN_METADATA])
    for topic, data, t in messages:
        if not lo <= t < hi and not (drop_clock and topic == interfaces.CLOCK):
            w.write(topic, data, t)
    w.close({STATS_METADATA: meta[STATS_METADATA]})
    return dst


@pytest.fixture(scope="module", params=["lockstep", "realtime"])
def run(request, tmp_path_factory):
    params = load_scenario_file(CONFIG / "lqg_im_ts0.25.yaml",
                                {"duration": 60.0, "score_window": 20.0,
                                 "clock_mode": request.param})
    res = engine.run_scenario(params)
    base = tmp_path_factory.mktemp(request.param)
    full = write_run_bag(res, params, base / "full.mcap")
    realtime = request.param == "realtime"           # no /clock: log times only
    return {"params": params, "res": res, "full": full,
            "start": without(full, base / "start.mcap", 0, 109, drop_clock=realtime),
            "gap": without(full, base / "gap.mcap", 40, 59, drop_clock=realtime)}


def test_complete_bag_is_unchanged(capsys, run):
    res = run["res"]
    code, out, err = cli_run(capsys, "score", run["full"], "--json")
    assert code == 0 and err == ""
    (r,) = json.loads(out)
    assert r["rms"] == res.rms and r["rms_sampled"] == res.rms_sampled and r["complete"]
    assert "missing" not in r


def test_missing_start(capsys, run):
    res, bag = run["res"], run["start"]
    code, out, err = cli_run(capsys, "score", bag)
    assert code == EXIT_INCOMPLETE == 4 and out == ""
    assert err.count("\n") == 1 and str(bag) in err and "Traceback" not in err
    assert f"missing samples k = 0..109 (t = 0 .. 27.25 s) of {K}" in err
    # scored anyway: the window [40, 60] s lies after the gap, so the numbers are the engine's
    code, out, err = cli_run(capsys, "score", bag, "--allow-incomplete", "--json")
    assert code == 0 and "warning" in err and "k = 0..109" in err
    (r,) = json.loads(out)
    assert r["rms"] == res.rms and r["rms_sampled"] == res.rms_sampled
    assert r["window"] == [40.0, 60.0] and r["missing_steps"] == [[0, 109]]
    assert not r["complete"] and r["steps"] == K - 110
    # a window reaching into the missing part is cut to the recorded part, and says so
    r = score_bag(bag, window=50.0)
    assert r["window"] == [27.5, 60.0] and "window cut" in r["window_note"]
    assert r["rms"] == metrics.rms_window(res.t_fine, res.y_fine, 32.5)
    code, out, err = cli_run(capsys, "replay", bag)
    assert code == EXIT_USAGE and out == "" and err.count("\n") == 1
    assert "does not begin at step 0" in err and "differ" not in err


def test_gap(capsys, run):
    res, bag = run["res"], run["gap"]
    code, out, err = cli_run(capsys, "score", bag)
    assert code == 4 and err.count("\n") == 1
    assert f"missing samples k = 40..59 (t = 10 .. 14.75 s) of {K}" in err
    code, out, err = cli_run(capsys, "score", bag, "--allow-incomplete", "--json")
    (r,) = json.loads(out)
    assert code == 0 and r["rms"] == res.rms and r["missing_steps"] == [[40, 59]]
    # replay: identical up to the gap, which it names
    code, out, err = cli_run(capsys, "replay", bag, "--json")
    rep = json.loads(out)
    assert code == 0 and rep["identical"] and rep["steps_compared"] == 40
    assert "k = 40..59" in err and err.count("\n") == 1


def test_early_end(capsys, tmp_path):
    """A closed bag of a run stopped at step 30 of 80: the end is missing."""
    params = validate({"controller": "lqg", "sample_interval": 5.0, "duration": 400.0})
    short = engine.run_scenario(validate(dict(params, duration=150.0, score_window=100.0)))
    stats = {"plant_sim": {"node": "plant_sim", "event": "stopped", "steps": 30,
                           "steps_planned": 80}}
    bag = write_run_bag(short, params, tmp_path / "early.mcap", stats=stats)
    code, out, err = cli_run(capsys, "score", bag)
    assert code == 4 and out == "" and err.count("\n") == 1
    assert "missing samples k = 30..79 (t = 150 .. 395 s) of 80" in err
    assert "'stopped' after 30 steps" in err
    code, out, err = cli_run(capsys, "score", bag, "--allow-incomplete", "--json")
    (r,) = json.loads(out)
    assert code == 0 and r["steps"] == 30 and r["missing_steps"] == [[30, 79]]
    assert r["rms"] == metrics.rms_window(short.t_fine, short.y_fine, params["score_window"])
    code, out, _ = cli_run(capsys, "replay", bag, "--json")
    assert code == 0 and json.loads(out)["identical"]


def test_external_controller_scored_with_its_label_not_replayed(capsys, tmp_path):
    """``controller: external``: the bag and the score carry the label; replay says it cannot."""
    base = load_scenario_file(CONFIG / "lqg_ts0.25.yaml", {"duration": 20.0,
                                                           "score_window": 10.0})
    res = engine.run_scenario(base)
    params = validate(dict(base, controller="external"))
    bag = write_run_bag(res, params, tmp_path / "external.mcap")
    code, out, err = cli_run(capsys, "score", bag, "--json")
    assert code == 0, err
    (r,) = json.loads(out)
    assert r["controller"] == "external" and r["rms"] == res.rms
    code, out, err = cli_run(capsys, "replay", bag)
    assert code == 2 and out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert "cannot replay" in err and "external" in err
    # with a pcac_ros controller from --config it replays (the recorded inputs were LQG's)
    cfg = CONFIG / "lqg_ts0.25.yaml"
    code, out, err = cli_run(capsys, "replay", bag, "--config", cfg, "--param", "duration=20.0",
                             "--param", "score_window=10.0", "--json")
    assert code == 0 and json.loads(out)["identical"], err


def test_score_help_documents_the_exit_code(capsys):
    with pytest.raises(SystemExit):
        cli.main(["score", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "4 a bag is incomplete" in text and "--allow-incomplete" in text
