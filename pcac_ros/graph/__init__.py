"""The ROS 2 wing: the nodes, the launcher, the ROS environment policy, topics and QoS in rclpy.

Everything here may import rclpy (the nodes and the launcher do); numerics come from
:mod:`pcac_ros.core`, bag writing from :mod:`pcac_ros.offline`.

:mod:`.nodes`       plant_sim, disturbance, lqg/pcac_controller, recorder
:mod:`.runtime`     what every node runs on (process setup, signals, parameters, loop, main)
:mod:`.launcher`    ``pcac-ros run``: the nodes as processes, supervised, the bag scored
:mod:`.progress`    the plant's run status on ``/pcac/progress`` and the launcher's listener
:mod:`.qos`         rclpy QoS profiles from :mod:`pcac_ros.core.interfaces`
:mod:`.ros_env`     the ROS environment policy (never imports rclpy)
:mod:`.fastdds_shm` Fast DDS files in /dev/shm that no process uses (never imports rclpy)
:mod:`.timing`      the graph's timing constants
"""
