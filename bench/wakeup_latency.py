#!/usr/bin/env python3
"""The machine's own real-time floor: wake-up latency of an idle SCHED_FIFO thread.

A thread with nothing else to do sleeps 1 ms again and again and measures how late it wakes
(the idea of ``cyclictest``). Whatever it sees, no node can do better: on a virtual machine the
hypervisor takes the (virtual) CPU away now and then (``steal`` in /proc/stat, also printed).
Prints one line: ``wakeups N median X ms p99 Y ms max Z ms over_5ms K steal_ms S scheduling P``.

Usage: ``.venv/bin/python bench/wakeup_latency.py [--seconds 20]``
"""
from __future__ import annotations

import argparse
import os
import time


def steal_ms() -> float:
    with open("/proc/stat", "rb") as f:
        return int(f.readline().split()[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--priority", type=int, default=20, help="SCHED_FIFO priority (0: normal)")
    args = ap.parse_args(argv)
    scheduling = "normal"
    if args.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
            scheduling = f"SCHED_FIFO {args.priority}"
        except OSError:
            pass
    late = []
    steal0 = steal_ms()
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        t = time.monotonic()
        time.sleep(0.001)
        late.append(time.monotonic() - t - 0.001)
    steal = steal_ms() - steal0
    late.sort()
    n = len(late)
    print(f"wakeups {n} median {late[n // 2] * 1e3:.3f} ms p99 {late[int(0.99 * n)] * 1e3:.3f} ms "
          f"max {late[-1] * 1e3:.3f} ms over_5ms {sum(x > 0.005 for x in late)} "
          f"steal_ms {steal:.0f} scheduling {scheduling}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
