"""Plumbing shared by the pcac_ros nodes: environment, parameters from the scenario schema,
QoS, statistics, and a ``main()`` that turns bad parameters into a clear error and exit code 2.

The nodes hold no numerics: they declare the parameters of
:data:`pcac_ros.core.scenario.PARAMETERS`, validate them with the same function the CLI uses,
and build the same core objects as :func:`pcac_ros.core.engine.run_scenario`.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time

from .. import ros_env

ros_env.apply()  # LOCALHOST discovery + own ROS_DOMAIN_ID unless the user set them (before rclpy)

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange,  # noqa: E402
                                ParameterDescriptor, ParameterType)
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,  # noqa: E402
                       ReliabilityPolicy)
from std_msgs.msg import String  # noqa: E402

from .. import topics  # noqa: E402
from ..core import scenario  # noqa: E402

EXIT_BAD_PARAMETER = 2
EXIT_ABORTED = 3

#: Lock-step exchanges must lose nothing: reliable, keep everything until delivered.
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
#: Statistics are published once, at the end; transient-local so a late recorder still gets them.
STATS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)

_ROS_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
              bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING}


class FinishRun(Exception):
    """Raised inside a callback to stop spinning; the node's ``exit_code`` is the exit code."""


class ParameterError(Exception):
    """Raised by a node's constructor for a bad parameter; main() prints it and exits 2."""


def _range_from_text(spec: scenario.Param):
    """Numeric ranges for descriptors where the schema's range is a simple bound."""
    text = spec.valid
    if spec.type is float and text.startswith(">"):
        lo = 0.0
        return dict(floating_point_range=[FloatingPointRange(from_value=lo, to_value=1e300)])
    if spec.type is int and text.startswith(">="):
        try:
            lo = int(text.split()[1])
        except (IndexError, ValueError):
            return {}
        return dict(integer_range=[IntegerRange(from_value=lo, to_value=2 ** 31 - 1, step=1)])
    return {}


def declare_scenario_parameters(node: Node, node_name: str) -> dict:
    """Declare the node's parameters from the schema, validate them, return the flat dict.

    Values come from ``--ros-args --params-file`` (sections ``/**`` and ``<node_name>``) or
    ``-p``. Unknown parameters in the node's sections, wrong types and out-of-range values raise
    :class:`ParameterError` naming the parameter, its value and its valid range.
    """
    specs = scenario.parameters_for_node(node_name)
    params = {}
    for spec in specs:
        default = spec.default
        if default is None and spec.name == "frequency":
            continue                               # declared below, default depends on others
        descriptor = ParameterDescriptor(
            name=spec.name, type=_ROS_TYPES[spec.type],
            description=f"{spec.description} (valid: {spec.valid})",
            additional_constraints=spec.valid, read_only=spec.read_only)
        params[spec.name] = _declare(node, spec, default, descriptor)
    if any(s.name == "frequency" for s in specs):
        spec = scenario.PARAMETERS["frequency"]
        from ..core.plant import peak_frequency
        try:
            wp = peak_frequency(params["natural_frequency"], params["damping_ratio"])
        except ValueError as exc:
            raise ParameterError(f"parameter 'damping_ratio' = {params['damping_ratio']!r}: {exc}")
        descriptor = ParameterDescriptor(
            name="frequency", type=ParameterType.PARAMETER_DOUBLE,
            description=f"{spec.description} (valid: {spec.valid})",
            additional_constraints=spec.valid, read_only=True)
        params["frequency"] = _declare(node, spec, wp, descriptor)
    declared = {s.name for s in specs} | {"use_sim_time", "start_type_description_service"}
    unknown = sorted(set(node._parameter_overrides) - declared)   # noqa: SLF001
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) for node '{node_name}': {', '.join(unknown)} "
            f"(valid: {', '.join(sorted(s.name for s in specs))})")
    full = {k: v for k, v in params.items()}
    try:
        checked = scenario.validate(full)
    except scenario.ScenarioError as exc:
        raise ParameterError(str(exc)) from None
    return {k: checked[k] for k in full}


