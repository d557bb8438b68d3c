"""rosbag2 bags are first-class: ``score`` and ``replay`` of a rosbag2 directory (mcap and sqlite3
storage), of an ``.mcap`` written by rosbag2 and of a ``.db3``, with the scenario from the recorded
``pcac/scenario`` topic (any namespace) or from ``--config``.

The bags are written with the rosbags library's rosbag2 Writer (as ``ros2 bag record`` lays them
out: no pcac_ros metadata records, the plant's latched scenario JSON on ``pcac/scenario``, the
nodes' statistics on ``pcac/stats``) from the messages of an in-process run, and must score as
``pcac-ros sim`` of the same scenario, bit for bit, and replay identical.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from pcac_ros import cli
from pcac_ros.core import engine, interfaces
from pcac_ros.core.record import section_message
from pcac_ros.core.registry import nodes_for
from pcac_ros.core.scenario import load_scenario_file, parameters_for_node, validate
from pcac_ros.offline.bag import cdr_string, read_bag
from pcac_ros.offline.scoring import write_run_bag

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
SCENARIO_FILE = CONFIG / "lqg_im_ts0.25.yaml"
OVERRIDES = ["duration=60.0", "score_window=20.0"]
STORE = get_typestore(Stores.ROS2_JAZZY)


def cli_run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def to_rosbag2(src: Path, dst: Path, storage: str, *, scenario: dict | None,
               namespace: str = "/", steps: int | None = None) -> Path:
    """Re-write the messages of pcac_ros bag ``src`` as a rosbag2 bag ``dst`` (a directory)
    with rosbags' Writer: same topics, CDR and log times; every node's scenario section (JSON as
    the nodes publish it) on ``<namespace>/pcac/scenario`` and the plant's end statistics on
    ``<namespace>/pcac/stats`` unless ``scenario`` / ``steps`` is None."""
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    writer = Writer(dst, version=9, storage_plugin=plugin)
    writer.open()
    conns = {}

    def write(topic, type_name, t_ns, data):
        if topic not in conns:
            conns[topic] = writer.add_connection(topic, type_name, typestore=STORE)
        writer.write(conns[topic], t_ns, data)

    if scenario is not None:
        # what the nodes publish: each its own section (core.record), the plant's last
        for node in reversed(nodes_for(scenario)):
            if node == "recorder":
                continue
            own = validate({p.name: scenario[p.name] for p in parameters_for_node(node)},
                           node=node)
            write(interfaces.in_namespace(interfaces.SCENARIO, namespace), interfaces.STRING,
                  0, cdr_string(section_message(node, namespace, own)))
    last = 0
    with open(src, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            write(channel.topic, schema.name, message.log_time, message.data)
            last = max(last, message.log_time)
    if steps is not None:
        stats = {"node": "plant_sim", "event": "end", "steps": steps, "steps_planned": steps,
                 "clock_mode": "lockstep"}
        write(interfaces.in_namespace(interfaces.STATS, namespace), interfaces.STRING,
              last + 1, cdr_string(json.dumps(stats)))
    writer.close()
    return dst


@pytest.fixture(scope="module")
def run_bags(tmp_path_factory):
    """One in-process run of SCENARIO_FILE with OVERRIDES as rosbag2 bags: mcap and sqlite3
    directories, the mcap directory's file alone, the .db3 alone, a namespaced one (/robot1)
    and one without a scenario topic; plus ``pcac-ros sim --json`` of the same scenario."""
    base = tmp_path_factory.mktemp("rosbag2")
    params = load_scenario_file(SCENARIO_FILE, {k: float(v) for k, v in
                                                (o.split("=") for o in OVERRIDES)})
    res = engine.run_scenario(params)
    src = write_run_bag(res, params, base / "src.mcap")
    src_ns = write_run_bag(res, params, base / "src_ns.mcap", namespace="/robot1")
    bags = {
        "mcap_dir": to_rosbag2(src, base / "mcap_dir", "mcap", scenario=params, steps=res.steps),
        "sqlite3_dir": to_rosbag2(src, base / "sqlite3_dir", "sqlite3", scenario=params,
                                  steps=res.steps),
        "robot1": to_rosbag2(src_ns, base / "robot1", "sqlite3", scenario=params,
                             namespace="/robot1", steps=res.steps),
        "no_scenario": to_rosbag2(src, base / "no_scenario", "mcap", scenario=None,
                                  steps=res.steps),
    }
    (mcap_file,) = bags["mcap_dir"].glob("*.mcap")
    bags["mcap_file"] = Path(shutil.copy(mcap_file, base / "rosbag2_written.mcap"))
    (db3,) = bags["sqlite3_dir"].glob("*.db3")
    bags["db3_file"] = db3
    return bags, params, res


def test_rosbag2_layouts_have_no_pcac_ros_metadata(run_bags):
    """The bags are what rosbag2 writes: metadata.yaml, no pcac_ros records, the scenario as a
    topic (so the test is not scoring a pcac_ros bag by another name)."""
    bags, _, res = run_bags
    assert (bags["mcap_dir"] / "metadata.yaml").is_file()
    assert (bags["sqlite3_dir"] / "metadata.yaml").is_file()
    assert "storage_identifier: sqlite3" in (bags["sqlite3_dir"] / "metadata.yaml").read_text()
    for name in ("mcap_dir", "sqlite3_dir", "mcap_file", "db3_file"):
        b = read_bag(bags[name])
        assert not any(k.startswith("pcac_ros") for k in b.metadata), name
        # one section per node of the run: plant_sim, disturbance, lqg_controller
        assert b.count(interfaces.SCENARIO) == 3 and b.count(interfaces.Y) == res.steps, name
    with open(bags["mcap_file"], "rb") as f:            # rosbag2's own record only
        assert [m.name for m in make_reader(f).iter_metadata()] == ["rosbag2"]


@pytest.mark.parametrize("name", ["mcap_dir", "sqlite3_dir", "mcap_file", "db3_file", "robot1"])
def test_rosbag2_bag_scores_as_sim_and_replays_identical(capsys, run_bags, name):
    bags, params, res = run_bags
    code, out, _ = cli_run(capsys, "sim", SCENARIO_FILE,
                           *sum([["--param", o] for o in OVERRIDES], []), "--json")
    assert code == 0
    sim = json.loads(out)
    code, out, err = cli_run(capsys, "score", bags[name], "--json")
    assert code == 0 and err == "", err
    (r,) = json.loads(out)
    for key in ("rms", "rms_sampled", "steps", "u_max_abs", "window", "sample_interval",
                "controller"):
        assert r[key] == sim[key], key                   # bit for bit
    assert r["complete"] and "missing" not in r
    assert r["scenario_source"].startswith("topic ") and r["scenario_source"].endswith(
        interfaces.SCENARIO)
    if name == "robot1":
        assert r["namespace"] == "/robot1"
    code, out, err = cli_run(capsys, "replay", bags[name], "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["identical"] and rep["steps_compared"] == res.steps and rep["max_abs_diff"] == 0.0
    # a replay with a detuned model on top of the recorded scenario differs: the comparison is real
    code, out, _ = cli_run(capsys, "replay", bags[name], "--param",
                           "model_frequency_factor=1.02", "--json")
    assert code == 1 and json.loads(out)["verdict"] == "differ"


def test_rosbag2_bag_without_scenario_needs_config(capsys, run_bags):
    bags, params, res = run_bags
    bag = bags["no_scenario"]
    code, out, err = cli_run(capsys, "score", bag)
    assert code == 1 and out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert "no scenario" in err and "--config" in err and str(bag) in err
    code, out, err = cli_run(capsys, "replay", bag)
    assert code == 1 and err.count("\n") == 1 and "--config" in err
    # the config's own scenario (duration 400) is what the bag is judged by: 240 of 1600 steps
    code, out, err = cli_run(capsys, "score", bag, "--config", SCENARIO_FILE, "--json")
    assert code == 4 and out == "" and err.count("\n") == 1
    assert "missing samples k = 240..1599 (t = 60 .. 399.75 s) of 1600" in err
    code, out, err = cli_run(capsys, "score", bag, "--config", SCENARIO_FILE, "--json",
                             "--allow-incomplete", "--window", "20")
    assert code == 0, err
    (r,) = json.loads(out)
    assert r["scenario_source"] == "--config" and r["steps_planned"] == 1600
    assert r["missing_steps"] == [[240, 1599]] and r["rms"] == res.rms
    cfg = bag.parent / "short.yaml"
    cfg.write_text(SCENARIO_FILE.read_text().replace("duration: 400.0", "duration: 60.0")
                   .replace("score_window: 100.0", "score_window: 20.0"))
    assert "duration: 60.0" in cfg.read_text()
    code, out, err = cli_run(capsys, "score", bag, "--config", cfg, "--json")
    assert code == 0, err
    (r,) = json.loads(out)
    assert r["rms"] == res.rms and r["steps"] == res.steps and "missing" not in r
    code, out, err = cli_run(capsys, "replay", bag, "--config", cfg, "--json")
    assert code == 0 and json.loads(out)["identical"], err


def test_unreadable_rosbag2_directory_is_one_line(capsys, tmp_path):
    bad = tmp_path / "bad_bag"
    bad.mkdir()
    (bad / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 9\n"
                                       "  storage_identifier: sqlite3\n"
                                       "  relative_file_paths: [bad_bag_0.db3]\n")
    (bad / "bad_bag_0.db3").write_bytes(b"not a database")
    code, out, err = cli_run(capsys, "score", bad)
    assert code == 1 and out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert str(bad) in err
