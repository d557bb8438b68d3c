"""``plant_sim``: the sampled-data plant, and in lock-step mode the only time authority.

Publishes ``/clock`` (sim time ``k T_s``), the sample ``y_k`` on ``/pcac/y`` and the intersample
output on ``/pcac/y_intersample`` (every fine point ``i h`` once, in order, starting with
``y(0)``); subscribes to ``/pcac/u`` (``u_{k+1}``, one answer per ``y_k``) and ``/pcac/w`` (the
disturbance on the fine grid). The numerics are :class:`pcac_ros.core.plant.SampledPlant`.

Start: the plant waits until the graph is connected -- the disturbance (and the controller)
publish to it and subscribe to what it publishes; with ``wait_for_recorder`` also the recorder
subscribes to every topic -- and until its own publishers are matched (DDS) with all of them.

``clock_mode: lockstep`` (default)
    Publish ``/clock`` = 0, ``y_0``; then per interval k: wait for ``u_k`` (the controller's
    answer to ``y_{k-1}``; ``u_0 = 0``) and the disturbance samples of interval k; integrate the
    interval with ``u_k`` held; publish ``/clock`` = (k+1) T_s and ``y_{k+1}`` first, then the
    intersample output of interval k. The controller's answer to ``y_k`` is due only at the
    start of interval k+1 (docs/conventions.md, timing; in real time it is due at tick k+1), so it computes
    while the plant integrates and publishes interval k: plant and controller work in parallel.
    At the end the plant waits for the answer to the last sample ``y_{K-1}`` too, so the
    recorded ``u`` sequence is complete. No wall-clock timer decides anything, so the run is
    deterministic and equals ``pcac-ros sim`` bit for bit (the recorder's log time of a ``u``
    is the ``/clock`` it last received, normally ``k T_s`` or ``(k+1) T_s`` for ``u_{k+1}``,
    possibly later for a repaired sample; bags are read in file order, not by log time). If an
    input does not arrive within ``input_timeout`` seconds the plant aborts (exit code 3) and
    says what it waited for.
``clock_mode: realtime``
    Tick k at wall time ``t_0 + k T_s`` (monotonic clock; a late tick is processed at once,
    ticks are never skipped, so sim time stays ``k T_s``): take the inputs that have arrived;
    integrate interval k-1 with the input held since tick k-1; publish ``/clock``, ``y_k`` and
    the intersample output; then apply ``u_k`` (the answer to ``y_{k-1}``) for interval k. If
    ``u_k`` has not arrived by tick k it is a *deadline miss*: the newest input that has
    arrived (normally ``u_{k-1}``, the one being held) stays applied, and the miss is counted; a
    late ``u_k`` is still taken in order and may be applied at a later tick. Missing disturbance
    samples hold the last sample (``w_misses``). Statistics: ``deadline_misses``, ``w_misses``,
    ``late_ticks`` (processed more than one T_s late), ``jitter_ms`` (|actual - nominal| tick
    time: median, p99, max), ``loop_ms`` (y_k published -> u_{k+1} received).

Non-finite values on ``u`` or ``w`` never reach the integration: the last finite value is held
and the event counted (``nonfinite_u``, ``nonfinite_w`` in the statistics).

Progress: ``/pcac/progress`` (:mod:`pcac_ros.graph.progress`) says ``started`` once the graph is
connected and ``progress`` now and then (at most every 1 % of K and every
:data:`~pcac_ros.graph.timing.PROGRESS_PERIOD_S`); the launcher reads it, nothing waits for it.

Stop: SIGINT/SIGTERM end the run early: statistics with ``event: stopped`` are published (the
other nodes end on it), exit 0. The end of a run is announced by the statistics message
(``event`` ``end``, ``abort`` or ``stopped``) on ``/pcac/stats``.
"""
from __future__ import annotations

import json
import time

import numpy as np
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String

