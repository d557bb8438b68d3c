#!/usr/bin/env bash
# Create/refresh everything pcac_ros needs for one ROS 2 distro, from nothing but that distro's
# CPython (with venv). The distro is PCAC_ROS_DISTRO: jazzy (default; CPython 3.12) or kilted
# (CPython 3.11). Each distro has its own venv and colcon build, side by side; this script builds
# the selected one if needed and points the checkout's documented paths at it:
#
#   .venv-<distro>/        the distro's venv: ROS 2 wheels (rclpy, std_msgs, rosgraph_msgs,
#                          rmw_fastrtps_cpp) of requirements/ros-<distro>.txt, numerics, colcon,
#                          pytest, dask (requirements.txt), all under constraints/<distro>.txt;
#                          pcac_ros installed editable (`import pcac_ros`, bin/pcac-ros).
#   install-<distro>/pcac_ros/
#                          ament prefix built by `colcon build --symlink-install` with that venv's
#                          colcon, exactly as in a ROS 2 workspace: lib/pcac_ros/<node> (ros2 run
#                          layout, shebang = .venv-<distro>/bin/python), share/pcac_ros/{package.xml,
#                          launch,config}, ament index marker.
#   build-<distro>/, log/  colcon's build and log dirs.
#   .venv -> .venv-<distro>, install -> install-<distro>
#                          symlinks to the selected distro: .venv/bin/python, .venv/bin/pcac-ros,
#                          install/pcac_ros and install/setup.bash are the paths everything uses.
#
# Idempotent and fast: a stamp in .venv-<distro> records a hash of everything that affects that
# install (the distro, requirements.txt, requirements/ros-<distro>.txt, constraints/<distro>.txt,
# setup.py, setup.cfg, package.xml, this script, pcac_ros/core/registry.py and the file names of
# its node modules, the names of the launch/config/resource/layouts files, python version, repo
# path); when it matches and the products exist, nothing is reinstalled and
# only the two symlinks are (re)pointed. Python sources need no reinstall (both installs point at
# them). One distro is selected at a time per checkout: a command started after a bootstrap for
# another distro sees that one.
#
# Usage: scripts/bootstrap.sh [--force]
#   env: PCAC_ROS_DISTRO=jazzy|kilted (default jazzy)
#        PCAC_PYTHON=/path/to/python3.X (the interpreter for a new venv; must be the distro's
#        CPython: 3.12 for jazzy, 3.11 for kilted)
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
cd "$ROOT"
FORCE=0
[[ "${1:-}" == "--force" ]] && FORCE=1

log() { echo "[bootstrap] $*" >&2; }
die() { echo "[bootstrap] ERROR: $*" >&2; exit 1; }

DISTRO="${PCAC_ROS_DISTRO:-jazzy}"
case "$DISTRO" in
    jazzy)  PYVER=3.12 ;;
    kilted) PYVER=3.11 ;;
    *) die "PCAC_ROS_DISTRO=$DISTRO: supported distros are jazzy (default, CPython 3.12) and kilted (CPython 3.11)" ;;
esac
PYVER_TUPLE="(${PYVER/./, })"
REQ_ROS="requirements/ros-$DISTRO.txt"
CONSTRAINTS="constraints/$DISTRO.txt"
VENV_NAME=".venv-$DISTRO"
VENV="$ROOT/$VENV_NAME"
PY="$VENV/bin/python"
STAMP="$VENV/.pcac_ros-bootstrap.stamp"
INSTALL_NAME="install-$DISTRO"
INSTALL_BASE="$ROOT/$INSTALL_NAME"
BUILD_BASE="$ROOT/build-$DISTRO"

# One bootstrap at a time per checkout (run_main.sh and run_tests.sh may start together).
if command -v flock >/dev/null 2>&1; then
    lock="${TMPDIR:-/tmp}/pcac_ros-bootstrap-$(printf '%s' "$ROOT" | cksum | cut -d' ' -f1).lock"
    exec 8>"$lock"
    flock 8
fi

# Usable: the distro's CPython version, with venv and ensurepip.
python_ok() {
    "$1" -c "import sys, venv, ensurepip; sys.exit(sys.version_info[:2] != $PYVER_TUPLE)" >/dev/null 2>&1
}

