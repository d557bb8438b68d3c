"""Default topic names, message type names and their ``ros2msg`` schema texts.

ROS-free (never imports rclpy): used by the recorder, the bag reader/writer and the CLI.
Topic names follow docs/DESIGN.md; every name is remappable at run time, so code that
receives a topic name should not assume it equals one of these constants (use
:func:`type_for_topic` to guess the type of a remapped name).

The schema texts are "complete message definitions" in the ``ros2msg`` encoding that
rosbag2 writes into MCAP Schema records: the top-level ``.msg`` text first, then every
dependency (recursively, each once, sorted as rosbag2 does) preceded by a line of 80 ``=``
and a line ``MSG: <type as written in the field>``. The ``.msg`` texts are read from the
installed ROS packages (``<prefix>/share/<pkg>/msg/<Type>.msg``, found through
AMENT_PREFIX_PATH, ament_index_python or the Python prefix of the ROS wheels) with a
hard-coded copy of the kilted texts as fallback, so the result matches what rosbag2 on the
same install would write.
"""

from __future__ import annotations

import glob
import os
import re
import sys
from collections.abc import Iterable

from pcac_ros.core.interfaces import CLOCK_TYPE, FLOAT64, STRING, TIME_TYPE, TOPIC_TYPES

#: MCAP encodings (rosbag2 conventions)
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
PROFILE = "ros2"

DELIMITER = "=" * 80 + "\n"

# --- hard-coded .msg texts (copied from the kilted packages) ----------------------------
_DEPRECATED_EXAMPLE = (
    "# This was originally provided as an example message.\n"
    "# It is deprecated as of Foxy\n"
    "# It is recommended to create your own semantically meaningful message.\n"
    "# However if you would like to continue using this please use the equivalent in "
    "example_msgs.\n"
)

BUILTIN_MSG_TEXTS: dict[str, str] = {
    FLOAT64: _DEPRECATED_EXAMPLE + "\nfloat64 data\n",
    STRING: _DEPRECATED_EXAMPLE + "\nstring data\n",
    CLOCK_TYPE: (
        "# This message communicates the current time.\n"
        "#\n"
        "# For more information, see https://design.ros2.org/articles/clock_and_time.html.\n"
        "builtin_interfaces/Time clock\n"
    ),
    TIME_TYPE: (
        "# This message communicates ROS Time defined here:\n"
        "# https://design.ros2.org/articles/clock_and_time.html\n"
        "\n"
        "# The seconds component, valid over all int32 values.\n"
        "int32 sec\n"
        "\n"
        "# The nanoseconds component, valid in the range [0, 1e9).\n"
        "uint32 nanosec\n"
    ),
}

