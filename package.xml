<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pcac_ros</name>
  <version>0.1.0</version>
  <description>
    Predictive cost adaptive control (PCAC: RLS with variable-rate forgetting, block observable
    canonical realization, MPC as a QP solved by DAQP and verified optimal) and LQG with an
    internal model, applied to a sampled-data LTI plant with a harmonic disturbance; ROS 2 nodes (plant_sim, disturbance, lqg_controller,
    pcac_controller, recorder), an MCAP recorder and the pcac-ros command-line tool.
  </description>
  <maintainer email="maintainers@pcac-ros.invalid">pcac_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- launch/pcac_ros.launch.py (ros2 launch) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!--
    Pure-PyPI dependencies, pinned in requirements.txt / constraints/<distro>.txt and installed by
    scripts/bootstrap.sh (rosdep has no verified keys for them):
      osqp==1.1.3              (rosdep pip-style key would be python3-osqp-pip)
      daqp==0.11.0             (python3-daqp-pip)
      mcap==1.6.0              (python3-mcap-pip)
      mcap-ros2-support==0.6.0 (python3-mcap-ros2-support-pip)
      rosbags==0.11.9          (python3-rosbags-pip)
    Optional: dask[distributed]==2026.8.0 (setup.py extra "dask").
  -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
