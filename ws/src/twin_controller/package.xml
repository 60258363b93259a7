<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>twin_controller</name>
  <version>0.2.0</version>
  <description>Computed-torque PID with regression-based adaptive compensation (sigma-modification, dead zone).</description>
  <maintainer email="twin@example.org">Flexible-manipulator twin team</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>twin_common</exec_depend>
  <exec_depend>twin_description</exec_depend>
  <exec_depend>trajectory</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
