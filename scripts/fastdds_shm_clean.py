#!/usr/bin/env python3
"""Remove every Fast DDS shared-memory file in /dev/shm that no process uses (what ``fastdds shm
clean`` does; that tool is not in the ROS wheels): :func:`pcac_ros.graph.fastdds_shm.remove_unused`.

``scripts/run_tests.sh`` runs it before pytest: the graph tests kill nodes on purpose, and on a
machine that has run them for hours thousands of such files pile up (docs/setup.md). Prints one
line when it found any; exits 0 whatever it found.
"""
from __future__ import annotations

import runpy
from pathlib import Path

# by path: the bootstrap may not have installed the package yet, and this needs none of it
MODULE = Path(__file__).resolve().parents[1] / "pcac_ros" / "graph" / "fastdds_shm.py"
shm = runpy.run_path(str(MODULE))


def main() -> int:
    removed, candidates, unreadable = shm["remove_unused"]()
    if candidates:
        print(f"fastdds_shm_clean: removed {removed} unused Fast DDS shared-memory files of "
              f"{candidates} in {shm['SHM_DIR']} ({unreadable} processes not readable, skipped)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