from pcac_ros.base import EXIT_ABORTED
from pcac_ros.core import interfaces
from pcac_ros.core.engine import build_plant
from pcac_ros.core.grid import SampleGrid
from pcac_ros.graph import timing
from pcac_ros.graph.progress import progress_message
from pcac_ros.graph.qos import LATCHED_QOS
from pcac_ros.graph.runtime.handshake import READY_QOS, READY_TOPIC
from pcac_ros.graph.runtime.loop import FinishRun, LoopNode
from pcac_ros.graph.runtime.parameters import declare_scenario_parameters
from pcac_ros.graph.runtime.realtime import steal_ms, use_realtime_priority
from pcac_ros.graph.runtime.run import run_node
from pcac_ros.graph.runtime.signals import StopRequested, stop_requested, stop_signal_name
from pcac_ros.graph.runtime.stats import flush_publishers, percentiles_ms, publish_stats

#: prefix of a missing peer that does not take part in the handshake (not a pcac_ros node)
SILENT = "(silent) "


def _stamp(t_seconds: float) -> Time:
    ns = int(round(t_seconds * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class PlantSim(LoopNode):
    node_name = "plant_sim"

    def __init__(self):
        super().__init__()
        self.params = p = declare_scenario_parameters(self, self.node_name)
        self.plant = build_plant(p)
        grid = SampleGrid.from_params(p)
        self.N, self.h, self.Ts, self.K = grid.substeps, grid.h, grid.sample_interval, grid.steps
        self.lockstep = p["clock_mode"] == "lockstep"
        self.open_loop = p["controller"] == "open_loop"
        self.timeout = p["input_timeout"]

        self.pub_clock = self.fast_publisher(Clock, interfaces.CLOCK)
        self.pub_y = self.fast_publisher(Float64, interfaces.Y)
        self.pub_yf = self.fast_publisher(Float64, interfaces.Y_INTERSAMPLE)
        self.pub_stats = self.create_publisher(String, interfaces.STATS, LATCHED_QOS)
        # the launcher's view of the run (not recorded; no node waits for it)
        self.pub_progress = self.create_publisher(String, interfaces.PROGRESS, LATCHED_QOS)
        self.SUB_U = self.subscribe(Float64, interfaces.U, self.on_u)
        self.SUB_W = self.subscribe(Float64, interfaces.W, self.on_w)
        self.ready: dict = {}                        # node name -> its latest announcement
        self.SUB_READY = self.subscribe(String, READY_TOPIC, self.on_ready, READY_QOS)
        self.open_inbox()

        self.x = np.zeros(self.plant.plant.n)
        self.u_applied = np.zeros(1)                 # u_k, held over interval k; u_0 = 0
        self.u_received: list[float] = []            # u_received[j] = u_{j+1} (answer to y_j)
        self.u_recv_ns: list[int] = []               # wall time each u arrived (ns), if known
        self.y_pub_ns: list[int] = []                # wall time each y_k was published (ns)
        self.w = np.zeros(self.K * self.N + 1)
        self.w_count = 0
        self.k = 0
        self.started = False
        self.finished = False
        self.counts = dict(nonfinite_u=0, nonfinite_w=0, deadline_misses=0, w_misses=0,
                           late_ticks=0)
        self.tick_times: list[float] = []            # realtime: actual tick k time (monotonic)
        self.tick_nominal: list[float] = []
        self.tick_work: list[float] = []             # realtime: time spent in each tick
        self.start_wall = None
        self.scheduling = "normal"
        self.miss_ticks: list[int] = []              # real time: ticks with a deadline miss
        self.steal_at_late: dict[int, float] = {}    # real time: VM steal (ms) before late ticks
        self.slow_ticks: dict[int, dict] = {}         # real time: phases of slow ticks (ms)
        self._steal_start = self._steal_last = None
        self._last_finite_u = 0.0
        self._last_finite_w = 0.0
        self._progress_every = max(1, self.K // 100)     # look at the clock every 1 % of K
        self._next_progress = self._progress_every
        self._progress_sent = 0.0
        self.get_logger().info(
            f"plant_sim: T_s={self.Ts} s, N={self.N}, K={self.K} steps, mode={p['clock_mode']}")

    # --- inputs --------------------------------------------------------------------------
    def on_u(self, msg: Float64, info):
        v = msg.data
        if not (v == v and v not in (float("inf"), float("-inf"))):
            self.counts["nonfinite_u"] += 1
            if self.counts["nonfinite_u"] <= 10:
                self.get_logger().warning(
                    f"non-finite u ({v}) answering y_{len(self.u_received)}: holding the last "
                    "finite input")
            v = self._last_finite_u
        self._last_finite_u = v
        self.u_received.append(v)
        self.u_recv_ns.append(info["received_timestamp"] if info is not None else 0)

    def on_w(self, msg: Float64, info):
        v = msg.data
        if not (v == v and v not in (float("inf"), float("-inf"))):
            self.counts["nonfinite_w"] += 1
            if self.counts["nonfinite_w"] <= 10:
                self.get_logger().warning(f"non-finite w ({v}) at fine index {self.w_count}: "
                                          "holding the last finite sample")
            v = self._last_finite_w
        self._last_finite_w = v
        if self.w_count < self.w.size:
            self.w[self.w_count] = v
            self.w_count += 1

    def on_ready(self, msg: String, _info):
        try:
            info = json.loads(msg.data)
            self.ready[str(info["node"])] = info
        except (ValueError, KeyError, TypeError):
            pass

    # --- graph start ---------------------------------------------------------------------
    def expected_peers(self) -> dict:
        """(kind, topic) -> how many endpoints the ROS graph must show (subscriber counts
        include our own subscriptions)."""
        rec = 1 if self.params["wait_for_recorder"] else 0
        want = {
            ("sub", interfaces.CLOCK): 1 + rec,              # disturbance (+ recorder)
            ("sub", interfaces.Y_INTERSAMPLE): rec,
            ("pub", interfaces.W): 1,                        # disturbance
            ("sub", interfaces.W): 1 + rec,
        }
        if not self.open_loop:
            want[("sub", interfaces.Y)] = 1 + rec            # controller (+ recorder)
            want[("pub", interfaces.U)] = 1                  # controller
            want[("sub", interfaces.U)] = 1 + rec
        return want

    def missing_peers(self) -> list[str]:
        """What keeps the run from starting: endpoints the ROS graph does not show yet, and
        DDS matches not yet made -- on our side (our writers' subscribers, our readers'
        publishers) and on the peers' side (their /pcac/ready announcements)."""
        missing = []
        for (kind, topic), n in self.expected_peers().items():
            topic = self.resolved(topic)
            have = self.count_subscribers(topic) if kind == "sub" else \
                self.count_publishers(topic)
            if have < n:
                what = "subscriber" if kind == "sub" else "publisher"
                missing.append(f"{n} {what}(s) of {topic} in the ROS graph (found {have})")
        rec = 1 if self.params["wait_for_recorder"] else 0
        own = [(self.pub_clock.matched(), 1 + rec, f"pub:{self.resolved(interfaces.CLOCK)}"),
               (self.pub_yf.matched(), rec, f"pub:{self.resolved(interfaces.Y_INTERSAMPLE)}"),
               (self.subscription(self.SUB_W).get_publisher_count(), 1,
                f"sub:{self.resolved(interfaces.W)}")]
        if not self.open_loop:
            own += [(self.pub_y.matched(), 1 + rec, f"pub:{self.resolved(interfaces.Y)}"),
                    (self.subscription(self.SUB_U).get_publisher_count(), 1,
                     f"sub:{self.resolved(interfaces.U)}")]
        for have, want, key in own:
            if have < want:
                missing.append(f"plant_sim {key} matched {have} of {want}")
        for role, want in self.peer_requirements().items():
            peers = [r for r in self.ready.values() if r.get("role") == role]
            if not peers:
                missing.append(f"{SILENT}a {role} announcing itself on {READY_TOPIC}")
            for r in peers:
                got = r.get("matched", {})
                for key, n in want.items():
                    if got.get(key, 0) < n:
                        missing.append(f"{r['node']} {key} matched {got.get(key, 0)} of {n}")
        return missing

    def peer_requirements(self) -> dict:
        """role -> {"pub:<topic>" | "sub:<topic>": matched count it must announce}."""
        rec = 1 if self.params["wait_for_recorder"] else 0
        R = self.resolved
        need = {"disturbance": {f"pub:{R(interfaces.W)}": 1 + rec, f"sub:{R(interfaces.CLOCK)}": 1}}
        if not self.open_loop:
            need["controller"] = {f"pub:{R(interfaces.U)}": 1 + rec, f"sub:{R(interfaces.Y)}": 1}
        if rec:
            recorded = [interfaces.CLOCK, interfaces.Y_INTERSAMPLE, interfaces.W]
            if not self.open_loop:
                recorded += [interfaces.Y, interfaces.U]
            need["recorder"] = {f"sub:{R(t)}": 1 for t in recorded}
        return need

    def wait_for_graph(self):
        t0 = time.monotonic()
        limit = max(self.timeout, timing.GRAPH_TIMEOUT_S)
        silent_since = None
        while True:
            missing = self.missing_peers()
            if not missing:
                break
            if all(m.startswith(SILENT) for m in missing):
                # a node that does not take part in the handshake (not a pcac_ros node):
                # everything else is connected; start on the ROS graph's word after a grace
                silent_since = silent_since or time.monotonic()
                if time.monotonic() - silent_since > timing.SILENT_GRACE_S:
                    self.get_logger().warning(
                        "starting without the readiness announcement of: "
                        + ", ".join(m[len(SILENT):] for m in missing)
                        + " (its first messages may be lost)")
                    break
            else:
                silent_since = None
            if time.monotonic() - t0 > limit:
                self.abort(f"graph not connected after {limit:g} s: waited for "
                           + "; ".join(missing))
            self.inbox.wait(timing.HANDSHAKE_POLL_S, only=(self.SUB_READY,))
            self.service()
        self.started = True
        self.start_wall = time.monotonic()
        self.get_logger().info(f"graph connected after {self.start_wall - t0:.2f} s, "
                               "starting the run")
        self.publish_progress("started")

    # --- run -----------------------------------------------------------------------------
    def run(self) -> int:
        try:
            self.wait_for_graph()
            self.publish_fine([float(self.plant.output(self.x)[0])])   # y(0)
            if self.lockstep:
                self.run_lockstep()
            else:
                self.run_realtime()
        except StopRequested:
            self.stopped()
        return self.exit_code

    def run_lockstep(self):
        N, K = self.N, self.K
        inbox, only_u, only_w = self.inbox, (self.SUB_U,), (self.SUB_W,)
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
                have_u = self.open_loop or len(self.u_received) >= need_u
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
            if k and not self.open_loop:
                self.u_applied[0] = self.u_received[k - 1]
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
        if not self.open_loop and len(self.u_received) < need_u:
            j = len(self.u_received)
            missing.append(f"u_{j + 1} on {interfaces.U} from the controller (the answer to y_{j}; "
                           f"received {j} inputs)")
        if self.w_count < need_w:
            missing.append(f"disturbance samples on {interfaces.W} up to fine index {need_w - 1} "
                           f"(received {self.w_count})")
        self.abort(f"no input for {self.timeout:g} s (input_timeout) at step {k}/{self.K}: "
                   "waited for " + " and ".join(missing))

    def run_realtime(self):
        Ts, N, K = self.Ts, self.N, self.K
        inbox = self.inbox
        self.scheduling = use_realtime_priority(self, boost=1)
        t0 = time.monotonic()
        self._steal_start = self._steal_last = steal_ms()
        self.tick_times.append(t0)
        self.tick_nominal.append(t0)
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
            self.tick_times.append(now)
            self.tick_nominal.append(nominal)
            if now - nominal > Ts:
                self.counts["late_ticks"] += 1
            if now - nominal > 0.5 * Ts and len(self.steal_at_late) < 100:
                # was this machine's (virtual) CPU taken away meanwhile? (cheap enough here)
                steal = steal_ms()
                if steal is not None and self._steal_last is not None:
                    self.steal_at_late[k] = round(steal - self._steal_last, 1)
                self._steal_last = steal
            inbox.take_all()
            t_take = time.monotonic()
            # interval k-1 needs w up to index k N
            need_w = k * N + 1
            if self.w_count < need_w:
                self.counts["w_misses"] += 1
                fill = self.w[self.w_count - 1] if self.w_count else 0.0
                self.w[self.w_count:need_w] = fill
                self.w_count = need_w
            y_fine = self.integrate_interval()            # with u_{k-1} (or what was held)
            t_int = time.monotonic()
            if k >= K:
                self.publish_fine(y_fine)
                self.finish()
            self.publish_sample()
            self.publish_fine(y_fine)
            t_pub = time.monotonic()
            if not self.open_loop:
                # u_k answers y_{k-1}: u_received[k-1]; late -> keep the newest that arrived
                n = len(self.u_received)
                if n >= k:
                    self.u_applied[0] = self.u_received[k - 1]
                else:
                    self.counts["deadline_misses"] += 1
                    if len(self.miss_ticks) < 100:
                        self.miss_ticks.append(k)
                    if n:
                        self.u_applied[0] = self.u_received[n - 1]
            self.service()
            end = time.monotonic()
            self.tick_work.append(end - now)
            if end - now > 0.2 * Ts and len(self.slow_ticks) < 20:
                # where a slow tick spent its time (statistics: slow_tick_phases_ms)
                self.slow_ticks[k] = {name: round(dt * 1e3, 3) for name, dt in (
                    ("take", t_take - now), ("integrate", t_int - t_take),
                    ("publish", t_pub - t_int), ("service", end - t_pub))}

    # --- shared --------------------------------------------------------------------------
    def integrate_interval(self):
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
        return y_fine[:, 0].tolist()

    def publish_progress(self, event: str) -> None:
        """Tell the launcher how far the run is (reads no state that the numerics use)."""
        self._progress_sent = time.monotonic()
        self.pub_progress.publish(String(data=progress_message(event, self.k, self.K)))

    def publish_sample(self):
        """``/clock`` = k T_s, then ``y_k``."""
        msg = self.pub_clock.msg
        msg.clock = _stamp(self.k * self.Ts)
        self.pub_clock.publish(msg)
        y = self.pub_y.msg
        y.data = float(self.plant.output(self.x)[0])
        self.pub_y.publish(y)
        self.y_pub_ns.append(time.time_ns())

    def publish_fine(self, values):
        self.pub_yf.publish_values(values)

    def stats(self) -> dict:
        wall = (time.monotonic() - self.start_wall) if self.start_wall else 0.0
        out = {"event": "end", "steps": self.k, "steps_planned": self.K,
               "clock_mode": self.params["clock_mode"], "wall_s": wall,
               "steps_per_s": self.k / wall if wall > 0 else None, **self.counts}
        if not self.lockstep:
            out["scheduling"] = self.scheduling
            out["deadline_miss_ticks"] = self.miss_ticks
            jitter = np.abs(np.asarray(self.tick_times) - np.asarray(self.tick_nominal))
            out["jitter_ms"] = percentiles_ms(jitter)
            worst = np.argsort(jitter)[::-1][:5]
            out["worst_ticks_ms"] = {int(k): round(float(jitter[k]) * 1e3, 3) for k in worst}
            out["tick_work_ms"] = percentiles_ms(self.tick_work)
            steal = steal_ms()
            if steal is not None and self._steal_start is not None:
                out["steal_ms"] = round(steal - self._steal_start, 1)
                out["steal_ms_before_late_ticks"] = {int(k): v for k, v in
                                                      self.steal_at_late.items()}
            out["slow_tick_phases_ms"] = {int(k): v for k, v in self.slow_ticks.items()}
        n = min(len(self.u_recv_ns), len(self.y_pub_ns))
        if n:
            recv = np.asarray(self.u_recv_ns[:n], dtype=float)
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
        flush_publishers(self.pub_stats, self.pub_yf.publisher, self.pub_clock.publisher,
                         self.pub_y.publisher,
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
    import sys
    sys.exit(run_node(PlantSim, args))


if __name__ == "__main__":
    main()
