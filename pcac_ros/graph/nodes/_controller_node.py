"""Base of the controller nodes: ``y_k`` in on ``/pcac/y``, ``u_{k+1}`` out on ``/pcac/u``.

One answer per sample, computed by the core controller's ``make_step`` (the same object the
in-process engine uses), in the order the samples arrive. With p outputs and m inputs
(docs/plants.md) the node subscribes ``/pcac/y_1 .. /pcac/y_p`` and publishes ``/pcac/u_1 ..
/pcac/u_m``: step k is complete when every output channel has delivered its k-th value (each
channel in arrival order), and its answer is m messages. Every endpoint is created with a
relative name (:func:`pcac_ros.core.interfaces.node_relative`), so ``-r __ns:=/robot1`` moves
the node's topics under ``/robot1``. Before the run, one step of a throwaway controller with
the same parameters warms the process up (first-call costs). A non-finite value of ``y_k`` is
passed on to the core, which never lets it reach RLS or the QP (it substitutes its own
prediction); the node counts every such value (``nonfinite_y``). Compute time per step is
measured (``compute_ms``; for the five slowest steps also the thread's CPU time,
``slowest_steps_cpu_ms``). At the end of the run (announced by the plant on ``/pcac/stats``)
the node publishes its statistics and exits 0; SIGINT/SIGTERM do the same.
"""
from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from std_msgs.msg import Float64, String

from pcac_ros.core import interfaces
from pcac_ros.core.grid import SampleGrid
from pcac_ros.core.interfaces import channel_topics, node_relative
from pcac_ros.core.registry import CONTROLLERS
from pcac_ros.core.scenario import plant_input_count, plant_output_count
from pcac_ros.graph import timing
from pcac_ros.graph.qos import LATCHED_QOS
from pcac_ros.graph.runtime.handshake import ReadyAnnouncer, SectionPublisher
from pcac_ros.graph.runtime.loop import LoopNode
from pcac_ros.graph.runtime.parameters import ParameterError, declare_scenario_parameters
from pcac_ros.graph.runtime.realtime import use_realtime_priority
from pcac_ros.graph.runtime.series import Series
from pcac_ros.graph.runtime.signals import StopRequested
from pcac_ros.graph.runtime.stats import percentiles_ms, plant_end_event, publish_final


class ControllerNode(LoopNode):
    node_name = "controller"
    controller_kind = ""

    def __init__(self):
        super().__init__()
        p = declare_scenario_parameters(self, self.node_name)
        p["controller"] = self.controller_kind
        self.params = p
        self.outputs, self.inputs = plant_output_count(p), plant_input_count(p)
        self.controller = self.build(p)
        self.warm_up_s = self.warm_up(p)
        steps = SampleGrid.from_params(p).steps
        self.compute_seconds = Series(np.float64, steps)
        self.compute_cpu_seconds = Series(np.float64, steps)
        self.nonfinite_y = 0
        # SISO: the samples as floats; else complete steps as fresh arrays of the p values
        self.pending: list = []
        self.scheduling = "normal"
        self.end_event = None
        self.pubs_u = [self.fast_publisher(Float64, node_relative(t))
                       for t in channel_topics(interfaces.U, self.inputs)]
        self.pub_u = self.pubs_u[0]
        self.pub_stats = self.create_publisher(String, node_relative(interfaces.STATS),
                                               LATCHED_QOS)
        self.siso = self.outputs == 1 and self.inputs == 1
        if self.siso:
            self.subs_y = [self.subscribe(Float64, node_relative(interfaces.Y), self.on_y)]
        else:
            self.channels = [deque() for _ in range(self.outputs)]
            self.subs_y = [self.subscribe(Float64, node_relative(t), self.channel_handler(j))
                           for j, t in enumerate(channel_topics(interfaces.Y, self.outputs))]
        self.subscribe(String, node_relative(interfaces.STATS), self.on_stats, LATCHED_QOS)
        self.open_inbox()
        self.announcer = ReadyAnnouncer(self, "controller",
                                        [pub.publisher for pub in self.pubs_u],
                                        [self.subscription(i) for i in self.subs_y],
                                        section=self.node_name)
        self.section = SectionPublisher(self, self.node_name, p)
        self.section.publish()

    def build(self, params):
        from pcac_ros.core.controller import ControllerDesignError
        from pcac_ros.core.registry import build_controller
        try:
            return build_controller(params)
        except ControllerDesignError as exc:
            raise ParameterError(f"{params['controller']} design failed: {exc}") from None

    def warm_up(self, params) -> float:
        """One step of a throwaway controller built from the same parameters, then the kind's
        own warm-up (:meth:`pcac_ros.core.registry.ControllerKind.warm_up_process`): the first
        ``make_step`` of a process pays for lazy imports and first-call paths, and a path
        first reached mid-run would be a deadline miss in real time (docs/graph.md). The
        run's controller is untouched, so lock-step stays bit-identical to the in-process
        engine."""
        t0 = time.perf_counter()
        try:
            self.build(params).make_step(np.zeros(self.outputs))
        except Exception as exc:  # noqa: BLE001 - a warm-up must never stop the node
            self.get_logger().warning(f"warm-up step failed: {exc}")
        try:
            CONTROLLERS[self.controller_kind].warm_up_process()
        except Exception as exc:  # noqa: BLE001
            self.get_logger().warning(f"{self.controller_kind} process warm-up failed: {exc}")
        return time.perf_counter() - t0

    def on_y(self, msg: Float64, _info):
        self.pending.append(msg.data)

    def channel_handler(self, j: int):
        """The handler of output channel j (not SISO): queue the value; once every channel has
        one queued, the oldest of each make the next step's ``y_k``."""
        channels, pending = self.channels, self.pending
        mine = channels[j]

        def on_channel(msg: Float64, _info):
            mine.append(msg.data)
            if all(channels):
                # a fresh array of the p values in channel order, as the engine passes
                pending.append(np.array([c.popleft() for c in channels]))
        return on_channel

    def on_stats(self, msg: String, _info):
        event = plant_end_event(msg)
        if event is not None:
            self.end_event = event

    def answer(self, y: float) -> None:
        if not math.isfinite(y):
            self.count_nonfinite(y)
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

    def answer_vector(self, y_k: np.ndarray) -> None:
        """Not SISO: ``y_k`` (p values) in, one message per input channel out."""
        if not np.all(np.isfinite(y_k)):
            for v in y_k[~np.isfinite(y_k)]:
                self.count_nonfinite(float(v))
        c0 = time.thread_time()
        t0 = time.perf_counter()
        u = np.asarray(self.controller.make_step(y_k), dtype=float).reshape(self.inputs)
        self.compute_seconds.append(time.perf_counter() - t0)
        self.compute_cpu_seconds.append(time.thread_time() - c0)
        for pub, v in zip(self.pubs_u, u.tolist()):
            msg = pub.msg
            msg.data = v
            pub.publish(msg)

    def count_nonfinite(self, y: float) -> None:
        self.nonfinite_y += 1
        if self.nonfinite_y <= 10:
            self.get_logger().warning(
                f"non-finite y ({y}) at step {len(self.compute_seconds)}: the controller "
                "substitutes its own prediction")

    def run(self) -> int:
        inbox = self.inbox
        pending = self.pending
        answer = self.answer if self.siso else self.answer_vector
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
                    answer(pending[i])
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
        out.update(self.controller.diagnostics())     # the controller's own numbers
        return out

    def finish(self):
        # the recorder must get everything (it may be seconds behind: back-pressure)
        publish_final(self, self.pub_stats, self.stats(), [pub.publisher for pub in self.pubs_u],
                      self.end_event)
