"""The scenario schema (:data:`pcac_ros.core.scenario.PARAMETERS`) as a node's ROS parameters.

Each parameter is declared with a descriptor made from its :class:`~pcac_ros.core.scenario.Param`:
type, description, read-only, and for numbers the range of ``Param.range``. ROS ranges are
closed and finite, so an exclusive bound is declared inclusive and an open side as the largest
finite value; :func:`pcac_ros.core.scenario.validate` (the CLI's check) then enforces the exact
range and the relations between parameters.
"""
from __future__ import annotations

import math
import sys

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node

from pcac_ros.core import scenario

_ROS_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
              bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING,
              list: ParameterType.PARAMETER_DOUBLE_ARRAY}
#: the rclpy type a parameter is declared with when it has no value of its own
_PARAMETER_TYPES = {float: "DOUBLE", int: "INTEGER", bool: "BOOL", str: "STRING",
                    list: "DOUBLE_ARRAY"}
#: the widest ranges a descriptor can hold (int64 of IntegerRange, finite float64)
INT64_MIN, INT64_MAX = -2 ** 63, 2 ** 63 - 1
FLOAT_MAX = sys.float_info.max


class ParameterError(Exception):
    """A bad parameter: :func:`~pcac_ros.graph.runtime.run.run_node` prints it, exits 2."""


def ranges(spec: scenario.Param) -> dict:
    """The ``floating_point_range`` / ``integer_range`` of a descriptor for ``spec.range``."""
    r = spec.range
    if r is None or spec.type is list:          # ROS ranges are for scalars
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


def descriptor(spec: scenario.Param, read_only: bool | None = None,
               nullable: bool = False) -> ParameterDescriptor:
    """The ROS descriptor of ``spec``; ``nullable``: the value is NaN (does not apply), so the
    descriptor carries no range (NaN is in none)."""
    # a list that also takes one number (scalar_ok) is dynamically typed: double or double[]
    dynamic = spec.type is list and spec.scalar_ok
    return ParameterDescriptor(
        name=spec.name, type=ParameterType.PARAMETER_NOT_SET if dynamic else _ROS_TYPES[spec.type],
        dynamic_typing=dynamic,
        description=f"{spec.description} (valid: {spec.valid})",
        additional_constraints=spec.valid,
        read_only=spec.read_only if read_only is None else read_only,
        **({} if nullable else ranges(spec)))


def declare_scenario_parameters(node: Node, node_name: str) -> dict:
    """Declare the node's parameters from the schema, validate them, return the flat dict.

    Values come from ``--ros-args --params-file`` (sections ``/**`` and ``<node_name>``) or
    ``-p``. Unknown parameters in the node's sections, wrong types and out-of-range values raise
    :class:`ParameterError` naming the parameter, its value and its valid range.

    Every parameter ends up with its effective value, derived defaults resolved (``frequency``
    = w_p of the paper plant, ``[]`` for a list that does not apply): a parameter without a
    value makes rclpy's ``get_parameters`` answer nothing for a whole batch, so ``ros2 param
    dump`` would print ``{}``.
    """
    specs = scenario.parameters_for_node(node_name)
    declared = {s.name for s in specs} | {"use_sim_time", "start_type_description_service"}
    unknown = sorted(set(node._parameter_overrides) - declared)   # noqa: SLF001
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) for node '{node_name}': {', '.join(unknown)} "
            f"(valid: {', '.join(sorted(s.name for s in specs))})")
    params = {}
    unset = []
    for spec in specs:
        # writable (and, without a default, range-free) until its effective value is set below
        value = _declare(node, spec, spec.default,
                         descriptor(spec, read_only=False, nullable=spec.default is None))
        if value is None:
            unset.append(spec)
        else:
            params[spec.name] = value
    try:
        checked = scenario.validate(params, node=node_name)
    except scenario.ScenarioError as exc:
        raise ParameterError(str(exc)) from None
    Type = rclpy.parameter.Parameter.Type
    not_applicable = set()
    for spec in unset:
        value = checked[spec.name]
        if value is None and spec.type is not list:
            # a number that does not apply (e.g. no internal model): NaN, in no range
            not_applicable.add(spec.name)
            value = math.nan
        ros_type = Type.DOUBLE_ARRAY if spec.type is list else \
            getattr(Type, _PARAMETER_TYPES[spec.type])
        # the descriptor stays writable until the value is in: rclpy refuses to set a read-only
        node.set_parameters([rclpy.parameter.Parameter(spec.name, ros_type,
                                                       [] if value is None else value)])
    for spec in specs:
        if spec.read_only or spec in unset:
            node.set_descriptor(spec.name,
                                descriptor(spec, nullable=spec.name in not_applicable))
    return {s.name: checked[s.name] for s in specs}


