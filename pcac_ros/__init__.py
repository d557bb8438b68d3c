"""pcac_ros: PCAC and LQG control of a sampled-data plant, as ROS 2 nodes and a CLI."""

__version__ = "0.1.0"
