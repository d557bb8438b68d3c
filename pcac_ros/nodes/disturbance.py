"""``disturbance``: publishes the harmonic disturbance on the fine grid.

On each ``/clock`` tick ``k T_s`` from the plant it publishes on ``/pcac/w`` the samples up to the
end of interval k+1 (one interval ahead of the plant's need): ``w(i h)`` for ``i = 0..2N`` at
k = 0 and ``i = (k+1)N+1..(k+2)N`` after, so every fine point is published exactly once, in order. The values come from
:meth:`pcac_ros.core.disturbance.HarmonicDisturbance.fine_samples`, bit-identical to the
in-process engine. The node ends when the plant announces the end of the run on ``/pcac/stats``.
"""
from __future__ import annotations

import json
import sys

from ._common import (DATA_QOS, publish_blocking, STATS_QOS, FinishRun, Node, declare_scenario_parameters,
                      publish_stats, run_node, topics, flush_publishers)

from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64, String  # noqa: E402

from ..core.engine import build_disturbance, build_plant  # noqa: E402


class DisturbanceNode(Node):
    node_name = "disturbance"

    def __init__(self):
        super().__init__(self.node_name)
        self.exit_code = 0
        self.params = p = declare_scenario_parameters(self, self.node_name)
        self.disturbance = build_disturbance(p)
        plant = build_plant(p)                  # only for the fine grid: N and h
        self.N, self.h, self.Ts = plant.N, plant.h, plant.sample_interval
        self.next_index = 0                     # first fine index not yet published
        from ..core.engine import step_count
        self.last_index = step_count(p["duration"], self.Ts) * self.N
        self.pub_w = self.create_publisher(Float64, topics.W, DATA_QOS)
        self.pub_stats = self.create_publisher(String, topics.STATS, STATS_QOS)
        self.create_subscription(Clock, topics.CLOCK, self.on_clock, DATA_QOS)
        self.create_subscription(String, topics.STATS, self.on_stats, STATS_QOS)
        self.get_logger().info(f"disturbance: w(t) = {self.disturbance.amplitude} sin("
                               f"{self.disturbance.frequency} t + {self.disturbance.phase})")

    def on_clock(self, msg: Clock):
        t = msg.clock.sec + msg.clock.nanosec * 1e-9
        k = int(round(t / self.Ts))
        # interval k needs indices up to (k+1) N; one interval of look-ahead takes this node off
        # the plant's critical path (w does not depend on the loop, so this changes no value)
        last = min((k + 2) * self.N, self.last_index)
        if last < self.next_index:
            return
        values = self.disturbance.fine_samples(self.next_index, last + 1 - self.next_index, self.h)
        out = Float64()
        for v in values:
            out.data = float(v)
            publish_blocking(self.pub_w, out)
        self.next_index = last + 1

    def on_stats(self, msg: String):
        try:
            info = json.loads(msg.data)
        except ValueError:
            return
        if info.get("node") == "plant_sim" and info.get("event") in ("end", "abort"):
            publish_stats(self, self.pub_stats, {"event": "end", "samples": self.next_index})
            flush_publishers(self.pub_stats)
            raise FinishRun()

    def on_shutdown(self):
        pass


def main(args=None):
    sys.exit(run_node(DisturbanceNode, args))


if __name__ == "__main__":
    main()
