#!/usr/bin/env bash
# Bootstrap if needed (scripts/bootstrap.sh), then run the test suite:
#   .venv/bin/python -m pytest test/ -q [ARGS...]
# on the ROS 2 distro PCAC_ROS_DISTRO (jazzy by default, or kilted): the bootstrap points .venv
# and install at that distro's venv and colcon build.
# DDS stays on this machine: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a private ROS_DOMAIN_ID
# that no other pcac_ros process holds are exported for the whole session unless already set (the
# graph policy of pcac_ros.graph.ros_env; the graph tests lock a domain of their own per test).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
"$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export MPLBACKEND="${MPLBACKEND:-Agg}"
# Fast DDS files left in /dev/shm by killed participants (the fault tests kill nodes): only
# those no process uses (docs/setup.md)
"$ROOT/.venv/bin/python" "$ROOT/scripts/fastdds_shm_clean.py" || true
# ros_env picks and locks a free ROS_DOMAIN_ID (1..101) unless set, exports it (and
# RMW_IMPLEMENTATION, AMENT_PREFIX_PATH, PCAC_ROS_POLICY), and execs pytest holding the lock.
exec "$ROOT/.venv/bin/python" "$ROOT/pcac_ros/graph/ros_env.py" --announce -- \
    "$ROOT/.venv/bin/python" -m pytest test/ -q "$@"
