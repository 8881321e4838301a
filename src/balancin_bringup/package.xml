<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancin_bringup</name>
  <version>0.2.0</version>
  <description>Tools of the balancin graph: launcher, rosbag2 MCAP recorder and player, report, demo and the Allan deviation CLI (the top layer: nothing depends on it).</description>
  <maintainer email="maintainers@balancin.invalid">balancin maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>balancin_common</exec_depend>
  <exec_depend>balancin_sim</exec_depend>
  <exec_depend>balancin_imu</exec_depend>
  <exec_depend>balancin_kf</exec_depend>
  <!-- the report's consistency bands -->
  <exec_depend>balancin_analysis</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the pure-Python rosbags library (pip, pinned in requirements.txt; no rosdep key exists for it) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
