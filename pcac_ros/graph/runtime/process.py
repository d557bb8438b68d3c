"""Process setup of a node, before numpy or rclpy is imported (the runtime package runs it)."""
from __future__ import annotations

import os
import sys

from pcac_ros.base import limit_blas_threads
from pcac_ros.graph import ros_env


def prepare_process() -> None:
    """One BLAS thread (unless set) and the node's ROS environment policy
    (:func:`ros_env.apply`: LOCALHOST discovery unless set; the domain as the environment has it,
    the user's ``ROS_DOMAIN_ID`` or ROS's default 0), while rclpy is not imported yet."""
    # idle OpenBLAS workers busy-wait, which under SCHED_FIFO also trips the kernel's RT
    # throttling (docs/graph.md, "Why")
    limit_blas_threads()
    if "rclpy" not in sys.modules:      # a process that imported rclpy first chose its own
        ros_env.apply()


def dds_policy_line(name: str, domain_id: int | None = None) -> str:
    """``[plant_sim] ROS_DOMAIN_ID=0 (ROS default), discovery LOCALHOST (pcac_ros default)``:
    what a node logs at start, so nodes that never meet can be told why."""
    return f"[{name}] {ros_env.describe(os.environ, domain_id)}"
