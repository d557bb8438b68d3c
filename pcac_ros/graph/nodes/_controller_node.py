"""Base of the controller nodes: ``y_k`` in on ``/pcac/y``, ``u_{k+1}`` out on ``/pcac/u``.

One answer per sample, computed by the core controller's ``make_step`` (the same object the
in-process engine uses), in the order the samples arrive. Before the run, one step of a
throwaway controller with the same parameters warms the process up (first-call costs). A non-finite ``y_k`` is passed on to
the core, which never lets it reach RLS or the QP (it substitutes its own prediction); the node
counts it (``nonfinite_y``). Compute time per step is measured (``compute_ms``; for the five
slowest steps also the thread's CPU time, ``slowest_steps_cpu_ms``). At the end of the
run (announced by the plant on ``/pcac/stats``) the node publishes its statistics and exits 0;
SIGINT/SIGTERM do the same.
"""
from __future__ import annotations

import math
import time

import numpy as np
from std_msgs.msg import Float64, String

from pcac_ros.core import interfaces
from pcac_ros.graph import timing
from pcac_ros.graph.qos import LATCHED_QOS
from pcac_ros.graph.runtime.handshake import ReadyAnnouncer
from pcac_ros.graph.runtime.loop import LoopNode
from pcac_ros.graph.runtime.parameters import ParameterError, declare_scenario_parameters
from pcac_ros.graph.runtime.realtime import use_realtime_priority
from pcac_ros.graph.runtime.signals import StopRequested
from pcac_ros.graph.runtime.stats import (flush_publishers, percentiles_ms, plant_end_event,
                                          publish_stats)


class ControllerNode(LoopNode):
    node_name = "controller"
    controller_kind = ""

    def __init__(self):
        super().__init__()
        p = declare_scenario_parameters(self, self.node_name)
        p["controller"] = self.controller_kind
        self.params = p
        self.controller = self.build(p)
        self.warm_up_s = self.warm_up(p)
        self.compute_seconds: list[float] = []
        self.compute_cpu_seconds: list[float] = []
        self.nonfinite_y = 0
        self.pending: list[float] = []
        self.scheduling = "normal"
        self.end_event = None
        self.pub_u = self.fast_publisher(Float64, interfaces.U)
        self.pub_stats = self.create_publisher(String, interfaces.STATS, LATCHED_QOS)
        self.SUB_Y = self.subscribe(Float64, interfaces.Y, self.on_y)
        self.subscribe(String, interfaces.STATS, self.on_stats, LATCHED_QOS)
        self.open_inbox()
        self.announcer = ReadyAnnouncer(self, "controller", [self.pub_u.publisher],
                                        [self.subscription(self.SUB_Y)])

    def build(self, params):
        from pcac_ros.core.registry import build_controller
        from pcac_ros.core.lqg import LQGDesignError
        try:
            return build_controller(params)
        except LQGDesignError as exc:
            raise ParameterError(f"LQG design failed: {exc}") from None

    def warm_up(self, params) -> float:
        """One step of a throwaway controller built from the same parameters: the first
        ``make_step`` of a process pays for lazy imports and first-call paths, which would be
        a deadline miss in real time (docs/graph.md). The run's controller is untouched, so
        lock-step stays bit-identical to the in-process engine."""
        t0 = time.perf_counter()
        try:
            self.build(params).make_step(np.array([0.0]))
        except Exception as exc:  # noqa: BLE001 - a warm-up must never stop the node
            self.get_logger().warning(f"warm-up step failed: {exc}")
        return time.perf_counter() - t0

    def on_y(self, msg: Float64, _info):
        self.pending.append(msg.data)

    def on_stats(self, msg: String, _info):
        event = plant_end_event(msg)
        if event is not None:
            self.end_event = event

    def answer(self, y: float) -> None:
        if not math.isfinite(y):
            self.nonfinite_y += 1
            if self.nonfinite_y <= 10:
                self.get_logger().warning(
                    f"non-finite y ({y}) at step {len(self.compute_seconds)}: the controller "
                    "substitutes its own prediction")
        y_k = np.array([y])          # a fresh array per step, as the engine passes
        c0 = time.thread_time()
        t0 = time.perf_counter()
        u = self.controller.make_step(y_k)
        self.compute_seconds.append(time.perf_counter() - t0)
        # CPU time of the step: a slow step with little CPU time was not running (preempted,
        # or the VM took the CPU away), one with as much CPU time computed that long
        self.compute_cpu_seconds.append(time.thread_time() - c0)
        msg = self.pub_u.msg
        msg.data = float(u[0])
        self.pub_u.publish(msg)

    def run(self) -> int:
        inbox = self.inbox
        pending = self.pending
        self.scheduling = "normal"
        if self.params["clock_mode"] == "realtime":
            self.scheduling = use_realtime_priority(self)
        try:
            while not pending and self.end_event is None:      # before the run: handshake
                self.announcer.poll()
                if inbox.wait(timing.HANDSHAKE_POLL_S) == 0:
                    self.service()
            while True:
                if not pending:
                    if self.end_event is not None:
                        break
                    if inbox.wait(timing.POLL_S) == 0:
                        self.service()
                    continue
                i = 0
                while i < len(pending):      # answers in arrival order
                    self.answer(pending[i])
                    i += 1
                del pending[:i]
                if len(self.compute_seconds) & 63 == 0:
                    self.service()
        except StopRequested:
            pass
        self.finish()
        return self.exit_code

    def stats(self) -> dict:
        slow = np.argsort(self.compute_seconds)[::-1][:5] if self.compute_seconds else []
        out = {"event": "end", "steps": len(self.compute_seconds),
               "compute_ms": percentiles_ms(self.compute_seconds),
               "slowest_steps": {int(k): round(self.compute_seconds[k] * 1e3, 3) for k in slow},
               "slowest_steps_cpu_ms": {int(k): round(self.compute_cpu_seconds[k] * 1e3, 3)
                                        for k in slow},
               "nonfinite_y": self.nonfinite_y, "scheduling": self.scheduling,
               "warm_up_ms": round(self.warm_up_s * 1e3, 3)}
        c = self.controller
        if hasattr(c, "status_counts"):
            out["qp_status"] = dict(c.status_counts)
            out["osqp_status"] = dict(c.osqp_status_counts)
        if hasattr(c, "nonfinite_measurements"):
            out["nonfinite_measurements"] = int(c.nonfinite_measurements)
        return out

    def finish(self):
        publish_stats(self, self.pub_stats, self.stats())
        # the recorder must get everything (it may be seconds behind: back-pressure); after
        # the plant's abort a dead peer may never acknowledge: do not hold the shutdown long
        flush_publishers(self.pub_stats, self.pub_u.publisher,
                         timeout_s=timing.PEER_ABORT_FLUSH_S if self.end_event == "abort"
                         else timing.FINAL_FLUSH_S, node=self)
