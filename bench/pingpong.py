#!/usr/bin/env python3
"""Raw rclpy round-trip rate: std_msgs/Float64 ping-pong between two processes.

The middleware ceiling that the lock-step graph (plant_sim <-> controller) is compared
against. One process (``echo``) republishes every message it receives; the other
(``ping``) sends message i+1 only after the echo of message i has arrived, so the rate is
round trips per second of a strictly sequential exchange, exactly like lock-step.

Usage::

    python bench/pingpong.py                      # default mode spin_once, 5000 round trips
    python bench/pingpong.py --mode all           # compare every waiting strategy
    python bench/pingpong.py --n 20000 --warmup 1000 --mode waitset

Both processes run with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a private ROS_DOMAIN_ID
(``--domain-id``, else the environment's, else a free locked one of pcac_ros's policy). QoS: reliable,
KEEP_LAST depth 10, volatile. The messages are decoded (raw=False), as the plant and
controller nodes need the value.

Waiting strategies (``--mode``; both sides use the same one):

``spin_once``  ``SingleThreadedExecutor.spin_once(timeout_sec=0.2)`` in a Python loop; the
               subscription callback publishes the reply/next ping.
``spin``       ``SingleThreadedExecutor.spin_until_future_complete`` (callback driven).
``waitset``    a dedicated rcl wait set holding only the one subscription
               (``rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet``) +
               ``take_message``; no executor at all. Uses rclpy's private C binding.
``events``     ``rclpy.experimental.EventsExecutor`` (kilted), callback driven.

Measured on the 2-core project machine (rclpy 9.1.2 kilted wheels, rmw_fastrtps_cpp, Fast DDS
3.2, its default shared-memory transport), 5000 round trips after 500 warm-up ones, median of
5 process pairs; "loaded" = other pcac_ros runs and tests sharing the 2 cores (load ~5):

=============  =====================  =====================  ===============================
mode           round trips/s, quiet   round trips/s, loaded  note
=============  =====================  =====================  ===============================
spin_once      ~2,300-3,800           ~1,300                 executor rebuilds its wait set
spin           ~2,400-3,500           ~1,400                 same executor path, no gain
waitset        ~3,700-4,400           ~5,200 (3,900-9,200)   fastest pure-Python pattern
events         ~3,500-4,500           ~5,300 (3,800-6,500)   EventsExecutor (experimental)
=============  =====================  =====================  ===============================

Round-trip p50 ~0.1-0.3 ms; the worst single round trip in a 5000-run was 5-30 ms under
load. ``--mode all --repeat 5`` prints the current numbers. The conclusion for the
plant/controller nodes: every SingleThreadedExecutor wake-up costs ~0.3-0.7 ms of Python
(wait-set rebuild, task machinery), which caps lock-step at ~1-3 k round trips/s; a
hand-rolled wait set holding only the needed subscription(s) + ``take_message`` is 1.2-4x
faster and lets the loop check a stop flag between waits (``spin_once`` with a timeout is no
slower than ``spin`` and allows the same). The recorder node uses the wait-set pattern.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

PING_TOPIC = "/pcac_bench/ping"
PONG_TOPIC = "/pcac_bench/pong"
MODES = ("spin_once", "spin", "waitset", "events")
STOP_VALUE = -1.0
LATENCY: dict = {}  # round-trip times (ms) of the last run_ping


def _setup_env(domain_id: int | None) -> None:
    """Keep DDS traffic on this host and in a private domain (before rclpy is imported)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    elif "ROS_DOMAIN_ID" not in os.environ:
        from pcac_ros.graph import ros_env
        ros_env.apply(private_domain=True)      # a free domain, locked for this process


def _qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


class _Endpoint:
    """One side of the ping-pong: a node with one publisher and one subscription."""

    def __init__(self, name: str, pub_topic: str, sub_topic: str, on_msg, raw: bool = False):
        import rclpy
        from std_msgs.msg import Float64
        self.rclpy = rclpy
        self.Float64 = Float64
        self.node = rclpy.create_node(name)
        self.pub = self.node.create_publisher(Float64, pub_topic, _qos())
        self.sub = self.node.create_subscription(Float64, sub_topic, on_msg, _qos(), raw=raw)
        self.msg = Float64()

    def send(self, value: float) -> None:
        self.msg.data = value
        self.pub.publish(self.msg)


