"""ROS-free numerical core of pcac_ros.

Nothing in this package imports ``rclpy``: the ROS 2 nodes in :mod:`pcac_ros.graph.nodes` wrap these
objects unchanged, so an in-process run (:mod:`pcac_ros.core.engine`) and a ROS graph run of one
scenario compute the same numbers.
"""
