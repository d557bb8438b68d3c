"""Stop signals: SIGINT/SIGTERM/SIGHUP set a flag that the loops look at between waits.

rclpy's own handlers are not installed (they would shut the context down at once, before the
final statistics are out); SIGUSR1 prints every thread's stack and the node goes on.
"""
from __future__ import annotations

import signal
import time

from pcac_ros.graph import timing

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

_STOP = {"signum": None, "count": 0, "first": 0.0}


class StopRequested(Exception):
    """A stop signal arrived (see :func:`stop_requested`)."""


def _on_signal(signum, _frame):
    # never raise here: an exception in the middle of a write (bag, publish) could corrupt it
    now = time.monotonic()
    if _STOP["count"] == 0:
        _STOP["first"] = now
    if _STOP["count"] == 0 or now - _STOP["first"] > timing.SAME_STOP_S:
        _STOP["count"] += 1
    _STOP["signum"] = signum


def install_stop_handlers() -> None:
    """SIGINT/SIGTERM/SIGHUP set the stop flag; SIGUSR1 prints every thread's Python stack to
    stderr (the node's log) and the node goes on (``kill -USR1 <pid>``)."""
    from pcac_ros.diagnostics import dump_stacks_on_sigusr1
    for sig in STOP_SIGNALS:
        signal.signal(sig, _on_signal)
    dump_stacks_on_sigusr1()


def stop_requested() -> bool:
    return _STOP["signum"] is not None


def stop_count() -> int:
    """How many stops were asked for (signals within
    :data:`pcac_ros.graph.timing.SAME_STOP_S` of the first are one); the recorder finalizes at
    once on the second."""
    return _STOP["count"]


def stop_signal_name() -> str:
    s = _STOP["signum"]
    return signal.Signals(s).name if s is not None else ""


def check_stop() -> None:
    """Raise :class:`StopRequested` after a stop signal."""
    if _STOP["signum"] is not None:
        raise StopRequested()
