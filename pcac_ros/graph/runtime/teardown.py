"""The bounded middleware teardown at the end of a process (after its results are out)."""
from __future__ import annotations

import contextlib
import os
import sys

from pcac_ros.graph import timing


@contextlib.contextmanager
def teardown_guard(name: str, code_of, timeout_s: float | None = None):
    """Bound destroying the DDS entities and shutting the context down: a teardown that hangs
    must neither last nor go unexplained (docs/graph.md, "Start and stop").

    After ``timeout_s`` (default :data:`timing.TEARDOWN_TIMEOUT_S`) a timer thread says so and
    ends the process with its exit code (``code_of()``); should the hang hold the GIL,
    faulthandler (a C thread) dumps every thread's stack to stderr after twice that and exits 1.
    """
    import faulthandler
    import threading
    timeout_s = timing.TEARDOWN_TIMEOUT_S if timeout_s is None else timeout_s

    def give_up():
        code = code_of()
        print(f"[{name}] warning: middleware teardown did not finish within "
              f"{timeout_s:g} s; exiting with code {code}", file=sys.stderr, flush=True)
        os._exit(code)
    timer = threading.Timer(timeout_s, give_up)
    timer.daemon = True
    timer.start()
    faulthandler.dump_traceback_later(2 * timeout_s, exit=True)   # exits 1 (EXIT_FAILURE)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        timer.cancel()
