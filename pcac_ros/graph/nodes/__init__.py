"""Thin rclpy nodes of pcac_ros: plant_sim, disturbance, lqg_controller, pcac_controller, recorder.

Each node module has a ``main()`` and runs with
``python -m pcac_ros.graph.nodes.<name> --ros-args ...``; the numerics live in
:mod:`pcac_ros.core` (ROS-free). See docs/graph.md for the topics.
"""
# first: the process setup (one BLAS thread, the ROS environment) before numpy or rclpy loads
from pcac_ros.graph import runtime  # noqa: F401
