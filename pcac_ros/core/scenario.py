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

from .registry import CONTROLLERS

#: values of ``plant_model``
PLANT_MODELS = ("paper", "state_space", "transfer_function")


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
    type: type            # float, int, bool, str, or list (of floats)
    default: Any          # None: computed from other parameters (see ``validate``)
    description: str
    section: str          # '/**' or a node name
    range: Range | None = None
    note: str = ""
    read_only: bool = True
    choices: tuple = ()
    #: list parameters: a single number is accepted as a list of one (e.g. one noise level
    #: for every output)
    scalar_ok: bool = False

    @property
    def valid(self) -> str:
        """Human-readable valid values (used in every error message and ROS descriptor)."""
        if self.choices:
            base = ("one of " + ", ".join(self.choices)) if len(self.choices) > 2 \
                else " or ".join(self.choices)
        elif self.type is bool:
            base = "true or false"
        elif self.type is list:
            item = f"each {self.range.text()}" if self.range is not None else "each finite"
            base = f"a list of numbers ({item})" + (" or one number" if self.scalar_ok else "")
        elif self.range is not None:
            base = self.range.text()
        else:
            base = "a file path" if self.name.endswith("_path") else "a string"
        return f"{base} {self.note}".strip() if self.note else base

    def check(self, value: Any) -> bool:
        """Whether ``value`` (of the right type) is valid on its own."""
        if self.choices:
            return value in self.choices
        if self.type is list:
            rng = self.range or FINITE
            return all(rng.contains(v) for v in value)
        if self.range is not None:
            return self.range.contains(value)
        return True


SHARED = "/**"

#: the sections of the graph's own nodes (registry.GRAPH_NODES: a section is its node's name)
PLANT, DIST, RECORDER = "plant_sim", "disturbance", "recorder"
#: a controller's section is its registry entry's (ControllerKind.section)
LQG, PCAC = CONTROLLERS["lqg"].section, CONTROLLERS["pcac"].section

