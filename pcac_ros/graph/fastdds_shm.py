"""Fast DDS shared-memory files in ``/dev/shm``: which ones no process uses, and removing them.

Pure standard library (never imports rclpy): :mod:`pcac_ros.graph.ros_env` loads this file by
path, also when it runs as a plain script.

A Fast DDS participant killed with SIGKILL leaves its files behind: its segment
(``fastdds_<segment id>``, ``fastrtps_...`` on Fast DDS 2) and its lock (``..._el``), the ports
it listened on (``fastdds_port<N>``) with their locks (``..._el``, ``..._sl``) and named mutexes
(``sem.fastdds_port<N>_mutex``), and data-sharing segments (``fast_datasharing_...``). A port's
number is an RTPS port of one domain (``7400 + 250 * domain + offset``), so the next graph in
that domain opens the ports a killed graph left. Fast DDS tells a dead port by its unlocked
``_el`` file and resets it; reports of nodes that stop receiving after a peer's SIGKILL
(eProsima/Fast-DDS issues 2057, 5469) show that this does not always suffice. So a tool that
starts a whole graph removes the unused port files of its domain when it takes that domain
(:func:`remove_unused`, called by ``ros_env``), and the graph creates fresh ports;
``scripts/fastdds_shm_clean.py`` removes every unused Fast DDS file, as ``fastdds shm clean``
does (that tool is not in the ROS wheels). docs/setup.md says what was seen with such files.

"Unused" means that no process maps the file or holds it open, read from ``/proc``. Every
process this user may inspect counts (all of them for root); one that cannot be read (another
user's, a non-dumpable one, another PID namespace sharing ``/dev/shm``) is counted and skipped,
so its files are not protected. A port's locks and named mutex are kept with the port: Fast DDS
opens the mutex only while it locks the port, and an ``_el`` file is how it tells a dead port.
A file a process opens after its ``/proc`` entry was read is not seen either: in a domain that
``ros_env`` holds locked no other pcac_ros graph starts, which is what the clean-up relies on.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

SHM_DIR = Path("/dev/shm")
#: file name prefixes of Fast DDS 3 (Kilted) and Fast DDS 2 (Jazzy), data sharing included
PREFIXES = ("fastdds_", "fastrtps_", "sem.fastdds_", "sem.fastrtps_", "fast_datasharing_",
            "sem.fast_datasharing_")
#: RTPS well-known ports (DDSI-RTPS 2.x, 9.6.1.1): PB + DG * domain + offset; the offset of
#: the k-th participant of a host is 10 + 2 k or 11 + 2 k, below DG while k < 120
PORT_BASE, DOMAIN_GAIN = 7400, 250
_PORT_FILE = re.compile(r"^(?:sem\.)?(?:fastdds|fastrtps)_port(\d+)(?:_el|_sl|_mutex)?$")


def in_use(proc: Path = Path("/proc"), shm_dir: Path = SHM_DIR) -> tuple[set[str], int]:
    """Names under ``shm_dir`` that some process maps or has open, and how many processes could
    not be read (another user's, a non-dumpable one, or a protected one such as a container's
    init)."""
    prefix = f"{shm_dir}/"
    names: set[str] = set()
    unreadable = 0
    for pid in filter(str.isdigit, os.listdir(proc)):
        try:
            with open(proc / pid / "maps", errors="surrogateescape") as maps:
                for line in maps:
                    if prefix in line:
                        names.add(line.split(prefix, 1)[1].split()[0])
            fds = os.listdir(proc / pid / "fd")
        except (FileNotFoundError, ProcessLookupError):
            continue                    # the process ended meanwhile
        except OSError:
            unreadable += 1
            continue
        for fd in fds:
            try:
                target = os.readlink(proc / pid / "fd" / fd)
            except OSError:
                continue                # that descriptor was closed meanwhile
            if target.startswith(prefix):
                names.add(target[len(prefix):])
    return names, unreadable


def port_number(name: str) -> int | None:
    """The port of a Fast DDS port file, its lock or its mutex; None for other files."""
    m = _PORT_FILE.match(name)
    return int(m.group(1)) if m else None


def domain_of_port(port: int) -> int:
    """The domain whose RTPS ports include ``port``."""
    return (port - PORT_BASE) // DOMAIN_GAIN


def remove_unused(domain_id: int | None = None, shm_dir: Path = SHM_DIR,
                  proc: Path = Path("/proc")) -> tuple[int, int, int]:
    """Remove the Fast DDS files in ``shm_dir`` that no process uses.

    Parameters
    ----------
    domain_id : int | None
        Only the port files (ports, their locks and mutexes) of this domain's ports; None:
        every Fast DDS file.

    Returns
    -------
    tuple[int, int, int]
        Files removed, candidates, processes that could not be read.

    The candidates are listed before ``/proc`` is read: a file created later is no candidate,
    and one created earlier is held by its creator from ``shm_open`` on.
    """
    if not shm_dir.is_dir():
        return 0, 0, 0
    candidates = [p for p in shm_dir.iterdir() if p.name.startswith(PREFIXES)]
    if domain_id is not None:
        candidates = [p for p in candidates if (n := port_number(p.name)) is not None
                      and domain_of_port(n) == domain_id]
    if not candidates:
        return 0, 0, 0
    used, unreadable = in_use(proc, shm_dir)
    used |= {f"{name}{suffix}" for name in used for suffix in ("_el", "_sl")}
    used |= {f"sem.{name}_mutex" for name in used}
    removed = 0
    for path in candidates:
        if path.name not in used:
            try:
                path.unlink()
                removed += 1
            except OSError:
                pass                    # another user's file in the sticky /dev/shm
    return removed, len(candidates), unreadable
