"""Process diagnostics shared by the CLI and the nodes (no rclpy import)."""
from __future__ import annotations

import faulthandler
import signal
import sys


def dump_stacks_on_sigusr1() -> None:
    """On SIGUSR1 print the Python stack of every thread to stderr and go on.

    ``kill -USR1 <pid>`` then shows where a process that seems stuck is waiting, without
    stopping it (the default action of SIGUSR1 is to terminate). faulthandler writes to a file
    descriptor: a replaced ``sys.stderr`` without one (the CLI's ``main()`` called in-process,
    e.g. under pytest's capture) falls back to the process's own fd 2.
    """
    for stream in (sys.stderr, sys.__stderr__):
        try:
            faulthandler.register(signal.SIGUSR1, file=stream, all_threads=True)
            return
        except (AttributeError, ValueError, OSError, RuntimeError):  # UnsupportedOperation: OSError
            continue