def _declare(node: Node, spec: scenario.Param, default, desc: ParameterDescriptor):
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
        ParameterException,
    )
    Type = rclpy.parameter.Parameter.Type
    override = node._parameter_overrides.get(spec.name)                # noqa: SLF001
    converted = None
    if override is not None and spec.type is float and override.type_ == Type.INTEGER:
        # an integer literal in the YAML for a float parameter: accept it, as the CLI does
        converted = rclpy.parameter.Parameter(spec.name, Type.DOUBLE, float(override.value))
    elif override is not None and spec.type is list and override.type_ == Type.INTEGER_ARRAY:
        converted = rclpy.parameter.Parameter(spec.name, Type.DOUBLE_ARRAY,
                                              [float(v) for v in override.value])
    elif override is not None and spec.type is list and spec.scalar_ok and \
            override.type_ == Type.INTEGER:
        converted = rclpy.parameter.Parameter(spec.name, Type.DOUBLE, float(override.value))
    if converted is not None:
        override = node._parameter_overrides[spec.name] = converted     # noqa: SLF001
    given = override.value if override is not None else default
    if default is None or (spec.type is list and not spec.scalar_ok):
        # declared by type: rclpy cannot infer one from None or [] (it would be a byte array);
        # not given, it has no value and validate() fills in the schema's default
        default = getattr(Type, _PARAMETER_TYPES[spec.type])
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
    if value is None:
        return None
    try:
        return scenario.coerce(spec.name, value)
    except scenario.ScenarioError as exc:
        raise ParameterError(str(exc)) from None


def declare_read_only(node: Node, name: str, default, description: str):
    """Declare (or adopt the override of) a read-only parameter outside the schema; returns its
    value. ``default`` may be ``Parameter.Type.STRING_ARRAY``: not given, the value is ``[]``
    (a parameter without a value would make ``ros2 param dump`` print nothing)."""
    Parameter = rclpy.parameter.Parameter
    desc = ParameterDescriptor(description=description, read_only=True)
    if default == Parameter.Type.STRING_ARRAY and not node.has_parameter(name):
        # writable until the value is in: rclpy refuses to set a read-only parameter
        node.declare_parameter(name, default, ParameterDescriptor(description=description))
        node.set_parameters([Parameter(name, Parameter.Type.STRING_ARRAY, [])])
        desc.type = Parameter.Type.STRING_ARRAY.value
        node.set_descriptor(name, desc)
        return []
    if node.has_parameter(name):          # came from the command line / params file
        param = node.get_parameter(name)
        desc.type = param.type_.value
        try:
            node.set_descriptor(name, desc)
        except Exception:  # noqa: BLE001 - the descriptor is documentation only
            pass
        return param.value
    return node.declare_parameter(name, default, desc).value


def declared_values(node: Node) -> dict:
    """Every declared parameter with a value: name -> value."""
    from rclpy.exceptions import ParameterUninitializedException
    out = {}
    for name in node.list_parameters([], 0).names:
        try:
            value = node.get_parameter(name).value
        except ParameterUninitializedException:     # declared by type, not given
            continue
        if value is not None:
            out[name] = value
    return out
