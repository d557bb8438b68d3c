"""Process setup of a node, before numpy or rclpy is imported (the runtime package runs it)."""
from __future__ import annotations

import os
import sys

from pcac_ros.graph import ros_env

#: one BLAS thread per node: the matrices are small, and idle OpenBLAS workers busy-wait, which
#: under SCHED_FIFO trips the kernel's RT throttling (docs/graph.md, "Why"); results are identical
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def prepare_process() -> None:
    """One BLAS thread (unless set) and the node's ROS environment policy
    (:func:`ros_env.apply`: LOCALHOST discovery unless set; the domain as the environment has it,
    the user's ``ROS_DOMAIN_ID`` or ROS's default 0), while rclpy is not imported yet."""
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    if "rclpy" not in sys.modules:      # a process that imported rclpy first chose its own
        ros_env.apply()


def dds_policy_line(name: str, domain_id: int | None = None) -> str:
    """``[plant_sim] ROS_DOMAIN_ID=0 (ROS default), discovery LOCALHOST (pcac_ros default)``:
    what a node logs at start, so nodes that never meet can be told why."""
    return f"[{name}] {ros_env.describe(os.environ, domain_id)}"
