"""ament_python package pcac_ros.

Two ways this file gets installed:

* ``colcon build`` (a real ROS 2 workspace, and ``scripts/bootstrap.sh`` here): ``setup.py install``
  (or ``develop`` with ``--symlink-install``) into an ament prefix. setup.cfg sends the console
  scripts to ``<prefix>/lib/pcac_ros/`` (the ``ros2 run`` layout) and the data files below register
  the package in ``<prefix>/share/ament_index``.
* ``pip install -e .`` into the venv (``scripts/bootstrap.sh``): plain Python install for
  ``import pcac_ros`` and ``.venv/bin/pcac-ros``. pip ignores setup.cfg's script dir and an
  editable install skips data files, so the bootstrap sets ``PCAC_ROS_SKIP_AMENT_DATA=1`` here and
  registers the venv as an ament prefix itself (``scripts/venv_ament_prefix.py``).
"""

import os
import runpy
from glob import glob

from setuptools import find_packages, setup

package_name = "pcac_ros"

# the node executables come from the controller registry (a module without dependencies)
NODE_EXECUTABLES = runpy.run_path(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                               "pcac_ros", "core", "registry.py"))["NODE_EXECUTABLES"]


def _data_files():
    if os.environ.get("PCAC_ROS_SKIP_AMENT_DATA", "") not in ("", "0"):
        return []
    return [
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", sorted(glob("launch/*.launch.py"))),
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml"))),
        # `pcac-ros` on PATH once the prefix is sourced (a wrapper of lib/pcac_ros/pcac-ros)
        ("bin", ["scripts/pcac-ros"]),
        # Foxglove layout: y_k, u, w and the intersample output of a recorded bag
        ("share/" + package_name + "/foxglove", sorted(glob("layouts/*.json"))),
    ]


setup(
    name=package_name,
    version="0.1.0",
    description="PCAC and LQG control of a sampled-data plant as ROS 2 nodes, with an MCAP recorder and CLI",
    license="Apache-2.0",
    maintainer="pcac_ros maintainers",
    maintainer_email="maintainers@pcac-ros.invalid",
    packages=find_packages(exclude=["test", "test.*"]),
    # the Fast DDS profile that pcac_ros.graph.ros_env points FASTDDS_DEFAULT_PROFILES_FILE to
    package_data={"pcac_ros.graph": ["fastdds_profiles.xml", "fastrtps_profiles.xml"]},
    data_files=_data_files(),
    python_requires=">=3.10",
    # Versions are the ones tested (constraints/<distro>.txt pins every transitive dependency).
    # ROS client libraries (rclpy, std_msgs, rosgraph_msgs) are not listed: they come from the ROS
    # install (package.xml) or, here, from the ros-<distro>-* wheels in requirements/ros-<distro>.txt.
    install_requires=[
        "numpy>=1.24",
        "scipy>=1.10",
        "osqp==1.1.3",
        "daqp==0.11.0",
        "numba==0.68.1",
        "mcap==1.6.0",
        "mcap-ros2-support==0.6.0",
        "rosbags==0.11.9",
        "pyyaml",
        "matplotlib",
        "tqdm",
    ],
    extras_require={
        "dask": ["dask[distributed]==2026.8.0"],
        "test": ["pytest"],
    },
    zip_safe=True,
    entry_points={
        "console_scripts": ["pcac-ros = pcac_ros.cli:main"]
        + [f"{node} = {module}:main" for node, module in NODE_EXECUTABLES.items()],
    },
)
