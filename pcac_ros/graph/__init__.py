"""The ROS 2 wing: the nodes, the launcher, the ROS environment policy, topics and QoS in rclpy.

Everything here may import rclpy (the nodes and the launcher do); numerics come from
:mod:`pcac_ros.core`, bag writing from :mod:`pcac_ros.offline`.
"""