_PRIMITIVES = frozenset((
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring"))
# same pattern as rosbag2_cpp's LocalMessageDefinitionSource (field types of a .msg text)
_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_STRING_BOUND_RE = re.compile(r"^(w?string)<=\d+$")


def split_type(type_name: str) -> tuple[str, str, str]:
    """``'pkg/msg/Type'`` or ``'pkg/Type'`` -> ``('pkg', 'msg', 'Type')``."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    raise ValueError(f"invalid ROS message type name {type_name!r} (want pkg/msg/Type)")


def normalize_type(type_name: str) -> str:
    """``'std_msgs/Float64'`` -> ``'std_msgs/msg/Float64'``."""
    pkg, ns, name = split_type(type_name)
    return f"{pkg}/{ns}/{name}"


def python_class_path(type_name: str) -> tuple[str, str]:
    """Module and class name of the generated Python type: ``('std_msgs.msg', 'Float64')``."""
    pkg, ns, name = split_type(type_name)
    return f"{pkg}.{ns}", name


def _share_dirs() -> list[str]:
    """Candidate ``share`` directories, most specific first (no import of rclpy)."""
    dirs: list[str] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(os.path.join(prefix, "share"))
    # the ROS 2 PyPI wheels install share/<pkg> under the Python prefix (venv)
    for prefix in (sys.prefix, sys.base_prefix):
        dirs.append(os.path.join(prefix, "share"))
    dirs.extend(sorted(glob.glob("/opt/ros/*/share"), reverse=True))
    seen, out = set(), []
    for d in dirs:
        if d not in seen:
            seen.add(d)
            out.append(d)
    return out


def find_msg_file(type_name: str) -> str | None:
    """Path of the installed ``.msg`` file for ``type_name``, or None."""
    pkg, ns, name = split_type(type_name)
    try:  # ament index, when the environment is sourced
        from ament_index_python.packages import get_package_share_directory
        if os.environ.get("AMENT_PREFIX_PATH"):
            cand = os.path.join(get_package_share_directory(pkg), ns, name + ".msg")
            if os.path.isfile(cand):
                return cand
    except Exception:  # noqa: BLE001 - not installed, package unknown, env not sourced
        pass
    for share in _share_dirs():
        cand = os.path.join(share, pkg, ns, name + ".msg")
        if os.path.isfile(cand):
            return cand
    return None


#: where each loaded .msg text came from: type -> file path or 'builtin'
MSG_SOURCES: dict[str, str] = {}
_MSG_CACHE: dict[str, str] = {}


def msg_text(type_name: str) -> str:
    """The ``.msg`` text of one type (installed file, else the hard-coded copy)."""
    type_name = normalize_type(type_name)
    if type_name in _MSG_CACHE:
        return _MSG_CACHE[type_name]
    path = find_msg_file(type_name)
    if path is not None:
        with open(path, encoding="utf-8") as f:
            text = f.read()
        MSG_SOURCES[type_name] = path
    elif type_name in BUILTIN_MSG_TEXTS:
        text = BUILTIN_MSG_TEXTS[type_name]
        MSG_SOURCES[type_name] = "builtin"
    else:
        raise LookupError(f'no .msg definition found for {type_name} (searched '
                          f'{", ".join(_share_dirs())})')
    _MSG_CACHE[type_name] = text
    return text


def msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, as written (sorted, like rosbag2)."""
    deps = set()
    for m in _FIELD_TYPE_RE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES or _STRING_BOUND_RE.match(t):
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


def full_definition(type_name: str, texts: dict[str, str] | None = None) -> str:
    """Complete ``ros2msg`` definition (rosbag2 format) of ``type_name``.

    ``texts`` optionally maps normalized type names to .msg texts (else :func:`msg_text`).
    """
    lookup = (lambda t: texts[normalize_type(t)]) if texts is not None else msg_text
    seen = set()

    def rec(t: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"message definition of {type_name} nests too deeply")
        text = lookup(t)
        out = text
        for dep in msg_dependencies(text, split_type(t)[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + "MSG: " + dep + "\n" + rec(dep, depth - 1)
        return out

    return rec(normalize_type(type_name), 50)


def _load_schemas(types: Iterable[str]) -> dict[str, str]:
    out = {}
    for t in types:
        try:
            out[t] = full_definition(t)
        except (LookupError, OSError, UnicodeDecodeError):
            out[t] = full_definition(t, BUILTIN_MSG_TEXTS)
    return out


#: message type -> complete ros2msg schema text (computed at import)
SCHEMAS: dict[str, str] = _load_schemas((FLOAT64, STRING, CLOCK_TYPE))

#: the same, from the hard-coded texts only (independent of the install)
BUILTIN_SCHEMAS: dict[str, str] = {
    t: full_definition(t, BUILTIN_MSG_TEXTS) for t in (FLOAT64, STRING, CLOCK_TYPE)}

FLOAT64_SCHEMA = SCHEMAS[FLOAT64]
STRING_SCHEMA = SCHEMAS[STRING]
CLOCK_SCHEMA = SCHEMAS[CLOCK_TYPE]


def schema_for(type_name: str) -> str:
    """Complete ros2msg schema text of any installed message type."""
    type_name = normalize_type(type_name)
    if type_name not in SCHEMAS:
        SCHEMAS[type_name] = full_definition(type_name)
    return SCHEMAS[type_name]


def type_for_topic(topic: str) -> str:
    """Message type of a (possibly remapped or namespaced) run topic.

    Exact default names first; else by the last name component: ``clock`` -> Clock,
    ``stats`` -> String, anything else -> Float64 (every other run topic is Float64).
    An explicit ``'name:pkg/msg/Type'`` spelling is honoured (see :func:`parse_topic_spec`).
    """
    if ":" in topic:
        return parse_topic_spec(topic)[1]
    if topic in TOPIC_TYPES:
        return TOPIC_TYPES[topic]
    last = topic.rstrip("/").rsplit("/", 1)[-1]
    if last == "clock":
        return CLOCK_TYPE
    if last == "stats":
        return STRING
    return FLOAT64


def parse_topic_spec(spec: str) -> tuple[str, str]:
    """``'/a/b'`` -> ``('/a/b', guessed type)``; ``'/a/b:std_msgs/msg/String'`` -> explicit."""
    if ":" in spec:
        name, type_name = spec.split(":", 1)
        return name.strip(), normalize_type(type_name.strip())
    return spec, type_for_topic(spec)


