#!/usr/bin/env python3
"""Remove Fast DDS shared-memory files that no process uses (what ``fastdds shm clean`` does;
that tool is not in the ROS wheels).

A Fast DDS participant killed with SIGKILL leaves its segments, port files and port mutexes in
/dev/shm. The graph tests kill nodes on purpose, and on a machine that has run them for hours
thousands of such files pile up (1655 on 2026-12-25); docs/setup.md says what was seen with
them. Only files that no process maps or holds open are removed, so a running ROS 2 program,
ours or anybody's, keeps its own. Prints one line; exits 0 whatever it found.
"""
from __future__ import annotations

import os
from pathlib import Path

SHM = Path("/dev/shm")
PREFIXES = ("fastdds_", "fastrtps_", "sem.fastdds_", "sem.fastrtps_")


def in_use() -> tuple[set[str], int]:
    """Names under /dev/shm that some process maps or has open, and how many processes could not
    be read. Those are another user's (whose files in the sticky /dev/shm we cannot remove) or
    protected ones such as a container's init; a root user's ROS programs are all readable."""
    names: set[str] = set()
    unreadable = 0
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/maps") as maps:
                for line in maps:
                    if "/dev/shm/" in line:
                        names.add(line.split("/dev/shm/", 1)[1].split()[0])
            fds = os.listdir(f"/proc/{pid}/fd")
        except (FileNotFoundError, ProcessLookupError):
            continue                    # the process ended meanwhile
        except OSError:
            unreadable += 1
            continue
        for fd in fds:
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue                # that descriptor was closed meanwhile
            if target.startswith("/dev/shm/"):
                names.add(target[len("/dev/shm/"):])
    return names, unreadable


def main() -> int:
    if not SHM.is_dir():
        return 0
    candidates = [p for p in SHM.iterdir() if p.name.startswith(PREFIXES)]
    if not candidates:
        return 0
    used, unreadable = in_use()
    # a port's named mutex is opened only while the port is locked, so it is kept with its port
    used |= {f"sem.{name}_mutex" for name in used}
    removed = 0
    for path in candidates:
        if path.name not in used:
            try:
                path.unlink()
                removed += 1
            except OSError:
                pass
    print(f"fastdds_shm_clean: removed {removed} unused Fast DDS shared-memory files of "
          f"{len(candidates)} in {SHM} ({unreadable} processes not readable, skipped)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