class _Waiter:
    """Runs callbacks until ``done()`` with the chosen waiting strategy."""

    def __init__(self, mode: str, ep: _Endpoint, callback):
        self.mode = mode
        self.ep = ep
        self.callback = callback
        self.executor = None
        if mode in ("spin_once", "spin"):
            from rclpy.executors import SingleThreadedExecutor
            self.executor = SingleThreadedExecutor()
        elif mode == "events":
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor()
        if self.executor is not None:
            self.executor.add_node(ep.node)
        if mode == "waitset":
            from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
            self._rclpy = _rclpy
            self.ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, ep.node.context.handle)

    def run(self, done, timeout_s: float) -> bool:
        """Process messages until done() is true; False on timeout without progress."""
        deadline = time.monotonic() + timeout_s
        if self.mode == "spin_once":
            while not done():
                self.executor.spin_once(timeout_sec=0.2)
                if time.monotonic() > deadline:
                    return done()
            return True
        if self.mode in ("spin", "events"):
            from rclpy.task import Future
            fut = Future()

            # check after each callback by wrapping the callback
            def check():
                if done() and not fut.done():
                    fut.set_result(True)
            self._check = check
            check()
            if not fut.done():
                self.executor.spin_until_future_complete(fut, timeout_sec=timeout_s)
            return done()
        # waitset
        sub = self.ep.sub
        ws = self.ws
        ctx = self.ep.node.context.handle
        with sub.handle, ctx:
            handle = sub.handle
            msg_type = sub.msg_type
            while not done():
                ws.clear_entities()
                ws.add_subscription(handle)
                ws.wait(200_000_000)
                while True:
                    info = handle.take_message(msg_type, sub.raw)
                    if info is None:
                        break
                    self.callback(info[0])
                if time.monotonic() > deadline:
                    return done()
        return True

    def after_callback(self) -> None:
        chk = getattr(self, "_check", None)
        if chk is not None:
            chk()

    def destroy(self) -> None:
        if self.executor is not None:
            self.executor.shutdown()


def run_echo(mode: str) -> int:
    import rclpy
    rclpy.init()
    state = {"stop": False, "count": 0}
    ep: _Endpoint | None = None
    waiter: _Waiter | None = None

    def on_ping(msg) -> None:
        if msg.data == STOP_VALUE:
            state["stop"] = True
        else:
            ep.send(msg.data)
            state["count"] += 1
        waiter.after_callback()

    ep = _Endpoint("pingpong_echo", PONG_TOPIC, PING_TOPIC, on_ping)
    waiter = _Waiter(mode, ep, on_ping)
    print("echo ready", flush=True)
    try:
        while not state["stop"]:
            waiter.run(lambda: state["stop"], timeout_s=60.0)
    except KeyboardInterrupt:
        pass
    finally:
        waiter.destroy()
        ep.node.destroy_node()
        rclpy.try_shutdown()
    return 0


