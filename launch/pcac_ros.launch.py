"""Launch one pcac_ros scenario: plant_sim + disturbance + recorder + the scenario's controller.

    ros2 launch pcac_ros pcac_ros.launch.py params_file:=config/pcac_ts0.25.yaml
    ros2 launch pcac_ros pcac_ros.launch.py params_file:=config/lqg_im_ts5.yaml controller:=lqg

Arguments:
  params_file  (required) scenario ROS 2 params YAML (config/<controller>_ts<T_s>.yaml, or
               $(ros2 pkg prefix --share pcac_ros)/config/...), given to every node
  controller   lqg | pcac | open_loop; default: the file's `/**: ros__parameters: controller`.
               lqg starts lqg_controller, pcac starts pcac_controller, open_loop starts none.
  namespace    optional namespace for all nodes (default: none; topic names are absolute)

DDS policy as in pcac_ros/graph/ros_env.py: ROS_AUTOMATIC_DISCOVERY_RANGE defaults to LOCALHOST for the
nodes unless already set; ROS_DOMAIN_ID is left to the caller's environment.

Requires the ROS 2 ``launch`` and ``launch_ros`` packages (a ROS 2 install; not the PyPI wheels).
"""

import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import EnvironmentVariable, LaunchConfiguration
from launch_ros.actions import Node

from pcac_ros.core.registry import CONTROLLERS, GRAPH_NODES

ALWAYS = tuple(GRAPH_NODES)


def _controller_from_file(params_file: str) -> str:
    with open(params_file, encoding="utf-8") as f:
        doc = yaml.safe_load(f) or {}
    shared = (doc.get("/**") or {}).get("ros__parameters") or {}
    return str(shared.get("controller", ""))


def _nodes(context, *_args, **_kwargs):
    params_file = LaunchConfiguration("params_file").perform(context)
    controller = LaunchConfiguration("controller").perform(context)
    namespace = LaunchConfiguration("namespace").perform(context)
    if not controller:
        controller = _controller_from_file(params_file)
    if controller not in CONTROLLERS:
        raise RuntimeError(
            f"pcac_ros.launch.py: controller must be one of {', '.join(CONTROLLERS)} "
            f"(argument controller:=..., or `controller` under /** in {params_file}); "
            f"got {controller!r}"
        )
    executables = list(ALWAYS)
    if CONTROLLERS[controller].executable:
        executables.insert(2, CONTROLLERS[controller].executable)
    bag_path = LaunchConfiguration("bag_path").perform(context)
    # per-node additions to the scenario file: the plant waits until the recorder has subscribed
    # (nothing of the run is lost), the recorder gets its output file and stores the scenario
    extra = {
        "plant_sim": {"wait_for_recorder": True},
        "recorder": {"bag_path": bag_path, "scenario_file": params_file},
    }
    return [
        Node(
            package="pcac_ros",
            executable=exe,
            name=exe,
            namespace=namespace,
            parameters=[params_file] + ([extra[exe]] if exe in extra else []),
            output="screen",
            emulate_tty=True,
        )
        for exe in executables
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "params_file",
                description="Scenario ROS 2 params YAML (config/<controller>_ts<T_s>.yaml); required",
            ),
            DeclareLaunchArgument(
                "bag_path",
                default_value="pcac_ros_run.mcap",
                description="MCAP file the recorder writes",
            ),
            DeclareLaunchArgument(
                "controller",
                default_value="",
                description=" | ".join(CONTROLLERS) + " (default: `controller` in params_file)",
            ),
            DeclareLaunchArgument(
                "namespace", default_value="", description="Namespace for all pcac_ros nodes"
            ),
            SetEnvironmentVariable(
                "ROS_AUTOMATIC_DISCOVERY_RANGE",
                EnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", default_value="LOCALHOST"),
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
