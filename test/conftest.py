"""Fixtures and helpers shared by the test modules that start processes."""
import signal
import subprocess
import time
from pathlib import Path

import pytest


@pytest.fixture
def procs():
    """Track started processes; kill (by pid) whatever is still running at teardown."""
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)


def logs(procs, tail_chars: int = 6000) -> str:
    """The end of every tracked process's log (``proc.log_path``), each under its command, for
    an assertion message: when one process of a graph fails, the cause is often in another's."""
    parts = []
    for p in procs:
        path = getattr(p, "log_path", None)
        state = "running" if p.poll() is None else f"exit {p.returncode}"
        name = " ".join(str(a) for a in p.args[:3]) if isinstance(p.args, list) else p.args
        text = Path(path).read_text(errors="replace") if path and Path(path).exists() else ""
        parts.append(f"----- {name} ({state}) -----\n{text[-tail_chars:]}")
    return "\n".join(parts)


def exit_code(procs, proc: subprocess.Popen, timeout: float) -> int:
    """``proc``'s exit code, waiting up to ``timeout`` s. Should it still run then, every
    tracked process still running that prints its stacks on SIGUSR1 (marked ``dumps_on_usr1``:
    the pcac_ros nodes, ``pcac-ros`` and the tests' stand-ins, with faulthandler; for any other
    process SIGUSR1 is fatal) is asked for them, and the test fails with every log."""
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        for p in procs:
            if p.poll() is None and getattr(p, "dumps_on_usr1", False):
                p.send_signal(signal.SIGUSR1)
        time.sleep(1.0)
        pytest.fail(f"{' '.join(str(a) for a in proc.args[:3])} still running after "
                    f"{timeout:g} s\n{logs(procs)}")
