"""The scenario of a run as data: each node's section message, their union, the bag's record.

Every parameter has one owner (:attr:`pcac_ros.core.scenario.Param.section`): the shared ones
(``/**``) and each node's own section. Each node publishes what it declared and validated --
the shared parameters and its own section, derived defaults resolved -- as one typed JSON
message on ``pcac/scenario`` (latched), :func:`section_message`. The recorder writes the union
of the messages it received (:func:`union_sections`; the shared parameters are the plant's)
as the bag's ``pcac_ros.scenario`` record, :func:`encode_record`, and :func:`decode_record` is
the one decoder of a record, old bags (one text entry per parameter) included. Nothing here
reads a params file: the nodes' own declarations are the truth.
"""
from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from typing import Any

from . import scenario

#: the ``format`` of section messages and records (a record without it: one entry per
#: parameter, as text, the bags of before)
FORMAT = 2
#: the node whose section carries the shared parameters
PLANT_SECTION = scenario.PLANT


def _json_value(value: Any) -> Any:
    """A parameter value as JSON can hold it: NaN (a number that does not apply) is null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (list, tuple)):
        return [float(v) for v in value]
    return value


def section_message(node: str, namespace: str, params: Mapping[str, Any]) -> str:
    """The JSON a node publishes on ``pcac/scenario``: ``{"format", "node", "namespace",
    "section", "parameters"}`` with every parameter it declares (the shared ones and its own
    section), typed; floats round-trip exactly."""
    names = [p.name for p in scenario.parameters_for_node(node)]
    return json.dumps({"format": FORMAT, "node": node, "namespace": namespace,
                       "section": node,
                       "parameters": {n: _json_value(params.get(n)) for n in names}})


def parse_section_message(text: str) -> dict[str, Any] | None:
    """``{"section", "namespace", "parameters"}`` of a message on ``pcac/scenario``, or None
    if it is not one. A plant's message of before (``{"node": "plant_sim", "scenario": {every
    parameter}}``) is read as the plant's section holding every parameter."""
    try:
        doc = json.loads(text)
    except ValueError:
        return None
    if not isinstance(doc, dict):
        return None
    if doc.get("format") == FORMAT and isinstance(doc.get("parameters"), dict):
        return {"section": str(doc.get("section") or doc.get("node") or ""),
                "namespace": str(doc.get("namespace") or "/"),
                "parameters": dict(doc["parameters"])}
    if isinstance(doc.get("scenario"), dict):
        return {"section": PLANT_SECTION, "namespace": str(doc.get("namespace") or "/"),
                "parameters": dict(doc["scenario"]), "everything": True}
    return None


def union_sections(sections: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The run's parameters from the section messages (section name -> parsed message).

    Each parameter comes from its owner's message, the shared ones from the plant's (from
    any node's while the plant's is missing). Returns ``{"parameters": {name: value},
    "sections": [names], "conflicts": {name: {section: value}}}``: ``conflicts`` lists shared
    parameters on which a node disagrees with the plant (nodes started with different files).
    """
    out: dict[str, Any] = {}
    conflicts: dict[str, dict[str, Any]] = {}
    order = sorted(sections, key=lambda s: (s != PLANT_SECTION, s))
    for name in order:
        message = sections[name]
        for key, value in message["parameters"].items():
            spec = scenario.PARAMETERS.get(key)
            if spec is None:
                continue
            if spec.section == scenario.SHARED:
                if key not in out:
                    out[key] = value
                elif out[key] != value:
                    conflicts.setdefault(key, {order[0]: out[key]})[name] = value
            elif spec.section == name:
                out[key] = value
            elif message.get("everything"):          # the old plant's: owners' messages win
                out.setdefault(key, value)
    return {"parameters": out, "sections": order, "conflicts": conflicts}


def encode_record(params: Mapping[str, Any], *, sections: Iterable[str] = (),
                  conflicts: Mapping[str, Any] | None = None) -> dict[str, str]:
    """The ``pcac_ros.scenario`` metadata record (MCAP metadata is str -> str): the
    parameters as one typed JSON text, and which nodes' sections they came from."""
    return {"format": str(FORMAT),
            "scenario": json.dumps({k: _json_value(v) for k, v in params.items()
                                    if k in scenario.PARAMETERS}),
            "sections": json.dumps(list(sections)),
            "conflicts": json.dumps(dict(conflicts or {}))}


def decode_record(record: Mapping[str, str]) -> dict[str, Any]:
    """The validated scenario of a ``pcac_ros.scenario`` record (this format or the one of
    before: one text entry per parameter). Parameters a record lacks take the schema's
    defaults. Raises :class:`pcac_ros.core.scenario.ScenarioError`."""
    if record.get("format") == str(FORMAT):
        try:
            values = json.loads(record["scenario"])
        except (KeyError, ValueError) as exc:
            raise scenario.ScenarioError(f"unreadable scenario record: {exc}") from None
        return decode_values(values)
    params = {}
    for name, text in record.items():
        spec = scenario.PARAMETERS.get(name)
        if spec is None or (text == "" and spec.type is not str):
            continue                          # not a scenario parameter; no value (null)
        params[name] = scenario.parse_value(name, text)
    return scenario.validate(params)


def decode_values(values: Mapping[str, Any]) -> dict[str, Any]:
    """The validated scenario of typed values (JSON: null = no value)."""
    params = {name: scenario.coerce(name, value) for name, value in values.items()
              if name in scenario.PARAMETERS and value is not None}
    return scenario.validate(params)


def scenario_from_messages(texts: Iterable[str], namespace: str | None = None) -> dict[str, Any]:
    """The validated scenario of a run from the messages recorded on ``pcac/scenario`` (a
    rosbag2 bag has no record): the union of every node's last section message (of
    ``namespace`` if given). Raises ScenarioError if there is no section message."""
    sections: dict[str, dict[str, Any]] = {}
    for text in texts:
        message = parse_section_message(text)
        if message is not None and (namespace is None or message["namespace"] == namespace):
            sections[message["section"]] = message
    if not sections:
        raise scenario.ScenarioError("no scenario message (pcac/scenario) of a pcac_ros node")
    return decode_values(union_sections(sections)["parameters"])
