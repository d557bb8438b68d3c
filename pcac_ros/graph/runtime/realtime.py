"""Real-time helpers: SCHED_FIFO for a node's threads, the VM's steal time, the heap freeze."""
from __future__ import annotations

import gc
import os

from rclpy.node import Node

#: real-time mode: SCHED_FIFO priority of the plant's and the controller's threads
#: (``PCAC_ROS_RT_PRIORITY``, 0 = leave the scheduling alone)
RT_PRIORITY_ENV = "PCAC_ROS_RT_PRIORITY"
RT_PRIORITY_DEFAULT = 10


def use_realtime_priority(node: Node, boost: int = 0) -> str:
    """Move the process's threads (main and middleware) to SCHED_FIFO so a busy machine
    delays the tick, the samples and the controller's answer less. The plant asks for
    ``boost=1``: its tick must preempt a long controller step. Needs root or CAP_SYS_NICE / an
    rtprio limit; otherwise a warning and normal scheduling. Returns what was done (for the
    statistics)."""
    try:
        prio = int(os.environ.get(RT_PRIORITY_ENV, RT_PRIORITY_DEFAULT))
    except ValueError:
        prio = RT_PRIORITY_DEFAULT
    if prio <= 0 or not hasattr(os, "sched_setscheduler"):
        return "normal"
    try:
        prio = min(prio + boost, os.sched_get_priority_max(os.SCHED_FIFO))
        # every thread: the middleware's receive threads hand the samples to the main thread,
        # and at normal priority a busy machine delays them by milliseconds
        for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
            except ProcessLookupError:
                pass
    except OSError as exc:
        node.get_logger().warning(f"real time: cannot use SCHED_FIFO ({exc.strerror}); "
                                  "normal scheduling")
        return "normal"
    return f"SCHED_FIFO {prio}"


def leave_realtime_priority() -> None:
    """Every thread back to normal scheduling (SCHED_OTHER), before the middleware is torn
    down: a SCHED_FIFO thread that waits by spinning can keep a thread of the same priority
    from running on its core, and the teardown joins the middleware's threads."""
    if not hasattr(os, "sched_setscheduler"):
        return
    for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
        try:
            if os.sched_getscheduler(tid) == os.SCHED_FIFO:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


def steal_ms() -> float | None:
    """CPU time the hypervisor took from this (virtual) machine since boot, all CPUs, in ms
    (``steal`` of ``/proc/stat``); None where there is no such file. A real-time tick that is
    late while this grew was delayed by the VM, not by the graph."""
    try:
        with open("/proc/stat", "rb") as f:
            fields = f.readline().split()
        return int(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def freeze_heap() -> None:
    """Put every object alive now out of the garbage collector's reach (``gc.freeze``).

    After the imports a process holds tens of thousands of tracked objects, and an automatic
    full collection that walks them stops the interpreter for longer than a real-time tick
    (docs/graph.md). Frozen objects are never collected (none is garbage at this point);
    collections during the run only see what the run creates.
    """
    gc.collect()
    gc.freeze()
