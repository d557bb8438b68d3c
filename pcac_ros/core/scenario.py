"""Scenario parameters: one schema for the ROS 2 nodes and the command-line tool.

A scenario file is a ROS 2 parameters YAML file::

    /**:
      ros__parameters:
        sample_interval: 0.25
        ...
    pcac_controller:
      ros__parameters:
        model_order: 20

Shared parameters live under ``/**``; node-specific ones under the node's name. Parameter names are
unique across sections, so :func:`load_scenario_file` flattens a file into one dict. Every
parameter has a type, a default, a valid range and a description (:data:`PARAMETERS`); the nodes
declare them from this table with ROS parameter descriptors, and :func:`validate` refuses unknown
names, wrong types and values out of range with a message that names the parameter, its value
and the valid range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .plant import peak_frequency
from .registry import CONTROLLERS


class ScenarioError(ValueError):
    """A scenario file or parameter is invalid; the message says which and why."""


@dataclass(frozen=True)
class Range:
    """A numeric parameter's valid interval, as data: the error text and the ROS parameter
    descriptor are both made from it (``None``: unbounded on that side; always finite)."""

    min: float | None = None
    max: float | None = None
    min_inclusive: bool = True
    max_inclusive: bool = True

    def contains(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.min is not None and not (value >= self.min if self.min_inclusive
                                         else value > self.min):
            return False
        if self.max is not None and not (value <= self.max if self.max_inclusive
                                         else value < self.max):
            return False
        return True

    def text(self) -> str:
        """``> 0``, ``>= 1``, ``0 < value < 1``, ``finite``."""
        if self.min is not None and self.max is not None:
            return (f"{self.min:g} {'<=' if self.min_inclusive else '<'} value "
                    f"{'<=' if self.max_inclusive else '<'} {self.max:.8g}")
        if self.min is not None:
            return f"{'>=' if self.min_inclusive else '>'} {self.min:g}"
        if self.max is not None:
            return f"{'<=' if self.max_inclusive else '<'} {self.max:.8g}"
        return "finite"


POSITIVE = Range(0.0, None, min_inclusive=False)
NON_NEGATIVE = Range(0.0, None)
FINITE = Range()


@dataclass(frozen=True)
class Param:
    """One scenario parameter: type, default, meaning, section and valid values.

    ``range`` (numbers) or ``choices`` (strings) say what is valid; ``note`` adds what depends
    on other parameters (checked by :func:`validate`); :attr:`valid` is the text of both.
    """

    name: str
    type: type            # float, int, bool or str
    default: Any          # None: computed from other parameters (see ``validate``)
    description: str
    section: str          # '/**' or a node name
    range: Range | None = None
    note: str = ""
    read_only: bool = True
    choices: tuple = ()

    @property
    def valid(self) -> str:
        """Human-readable valid values (used in every error message and ROS descriptor)."""
        if self.choices:
            base = ("one of " + ", ".join(self.choices)) if len(self.choices) > 2 \
                else " or ".join(self.choices)
        elif self.type is bool:
            base = "true or false"
        elif self.range is not None:
            base = self.range.text()
        else:
            base = "a file path" if self.name.endswith("_path") else "a string"
        return f"{base} {self.note}".strip() if self.note else base

    def check(self, value: Any) -> bool:
        """Whether ``value`` (of the right type) is valid on its own."""
        if self.choices:
            return value in self.choices
        if self.range is not None:
            return self.range.contains(value)
        return True


SHARED = "/**"

PLANT, DIST, LQG, PCAC, RECORDER = ("plant_sim", "disturbance", "lqg_controller",
                                    "pcac_controller", "recorder")

PARAMETERS: dict[str, Param] = {p.name: p for p in [
    # --- shared --------------------------------------------------------------------------
    Param("controller", str, "pcac", "controller in the loop", SHARED,
          choices=tuple(CONTROLLERS)),
    Param("scenario_name", str, "", "name of the scenario in tables and bags (pcac-ros run "
          "sets it to the scenario file's name)", SHARED),
    Param("sample_interval", float, 0.25, "sample interval T_s [s/step]", SHARED, POSITIVE),
    Param("duration", float, 400.0, "run length [s]", SHARED, POSITIVE),
    Param("score_window", float, 100.0, "RMS over the last score_window seconds", SHARED,
          POSITIVE, "and <= duration"),
    Param("natural_frequency", float, 2 * math.pi, "plant modal frequency w_n [rad/s] (51)",
          SHARED, POSITIVE),
    Param("damping_ratio", float, 0.01, "plant modal damping zeta (51)", SHARED,
          Range(0.0, 1 / math.sqrt(2), max_inclusive=False),
          "(= 1/sqrt(2): a peak-amplification frequency exists)"),
    Param("substeps", int, 0, "fine steps N per sample interval; 0: N = max(10, ceil(T_s/0.005))",
          SHARED, Range(0)),
    Param("clock_mode", str, "lockstep", "lockstep: plant is the time authority; realtime: "
          "wall-clock sampling with deadline misses", SHARED,
          choices=("lockstep", "realtime")),
    # --- plant_sim -----------------------------------------------------------------------
    Param("input_timeout", float, 10.0, "lockstep: seconds the plant waits for u and w before "
          "it aborts the run", PLANT, POSITIVE),
    Param("wait_for_recorder", bool, False, "lockstep: do not start until a recorder subscribes "
          "to every topic of the run", PLANT),
    # --- disturbance ---------------------------------------------------------------------
    Param("amplitude", float, 1.0, "disturbance amplitude", DIST, FINITE),
    Param("frequency", float, None, "disturbance frequency [rad/s]; default: the plant's "
          "peak-amplification frequency w_p = w_n sqrt(1 - 2 zeta^2)", DIST, NON_NEGATIVE),
    Param("phase", float, 0.0, "disturbance phase [rad]", DIST, FINITE),
    # --- lqg_controller ------------------------------------------------------------------
    Param("internal_model", bool, False, "LQG with internal model of the disturbance (12)-(23)",
          LQG),
    Param("model_frequency_factor", float, 1.0, "alpha: design model's peak frequency is "
          "alpha * w_p (docs/conventions.md)", LQG, POSITIVE),
    Param("control_weight", float, 1.0, "R2 of (5)", LQG, POSITIVE),
    Param("measurement_noise", float, 1e-8, "V2 of (8)-(9)", LQG, POSITIVE),
    Param("internal_model_noise", float, 1.0, "eps_im: observer process noise on the "
          "internal-model states", LQG, NON_NEGATIVE),
    # --- pcac_controller -----------------------------------------------------------------
    Param("model_order", int, 20, "n_hat, identification window (24)", PCAC, Range(1)),
    Param("horizon", int, 50, "ell, prediction horizon (43)", PCAC, Range(2)),
    Param("output_weight", float, 1000.0, "Q = output_weight * I (48)", PCAC, POSITIVE),
    Param("move_weight", float, 1e-4, "R = move_weight * I (48)", PCAC, POSITIVE),
    Param("u_max", float, 10.0, "U_max = -U_min (49)", PCAC, POSITIVE),
    Param("du_max", float, 5.0, "Delta U_max = -Delta U_min (50)", PCAC, POSITIVE),
    Param("p0", float, 1.0, "P_0 = p0 * I (25)", PCAC, POSITIVE),
    Param("theta0", float, 1e-10, "every entry of theta_0 (25)", PCAC, FINITE),
    Param("forgetting_eta", float, 0.1, "eta of VRF (34)", PCAC, POSITIVE),
    Param("tau_n", int, 40, "tau_n, short VRF window (35)", PCAC, Range(1),
          "(= p) and < tau_d"),
    Param("tau_d", int, 200, "tau_d, long VRF window (35)", PCAC, Range(4, None, False),
          "and > tau_n"),
    Param("significance", float, 0.001, "alpha_F, VRF significance level (36)", PCAC,
          Range(0.0, 1.0, False, False)),
    # --- recorder ------------------------------------------------------------------------
    Param("bag_path", str, "", "MCAP file to write (recorder)", RECORDER),
]}


def parameters_for_node(node: str) -> list[Param]:
    """Parameters a node declares: the shared ones plus its own section."""
    return [p for p in PARAMETERS.values() if p.section in (SHARED, node)]


def defaults() -> dict[str, Any]:
    return {k: p.default for k, p in PARAMETERS.items()}


def coerce(name: str, value: Any) -> Any:
    """Type-check one parameter value (ints are accepted for float parameters)."""
    if name not in PARAMETERS:
        raise ScenarioError(f"unknown parameter '{name}' (known: {', '.join(sorted(PARAMETERS))})")
    spec = PARAMETERS[name]
    t = spec.type
    ok = (isinstance(value, bool) if t is bool
          else isinstance(value, int) and not isinstance(value, bool) if t is int
          else isinstance(value, (int, float)) and not isinstance(value, bool) if t is float
          else isinstance(value, str))
    if not ok:
        raise ScenarioError(f"parameter '{name}' = {value!r} has type {type(value).__name__}, "
                            f"expected {t.__name__} ({spec.valid})")
    return float(value) if t is float else value


def parse_value(name: str, text: str) -> Any:
    """Value of a ``--param NAME=VALUE`` override, parsed as YAML scalar then type-checked."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"parameter '{name}': cannot parse value {text!r}: {exc}") from None
    return coerce(name, _text_value(name, value, text))


