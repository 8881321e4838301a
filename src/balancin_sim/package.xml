<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancin_sim</name>
  <version>0.2.0</version>
  <description>Seesaw (balancin) one-degree-of-freedom multirotor simulator: physics, PID controller, reference profiles and the ground-truth node.</description>
  <maintainer email="maintainers@balancin.invalid">balancin maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>balancin_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
