"""Fixtures shared by the test modules that start processes."""
import subprocess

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