def _text_value(name: str, value: Any, text: str) -> Any:
    """YAML 1.1 reads ``1e-8`` (no dot) as a string; a float parameter takes it as a number."""
    spec = PARAMETERS.get(name)
    if spec is None:
        return value
    if spec.type is str and not isinstance(value, str):
        return text
    if spec.type is float and isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def validate(params: dict[str, Any]) -> dict[str, Any]:
    """Complete ``params`` with defaults, check every value, return the full flat dict.

    Raises
    ------
    ScenarioError
        naming the first offending parameter, its value and its valid range.
    """
    full = defaults()
    for name, value in params.items():
        full[name] = coerce(name, value)
    for name, spec in PARAMETERS.items():
        value = full[name]
        if value is None:
            continue
        if not spec.check(value):
            raise ScenarioError(f"parameter '{name}' = {value!r} is out of range: valid is {spec.valid}")
    if full["score_window"] > full["duration"]:
        raise ScenarioError(f"parameter 'score_window' = {full['score_window']!r} is out of range: "
                            f"valid is > 0 and <= duration ({full['duration']!r})")
    if not full["tau_n"] < full["tau_d"]:
        raise ScenarioError(f"parameter 'tau_n' = {full['tau_n']!r} is out of range: valid is "
                            f">= 1 and < tau_d ({full['tau_d']!r})")
    if full["sample_interval"] > full["duration"]:
        raise ScenarioError(f"parameter 'sample_interval' = {full['sample_interval']!r} is out of "
                            f"range: valid is > 0 and <= duration ({full['duration']!r})")
    if full["frequency"] is None:
        full["frequency"] = peak_frequency(full["natural_frequency"], full["damping_ratio"])
    return full


