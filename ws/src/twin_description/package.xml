<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>twin_description</name>
  <version>0.2.0</version>
  <description>The arm: structural parameter sets, URDF / Pinocchio model builder, payload, description node, MuJoCo equivalent model.</description>
  <maintainer email="twin@example.org">Flexible-manipulator twin team</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>twin_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
