"""What every wing of pcac_ros shares: exit codes, the error a command reports, scenario loading.

A low module (imports only :mod:`pcac_ros.core`, and that only when a scenario is loaded, so
that importing it costs nothing: ``pcac-ros`` reports a Ctrl-C during its start as one line), so
that :mod:`pcac_ros.graph`, :mod:`pcac_ros.offline` and :mod:`pcac_ros.cli` can all use it
without importing each other.
"""
from __future__ import annotations

import sys
from pathlib import Path

#: BLAS/OpenMP thread-count variables limited to one thread (:func:`limit_blas_threads`)
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def limit_blas_threads() -> None:
    """One BLAS thread per process unless the user chose otherwise; call before numpy loads.

    The matrices are small (tens to a few hundred rows): extra BLAS threads buy nothing and,
    on a busy machine, busy-waiting workers stall a step by hundreds of milliseconds
    (docs/graph.md). Results do not change: each output element is computed by one thread.
    """
    import os
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")


#: SIGINTs received since :func:`record_interrupts` was called (pcac-ros's main)
_interrupts = [0]


def _on_sigint(signum, frame):
    _interrupts[0] += 1
    raise KeyboardInterrupt


def record_interrupts():
    """SIGINT raises KeyboardInterrupt as Python's default handler does, and is counted: a
    Ctrl-C whose KeyboardInterrupt some library swallows while the command starts is still
    seen by the launcher, which then starts no node (:func:`interrupts_seen`). Returns the
    previous handler; None where nothing is installed: outside the main thread, and where
    SIGINT is ignored (a background job of a non-interactive shell stays so)."""
    import signal
    _interrupts[0] = 0
    try:
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            return None
        return signal.signal(signal.SIGINT, _on_sigint)
    except ValueError:                    # not the main thread: signals are not ours to take
        return None


def interrupts_seen() -> int:
    """How many SIGINTs :func:`record_interrupts` has counted."""
    return _interrupts[0]


def stop_recording_interrupts(previous) -> None:
    """Undo :func:`record_interrupts`: its ``previous`` handler back (if any), the count 0."""
    import signal
    _interrupts[0] = 0
    if previous is not None:
        signal.signal(signal.SIGINT, previous)


#: Exit codes of ``pcac-ros`` and of every node (docs/DESIGN.md).
EXIT_OK = 0
#: a run-time failure: a failed design, a node that died, a bad bag
EXIT_FAILURE = 1
#: a bad command line, scenario or parameter (the message names it, its value and range)
EXIT_USAGE = 2
#: a node aborted the run (its message says why; e.g. the plant's ``input_timeout``)
EXIT_ABORTED = 3
#: ``pcac-ros score``: a recording lacks samples (the message names them; docs/bags.md)
EXIT_INCOMPLETE = 4
#: interrupted by SIGINT (Ctrl-C)
EXIT_INTERRUPTED = 130
#: stopped by SIGTERM
EXIT_TERMINATED = 143


class CommandError(Exception):
    """An error reported as one line on stderr with an exit code, never a traceback."""

    def __init__(self, message: str, code: int = EXIT_FAILURE):
        super().__init__(message)
        self.code = code


def parse_overrides(items: list[str] | None) -> dict:
    """``--param NAME=VALUE`` items as a ``{name: value}`` dict of type-checked values."""
    from .core.scenario import ScenarioError, parse_value
    out = {}
    for item in items or []:
        if "=" not in item:
            raise CommandError(f"--param expects NAME=VALUE, got {item!r}", EXIT_USAGE)
        name, text = item.split("=", 1)
        try:
            out[name.strip()] = parse_value(name.strip(), text)
        except ScenarioError as exc:
            raise CommandError(str(exc), EXIT_USAGE) from None
    return out


def load_params(config: str, overrides: list[str] | None) -> dict:
    """A scenario file with ``--param`` overrides, validated; a bad one is a usage error."""
    from .core.scenario import ScenarioError, load_scenario_file
    try:
        return load_scenario_file(config, parse_overrides(overrides))
    except ScenarioError as exc:
        raise CommandError(str(exc), EXIT_USAGE) from None


def format_value(value) -> str:
    """One value of a command's plain-text output (floats to 6 significant digits)."""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def config_dir() -> Path:
    """The scenario files: the checkout's config/ or the installed share/pcac_ros/config."""
    here = Path(__file__).resolve().parent.parent / "config"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("pcac_ros")) / "config"
    except Exception:  # noqa: BLE001
        return Path(sys.prefix) / "share" / "pcac_ros" / "config"