#: parameters whose default (None) :func:`validate` derives from others (w_p of the paper plant,
#: the first harmonic's values): a validated scenario carries them resolved, so a template for
#: runs with another plant must leave them out and let each run derive its own
DERIVED_DEFAULTS = ("frequency", "change_frequency", "change_amplitude",
                    "internal_model_frequency")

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
    Param("disturbance_hold", str, "cubic", "how the plant interpolates w between fine points: "
          "cubic (through the four nearest samples, error O(h^4)) or linear (first-order hold, "
          "O(h^2)); docs/conventions.md", SHARED, choices=("cubic", "linear")),
    Param("substeps", int, 0, "fine steps N per sample interval; 0: N = max(10, ceil(T_s/0.005))",
          SHARED, Range(0)),
    Param("clock_mode", str, "lockstep", "lockstep: plant is the time authority; realtime: "
          "wall-clock sampling with deadline misses", SHARED,
          choices=("lockstep", "realtime")),
    # --- the plant (docs/plants.md) ------------------------------------------------------
    Param("plant_model", str, "paper", "paper: (51)-(53) from natural_frequency and "
          "damping_ratio; state_space: plant_A, plant_B, plant_C, plant_D1; transfer_function: "
          "plant_num / plant_den (SISO, matched disturbance)", SHARED,
          choices=PLANT_MODELS),
    Param("state_dim", int, 0, "state_space: n, the number of states", SHARED, Range(0)),
    Param("input_count", int, 1, "state_space: m, the number of control inputs", SHARED,
          Range(1)),
    Param("output_count", int, 1, "state_space: p, the number of measured outputs", SHARED,
          Range(1)),
    Param("disturbance_count", int, 1, "state_space: l_w, the number of disturbance channels",
          SHARED, Range(1)),
    Param("plant_A", list, [], "state_space: A of x' = A x + B u + D1 w, row-major (n*n)",
          SHARED),
    Param("plant_B", list, [], "state_space: B, row-major (n*m)", SHARED),
    Param("plant_C", list, [], "state_space: C of y = C x, row-major (p*n)", SHARED),
    Param("plant_D1", list, [], "state_space: D1, row-major (n*l_w); empty: D1 = B (matched, "
          "needs l_w = m)", SHARED),
    Param("plant_num", list, [], "transfer_function: numerator, descending powers of s",
          SHARED),
    Param("plant_den", list, [], "transfer_function: denominator, descending powers of s "
          "(degree > numerator degree: strictly proper)", SHARED),
    Param("sensor_noise_std", list, [0.0], "standard deviation of the sensor noise v_k of "
          "each output (one number: every output); the controller sees y(k T_s) + v_k", SHARED,
          NON_NEGATIVE, scalar_ok=True),
    Param("noise_seed", int, 0, "seed of the sensor noise (the same seed gives the same run)",
          SHARED, Range(0)),
    # --- plant_sim -----------------------------------------------------------------------
    Param("input_timeout", float, 10.0, "lockstep: seconds the plant waits for u and w before "
          "it aborts the run", PLANT, POSITIVE),
    Param("wait_for_recorder", bool, True, "the run is recorded: y_0 is published only once a "
          "recorder's subscriptions to every topic of the run are matched (in any start order); "
          "false: a run without a recorder", PLANT),
    # --- disturbance ---------------------------------------------------------------------
    Param("amplitude", float, 1.0, "disturbance amplitude", DIST, FINITE),
    Param("frequency", float, None, "disturbance frequency [rad/s]; default: the plant's "
          "peak-amplification frequency w_p = w_n sqrt(1 - 2 zeta^2)", DIST, NON_NEGATIVE),
    Param("phase", float, 0.0, "disturbance phase [rad]", DIST, FINITE),
    Param("extra_amplitudes", list, [], "amplitudes of harmonics added to the first", DIST),
    Param("extra_frequencies", list, [], "their frequencies [rad/s] (as many as "
          "extra_amplitudes)", DIST, NON_NEGATIVE),
    Param("extra_phases", list, [], "their phases [rad] (as many as extra_amplitudes; empty: "
          "all 0)", DIST),
    Param("change_time", float, 0.0, "from this time [s] on the first harmonic has "
          "change_frequency and change_amplitude, phase-continuous", DIST, NON_NEGATIVE),
    Param("change_frequency", float, None, "the first harmonic's frequency after change_time "
          "[rad/s]; default: frequency (no change)", DIST, NON_NEGATIVE),
    Param("change_amplitude", float, None, "the first harmonic's amplitude after change_time; "
          "default: amplitude", DIST, FINITE),
    Param("channel_gains", list, [], "l_w > 1: channel j's disturbance is channel_gains[j] "
          "times the signal (with its phases shifted by channel_phases[j]); empty: all 1", DIST),
    Param("channel_phases", list, [], "l_w > 1: phase shift of channel j [rad]; empty: all 0",
          DIST),
    # --- lqg_controller ------------------------------------------------------------------
    Param("internal_model", bool, False, "LQG with internal model of the disturbance (12)-(23)",
          LQG),
    Param("model_frequency_factor", float, 1.0, "alpha: paper plant: the design model's peak "
          "frequency is alpha * w_p; other plants: the internal model's frequency is alpha * "
          "internal_model_frequency (docs/conventions.md)", LQG, POSITIVE),
    Param("internal_model_frequency", float, None, "frequency [rad/s] the internal model is "
          "designed for (times alpha); default: the paper plant's w_p (needed for other "
          "plant models)", LQG, POSITIVE),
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
    Param("forgetting", str, "vrf", "vrf: variable-rate forgetting (34)-(36); constant: "
          "lambda_k = forgetting_factor; none: ordinary RLS (lambda_k = 1)", PCAC,
          choices=("vrf", "constant", "none")),
    Param("forgetting_factor", float, 0.99, "forgetting = constant: lambda", PCAC,
          Range(0.0, 1.0, min_inclusive=False)),
    # --- recorder ------------------------------------------------------------------------
    Param("bag_path", str, "", "MCAP file to write (recorder)", RECORDER),
]}
# a controller kind may carry its parameter rows in its registry entry (data: the registry
# imports nothing), filed under its section
for _kind in CONTROLLERS.values():
    for _row in _kind.parameters:
        _row = dict(_row)
        if _row.get("range") is not None:
            _row["range"] = Range(*_row["range"])
        PARAMETERS[_row["name"]] = Param(section=_kind.section, **_row)


def parameters_for_node(node: str) -> list[Param]:
    """Parameters a node declares: the shared ones plus its own section."""
    return [p for p in PARAMETERS.values() if p.section in (SHARED, node)]


def controller_parameters(kind: str) -> list[Param]:
    """The parameter rows of a controller kind: its registry section's (none without one)."""
    section = CONTROLLERS[kind].section
    return [p for p in PARAMETERS.values() if section and p.section == section]


def defaults() -> dict[str, Any]:
    """Every parameter's default (lists are fresh copies)."""
    return {k: list(p.default) if isinstance(p.default, list) else p.default
            for k, p in PARAMETERS.items()}


