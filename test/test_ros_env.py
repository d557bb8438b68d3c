"""The domain policy of the tools that start a whole graph (:mod:`pcac_ros.graph.ros_env`) and
the Fast DDS shared-memory clean-up it relies on (:mod:`pcac_ros.graph.fastdds_shm`). No ROS:
lock files in a temporary directory, shared-memory files in a temporary stand-in for
``/dev/shm`` (held open by this process where a test needs a file in use)."""
from __future__ import annotations

import os
import time

from pcac_ros.graph import fastdds_shm, ros_env

#: domain ids whose RTPS ports lie above 65535 (7400 + 250 * 240): no Fast DDS file on this
#: machine can belong to them, so taking them removes nothing from the real /dev/shm
UNPORTED_IDS = range(240, 245)


def test_a_graph_takes_the_least_recently_taken_free_domain(tmp_path, monkeypatch):
    """Taken and released one after the other, every id comes once before any comes again,
    oldest first; a held id is skipped. (A pseudo-random pick took one id twice in five tries
    with probability 0.96.)"""
    monkeypatch.setenv("PCAC_ROS_LOCK_DIR", str(tmp_path))
    order = []
    for _ in range(len(UNPORTED_IDS)):
        domain, fd = ros_env.lock_free_domain(UNPORTED_IDS)
        order.append(domain)
        os.close(fd)            # as at a kill: the file keeps the time of the take
        time.sleep(0.01)        # distinct mtimes (tmpfs, ext4, xfs, btrfs: nanoseconds)
    assert sorted(order) == list(UNPORTED_IDS)
    again, fd = ros_env.lock_free_domain(UNPORTED_IDS)
    assert again == order[0]    # the least recently taken
    held = [fd]
    try:
        for expected in order[1:]:
            domain, fd = ros_env.lock_free_domain(UNPORTED_IDS)
            held.append(fd)
            assert domain == expected
        assert ros_env.lock_free_domain(UNPORTED_IDS) is None   # every id held
    finally:
        for fd in held:
            os.close(fd)


def _port(domain: int, offset: int) -> int:
    return 7400 + 250 * domain + offset


def test_clean_up_of_a_domain_removes_only_its_unused_port_files(tmp_path):
    shm = tmp_path / "shm"
    shm.mkdir()
    meta, user, live = _port(3, 0), _port(3, 11), _port(3, 13)
    names = {
        "dead": [f"fastdds_port{user}", f"fastdds_port{user}_el", f"sem.fastdds_port{user}_mutex",
                 f"fastrtps_port{meta}", f"sem.fastrtps_port{meta}_mutex"],
        "live": [f"fastdds_port{live}", f"sem.fastdds_port{live}_mutex"],
        "other domain": [f"fastdds_port{_port(4, 11)}", f"fastdds_port{_port(2, 249)}"],
        "segment": ["fastdds_0123456789abcdef", "fastdds_0123456789abcdef_el"],
        "not Fast DDS": ["lttng-ust-wait-6", f"myapp_port{user}"],
    }
    for group in names.values():
        for name in group:
            (shm / name).write_bytes(b"\0" * 64)
    held = os.open(shm / f"fastdds_port{live}", os.O_RDWR)   # a live participant's port
    try:
        removed, candidates, _ = fastdds_shm.remove_unused(3, shm_dir=shm)
        assert (removed, candidates) == (5, 7)
        left = {p.name for p in shm.iterdir()}
        assert left == {n for k, group in names.items() if k != "dead" for n in group}

        removed, candidates, _ = fastdds_shm.remove_unused(shm_dir=shm)   # every domain
        left = {p.name for p in shm.iterdir()}
        assert left == set(names["live"]) | set(names["not Fast DDS"]), left
        assert (removed, candidates) == (4, 6)
    finally:
        os.close(held)


def test_port_numbers_map_to_their_domain():
    """RTPS well-known ports: PB + DG * domain + offset, offset in 0..249 (DG = 250)."""
    for domain in (0, 1, 101, 232):
        for offset in (0, 1, 10, 11, 248, 249):
            port = _port(domain, offset)
            assert fastdds_shm.domain_of_port(port) == domain
            assert fastdds_shm.port_number(f"fastdds_port{port}") == port
            assert fastdds_shm.port_number(f"sem.fastrtps_port{port}_mutex") == port
    assert fastdds_shm.port_number("fastdds_0123456789abcdef") is None


def test_a_domain_held_long_counts_from_its_release(tmp_path, monkeypatch):
    """Taken first and released last (:func:`ros_env.unlock_domain`), a domain comes last: its
    file carries the release's time, not the take's (by the take's, it would come first)."""
    monkeypatch.setenv("PCAC_ROS_LOCK_DIR", str(tmp_path))
    long_held, long_fd = ros_env.lock_free_domain(UNPORTED_IDS)
    time.sleep(0.01)
    others = []
    for _ in range(len(UNPORTED_IDS) - 1):
        domain, fd = ros_env.lock_free_domain(UNPORTED_IDS)
        others.append(domain)
        ros_env.unlock_domain(fd)
        time.sleep(0.01)
    ros_env.unlock_domain(long_fd)
    order = []
    held = []
    try:
        for _ in range(len(UNPORTED_IDS)):
            domain, fd = ros_env.lock_free_domain(UNPORTED_IDS)
            order.append(domain)
            held.append(fd)
    finally:
        for fd in held:
            os.close(fd)
    assert order == others + [long_held]
