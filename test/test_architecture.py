"""The package's layering: core imports only core, offline never rclpy, no import cycle.

Two independent checks: a static one over the source (every ``import`` statement, also those
inside functions, resolved to pcac_ros modules) and a dynamic one (importing a wing in a fresh
interpreter and looking at ``sys.modules``).
"""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "pcac_ros"
#: third-party packages the numerical core may use
CORE_THIRD_PARTY = {"numpy", "scipy", "yaml", "osqp", "daqp", "numba"}
#: which pcac_ros parts each part may import (besides itself); cli is the top
ALLOWED = {
    "core": set(),
    "base": {"core"},
    "diagnostics": set(),
    "offline": {"core", "base", "diagnostics"},
    "graph": {"core", "base", "diagnostics", "offline"},
    "cli": {"core", "base", "diagnostics", "offline", "graph"},
}


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in PKG.rglob("*.py")}


def imports_of(name: str) -> set[str]:
    """Every module named by an import statement of ``name``: pcac_ros modules resolved (a
    ``from X import Y`` names ``X.Y`` when that is a module), others by their top package."""
    path = MODULES[name]
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for alias in node.names:
                candidate = f"{target}.{alias.name}"
                out.add(candidate if candidate in MODULES else target)
    return out


GRAPH = {name: {m for m in imports_of(name) if m in MODULES and m != name} for name in MODULES}


