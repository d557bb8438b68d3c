"""Launch one pcac_ros scenario: plant_sim + disturbance + recorder + the scenario's controller.

    ros2 launch pcac_ros pcac_ros.launch.py params_file:=config/pcac_ts0.25.yaml
    ros2 launch pcac_ros pcac_ros.launch.py params_file:=config/lqg_im_ts5.yaml namespace:=robot1

Arguments:
  params_file  (required) scenario ROS 2 params YAML (config/<controller>_ts<T_s>.yaml, or
               $(ros2 pkg prefix --share pcac_ros)/config/...), given to every node
  controller   optional check: lqg | pcac | open_loop | external. The controller is the file's
               `/**: ros__parameters: controller` (pcac when the file has none): lqg starts
               lqg_controller, pcac pcac_controller, open_loop and external none (external:
               your own node answers y_k, docs/your_controller.md). A value that disagrees
               with the file is an error before any node starts (it could only start a
               controller the plant does not expect).
  bag_path     the recorder's MCAP file; default bags/pcac_ros_YYYY_MM_DD-HH_MM_SS.mcap (as
               rosbag2 names its bags; `_2`, `_3` ... appended if that name exists). The
               recorder refuses an existing file unless overwrite:=true.
  overwrite    true: the recorder may replace an existing bag_path (default false)
  namespace    optional namespace for all nodes (default: none); the file's node sections
               must be /**/<node> (as in config/) to apply there

The plant waits until the recorder has subscribed to every topic (nothing of the run is lost);
each node ends by itself after the run, and Ctrl-C (SIGINT) stops every node, the recorder
finalizing the bag. DDS policy as in pcac_ros/graph/ros_env.py: ROS_AUTOMATIC_DISCOVERY_RANGE
defaults to LOCALHOST unless set; ROS_DOMAIN_ID is the caller's (ROS's default 0 if unset).

Needs ROS 2's `launch` and `launch_ros` packages: a ROS 2 install, or in a venv with the ROS 2
wheels the unmodified upstream sources installed by ../shared/tools/ros2launch/install.sh
(scripts/ros2tools.sh builds such a venv for the checks; test/test_ros_tools.py).
"""

import os
from datetime import datetime

from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import EnvironmentVariable, LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription
from pcac_ros.core import scenario  # the schema and the params-file reader: no numerics
from pcac_ros.core.registry import CONTROLLERS, GRAPH_NODES

ALWAYS = tuple(GRAPH_NODES)


class LaunchArgumentError(RuntimeError):
    """A launch argument that cannot give a correct run (launch prints the message, exit 1)."""


def _controller_from_file(params_file: str) -> str:
    """The scenario's controller: the file's shared `controller`, else the schema's default
    (what every node will use); read with the package's one params-file reader."""
    try:
        shared = scenario.read_yaml_sections(params_file).get(scenario.SHARED, {})
    except scenario.ScenarioError as exc:
        raise LaunchArgumentError(f"pcac_ros.launch.py: params_file: {exc}") from None
    return str(shared.get("controller", scenario.PARAMETERS["controller"].default))


def default_bag_path(now: datetime | None = None) -> str:
    """bags/pcac_ros_YYYY_MM_DD-HH_MM_SS.mcap under the current directory, unique: a name that
    exists gets `_2`, `_3` ... (two launches in one second must not share a bag)."""
    stem = os.path.join("bags", (now or datetime.now()).strftime("pcac_ros_%Y_%m_%d-%H_%M_%S"))
    path, n = f"{stem}.mcap", 1
    while os.path.exists(path):
        n += 1
        path = f"{stem}_{n}.mcap"
    return os.path.abspath(path)


def _nodes(context, *_args, **_kwargs):
    params_file = os.path.abspath(LaunchConfiguration("params_file").perform(context))
    asked = LaunchConfiguration("controller").perform(context)
    namespace = LaunchConfiguration("namespace").perform(context)
    controller = _controller_from_file(params_file)
    if controller not in CONTROLLERS:
        raise LaunchArgumentError(
            f"pcac_ros.launch.py: `controller` in {params_file} is {controller!r}; "
            f"valid: {', '.join(CONTROLLERS)}")
    if asked and asked != controller:
        # the nodes read the file: a different controller node would answer a plant that
        # waits for another (once: open_loop on a PCAC scenario, the plant gave up after 30 s)
        raise LaunchArgumentError(
            f"pcac_ros.launch.py: controller:={asked} disagrees with the scenario "
            f"({params_file} has controller: {controller}); leave controller:= out, or use "
            "a scenario file with that controller")
    executables = list(ALWAYS)
    if CONTROLLERS[controller].executable:
        executables.insert(2, CONTROLLERS[controller].executable)
    bag_path = LaunchConfiguration("bag_path").perform(context) or default_bag_path()
    bag_path = os.path.abspath(bag_path)
    os.makedirs(os.path.dirname(bag_path), exist_ok=True)
    recorder = {"bag_path": bag_path, "scenario_file": params_file}
    if LaunchConfiguration("overwrite").perform(context).lower() in ("true", "1", "yes"):
        recorder["overwrite"] = True
    # per-node additions to the scenario file: the plant waits until the recorder has subscribed
    # (nothing of the run is lost), the recorder gets its output file and stores the scenario
    extra = {"plant_sim": {"wait_for_recorder": True}, "recorder": recorder}
    actions = [LogInfo(msg=f"pcac_ros: controller {controller}, bag {bag_path}")]
    if controller == "external":
        actions.append(LogInfo(msg="pcac_ros: controller external: start your own controller "
                                   "node (docs/your_controller.md); the plant waits for it"))
    return actions + [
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
                description="Scenario ROS 2 params YAML (config/<controller>_ts<T_s>.yaml); "
                            "required",
            ),
            DeclareLaunchArgument(
                "bag_path",
                default_value="",
                description="MCAP file the recorder writes (default: "
                            "bags/pcac_ros_YYYY_MM_DD-HH_MM_SS.mcap); an existing one is refused",
            ),
            DeclareLaunchArgument(
                "overwrite", default_value="false",
                description="true: the recorder may replace an existing bag_path",
            ),
            DeclareLaunchArgument(
                "controller",
                default_value="",
                description="optional check, " + " | ".join(CONTROLLERS)
                            + ": must equal `controller` in params_file",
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