def _declare(node: Node, spec: scenario.Param, default, descriptor):
    from rclpy.exceptions import InvalidParameterTypeException, ParameterException
    override = node._parameter_overrides.get(spec.name)                # noqa: SLF001
    if override is not None and spec.type is float and \
            override.type_ == override.Type.INTEGER:
        # an integer literal in the YAML for a float parameter: accept it, as the CLI does
        node._parameter_overrides[spec.name] = rclpy.parameter.Parameter(  # noqa: SLF001
            spec.name, rclpy.parameter.Parameter.Type.DOUBLE, float(override.value))
    try:
        value = node.declare_parameter(spec.name, default, descriptor).value
    except InvalidParameterTypeException as exc:
        raise ParameterError(f"parameter '{spec.name}' has the wrong type: {exc}; expected "
                             f"{spec.type.__name__} ({spec.valid})") from None
    except ParameterException as exc:
        raise ParameterError(f"parameter '{spec.name}': {exc} (valid: {spec.valid})") from None
    try:
        return scenario.coerce(spec.name, value)
    except scenario.ScenarioError as exc:
        raise ParameterError(str(exc)) from None


def percentiles_ms(seconds) -> dict:
    a = np.asarray(seconds, dtype=float) * 1e3
    if a.size == 0:
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(np.max(a))}


def publish_stats(node: Node, publisher, stats: dict) -> None:
    stats = {"node": node.get_name(), **stats}
    node.get_logger().info("statistics: " + json.dumps(stats))
    publisher.publish(String(data=json.dumps(stats)))


def flush_publishers(*publishers, timeout_s: float = 5.0) -> None:
    """Wait, bounded, until every subscriber acknowledged what was published (reliable QoS)."""
    from rclpy.duration import Duration
    for pub in publishers:
        pub.wait_for_all_acked(Duration(seconds=timeout_s))


def publish_blocking(publisher, msg, timeout_s: float = 30.0) -> None:
    """Publish with back-pressure: Fast DDS caps a KEEP_ALL writer's history (5000 samples) and
    refuses new samples while a reliable reader (e.g. a busy recorder) has not acknowledged the
    old ones; then we wait for it instead of losing data or failing. Raises after ``timeout_s``.
    """
    from rclpy._rclpy_pybind11 import RCLError
    deadline = None
    while True:
        try:
            publisher.publish(msg)
            return
        except RCLError:
            now = time.monotonic()
            deadline = deadline or now + timeout_s
            if now > deadline:
                raise
            time.sleep(0.001)


def drain(subscription, msg_type, handler) -> int:
    """Take every message already queued on ``subscription`` and pass each to ``handler``.

    Called from the subscription's callback: the executor dispatches one message per wait-set
    round (~0.1 ms of Python per message), while the fine-grid topics bring N messages per
    sample interval in one burst, so the rest of a burst is taken directly.
    """
    count = 0
    handle = subscription.handle
    while True:
        with handle:
            taken = handle.take_message(msg_type, False)
        if taken is None:
            return count
        handler(taken[0])
        count += 1


def finite(value: float) -> bool:
    return math.isfinite(value)


def make_executor():
    """A SingleThreadedExecutor. (rclpy.experimental.EventsExecutor of the kilted wheels spins at
    full CPU without dispatching timers here and ignores SIGTERM, so it is not used.)"""
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


def run_node(factory, args=None) -> int:
    """``rclpy.init``, build the node, spin, shut down; exit codes say what happened.

    0: finished or stopped by Ctrl-C/SIGTERM; 2: bad parameter; 3: the node aborted the run.
    """
    # rclpy's default signal handlers turn SIGINT and SIGTERM into a context shutdown, which
    # ends spin() with ExternalShutdownException: one clean path for Ctrl-C and the launcher
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        executor.spin()
        code = getattr(node, "exit_code", 0)
    except ParameterError as exc:
        name = node.get_name() if node is not None else factory.__name__
        print(f"[{getattr(factory, 'node_name', name)}] error: {exc}", file=sys.stderr, flush=True)
        code = EXIT_BAD_PARAMETER
    except FinishRun:
        code = node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        code = getattr(node, "exit_code", 0) if node is not None else 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    finally:
        if node is not None:
            try:
                node.on_shutdown()
            except Exception as exc:  # noqa: BLE001 - report, never hide the exit code
                print(f"[{node.get_name()}] shutdown error: {exc}", file=sys.stderr)
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code