find_python() {
    local c
    if [[ -n "${PCAC_PYTHON:-}" ]]; then
        # An explicit choice is used or refused, never silently replaced.
        if command -v "$PCAC_PYTHON" >/dev/null 2>&1 && python_ok "$PCAC_PYTHON"; then
            "$PCAC_PYTHON" -c 'import sys; print(sys.executable)'
            return 0
        fi
        die "PCAC_PYTHON=$PCAC_PYTHON is not a CPython $PYVER with venv, which ROS 2 $DISTRO needs" \
            "(jazzy: 3.12, kilted: 3.11; choose the distro with PCAC_ROS_DISTRO)"
    fi
    # python3.X on PATH; then a pyenv-installed 3.X that is not the active pyenv version (its
    # shim on PATH then refuses to run).
    for c in "python$PYVER" python3 "${PYENV_ROOT:-$HOME/.pyenv}"/versions/"$PYVER".*/bin/"python$PYVER"; do
        command -v "$c" >/dev/null 2>&1 || continue
        if python_ok "$c"; then
            "$c" -c 'import sys; print(sys.executable)'
            return 0
        fi
    done
    return 1
}

# "<executable> <module>" of every node: NODE_EXECUTABLES of pcac_ros/core/registry.py, the one
# list (it imports only the standard library, so the venv's python reads it before the install).
registry_nodes() {
    "$PY" "$ROOT/scripts/venv_ament_prefix.py" --nodes
}

