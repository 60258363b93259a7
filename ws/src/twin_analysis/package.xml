<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>twin_analysis</name>
  <version>0.2.0</version>
  <description>Bags to results: metrics, figures, report, experiments, sweeps, benchmarks, the 3D view, and the twin command line.</description>
  <maintainer email="twin@example.org">Flexible-manipulator twin team</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>twin_common</exec_depend>
  <exec_depend>twin_description</exec_depend>
  <exec_depend>fe_params</exec_depend>
  <exec_depend>trajectory</exec_depend>
  <exec_depend>twin_plant</exec_depend>
  <exec_depend>twin_controller</exec_depend>
  <exec_depend>twin_bringup</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>rosbags</exec_depend>
  <exec_depend>mujoco</exec_depend>
  <exec_depend>viser</exec_depend>
  <exec_depend>foxglove-sdk</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-cryptography</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
