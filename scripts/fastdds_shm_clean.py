#!/usr/bin/env python3
"""Remove every Fast DDS shared-memory file in /dev/shm that no process uses (what ``fastdds shm
clean`` does; that tool is not in the ROS wheels): :func:`pcac_ros.graph.fastdds_shm.remove_unused`.

``scripts/run_tests.sh`` runs it before pytest: the graph tests kill nodes on purpose, and on a
machine that has run them for hours thousands of such files pile up (docs/setup.md). Prints one
line when it found any; exits 0 whatever it found.
"""
from __future__ import annotations

from pcac_ros.graph.fastdds_shm import SHM_DIR, remove_unused


def main() -> int:
    removed, candidates, unreadable = remove_unused()
    if candidates:
        print(f"fastdds_shm_clean: removed {removed} unused Fast DDS shared-memory files of "
              f"{candidates} in {SHM_DIR} ({unreadable} processes not readable, skipped)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
