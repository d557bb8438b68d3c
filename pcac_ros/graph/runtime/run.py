"""The main of a node: ``rclpy.init``, build the node, run its loop, tear down; exit codes from
:mod:`pcac_ros.base` say what happened."""
from __future__ import annotations

import sys

import rclpy
from rclpy.signals import SignalHandlerOptions

from pcac_ros.base import EXIT_FAILURE, EXIT_OK, EXIT_USAGE
from pcac_ros.graph.runtime.loop import FinishRun, take_partial_node
from pcac_ros.graph.runtime.parameters import ParameterError
from pcac_ros.graph.runtime.process import dds_policy_line
from pcac_ros.graph.runtime.realtime import freeze_heap, leave_realtime_priority
from pcac_ros.graph.runtime.signals import StopRequested, install_stop_handlers
from pcac_ros.graph.runtime.stats import mark_node_built
from pcac_ros.graph.runtime.teardown import teardown_guard


def init_or_report(name: str, args=None) -> bool:
    """``rclpy.init`` without rclpy's signal handlers; False after one line on stderr if rcl
    refuses the arguments (e.g. a malformed ``-p name:=value``), instead of a traceback."""
    from rclpy._rclpy_pybind11 import RCLError
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        detail = str(exc).split(", at ")[0]          # drop rcl's source location
        # almost always a malformed --ros-args; rcl also refuses e.g. ROS_DOMAIN_ID=abc
        print(f"[{name}] error: bad ROS arguments or environment: {detail}", file=sys.stderr,
              flush=True)
        return False
    return True


def log_dds_policy(name: str) -> None:
    """One line on stderr (the node's log): the domain rcl uses and the discovery range, and
    who chose them; printed, not logged, so ``--log-level warn`` keeps it."""
    try:
        domain = rclpy.get_default_context().get_domain_id()
    except Exception:  # noqa: BLE001 - the environment's value is still worth saying
        domain = None
    print(dds_policy_line(name, domain), file=sys.stderr, flush=True)


def _shutdown_step(name: str, step, code: int, fails: bool) -> int:
    """Run one shutdown step; an error is reported and never hides the exit code (``fails``:
    an error turns exit 0 into 1)."""
    try:
        step()
    except Exception as exc:  # noqa: BLE001
        print(f"[{name}] shutdown error: {exc}", file=sys.stderr, flush=True)
        return (code or EXIT_FAILURE) if fails else code
    return code


def run_node(factory, args=None) -> int:
    """``rclpy.init``, build the node, run its loop, shut down; returns the exit code.

    0: finished, or stopped by SIGINT/SIGTERM/SIGHUP (after publishing its statistics);
    1: unexpected error (traceback, then one line); 2: bad parameter (one line on stderr naming
    parameter, value and valid range); 3: the node aborted the run (its message says why).
    """
    install_stop_handlers()
    name = getattr(factory, "node_name", getattr(factory, "__name__", "node"))
    if not init_or_report(name, args):
        return EXIT_USAGE
    node = None
    code = EXIT_OK
    take_partial_node()
    try:
        node = factory()
        take_partial_node()
        mark_node_built()
        # once built: a node refused for a bad parameter says that in one line, nothing else
        log_dds_policy(name)
        freeze_heap()          # after the imports and the controller's warm-up step
        code = node.run()
    except ParameterError as exc:
        print(f"[{name}] error: {exc}", file=sys.stderr, flush=True)
        code = EXIT_USAGE
    except FinishRun:
        code = node.exit_code
    except (KeyboardInterrupt, StopRequested):
        code = node.exit_code if node is not None else EXIT_OK
    except Exception as exc:  # noqa: BLE001 - a bug or a middleware failure: say so, exit 1
        import traceback
        traceback.print_exc()
        print(f"[{name}] error: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        code = EXIT_FAILURE
    finally:
        if node is not None:
            code = _shutdown_step(name, node.finalize, code, True)
        else:
            # a node whose __init__ failed is destroyed before the context shuts down too:
            # left to the interpreter's exit, the middleware's threads may still run
            node = take_partial_node()
        leave_realtime_priority()
        with teardown_guard(name, lambda: code) as guard:
            if node is not None:
                fails = getattr(node, "shutdown_errors_fail", False)
                for step in (node.close, node.destroy_node):
                    code = _shutdown_step(name, step, code, fails)
                    guard.code_changed()
            rclpy.try_shutdown()
    return code