def part(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else "package"


def test_every_module_parses_and_is_known():
    assert "pcac_ros.core.scenario" in MODULES and "pcac_ros.graph.launcher" in MODULES
    assert len(MODULES) > 30


def test_core_imports_only_core_and_numerics():
    bad = []
    for name in MODULES:
        if part(name) != "core":
            continue
        for target in imports_of(name):
            top = target.split(".")[0]
            if target.startswith("pcac_ros."):
                if part(target) != "core":
                    bad.append(f"{name} -> {target}")
            elif top == "rclpy" or (top not in sys.stdlib_module_names
                                    and top not in CORE_THIRD_PARTY):
                bad.append(f"{name} -> {target}")
    assert not bad, "core imports outside core:\n" + "\n".join(bad)


def test_no_upward_import():
    bad = []
    for name, targets in GRAPH.items():
        src = part(name)
        if src == "package":
            continue
        for target in targets:
            dst = part(target)
            if dst != src and dst != "package" and dst not in ALLOWED[src]:
                bad.append(f"{name} -> {target}")
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_offline_never_imports_rclpy_statically():
    bad = [f"{name} -> {t}" for name in MODULES if part(name) == "offline"
           for t in imports_of(name) if t.split(".")[0] in ("rclpy", "rcl_interfaces",
                                                             "std_msgs", "rosgraph_msgs")]
    assert not bad, "\n".join(bad)


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of the directed graph as a list of nodes, or None (iterative DFS)."""
    state = dict.fromkeys(graph, 0)          # 0 new, 1 on the stack, 2 done
    for start in graph:
        if state[start]:
            continue
        stack = [(start, iter(sorted(graph[start])))]
        path = [start]
        state[start] = 1
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                state[node] = 2
                stack.pop()
                path.pop()
            elif state[nxt] == 1:
                return path[path.index(nxt):] + [nxt]
            elif state[nxt] == 0:
                state[nxt] = 1
                stack.append((nxt, iter(sorted(graph[nxt]))))
                path.append(nxt)
    return None


def test_cycle_finder_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_import_graph_has_no_cycle():
    cycle = find_cycle(GRAPH)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


@pytest.mark.parametrize("wing, forbidden", [
    ("core", ("rclpy", "pcac_ros.graph", "pcac_ros.offline", "pcac_ros.cli", "pcac_ros.base")),
    ("offline", ("rclpy", "pcac_ros.graph", "pcac_ros.cli")),
])
def test_importing_a_wing_loads_nothing_forbidden(wing, forbidden):
    """Import every module of the wing in a fresh interpreter and look at what got loaded."""
    names = sorted(n for n in MODULES if part(n) == wing)
    code = ("import importlib, sys\n"
            f"for n in {names!r}: importlib.import_module(n)\n"
            f"bad = sorted(m for m in sys.modules if m.startswith({forbidden!r}))\n"
            "print('\\n'.join(bad))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"importing {wing} loaded: {r.stdout}"


# --- the registry is the only list of nodes -------------------------------------------------
ROOT = PKG.parent
SCRIPTS = ROOT / "scripts"


def registry_nodes() -> dict[str, str]:
    from pcac_ros.core.registry import NODE_EXECUTABLES
    return dict(NODE_EXECUTABLES)


def bash_function(name: str) -> str:
    """The text of one function of scripts/bootstrap.sh (``name() {`` to its closing ``}``)."""
    import re
    text = (SCRIPTS / "bootstrap.sh").read_text()
    match = re.search(rf"^{name}\(\) \{{\n.*?^\}}\n", text, re.M | re.S)
    assert match, f"bootstrap.sh has no function {name}"
    return match.group(0)


def test_venv_ament_prefix_reads_the_registry_without_dependencies():
    # -I -S: no site-packages, so neither numpy nor pcac_ros is importable; the reader must
    # still list every node (the bootstrap calls it before the venv has anything)
    r = subprocess.run([sys.executable, "-I", "-S", str(SCRIPTS / "venv_ament_prefix.py"),
                        "--nodes"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    listed = dict(line.split(" ", 1) for line in r.stdout.splitlines())
    assert listed == registry_nodes()


def test_venv_ament_prefix_writes_one_launcher_per_registry_node(tmp_path):
    import runpy
    script = runpy.run_path(str(SCRIPTS / "venv_ament_prefix.py"))
    script["register"](tmp_path, "/opt/python-of-the-venv")
    lib = tmp_path / "lib" / "pcac_ros"
    assert sorted(p.name for p in lib.iterdir()) == sorted(registry_nodes())
    for node, module in registry_nodes().items():
        text = (lib / node).read_text()
        assert text.startswith("#!/opt/python-of-the-venv\n")
        assert f"from {module} import main\n" in text
    assert (tmp_path / "share" / "ament_index" / "resource_index" / "packages"
            / "pcac_ros").exists()


def test_bootstrap_node_list_is_the_registry():
    assert "NODES=(" not in (SCRIPTS / "bootstrap.sh").read_text()
    code = (f"PY={sys.executable!s}; ROOT={ROOT!s}\n" + bash_function("registry_nodes")
            + "registry_nodes\n")
    r = subprocess.run(["bash", "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert dict(line.split(" ", 1) for line in r.stdout.splitlines()) == registry_nodes()


def test_bootstrap_stamp_changes_with_the_registry_and_the_node_modules(tmp_path):
    # a copy of what the stamp reads; a new node in the registry (or a node module renamed)
    # must change the stamp, so the next bootstrap installs it without --force
    import shutil
    for rel in ("requirements.txt", "requirements/ros-jazzy.txt", "constraints/jazzy.txt",
                "setup.py", "setup.cfg", "package.xml", "scripts/bootstrap.sh",
                "scripts/venv_ament_prefix.py", "scripts/pcac-ros", "pcac_ros/core/registry.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, tmp_path / rel)
    for module in registry_nodes().values():
        path = tmp_path / (module.replace(".", "/") + ".py")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("")
    code = (f"set -euo pipefail; cd {tmp_path!s}; ROOT={tmp_path!s}; PY={sys.executable!s}; "
            "DISTRO=jazzy; REQ_ROS=requirements/ros-jazzy.txt; "
            "CONSTRAINTS=constraints/jazzy.txt\n"
            + bash_function("registry_nodes") + bash_function("stamp_key") + "stamp_key\n")

    def stamp() -> str:
        r = subprocess.run(["bash", "-c", code], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()

    first = stamp()
    assert stamp() == first
    registry = tmp_path / "pcac_ros/core/registry.py"
    original = registry.read_text()
    registry.write_text(original.replace(
        '"disturbance": "pcac_ros.graph.nodes.disturbance",',
        '"disturbance": "pcac_ros.graph.nodes.disturbance",\n    "monitor": '
        '"pcac_ros.graph.nodes.monitor",'))
    assert "monitor" in registry.read_text()
    with_new_node = stamp()
    assert with_new_node != first
    (tmp_path / "pcac_ros/graph/nodes/monitor.py").write_text("")
    assert stamp() != with_new_node           # the new node's module file appeared
    registry.write_text(original)
    assert stamp() == first
    (tmp_path / "pcac_ros/graph/nodes/recorder.py").rename(
        tmp_path / "pcac_ros/graph/nodes/recorder_old.py")
    assert stamp() != first


def test_the_params_file_reader_needs_no_numerics():
    """The launch file reads its params file with core.scenario (the package's one reader) in
    the launch process, whose Python need not have numpy or SciPy: importing the schema and
    reading a file must not load them."""
    import subprocess
    import sys
    code = ("import sys\n"
            "from pcac_ros.core import scenario\n"
            "s = scenario.read_yaml_sections('config/pcac_ts0.25.yaml')\n"
            "assert s['/**']['controller'] == 'pcac'\n"
            "print(sorted(m for m in ('numpy', 'scipy') if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