stamp_key() {
    {
        echo "root=$ROOT"
        echo "distro=$DISTRO"
        "$PY" -c 'import sys; print("python=" + sys.version.split()[0])' 2>/dev/null || echo "python=none"
        sha256sum requirements.txt "$REQ_ROS" "$CONSTRAINTS" setup.py setup.cfg package.xml scripts/bootstrap.sh scripts/venv_ament_prefix.py scripts/pcac-ros pcac_ros/core/registry.py
        # the nodes (a new one needs new entry points and launchers) and their modules' files
        local node module
        registry_nodes 2>/dev/null | while read -r node module; do
            ls -1 "${module//.//}.py" 2>/dev/null || echo "missing ${module//.//}.py"
            echo "node=$node"
        done || echo "nodes=unreadable"
        # the installed data files (setup.py's data_files): a new one needs a rebuild
        ls -1 launch/*.launch.py config/*.yaml resource/* layouts/*.json 2>/dev/null || true
    } | sha256sum | cut -d' ' -f1
}

products_ok() {
    [[ -x "$PY" && -x "$VENV/bin/pcac-ros" ]] || return 1
    [[ -f "$INSTALL_BASE/pcac_ros/share/ament_index/resource_index/packages/pcac_ros" ]] || return 1
    local n nodes
    [[ -f "$VENV/share/ament_index/resource_index/packages/pcac_ros" ]] || return 1
    nodes="$(registry_nodes)" && [[ -n "$nodes" ]] || return 1
    for n in $(cut -d' ' -f1 <<<"$nodes"); do
        [[ -x "$INSTALL_BASE/pcac_ros/lib/pcac_ros/$n" ]] || return 1
        [[ -x "$VENV/lib/pcac_ros/$n" ]] || return 1
    done
    # the colcon build is this distro's: its nodes run this venv's python
    head -n1 "$INSTALL_BASE/pcac_ros/lib/pcac_ros/plant_sim" | grep -qF "/$VENV_NAME/bin/python" || return 1
}

# Point NAME (.venv or install) at TARGET (.venv-<distro>, install-<distro>), atomically. A real
# directory there is the layout from before distros (one kilted .venv, install/, build/): a
# product, removed.
select_link() {
    local name="$1" target="$2"
    if [[ -L "$ROOT/$name" ]]; then
        [[ "$(readlink "$ROOT/$name")" == "$target" ]] && return 0
    elif [[ -e "$ROOT/$name" ]]; then
        log "removing $name/ (a single-distro product of an older bootstrap; now $name -> $target)"
        rm -rf "${ROOT:?}/$name"
    fi
    ln -sfn "$target" "$ROOT/.$name.pcac_ros-tmp"
    mv -Tf "$ROOT/.$name.pcac_ros-tmp" "$ROOT/$name"
}

select_distro() {
    select_link .venv "$VENV_NAME"
    select_link install "$INSTALL_NAME"
    # the old layout's colcon build dir (now build-<distro>/)
    if [[ -d "$ROOT/build" && ! -L "$ROOT/build" && -d "$ROOT/build/pcac_ros" ]]; then
        rm -rf "${ROOT:?}/build"
    fi
}

if [[ "$FORCE" == 0 && -f "$STAMP" ]] && products_ok && [[ "$(cat "$STAMP")" == "$(stamp_key)" ]]; then
    select_distro
    exit 0
fi

START=$SECONDS
log "ROS 2 $DISTRO (CPython $PYVER): $VENV_NAME/, $INSTALL_NAME/pcac_ros"

# A venv is tied to its absolute path (script shebangs); a moved/copied or broken one is rebuilt.
if [[ -d "$VENV" ]]; then
    if ! python_ok "$PY" \
        || { [[ -f "$VENV/.pcac_ros-bootstrap.root" ]] \
             && ! grep -qxF "root=$ROOT" "$VENV/.pcac_ros-bootstrap.root"; }; then
        log "removing unusable $VENV_NAME (wrong python, or created at another path)"
        rm -rf "$VENV"
    fi
fi

if [[ ! -x "$PY" ]]; then
    SYS_PY="$(find_python)" || die "ROS 2 $DISTRO needs CPython $PYVER with the venv module (python$PYVER on PATH, or PCAC_PYTHON=...); for the other distro set PCAC_ROS_DISTRO (jazzy: 3.12, kilted: 3.11)"
    log "creating $VENV_NAME with $SYS_PY"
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

log "installing pinned requirements (requirements.txt, $REQ_ROS, $CONSTRAINTS)"
pip_install -r requirements.txt -r "$REQ_ROS" -c "$CONSTRAINTS"

# Python install for `import pcac_ros` and bin/pcac-ros; editable (PEP 660, so console scripts
# land in the venv's bin; the legacy `setup.py develop` path would follow setup.cfg to
# lib/pcac_ros) so that source edits are live. An editable install skips data files, so
# scripts/venv_ament_prefix.py then registers the venv as a complete ament prefix of pcac_ros
# (index entry, share/pcac_ros, lib/pcac_ros/<node> launchers), as is install-<distro>/pcac_ros.
log "installing pcac_ros (editable) into $VENV_NAME"
PCAC_ROS_SKIP_AMENT_DATA=1 pip_install --no-deps --no-build-isolation --use-pep517 -e "$ROOT"

"$PY" "$ROOT/scripts/venv_ament_prefix.py" || die "registering $VENV_NAME as an ament prefix failed"

# The ros2 run layout: the same colcon build a ROS 2 workspace does, with this distro's colcon
# (so the node shebangs are this venv's python). --symlink-install links the python sources and
# data files, so only setup.py/setup.cfg/package.xml/file-list changes need a rebuild (the stamp).
log "colcon build --symlink-install -> $INSTALL_NAME/pcac_ros"
mkdir -p "$ROOT/log"
COLCON_OUT="$ROOT/log/bootstrap-colcon-$DISTRO.out"
(
    unset PCAC_ROS_SKIP_AMENT_DATA
    "$VENV/bin/colcon" --log-base "$ROOT/log" build \
        --paths "$ROOT" \
        --build-base "$BUILD_BASE" --install-base "$INSTALL_BASE" \
        --symlink-install
) >"$COLCON_OUT" 2>&1 </dev/null || {
    cat "$COLCON_OUT" >&2
    die "colcon build failed (log: ${COLCON_OUT#"$ROOT/"}, log/latest_build/)"
}

select_distro

# Verify, through the selected paths: (a) CLI + import from the venv; (b) ros2 run layout
# resolvable through ament_index.
[[ -x "$ROOT/.venv/bin/pcac-ros" ]] || die ".venv/bin/pcac-ros missing"
"$ROOT/.venv/bin/python" -c 'import pcac_ros' || die "import pcac_ros fails in .venv ($VENV_NAME)"
"$ROOT/.venv/bin/python" "$ROOT/pcac_ros/graph/ros_env.py" --check >/dev/null || {
    "$ROOT/.venv/bin/python" "$ROOT/pcac_ros/graph/ros_env.py" --check || true
    die "ros2 run layout check failed"
}
products_ok || die "products missing after install"
# the core's Numba kernels into their on-disk cache, so that no node or worker compiles them
"$ROOT/.venv/bin/python" -m pcac_ros.core.compiled || die "compiling the core's kernels failed"

stamp_key >"$STAMP"
log "ready in $((SECONDS - START)) s: ROS 2 $DISTRO, .venv -> $VENV_NAME (CLI .venv/bin/pcac-ros; an ament prefix of pcac_ros), install -> $INSTALL_NAME (ament prefix install/pcac_ros)"