def read_yaml_sections(path: str | Path) -> dict[str, dict[str, Any]]:
    """``{section: {name: value}}`` of a ROS 2 params file, with errors naming the file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read scenario file: {exc.strerror}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: malformed YAML: {exc}".replace("\n", " ")) from None
    if not isinstance(doc, dict) or not doc:
        raise ScenarioError(f"{path}: not a ROS 2 parameters file (expected a mapping of node "
                            "names to 'ros__parameters')")
    sections = {}
    for node, body in doc.items():
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ScenarioError(f"{path}: section '{node}' has no 'ros__parameters' mapping")
        values = body["ros__parameters"] or {}
        if not isinstance(values, dict):
            raise ScenarioError(f"{path}: '{node}: ros__parameters' is not a mapping")
        sections[str(node).lstrip("/") if str(node) != "/**" else "/**"] = values
    return sections


def load_scenario_file(path: str | Path, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Read, flatten and validate a scenario file; ``overrides`` win over the file."""
    flat: dict[str, Any] = {}
    for node, values in read_yaml_sections(path).items():
        for name, value in values.items():
            if name in ("use_sim_time",):
                continue
            if name not in PARAMETERS:
                raise ScenarioError(f"{path}: unknown parameter '{name}' in section '{node}'")
            expected = PARAMETERS[name].section
            if node not in ("/**", expected) and expected != SHARED:
                raise ScenarioError(f"{path}: parameter '{name}' belongs to section "
                                    f"'{expected}', found in '{node}'")
            try:
                flat[name] = coerce(name, value)
            except ScenarioError as exc:
                raise ScenarioError(f"{path}: {exc}") from None
    flat.update(overrides or {})
    try:
        return validate(flat)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def dump_scenario_yaml(params: dict[str, Any]) -> str:
    """Write a flat parameter dict as a sectioned ROS 2 params file (inverse of loading)."""
    sections: dict[str, dict[str, Any]] = {}
    for name, value in params.items():
        if value is None or name not in PARAMETERS:
            continue
        sections.setdefault(PARAMETERS[name].section, {})[name] = value
    doc = {sec: {"ros__parameters": vals} for sec, vals in sections.items()}
    return yaml.safe_dump(doc, sort_keys=False)
