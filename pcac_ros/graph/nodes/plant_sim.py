"""``plant_sim``: the sampled-data plant, and in lock-step mode the only time authority.

Publishes ``/clock`` (sim time ``k T_s``; lock-step only), the measurement ``y_k = y(k T_s) +
v_k`` on ``pcac/y`` and the true output on ``pcac/y_intersample`` (every fine point ``i h``
once, in order, from ``y(0)``); takes ``u_{k+1}`` (one answer per ``y_k``) on ``pcac/u`` and
``w`` on the fine grid on ``pcac/w``; MIMO: one topic per channel. The numerics are
:class:`pcac_ros.core.plant.SampledPlant`. ``y_0`` goes out only through the start gate
(:mod:`pcac_ros.graph.runtime.start_gate`; the recorder included unless ``wait_for_recorder``
is false). Lock-step: per interval k wait for ``u_k`` and w, integrate with ``u_k`` held,
publish ``y_{k+1}`` first (the controller computes while the fine grid goes out): equal to
``pcac-ros sim`` bit for bit. Real time: tick k at ``t_0 + k T_s``, a missing ``u_k`` is a
deadline miss (the held input stays), tick statistics in :mod:`pcac_ros.graph.runtime.ticks`.
Non-finite u or w never reach the integration (the last finite value is held, counted). The
end (``event`` ``end``, ``abort``, ``stopped``) is the statistics message on ``pcac/stats``.
docs/graph.md: "Clock modes", "Start and stop", "Faults".
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String

from pcac_ros.base import EXIT_ABORTED
from pcac_ros.core import interfaces
from pcac_ros.core.engine import build_noise, build_plant
from pcac_ros.core.grid import SampleGrid
from pcac_ros.core.interfaces import node_relative
from pcac_ros.core.scenario import plant_disturbance_count, plant_input_count, plant_output_count
from pcac_ros.graph import timing
from pcac_ros.graph.progress import STARTED_LOG_TEXT, progress_message
from pcac_ros.graph.qos import LATCHED_QOS
from pcac_ros.graph.runtime.handshake import SectionPublisher
from pcac_ros.graph.runtime.loop import FinishRun, LoopNode
from pcac_ros.graph.runtime.parameters import declare_scenario_parameters
from pcac_ros.graph.runtime.realtime import use_realtime_priority
from pcac_ros.graph.runtime.run import run_node
from pcac_ros.graph.runtime.series import Series
from pcac_ros.graph.runtime.signals import StopRequested, stop_requested, stop_signal_name
from pcac_ros.graph.runtime.start_gate import StartGate
from pcac_ros.graph.runtime.stats import flush_publishers, percentiles_ms, publish_stats
from pcac_ros.graph.runtime.ticks import TickStatistics


def _stamp(t_seconds: float) -> Time:
    ns = int(round(t_seconds * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class PlantSim(LoopNode):
    node_name = "plant_sim"

    def __init__(self):
        super().__init__()
        self.params = p = declare_scenario_parameters(self, self.node_name)
        self.plant = build_plant(p)
        self.noise = build_noise(p)
        self.noisy = self.noise.enabled
        grid = SampleGrid.from_params(p)
        self.N, self.h, self.Ts, self.K = grid.substeps, grid.h, grid.sample_interval, grid.steps
        self.lockstep = p["clock_mode"] == "lockstep"
        self.open_loop = p["controller"] == "open_loop"
        self.timeout = p["input_timeout"]
        self.outputs = plant_output_count(p)
        self.inputs = plant_input_count(p)
        self.channels = plant_disturbance_count(p)
        self.siso = self.outputs == self.inputs == self.channels == 1
        topics = interfaces.run_channels(self.outputs, self.inputs, self.channels)
        self.y_topics, self.yf_topics, self.u_topics, self.w_topics = (
            topics[t] for t in (interfaces.Y, interfaces.Y_INTERSAMPLE, interfaces.U,
                                interfaces.W))

        # real time publishes no /clock: sim time would be global to the domain
        self.pub_clock = self.fast_publisher(Clock, interfaces.CLOCK) if self.lockstep else None
        self.pub_ys = [self.fast_publisher(Float64, node_relative(t)) for t in self.y_topics]
        self.pub_yfs = [self.fast_publisher(Float64, node_relative(t)) for t in self.yf_topics]
        self.pub_y, self.pub_yf = self.pub_ys[0], self.pub_yfs[0]
        self.pub_stats = self.create_publisher(String, node_relative(interfaces.STATS),
                                               LATCHED_QOS)
        # the launcher's view of the run (not recorded; no node waits for it)
        self.pub_progress = self.create_publisher(String, node_relative(interfaces.PROGRESS),
                                                  LATCHED_QOS)
        self.section = SectionPublisher(self, self.node_name, p)

        self.u_channels = [Series(np.float64, self.K + 1) for _ in range(self.inputs)]
        self.u_recv_ns = [Series(np.int64, self.K + 1) for _ in range(self.inputs)]
        self.u_received = self.u_channels[0]         # u_received[j] = u_{j+1} (answer to y_j)
        self.u_count = 0                             # complete input vectors received
        self.w = np.zeros(self.K * self.N + 1) if self.channels == 1 else \
            np.zeros((self.K * self.N + 1, self.channels))
        self.w_counts = [0] * self.channels          # fine points received per channel
        self.w_count = 0                             # fine points received on every channel
        self.counts = dict(nonfinite_u=0, nonfinite_w=0, deadline_misses=0, w_misses=0)
        self.SUB_US = [self.subscribe(Float64, node_relative(t), self._u_handler(j))
                       for j, t in enumerate(self.u_topics)]
        self.SUB_WS = [self.subscribe(Float64, node_relative(t), self._w_handler(j))
                       for j, t in enumerate(self.w_topics)]
        self.gate = StartGate(self, bool(p["wait_for_recorder"]))
        self.open_inbox()

        self.x = np.zeros(self.plant.plant.n)
        self.u_applied = np.zeros(self.inputs)       # u_k, held over interval k; u_0 = 0
        self.y_pub_ns = Series(np.int64, self.K + 1)  # wall time each y_k was published (ns)
        self.k = 0
        self.started = False
        self.finished = False
        self.ticks = TickStatistics(self.Ts, self.K + 1)     # real time
        self.start_wall = None
        self.scheduling = "normal"
        self._progress_every = max(1, self.K // 100)     # look at the clock every 1 % of K
        self._next_progress = self._progress_every
        self._progress_sent = 0.0
        shape = "" if self.siso else \
            f", p={self.outputs}, m={self.inputs}, l_w={self.channels}"
        self.get_logger().info(
            f"plant_sim: T_s={self.Ts} s, N={self.N}, K={self.K} steps, mode={p['clock_mode']}"
            f"{shape}, namespace {self.get_namespace()}")

    # --- inputs --------------------------------------------------------------------------
    def _u_handler(self, j: int):
        """The handler of input channel j: non-finite values hold the channel's last finite
        one; with several channels ``u_count`` is the number of complete input vectors."""
        values, times, channels = self.u_channels[j], self.u_recv_ns[j], self.u_channels
        isfinite, single = math.isfinite, self.inputs == 1
        topic = self.u_topics[j]
        last = 0.0

        def on_u(msg: Float64, info):
            nonlocal last
            v = msg.data
            if not isfinite(v):
                self.counts["nonfinite_u"] += 1
                if self.counts["nonfinite_u"] <= 10:
                    self.get_logger().warning(
                        f"non-finite u ({v}) on {self.resolved(node_relative(topic))} answering "
                        f"y_{len(values)}: holding the last finite input")
                v = last
            last = v
            values.append(v)
            times.append(info["received_timestamp"] if info is not None else 0)
            if not single:
                self.u_count = min(len(c) for c in channels)
        return on_u

    def _w_handler(self, j: int):
        """The handler of disturbance channel j: the fine points in order; non-finite values
        hold the channel's last finite one."""
        isfinite, w, size, counts = math.isfinite, self.w, self.w.shape[0], self.w_counts
        topic = self.w_topics[j]
        last = 0.0

        def report(v, i):
            self.counts["nonfinite_w"] += 1
            if self.counts["nonfinite_w"] <= 10:
                self.get_logger().warning(
                    f"non-finite w ({v}) on {self.resolved(node_relative(topic))} at fine index "
                    f"{i}: holding the last finite sample")

        if self.channels == 1:
            def on_w(msg: Float64, _info):
                nonlocal last
                v = msg.data
                if not isfinite(v):
                    report(v, self.w_count)
                    v = last
                last = v
                i = self.w_count
                if i < size:
                    w[i] = v
                    self.w_count = counts[0] = i + 1
            return on_w

        def on_w_channel(msg: Float64, _info):
            nonlocal last
            v = msg.data
            i = counts[j]
            if not isfinite(v):
                report(v, i)
                v = last
            last = v
            if i < size:
                w[i, j] = v
                counts[j] = i + 1
                self.w_count = min(counts)
        return on_w_channel

    # --- graph start ---------------------------------------------------------------------
    def name_of(self, topic: str) -> str:
        """The resolved name of one of the run's topics (default name in; remapped,
        namespaced)."""
        return self.resolved(node_relative(topic))

    def wait_for_graph(self):
        waited = self.gate.wait(max(self.timeout, timing.GRAPH_TIMEOUT_S))
        # published only now: a plant that refuses to start must not leave its scenario on a
        # topic another graph's recorder may share
        self.section.publish()
        self.started = True
        self.start_wall = time.monotonic()
        self.get_logger().info(f"graph connected after {waited:.2f} s, {STARTED_LOG_TEXT}"
                               + (" (recorded)" if self.gate.waits_for_recorder() else
                                  " (wait_for_recorder false: not waiting for a recorder)"))
        self.publish_progress("started")

    # --- run -----------------------------------------------------------------------------
    def run(self) -> int:
        try:
            self.wait_for_graph()
            self.publish_fine(self.plant.output(self.x)[None, :])      # y(0)
            if self.lockstep:
                self.run_lockstep()
            else:
                self.run_realtime()
        except StopRequested:
            self.stopped()
        return self.exit_code

    def run_lockstep(self):
        N, K = self.N, self.K
        siso, open_loop = self.inputs == 1, self.open_loop
        u0, u_channels, u_applied = self.u_received, self.u_channels, self.u_applied
        inbox, only_u, only_w = self.inbox, tuple(self.SUB_US), tuple(self.SUB_WS)
        self.publish_sample()
        last_progress = time.monotonic()
        while True:
            k = self.k
            # interval k holds u_k, the answer to y_{k-1}: the controller computes the answer
            # to y_k while this interval is integrated and published (docs/conventions.md,
            # timing; in real time u_{k+1} is due at tick k+1). After the last interval the
            # plant still waits for the answer to y_{K-1}, so the recorded u are complete.
            need_u = k                         # k = K: the answer to y_{K-1}
            need_w = (k + 1) * N + 1 if k < K else 0
            while True:
                have_u = open_loop or (len(u0) if siso else self.u_count) >= need_u
                have_w = self.w_count >= need_w
                if have_u and have_w:
                    break
                got = inbox.wait(timing.POLL_S, only=only_w if have_u else only_u)
                if got == 0:
                    self.service()
                    if time.monotonic() - last_progress > self.timeout:
                        self.input_timeout_abort(need_u, need_w)
            if k >= K:
                self.finish()
            if k and not open_loop:
                if siso:
                    u_applied[0] = u0[k - 1]
                else:
                    for j, values in enumerate(u_channels):
                        u_applied[j] = values[k - 1]
            y_fine = self.integrate_interval()
            if self.k < K:
                # y_{k+1} first, so the controller can start on it while the fine grid goes out
                self.publish_sample()
            self.publish_fine(y_fine)
            last_progress = time.monotonic()
            if self.k & 63 == 0:
                self.service()

    def input_timeout_abort(self, need_u: int, need_w: int):
        k = self.k
        missing = []
        if not self.open_loop:
            for values, topic in zip(self.u_channels, self.u_topics):
                j = len(values)
                if j < need_u:
                    missing.append(f"u_{j + 1} on {self.name_of(topic)} from the controller "
                                   f"(the answer to y_{j}; received {j} inputs)")
        for count, topic in zip(self.w_counts, self.w_topics):
            if count < need_w:
                missing.append(f"disturbance samples on {self.name_of(topic)} up to fine "
                               f"index {need_w - 1} (received {count})")
        self.abort(f"no input for {self.timeout:g} s (input_timeout) at step {k}/{self.K}: "
                   "waited for " + " and ".join(missing))

    def run_realtime(self):
        Ts, N, K = self.Ts, self.N, self.K
        inbox = self.inbox
        self.scheduling = use_realtime_priority(self, boost=1)
        ticks = self.ticks
        t0 = time.monotonic()
        ticks.start(t0)
        self.publish_sample()
        for k in range(1, K + 1):
            nominal = t0 + k * Ts
            # sleep to the tick without waking for messages (they are taken at the tick)
            while True:
                left = nominal - time.monotonic()
                if left <= 0:
                    break
                time.sleep(min(left, timing.POLL_S))
                if stop_requested():
                    raise StopRequested()
            now = time.monotonic()
            ticks.tick(k, now, nominal)
            inbox.take_all()
            t_take = time.monotonic()
            # interval k-1 needs w up to index k N
            self.hold_missing_w(k * N + 1)
            y_fine = self.integrate_interval()            # with u_{k-1} (or what was held)
            t_int = time.monotonic()
            if k >= K:
                self.publish_fine(y_fine)
                self.finish()
            self.publish_sample()
            self.publish_fine(y_fine)
            t_pub = time.monotonic()
            if not self.open_loop:
                self.apply_realtime_input(k)
            self.service()
            end = time.monotonic()
            ticks.done(k, end - now, {"take": t_take - now, "integrate": t_int - t_take,
                                      "publish": t_pub - t_int, "service": end - t_pub})

    def hold_missing_w(self, need_w: int) -> None:
        """Real time: a disturbance channel without the samples up to ``need_w - 1`` holds its
        last sample (one ``w_misses`` per channel and tick)."""
        for j, count in enumerate(self.w_counts):
            if count >= need_w:
                continue
            self.counts["w_misses"] += 1
            column = self.w if self.channels == 1 else self.w[:, j]
            column[count:need_w] = column[count - 1] if count else 0.0
            self.w_counts[j] = need_w
        self.w_count = min(self.w_counts)

    def apply_realtime_input(self, k: int) -> None:
        """Real time: apply ``u_k`` (the answer to ``y_{k-1}``) on every input channel where it
        has arrived; elsewhere the newest input that has stays applied (one deadline miss)."""
        missed = False
        for j, values in enumerate(self.u_channels):
            n = len(values)
            if n >= k:
                self.u_applied[j] = values[k - 1]
            else:
                missed = True
                if n:
                    self.u_applied[j] = values[n - 1]
        if missed:
            self.counts["deadline_misses"] += 1
            self.ticks.missed(k)

    # --- shared --------------------------------------------------------------------------
    def integrate_interval(self) -> np.ndarray:
        """Integrate interval k with ``u_k`` held; returns ``y(k T_s + j h)``, j = 1..N,
        (N, p)."""
        k, N = self.k, self.N
        self.x, y_fine = self.plant.step(self.x, self.u_applied, self.w[k * N:(k + 1) * N + 1])
        self.k = k + 1
        if self.K >= 10 and self.k % (self.K // 10) == 0:
            self.get_logger().info(f"progress {self.k}/{self.K}")
        if self.k >= self._next_progress or self.k == self.K:
            self._next_progress = self.k + self._progress_every
            if self.k == self.K or \
                    time.monotonic() - self._progress_sent >= timing.PROGRESS_PERIOD_S:
                self.publish_progress("progress")
        return y_fine

    def publish_progress(self, event: str) -> None:
        """Tell the launcher how far the run is (reads no state that the numerics use)."""
        self._progress_sent = time.monotonic()
        self.pub_progress.publish(String(data=progress_message(event, self.k, self.K)))

    def publish_sample(self):
        """``/clock`` = k T_s (lock-step), then the measurement ``y_k = y(k T_s) + v_k`` on
        every output channel."""
        if self.pub_clock is not None:
            msg = self.pub_clock.msg
            msg.clock = _stamp(self.k * self.Ts)
            self.pub_clock.publish(msg)
        y = self.plant.output(self.x)
        if self.noisy:
            y = self.noise.measure(self.k, y)
        if self.outputs == 1:
            msg = self.pub_y.msg
            msg.data = float(y[0])
            self.pub_y.publish(msg)
        else:
            for j, pub in enumerate(self.pub_ys):
                pub.msg.data = float(y[j])
                pub.publish(pub.msg)
        self.y_pub_ns.append(time.time_ns())

    def publish_fine(self, y_fine: np.ndarray) -> None:
        """The true output on the intersample topics: ``y_fine`` is (points, p)."""
        if self.outputs == 1:
            self.pub_yf.publish_values(y_fine[:, 0].tolist())
        else:
            for j, pub in enumerate(self.pub_yfs):
                pub.publish_values(y_fine[:, j].tolist())

    def stats(self) -> dict:
        wall = (time.monotonic() - self.start_wall) if self.start_wall else 0.0
        out = {"event": "end", "steps": self.k, "steps_planned": self.K,
               "clock_mode": self.params["clock_mode"], "wall_s": wall,
               "steps_per_s": self.k / wall if wall > 0 else None, **self.counts}
        out["late_ticks"] = self.ticks.late_ticks
        if not self.lockstep:
            out["scheduling"] = self.scheduling
            out.update(self.ticks.stats())
        n = min([len(t) for t in self.u_recv_ns] + [len(self.y_pub_ns)])
        if n:
            # an input vector is received when its last channel is
            recv = np.max([np.asarray(t[:n], dtype=float) for t in self.u_recv_ns], axis=0)
            if self.inputs > 1:
                have = np.min([np.asarray(t[:n], dtype=float) for t in self.u_recv_ns], axis=0)
                recv[have <= 0] = 0.0
            sent = np.asarray(self.y_pub_ns[:n], dtype=float)
            ok = recv > 0
            out["loop_ms"] = percentiles_ms((recv[ok] - sent[ok]) * 1e-9)
        return out

    def _end(self, event: str, **extra):
        self.finished = True
        publish_stats(self, self.pub_stats, {**self.stats(), "event": event, **extra})
        # the recorder must have everything before we go (a dropped sample is repaired on the
        # writer's next heartbeat); a dead peer still counts as matched until its lease expires
        # and must not hold us long: y last, its reader is the controller
        clock = [] if self.pub_clock is None else [self.pub_clock.publisher]
        flush_publishers(self.pub_stats, self.section.pub,
                         *(pub.publisher for pub in self.pub_yfs), *clock,
                         *(pub.publisher for pub in self.pub_ys),
                         timeout_s=timing.PLANT_ABORT_FLUSH_S if event == "abort"
                         else timing.FINAL_FLUSH_S, node=self)

    def finish(self):
        self._end("end")
        raise FinishRun()

    def abort(self, message: str):
        self.get_logger().error(message)
        self.exit_code = EXIT_ABORTED
        self._end("abort", error=message)
        raise FinishRun()

    def stopped(self):
        self.get_logger().warning(f"stopped by {stop_signal_name()} at step {self.k}/{self.K}")
        self._end("stopped", signal=stop_signal_name())


def main(args=None):
    sys.exit(run_node(PlantSim, args))


if __name__ == "__main__":
    main()