def run_ping(mode: str, n: int, warmup: int, timeout_s: float) -> float:
    """Return the measured round trips per second (after warm-up)."""
    import rclpy
    rclpy.init()
    total = warmup + n
    st = {"sent": 0, "recv": 0, "t0": None, "t1": None, "bad": 0}
    stamps = []  # perf_counter at each echo (timed phase)
    ep: _Endpoint | None = None
    waiter: _Waiter | None = None

    def on_pong(msg) -> None:
        expect = float(st["sent"] - 1)
        if msg.data != expect:
            if msg.data < expect:  # duplicate from warm-up re-sends: ignore
                return
            st["bad"] += 1
        st["recv"] += 1
        if st["recv"] >= warmup:
            stamps.append(time.perf_counter())
        if st["recv"] == warmup:
            st["t0"] = time.perf_counter()
        if st["recv"] == total:
            st["t1"] = time.perf_counter()
        elif st["sent"] < total:
            ep.send(float(st["sent"]))
            st["sent"] += 1
        waiter.after_callback()

    ep = _Endpoint("pingpong_ping", PING_TOPIC, PONG_TOPIC, on_pong)
    waiter = _Waiter(mode, ep, on_pong)
    try:
        # discovery: wait for matching, then re-send the first ping until it comes back
        t_end = time.monotonic() + timeout_s
        while ep.pub.get_subscription_count() < 1 or ep.sub.get_publisher_count() < 1:
            if time.monotonic() > t_end:
                raise RuntimeError("echo process not discovered")
            time.sleep(0.01)
        while st["recv"] == 0:
            st["sent"] = 0
            ep.send(0.0)
            st["sent"] = 1
            waiter.run(lambda: st["recv"] > 0, timeout_s=0.5)
            if time.monotonic() > t_end:
                raise RuntimeError("no echo received")
        if warmup <= 1:
            st["t0"] = time.perf_counter()
        ok = waiter.run(lambda: st["recv"] >= total, timeout_s=timeout_s)
        if not ok:
            raise RuntimeError(f'timed out after {st["recv"]} of {total} round trips')
        if st["bad"]:
            raise RuntimeError(f'{st["bad"]} out-of-order echoes')
        for _ in range(3):
            ep.send(STOP_VALUE)
        time.sleep(0.05)
        measured = total - max(warmup, 1)
        rtt = np.diff(np.asarray(stamps)) * 1e3
        LATENCY.update(p50=float(np.median(rtt)), p99=float(np.percentile(rtt, 99)),
                       max=float(rtt.max()))
        return measured / (st["t1"] - st["t0"])
    finally:
        waiter.destroy()
        ep.node.destroy_node()
        rclpy.try_shutdown()


def measure(mode: str, n: int, warmup: int, timeout_s: float) -> float:
    """Start an echo subprocess (same env) and run the ping side in this process."""
    echo = subprocess.Popen(
        [sys.executable, os.path.abspath(__file__), "--role", "echo", "--mode", mode],
        env=os.environ.copy(), stdout=subprocess.PIPE, text=True)
    try:
        line = echo.stdout.readline()
        if "echo ready" not in line:
            raise RuntimeError(f"echo process failed to start: {line!r}")
        return run_ping(mode, n, warmup, timeout_s)
    finally:
        try:
            echo.wait(timeout=5)
        except subprocess.TimeoutExpired:
            echo.terminate()
            try:
                echo.wait(timeout=5)
            except subprocess.TimeoutExpired:
                echo.kill()
                echo.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=5000, help="timed round trips (default 5000)")
    ap.add_argument("--warmup", type=int, default=500, help="untimed round trips first")
    ap.add_argument("--mode", default="spin_once", choices=MODES + ("all",))
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per phase")
    ap.add_argument("--repeat", type=int, default=1,
                    help="process pairs per mode; the median is reported")
    ap.add_argument("--role", choices=("main", "echo"), default="main", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    _setup_env(args.domain_id)
    if args.role == "echo":
        return run_echo(args.mode)
    # each measurement is a fresh process pair; 'all'/--repeat run them one after the other
    modes = MODES if args.mode == "all" else (args.mode,)
    if len(modes) == 1 and args.repeat <= 1:
        rate = measure(modes[0], args.n, args.warmup, args.timeout)
        lat = LATENCY
        print(f'pingpong mode={modes[0]} n={args.n} domain={os.environ["ROS_DOMAIN_ID"]} '
              f'rtt_ms p50={lat["p50"]:.3f} p99={lat["p99"]:.3f} max={lat["max"]:.1f}: '
              f'{rate:.0f} round_trips/s', flush=True)
        return 0
    failed = False
    for m in modes:
        rates, maxes = [], []
        for _ in range(max(1, args.repeat)):
            out = subprocess.run(
                [sys.executable, os.path.abspath(__file__), "--mode", m, "--n", str(args.n),
                 "--warmup", str(args.warmup), "--timeout", str(args.timeout)],
                env=os.environ.copy(), capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{m}: FAILED\n{out.stderr.strip()}", file=sys.stderr)
                failed = True
                continue
            line = out.stdout.strip().splitlines()[-1]
            rates.append(float(line.split()[-2]))
            maxes.append(float(line.split("max=")[1].split(":")[0]))
        if rates:
            rates.sort()
            med = rates[len(rates) // 2]
            print(f"pingpong mode={m} n={args.n}: median {med:.0f} round_trips/s "
                  f"(min {rates[0]:.0f}, max {rates[-1]:.0f}, {len(rates)} runs; "
                  f"worst single round trip {max(maxes):.1f} ms)", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