def coerce(name: str, value: Any) -> Any:
    """Type-check one parameter value (ints are accepted for float parameters)."""
    if name not in PARAMETERS:
        raise ScenarioError(f"unknown parameter '{name}' (known: {', '.join(sorted(PARAMETERS))})")
    spec = PARAMETERS[name]
    t = spec.type
    if t is list:
        return _coerce_list(spec, value)
    ok = (isinstance(value, bool) if t is bool
          else isinstance(value, int) and not isinstance(value, bool) if t is int
          else isinstance(value, (int, float)) and not isinstance(value, bool) if t is float
          else isinstance(value, str))
    if not ok:
        raise ScenarioError(f"parameter '{name}' = {value!r} has type {type(value).__name__}, "
                            f"expected {t.__name__} ({spec.valid})")
    return float(value) if t is float else value


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _coerce_list(spec: Param, value: Any) -> list[float]:
    if spec.scalar_ok and _is_number(value):
        return [float(value)]
    if isinstance(value, (list, tuple)) and all(_is_number(v) for v in value):
        return [float(v) for v in value]
    raise ScenarioError(f"parameter '{spec.name}' = {value!r} has type "
                        f"{type(value).__name__}, expected {spec.valid}")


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


def validate(params: dict[str, Any], node: str | None = None) -> dict[str, Any]:
    """Complete ``params`` with defaults, check every value, return the full flat dict.

    ``node``: validate for that node only (the shared parameters and its own section): a
    parameter it does not declare is not required (e.g. the disturbance's ``frequency`` for a
    controller node).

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
            raise ScenarioError(f"parameter '{name}' = {value!r} is out of range: valid is "
                                f"{spec.valid}")
    if full["score_window"] > full["duration"]:
        raise ScenarioError(f"parameter 'score_window' = {full['score_window']!r} is out of range: "
                            f"valid is > 0 and <= duration ({full['duration']!r})")
    if not full["tau_n"] < full["tau_d"]:
        raise ScenarioError(f"parameter 'tau_n' = {full['tau_n']!r} is out of range: valid is "
                            f">= 1 and < tau_d ({full['tau_d']!r})")
    if full["sample_interval"] > full["duration"]:
        raise ScenarioError(f"parameter 'sample_interval' = {full['sample_interval']!r} is out of "
                            f"range: valid is > 0 and <= duration ({full['duration']!r})")
    check_plant(full)
    check_disturbance(full)
    from .plant import peak_frequency  # here: reading a params file needs no numerics
    visible = set(PARAMETERS) if node is None else {p.name for p in parameters_for_node(node)}
    if full["frequency"] is None and "frequency" in visible:
        if full["plant_model"] != "paper":
            raise ScenarioError(f"parameter 'frequency' is required with plant_model = "
                                f"{full['plant_model']!r} (the default, the peak-amplification "
                                "frequency w_p, is defined for the paper plant only)")
        full["frequency"] = peak_frequency(full["natural_frequency"], full["damping_ratio"])
    if full["change_frequency"] is None:
        full["change_frequency"] = full["frequency"]       # None outside the disturbance
    if full["change_amplitude"] is None:
        full["change_amplitude"] = full["amplitude"]
    if full["internal_model_frequency"] is None and full["plant_model"] == "paper":
        full["internal_model_frequency"] = peak_frequency(full["natural_frequency"],
                                                          full["damping_ratio"])
    if (full["controller"] == "lqg" and full["internal_model"]
            and full["internal_model_frequency"] is None and "internal_model" in visible):
        raise ScenarioError("parameter 'internal_model_frequency' is required for LQG with an "
                            f"internal model of a {full['plant_model']} plant")
    return full


def _sized(params: dict[str, Any], name: str, expected: int, what: str) -> None:
    given = len(params[name])
    if given != expected:
        raise ScenarioError(f"parameter '{name}' has {given} entries, expected {expected} "
                            f"({what})")


def check_plant(params: dict[str, Any]) -> None:
    """Sizes and consistency of the plant parameters of ``plant_model`` (raises
    :class:`ScenarioError` naming the parameter, the expected size and what was given)."""
    model = params["plant_model"]
    if model == "state_space":
        n, m, p, lw = (params[k] for k in ("state_dim", "input_count", "output_count",
                                            "disturbance_count"))
        if n < 1:
            raise ScenarioError(f"parameter 'state_dim' = {n!r} is out of range: valid is >= 1 "
                                "with plant_model = 'state_space'")
        _sized(params, "plant_A", n * n, f"state_dim * state_dim = {n}*{n}, row-major")
        _sized(params, "plant_B", n * m, f"state_dim * input_count = {n}*{m}, row-major")
        _sized(params, "plant_C", p * n, f"output_count * state_dim = {p}*{n}, row-major")
        if params["plant_D1"]:
            _sized(params, "plant_D1", n * lw,
                   f"state_dim * disturbance_count = {n}*{lw}, row-major")
        elif lw != m:
            raise ScenarioError(f"parameter 'plant_D1' is empty (D1 = B, matched) but "
                                f"disturbance_count = {lw} differs from input_count = {m}: "
                                f"give plant_D1 ({n}*{lw} entries)")
    elif model == "transfer_function":
        num = list(params["plant_num"])
        den = list(params["plant_den"])
        if not den or not any(den):
            raise ScenarioError(f"parameter 'plant_den' = {den!r} must have a non-zero entry "
                                "(descending powers of s)")
        if not num or not any(num):
            raise ScenarioError(f"parameter 'plant_num' = {num!r} must have a non-zero entry "
                                "(descending powers of s)")
        while num and num[0] == 0.0:
            num.pop(0)
        while den and den[0] == 0.0:
            den.pop(0)
        if len(num) >= len(den):
            raise ScenarioError(f"parameters 'plant_num' = {params['plant_num']!r} and "
                                f"'plant_den' = {params['plant_den']!r}: the transfer function "
                                f"must be strictly proper (numerator degree {len(num) - 1} < "
                                f"denominator degree {len(den) - 1})")
    noise = params["sensor_noise_std"]
    p = plant_output_count(params)
    if len(noise) not in (1, p):
        raise ScenarioError(f"parameter 'sensor_noise_std' has {len(noise)} entries, expected "
                            f"1 or output_count = {p}")


def check_disturbance(params: dict[str, Any]) -> None:
    """Lengths of the extra harmonics and of the per-channel gains and phases."""
    k = len(params["extra_amplitudes"])
    _sized(params, "extra_frequencies", k, "one per extra_amplitudes entry")
    if params["extra_phases"]:
        _sized(params, "extra_phases", k, "one per extra_amplitudes entry, or none")
    lw = plant_disturbance_count(params)
    for name in ("channel_gains", "channel_phases"):
        if params[name]:
            _sized(params, name, lw, "one per disturbance channel (disturbance_count), or none")


def plant_output_count(params: dict[str, Any]) -> int:
    """P of the scenario's plant."""
    return params["output_count"] if params["plant_model"] == "state_space" else 1


