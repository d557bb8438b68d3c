#!/usr/bin/env bash
# Create/refresh everything pcac_ros needs, from nothing but python3.11 (with venv):
#
#   .venv/                 Python 3.11 venv: ROS 2 kilted wheels (rclpy, std_msgs, rosgraph_msgs,
#                          rmw_fastrtps_cpp), numerics, colcon, pytest, dask; pcac_ros installed
#                          editable (`import pcac_ros`, .venv/bin/pcac-ros).
#   install/pcac_ros/      ament prefix built by `colcon build --symlink-install`, exactly as in a
#                          ROS 2 workspace: lib/pcac_ros/<node> (ros2 run layout, shebang = venv
#                          python), share/pcac_ros/{package.xml,launch,config}, ament index marker.
#   build/, log/           colcon's build and log dirs.
#
# Idempotent and fast: a stamp in .venv records a hash of everything that affects the install
# (requirements.txt, constraints.txt, setup.py, setup.cfg, package.xml, this script, the names of
# the launch/config/resource files, python version, repo path); when it matches and the products
# exist, nothing is reinstalled. Python sources need no reinstall (both installs point at them).
#
# Usage: scripts/bootstrap.sh [--force]      (env: PCAC_PYTHON=/path/to/python3.11)
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
cd "$ROOT"
VENV="$ROOT/.venv"
PY="$VENV/bin/python"
STAMP="$VENV/.pcac_ros-bootstrap.stamp"
NODES=(plant_sim disturbance lqg_controller pcac_controller recorder)
FORCE=0
[[ "${1:-}" == "--force" ]] && FORCE=1

log() { echo "[bootstrap] $*" >&2; }
die() { echo "[bootstrap] ERROR: $*" >&2; exit 1; }

# One bootstrap at a time per checkout (run_main.sh and run_tests.sh may start together).
if command -v flock >/dev/null 2>&1; then
    lock="${TMPDIR:-/tmp}/pcac_ros-bootstrap-$(printf '%s' "$ROOT" | cksum | cut -d' ' -f1).lock"
    exec 8>"$lock"
    flock 8
fi

find_python() {
    local c
    for c in "${PCAC_PYTHON:-}" python3.11 python3; do
        [[ -n "$c" ]] || continue
        command -v "$c" >/dev/null 2>&1 || continue
        if "$c" -c 'import sys, venv, ensurepip; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
            "$c" -c 'import sys; print(sys.executable)'
            return 0
        fi
    done
    return 1
}

