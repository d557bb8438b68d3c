"""The scenario record: nodes' section messages, their union, the bag's record, one decoder."""
import json
import math
from pathlib import Path

import pytest

from pcac_ros.core import record, scenario
from pcac_ros.core.registry import controller_kind

CONFIG = Path(__file__).resolve().parent.parent / "config"
NODES = ("plant_sim", "disturbance", "lqg_controller", "pcac_controller")


def sections_of(params: dict, nodes=NODES, namespace: str = "/") -> dict:
    """What each node publishes, parsed as the recorder parses it: every node validates only
    its own parameters (shared + its section), as the nodes do."""
    out = {}
    for node in nodes:
        own = {p.name: params[p.name] for p in scenario.parameters_for_node(node)}
        checked = scenario.validate(own, node=node)
        message = record.parse_section_message(record.section_message(node, namespace, checked))
        out[message["section"]] = message
    return out


@pytest.mark.parametrize("config", sorted(p.stem for p in CONFIG.glob("*.yaml")))
def test_union_of_sections_is_the_scenario_file(config):
    """Every shipped scenario: the union of the four nodes' sections, through the record's
    encoding and the one decoder, is the scenario as the CLI reads the file, value for value
    (floats exact), apart from the recorder's own bag_path."""
    params = scenario.load_scenario_file(CONFIG / f"{config}.yaml")
    union = record.union_sections(sections_of(params))
    assert union["conflicts"] == {}
    # the decoder fills a missing parameter with its default: the union must carry them all
    assert set(union["parameters"]) == set(scenario.PARAMETERS) - {"bag_path"}
    decoded = record.decode_record(record.encode_record(union["parameters"],
                                                        sections=union["sections"]))
    expected = {k: v for k, v in params.items() if k != "bag_path"}
    got = {k: v for k, v in decoded.items() if k != "bag_path"}
    assert got == expected
    for name, value in expected.items():
        if isinstance(value, float):
            assert math.copysign(1, got[name]) == math.copysign(1, value)


def test_each_parameter_comes_from_its_owner():
    """A node's own section wins for its parameters even when another node's message carries
    a different value (e.g. an old plant message with every parameter); the shared ones come
    from the plant, and a node that disagrees on one is listed as a conflict."""
    params = scenario.load_scenario_file(CONFIG / "pcac_ts0.25.yaml")
    sections = sections_of(params, ("plant_sim", "pcac_controller", "disturbance"))
    sections["pcac_controller"]["parameters"]["model_order"] = 7
    sections["disturbance"]["parameters"]["sample_interval"] = 0.5
    union = record.union_sections(sections)
    assert union["parameters"]["model_order"] == 7
    assert union["parameters"]["sample_interval"] == params["sample_interval"]
    assert union["conflicts"] == {"sample_interval": {"plant_sim": params["sample_interval"],
                                                      "disturbance": 0.5}}
    old_plant = {"node": "plant_sim", "scenario": dict(params, model_order=3)}
    sections["plant_sim"] = record.parse_section_message(json.dumps(old_plant))
    assert record.union_sections(sections)["parameters"]["model_order"] == 7


def test_section_message_types_and_not_applicable_values():
    """Typed JSON: lists stay lists, floats round-trip exactly, NaN (a number that does not
    apply, as the nodes declare it) is null and decodes to the schema's default."""
    params = scenario.load_scenario_file(CONFIG / "mimo_2x2_ts0.25.yaml")
    checked = scenario.validate({p.name: params[p.name] for p in
                                 scenario.parameters_for_node("lqg_controller")},
                                node="lqg_controller")
    checked["internal_model_frequency"] = math.nan
    doc = json.loads(record.section_message("lqg_controller", "/robot1", checked))
    assert doc["namespace"] == "/robot1" and doc["section"] == "lqg_controller"
    assert doc["parameters"]["internal_model_frequency"] is None
    assert doc["parameters"]["plant_A"] == params["plant_A"]
    assert set(doc["parameters"]) == {p.name for p in
                                      scenario.parameters_for_node("lqg_controller")}


def test_old_record_of_one_text_per_parameter_decodes():
    """Bags of before: one str entry per parameter (repr floats, JSON lists, '' for null)."""
    params = scenario.load_scenario_file(CONFIG / "mimo_2x2_ts0.25.yaml")
    old = {}
    for name, value in params.items():
        if value is None:
            old[name] = ""
        elif isinstance(value, bool):
            old[name] = "true" if value else "false"
        elif isinstance(value, float):
            old[name] = repr(value)
        elif isinstance(value, list):
            old[name] = json.dumps(value)
        else:
            old[name] = str(value)
    old["use_sim_time"] = "true"                       # not a scenario parameter: skipped
    assert record.decode_record(old) == params


def test_scenario_from_messages_picks_the_namespace_and_needs_a_section():
    params = scenario.load_scenario_file(CONFIG / "lqg_im_ts0.25.yaml")
    other = scenario.load_scenario_file(CONFIG / "pcac_ts5.yaml")
    texts = [record.section_message(n, "/robot1", scenario.validate(
        {p.name: params[p.name] for p in scenario.parameters_for_node(n)}, node=n))
        for n in ("plant_sim", "disturbance", "lqg_controller")]
    texts += [record.section_message("plant_sim", "/robot2", other)]
    got = record.scenario_from_messages(texts, namespace="/robot1")
    assert got == {**params, "bag_path": ""}
    assert controller_kind(got).executable == "lqg_controller"
    with pytest.raises(scenario.ScenarioError, match="no scenario message"):
        record.scenario_from_messages(["not json", json.dumps({"node": "x"})])
