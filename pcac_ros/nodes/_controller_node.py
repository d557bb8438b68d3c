"""Base of the controller nodes: ``y_k`` in on ``/pcac/y``, ``u_{k+1}`` out on ``/pcac/u``.

One answer per sample, computed by the core controller's ``make_step`` (the same object the
in-process engine uses). Compute time per step is measured; at the end of the run (announced by
the plant on ``/pcac/stats``) the node publishes its statistics and exits.
"""
from __future__ import annotations

import json
import time

from ._common import (DATA_QOS, publish_blocking, STATS_QOS, FinishRun, Node, ParameterError,
                      declare_scenario_parameters, flush_publishers, percentiles_ms,
                      publish_stats, topics)

import numpy as np  # noqa: E402
from std_msgs.msg import Float64, String  # noqa: E402


class ControllerNode(Node):
    node_name = "controller"
    controller_kind = ""

    def __init__(self):
        super().__init__(self.node_name)
        self.exit_code = 0
        p = declare_scenario_parameters(self, self.node_name)
        p["controller"] = self.controller_kind
        self.params = p
        self.controller = self.build(p)
        self.compute_seconds: list[float] = []
        self.nonfinite_y = 0
        self.pub_u = self.create_publisher(Float64, topics.U, DATA_QOS)
        self.pub_stats = self.create_publisher(String, topics.STATS, STATS_QOS)
        self.create_subscription(Float64, topics.Y, self.on_y, DATA_QOS)
        self.create_subscription(String, topics.STATS, self.on_stats, STATS_QOS)
        self._msg = Float64()

    def build(self, params):
        from ..core.engine import build_controller
        from ..core.lqg import LQGDesignError
        try:
            return build_controller(params)
        except LQGDesignError as exc:
            raise ParameterError(f"LQG design failed: {exc}") from None

    def on_y(self, msg: Float64):
        if not np.isfinite(msg.data):
            self.nonfinite_y += 1
            self.get_logger().warning(f"non-finite y ({msg.data}) at step "
                                      f"{len(self.compute_seconds)}: the controller substitutes "
                                      "its own prediction")
        t0 = time.perf_counter()
        u = self.controller.make_step(np.array([msg.data]))
        self.compute_seconds.append(time.perf_counter() - t0)
        self._msg.data = float(u[0])
        publish_blocking(self.pub_u, self._msg)

    def stats(self) -> dict:
        out = {"event": "end", "steps": len(self.compute_seconds),
               "compute_ms": percentiles_ms(self.compute_seconds),
               "nonfinite_y": self.nonfinite_y}
        c = self.controller
        if hasattr(c, "status_counts"):
            out["qp_status"] = dict(c.status_counts)
            out["osqp_status"] = dict(c.osqp_status_counts)
        return out

    def on_stats(self, msg: String):
        try:
            info = json.loads(msg.data)
        except ValueError:
            return
        if info.get("node") == "plant_sim" and info.get("event") in ("end", "abort"):
            publish_stats(self, self.pub_stats, self.stats())
            flush_publishers(self.pub_u, self.pub_stats)
            raise FinishRun()

    def on_shutdown(self):
        pass
