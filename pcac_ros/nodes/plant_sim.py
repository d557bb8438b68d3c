"""``plant_sim``: the sampled-data plant, and in lock-step mode the only time authority.

Publishes ``/clock`` (sim time ``k T_s``), the sample ``y_k`` on ``/pcac/y`` and the intersample
output on ``/pcac/y_intersample`` (every fine point ``i h`` once, in order, starting with
``y(0)``); subscribes to ``/pcac/u`` (``u_{k+1}``, one answer per ``y_k``) and ``/pcac/w`` (the
disturbance on the fine grid). The numerics are :class:`pcac_ros.core.plant.SampledPlant`.

``clock_mode: lockstep`` (default)
    After the graph is connected: publish ``y_k``; wait for ``u_{k+1}`` and the disturbance samples
    of interval k; integrate the interval; publish its intersample output; repeat. No wall-clock
    timer decides anything, so the run is deterministic and equals ``pcac-ros sim``. If an input
    does not arrive within ``input_timeout`` seconds the plant aborts (exit code 3) and says what
    it waited for.
``clock_mode: realtime``
    A wall-clock timer at ``T_s`` samples the plant. ``u_k`` must have arrived by tick k; otherwise
    it is a deadline miss and the previous input is held (counted). Missing disturbance samples
    hold the last sample (counted).

Non-finite values on ``u`` or ``w`` never reach the integration: the last finite value is held
and the event counted (``nonfinite_u``, ``nonfinite_w`` in the statistics).
"""
from __future__ import annotations

import json
import time

from ._common import (DATA_QOS, drain, publish_blocking, EXIT_ABORTED, STATS_QOS, FinishRun, Node, declare_scenario_parameters,
                      finite, flush_publishers, percentiles_ms, publish_stats, run_node,
                      topics)

import numpy as np  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64, String  # noqa: E402

from ..core.engine import build_plant, step_count  # noqa: E402


