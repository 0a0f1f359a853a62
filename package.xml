<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tartanvo_ros</name>
  <version>0.1.0</version>
  <description>
    Learning-based monocular visual odometry (TartanVO, Wang et al., CoRL 2020) as a ROS 2 node:
    matching network (PWC-Net or OpenCV DIS) + pose network (VOFlowRes) with an intrinsics layer,
    publishing nav_msgs/Odometry. Includes a bag-replay evaluation harness and a synthetic data generator.
  </description>
  <maintainer email="tartanvo-ros@example.com">tartanvo_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- torch, rosbags and mcap have no rosdep keys that install the right build (rosdep's torch rule pip-installs
       the multi-GB CUDA build system-wide): install them with pip into a venv, see README "Real ROS 2 Jazzy install". -->
  <!-- Optional at run time: used when importable. tf2_ros_py is the Python tf2_ros module. -->
  <exec_depend>tf2_ros_py</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
