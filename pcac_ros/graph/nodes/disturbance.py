"""``disturbance``: publishes the harmonic disturbance on the fine grid.

On each tick ``k T_s`` of the plant it publishes on ``/pcac/w`` the samples up to the end of
interval k+a (``a`` intervals ahead of the plant's need; a = 1 in lock-step, ~0.5 s worth in
real time): in lock-step ``w(i h)`` for ``i = 0..2N`` at k = 0 and ``i = (k+1)N+1..(k+2)N``
after, so every fine point is published exactly once, in order. With ``l_w > 1`` disturbance
channels each channel has its own topic (``/pcac/w_1 .. /pcac/w_lw``,
:func:`pcac_ros.core.interfaces.channel_topics`), each batch is published channel by channel.
The values come from :meth:`pcac_ros.core.disturbance.HarmonicDisturbance.fine_samples`,
bit-identical to the in-process engine (``w`` does not depend on the loop, so the look-ahead
changes no value; it takes this node off the plant's critical path).

The tick: in lock-step the plant's ``/clock``; in real time the plant publishes no ``/clock``
(sim time would be global, and two real-time graphs in two namespaces of one domain must not
hear each other), so the tick is the plant's sample ``y_k`` (its first output channel, in this
node's namespace). The step index k is the number of tick messages received less one (tick k
is the (k+1)-th; reliable KEEP_ALL and the handshake lose none), never derived again from a
time. Until the first tick it announces its matched endpoints on ``/pcac/ready`` (start
handshake, :mod:`pcac_ros.graph.runtime.handshake`). Every data endpoint is created with a
relative name (:func:`~pcac_ros.core.interfaces.node_relative`): ``-r __ns:=/robot1`` moves
them under ``/robot1``; ``/clock`` stays global. The node ends when the plant announces the end
of the run on ``/pcac/stats`` (or on SIGINT/SIGTERM), after publishing its statistics.
"""
from __future__ import annotations

import math
import sys

from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String

from pcac_ros.core import interfaces
from pcac_ros.core.engine import build_disturbance
from pcac_ros.core.grid import SampleGrid
from pcac_ros.core.scenario import plant_disturbance_count, plant_output_count
from pcac_ros.graph import timing
from pcac_ros.graph.qos import LATCHED_QOS
from pcac_ros.graph.runtime.handshake import ReadyAnnouncer, SectionPublisher
from pcac_ros.graph.runtime.loop import LoopNode
from pcac_ros.graph.runtime.parameters import declare_scenario_parameters
from pcac_ros.graph.runtime.realtime import use_realtime_priority
from pcac_ros.graph.runtime.run import run_node
from pcac_ros.graph.runtime.signals import StopRequested, stop_requested
from pcac_ros.graph.runtime.stats import plant_end_event, publish_final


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
            self.ahead = max(1, min(int(math.ceil(timing.DISTURBANCE_LEAD_S / self.Ts)),
                                    2000 // self.N - 1))
        else:
            self.ahead = 1
        self.clocks = 0                         # tick messages received: tick clocks - 1
        self.end_event = None
        self.scheduling = "normal"
        rel = interfaces.node_relative
        self.channels = plant_disturbance_count(p)
        self.pub_ws = [self.fast_publisher(Float64, rel(t))
                       for t in interfaces.channel_topics(interfaces.W, self.channels)]
        self.pub_w = self.pub_ws[0]
        self.pub_stats = self.create_publisher(String, rel(interfaces.STATS), LATCHED_QOS)
        if p["clock_mode"] == "realtime":
            tick_topic = interfaces.channel_topics(interfaces.Y, plant_output_count(p))[0]
            sub_tick = self.subscribe(Float64, rel(tick_topic), self.on_clock)
        else:
            sub_tick = self.subscribe(Clock, rel(interfaces.CLOCK), self.on_clock)
        self.subscribe(String, rel(interfaces.STATS), self.on_stats, LATCHED_QOS)
        self.open_inbox()
        self.announcer = ReadyAnnouncer(self, "disturbance",
                                        [pub.publisher for pub in self.pub_ws],
                                        [self.subscription(sub_tick)], section=self.node_name)
        self.section = SectionPublisher(self, self.node_name, p)
        self.section.publish()
        self.get_logger().info(f"disturbance: w(t) = {self.disturbance.amplitude} sin("
                               f"{self.disturbance.frequency} t + {self.disturbance.phase})")

    def on_clock(self, _msg, _info):
        self.clocks += 1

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
        if self.channels == 1:
            self.pub_w.publish_values(values.reshape(-1).tolist())
        else:
            for j, pub in enumerate(self.pub_ws):
                pub.publish_values(values[:, j].tolist())
        self.next_index = last + 1

    def run(self) -> int:
        served = 0                              # /clock messages acted on
        try:
            while not self.clocks and self.end_event is None:     # before the run: handshake
                self.announcer.poll()
                if self.inbox.wait(timing.HANDSHAKE_POLL_S) == 0:
                    self.service()
            if self.params["clock_mode"] == "realtime":
                self.scheduling = use_realtime_priority(self)
            while self.end_event is None:
                # the stop flag on every pass: ticks can come faster than the wait times out
                if stop_requested():
                    raise StopRequested()
                if self.clocks > served:
                    served = self.clocks
                    self.publish_up_to(served - 1)          # the latest tick k
                elif self.inbox.wait(timing.POLL_S) == 0:
                    self.service()
        except StopRequested:
            pass
        publish_final(self, self.pub_stats, {"event": "end", "samples": self.next_index,
                                             "scheduling": self.scheduling},
                      [pub.publisher for pub in self.pub_ws], self.end_event)
        return self.exit_code


def main(args=None):
    sys.exit(run_node(DisturbanceNode, args))


if __name__ == "__main__":
    main()
