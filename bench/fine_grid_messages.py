#!/usr/bin/env python3
"""What one sample's fine-grid signal costs in messages: N std_msgs/Float64 or one array.

The lock-step graph publishes the disturbance ``w`` and the intersample output ``y(i h)`` as
one Float64 message per fine point (N per sample, ``/pcac/w``, ``/pcac/y_intersample``). This
measures, between two rclpy processes with the run's data QoS (reliable, keep all, volatile),
the CPU time per sample of the publishing and the receiving side and the lock-step rate for
two encodings of the same N values:

``float64``  N std_msgs/Float64 messages per sample (the topic contract of today);
``array``    one std_msgs/Float64MultiArray with N values per sample (a proposal);
``raw``      the same N std_msgs/Float64 messages as ``float64``, but published as CDR bytes
             serialized by hand and taken serialized (no Python message objects): the topic
             contract and the bytes on the wire are those of ``float64``.

Each sample is acknowledged by the receiver (one Float64 back) before the next is sent, as
the plant waits for the controller, so the rate is that of a strictly sequential exchange.
Prints numbers; not a test. Usage::

    .venv/bin/python pcac_ros/graph/ros_env.py -- .venv/bin/python bench/fine_grid_messages.py
    ... bench/fine_grid_messages.py --points 10 --samples 4000 --repeat 3
"""
from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import time

DATA_TOPIC = "/pcac_bench/fine_grid"
ACK_TOPIC = "/pcac_bench/ack"
ENCODINGS = ("float64", "array", "raw")


def _qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _msg_type(encoding: str):
    from std_msgs.msg import Float64, Float64MultiArray
    return Float64MultiArray if encoding == "array" else Float64


_CDR_HEADER = b"\x00\x01\x00\x00"                   # CDR little-endian, no options


def _float64_cdr(value: float) -> bytes:
    """std_msgs/Float64 as the CDR bytes rmw puts on the wire."""
    return _CDR_HEADER + struct.pack("<d", value)


class _WaitTake:
    """One subscription in its own rcl wait set (the nodes' pattern, pcac_ros.graph.runtime)."""

    def __init__(self, node, sub, raw: bool = False):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        self.handle, self.msg_type, self.raw = sub.handle, sub.msg_type, raw
        self.ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
        self.handle.__enter__()
        self.ws.__enter__()

    def wait_take(self, timeout_ns: int):
        """Every message waiting (after waiting for the first), as a list."""
        out = []
        while not out:
            self.ws.clear_entities()
            self.ws.add_subscription(self.handle)
            self.ws.wait(timeout_ns)
            while True:
                r = self.handle.take_message(self.msg_type, self.raw)
                if r is None:
                    break
                out.append(r[0])
        return out


def run_receiver(encoding: str, points: int, samples: int) -> int:
    """Take every sample's messages, acknowledge each sample; print CPU time per sample."""
    import rclpy
    from std_msgs.msg import Float64
    rclpy.init()
    node = rclpy.create_node("fine_grid_receiver")
    sub = node.create_subscription(_msg_type(encoding), DATA_TOPIC, lambda m: None, _qos())
    ack = node.create_publisher(Float64, ACK_TOPIC, _qos())
    inbox = _WaitTake(node, sub, raw=encoding == "raw")
    per_sample = 1 if encoding == "array" else points
    got, values, msg = 0, 0, Float64()
    t_cpu = None
    while got < samples * per_sample:
        batch = inbox.wait_take(1_000_000_000)
        if t_cpu is None:
            t_cpu = time.process_time()
        for m in batch:
            if encoding == "array":
                values += len(m.data)
            elif encoding == "raw":
                values += struct.unpack_from("<d", m, 4)[0] is not None
            else:
                values += 1
            got += 1
            if got % per_sample == 0:
                msg.data = float(got)
                ack.publish(msg)
    cpu = time.process_time() - t_cpu
    print(json.dumps({"receiver_cpu_ms_per_sample": cpu / samples * 1e3, "values": values}))
    node.destroy_node()
    rclpy.shutdown()
    return 0


def run_sender(encoding: str, points: int, samples: int, warmup_s: float = 2.0) -> dict:
    import rclpy
    from std_msgs.msg import Float64
    rclpy.init()
    node = rclpy.create_node("fine_grid_sender")
    pub = node.create_publisher(_msg_type(encoding), DATA_TOPIC, _qos())
    sub = node.create_subscription(Float64, ACK_TOPIC, lambda m: None, _qos())
    inbox = _WaitTake(node, sub)
    receiver = subprocess.Popen([sys.executable, __file__, "--receiver", encoding,
                                 "--points", str(points), "--samples", str(samples)],
                                stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while (pub.get_subscription_count() == 0 or sub.get_publisher_count() == 0) \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(warmup_s)                       # discovery settles on both sides
    handle = pub.handle
    msg = _msg_type(encoding)()
    values = [0.1 * i for i in range(points)]
    t0, c0 = time.perf_counter(), time.thread_time()
    for k in range(samples):
        if encoding == "float64":
            for v in values:
                msg.data = v + k
                handle.publish(msg)
        elif encoding == "raw":
            for v in values:
                handle.publish_raw(_float64_cdr(v + k))
        else:
            msg.data = [v + k for v in values]
            handle.publish(msg)
        inbox.wait_take(5_000_000_000)         # the sample's acknowledgement
    wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    out, _ = receiver.communicate(timeout=60)
    result = json.loads(out.strip().splitlines()[-1])
    result.update(encoding=encoding, points=points, samples=samples,
                  samples_per_s=samples / wall, sender_cpu_ms_per_sample=cpu / samples * 1e3)
    node.destroy_node()
    rclpy.shutdown()
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=10, help="fine points per sample (N)")
    ap.add_argument("--samples", type=int, default=4000)
    ap.add_argument("--repeat", type=int, default=3, help="runs per encoding")
    ap.add_argument("--receiver", choices=ENCODINGS, help=argparse.SUPPRESS)
    ap.add_argument("--sender", choices=ENCODINGS, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.receiver:
        return run_receiver(args.receiver, args.points, args.samples)
    if args.sender:
        print(json.dumps(run_sender(args.sender, args.points, args.samples)))
        return 0
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(f"N = {args.points} fine points per sample, {args.samples} samples, "
          f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}, load {os.getloadavg()}")
    for encoding in ENCODINGS:
        for _ in range(args.repeat):
            r = subprocess.run([sys.executable, __file__, "--sender", encoding, "--points",
                                str(args.points), "--samples", str(args.samples)],
                               capture_output=True, text=True, timeout=300)
            res = json.loads(r.stdout.strip().splitlines()[-1])
            print(f"  {encoding:8s} {res['samples_per_s']:8.0f} samples/s   CPU per sample: "
                  f"sender {res['sender_cpu_ms_per_sample']:.3f} ms, receiver "
                  f"{res['receiver_cpu_ms_per_sample']:.3f} ms   ({res['values']} values)",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
