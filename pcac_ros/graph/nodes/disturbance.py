"""``disturbance``: publishes the harmonic disturbance on the fine grid.

On each ``/clock`` tick ``k T_s`` from the plant it publishes on ``/pcac/w`` the samples up to the
end of interval k+a (``a`` intervals ahead of the plant's need; a = 1 in lock-step, ~0.5 s worth
in real time): in lock-step ``w(i h)`` for ``i = 0..2N`` at k = 0 and ``i = (k+1)N+1..(k+2)N``
after, so every fine point is published exactly once, in order. The values come from
:meth:`pcac_ros.core.disturbance.HarmonicDisturbance.fine_samples`, bit-identical to the
in-process engine (``w`` does not depend on the loop, so the look-ahead changes no value; it
takes this node off the plant's critical path). Until the first ``/clock`` it announces its
matched endpoints on ``/pcac/ready`` (start handshake, see _common.ReadyAnnouncer). The node ends when the plant announces
the end of the run on ``/pcac/stats`` (or on SIGINT/SIGTERM), after publishing its statistics.
"""
from __future__ import annotations

import math
import sys

from pcac_ros.core import interfaces
from pcac_ros.graph.nodes._common import (POLL_S, STATS_QOS, LoopNode, ReadyAnnouncer, StopRequested,
                      declare_scenario_parameters, flush_publishers, plant_end_event,
                      publish_stats, run_node, use_realtime_priority)

from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64, String  # noqa: E402

from pcac_ros.core.engine import build_disturbance  # noqa: E402
from pcac_ros.core.grid import SampleGrid  # noqa: E402


class DisturbanceNode(LoopNode):
    node_name = "disturbance"

    def __init__(self):
        super().__init__()
        self.params = p = declare_scenario_parameters(self, self.node_name)
        self.disturbance = build_disturbance(p)
        grid = SampleGrid.from_params(p)
        self.N, self.h, self.Ts = grid.substeps, grid.h, grid.sample_interval
        self.next_index = 0                     # first fine index not yet published
        self.last_index = grid.fine_count - 1
        # intervals published ahead of the plant's need: one in lock-step (the plant asks by
        # /clock and never waits for w); in real time ~0.5 s, so that a busy machine delaying
        # this node does not make the plant hold w (w_misses), capped well below the
        # 5000-sample KEEP_ALL history
        if p["clock_mode"] == "realtime":
            self.ahead = max(1, min(int(math.ceil(0.5 / self.Ts)), 2000 // self.N - 1))
        else:
            self.ahead = 1
        self.clock_ns: list[int] = []
        self.end_event = None
        self.scheduling = "normal"
        self.pub_w = self.fast_publisher(Float64, interfaces.W)
        self.pub_stats = self.create_publisher(String, interfaces.STATS, STATS_QOS)
        sub_clock = self.subscribe(Clock, interfaces.CLOCK, self.on_clock)
        self.subscribe(String, interfaces.STATS, self.on_stats, STATS_QOS)
        self.open_inbox()
        self.announcer = ReadyAnnouncer(self, "disturbance", [self.pub_w.publisher],
                                        [self.subscription(sub_clock)])
        self.get_logger().info(f"disturbance: w(t) = {self.disturbance.amplitude} sin("
                               f"{self.disturbance.frequency} t + {self.disturbance.phase})")

    def on_clock(self, msg: Clock, _info):
        self.clock_ns.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def on_stats(self, msg: String, _info):
        event = plant_end_event(msg)
        if event is not None:
            self.end_event = event

    def publish_up_to(self, k: int) -> None:
        # interval k needs indices up to (k+1) N
        last = min((k + 1 + self.ahead) * self.N, self.last_index)
        if last < self.next_index:
            return
        values = self.disturbance.fine_samples(self.next_index, last + 1 - self.next_index,
                                               self.h)
        self.pub_w.publish_values(values.tolist())
        self.next_index = last + 1

    def run(self) -> int:
        Ts_ns = self.Ts * 1e9
        try:
            while not self.clock_ns and self.end_event is None:   # before the run: handshake
                self.announcer.poll()
                if self.inbox.wait(0.02) == 0:
                    self.service()
            if self.params["clock_mode"] == "realtime":
                self.scheduling = use_realtime_priority(self)
            while self.end_event is None:
                if self.clock_ns:
                    k = int(round(self.clock_ns[-1] / Ts_ns))
                    self.clock_ns.clear()
                    self.publish_up_to(k)
                elif self.inbox.wait(POLL_S) == 0:
                    self.service()
        except StopRequested:
            pass
        publish_stats(self, self.pub_stats, {"event": "end", "samples": self.next_index,
                                             "scheduling": self.scheduling})
        flush_publishers(self.pub_stats, self.pub_w.publisher,
                         timeout_s=2.0 if self.end_event == "abort" else 10.0, node=self)
        return self.exit_code


def main(args=None):
    sys.exit(run_node(DisturbanceNode, args))


if __name__ == "__main__":
    main()
