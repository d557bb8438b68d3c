#!/usr/bin/env bash
# Build (once) a scratch venv with the public ros2 command line (ros2cli: run, pkg, node, topic,
# param, ...) and, for jazzy, `ros2 launch`, from ../shared/tools/{ros2cli,ros2launch} beside the
# checkout. For the tests and benchmarks that check what a ROS 2 user does (test/test_ros_tools.py,
# bench/hand_recipe.py); the product never depends on it, so it lives apart from .venv-<distro>:
#
#   build-<distro>/ros2tools-venv/   python3.X -m venv + requirements/ros-<distro>.txt (under
#                                    constraints/<distro>.txt) + ros2cli (+ ros2launch for jazzy)
#
# Idempotent: a stamp records a hash of what goes in (both install scripts, the requirements, the
# constraints, the interpreter); when it matches nothing is done. Prints the venv's path on stdout
# as its last line. Exit 3 when ../shared/tools is absent (callers skip), 1 on a failed install.
# Usage: scripts/ros2tools.sh      env: PCAC_ROS_DISTRO (jazzy), PCAC_PYTHON, PCAC_ROS_SHARED
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
# the distros and their CPython are scripts/bootstrap.sh's: the product venv it built is the test
DISTRO="${PCAC_ROS_DISTRO:-jazzy}"
SHARED="${PCAC_ROS_SHARED:-$ROOT/../shared}"
CLI="$SHARED/tools/ros2cli"
LAUNCH="$SHARED/tools/ros2launch"
[[ -x "$CLI/install.sh" && -d "$CLI/$DISTRO" ]] || { echo "[ros2tools] no $CLI/$DISTRO" >&2; exit 3; }
VENV="$ROOT/build-$DISTRO/ros2tools-venv"
STAMP="$VENV/.ros2tools-stamp"
# the interpreter scripts/bootstrap.sh built the product's venv from (it found the distro's CPython)
PRODUCT="$ROOT/.venv-$DISTRO/bin/python"
[[ -x "$PRODUCT" ]] || { echo "[ros2tools] no $PRODUCT: run scripts/bootstrap.sh first" >&2; exit 1; }
PY="${PCAC_PYTHON:-$("$PRODUCT" -c 'import sys; print(sys._base_executable)')}"
mkdir -p "$ROOT/build-$DISTRO"

# one builder at a time (two pytest sessions may ask at once)
exec 9>"$ROOT/build-$DISTRO/ros2tools.lock"
flock 9

key() {
    {
        echo "$DISTRO $("$PY" -c 'import sys; print(sys.version)')"
        cat "$CLI/install.sh" "$ROOT/requirements/ros-$DISTRO.txt" "$ROOT/constraints/$DISTRO.txt" \
            "${BASH_SOURCE[0]}"
        [[ -d "$LAUNCH/$DISTRO" ]] && cat "$LAUNCH/install.sh"
        true
    } | sha256sum | cut -d' ' -f1
}
want="$(key)"
if [[ -f "$STAMP" && "$(cat "$STAMP")" == "$want" && -x "$VENV/bin/ros2" ]]; then
    echo "$VENV"
    exit 0
fi
start=$(date +%s)
echo "[ros2tools] building $VENV (ROS 2 $DISTRO tools for checks; a few minutes)" >&2
rm -rf "$VENV"
"$PY" -m venv "$VENV"
# the distro's pins apply to the tools' own extra wheels too (rosidl-parser, lifecycle-msgs, ...)
export PIP_CONSTRAINT="$ROOT/constraints/$DISTRO.txt${PIP_CONSTRAINT:+ $PIP_CONSTRAINT}"
[[ -f /etc/xdg/pip/constraints.txt ]] && PIP_CONSTRAINT="$PIP_CONSTRAINT /etc/xdg/pip/constraints.txt"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check \
    -r "$ROOT/requirements/ros-$DISTRO.txt" >&2
"$CLI/install.sh" "$VENV" "$DISTRO" >&2
if [[ -d "$LAUNCH/$DISTRO" ]]; then
    # the composition_interfaces build: nice, the machine is shared
    nice -n 10 "$LAUNCH/install.sh" "$VENV" "$DISTRO" >&2
fi
echo "$want" >"$STAMP"
echo "[ros2tools] built in $(( $(date +%s) - start )) s" >&2
echo "$VENV"
