"""Fixtures and helpers shared by the test modules that start processes."""
import importlib.metadata
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from pcac_ros.base import limit_blas_threads

# one BLAS thread, as in every pcac_ros process (CLI, nodes, workers), before numpy loads: the
# tests compare this process's numbers with theirs bit for bit (a 1-ulp difference in
# test_fig3_csv_matches_recomputed, CI on 5a23cbc)
limit_blas_threads()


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


#: test module -> the group it belongs to (``./scripts/run_tests.sh -m core`` runs one group):
#: ``core`` the numerics (no ROS, no processes), ``offline`` bags, scoring, replay, figures and
#: the command line, ``graph`` ROS 2 graphs of separate processes
GROUPS = {
    "test_architecture": "core", "test_plant": "core", "test_lqg": "core", "test_rls": "core",
    "test_pcac": "core", "test_realization_qp": "core", "test_scenario": "core",
    "test_plants": "core", "test_qp_lsq": "core", "test_record": "core",
    "test_controllers": "core",
    "test_bag": "offline", "test_scoring": "offline", "test_reproduce": "offline",
    "test_cli": "offline", "test_identification": "offline", "test_rosbag2": "offline",
    "test_incomplete": "offline", "test_ros_env": "offline",
    "test_graph": "graph", "test_graph_plant": "graph", "test_graph_nodes": "graph",
    "test_faults": "graph", "test_ros_tools": "graph", "test_hand_recipe": "graph",
}
#: groups that take minutes rather than seconds
SLOW_GROUPS = ("graph",)
#: modules that drive the real ``ros2`` CLI and ``ros2 launch`` (../shared/tools), marked
#: ``ros_tools``: CI runs them on Jazzy only (Kilted has no ``ros2 launch`` and its support ends
#: 2026-12-31; the CLI drives the same pcac_ros code on both)
ROS_TOOLS_MODULES = ("test_ros_tools", "test_hand_recipe")


def ros_distro() -> str | None:
    """The ROS 2 distro of the installed rclpy (the ``ros-<distro>-rclpy`` wheel of
    ``scripts/bootstrap.sh``), else ``$ROS_DISTRO`` (a ROS install), else None."""
    for distro in ("jazzy", "kilted"):
        try:
            importlib.metadata.version(f"ros-{distro}-rclpy")
            return distro
        except importlib.metadata.PackageNotFoundError:
            pass
    return os.environ.get("ROS_DISTRO") or None


#: test (file::name) -> (distro, reason): fails on that distro for a known difference of its
#: rclpy / Fast DDS / message packages from kilted's, to be fixed in pcac_ros (graph, offline) or
#: the test. Marked xfail(strict): the test still runs, and once the fix lands it XPASSes, which
#: fails the run until its entry here is removed.
DISTRO_KNOWN_FAILURES: dict[str, tuple[str, str]] = {}


def _own_domain_per_xdist_worker() -> None:
    """With ``-n N`` (pytest-xdist) each worker takes a private domain of its own: the one
    ``run_tests.sh`` picked is held by the controller, and two workers' graphs must not meet.
    A domain the user exported stays theirs."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    from pcac_ros.graph import ros_env
    picked = dict(ros_env._policy_marks(os.environ)).get("ROS_DOMAIN_ID")   # noqa: SLF001
    if picked is None or picked != os.environ.get("ROS_DOMAIN_ID"):
        return
    del os.environ["ROS_DOMAIN_ID"]
    ros_env.apply(private_domain=True)


def pytest_configure(config):
    _own_domain_per_xdist_worker()
    for name, text in (("core", "numerical core: ROS-free, fast"),
                       ("offline", "bags, scoring, replay, figures, command line"),
                       ("graph", "ROS 2 graphs of separate processes (slow)"),
                       ("slow", "takes minutes: the graph tests"),
                       ("ros", "starts ROS 2 processes (nodes or the recorder)"),
                       ("ros_tools", "drives the real ros2 CLI / ros2 launch (../shared/tools)")):
        config.addinivalue_line("markers", f"{name}: {text}")


def pytest_collection_modifyitems(config, items):
    distro = ros_distro()
    for item in items:
        known = DISTRO_KNOWN_FAILURES.get(item.nodeid.rsplit("/", 1)[-1])
        if known is not None and known[0] == distro:
            item.add_marker(pytest.mark.xfail(strict=True, reason=f"ROS 2 {distro}: {known[1]}"))
        module = item.module.__name__.rsplit(".", 1)[-1]
        group = GROUPS.get(module)
        if group is None:       # every test module belongs to a group, or -m core misses it
            raise pytest.UsageError(f"test module {module} is in no group of test/conftest.py "
                                    "GROUPS")
        item.add_marker(getattr(pytest.mark, group))
        if group in SLOW_GROUPS:
            item.add_marker(pytest.mark.slow)
        if module in ROS_TOOLS_MODULES:
            item.add_marker(pytest.mark.ros_tools)
        if group == "graph" or "recorder" in item.name or "real_ros" in item.name:
            item.add_marker(pytest.mark.ros)
