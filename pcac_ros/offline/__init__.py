"""The offline wing: MCAP bags, scoring, replay, the paper's figures and the benchmarks.

Never imports rclpy: a bag can be written, read, scored and replayed on a machine without ROS.
"""
