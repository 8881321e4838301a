<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancin_analysis</name>
  <version>0.2.0</version>
  <description>Offline analysis of the balancin filters, without ROS: the compiled batch pipeline, Monte Carlo over seeds with consistency tests, and the Q/R scale map, on a process pool or a Dask cluster.</description>
  <maintainer email="maintainers@balancin.invalid">balancin maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>balancin_common</exec_depend>
  <exec_depend>balancin_sim</exec_depend>
  <exec_depend>balancin_imu</exec_depend>
  <exec_depend>balancin_kf</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- distributed (Dask) comes from pip, pinned in requirements.txt -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
