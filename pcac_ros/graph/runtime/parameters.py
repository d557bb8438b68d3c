"""The scenario schema (:data:`pcac_ros.core.scenario.PARAMETERS`) as a node's ROS parameters.

Each parameter is declared with a descriptor made from its :class:`~pcac_ros.core.scenario.Param`:
type, description, read-only, and for numbers the range of ``Param.range``. ROS ranges are
closed and finite, so an exclusive bound is declared inclusive and an open side as the largest
finite value; :func:`pcac_ros.core.scenario.validate` (the CLI's check) then enforces the exact
range and the relations between parameters.
"""
from __future__ import annotations

import sys

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.node import Node

from pcac_ros.core import scenario

_ROS_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
              bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING}
#: the widest ranges a descriptor can hold (int64 of IntegerRange, finite float64)
INT64_MIN, INT64_MAX = -2 ** 63, 2 ** 63 - 1
FLOAT_MAX = sys.float_info.max


class ParameterError(Exception):
    """A bad parameter: :func:`~pcac_ros.graph.runtime.run.run_node` prints it, exits 2."""


def ranges(spec: scenario.Param) -> dict:
    """The ``floating_point_range`` / ``integer_range`` of a descriptor for ``spec.range``."""
    r = spec.range
    if r is None:
        return {}
    if spec.type is float:
        lo = -FLOAT_MAX if r.min is None else float(r.min)
        hi = FLOAT_MAX if r.max is None else float(r.max)
        return {"floating_point_range": [FloatingPointRange(from_value=lo, to_value=hi)]}
    if spec.type is int:
        lo = INT64_MIN if r.min is None else int(r.min)
        hi = INT64_MAX if r.max is None else int(r.max)
        return {"integer_range": [IntegerRange(from_value=lo, to_value=hi, step=1)]}
    return {}


def descriptor(spec: scenario.Param, read_only: bool | None = None) -> ParameterDescriptor:
    return ParameterDescriptor(
        name=spec.name, type=_ROS_TYPES[spec.type],
        description=f"{spec.description} (valid: {spec.valid})",
        additional_constraints=spec.valid,
        read_only=spec.read_only if read_only is None else read_only, **ranges(spec))


def declare_scenario_parameters(node: Node, node_name: str) -> dict:
    """Declare the node's parameters from the schema, validate them, return the flat dict.

    Values come from ``--ros-args --params-file`` (sections ``/**`` and ``<node_name>``) or
    ``-p``. Unknown parameters in the node's sections, wrong types and out-of-range values raise
    :class:`ParameterError` naming the parameter, its value and its valid range.
    """
    specs = scenario.parameters_for_node(node_name)
    params = {}
    for spec in specs:
        if spec.default is None and spec.name == "frequency":
            continue                               # declared below, default depends on others
        params[spec.name] = _declare(node, spec, spec.default, descriptor(spec))
    if any(s.name == "frequency" for s in specs):
        spec = scenario.PARAMETERS["frequency"]
        from pcac_ros.core.plant import peak_frequency
        try:
            wp = peak_frequency(params["natural_frequency"], params["damping_ratio"])
        except ValueError as exc:
            raise ParameterError(f"parameter 'damping_ratio' = {params['damping_ratio']!r}: {exc}")
        params["frequency"] = _declare(node, spec, wp, descriptor(spec, read_only=True))
    declared = {s.name for s in specs} | {"use_sim_time", "start_type_description_service"}
    unknown = sorted(set(node._parameter_overrides) - declared)   # noqa: SLF001
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) for node '{node_name}': {', '.join(unknown)} "
            f"(valid: {', '.join(sorted(s.name for s in specs))})")
    try:
        checked = scenario.validate(params)
    except scenario.ScenarioError as exc:
        raise ParameterError(str(exc)) from None
    return {k: checked[k] for k in params}


def _declare(node: Node, spec: scenario.Param, default, desc: ParameterDescriptor):
    from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                                  ParameterException)
    override = node._parameter_overrides.get(spec.name)                # noqa: SLF001
    if override is not None and spec.type is float and \
            override.type_ == override.Type.INTEGER:
        # an integer literal in the YAML for a float parameter: accept it, as the CLI does
        override = rclpy.parameter.Parameter(
            spec.name, rclpy.parameter.Parameter.Type.DOUBLE, float(override.value))
        node._parameter_overrides[spec.name] = override                # noqa: SLF001
    given = override.value if override is not None else default
    try:
        value = node.declare_parameter(spec.name, default, desc).value
    except InvalidParameterTypeException:
        raise ParameterError(
            f"parameter '{spec.name}' = {given!r} has the wrong type "
            f"{type(given).__name__}: expected {spec.type.__name__} ({spec.valid})") from None
    except InvalidParameterValueException:
        # outside the descriptor's range: the same words as scenario.validate
        raise ParameterError(f"parameter '{spec.name}' = {given!r} is out of range: "
                             f"valid is {spec.valid}") from None
    except ParameterException as exc:
        raise ParameterError(f"parameter '{spec.name}': {exc} (valid: {spec.valid})") from None
    try:
        return scenario.coerce(spec.name, value)
    except scenario.ScenarioError as exc:
        raise ParameterError(str(exc)) from None