def plant_input_count(params: dict[str, Any]) -> int:
    """M of the scenario's plant."""
    return params["input_count"] if params["plant_model"] == "state_space" else 1


def plant_disturbance_count(params: dict[str, Any]) -> int:
    """l_w of the scenario's plant."""
    return params["disturbance_count"] if params["plant_model"] == "state_space" else 1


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
        sections[str(node)] = values
    return sections


def section_node(key: str) -> tuple[str, str]:
    """``(namespace, node)`` a params-file section is for, as rcl reads its key: ``/**`` is
    ``("**", "")`` (every node), ``/**/plant_sim`` ``("**", "plant_sim")`` (that node in any
    namespace), ``/robot1/plant_sim`` ``("/robot1", "plant_sim")``, and a bare ``plant_sim``
    or ``/plant_sim`` ``("/", "plant_sim")`` (the root namespace only)."""
    key = str(key)
    if key == SHARED:
        return "**", ""
    if key.startswith("/**/"):
        return "**", key[len("/**/"):]
    parts = key.strip("/").rsplit("/", 1)
    return ("/" + parts[0], parts[1]) if len(parts) == 2 else ("/", parts[0])


def section_applies(key: str, node: str, namespace: str = "/") -> bool:
    """Whether the section ``key`` of a params file holds parameters of ``node`` started in
    ``namespace`` (the shared ``/**`` section applies to every node)."""
    ns, name = section_node(key)
    if name == "":
        return True
    return name == node and (ns == "**" or ns == ("/" + namespace.strip("/")).rstrip("/")
                             or (ns == "/" and namespace.strip("/") == ""))


def load_scenario_file(path: str | Path, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Read, flatten and validate a scenario file; ``overrides`` win over the file.

    A node's section may be written ``plant_sim:`` (the node in the root namespace, as ROS
    applies it) or ``/**/plant_sim:`` (the node in any namespace, what the shipped scenarios
    use so that ``-r __ns:=/NS`` keeps them); both are read as that node's section here.
    """
    flat: dict[str, Any] = {}
    for key, values in read_yaml_sections(path).items():
        node = SHARED if key == SHARED else section_node(key)[1]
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
    """Write a flat parameter dict as a sectioned ROS 2 params file (inverse of loading); node
    sections are written ``/**/<node>`` so that they apply in any namespace."""
    sections: dict[str, dict[str, Any]] = {}
    for name, value in params.items():
        if value is None or name not in PARAMETERS:
            continue
        sections.setdefault(PARAMETERS[name].section, {})[name] = value
    doc = {(sec if sec == SHARED else f"/**/{sec}"): {"ros__parameters": vals}
           for sec, vals in sections.items()}
    return yaml.safe_dump(doc, sort_keys=False)