def _stamp(t_seconds: float) -> Time:
    ns = int(round(t_seconds * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class PlantSim(Node):
    node_name = "plant_sim"

    def __init__(self):
        super().__init__(self.node_name)
        self.exit_code = 0
        self.params = p = declare_scenario_parameters(self, self.node_name)
        self.plant = build_plant(p)
        self.N, self.h, self.Ts = self.plant.N, self.plant.h, self.plant.sample_interval
        self.K = step_count(p["duration"], self.Ts)
        self.lockstep = p["clock_mode"] == "lockstep"
        self.open_loop = p["controller"] == "open_loop"
        self.timeout = p["input_timeout"]

        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, DATA_QOS)
        self.pub_y = self.create_publisher(Float64, topics.Y, DATA_QOS)
        self.pub_yf = self.create_publisher(Float64, topics.Y_INTERSAMPLE, DATA_QOS)
        self.pub_stats = self.create_publisher(String, topics.STATS, STATS_QOS)
        self.create_subscription(Float64, topics.U, self.on_u, DATA_QOS)
        self.sub_w = self.create_subscription(Float64, topics.W, self.on_w, DATA_QOS)

        self.x = np.zeros(self.plant.plant.n)
        self.u_applied = np.zeros(1)                 # u_k, held over interval k; u_0 = 0
        self.u_received: list[float] = []            # u_received[j] = u_{j+1} (answer to y_j)
        self.w = np.zeros(self.K * self.N + 1)
        self.w_count = 0
        self.k = 0
        self.started = False
        self.finished = False
        self.counts = dict(nonfinite_u=0, nonfinite_w=0, deadline_misses=0, w_misses=0)
        self.tick_times: list[float] = []
        self.last_progress = time.monotonic()
        self.start_wall = None
        self._last_finite_u = 0.0
        self._last_finite_w = 0.0
        self.graph_timer = self.create_timer(0.02, self.wait_for_graph)
        self.watchdog = self.create_timer(0.5, self.check_timeout) if self.lockstep else None
        self.get_logger().info(
            f"plant_sim: T_s={self.Ts} s, N={self.N}, K={self.K} steps, mode={p['clock_mode']}")

    # --- graph start ---------------------------------------------------------------------
    def expected_peers(self) -> dict:
        """(kind, topic) -> how many endpoints; subscriber counts include our own."""
        rec = 1 if self.params["wait_for_recorder"] else 0
        want = {
            ("sub", topics.CLOCK): 1 + rec,              # disturbance (+ recorder)
            ("sub", topics.Y_INTERSAMPLE): rec,
            ("pub", topics.W): 1,                        # disturbance
            ("sub", topics.W): 1 + rec,
        }
        if not self.open_loop:
            want[("sub", topics.Y)] = 1 + rec            # controller (+ recorder)
            want[("pub", topics.U)] = 1                  # controller
            want[("sub", topics.U)] = 1 + rec
        return want

    def wait_for_graph(self):
        for (kind, topic), n in self.expected_peers().items():
            have = (self.count_subscribers(topic) if kind == "sub" else self.count_publishers(topic))
            if have < n:
                if time.monotonic() - self.last_progress > max(self.timeout, 30.0):
                    what = "subscriber" if kind == "sub" else "publisher"
                    self.abort(f"graph not connected: waited for {n} {what}(s) of "
                               f"{topic}, found {have}")
                return
        self.graph_timer.cancel()
        self.started = True
        self.start_wall = time.monotonic()
        self.last_progress = self.start_wall
        self.get_logger().info("graph connected, starting the run")
        self.publish_fine(np.array([self.plant.output(self.x)[0]]))     # y(0)
        if self.lockstep:
            self.publish_sample()
            self.try_advance()
        else:
            self.rt_t0 = time.monotonic()
            self.tick_times.append(self.rt_t0)
            self.publish_sample()
            self.create_timer(self.Ts, self.realtime_tick)

    # --- inputs --------------------------------------------------------------------------
    def on_u(self, msg: Float64):
        v = msg.data
        if not finite(v):
            self.counts["nonfinite_u"] += 1
            self.get_logger().warning(f"non-finite u ({v}) at step {len(self.u_received)}: "
                                      "holding the last finite input")
            v = self._last_finite_u
        self._last_finite_u = v
        self.u_received.append(v)
        if self.lockstep:
            self.try_advance()

    def on_w(self, msg: Float64):
        self.store_w(msg)
        drain(self.sub_w, Float64, self.store_w)
        if self.lockstep:
            self.try_advance()

    def store_w(self, msg: Float64):
        v = msg.data
        if not finite(v):
            self.counts["nonfinite_w"] += 1
            v = self._last_finite_w
        self._last_finite_w = v
        if self.w_count < self.w.size:
            self.w[self.w_count] = v
            self.w_count += 1

    # --- lock-step -----------------------------------------------------------------------
    def try_advance(self):
        while self.started and not self.finished:
            k = self.k
            have_u = self.open_loop or len(self.u_received) >= k + 1
            have_w = self.w_count >= (k + 1) * self.N + 1
            if not (have_u and have_w):
                return
            y_fine = self.integrate_interval()
            self.last_progress = time.monotonic()
            if not self.open_loop:
                self.u_applied[0] = self.u_received[k]
            if self.k >= self.K:
                self.publish_fine(y_fine)
                self.finish()
            # y_{k+1} first, so the controller computes while the fine grid goes out
            self.publish_sample()
            self.publish_fine(y_fine)

    def check_timeout(self):
        if not self.started or self.finished:
            return
        if time.monotonic() - self.last_progress > self.timeout:
            k = self.k
            missing = []
            if not self.open_loop and len(self.u_received) < k + 1:
                missing.append(f"u_{k + 1} on {topics.U} from the controller "
                               f"(answer to y_{k}; received {len(self.u_received)} inputs)")
            need_w = (k + 1) * self.N + 1
            if self.w_count < need_w:
                missing.append(f"disturbance samples on {topics.W} up to index {need_w - 1} "
                               f"(received {self.w_count})")
            self.abort(f"no input for {self.timeout:g} s at step {k}/{self.K}: waited for "
                       + " and ".join(missing))

    # --- real time -----------------------------------------------------------------------
    def realtime_tick(self):
        if self.finished:
            return
        now = time.monotonic()
        self.tick_times.append(now)
        k = self.k
        need_w = (k + 1) * self.N + 1
        if self.w_count < need_w:
            self.counts["w_misses"] += 1
            fill = self.w[self.w_count - 1] if self.w_count else 0.0
            self.w[self.w_count:need_w] = fill
            self.w_count = need_w
        y_fine = self.integrate_interval()
        if self.k >= self.K:
            self.publish_fine(y_fine)
            self.finish()
        if not self.open_loop:
            if len(self.u_received) >= self.k:
                self.u_applied[0] = self.u_received[self.k - 1]
            else:
                self.counts["deadline_misses"] += 1
        self.publish_sample()
        self.publish_fine(y_fine)

    # --- shared --------------------------------------------------------------------------
    def integrate_interval(self):
        k, N = self.k, self.N
        self.x, y_fine = self.plant.step(self.x, self.u_applied, self.w[k * N:(k + 1) * N + 1])
        self.k = k + 1
        if self.K >= 10 and self.k % (self.K // 10) == 0:
            self.get_logger().info(f"progress {self.k}/{self.K}")
        return y_fine[:, 0]

    def publish_sample(self):
        t = self.k * self.Ts
        publish_blocking(self.pub_clock, Clock(clock=_stamp(t)))
        publish_blocking(self.pub_y, Float64(data=float(self.plant.output(self.x)[0])))

    def publish_fine(self, values):
        pub, msg = self.pub_yf, Float64()
        for v in values:
            msg.data = float(v)
            publish_blocking(pub, msg)

    def stats(self) -> dict:
        wall = (time.monotonic() - self.start_wall) if self.start_wall else 0.0
        out = {"event": "end", "steps": self.k, "steps_planned": self.K,
               "clock_mode": self.params["clock_mode"], "wall_s": wall,
               "steps_per_s": self.k / wall if wall > 0 else None, **self.counts}
        if not self.lockstep and len(self.tick_times) > 1:
            ticks = np.asarray(self.tick_times)
            nominal = ticks[0] + np.arange(ticks.size) * self.Ts
            jitter = np.abs(ticks - nominal)
            out["jitter_ms"] = percentiles_ms(jitter)
        return out

    def finish(self):
        self.finished = True
        publish_stats(self, self.pub_stats, self.stats())
        self.flush()
        raise FinishRun()

    def flush(self):
        """Wait (bounded) until every subscriber has acknowledged what we published."""
        flush_publishers(self.pub_yf, self.pub_y, self.pub_clock, self.pub_stats)

    def abort(self, message: str):
        self.get_logger().error(message)
        self.exit_code = EXIT_ABORTED
        self.finished = True
        publish_stats(self, self.pub_stats, {**self.stats(), "event": "abort", "error": message})
        self.flush()
        raise FinishRun()

    def on_shutdown(self):
        pass


def main(args=None):
    import sys
    sys.exit(run_node(PlantSim, args))


if __name__ == "__main__":
    main()
