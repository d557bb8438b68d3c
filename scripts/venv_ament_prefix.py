"""Register the venv as an ament prefix of pcac_ros (called by scripts/bootstrap.sh).

An editable pip install gives ``import pcac_ros`` and ``.venv/bin/pcac-ros`` but no data files and
no ``lib/pcac_ros``. This adds what an ament_python install puts in its prefix, so that
``ament_index_python`` lists pcac_ros under ``.venv`` and ``<.venv>/lib/pcac_ros/<node>`` exists:

  share/ament_index/resource_index/packages/pcac_ros   (index entry)
  share/pcac_ros/{package.xml,launch,config}            (symlinks into the checkout)
  lib/pcac_ros/<node>                                   (launchers, shebang = this interpreter)

The nodes and their modules are ``NODE_EXECUTABLES`` of ``pcac_ros/core/registry.py`` (the one
list; it imports only the standard library, so it is read here before any dependency exists).

Idempotent. Run with the venv's python: ``.venv/bin/python scripts/venv_ament_prefix.py``.
``--nodes`` (any python3): print ``<executable> <module>`` per node and exit (the bootstrap's
node list and stamp).
"""
from __future__ import annotations

import os
import runpy
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REGISTRY = ROOT / "pcac_ros" / "core" / "registry.py"


def node_executables() -> dict[str, str]:
    """``executable -> module`` of every node, from the registry."""
    return dict(runpy.run_path(str(REGISTRY))["NODE_EXECUTABLES"])


def link(target: Path, name: Path) -> None:
    if name.is_symlink() or name.exists():
        if name.is_symlink() and Path(os.readlink(name)) == target:
            return
        name.unlink()
    name.symlink_to(target)


def register(prefix: Path, python: str) -> None:
    """Write the index entry, the share links and one launcher per node into ``prefix``."""
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True, exist_ok=True)
    (index / "pcac_ros").write_text("")
    share = prefix / "share" / "pcac_ros"
    share.mkdir(parents=True, exist_ok=True)
    for name in ("package.xml", "launch", "config"):
        link(ROOT / name, share / name)
    lib = prefix / "lib" / "pcac_ros"
    lib.mkdir(parents=True, exist_ok=True)
    for node, module in node_executables().items():
        path = lib / node
        path.write_text(f"#!{python}\n"
                        f"# ros2-run executable of pcac_ros {node} (scripts/venv_ament_prefix.py)\n"
                        f"import sys\nfrom {module} import main\nsys.exit(main())\n")
        path.chmod(0o755)


def main(argv: list[str]) -> int:
    if argv[1:] == ["--nodes"]:
        for node, module in node_executables().items():
            print(node, module)
        return 0
    if Path(sys.prefix) == Path(sys.base_prefix):
        print("venv_ament_prefix.py: run it with the venv's python", file=sys.stderr)
        return 1
    register(Path(sys.prefix), sys.executable)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
