"""ROS 2 environment policy for every pcac_ros process (pure Python: never imports rclpy).

Each variable is set only where the user has not set it (an empty value counts as unset):

``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
    DDS discovery stays on this machine (no multicast to the LAN); every process, nodes too.
``ROS_DOMAIN_ID``
    A node started on its own (``ros2 run``, ``ros2 launch``, ``<prefix>/lib/pcac_ros/<node>``)
    keeps the environment as it is: the user's ``ROS_DOMAIN_ID``, else ROS's default (0), so
    nodes started in separate shells meet as ROS users expect (:func:`ros_environ`). Only the
    tools that start a whole graph (``pcac-ros run``/``demo``, ``scripts/run_main.sh``,
    ``scripts/run_tests.sh``, the tests) pick a private domain for it (:func:`graph_environ`):
    the least recently taken id in 1..101 that no other pcac_ros process holds (its unused
    Fast DDS port files removed, :func:`lock_free_domain`), one ``flock`` lock file per id
    (``/tmp/pcac_ros.ros_domain_id.<id>.lock``, directory overridable with
    ``PCAC_ROS_LOCK_DIR``), kept for the life of the picking process; the children inherit the
    *value*. ``PCAC_ROS_POLICY`` records what the policy set (so a node can say "set by you" or
    "picked by pcac_ros", :func:`describe`).
``RMW_IMPLEMENTATION=rmw_fastrtps_cpp``
    The RMW of the ROS wheels we install (and the ROS 2 default).
``FASTDDS_DEFAULT_PROFILES_FILE`` or ``FASTRTPS_DEFAULT_PROFILES_FILE``
    ``<package>/fastdds_profiles.xml`` through the first on Fast DDS 3 (Kilted),
    ``<package>/fastrtps_profiles.xml`` through the second on Fast DDS 2 (Jazzy), unless either
    is set: writers send heartbeats every 10 ms instead of 3 s, so a reliable KEEP_ALL writer
    learns of its readers' acknowledgements in time and does not block in ``publish`` for
    seconds once its 5000-sample history is full (the file says why). Other RMWs ignore it.
``AMENT_PREFIX_PATH``
    Extended with pcac_ros's ament prefix (the one with ``lib/pcac_ros/<node>``, e.g. the repo's
    ``install/pcac_ros`` built by ``scripts/bootstrap.sh``) when pcac_ros is not already resolvable
    there, and with ``sys.prefix`` when that is itself an ament prefix holding rclpy (the
    ros-kilted wheels register themselves in ``.venv/share/ament_index``).

Use :func:`apply` before importing rclpy, :func:`ros_environ` to build a child's environment, and
:func:`find_executable` for the ``ros2 run`` path of a node.

Command line (also works as ``python pcac_ros/graph/ros_env.py``, without importing the package)::

    python -m pcac_ros.graph.ros_env                print the graph policy as shell `export` lines
    python -m pcac_ros.graph.ros_env --check        verify <prefix>/lib/pcac_ros/<node>, every node
    python -m pcac_ros.graph.ros_env -- CMD [ARG..] exec CMD (a tool that starts a whole graph) with
                                              the graph policy applied (a private domain unless
                                              ROS_DOMAIN_ID is set); the domain-id lock is passed
                                              on to CMD and held for its lifetime
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import functools
import os
import random
import sys
import threading
import time
import warnings
from collections.abc import Iterable, Iterator, Mapping, MutableMapping
from pathlib import Path

PACKAGE = "pcac_ros"


def _node_executables() -> tuple[str, ...]:
    """The package's executables from the controller registry, read by path: this file also
    runs as a plain script, without the package on ``sys.path``."""
    import runpy
    registry = Path(__file__).resolve().parent.parent / "core" / "registry.py"
    return tuple(runpy.run_path(str(registry))["NODE_EXECUTABLES"])


NODE_EXECUTABLES = _node_executables()

DOMAIN_ID_MIN = 1
DOMAIN_ID_MAX = 101
DEFAULT_DISCOVERY_RANGE = "LOCALHOST"
DEFAULT_RMW = "rmw_fastrtps_cpp"
#: the Fast DDS XML profile of the package (heartbeat period of the writers)
FASTDDS_PROFILES_FILE = Path(__file__).resolve().with_name("fastdds_profiles.xml")
#: the same profile in Fast DDS 2.x's spelling (ROS 2 Jazzy), which reads only
#: FASTRTPS_DEFAULT_PROFILES_FILE and names the element ``heartbeatPeriod``
FASTRTPS_PROFILES_FILE = Path(__file__).resolve().with_name("fastrtps_profiles.xml")


def fastdds_major() -> int:
    """Major version of the installed Fast DDS (3: Kilted's ``ros-fastdds``; 2: Jazzy's
    ``ros-fastrtps``), from the package metadata, without importing rclpy; 3 when unknown
    (a ROS install without these wheels: ROS_DISTRO decides)."""
    import importlib.metadata
    for dist, major in (("ros-fastdds", 3), ("ros-fastrtps", 2)):
        try:
            importlib.metadata.version(dist)
            return major
        except importlib.metadata.PackageNotFoundError:
            pass
    return 2 if os.environ.get("ROS_DISTRO", "") in ("humble", "iron", "jazzy") else 3


def fastdds_profile() -> tuple[str, Path]:
    """The environment variable and the profile file the installed Fast DDS reads."""
    if fastdds_major() >= 3:
        return "FASTDDS_DEFAULT_PROFILES_FILE", FASTDDS_PROFILES_FILE
    return "FASTRTPS_DEFAULT_PROFILES_FILE", FASTRTPS_PROFILES_FILE

_MARKER = Path("share", "ament_index", "resource_index", "packages", PACKAGE)
#: what the policy chose itself (``KEY=value;...``), so a node can tell it from the user's choice
POLICY_MARKER = "PCAC_ROS_POLICY"
_LOCK_NAME = "pcac_ros.ros_domain_id.{}.lock"

_lock_mutex = threading.Lock()
_held_domain: tuple[int, int] | None = None  # (domain id, locked fd), kept for process lifetime


class ExecutableNotFoundError(FileNotFoundError):
    """A pcac_ros node executable is not in any ament prefix."""


# --------------------------------------------------------------------------- domain id


def _is_set(environ: Mapping[str, str], key: str) -> bool:
    return bool(environ.get(key, ""))


def lock_dir() -> str:
    """Directory of the per-domain-id lock files (fixed, so that all our processes agree)."""
    return os.environ.get("PCAC_ROS_LOCK_DIR") or "/tmp"


def _try_lock(domain_id: int) -> int | None:
    path = os.path.join(lock_dir(), _LOCK_NAME.format(domain_id))
    fd = None
    # without O_CREAT first: /tmp's protected_regular refuses O_CREAT on another user's file
    for flags in (os.O_RDWR, os.O_RDWR | os.O_CREAT, os.O_RDONLY):
        try:
            fd = os.open(path, flags | os.O_CLOEXEC, 0o666)
            break
        except OSError:
            continue
    if fd is None:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    with contextlib.suppress(OSError):  # every user's takes must move its time (the umask)
        os.fchmod(fd, 0o666)
    with contextlib.suppress(OSError):  # who holds it (informational); the time of the take
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def unlock_domain(fd: int) -> None:
    """Release a lock of :func:`lock_free_domain`, stamping its file with the time of the
    release: a domain held for a long time counts as just used."""
    with contextlib.suppress(OSError):
        os.utime(fd)
    with contextlib.suppress(OSError):
        os.close(fd)


def _last_taken(domain_id: int) -> float:
    """When ``domain_id`` was last taken (its lock file's mtime: :func:`_try_lock` writes the
    taker's pid), -inf if never."""
    try:
        return os.stat(os.path.join(lock_dir(), _LOCK_NAME.format(domain_id))).st_mtime
    except OSError:
        return float("-inf")


def lock_free_domain(ids: Iterable[int] | None = None) -> tuple[int, int] | None:
    """Lock a domain id that no other pcac_ros process holds: (id, locked fd), or None if all are
    held. ``ids``: the candidates (default 1..101).

    The least recently used id comes first (its lock file's time: that of its last take, or of
    its last release by :func:`unlock_domain`; ties in a pseudo-random order), so a domain comes
    again only after the others: a graph does not meet what the last graph of the domain may
    have left there (a node still ending, a killed node's participant and ports). The Fast DDS
    port files of the domain that no process uses are then removed (:mod:`.fastdds_shm`), so the
    graph creates fresh ports. A process that ends without :func:`unlock_domain` (a kill) leaves
    the time of its take.
    """
    ids = list(range(DOMAIN_ID_MIN, DOMAIN_ID_MAX + 1) if ids is None else ids)
    random.Random(os.getpid() ^ time.time_ns()).shuffle(ids)
    for domain_id in sorted(ids, key=_last_taken):
        fd = _try_lock(domain_id)
        if fd is not None:
            try:
                _fastdds_shm()["remove_unused"](domain_id)
            except Exception as exc:  # noqa: BLE001 - best effort: the domain is still ours
                warnings.warn(f"pcac_ros.graph.ros_env: Fast DDS files of domain {domain_id} "
                              f"not cleaned: {exc!r}", RuntimeWarning, stacklevel=2)
            return domain_id, fd
    return None


@functools.cache
def _fastdds_shm() -> dict[str, object]:
    """:mod:`.fastdds_shm`'s namespace, read by path (this file also runs as a plain script)."""
    import runpy
    return runpy.run_path(str(Path(__file__).resolve().with_name("fastdds_shm.py")))


def acquire_domain_id() -> int:
    """Return this process's ROS domain id, locking a free one in 1..101 on first use
    (:func:`lock_free_domain`: the least recently taken).

    The id is kept until :func:`release_domain_id` or process exit. If every id is held (more
    than 101 concurrent runs), a random id is returned without a lock and a warning is issued.
    """
    global _held_domain
    with _lock_mutex:
        if _held_domain is not None:
            return _held_domain[0]
        taken = lock_free_domain()
        if taken is not None:
            _held_domain = taken
            atexit.register(release_domain_id)     # the release time orders the next takes
            return taken[0]
        domain_id = random.Random(os.getpid() ^ time.time_ns()).randint(DOMAIN_ID_MIN,
                                                                         DOMAIN_ID_MAX)
        warnings.warn(
            f"pcac_ros.graph.ros_env: all ROS domain ids {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX} are "
            f"locked in {lock_dir()}; using {domain_id} unlocked",
            RuntimeWarning,
            stacklevel=2,
        )
        return domain_id


def release_domain_id() -> None:
    """Release this process's domain-id lock (the next :func:`acquire_domain_id` picks anew)."""
    global _held_domain
    with _lock_mutex:
        if _held_domain is not None:
            unlock_domain(_held_domain[1])
            _held_domain = None


# --------------------------------------------------------------------------- ament prefix


def _split(path_list: str | None) -> list[str]:
    return [p for p in (path_list or "").split(os.pathsep) if p]


def registers_package(prefix: os.PathLike[str] | str) -> bool:
    """True if ``prefix`` is an ament prefix that registers pcac_ros (the ament index marker)."""
    return (Path(prefix) / _MARKER).is_file()


def is_package_prefix(prefix: os.PathLike[str] | str) -> bool:
    """True if ``prefix`` registers pcac_ros *and* has the ``lib/pcac_ros`` executables dir."""
    return registers_package(prefix) and (Path(prefix) / "lib" / PACKAGE).is_dir()


def candidate_prefixes() -> list[str]:
    """pcac_ros ament prefixes found without AMENT_PREFIX_PATH, best first.

    * ``$PCAC_ROS_PREFIX`` if set;
    * the prefix this module is installed in (``<prefix>/lib/pythonX.Y/site-packages/pcac_ros``,
      a colcon install);
    * ``<repo>/install/pcac_ros`` (colcon default isolated layout) and ``<repo>/install``
      (``--merge-install``) next to this source tree (bootstrap / ``--symlink-install``);
    * ``sys.prefix`` (e.g. colcon ``--merge-install --install-base .venv``).

    Only prefixes with both the ament marker and ``lib/pcac_ros`` are returned.
    """
    found: list[Path] = []
    override = os.environ.get("PCAC_ROS_PREFIX")
    if override:
        found.append(Path(override))
    here = Path(__file__).absolute()
    for module_file in (here, here.resolve()):
        pkg_dir = module_file.parent
        if pkg_dir.parent.name in ("site-packages", "dist-packages") and len(pkg_dir.parents) > 3:
            found.append(pkg_dir.parents[3])
        root = pkg_dir.parent
        found += [root / "install" / PACKAGE, root / "install"]
    found.append(Path(sys.prefix))
    result: list[str] = []
    for prefix in found:
        p = str(prefix)
        if p not in result and is_package_prefix(p):
            result.append(p)
    return result


def resolve_prefix(ament_prefix_path: str | None) -> str | None:
    """First prefix on ``ament_prefix_path`` that registers pcac_ros (ament_index semantics)."""
    for prefix in _split(ament_prefix_path):
        if os.path.exists(prefix) and registers_package(prefix):
            return prefix
    return None


def extended_ament_prefix_path(environ: Mapping[str, str] | None = None) -> str:
    """AMENT_PREFIX_PATH of ``environ`` extended so that pcac_ros resolves to a complete prefix.

    If pcac_ros already resolves (first registering prefix) to a prefix with ``lib/pcac_ros``, the
    user's order is kept. Otherwise the first found candidate prefix is *prepended* (it must win
    over an incomplete registration). ``sys.prefix`` is appended when it is an ament prefix with
    rclpy (the ROS wheels' own index), like a sourced underlay.
    """
    environ = os.environ if environ is None else environ
    parts = _split(environ.get("AMENT_PREFIX_PATH"))
    current = resolve_prefix(os.pathsep.join(parts))
    if current is None or not is_package_prefix(current):
        candidates = candidate_prefixes()
        if candidates:  # absent, or listed but shadowed by an incomplete registration: move first
            parts = [candidates[0]] + [p for p in parts if p != candidates[0]]
    venv_prefix = sys.prefix
    if venv_prefix not in parts and (
        Path(venv_prefix) / "share" / "ament_index" / "resource_index" / "packages" / "rclpy"
    ).is_file():
        parts.append(venv_prefix)
    return os.pathsep.join(parts)


# --------------------------------------------------------------------------- environment


def ros_environ(environ: Mapping[str, str] | None = None, *,
                private_domain: bool = False) -> dict[str, str]:
    """Return a copy of ``environ`` (default ``os.environ``) with the pcac_ros ROS policy applied.

    Parameters
    ----------
    environ : Mapping[str, str], optional
        The environment to start from (default ``os.environ``).
    private_domain : bool
        False (a node on its own): ``ROS_DOMAIN_ID`` is left as it is (unset means ROS's
        default, 0). True (a tool that starts a whole graph, :func:`graph_environ`): unless set,
        a free, locked id (:func:`acquire_domain_id`).

    Returns
    -------
    dict[str, str]
        ``environ`` with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``,
        ``RMW_IMPLEMENTATION=rmw_fastrtps_cpp`` and ``FASTDDS_DEFAULT_PROFILES_FILE`` (the
        package's profile) unless already set, ``AMENT_PREFIX_PATH`` extended
        (:func:`extended_ament_prefix_path`), and ``PCAC_ROS_POLICY`` naming the values the
        policy chose itself.
    """
    env = dict(os.environ if environ is None else environ)
    chosen = dict(_policy_marks(env))
    if not _is_set(env, "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = DEFAULT_DISCOVERY_RANGE
        chosen["ROS_AUTOMATIC_DISCOVERY_RANGE"] = DEFAULT_DISCOVERY_RANGE
    if private_domain and not _is_set(env, "ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(acquire_domain_id())
        chosen["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    if not _is_set(env, "RMW_IMPLEMENTATION"):
        env["RMW_IMPLEMENTATION"] = DEFAULT_RMW
    if not (_is_set(env, "FASTDDS_DEFAULT_PROFILES_FILE")
            or _is_set(env, "FASTRTPS_DEFAULT_PROFILES_FILE")):
        variable, profile = fastdds_profile()
        if profile.is_file():
            env[variable] = str(profile)
        else:   # an install without the package data: say so, the graph still runs
            warnings.warn(f"pcac_ros: {profile} is missing; Fast DDS keeps its 3 s "
                          "writer heartbeat (lock-step stalls of seconds, docs/graph.md)",
                          RuntimeWarning, stacklevel=2)
    ament = extended_ament_prefix_path(env)
    if ament:
        env["AMENT_PREFIX_PATH"] = ament
    # only the marks whose value is still in force: a later export by the user is the user's
    marks = {k: v for k, v in chosen.items() if env.get(k) == v}
    if marks:
        env[POLICY_MARKER] = ";".join(f"{k}={v}" for k, v in sorted(marks.items()))
    else:
        env.pop(POLICY_MARKER, None)
    return env


def graph_environ(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """:func:`ros_environ` for a tool that starts a whole graph: a private, locked
    ``ROS_DOMAIN_ID`` unless the user set one, passed on to the graph's processes."""
    return ros_environ(environ, private_domain=True)


def apply(environ: MutableMapping[str, str] | None = None, *,
          private_domain: bool = False) -> dict[str, str]:
    """Apply :func:`ros_environ` in place to ``environ`` (default ``os.environ``).

    Call before ``import rclpy`` (the RMW reads these at init). ``private_domain`` as in
    :func:`ros_environ` (False: a node keeps the user's domain or ROS's default). Returns the
    variables it changed.
    """
    target = os.environ if environ is None else environ
    if target is os.environ and "rclpy" in sys.modules:
        warnings.warn(
            "pcac_ros.graph.ros_env.apply() called after rclpy was imported; call it first",
            RuntimeWarning,
            stacklevel=2,
        )
    new = ros_environ(target, private_domain=private_domain)
    changed = {k: v for k, v in new.items() if target.get(k) != v}
    target.update(changed)
    if POLICY_MARKER not in new:
        target.pop(POLICY_MARKER, None)
    return changed


def _policy_marks(environ: Mapping[str, str]) -> list[tuple[str, str]]:
    """(variable, value) pairs that a pcac_ros policy chose (``PCAC_ROS_POLICY``)."""
    pairs = []
    for item in environ.get(POLICY_MARKER, "").split(";"):
        key, sep, value = item.partition("=")
        if sep and key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
            pairs.append((key, value))
    return pairs


def describe(environ: Mapping[str, str] | None = None, domain_id: int | None = None) -> str:
    """One line on the DDS policy in force, e.g. ``ROS_DOMAIN_ID=0 (ROS default), discovery
    LOCALHOST (pcac_ros default)``: each value with who chose it (you, pcac_ros, ROS).

    ``domain_id``: the id rcl actually uses (``Context.get_domain_id()``), if known.
    """
    env = os.environ if environ is None else environ
    marks = dict(_policy_marks(env))

    def origin(key: str) -> str:
        if not _is_set(env, key):
            return "ROS default"
        if marks.get(key) == env[key]:
            return ("private, picked by pcac_ros for the graph" if key == "ROS_DOMAIN_ID"
                    else "pcac_ros default")
        return "set by you"
    domain = env.get("ROS_DOMAIN_ID", "") if _is_set(env, "ROS_DOMAIN_ID") else "0"
    if domain_id is not None:
        domain = str(domain_id)
    discovery = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "") or "SUBNET"
    return (f"ROS_DOMAIN_ID={domain} ({origin('ROS_DOMAIN_ID')}), discovery {discovery} "
            f"({origin('ROS_AUTOMATIC_DISCOVERY_RANGE')})")


@contextlib.contextmanager
def _ament_prefix_path_set(value: str) -> Iterator[None]:
    old = os.environ.get("AMENT_PREFIX_PATH")
    if old == value:
        yield
        return
    os.environ["AMENT_PREFIX_PATH"] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("AMENT_PREFIX_PATH", None)
        else:
            os.environ["AMENT_PREFIX_PATH"] = old


def find_executable(node_name: str) -> str:
    """Path ``<prefix>/lib/pcac_ros/<node_name>`` as ``ros2 run pcac_ros <node_name>`` would run it.

    The prefix comes from ``ament_index_python.packages.get_package_prefix('pcac_ros')`` on the
    current AMENT_PREFIX_PATH extended as in :func:`extended_ament_prefix_path` (os.environ itself
    is not changed). Raises :class:`ExecutableNotFoundError` naming what was looked for.
    """
    search = extended_ament_prefix_path(os.environ)
    resolved: str | None = None
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    except ImportError:  # no ament_index_python: same lookup by hand
        resolved = resolve_prefix(search)
    else:
        with _ament_prefix_path_set(search):
            try:
                resolved = get_package_prefix(PACKAGE)
            except (OSError, PackageNotFoundError):
                resolved = None
    tried: list[str] = []
    for prefix in ([resolved] if resolved else []) + [
        p for p in _split(search) if p != resolved and registers_package(p)
    ]:
        exe = os.path.join(prefix, "lib", PACKAGE, node_name)
        tried.append(exe)
        if os.path.isfile(exe) and os.access(exe, os.X_OK):
            return exe
    raise ExecutableNotFoundError(
        f"pcac_ros executable {node_name!r} not found: looked for "
        f"<prefix>/lib/{PACKAGE}/{node_name} "
        f"with <prefix> = ament_index_python get_package_prefix({PACKAGE!r}) "
        f"(resolved: {resolved or 'package not registered'}; tried: {tried or 'nothing'}) "
        f"on AMENT_PREFIX_PATH={search or '<unset>'!s}. Build the ament prefix with "
        f"./scripts/bootstrap.sh (or `colcon build` in a ROS 2 workspace) and put it on "
        f"AMENT_PREFIX_PATH (e.g. `source install/setup.bash`)."
    )


# --------------------------------------------------------------------------- command line

_POLICY_VARS = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "RMW_IMPLEMENTATION",
                "FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE",
                "AMENT_PREFIX_PATH", POLICY_MARKER)


def _shell_quote(value: str) -> str:
    import shlex

    return shlex.quote(value)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" in argv:
        i = argv.index("--")
        opts, cmd = argv[:i], argv[i + 1 :]
    else:
        opts, cmd = argv, []
    if any(o in ("-h", "--help") for o in opts):
        print(__doc__)
        return 0
    verbose = "-v" in opts or "--verbose" in opts
    if "--check" in opts:
        ok = True
        for node in NODE_EXECUTABLES:
            try:
                print(f"{node}: {find_executable(node)}")
            except ExecutableNotFoundError as exc:
                print(f"{node}: MISSING: {exc}", file=sys.stderr)
                ok = False
        print(f"AMENT_PREFIX_PATH={extended_ament_prefix_path()}")
        return 0 if ok else 1
    env = graph_environ()      # this command line serves the tools that start a whole graph
    if verbose or (cmd and "--announce" in opts):
        print(
            "pcac_ros.graph.ros_env: "
            + " ".join(f"{k}={env.get(k, '')}" for k in _POLICY_VARS[:3]),
            file=sys.stderr,
        )
    if not cmd:
        for key in _POLICY_VARS:
            if key in env:
                print(f"export {key}={_shell_quote(env[key])}")
        return 0
    if _held_domain is not None:  # hand the lock to CMD: it stays held for CMD's lifetime
        os.set_inheritable(_held_domain[1], True)
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execvpe(cmd[0], cmd, env)
    except OSError as exc:
        print(f"pcac_ros.graph.ros_env: cannot run {cmd[0]!r}: {exc}", file=sys.stderr)
        return 127
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main())
