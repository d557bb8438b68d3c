"""Scenario files: loading, validation messages, defaults and the YAML round trip."""
import math
import re
from pathlib import Path

import pytest
import yaml

from pcac_ros.core.registry import controller_label
from pcac_ros.core.scenario import (PARAMETERS, ScenarioError, defaults,
                                    dump_scenario_yaml, load_scenario_file, parse_value,
                                    read_yaml_sections, section_applies, validate)

CONFIG = Path(__file__).resolve().parents[1] / "config"
CONFIG_FILES = sorted(CONFIG.glob("*.yaml"))


def write(tmp_path, text, name="scenario.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def scenario_text(shared=None, sections=None):
    doc = {"/**": {"ros__parameters": dict(shared or {})}}
    for sec, vals in (sections or {}).items():
        doc[sec] = {"ros__parameters": dict(vals)}
    return yaml.safe_dump(doc)


# --- the shipped scenarios ----------------------------------------------------------------------
def test_config_directory_has_the_paper_scenarios():
    names = {p.stem for p in CONFIG_FILES}
    for c in ("open_loop", "lqg", "lqg_im", "pcac"):
        for ts in ("0.05", "0.25", "5"):
            assert f"{c}_ts{ts}" in names


@pytest.mark.parametrize("path", CONFIG_FILES, ids=[p.name for p in CONFIG_FILES])
def test_every_config_loads_and_matches_its_name(path):
    params = load_scenario_file(path)
    match = re.fullmatch(r"(open_loop|lqg|lqg_im|pcac)_ts([0-9.]+)", path.stem)
    if match is None:               # not one of the paper scenarios: loading is the test
        return
    label, ts = match.groups()
    assert controller_label(params) == label
    assert params["sample_interval"] == float(ts)
    # paper values (Section V)
    assert params["duration"] == 400.0 and params["score_window"] == 100.0
    assert params["natural_frequency"] == pytest.approx(2 * math.pi, rel=1e-15)
    assert params["damping_ratio"] == 0.01
    assert params["frequency"] == pytest.approx(2 * math.pi * math.sqrt(1 - 2 * 0.01 ** 2),
                                                rel=1e-15)
    if label == "pcac":
        expect = dict(model_order=20, horizon=50, output_weight=1000.0, move_weight=1e-4,
                      u_max=10.0, du_max=5.0, p0=1.0, theta0=1e-10, forgetting_eta=0.1,
                      tau_n=40, tau_d=200, significance=0.001)
        assert {k: params[k] for k in expect} == expect
    if label.startswith("lqg"):
        assert params["model_frequency_factor"] == 1.0
        assert params["internal_model"] is (label == "lqg_im")
    # every value has its declared type
    for name, value in params.items():
        assert isinstance(value, PARAMETERS[name].type), name


@pytest.mark.parametrize("path", CONFIG_FILES, ids=[p.name for p in CONFIG_FILES])
def test_dump_round_trips_through_load(path, tmp_path):
    params = load_scenario_file(path)
    again = load_scenario_file(write(tmp_path, dump_scenario_yaml(params)))
    assert again == params


def test_dump_round_trip_non_default_values(tmp_path):
    params = validate({"controller": "lqg", "sample_interval": 0.1, "internal_model": True,
                       "model_frequency_factor": 0.8374619283746, "phase": -1.0 / 3.0,
                       "frequency": 3.3, "bag_path": "bags/x y.mcap", "substeps": 17})
    text = dump_scenario_yaml(params)
    sections = read_yaml_sections(write(tmp_path, text))
    # node-specific parameters land in their node's section
    assert "internal_model" in sections["/**/lqg_controller"]
    assert "sample_interval" in sections["/**"]
    assert load_scenario_file(tmp_path / "scenario.yaml") == params


# --- defaults -------------------------------------------------------------------------------------
def test_default_disturbance_frequency_is_peak_frequency():
    p = validate({})
    assert p["frequency"] == pytest.approx(2 * math.pi * math.sqrt(1 - 2 * 0.01 ** 2), rel=1e-15)
    p = validate({"natural_frequency": 3.0, "damping_ratio": 0.3})
    assert p["frequency"] == pytest.approx(3.0 * math.sqrt(1 - 2 * 0.09), rel=1e-15)
    # an explicit frequency is kept
    assert validate({"frequency": 1.25})["frequency"] == 1.25


def test_defaults_complete_and_valid():
    d = defaults()
    assert set(d) == set(PARAMETERS)
    full = validate({})
    assert set(full) == set(PARAMETERS)
    assert full["sample_interval"] == 0.25 and full["controller"] == "pcac"


def test_int_accepted_for_float_and_converted():
    p = validate({"sample_interval": 1, "u_max": 3})
    assert p["sample_interval"] == 1.0 and isinstance(p["sample_interval"], float)
    assert isinstance(p["u_max"], float)


# --- errors ---------------------------------------------------------------------------------------
def assert_message(exc, *parts):
    msg = str(exc.value)
    for part in parts:
        assert part in msg, (part, msg)


def test_unknown_parameter(tmp_path):
    with pytest.raises(ScenarioError) as e:
        validate({"sample_intervall": 0.25})
    assert_message(e, "sample_intervall")
    path = write(tmp_path, scenario_text({"sample_interval": 0.25, "bogus_gain": 3.0}))
    with pytest.raises(ScenarioError) as e:
        load_scenario_file(path)
    assert_message(e, "bogus_gain", str(path))


@pytest.mark.parametrize("name,value,valid", [
    ("sample_interval", "fast", "> 0"),                 # string for float
    ("model_order", 20.5, ">= 1"),                       # float for int
    ("model_order", 20.0, ">= 1"),                       # integral float for int
    ("u_max", True, "> 0"),                              # bool for float
    ("tau_n", False, "tau_d"),                           # bool for int
    ("internal_model", 1, "true or false"),              # int for bool
    ("controller", 3, "open_loop"),                      # int for str
])
def test_wrong_type(name, value, valid, tmp_path):
    with pytest.raises(ScenarioError) as e:
        validate({name: value})
    assert_message(e, f"'{name}'", repr(value), valid)
    section = PARAMETERS[name].section
    text = (scenario_text({name: value}) if section == "/**"
            else scenario_text({}, {section: {name: value}}))
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as e:
        load_scenario_file(path)
    assert_message(e, str(path), f"'{name}'", repr(value), valid)


@pytest.mark.parametrize("params,name,value,valid", [
    ({"sample_interval": 0.0}, "sample_interval", 0.0, "> 0"),
    ({"sample_interval": -0.25}, "sample_interval", -0.25, "> 0"),
    ({"sample_interval": float("nan")}, "sample_interval", float("nan"), "> 0"),
    ({"sample_interval": float("inf")}, "sample_interval", float("inf"), "> 0"),
    ({"model_order": 0}, "model_order", 0, ">= 1"),
    ({"model_order": -3}, "model_order", -3, ">= 1"),
    ({"tau_n": 200, "tau_d": 200}, "tau_n", 200, "< tau_d"),
    ({"tau_n": 250}, "tau_n", 250, "< tau_d"),
    ({"u_max": 0.0}, "u_max", 0.0, "> 0"),
    ({"u_max": -10.0}, "u_max", -10.0, "> 0"),
    ({"du_max": 0.0}, "du_max", 0.0, "> 0"),
    ({"score_window": 500.0}, "score_window", 500.0, "<= duration"),
    ({"duration": 50.0}, "score_window", 100.0, "<= duration"),
    ({"damping_ratio": 0.75}, "damping_ratio", 0.75, "0.7071"),
    ({"damping_ratio": 1 / math.sqrt(2)}, "damping_ratio", 1 / math.sqrt(2), "0.7071"),
    ({"damping_ratio": 0.70711}, "damping_ratio", 0.70711, "0.7071"),
    ({"damping_ratio": -0.01}, "damping_ratio", -0.01, "0 <="),
    ({"significance": 1.0}, "significance", 1.0, "< 1"),
    ({"horizon": 1}, "horizon", 1, ">= 2"),
    ({"controller": "mpc"}, "controller", "mpc", "pcac"),
])
def test_out_of_range(params, name, value, valid, tmp_path):
    with pytest.raises(ScenarioError) as e:
        validate(params)
    assert_message(e, f"'{name}'", repr(value), valid)
    # the same through a file (all given under the section they belong to)
    shared, sections = {}, {}
    for k, v in params.items():
        sec = PARAMETERS[k].section
        (shared if sec == "/**" else sections.setdefault(sec, {}))[k] = v
    path = write(tmp_path, scenario_text(shared, sections))
    with pytest.raises(ScenarioError) as e:
        load_scenario_file(path)
    assert_message(e, str(path), f"'{name}'", valid)


def test_malformed_yaml(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    sample_interval: [0.25\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario_file(path)
    assert_message(e, str(path))
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("text", ["", "just a string\n", "- 1\n- 2\n",
                                  "/**:\n  sample_interval: 0.25\n",
                                  "/**:\n  ros__parameters: [1, 2]\n"])
def test_not_a_parameters_file(text, tmp_path):
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as e:
        load_scenario_file(path)
    assert_message(e, str(path))


def test_missing_file(tmp_path):
    path = tmp_path / "does_not_exist.yaml"
    with pytest.raises(ScenarioError) as e:
        load_scenario_file(path)
    assert_message(e, str(path))


def test_parameter_in_wrong_node_section(tmp_path):
    path = write(tmp_path, scenario_text({}, {"lqg_controller": {"model_order": 20}}))
    with pytest.raises(ScenarioError) as e:
        load_scenario_file(path)
    assert_message(e, str(path), "model_order", "pcac_controller", "lqg_controller")


def test_shared_parameter_may_be_given_in_a_node_section(tmp_path):
    path = write(tmp_path, scenario_text({}, {"plant_sim": {"sample_interval": 0.5}}))
    assert load_scenario_file(path)["sample_interval"] == 0.5


def test_overrides_win_and_are_validated(tmp_path):
    path = CONFIG / "pcac_ts0.25.yaml"
    assert load_scenario_file(path, {"sample_interval": 0.5})["sample_interval"] == 0.5
    with pytest.raises(ScenarioError) as e:
        load_scenario_file(path, {"sample_interval": -1.0})
    assert_message(e, "sample_interval", "-1.0", "> 0")


def test_parse_value():
    assert parse_value("sample_interval", "0.5") == 0.5
    assert parse_value("model_order", "12") == 12
    assert parse_value("internal_model", "true") is True
    assert parse_value("bag_path", "123") == "123"          # str parameter stays a string
    with pytest.raises(ScenarioError) as e:
        parse_value("model_order", "twelve")
    assert_message(e, "model_order", "twelve")
    with pytest.raises(ScenarioError) as e:
        parse_value("sample_interval", "[0.5")
    assert_message(e, "sample_interval")


@pytest.mark.parametrize("key, node, namespace, applies", [
    ("/**", "plant_sim", "/robot1", True),
    ("/**/plant_sim", "plant_sim", "/robot1", True),
    ("/**/plant_sim", "plant_sim", "/", True),
    ("/**/plant_sim", "disturbance", "/", False),
    ("plant_sim", "plant_sim", "/", True),
    ("/plant_sim", "plant_sim", "/", True),
    ("plant_sim", "plant_sim", "/robot1", False),          # rcl: a bare name is the root's
    ("/robot1/plant_sim", "plant_sim", "/robot1", True),
    ("/robot1/plant_sim", "plant_sim", "/robot2", False),
    ("/robot1/plant_sim", "plant_sim", "/", False),
])
def test_section_applies_as_rcl_reads_the_key(key, node, namespace, applies):
    assert section_applies(key, node, namespace) is applies


def test_wildcard_node_sections_load(tmp_path):
    text = ("/**:\n  ros__parameters:\n    controller: lqg\n"
            "/**/lqg_controller:\n  ros__parameters:\n    internal_model: true\n")
    p = load_scenario_file(write(tmp_path, text))
    assert p["internal_model"] is True and p["controller"] == "lqg"



def test_controller_sections_come_from_the_registry(tmp_path):
    from pcac_ros.core.registry import CONTROLLERS, GRAPH_NODES
    from pcac_ros.core.scenario import SHARED, controller_parameters
    kinds = {c.section for c in CONTROLLERS.values() if c.section}
    # every parameter lives in the shared section, a graph node's, or a controller kind's
    assert {p.section for p in PARAMETERS.values()} == {SHARED, *GRAPH_NODES, *kinds}
    for kind, c in CONTROLLERS.items():
        rows = controller_parameters(kind)
        if c.executable:
            # ROS applies a params-file section by node name: the section is the node's
            assert c.section == c.executable and rows, kind
        else:
            assert rows == [] and c.section == "", kind
    assert "internal_model_frequency" in {p.name for p in controller_parameters("lqg")}
    assert "model_order" in {p.name for p in controller_parameters("pcac")}
    # a controller parameter in another controller's section is refused, naming its own
    path = write(tmp_path, scenario_text(sections={"/**/lqg_controller": {"horizon": 5}}))
    with pytest.raises(ScenarioError, match="belongs to section 'pcac_controller'"):
        load_scenario_file(path)
