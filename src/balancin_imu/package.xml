<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancin_imu</name>
  <version>0.2.0</version>
  <description>MEMS IMU error model (white noise, biases, Gauss-Markov instability, rate random walk, scale, misalignment, saturation, quantisation), Allan deviation, and the node publishing sensor_msgs/Imu.</description>
  <maintainer email="maintainers@balancin.invalid">balancin maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>balancin_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
