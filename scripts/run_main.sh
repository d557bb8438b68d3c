#!/usr/bin/env bash
# Bootstrap if needed (scripts/bootstrap.sh), then run the main job:
#   .venv/bin/pcac-ros demo [ARGS...]
# on the ROS 2 distro PCAC_ROS_DISTRO (jazzy by default, or kilted): the bootstrap points .venv
# and install at that distro's venv and colcon build.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
"$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
# The demo starts whole graphs, so pcac_ros.graph.ros_env applies the graph policy unless already
# set: LOCALHOST discovery, a private free ROS_DOMAIN_ID (flock-locked, held for the lifetime of
# the command; a node started on its own keeps ROS's default 0 instead), rmw_fastrtps_cpp,
# AMENT_PREFIX_PATH += install/pcac_ros.
exec "$ROOT/.venv/bin/python" "$ROOT/pcac_ros/graph/ros_env.py" -- "$ROOT/.venv/bin/pcac-ros" demo "$@"
