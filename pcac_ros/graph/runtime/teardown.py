"""The bounded middleware teardown at the end of a process (after its results are out)."""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import sys
import time

from pcac_ros.graph import timing

_SIGEV_THREAD = 2          # <bits/sigevent-consts.h>
_CLOCK_MONOTONIC = 1


class _SigEvent(ctypes.Structure):
    """glibc's ``struct sigevent`` (64 bytes) with the SIGEV_THREAD members."""

    _fields_ = [("sigev_value", ctypes.c_void_p), ("sigev_signo", ctypes.c_int),
                ("sigev_notify", ctypes.c_int), ("sigev_notify_function", ctypes.c_void_p),
                ("sigev_notify_attributes", ctypes.c_void_p), ("_pad", ctypes.c_int * 8)]


class _TimeSpec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [("it_interval", _TimeSpec), ("it_value", _TimeSpec)]


class NativeExitTimer:
    """After ``delay_s``, ``_exit(code)`` from a thread that libc starts: no Python, no GIL.

    A POSIX timer (``timer_create``, SIGEV_THREAD) whose notification function is libc's
    ``_exit`` and whose value is the exit code, so a middleware call that hangs while holding
    the GIL still ends the process with the code the node earned. Linux/glibc only;
    :attr:`armed` is false elsewhere and the caller falls back to faulthandler.
    """

    def __init__(self):
        self.armed = False
        self._timer = ctypes.c_void_p()
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            exit_function = getattr(libc, "_exit")          # the C one, not os._exit
            self._exit_address = ctypes.cast(exit_function, ctypes.c_void_p).value
            if not hasattr(libc, "timer_create"):          # glibc < 2.34: librt
                libc = ctypes.CDLL(ctypes.util.find_library("rt"), use_errno=True)
            self._libc = libc
        except (OSError, AttributeError, TypeError):
            self._libc = None

    def arm(self, delay_s: float, code: int) -> bool:
        """(Re)arm: exit with ``code`` in ``delay_s`` unless :meth:`disarm` comes first."""
        self.disarm()
        if self._libc is None or not sys.platform.startswith("linux"):
            return False
        event = _SigEvent(sigev_value=int(code) & 0xFF or None, sigev_notify=_SIGEV_THREAD,
                          sigev_notify_function=self._exit_address)
        if self._libc.timer_create(_CLOCK_MONOTONIC, ctypes.byref(event),
                                   ctypes.byref(self._timer)) != 0:
            return False
        seconds = int(delay_s)
        spec = _ITimerSpec(it_value=_TimeSpec(seconds, int((delay_s - seconds) * 1e9)))
        if self._libc.timer_settime(self._timer, 0, ctypes.byref(spec), None) != 0:
            self._libc.timer_delete(self._timer)
            return False
        self.armed = True
        return True

    def disarm(self) -> None:
        if self.armed:
            self._libc.timer_delete(self._timer)
            self.armed = False


class _Guard:
    """What :func:`teardown_guard` yields: :meth:`code_changed` after a step that may have
    changed the code re-arms the native timer with the new code, for the time that is left."""

    def __init__(self, code_of, native: NativeExitTimer, delay_s: float):
        self._code_of, self._native = code_of, native
        self._deadline = time.monotonic() + delay_s
        self._code = code_of()
        native.arm(delay_s, self._code)

    def code_changed(self) -> None:
        code = self._code_of()
        if self._native.armed and code != self._code:
            self._code = code
            self._native.arm(max(0.0, self._deadline - time.monotonic()), code)


@contextlib.contextmanager
def teardown_guard(name: str, code_of, timeout_s: float | None = None):
    """Bound destroying the DDS entities and shutting the context down: a teardown that hangs
    must neither last nor go unexplained, nor change the exit code (docs/graph.md, "Start and
    stop").

    After ``timeout_s`` (default :data:`timing.TEARDOWN_TIMEOUT_S`) a timer thread says so and
    ends the process with its exit code (``code_of()``). A hang that holds the GIL stops every
    Python thread, that one too: then faulthandler (a C thread) dumps every thread's stack to
    stderr after twice that, and :class:`NativeExitTimer` exits with the same code a second
    later (where it cannot be armed, faulthandler exits 1 itself).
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
    native = NativeExitTimer()
    guard = _Guard(code_of, native, 2 * timeout_s + 1.0)
    faulthandler.dump_traceback_later(2 * timeout_s, exit=not native.armed)
    try:
        yield guard
    finally:
        faulthandler.cancel_dump_traceback_later()
        native.disarm()
        timer.cancel()