stamp_key() {
    {
        echo "root=$ROOT"
        "$PY" -c 'import sys; print("python=" + sys.version.split()[0])' 2>/dev/null || echo "python=none"
        sha256sum requirements.txt constraints.txt setup.py setup.cfg package.xml scripts/bootstrap.sh scripts/venv_ament_prefix.py
        ls -1 launch/*.launch.py config/*.yaml resource/* 2>/dev/null || true
    } | sha256sum | cut -d' ' -f1
}

products_ok() {
    [[ -x "$PY" && -x "$VENV/bin/pcac-ros" ]] || return 1
    [[ -f "$ROOT/install/pcac_ros/share/ament_index/resource_index/packages/pcac_ros" ]] || return 1
    local n
    [[ -f "$VENV/share/ament_index/resource_index/packages/pcac_ros" ]] || return 1
    for n in "${NODES[@]}"; do
        [[ -x "$ROOT/install/pcac_ros/lib/pcac_ros/$n" ]] || return 1
        [[ -x "$VENV/lib/pcac_ros/$n" ]] || return 1
    done
}

if [[ "$FORCE" == 0 && -f "$STAMP" ]] && products_ok && [[ "$(cat "$STAMP")" == "$(stamp_key)" ]]; then
    exit 0
fi

START=$SECONDS

# A venv is tied to its absolute path (script shebangs); a moved/copied or broken one is rebuilt.
if [[ -d "$VENV" ]]; then
    if ! "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' >/dev/null 2>&1 \
        || { [[ -f "$VENV/.pcac_ros-bootstrap.root" ]] \
             && ! grep -qxF "root=$ROOT" "$VENV/.pcac_ros-bootstrap.root"; }; then
        log "removing unusable .venv (wrong python, or created at another path)"
        rm -rf "$VENV"
    fi
fi

if [[ ! -x "$PY" ]]; then
    SYS_PY="$(find_python)" || die "need Python 3.11 with the venv module (python3.11 on PATH, or PCAC_PYTHON=...)"
    log "creating .venv with $SYS_PY"
    "$SYS_PY" -m venv "$VENV"
fi
echo "root=$ROOT" >"$VENV/.pcac_ros-bootstrap.root"
# Keep colcon from ever crawling into the venv.
: >"$VENV/COLCON_IGNORE"

INSTALL=(install -q)
[[ -n "${CI:-}" || ! -t 2 ]] && INSTALL+=(--progress-bar off)
# pip, minus the noise of local package directories configured on some machines that do not hold
# the package asked for ("WARNING: Location 'file:///...' is ignored: ...").
pip_install() {
    "$PY" -m pip --disable-pip-version-check --no-input "${INSTALL[@]}" "$@" \
        2> >(grep -v "^WARNING: Location 'file://.*' is ignored: it is neither a file nor a directory" >&2 || true)
}

log "installing pinned requirements (requirements.txt, constraints.txt)"
pip_install -r requirements.txt -c constraints.txt

# Python install for `import pcac_ros` and .venv/bin/pcac-ros; editable (PEP 660, so console
# scripts land in .venv/bin; the legacy `setup.py develop` path would follow setup.cfg to
# .venv/lib/pcac_ros) so that source edits are live. An editable install skips data files, so
# scripts/venv_ament_prefix.py then registers .venv as a complete ament prefix of pcac_ros
# (index entry, share/pcac_ros, lib/pcac_ros/<node> launchers), as is install/pcac_ros below.
log "installing pcac_ros (editable) into .venv"
PCAC_ROS_SKIP_AMENT_DATA=1 pip_install --no-deps --no-build-isolation --use-pep517 -e "$ROOT"

"$PY" "$ROOT/scripts/venv_ament_prefix.py" || die "registering .venv as an ament prefix failed"

# The ros2 run layout: the same colcon build a ROS 2 workspace does. --symlink-install links the
# python sources and data files, so only setup.py/setup.cfg/package.xml/file-list changes need a
# rebuild (this stamp). The node shebangs are the venv python that runs colcon.
log "colcon build --symlink-install -> install/pcac_ros"
mkdir -p "$ROOT/log"
(
    unset PCAC_ROS_SKIP_AMENT_DATA
    "$VENV/bin/colcon" --log-base "$ROOT/log" build \
        --paths "$ROOT" \
        --build-base "$ROOT/build" --install-base "$ROOT/install" \
        --symlink-install
) >"$ROOT/log/bootstrap-colcon.out" 2>&1 </dev/null || {
    cat "$ROOT/log/bootstrap-colcon.out" >&2
    die "colcon build failed (log: log/bootstrap-colcon.out, log/latest_build/)"
}

# Verify: (a) CLI + import from the venv; (b) ros2 run layout resolvable through ament_index.
[[ -x "$VENV/bin/pcac-ros" ]] || die ".venv/bin/pcac-ros missing"
"$PY" -c 'import pcac_ros' || die "import pcac_ros fails in .venv"
"$PY" "$ROOT/pcac_ros/graph/ros_env.py" --check >/dev/null || {
    "$PY" "$ROOT/pcac_ros/graph/ros_env.py" --check || true
    die "ros2 run layout check failed"
}
products_ok || die "products missing after install"

stamp_key >"$STAMP"
log "ready in $((SECONDS - START)) s: .venv (CLI .venv/bin/pcac-ros; an ament prefix of pcac_ros), ament prefix install/pcac_ros"
