"""Register the venv as an ament prefix of pcac_ros (called by scripts/bootstrap.sh).

An editable pip install gives ``import pcac_ros`` and ``.venv/bin/pcac-ros`` but no data files and
no ``lib/pcac_ros``. This adds what an ament_python install puts in its prefix, so that
``ament_index_python`` lists pcac_ros under ``.venv`` and ``<.venv>/lib/pcac_ros/<node>`` exists:

  share/ament_index/resource_index/packages/pcac_ros   (index entry)
  share/pcac_ros/{package.xml,launch,config}            (symlinks into the checkout)
  lib/pcac_ros/<node>                                   (launchers, shebang = this interpreter)

Idempotent. Run with the venv's python: ``.venv/bin/python scripts/venv_ament_prefix.py``.
"""
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PREFIX = Path(sys.prefix)
NODES = ("plant_sim", "disturbance", "lqg_controller", "pcac_controller", "recorder")


def link(target: Path, name: Path) -> None:
    if name.is_symlink() or name.exists():
        if name.is_symlink() and Path(os.readlink(name)) == target:
            return
        name.unlink()
    name.symlink_to(target)


def main() -> int:
    if PREFIX == Path(sys.base_prefix):
        print("venv_ament_prefix.py: run it with the venv's python", file=sys.stderr)
        return 1
    index = PREFIX / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True, exist_ok=True)
    (index / "pcac_ros").write_text("")
    share = PREFIX / "share" / "pcac_ros"
    share.mkdir(parents=True, exist_ok=True)
    for name in ("package.xml", "launch", "config"):
        link(ROOT / name, share / name)
    lib = PREFIX / "lib" / "pcac_ros"
    lib.mkdir(parents=True, exist_ok=True)
    for node in NODES:
        path = lib / node
        path.write_text(f"#!{sys.executable}\n"
                        f"# ros2-run executable of pcac_ros {node} (scripts/venv_ament_prefix.py)\n"
                        f"import sys\nfrom pcac_ros.graph.nodes.{node} import main\nsys.exit(main())\n")
        path.chmod(0o755)
    return 0


if __name__ == "__main__":
    sys.exit(main())
